//! The spatial stage, as both sides see it: which transform, its bands, and the channel layout
//! CSPECK codes (derivable from the base layer, no side bits).
//!
//! Signals are the c = p_x + p_y + p_z PCA coefficient rows of a cluster, stored vertex-major
//! (`x[v * c + j]`) so the graph operators work on contiguous rows. The transform turns them
//! into bands; band b holds `band_lens()[b]` positions, each with c values (`band[k * c + j]`),
//! positions in the locality order of `graph::cuthill_mckee`, so that SPECK's interval sets
//! group mesh neighbours. A channel is one (band, signal) vector.

use crate::config::SgwtConfig;
use crate::container::TransformSpec;
use crate::graph::{self, Laplacian};
use crate::lifting::{Lifting, Predict};
use crate::sgwt::{Sgwt, SgwtParams};

/// The transform with everything it precomputes from connectivity.
pub(crate) enum Spatial {
    None { order: Vec<u32> },
    Sgwt { lap: Laplacian, sgwt: Box<Sgwt>, order: Vec<u32> },
    Lifting(Lifting),
}

impl Spatial {
    /// Builds the transform. For SGWT the spec's lambda_max is used as given (the decoder
    /// never recomputes it): the encoder first calls [`sgwt_lambda_max`].
    pub fn new(spec: &TransformSpec, n: usize, faces: &[[u32; 3]]) -> Result<Self, crate::ConfigError> {
        // One graph for the locality order and the transform.
        let lap = Laplacian::from_faces(n, faces);
        let order = graph::cuthill_mckee(&lap);
        Ok(match *spec {
            TransformSpec::None => Spatial::None { order },
            TransformSpec::Sgwt { scales, order: m, dual_order, k, lambda_max } => {
                let params = SgwtParams::from(SgwtConfig { scales, k, order: m, dual_order });
                let sgwt = Sgwt::new(lambda_max, &params)?;
                Spatial::Sgwt { lap, sgwt: Box::new(sgwt), order }
            }
            TransformSpec::Lifting { levels, staged } => {
                let predict = if staged { Predict::Staged } else { Predict::Even };
                Spatial::Lifting(Lifting::new(&lap, &order, levels as usize, predict))
            }
        })
    }

    pub fn band_lens(&self) -> Vec<usize> {
        match self {
            Spatial::None { order } => vec![order.len()],
            Spatial::Sgwt { sgwt, order, .. } => vec![order.len(); sgwt.band_count()],
            Spatial::Lifting(l) => l.band_lens(),
        }
    }

    pub fn bands(&self) -> usize {
        self.band_lens().len()
    }

    /// RMS synthesis gain of every band (how much signal error a unit coefficient error makes).
    pub fn gains(&self) -> Vec<f64> {
        match self {
            Spatial::None { .. } => vec![1.0],
            Spatial::Sgwt { sgwt, .. } => (0..sgwt.band_count()).map(|b| sgwt.band_synthesis_gain(b).rms).collect(),
            Spatial::Lifting(l) => l.band_gains(16),
        }
    }

    /// Analysis of c signals (vertex-major) into bands (position-major, see module docs).
    /// The signals are taken by value: the lifting scheme works in place, so the encoder
    /// holds the signals and the bands, not a copy as well.
    pub fn forward(&self, mut x: Vec<f64>, c: usize) -> Vec<Vec<f64>> {
        match self {
            Spatial::None { order } => vec![gather(&x, order, c)],
            Spatial::Sgwt { lap, sgwt, order } => sgwt.forward(lap, &x, c).iter().map(|b| gather(b, order, c)).collect(),
            Spatial::Lifting(l) => {
                l.forward(&mut x, c);
                (0..l.band_lens().len()).map(|b| gather(&x, l.band(b), c)).collect()
            }
        }
    }

    /// Synthesis; missing bands (`None`) count as zero. Returns c signals vertex-major.
    pub fn inverse(&self, bands: &[Option<Vec<f64>>], n: usize, c: usize) -> Vec<f64> {
        match self {
            Spatial::None { order } => {
                let mut x = vec![0.0; n * c];
                if let Some(Some(b)) = bands.first() {
                    scatter(b, order, c, &mut x);
                }
                x
            }
            Spatial::Sgwt { lap, sgwt, order } => {
                let vm: Vec<Option<Vec<f64>>> = bands
                    .iter()
                    .map(|b| {
                        b.as_ref().map(|b| {
                            let mut x = vec![0.0; n * c];
                            scatter(b, order, c, &mut x);
                            x
                        })
                    })
                    .collect();
                let refs: Vec<Option<&[f64]>> = vm.iter().map(|b| b.as_deref()).collect();
                sgwt.inverse(lap, &refs, c)
            }
            Spatial::Lifting(l) => {
                let mut x = vec![0.0; n * c];
                for (b, band) in bands.iter().enumerate() {
                    if let Some(band) = band {
                        scatter(band, l.band(b), c, &mut x);
                    }
                }
                l.inverse(&mut x, c);
                x
            }
        }
    }
}

/// The largest eigenvalue bound the encoder stores for SGWT (sgwt.md: Lanczos + residual, x1.01).
pub(crate) fn sgwt_lambda_max(n: usize, faces: &[[u32; 3]]) -> f64 {
    graph::lambda_max_bound(&Laplacian::from_faces(n, faces))
}

fn gather(x: &[f64], ids: &[u32], c: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(ids.len() * c);
    for &v in ids {
        out.extend_from_slice(&x[v as usize * c..(v as usize + 1) * c]);
    }
    out
}

fn scatter(band: &[f64], ids: &[u32], c: usize, x: &mut [f64]) {
    for (k, &v) in ids.iter().enumerate() {
        if let (Some(dst), Some(src)) = (x.get_mut(v as usize * c..(v as usize + 1) * c), band.get(k * c..(k + 1) * c)) {
            dst.copy_from_slice(src);
        }
    }
}

/// Which bands each of `groups` CSPECK streams holds (1 <= groups <= bands): the finest
/// `groups - 1` bands one per stream, the coarser ones together in stream 0. One stream is the
/// paper's; one per band lets a client fetch coarse bands first; two let a decoder run the
/// finest band (about half of the bits) on a core of its own.
pub(crate) fn group_bands(groups: usize, bands: usize) -> Vec<Vec<usize>> {
    let split = (bands + 1).saturating_sub(groups.max(1)).max(1).min(bands);
    std::iter::once((0..split).collect()).chain((split..bands).map(|b| vec![b])).collect()
}

/// The channels of each of a cluster's CSPECK streams, as `(band, signal)`, for `groups` band
/// groups ([`group_bands`]) each split into `split` streams by signal (format 2.6): stream `s`
/// holds band group `s / split` and, of the cluster's `c` signals, those `j` with
/// `j % split == s % split`; within a stream, band by band, signals in order. `split = 1` is
/// every earlier version's layout (a band's signals one after another).
///
/// Split by residue, not by range, because the signals' work falls with their index (PCA
/// order): every stream of a group gets about the same share of every band, so the streams of
/// a group are balanced without the encoder sending where to cut. Measured on jump's full-quality
/// file (`docs/experiments.md`, 2026-12-25, "balanced streams"): its two streams' CSPECK work
/// 121 / 255 ms became 54 + 57 / 97 + 98 ms (smaller streams also stay in cache better), for
/// 0.09 % more bytes.
pub(crate) fn stream_channels(groups: usize, split: usize, bands: usize, c: usize) -> Vec<Vec<(usize, usize)>> {
    let split = split.max(1);
    group_bands(groups, bands)
        .into_iter()
        .flat_map(|bs| (0..split).map(move |r| bs.iter().flat_map(|&b| (r..c).step_by(split).map(move |j| (b, j))).collect()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::{group_bands, stream_channels};

    #[test]
    fn split_streams_cover_every_channel_once_in_band_then_signal_order() {
        assert_eq!(stream_channels(1, 1, 2, 2), vec![vec![(0, 0), (0, 1), (1, 0), (1, 1)]]);
        assert_eq!(
            stream_channels(2, 2, 3, 3),
            vec![vec![(0, 0), (0, 2), (1, 0), (1, 2)], vec![(0, 1), (1, 1)], vec![(2, 0), (2, 2)], vec![(2, 1)]]
        );
        for (groups, split, bands, c) in [(1, 1, 4, 5), (2, 2, 4, 5), (3, 4, 4, 9), (2, 8, 2, 3)] {
            let s = stream_channels(groups, split, bands, c);
            assert_eq!(s.len(), groups * split);
            let mut all: Vec<(usize, usize)> = s.concat();
            all.sort();
            assert_eq!(all, (0..bands).flat_map(|b| (0..c).map(move |j| (b, j))).collect::<Vec<_>>());
            // A stream's channels of one band are consecutive and in signal order, stride `split`.
            for ch in &s {
                assert!(ch.windows(2).all(|w| w[0].0 < w[1].0 || (w[0].0 == w[1].0 && w[1].1 == w[0].1 + split)));
            }
        }
    }

    #[test]
    fn band_groups_cover_every_band_once_finest_alone() {
        assert_eq!(group_bands(1, 5), vec![vec![0, 1, 2, 3, 4]]);
        assert_eq!(group_bands(2, 5), vec![vec![0, 1, 2, 3], vec![4]]);
        assert_eq!(group_bands(5, 5), vec![vec![0], vec![1], vec![2], vec![3], vec![4]]);
        assert_eq!(group_bands(1, 1), vec![vec![0]]);
        for bands in 1..8 {
            for groups in 1..=bands {
                let g = group_bands(groups, bands);
                assert_eq!(g.len(), groups);
                assert_eq!(g.concat(), (0..bands).collect::<Vec<_>>());
            }
        }
    }
}
