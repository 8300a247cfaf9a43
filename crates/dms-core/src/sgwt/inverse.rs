//! Inverse SGWT: synthesis with the canonical dual of the applied polynomial frame, and an
//! optional conjugate-gradient refinement on the normal equations W^T W f = W^T c.
//!
//! Based on: Hammond, Vandergheynst, Gribonval 2011, sec. 7 (the inverse is the frame
//! pseudo-inverse (W^T W)^-1 W^T; W^T W = P(L) with P = sum_j p_j^2 is itself a polynomial of
//! L, so the pseudo-inverse is the spectral multiplier sum_j (p_j / P)(L) c_j, the canonical dual,
//! which we apply by Chebyshev at order M' instead of iterating CG as the toolbox does).
//! Every band contributes g~_j(L) c_j independently, so a missing band is simply left out
//! (zero-filled) and a band that arrives later is added with [`Sgwt::add_band`].

use super::cheby::{clenshaw_tile, gather, scatter, scatter_add, Row, Work, TILE};
#[cfg(test)]
use super::cheby::{self, apply_tile};
use super::Sgwt;
use crate::graph::Laplacian;

impl Sgwt {
    /// Synthesis from the bands present (`None`, or a missing trailing entry, = zero band):
    /// f = sum_j g~_j(L) c_j, each band `N * c` vertex-major. With all bands this inverts
    /// [`Sgwt::forward`] to within [`Sgwt::round_trip_error_bound`] (relative, any signal).
    ///
    /// Panics if `bands.len() > J + 1` or a band is not `l.n() * c` long.
    pub fn inverse(&self, l: &Laplacian, bands: &[Option<&[f64]>], c: usize) -> Vec<f64> {
        let n = l.n();
        let mut f = vec![0.0; n * c];
        self.synthesize(l, bands, &self.dual, c, &mut f, false);
        f
    }

    /// `out += g~_band(L) coeffs`: one band's contribution, for progressive decoding.
    ///
    /// Panics if `band > J` or the slices are not `l.n() * c` long. Tests only: the decoder
    /// synthesizes whole clusters ([`Sgwt::inverse`]).
    #[cfg(test)]
    pub fn add_band(&self, l: &Laplacian, band: usize, coeffs: &[f64], c: usize, out: &mut [f64]) {
        assert!(band < self.band_count());
        let mut bands: Vec<Option<&[f64]>> = vec![None; band + 1];
        bands[band] = Some(coeffs);
        self.synthesize(l, &bands, &self.dual, c, out, true);
    }

    /// `out (+)= sum_j k_j(L) c_j` for the kernels `coefs` (dual: synthesis; analysis: W^T).
    fn synthesize(&self, l: &Laplacian, bands: &[Option<&[f64]>], coefs: &[Vec<f64>], c: usize, out: &mut [f64], add: bool) {
        let n = l.n();
        assert!(bands.len() <= self.band_count(), "inverse: {} bands (expected <= {})", bands.len(), self.band_count());
        assert!(bands.iter().flatten().all(|b| b.len() == n * c) && out.len() == n * c, "inverse: bands must be N x c");
        if n == 0 || c == 0 {
            return;
        }
        let present = bands.iter().filter(|b| b.is_some()).count();
        let mut tiles: Vec<Vec<Row>> = vec![vec![[0.0; TILE]; n]; present];
        let mut acc = vec![[0.0; TILE]; n];
        let mut work = Work::new(n);
        for t0 in (0..c).step_by(TILE) {
            acc.fill([0.0; TILE]);
            self.synthesize_tile(l, bands, coefs, c, t0, &mut tiles, &mut acc, &mut work);
            if add {
                scatter_add(&acc, out, c, t0);
            } else {
                scatter(&acc, out, c, t0);
            }
        }
    }

    /// `acc += sum_j k_j(L) c_j` on the tile of columns t0.., all bands in one Clenshaw
    /// recurrence. `tiles` has one scratch tile per present band.
    #[allow(clippy::too_many_arguments)]
    fn synthesize_tile(
        &self,
        l: &Laplacian,
        bands: &[Option<&[f64]>],
        coefs: &[Vec<f64>],
        c: usize,
        t0: usize,
        tiles: &mut [Vec<Row>],
        acc: &mut [Row],
        work: &mut Work,
    ) {
        let mut used: Vec<&[f64]> = Vec::with_capacity(bands.len());
        let present = bands.iter().enumerate().filter_map(|(j, b)| b.map(|b| (j, b)));
        for ((j, b), tile) in present.zip(tiles.iter_mut()) {
            gather(b, c, t0, tile);
            used.push(&coefs[j]);
        }
        let xs: Vec<&[Row]> = tiles.iter().take(used.len()).map(Vec::as_slice).collect();
        clenshaw_tile(l, self.lambda_max, &xs, &used, acc, work);
    }

    /// Refines `f` (typically [`Sgwt::inverse`]'s output) by `steps` conjugate-gradient steps on
    /// W^T W f = W^T c, i.e. towards the least-squares inverse of the applied frame. W^T W =
    /// P(L) is applied as one Chebyshev series of degree 2M, so a step costs 2M products.
    /// Needs all bands (with some missing, the normal equations are singular where the
    /// received kernels vanish: zero-fill and the dual instead).
    ///
    /// Panics if `bands.len() != J + 1` or a slice is not `l.n() * c` long. Tests only: the
    /// decoder keeps the dual's output (the tests measure what CG steps would add).
    #[cfg(test)]
    pub fn refine_cg(&self, l: &Laplacian, bands: &[&[f64]], c: usize, f: &mut [f64], steps: usize) {
        let n = l.n();
        assert_eq!(bands.len(), self.band_count(), "refine_cg needs all bands");
        assert!(bands.iter().all(|b| b.len() == n * c) && f.len() == n * c);
        if n == 0 || c == 0 || steps == 0 {
            return;
        }
        let m = self.params.order;
        let lmax = self.lambda_max;
        // P = sum_j p_j^2 has degree 2M: interpolation at 2M + 1 nodes is exact.
        let pc = cheby::coefficients(
            |x| self.analysis.iter().map(|a| cheby::evaluate(a, x, lmax).powi(2)).sum(),
            2 * m,
            lmax,
        );
        let bands: Vec<Option<&[f64]>> = bands.iter().map(|&b| Some(b)).collect();
        let zero = || vec![[0.0; TILE]; n];
        let (mut ft, mut r, mut p, mut rhs) = (zero(), zero(), zero(), zero());
        let mut tiles = vec![zero(); bands.len()];
        let mut ap = vec![zero()];
        let mut work = Work::new(n);
        let dots = |a: &[Row], b: &[Row]| {
            let mut s = [0.0; TILE];
            for (x, y) in a.iter().zip(b) {
                for i in 0..TILE {
                    s[i] += x[i] * y[i];
                }
            }
            s
        };
        for t0 in (0..c).step_by(TILE) {
            rhs.fill([0.0; TILE]);
            self.synthesize_tile(l, &bands, &self.analysis, c, t0, &mut tiles, &mut rhs, &mut work);
            gather(f, c, t0, &mut ft);
            ap[0].fill([0.0; TILE]);
            apply_tile(l, lmax, &ft, &[&pc], &mut ap, &mut work);
            for v in 0..n {
                for i in 0..TILE {
                    r[v][i] = rhs[v][i] - ap[0][v][i];
                }
            }
            p.copy_from_slice(&r);
            let mut rs = dots(&r, &r);
            for _ in 0..steps {
                ap[0].fill([0.0; TILE]);
                apply_tile(l, lmax, &p, &[&pc], &mut ap, &mut work);
                let pap = dots(&p, &ap[0]);
                // Per-column CG scalars; a converged (or zero) column just stops moving.
                let alpha: Row = std::array::from_fn(|i| if pap[i] > 0.0 && rs[i] > 0.0 { rs[i] / pap[i] } else { 0.0 });
                for v in 0..n {
                    for i in 0..TILE {
                        ft[v][i] += alpha[i] * p[v][i];
                        r[v][i] -= alpha[i] * ap[0][v][i];
                    }
                }
                let rs_new = dots(&r, &r);
                let beta: Row = std::array::from_fn(|i| if rs[i] > 0.0 { rs_new[i] / rs[i] } else { 0.0 });
                for v in 0..n {
                    for i in 0..TILE {
                        p[v][i] = r[v][i] + beta[i] * p[v][i];
                    }
                }
                rs = rs_new;
            }
            scatter(&ft, f, c, t0);
        }
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::super::{Sgwt, SgwtParams};
    use crate::graph::tests::{grid_faces, two_components};
    use crate::graph::{lambda_max_bound, splitmix64, Laplacian};

    fn rel_err(a: &[f64], b: &[f64]) -> f64 {
        let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum();
        let den: f64 = b.iter().map(|y| y * y).sum();
        (num / den).sqrt()
    }

    fn random(n: usize, seed: u64) -> Vec<f64> {
        let mut s = seed;
        (0..n).map(|_| (splitmix64(&mut s) >> 11) as f64 / (1u64 << 53) as f64 - 0.5).collect()
    }

    /// A smooth signal on a w x h grid: low-frequency cosines of the grid coordinates.
    fn smooth(w: usize, h: usize, c: usize) -> Vec<f64> {
        let mut x = vec![0.0; w * h * c];
        for v in 0..w * h {
            let (i, j) = ((v % w) as f64 / w as f64, (v / w) as f64 / h as f64);
            for s in 0..c {
                let k = 1.0 + s as f64 * 0.3;
                x[v * c + s] = (3.0 * k * i).cos() + 0.5 * (2.0 * k * j + 0.3).sin() + 0.2 * s as f64;
            }
        }
        x
    }

    fn setup(w: usize, h: usize) -> (Laplacian, Sgwt) {
        let l = Laplacian::from_faces(w * h, &grid_faces(w, h));
        let t = Sgwt::new(lambda_max_bound(&l), &SgwtParams::default()).unwrap();
        (l, t)
    }

    #[test]
    fn round_trip_random_and_smooth() {
        let (l, t) = setup(40, 30);
        let n = l.n();
        let bound = t.round_trip_error_bound();
        // c = 11: one full tile and a partial one.
        for (name, x, c) in [("random", random(n * 11, 1), 11), ("smooth", smooth(40, 30, 11), 11)] {
            let bands = t.forward(&l, &x, c);
            let refs: Vec<Option<&[f64]>> = bands.iter().map(|b| Some(b.as_slice())).collect();
            let y = t.inverse(&l, &refs, c);
            let e = rel_err(&y, &x);
            eprintln!("{name}: round-trip relative error {e:.3e} (spectral bound {bound:.3e})");
            // The round trip is the multiplier sum_j g~_j p_j, within `bound` of 1 everywhere.
            assert!(e <= bound * 1.01, "{name}: {e}");
            assert!(e < 1e-5);
            // A few CG steps on W^T W from the dual output: must not make it worse.
            let all: Vec<&[f64]> = bands.iter().map(Vec::as_slice).collect();
            let mut z = y.clone();
            t.refine_cg(&l, &all, c, &mut z, 3);
            let e2 = rel_err(&z, &x);
            eprintln!("{name}: after 3 CG steps {e2:.3e}");
            assert!(e2 <= e * 1.5 + 1e-12);
        }
    }

    #[test]
    fn partial_bands_errors_decrease() {
        let (l, t) = setup(40, 30);
        let c = 3;
        for (name, x) in [("smooth", smooth(40, 30, c)), ("random", random(l.n() * c, 2))] {
            let bands = t.forward(&l, &x, c);
            let mut prev = f64::INFINITY;
            let mut acc = vec![0.0; x.len()];
            for k in 1..=bands.len() {
                let refs: Vec<Option<&[f64]>> = bands[..k].iter().map(|b| Some(b.as_slice())).collect();
                let y = t.inverse(&l, &refs, c);
                // Progressive: adding band k-1 to the previous reconstruction gives the same.
                t.add_band(&l, k - 1, &bands[k - 1], c, &mut acc);
                let e_add = rel_err(&acc, &y);
                assert!(e_add < 1e-12, "k={k}: add_band vs inverse: {e_add}");
                let e = rel_err(&y, &x);
                eprintln!("{name}: bands 0..{k}: relative error {e:.4e}");
                assert!(e < prev, "{name}: {k} bands: {e} >= {prev}");
                prev = e;
            }
            // Missing middle band (None) = zero band.
            let mut refs: Vec<Option<&[f64]>> = bands.iter().map(|b| Some(b.as_slice())).collect();
            refs[2] = None;
            let zero = vec![0.0; x.len()];
            let y1 = t.inverse(&l, &refs, c);
            refs[2] = Some(&zero);
            assert_eq!(y1, t.inverse(&l, &refs, c));
        }
    }

    #[test]
    fn disconnected_graph_and_isolated_vertices() {
        let (n, faces) = two_components();
        let l = Laplacian::from_faces(n, &faces);
        let t = Sgwt::new(lambda_max_bound(&l), &SgwtParams::default()).unwrap();
        let c = 4;
        let x = random(n * c, 3);
        let bands = t.forward(&l, &x, c);
        let refs: Vec<Option<&[f64]>> = bands.iter().map(|b| Some(b.as_slice())).collect();
        let e = rel_err(&t.inverse(&l, &refs, c), &x);
        eprintln!("two components + 2 isolated: round-trip {e:.3e}");
        assert!(e < 1e-5);
    }

    #[test]
    fn degenerate_inputs() {
        for (n, faces) in [(0usize, vec![]), (1, vec![]), (3, vec![[0u32, 1, 2]]), (4, vec![[0, 0, 0]])] {
            let l = Laplacian::from_faces(n, &faces);
            let t = Sgwt::new(lambda_max_bound(&l), &SgwtParams::default()).unwrap();
            for c in [0, 1, 9] {
                let x = random(n * c, 4);
                let bands = t.forward(&l, &x, c);
                assert_eq!(bands.len(), 5);
                let refs: Vec<Option<&[f64]>> = bands.iter().map(|b| Some(b.as_slice())).collect();
                let y = t.inverse(&l, &refs, c);
                assert_eq!(y.len(), n * c);
                if n > 0 && c > 0 {
                    assert!(rel_err(&y, &x) < 1e-5, "n={n} c={c}");
                }
                let all: Vec<&[f64]> = bands.iter().map(Vec::as_slice).collect();
                let mut z = y.clone();
                t.refine_cg(&l, &all, c, &mut z, 2);
                assert!(z.iter().all(|v| v.is_finite()));
            }
        }
    }
}
