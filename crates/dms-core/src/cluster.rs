//! Temporal frame clustering by the curvature of the centroid trajectory (paper eqs. 1-7).
//!
//! The centroid of every frame (eq. 2) traces a space curve; its curvature (eqs. 3-4) is
//! estimated by central differences (eqs. 5-7, dt = 1 frame). Frames of largest curvature, where
//! the motion turns, become the first frames of new clusters, so clusters are contiguous frame
//! ranges that can be streamed one after the other.
//!
//! Deviation: picks are non-maximum-suppressed: a boundary closer than `min_len` frames to an
//! earlier (higher-curvature) pick, or to either end of the sequence, is skipped. The paper's
//! dance caveat (several maxima within frames 160-180) is exactly the bunching this prevents.

use std::ops::Range;

/// Centroid of one frame (eq. 2), as f64.
pub fn centroid(frame: &[[f32; 3]]) -> [f64; 3] {
    let n = frame.len().max(1) as f64;
    let mut c = [0.0f64; 3];
    for p in frame {
        for a in 0..3 {
            c[a] += p[a] as f64;
        }
    }
    c.map(|x| x / n)
}

/// Curvature k(i) = |r' x r''| / |r'|^3 of the centroid path (eqs. 3-7). The two end frames
/// have no central difference and get 0. Where the centroid barely moves (|r'| below
/// `1e-9 * scale`), the curvature is undefined and is reported as 0, so that noise on a
/// resting centroid never forces a boundary.
pub fn curvature(c: &[[f64; 3]]) -> Vec<f64> {
    let f = c.len();
    let mut k = vec![0.0; f];
    let scale = path_scale(c);
    for i in 1..f.saturating_sub(1) {
        let d1: [f64; 3] = std::array::from_fn(|a| (c[i + 1][a] - c[i - 1][a]) / 2.0); // eq. 6
        let d2: [f64; 3] = std::array::from_fn(|a| c[i + 1][a] - 2.0 * c[i][a] + c[i - 1][a]); // eq. 7
        let cross = [
            d1[1] * d2[2] - d1[2] * d2[1],
            d1[2] * d2[0] - d1[0] * d2[2],
            d1[0] * d2[1] - d1[1] * d2[0],
        ];
        let speed = norm(d1);
        if speed > 1e-9 * scale {
            k[i] = norm(cross) / speed.powi(3); // eq. 4
        }
    }
    k
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn path_scale(c: &[[f64; 3]]) -> f64 {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in c {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let d = norm(std::array::from_fn(|a| hi[a] - lo[a]));
    if d.is_finite() && d > 0.0 {
        d
    } else {
        1.0
    }
}

/// Splits `frames` frames into at most `k` contiguous clusters at the frames of largest
/// curvature, each at least `min_len` frames long (fewer clusters if the sequence is too short
/// or too few frames turn). Ties are broken by the earlier frame, so the result is deterministic.
pub fn segment(curv: &[f64], k: usize, min_len: usize) -> Vec<Range<usize>> {
    let f = curv.len();
    let min_len = min_len.max(1);
    let mut order: Vec<usize> = (0..f).filter(|&i| curv[i] > 0.0).collect();
    order.sort_by(|&a, &b| curv[b].total_cmp(&curv[a]).then(a.cmp(&b)));
    let mut starts: Vec<usize> = Vec::new();
    for i in order {
        if starts.len() + 1 >= k {
            break;
        }
        // A boundary frame starts a new cluster; both sides must keep min_len frames.
        if i < min_len || f - i < min_len {
            continue;
        }
        if starts.iter().any(|&s| s.abs_diff(i) < min_len) {
            continue;
        }
        starts.push(i);
    }
    starts.push(0);
    starts.sort_unstable();
    let mut out = Vec::with_capacity(starts.len());
    for (j, &s) in starts.iter().enumerate() {
        let e = starts.get(j + 1).copied().unwrap_or(f);
        out.push(s..e);
    }
    out
}

/// [`segment`], then every cluster longer than `max_len` split again until none is: at its
/// frame of largest curvature among the cuts that keep the number of clusters at its minimum
/// (a range of m frames needs ceil(m / max_len)) and both parts at least `min_len` long, or at
/// the allowed cut nearest its middle where the centroid does not turn. This bounds the work
/// of one cluster's PCA, O(N m^2 + m^3), so that an encode costs O(F) however long the
/// sequence. `max_len` below `2 * min_len` is raised to it (a cluster of fewer frames cannot be
/// split in two).
pub fn segment_bounded(curv: &[f64], k: usize, min_len: usize, max_len: usize) -> Vec<Range<usize>> {
    let min_len = min_len.max(1);
    let max_len = max_len.max(2 * min_len);
    let parts = |len: usize| len.div_ceil(max_len);
    let mut out = Vec::new();
    let mut todo: Vec<Range<usize>> = segment(curv, k, min_len);
    todo.reverse();
    while let Some(r) = todo.pop() {
        if r.len() <= max_len {
            out.push(r);
            continue;
        }
        let need = parts(r.len());
        let allowed: Vec<usize> =
            (r.start + min_len..=r.end - min_len).filter(|&i| parts(i - r.start) + parts(r.end - i) == need).collect();
        let mid = r.start + r.len() / 2;
        let nearest_mid = allowed.iter().copied().min_by_key(|&i| (i.abs_diff(mid), i)).unwrap_or(mid);
        // The earlier frame on ties.
        let cut = allowed
            .iter()
            .copied()
            .filter(|&i| curv[i] > 0.0)
            .max_by(|&a, &b| curv[a].total_cmp(&curv[b]).then(b.cmp(&a)))
            .unwrap_or(nearest_mid);
        todo.push(cut..r.end);
        todo.push(r.start..cut);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A path of straight legs joined at known corners, with uneven speed along each leg.
    fn polyline(corners: &[[f64; 3]], per_leg: usize) -> Vec<[f64; 3]> {
        let mut out = Vec::new();
        for w in corners.windows(2) {
            for s in 0..per_leg {
                let t = s as f64 / per_leg as f64;
                let t = t + 0.1 * (t * 3.0).sin() * t * (1.0 - t); // uneven but monotone speed
                out.push(std::array::from_fn(|a| w[0][a] + t * (w[1][a] - w[0][a])));
            }
        }
        out.push(*corners.last().unwrap());
        out
    }

    #[test]
    fn finds_known_corners() {
        let corners = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [1.0, 1.0, 1.0], [0.0, 1.0, 1.0]];
        let path = polyline(&corners, 20);
        let k = curvature(&path);
        let clusters = segment(&k, 4, 5);
        let starts: Vec<usize> = clusters.iter().map(|r| r.start).collect();
        assert_eq!(starts, vec![0, 20, 40, 60]);
        assert_eq!(clusters.last().unwrap().end, path.len());
    }

    #[test]
    fn suppresses_bunched_maxima_and_respects_k() {
        let mut k = vec![0.0; 100];
        // A burst of high curvature at 60..66 (the dance caveat) and a lower peak at 30.
        for (i, v) in [(60, 9.0), (61, 8.0), (62, 8.5), (64, 7.0), (66, 7.5), (30, 5.0)] {
            k[i] = v;
        }
        let c = segment(&k, 3, 10);
        let starts: Vec<usize> = c.iter().map(|r| r.start).collect();
        assert_eq!(starts, vec![0, 30, 60]);
        assert!(c.iter().all(|r| r.len() >= 10));
        assert_eq!(segment(&k, 1, 10), vec![0..100]);
        // Too short for any boundary.
        assert_eq!(segment(&k[..15], 4, 10), vec![0..15]);
    }

    #[test]
    fn bounded_segments_cover_in_order_within_bounds() {
        // A wavy path: curvature everywhere, maxima at irregular frames.
        let path: Vec<[f64; 3]> = (0..1000).map(|i| {
            let t = i as f64 * 0.05;
            [t.sin() + 0.3 * (2.7 * t).cos(), t.cos(), 0.1 * t]
        }).collect();
        let k = curvature(&path);
        for (kk, min_len, max_len) in [(1, 10, 100), (3, 10, 64), (1, 1, 7), (8, 50, 120), (1, 10, 5000)] {
            let c = segment_bounded(&k, kk, min_len, max_len);
            assert_eq!(c[0].start, 0);
            assert_eq!(c.last().unwrap().end, 1000);
            for w in c.windows(2) {
                assert_eq!(w[0].end, w[1].start);
            }
            let max_len = max_len.max(2 * min_len);
            assert!(c.iter().all(|r| r.len() <= max_len && r.len() >= min_len), "{kk} {min_len} {max_len}: {c:?}");
            if kk == 1 {
                assert_eq!(c.len(), 1000usize.div_ceil(max_len), "{min_len} {max_len}: as few clusters as the bound allows");
            }
        }
        // Short sequences keep what segment chooses.
        assert_eq!(segment_bounded(&k[..200], 1, 10, 256), vec![0..200]);
        // A still centroid is split in the middle.
        assert_eq!(segment_bounded(&[0.0; 100], 1, 10, 60), vec![0..50, 50..100]);
    }

    #[test]
    fn still_centroid_gives_zero_curvature() {
        let path = vec![[0.5, 0.5, 0.5]; 10];
        assert!(curvature(&path).iter().all(|&x| x == 0.0));
        assert_eq!(curvature(&path[..1]), vec![0.0]);
    }
}
