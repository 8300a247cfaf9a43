//! Step 1 of a candidate, per cluster: rotation, trajectories and trajectory PCA (`pca.rs`),
//! and the two figures every cluster contributes to the stream's global parameters: its largest
//! PCA coefficient (the step is the largest of all over 2^q) and its largest weighted transform
//! coefficient (the stream's level count).
//!
//! The figures need every cluster before any cluster can be built, so a cluster is analysed
//! twice unless its analysis is kept: see [`Analyses`] for what is kept.

use super::{par_map, Context};
use crate::error::Error;
use crate::pca;
use crate::speck;
use nalgebra::DMatrix;
use std::ops::Range;
use std::sync::Arc;

/// A cluster's motion in its own frame: what its truth and side info need (no PCA).
pub(super) struct Motion {
    pub range: Range<usize>,
    pub rotation: pca::Rotation,
    /// Rotated trajectories minus their exact mean trajectories, by group
    /// (`pca::trajectories_into`; joint: one 3m x N matrix), f32.
    pub centred: [DMatrix<f32>; 3],
    /// Exact mean trajectories, per axis.
    pub means: [Vec<f64>; 3],
}

/// A cluster's motion and its principal trajectories.
pub(super) struct Analysis {
    pub motion: Motion,
    /// Principal trajectories of every group (all candidates; callers keep the first p).
    pub bases: [DMatrix<f64>; 3],
    /// RMS over vertices of every candidate coefficient row, per group.
    pub rms: [Vec<f64>; 3],
}

/// Analyses kept between the builds of one encode while their matrices fit this many bytes
/// (an encode under a budget builds 10-20 candidates; the PCAs were 35 % of its time). A file
/// of one cluster keeps its analysis whatever its size: it is in memory for the build anyway.
/// A single build of several clusters (no budget) keeps none, so that memory does not grow
/// with the number of frames.
const KEEP_BYTES: usize = 256 << 20;

/// Every cluster's figures for one cluster count, and the analyses kept.
pub(super) struct Analyses {
    pub k: usize,
    pub ranges: Vec<Range<usize>>,
    pub max_coef: f64,
    /// Largest |transform coefficient x band weight|, estimated with the unquantized bases of
    /// the components that can reach the top plane.
    pub max_weighted: f64,
    kept: Vec<std::sync::Mutex<Option<Arc<Analysis>>>>,
    keep: bool,
    /// The encode builds once: [`Analyses::get`] hands each kept analysis over.
    once: bool,
}

impl Analyses {
    /// The quantization step at q.
    pub fn step(&self, ctx: &Context) -> f64 {
        let q = ctx.quant_bits as i32;
        if self.max_coef > 0.0 { self.max_coef / f64::powi(2.0, q) } else { ctx.scan.bbox_diagonal.max(1.0) * 1e-9 }
    }

    /// The number of bit-plane levels the stream will have at q: the bit length of the largest
    /// weighted coefficient. It exceeds q + 1 by the transform's largest band weight (4 lifting
    /// levels: 19 levels at q = 16 on cow; 6 levels: 22). The level search and the side info's
    /// design follow it, so that deep transforms can be designed for their last levels (with
    /// q + 1 assumed instead, 6 lifting levels found no design that fit a budget).
    pub fn levels(&self, ctx: &Context) -> i32 {
        speck::bit_len((self.max_weighted / self.step(ctx)).round().min(f64::from(u32::MAX)) as u32) as i32
    }

    /// Whether the analyses are kept (and so, by the same rule, the clusters' truths).
    pub fn keeps(&self) -> bool {
        self.keep
    }

    /// The kept analysis of cluster `i`, if any; handed over (no longer kept) in an encode
    /// that builds once, so that its build can reuse its matrices.
    fn kept(&self, i: usize, hand_over: bool) -> Option<Arc<Analysis>> {
        let mut slot = self.kept.get(i)?.lock().unwrap_or_else(|e| e.into_inner());
        if hand_over && self.once { slot.take() } else { slot.clone() }
    }

    /// Cluster `i`'s analysis: the kept one, or analysed again from its frames.
    pub fn get(&self, ctx: &Context, i: usize) -> Result<Arc<Analysis>, Error> {
        if let Some(a) = self.kept(i, true) {
            return Ok(a);
        }
        Ok(Arc::new(analyse_cluster(ctx, motion(ctx, self.ranges[i].clone())?).0))
    }

    /// Cluster `i`'s motion: the kept analysis's, or read again (cheap: no PCA).
    pub fn motion(&self, ctx: &Context, i: usize) -> Result<MotionRef, Error> {
        if let Some(a) = self.kept(i, false) {
            return Ok(MotionRef::Kept(a));
        }
        Ok(MotionRef::Read(motion(ctx, self.ranges[i].clone())?))
    }
}

/// A cluster's motion, borrowed from a kept analysis or read for the occasion (one at a time
/// per worker: the size difference does not matter).
#[allow(clippy::large_enum_variant)]
pub(super) enum MotionRef {
    Kept(Arc<Analysis>),
    Read(Motion),
}

impl std::ops::Deref for MotionRef {
    type Target = Motion;
    fn deref(&self) -> &Motion {
        match self {
            MotionRef::Kept(a) => &a.motion,
            MotionRef::Read(m) => m,
        }
    }
}

/// The analyses for `k` clusters (the last result is kept in the context: every candidate of
/// a search shares them).
pub(super) fn analyse(ctx: &Context, k: usize) -> Result<Arc<Analyses>, Error> {
    if let Some(a) = ctx.analysed.lock().unwrap_or_else(|e| e.into_inner()).as_ref().filter(|a| a.k == k) {
        return Ok(a.clone());
    }
    let ranges = ctx.ranges(k);
    let n = ctx.src.vertex_count();
    // The f32 trajectories and the f64 (3m)^2 basis of each cluster.
    let bytes: usize = ranges.iter().map(|r| 4 * 3 * r.len() * n + 8 * 9 * r.len() * r.len()).sum();
    let keep = ranges.len() == 1 || (ctx.searches && bytes <= KEEP_BYTES);
    let results = par_map(ctx.threads, ranges.len(), |i| -> Result<_, Error> {
        let (a, max_coef, max_weighted) = analyse_cluster(ctx, motion(ctx, ranges[i].clone())?);
        Ok((keep.then(|| Arc::new(a)), max_coef, max_weighted))
    })?;
    let (mut max_coef, mut max_weighted) = (0.0f64, 0.0f64);
    let mut kept = Vec::with_capacity(results.len());
    for (a, c, w) in results {
        max_coef = max_coef.max(c);
        max_weighted = max_weighted.max(w);
        kept.push(std::sync::Mutex::new(a));
    }
    let a = Arc::new(Analyses { k, ranges, max_coef, max_weighted, kept, keep, once: !ctx.searches });
    *ctx.analysed.lock().unwrap_or_else(|e| e.into_inner()) = Some(a.clone());
    Ok(a)
}

/// Frames read from the source at once while a cluster's motion is made (at least one): small
/// beside the cluster's trajectories, which are written as the frames arrive.
const READ_BYTES: usize = 1 << 20;

/// Reads a cluster's frames and puts them in its own frame (eq. 10) as trajectories (eq. 9),
/// centred on their mean trajectories. The frames are read once, a block at a time, into the
/// trajectories; the rotation, which needs their sum, is applied in place after the last.
fn motion(ctx: &Context, range: Range<usize>) -> Result<Motion, Error> {
    let n = ctx.src.vertex_count();
    let m = range.len();
    let block = (READ_BYTES / (12 * n.max(1))).max(1);
    let mut sum = vec![[0.0f64; 3]; n];
    let mut centred = pca::grouped_zeros(m, n, ctx.joint);
    for s in range.clone().step_by(block) {
        let frames = ctx.src.read(s..(s + block).min(range.end))?;
        pca::add_frames(&mut sum, &frames);
        pca::trajectories_into(&mut centred, &frames, s - range.start, ctx.joint);
    }
    // The decoder gets U_k as f32: rotate with exactly that.
    let rotation = pca::rotation_of_sum(sum, m).map(|row| row.map(|x| x as f32 as f64));
    pca::rotate_trajectories(&mut centred, &rotation, ctx.joint);
    let means = pca::grouped_means(&centred, ctx.joint);
    pca::centre_in_place(&mut centred, &means, ctx.joint);
    Ok(Motion { range, rotation, centred, means })
}

/// The PCA of one cluster, its largest coefficient and its largest weighted coefficient.
fn analyse_cluster(ctx: &Context, motion: Motion) -> (Analysis, f64, f64) {
    let n = ctx.src.vertex_count();
    let groups = &motion.centred;
    let mut max_coef = 0.0f64;
    let mut bases: [DMatrix<f64>; 3] = Default::default();
    let mut rms: [Vec<f64>; 3] = Default::default();
    for g in 0..3 {
        let gram = pca::gram(&groups[g]);
        let (basis, eigenvalues) = {
            let _one = ctx.solving.lock().unwrap_or_else(|e| e.into_inner());
            pca::principal_of_gram(gram, n)
        };
        max_coef = max_coef.max(pca::max_abs_projection(&basis, &groups[g]));
        rms[g] = eigenvalues.iter().map(|l| (l / n as f64).sqrt()).collect();
        bases[g] = basis;
    }
    // The components that can reach the top plane, through the transform.
    let top: [DMatrix<f64>; 3] = std::array::from_fn(|g| {
        let p = rms[g].iter().take(32.min(bases[g].ncols())).take_while(|&&r| r > 0.0 && r >= rms[g][0] / 64.0).count();
        bases[g].columns(0, p).clone_owned()
    });
    let (x, c) = signals(top.each_ref(), groups, n);
    let mut max_weighted = 0.0f64;
    if c > 0 {
        for (b, band) in ctx.spatial.forward(x, c).iter().enumerate() {
            let w = ctx.weights[b] as f64;
            max_weighted = band.iter().fold(max_weighted, |m, &y| m.max((y * w).abs()));
        }
    }
    (Analysis { motion, bases, rms }, max_coef, max_weighted)
}

/// The PCA coefficients of `centred` on `bases` (per group), N x c vertex-major with c the
/// total column count (`x[v * c + j]`, group 0's components first), and c.
pub(super) fn signals(bases: [&DMatrix<f64>; 3], centred: &[DMatrix<f32>; 3], n: usize) -> (Vec<f64>, usize) {
    let c: usize = bases.iter().map(|b| b.ncols()).sum();
    let mut x = vec![0.0f64; n * c];
    let mut col0 = 0;
    for g in 0..3 {
        pca::project_into(bases[g], &centred[g], &mut x, c, col0);
        col0 += bases[g].ncols();
    }
    (x, c)
}
