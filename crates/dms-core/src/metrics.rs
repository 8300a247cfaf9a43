//! Distortion and rate measures, as the literature reports them.
//!
//! - KG error (Karni & Gotsman 2004; paper eq. 16): 100 * ||A - A'||_F / ||A - E(A)||_F, where
//!   E(A) puts each frame's centroid in every vertex slot of that frame (the per-frame-centroid
//!   reading the community agreed on).
//! - RMSE and max vertex error, relative to the bounding-box diagonal of the original.
//! - Rate in bits per frame and vertex (eq. 17): 8 * bytes / (N * F).

use crate::sequence::Sequence;

/// Distortion of a reconstruction against its original.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Distortion {
    /// KG error in percent.
    pub kg: f64,
    /// Root mean square vertex error / bbox diagonal.
    pub rmse_rel: f64,
    /// Largest vertex error / bbox diagonal.
    pub max_rel: f64,
}

/// Compares frame-major positions `decoded` (same N and F) with `original`.
///
/// # Panics
/// If the lengths differ (a caller bug, not a data error).
pub fn distortion(original: &Sequence, decoded: &[[f32; 3]]) -> Distortion {
    let orig = original.positions();
    assert_eq!(orig.len(), decoded.len(), "distortion: position counts differ");
    let n = original.vertex_count();
    let mut err2 = 0.0f64;
    let mut dev2 = 0.0f64;
    let mut max2 = 0.0f64;
    for f in 0..original.frame_count() {
        let a = &orig[f * n..(f + 1) * n];
        let b = &decoded[f * n..(f + 1) * n];
        let mut c = [0.0f64; 3];
        for p in a {
            for k in 0..3 {
                c[k] += p[k] as f64;
            }
        }
        let c = c.map(|x| x / n as f64);
        for (p, q) in a.iter().zip(b) {
            let mut e = 0.0;
            for k in 0..3 {
                let d = p[k] as f64 - q[k] as f64;
                e += d * d;
                let v = p[k] as f64 - c[k];
                dev2 += v * v;
            }
            err2 += e;
            max2 = max2.max(e);
        }
    }
    let diag = original.bbox_diagonal().max(f64::MIN_POSITIVE);
    let count = orig.len() as f64;
    Distortion {
        kg: if dev2 > 0.0 { 100.0 * (err2 / dev2).sqrt() } else if err2 == 0.0 { 0.0 } else { f64::INFINITY },
        rmse_rel: (err2 / count).sqrt() / diag,
        max_rel: max2.sqrt() / diag,
    }
}

/// Bits per frame and vertex for `bytes` bytes (eq. 17).
pub fn bpfv(bytes: u64, vertices: usize, frames: usize) -> f64 {
    8.0 * bytes as f64 / (vertices as f64 * frames as f64).max(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth;

    #[test]
    fn kg_of_centroid_reconstruction_is_100_and_exact_is_0() {
        let s = synth::waving_grid(6, 5, 4);
        assert_eq!(distortion(&s, s.positions()).kg, 0.0);
        let n = s.vertex_count();
        let mut centroids = Vec::new();
        for f in 0..s.frame_count() {
            let fr = s.frame(f);
            let c: [f32; 3] = std::array::from_fn(|k| (fr.iter().map(|p| p[k] as f64).sum::<f64>() / n as f64) as f32);
            centroids.extend(std::iter::repeat_n(c, n));
        }
        let d = distortion(&s, &centroids);
        assert!((d.kg - 100.0).abs() < 1e-4, "{}", d.kg);
        assert!(d.max_rel > 0.0 && d.rmse_rel <= d.max_rel);
    }

    #[test]
    fn rate() {
        assert_eq!(bpfv(1000, 100, 80), 1.0);
    }
}
