//! The KG error a decoder shows after each chunk, measured with the decoder's own model
//! (`model::Model`), one cluster at a time.
//!
//! KG is additive over clusters: its numerator is a sum of squared errors over frames, its
//! denominator the whole sequence's centred energy. So each cluster is replayed on its own,
//! while its truth is in memory, and the file's KG after any chunk is the sum of every
//! cluster's latest squared error (summed in cluster order, as one replay of the whole file
//! would) over the denominator.

use super::build::Truth;
use crate::container::{ChunkRecord, ClusterRecord, Header};
use crate::model::{ClusterState, KeyCoefs, Model};
use crate::error::{Error, FormatError};
use nalgebra::DMatrix;
use std::sync::Arc;

/// The decoder's model of one cluster fed with that cluster's chunks in order.
pub(super) struct ClusterReplay<'t> {
    model: Model,
    truth: &'t Truth,
    /// The basis B and B^T t, per group, for the basis they were computed with.
    cached: Option<(Groups, Groups)>,
    /// The squared error, `None` once a chunk has changed the cluster.
    err: Option<f64>,
}

type Groups = [DMatrix<f64>; 3];

/// A [`ClusterReplay`] before a chunk, to try several cuts of it.
pub(super) struct Snapshot {
    state: ClusterState,
    err: Option<f64>,
}

impl<'t> ClusterReplay<'t> {
    /// `header` is the file's (its level count decides where the cluster's planes start); a
    /// predicted cluster comes with its key's final coefficients (the decoder truncates them to
    /// the cluster's planes: `predict.rs`; the weights come with its first chunk).
    pub fn new(
        header: &Header,
        spatial: &Arc<crate::transform::Spatial>,
        (record, side): (&ClusterRecord, &[u8]),
        key: Option<Arc<KeyCoefs>>,
        truth: &'t Truth,
    ) -> Result<ClusterReplay<'t>, Error> {
        let keys = [key.as_ref().map(|_| 0)];
        let model = Model::from_parts(header.clone(), Vec::new(), spatial.clone(), &[*record], &[side.to_vec()], &keys, key)?;
        Ok(ClusterReplay { model, truth, cached: None, err: None })
    }

    /// Applies the cluster's next chunk (or its first bytes: a cut chunk); `rec.cluster` is not
    /// looked at.
    pub fn apply(&mut self, rec: &ChunkRecord, data: &[u8]) -> Result<(), Error> {
        let mut rec = *rec;
        rec.cluster = 0;
        rec.len = data.len() as u32;
        self.model.apply(&rec, data).map_err(FormatError::from)?;
        self.err = None;
        Ok(())
    }

    pub fn snapshot(&self) -> Snapshot {
        Snapshot { state: self.model.clusters[0].clone(), err: self.err }
    }

    pub fn restore(&mut self, s: &Snapshot) {
        self.model.clusters[0] = s.state.clone();
        self.err = s.err;
    }

    /// The squared error of the cluster's reconstruction, computed without reconstructing it.
    ///
    /// Per group, with t the centred trajectories, B the decoder's current basis (its columns
    /// orthonormal, or zero where not received) and s' its coefficients (p x N):
    /// ||t - B s'||^2 = ||t||^2 - 2 <B^T t, s'> + sum_j ||B_j||^2 ||s'_j||^2 (U_k is a rotation).
    /// B^T t changes only when columns arrive or refine, so it is kept until they do.
    pub fn error(&mut self) -> f64 {
        if let Some(e) = self.err {
            return e;
        }
        let e = self.compute();
        self.err = Some(e);
        e
    }

    fn compute(&mut self) -> f64 {
        let truth = self.truth;
        let Some(bases) = self.model.bases(0) else { return 0.0 };
        if !matches!(&self.cached, Some((b, _)) if b == bases) {
            // The old projection goes first (c x N each).
            self.cached = None;
            let g = std::array::from_fn(|a| crate::pca::project(&bases[a], &truth.centred[a]));
            self.cached = Some((bases.clone(), g));
        }
        let Some((bases, g)) = &self.cached else { return 0.0 };
        let n = truth.centred[0].ncols();
        let p: [usize; 3] = std::array::from_fn(|a| bases[a].ncols());
        // Channel j is component i of group a: groups[j] = (a, i).
        let groups: Vec<(usize, usize)> = (0..3).flat_map(|a| (0..p[a]).map(move |i| (a, i))).collect();
        let c = groups.len();
        // Per channel, summed over the vertices in order: <(B^T t)_j, s'_j> and ||s'_j||^2.
        let (mut cross, mut energy) = (vec![0.0; c], vec![0.0; c]);
        self.model.for_signal_blocks(0, SIGNAL_BLOCK, |j0, x| {
            let w = x.len() / n.max(1);
            for (v, sv) in x.chunks_exact(w.max(1)).enumerate() {
                for (jj, &s) in sv.iter().enumerate() {
                    let (a, i) = groups[j0 + jj];
                    cross[j0 + jj] += g[a].as_slice()[v * p[a] + i] * s;
                    energy[j0 + jj] += s * s;
                }
            }
        });
        let mut total = 0.0;
        let mut col0 = 0;
        for a in 0..3 {
            let cross: f64 = cross[col0..col0 + p[a]].iter().sum();
            let energy: f64 = energy[col0..col0 + p[a]].iter().enumerate().map(|(j, e)| bases[a].column(j).norm_squared() * e).sum();
            total += truth.norm2[a] - 2.0 * cross + energy;
            col0 += p[a];
        }
        total.max(0.0)
    }
}

/// Channels per block of the replay's signals (`Model::for_signal_blocks`).
const SIGNAL_BLOCK: usize = 64;

/// The KG error (percent) of a reconstruction whose clusters have the squared errors
/// `errors`, summed in cluster order (as one replay of the whole file sums them).
pub(super) fn kg(errors: &[f64], dev2: f64) -> f64 {
    100.0 * (errors.iter().fold(0.0, |t, e| t + e) / dev2).sqrt()
}

/// The squared error of a cluster before its first chunk and after each of `chunks` (its
/// chunks in file order).
pub(super) fn errors<'a>(
    replay: &mut ClusterReplay<'_>,
    chunks: impl IntoIterator<Item = (&'a ChunkRecord, &'a [u8])>,
) -> Result<(f64, Vec<f64>), Error> {
    let before = replay.error();
    let mut after = Vec::new();
    for (rec, data) in chunks {
        replay.apply(rec, data)?;
        after.push(replay.error());
    }
    Ok((before, after))
}
