//! Spectral graph wavelet transform (SGWT) of signals on the mesh graph: the PCA coefficients of
//! a cluster (rows of S) become J + 1 bands, band 0 the scaling (low-pass) band and bands 1..J
//! the wavelets from coarse to fine. Seed paper, section "Spectral Wavelet Transform and CSPECK
//! Encoding", eqs. 11-15: W f = (h(L) f, g(t_1 L) f, ..., g(t_J L) f) (eq. 15).
//!
//! Based on: D. K. Hammond, P. Vandergheynst, R. Gribonval, "Wavelets on graphs via spectral
//! graph theory", ACHA 30(2):129-150, 2011: kernels and scales (sec. 8.1, [`kernel`]), frame
//! bounds A = min G, B = max G with G = h^2 + sum_j g(t_j .)^2 (sec. 5.3), the fast Chebyshev
//! transform (sec. 6, [`cheby`]) and its inverse (sec. 7).
//!
//! What is actually applied is the order-M polynomial frame p_j (the Chebyshev approximations
//! of the kernels), not the ideal one. Synthesis ([`Sgwt::inverse`]) uses the canonical dual
//! of that polynomial frame, g~_j = p_j / P with P = sum_i p_i^2, itself approximated by
//! Chebyshev at order M' (`dual_order`).
//! Deviation (from the toolbox's CG least squares and from GSPBox's dual of the ideal
//! kernels): the dual of the ideal kernels leaves a 0.3-0.7% error floor on real PCA signals;
//! the dual of the applied frame does not (2e-6 on cow PCA signals; see the tests).
//! Missing bands are zero-filled, which for a canonical dual is the right progressive
//! reconstruction: each band adds its contribution g~_j(L) c_j independently.

mod cheby;
mod forward;
mod inverse;
mod kernel;

#[allow(unused_imports)] // used by the benches and the codec, not yet by the lib
pub use cheby::{coefficients as chebyshev_coefficients, evaluate as chebyshev_evaluate};
#[allow(unused_imports)]
pub use kernel::{abspline3, log_scales, scaling_kernel, GAMMA};

use crate::config::SgwtConfig;
use crate::error::ConfigError;

/// Transform settings. `Default` is the seed paper's setting (J = 4) with the toolbox's K and
/// an analysis order high enough for h (see [`Sgwt::new`]).
#[derive(Clone, Debug, PartialEq)]
pub struct SgwtParams {
    /// J, the number of wavelet scales (bands = J + 1). 1..=16.
    pub scales: usize,
    /// K = lambda_max / lambda_min: the low-pass cut-off of the coarsest wavelet. 1 < K <= 1e4.
    pub k: f64,
    /// M, the Chebyshev order of the analysis kernels. 1..=1000. The sup error of h's
    /// approximation is 0.24 at M = 20, 0.092 at 30, 0.013 at 50, 7e-4 at 80.
    pub order: usize,
    /// M', the Chebyshev order of the dual (synthesis) kernels. 1..=4000.
    pub dual_order: usize,
}

impl Default for SgwtParams {
    /// [`SgwtConfig`]'s defaults, written there only.
    fn default() -> Self {
        SgwtConfig::default().into()
    }
}

impl From<SgwtConfig> for SgwtParams {
    fn from(c: SgwtConfig) -> Self {
        SgwtParams { scales: c.scales.into(), k: c.k, order: c.order.into(), dual_order: c.dual_order.into() }
    }
}

/// How much a unit error in band j costs in the signal: statistics of |g~_j(lambda)| over a
/// uniform grid of [0, lambda_max]. `sup` bounds the error amplification, `rms` is the
/// amplification of white coefficient noise if the spectrum were uniform.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BandGain {
    pub sup: f64,
    pub rms: f64,
}

/// Grid on [0, lambda_max] for frame bounds, gains and error bounds (sup over the spectrum).
/// h falls from gamma to ~0 over [0, 0.05 lambda_max] (K = 20): 1e-4 spacing resolves it.
pub const SPECTRUM_GRID: usize = 10_001;

/// An SGWT for one graph spectrum bound: scales, the analysis and dual Chebyshev
/// coefficients. Cheap to build (0.5 ms at the defaults), immutable, shareable.
#[derive(Clone, Debug)]
pub struct Sgwt {
    lambda_max: f64,
    params: SgwtParams,
    /// t_1..t_J, coarsest (largest) first.
    scales: Vec<f64>,
    /// J + 1 bands of M + 1 Chebyshev coefficients (c_0 stored whole, applied halved).
    analysis: Vec<Vec<f64>>,
    /// J + 1 bands of M' + 1 coefficients of g~_j = p_j / sum_i p_i^2.
    dual: Vec<Vec<f64>>,
}

impl Sgwt {
    /// Designs the transform for a Laplacian whose spectrum lies in [0, lambda_max] (from
    /// [`crate::graph::lambda_max_bound`]; the decoder reads it from the stream).
    ///
    /// # Errors
    /// `ConfigError` if lambda_max is not finite and positive or a parameter is outside the
    /// ranges documented on [`SgwtParams`] (the bounds cap the decoder's work on hostile input).
    pub fn new(lambda_max: f64, params: &SgwtParams) -> Result<Sgwt, ConfigError> {
        let bad = |what: String| Err(ConfigError(what));
        if !(lambda_max.is_finite() && lambda_max > 0.0 && lambda_max < 1e12) {
            return bad(format!("SGWT lambda_max {lambda_max} (expected finite, > 0)"));
        }
        if !(1..=16).contains(&params.scales) {
            return bad(format!("SGWT scales {} (expected 1..=16)", params.scales));
        }
        if !(params.k > 1.0 && params.k <= 1e4) {
            return bad(format!("SGWT K {} (expected > 1, <= 1e4)", params.k));
        }
        if !(1..=1000).contains(&params.order) {
            return bad(format!("SGWT order {} (expected 1..=1000)", params.order));
        }
        if !(1..=4000).contains(&params.dual_order) {
            return bad(format!("SGWT dual order {} (expected 1..=4000)", params.dual_order));
        }
        let scales = log_scales(lambda_max, params.k, params.scales);
        let lambda_min = lambda_max / params.k;
        let mut sgwt = Sgwt { lambda_max, params: params.clone(), scales, analysis: Vec::new(), dual: Vec::new() };
        sgwt.analysis = (0..=params.scales)
            .map(|j| cheby::coefficients(|x| sgwt.kernel_with(j, x, lambda_min), params.order, lambda_max))
            .collect();
        // Canonical dual of the applied (polynomial) frame: g~_j = p_j / P, P = sum_i p_i^2.
        // P >= the polynomial frame's lower bound > 0 for any sane order; the floor only keeps a
        // pathological low order (P ~ 0 somewhere) from producing infinities.
        let dual: Vec<Vec<f64>> = (0..=params.scales)
            .map(|j| {
                cheby::coefficients(
                    |x| {
                        let p: Vec<f64> = sgwt.analysis.iter().map(|c| cheby::evaluate(c, x, lambda_max)).collect();
                        let big_p: f64 = p.iter().map(|v| v * v).sum();
                        p[j] / big_p.max(1e-12)
                    },
                    params.dual_order,
                    lambda_max,
                )
            })
            .collect();
        sgwt.dual = dual;
        Ok(sgwt)
    }

    /// J + 1.
    pub fn band_count(&self) -> usize {
        self.params.scales + 1
    }

    fn kernel_with(&self, band: usize, x: f64, lambda_min: f64) -> f64 {
        if band == 0 {
            scaling_kernel(x, lambda_min)
        } else {
            abspline3(self.scales[band - 1] * x)
        }
    }

    /// The synthesis kernel actually applied (order M' approximation of p_j / P).
    pub fn dual_response(&self, band: usize, lambda: f64) -> f64 {
        cheby::evaluate(&self.dual[band], lambda, self.lambda_max)
    }

    fn grid(&self) -> impl Iterator<Item = f64> + '_ {
        let step = self.lambda_max / (SPECTRUM_GRID - 1) as f64;
        (0..SPECTRUM_GRID).map(move |i| if i + 1 == SPECTRUM_GRID { self.lambda_max } else { i as f64 * step })
    }

    /// Sup and RMS of |g~_j| over [0, lambda_max], for weighting band j's coefficients before
    /// bit-plane coding (an error e in band j costs g~_j(L) e in the signal). Panics if
    /// `band > J`.
    pub fn band_synthesis_gain(&self, band: usize) -> BandGain {
        assert!(band <= self.params.scales);
        let (mut sup, mut sq) = (0.0f64, 0.0);
        for x in self.grid() {
            let q = self.dual_response(band, x).abs();
            sup = sup.max(q);
            sq += q * q;
        }
        BandGain { sup, rms: (sq / SPECTRUM_GRID as f64).sqrt() }
    }
}

// The benches redesign the transform from its spectrum bound.
#[cfg(feature = "bench")]
impl Sgwt {
    /// The spectrum bound the transform was designed for.
    pub fn lambda_max(&self) -> f64 {
        self.lambda_max
    }
}

/// The design's diagnostics: what the tests check the transform with (frame bounds,
/// Chebyshev errors, the toolbox's coefficients); the codec never needs them.
#[cfg(test)]
impl Sgwt {
    /// The wavelet scales t_1..t_J, coarsest first.
    pub fn scales(&self) -> &[f64] {
        &self.scales
    }

    /// The ideal kernel of `band` at lambda: h (band 0) or g(t_j lambda). Panics if
    /// `band > J`.
    pub fn kernel(&self, band: usize, lambda: f64) -> f64 {
        assert!(band <= self.params.scales);
        self.kernel_with(band, lambda, self.lambda_max / self.params.k)
    }

    /// Chebyshev coefficients of the analysis kernel of `band` (c_0 whole).
    pub fn analysis_coefficients(&self, band: usize) -> &[f64] {
        &self.analysis[band]
    }

    /// Chebyshev coefficients of the dual (synthesis) kernel of `band` (c_0 whole).
    pub fn dual_coefficients(&self, band: usize) -> &[f64] {
        &self.dual[band]
    }

    /// p_j(lambda): the analysis kernel actually applied (order M).
    pub fn analysis_response(&self, band: usize, lambda: f64) -> f64 {
        cheby::evaluate(&self.analysis[band], lambda, self.lambda_max)
    }

    fn min_max(values: impl Iterator<Item = f64>) -> (f64, f64) {
        values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)))
    }

    /// Frame bounds (A, B) of the ideal kernels, A = min G, B = max G over [0, lambda_max],
    /// G = h^2 + sum_j g(t_j .)^2 (Hammond sec. 5.3; the seed paper below eq. 15). They
    /// depend only on (J, K): A = 0.687, B = 1.994 for J = 4, K = 20.
    pub fn frame_bounds(&self) -> (f64, f64) {
        Self::min_max(self.grid().map(|x| (0..self.band_count()).map(|j| self.kernel(j, x).powi(2)).sum()))
    }

    /// Frame bounds of the polynomial frame actually applied (sum_j p_j^2).
    pub fn polynomial_frame_bounds(&self) -> (f64, f64) {
        Self::min_max(
            self.grid().map(|x| (0..self.band_count()).map(|j| self.analysis_response(j, x).powi(2)).sum()),
        )
    }

    /// sup over [0, lambda_max] of |sum_j g~_j p_j - 1|: the worst relative error of a full
    /// analysis-synthesis round trip, on any signal (it is a spectral multiplier).
    pub fn round_trip_error_bound(&self) -> f64 {
        self.grid()
            .map(|x| {
                let s: f64 = (0..self.band_count()).map(|j| self.dual_response(j, x) * self.analysis_response(j, x)).sum();
                (s - 1.0).abs()
            })
            .fold(0.0, f64::max)
    }

    /// Sup of |p_j - kernel_j| over [0, lambda_max]: the Chebyshev approximation error.
    pub fn chebyshev_error(&self, band: usize) -> f64 {
        self.grid().map(|x| (self.analysis_response(band, x) - self.kernel(band, x)).abs()).fold(0.0, f64::max)
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;

    fn design(j: usize, order: usize) -> Sgwt {
        Sgwt::new(9.0, &SgwtParams { scales: j, order, ..SgwtParams::default() }).unwrap()
    }

    #[test]
    fn frame_bounds_match_the_notes() {
        let (a, b) = design(4, 50).frame_bounds();
        eprintln!("J=4 K=20: A = {a:.6}, B = {b:.6}");
        assert!((a - 0.687).abs() < 1e-3 && (b - 1.994).abs() < 1e-3, "J=4: A {a}, B {b}");
        let (a, b) = design(5, 50).frame_bounds();
        eprintln!("J=5 K=20: A = {a:.6}, B = {b:.6}");
        assert!((a - 1.281).abs() < 1e-3 && (b - 2.123).abs() < 1e-3, "J=5: A {a}, B {b}");
        let (a, _) = design(3, 50).frame_bounds();
        eprintln!("J=3 K=20: A = {a:.6}");
        assert!((a - 0.200).abs() < 1e-3, "J=3: A {a}");
        // G(0) = h(0)^2 = gamma^2; the bounds do not depend on lambda_max.
        let t = design(4, 50);
        assert!((t.kernel(0, 0.0).powi(2) - 1.917_948).abs() < 1e-5);
        let t2 = Sgwt::new(3.7, &SgwtParams::default()).unwrap();
        let (a1, b1) = t.frame_bounds();
        let (a2, b2) = t2.frame_bounds();
        assert!((a1 - a2).abs() < 1e-9 && (b1 - b2).abs() < 1e-9);
    }

    #[test]
    fn chebyshev_error_of_h_matches_the_notes() {
        // Sup error of h's approximation (band 0, the steepest kernel): 0.24 at M=20,
        // 0.092 at 30, 0.013 at 50, 7e-4 at 80.
        for (m, want) in [(20, 0.24), (30, 0.092), (50, 0.013), (80, 0.0007)] {
            let t = design(4, m);
            let e = t.chebyshev_error(0);
            let worst = (1..=4).map(|j| t.chebyshev_error(j)).fold(0.0, f64::max);
            eprintln!("M={m}: sup |p_0 - h| = {e:.3e}, worst wavelet band {worst:.3e}");
            assert!(e > want * 0.85 && e < want * 1.15, "M={m}: {e} vs {want}");
            // The wavelets are only C^1 (abspline3's cubic joins), so their error decays
            // algebraically: below h's at M <= 50 only up to a factor ~1.2.
            assert!(worst < 0.25, "M={m}: wavelet error {worst}");
        }
    }

    #[test]
    fn dual_of_polynomial_frame_is_accurate() {
        // sup |sum_j g~_j p_j - 1| over the spectrum: the notes' worst case 8.7e-6 at
        // M = 50, M' = 150.
        let t = design(4, 50);
        let e = t.round_trip_error_bound();
        let (pa, pb) = t.polynomial_frame_bounds();
        eprintln!("M=50 M'=150: round-trip bound {e:.3e}; polynomial frame bounds {pa:.4} {pb:.4}");
        assert!(e < 2e-5, "{e}");
        for m2 in [100, 200, 300] {
            let t = Sgwt::new(9.0, &SgwtParams { dual_order: m2, ..SgwtParams::default() }).unwrap();
            eprintln!("M'={m2}: round-trip bound {:.3e}", t.round_trip_error_bound());
        }
    }

    #[test]
    fn band_gains() {
        let t = design(4, 50);
        for j in 0..5 {
            let g = t.band_synthesis_gain(j);
            eprintln!("band {j}: synthesis gain sup {:.4}, rms {:.4}", g.sup, g.rms);
            assert!(g.sup.is_finite() && g.sup > 0.0 && g.rms <= g.sup);
        }
    }

    #[test]
    fn rejects_bad_parameters() {
        let p = SgwtParams::default();
        for lmax in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(Sgwt::new(lmax, &p).is_err());
        }
        assert!(Sgwt::new(1.0, &SgwtParams { scales: 0, ..p.clone() }).is_err());
        assert!(Sgwt::new(1.0, &SgwtParams { k: 1.0, ..p.clone() }).is_err());
        assert!(Sgwt::new(1.0, &SgwtParams { order: 0, ..p.clone() }).is_err());
        assert!(Sgwt::new(1.0, &SgwtParams { dual_order: 5000, ..p.clone() }).is_err());
        assert!(Sgwt::new(1.0, &SgwtParams { scales: 1, order: 1, dual_order: 1, ..p }).is_ok());
    }
}

/// Cross-check against PyGSP 0.6.1 and numpy: `tests/data/sgwt_reference.json`, written by
/// `scripts/sgwt_reference.py` (committed, so no Python is needed here).
#[cfg(test)]
mod pygsp_reference {
    use super::*;
    use crate::graph::{dense_eigen, lambda_max_bound, Laplacian};
    use serde_json::Value;

    fn nums(v: &Value) -> Vec<f64> {
        v.as_array().expect("array").iter().map(|x| x.as_f64().expect("number")).collect()
    }

    fn rows(v: &Value) -> Vec<Vec<f64>> {
        v.as_array().expect("array").iter().map(nums).collect()
    }

    /// max |a - b| / max(max |b|, tiny): errors relative to the vector's scale (entries near
    /// zero, e.g. high-order Chebyshev coefficients, make entrywise relative errors meaningless).
    fn scaled_err(a: &[f64], b: &[f64]) -> f64 {
        assert_eq!(a.len(), b.len());
        let scale = b.iter().fold(1e-300f64, |m, x| m.max(x.abs()));
        a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max) / scale
    }

    #[test]
    fn pygsp_reference() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/sgwt_reference.json");
        let doc: Value = serde_json::from_str(&std::fs::read_to_string(path).expect("reference JSON")).expect("JSON");
        for g in doc["graphs"].as_array().expect("graphs") {
            let name = g["name"].as_str().unwrap_or("?");
            let n = g["n"].as_u64().expect("n") as usize;
            let faces: Vec<[u32; 3]> = rows(&g["faces"]).iter().map(|f| [f[0] as u32, f[1] as u32, f[2] as u32]).collect();
            let l = Laplacian::from_faces(n, &faces);
            let lmax = g["lambda_max"].as_f64().expect("lambda_max");
            // The spectrum of our L is PyGSP's (same graph).
            let (evals, _) = dense_eigen(&l);
            assert!(scaled_err(&evals, &nums(&g["eigenvalues"])) < 1e-12, "{name}: eigenvalues");
            let bound = lambda_max_bound(&l);
            assert!(bound >= lmax && bound <= lmax * 1.011, "{name}: bound {bound} vs {lmax}");
            let signal = nums(&g["signal"]);
            for case in g["cases"].as_array().expect("cases") {
                let j = case["J"].as_u64().expect("J") as usize;
                let params = SgwtParams {
                    scales: j,
                    k: case["K"].as_f64().expect("K"),
                    order: case["order"].as_u64().expect("order") as usize,
                    dual_order: case["dual_order"].as_u64().expect("dual_order") as usize,
                };
                let t = Sgwt::new(lmax, &params).expect("design");
                let tag = format!("{name} J={j}");
                let e = scaled_err(t.scales(), &nums(&case["scales"]));
                assert!(e < 1e-12, "{tag}: scales {e}");
                let xs = nums(&case["sample_x"]);
                for (b, want) in rows(&case["kernels"]).iter().enumerate() {
                    let got: Vec<f64> = xs.iter().map(|&x| t.kernel(b, x)).collect();
                    let e = scaled_err(&got, want);
                    assert!(e < 1e-9, "{tag}: kernel {b} {e}"); // PyGSP's gamma: fminbnd, ~1e-10
                }
                for (b, want) in rows(&case["cheby"]).iter().enumerate() {
                    let e = scaled_err(t.analysis_coefficients(b), want);
                    assert!(e < 1e-9, "{tag}: Chebyshev coefficients of band {b}: {e}");
                }
                let fb = nums(&case["frame_bounds"]);
                let (a, bb) = t.frame_bounds();
                assert!((a - fb[0]).abs() < 1e-9 * fb[0] && (bb - fb[1]).abs() < 1e-9 * fb[1], "{tag}: frame bounds");
                // Analysis: PyGSP's Chebyshev filtering = our forward, c = 2 signals.
                let bands = t.forward(&l, &signal, 2);
                let (mut worst_cheb, mut worst_exact) = (0.0f64, 0.0f64);
                for (b, (want, exact)) in rows(&case["analysis_cheby"]).iter().zip(rows(&case["analysis_exact"])).enumerate() {
                    let e = scaled_err(&bands[b], want);
                    assert!(e < 1e-9, "{tag}: analysis band {b}: {e}");
                    worst_cheb = worst_cheb.max(e);
                    worst_exact = worst_exact.max(scaled_err(&bands[b], &exact));
                }
                // Dual: coefficients as numpy computes them, and synthesis vs the exact dual.
                for (b, want) in rows(&case["dual_cheby"]).iter().enumerate() {
                    let e = scaled_err(t.dual_coefficients(b), want);
                    assert!(e < 1e-9, "{tag}: dual coefficients of band {b}: {e}");
                }
                let din = rows(&case["dual_input"]);
                let refs: Vec<Option<&[f64]>> = din.iter().map(|b| Some(b.as_slice())).collect();
                let synth = t.inverse(&l, &refs, 2);
                let want = nums(&case["dual_exact_synthesis"]);
                let e_dual = scaled_err(&synth, &want);
                // The order-150 dual vs the exact one: ~1e-5 (its Chebyshev error).
                assert!(e_dual < 5e-5, "{tag}: dual synthesis {e_dual}");
                // Inverse of PyGSP's own analysis coefficients.
                let an = rows(&case["analysis_cheby"]);
                let refs: Vec<Option<&[f64]>> = an.iter().map(|b| Some(b.as_slice())).collect();
                let e_rt = scaled_err(&t.inverse(&l, &refs, 2), &signal);
                assert!(e_rt < t.round_trip_error_bound() * 2.0, "{tag}: round trip {e_rt}");
                eprintln!(
                    "{tag}: analysis vs PyGSP cheby {worst_cheb:.1e}, vs exact kernels {worst_exact:.1e}; \
                     dual synthesis vs exact dual {e_dual:.1e}; round trip of PyGSP coefficients {e_rt:.1e}"
                );
            }
        }
    }
}
