//! The decoder's model of a stream: everything derived from the base layer, the coefficient
//! state of every (cluster, stream), and reconstruction (the encoder's pipeline inverted:
//! CSPECK -> dequantize -> inverse spatial transform -> t_i = B s_i + t_a -> V = U_k^T V').
//! The encoder runs the same model over its own chunks to measure the KG error after each one.

#![deny(clippy::unwrap_used, clippy::expect_used)]

use crate::config::Limits;
use crate::container::{self, BaseLayer, ChunkRecord, ClusterRecord, Header};
use crate::error::{Error, FormatError};
use crate::pca::Rotation;
use crate::side;
use crate::speck::{self, PlaneStatus};
use crate::transform::{group_bands, stream_channels, Spatial};
use crate::attributes::{self, Attributes};
use crate::{connectivity, pca, plain, predict};
use nalgebra::DMatrix;
use std::borrow::Cow;
use std::sync::{Arc, OnceLock};

/// `available_parallelism`, asked once: on Linux each call reads the cgroup files (tens of
/// microseconds, most of a small file's decode: `apply_all` runs once per fed chunk).
pub(crate) fn cores() -> usize {
    static CORES: OnceLock<usize> = OnceLock::new();
    *CORES.get_or_init(|| std::thread::available_parallelism().map_or(1, |t| t.get()))
}

/// Chunk bytes from which [`Model::apply_all`] spreads its streams over threads.
const PARALLEL_BYTES: usize = 16 << 10;

/// Channels per block of [`Model::signals`] (N x 32 f64: 4 MB for 16k vertices).
const SIGNAL_BLOCK: usize = 32;

/// Why a chunk could not be applied.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ChunkProblem {
    /// Its bytes do not match the index checksum.
    Checksum,
    /// An earlier level of the same (cluster, group) has not been applied yet.
    OutOfOrder,
    /// The (cluster, group) stream already ended (a truncated chunk came before).
    Ended,
    /// The chunk's data is inconsistent with the base layer.
    Corrupt,
}

// One per (cluster, stream): the size difference does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Clone)]
enum GroupState {
    Speck { dec: speck::Decoder, next_level: u8, ended: bool },
    Plain { coefs: Option<Vec<i32>> },
}

/// A chunk to apply: its id (index in the file's chunk list), record and verified bytes.
pub(crate) type Job<'a> = (usize, &'a ChunkRecord, &'a [u8]);

impl GroupState {
    fn is_next(&self, first: u8, rec: &ChunkRecord) -> bool {
        match self {
            GroupState::Speck { next_level, ended, .. } => !*ended && rec.level == first + *next_level,
            GroupState::Plain { coefs } => coefs.is_none(),
        }
    }
}

/// What one chunk changes: its (cluster, stream) state, and for stream 0 the
/// cluster's basis columns. Streams borrow disjoint parts of the model, so they can be applied
/// on separate threads ([`Model::apply_all`]).
struct Stream<'a> {
    state: &'a mut GroupState,
    /// Only stream 0's units carry columns; `None` for the other streams.
    columns: Option<&'a mut side::Columns>,
    /// A predicted cluster's prediction, for stream 0 (its first unit carries the weights).
    prediction: Option<&'a mut Pred>,
    channels: &'a [usize],
    first: u8,
}

impl Stream<'_> {
    fn apply(&mut self, rec: &ChunkRecord, data: &[u8]) -> Result<(), ChunkProblem> {
        match &mut *self.state {
            GroupState::Speck { dec, next_level, ended } => {
                if *ended {
                    return Err(ChunkProblem::Ended);
                }
                if rec.level != self.first + *next_level {
                    return Err(ChunkProblem::OutOfOrder);
                }
                for (u, unit) in container::split_units(data, rec.span).into_iter().enumerate() {
                    // A damaged first unit rejects the chunk untouched; a later one (a cut in
                    // a merged chunk) ends the stream after what was applied.
                    let weights = if *next_level == 0 { self.prediction.as_deref_mut() } else { None };
                    let Some(plane) = take_columns(unit, self.columns.as_deref_mut(), weights) else {
                        if u == 0 {
                            return Err(ChunkProblem::Corrupt);
                        }
                        *ended = true;
                        break;
                    };
                    match dec.decode_plane(plane) {
                        Ok(PlaneStatus::Complete) => {}
                        Ok(PlaneStatus::Cut) => *ended = true,
                        Err(_) => return Err(ChunkProblem::Corrupt),
                    }
                    *next_level += 1;
                    if *ended {
                        break;
                    }
                }
            }
            GroupState::Plain { coefs } => {
                if coefs.is_some() {
                    return Err(ChunkProblem::Ended);
                }
                let mut columns = self.columns.as_deref().cloned();
                let plane = take_columns(data, columns.as_mut(), None).ok_or(ChunkProblem::Corrupt)?;
                *coefs = Some(plain::decode(plane, self.channels).ok_or(ChunkProblem::Corrupt)?);
                if let (Some(mine), Some(new)) = (self.columns.as_deref_mut(), columns) {
                    *mine = new;
                }
            }
        }
        Ok(())
    }
}

/// Group g's `rows[g]` coefficients, N of each, as views of the vertex-major N x c' signals
/// of [`Model::signals`] (c' = the rows summed: group 0's, then 1's, then 2's).
fn coef_views(x: &[f32], rows: [usize; 3], n: usize) -> [pca::Coefs<'_, f32>; 3] {
    let c: usize = rows.iter().sum();
    let starts = [0, rows[0], rows[0] + rows[1]];
    std::array::from_fn(|g| pca::Coefs::from_slice_with_strides(x.get(starts[g]..).unwrap_or(&[]), rows[g], n, 1, c))
}

#[derive(Clone)]
pub(crate) struct ClusterState {
    pub rec: ClusterRecord,
    rotation: Rotation,
    means: [Vec<f64>; 3],
    /// The basis columns received so far (at the precision received so far).
    columns: side::Columns,
    /// Channel lengths of every group, in coding order.
    channels: Vec<Vec<usize>>,
    groups: Vec<GroupState>,
    first_level: u8,
    /// A chunk changed the cluster since `ProgressiveDecoder::frames` last synthesized it.
    pub dirty: bool,
    /// What synthesis needs, kept until a chunk changes the cluster: a player drawing one frame
    /// at a time then costs one frame's products, not an inverse transform per frame.
    synthesis: Option<Arc<Synthesis>>,
    /// Counts the chunks that changed the cluster (its own, or its key's).
    generation: u64,
    /// The last complete synthesis, kept when a chunk changes the cluster, with the generation
    /// it was made from (a refresh that began then), for a player that draws it while the next
    /// one is made ([`Model::refresh`]).
    shown: Option<(u64, Arc<Synthesis>)>,
    /// The next synthesis, made a block of signals at a time.
    refresh: Option<Box<Refreshing>>,
    /// How the cluster is predicted from its key (format 2.4, `predict.rs`).
    prediction: Option<Pred>,
}

/// A predicted cluster's key and weights.
#[derive(Clone)]
struct Pred {
    key: KeySource,
    /// The key's signals c_key and the cluster's c: W's shape.
    shape: (usize, usize),
    /// W, c_key x c, row-major, once the cluster's first unit of stream 0 brought it.
    weights: Option<Arc<Vec<f64>>>,
}

#[derive(Clone)]
enum KeySource {
    /// The key is this cluster of the model.
    Cluster(usize),
    /// The key's coefficients, given (the encoder replays one cluster at a time).
    Fixed(Arc<KeyCoefs>),
}

/// A key cluster's coefficient estimates per band (its c signals' channels of that band, one
/// after another), `None` for bands it has no plane of.
#[derive(Clone, Default)]
pub(crate) struct KeyCoefs {
    pub bands: Vec<Option<Vec<f64>>>,
    /// The key's signals c_key.
    pub signals: usize,
}

/// A cluster's bases and coefficient signals in f32, as synthesis takes them: only the
/// components whose basis column has arrived (the others contribute nothing).
struct Synthesis {
    /// rows x (group g's columns introduced) per group.
    bases: [DMatrix<f32>; 3],
    /// N x (the introduced columns summed), vertex-major (see [`Model::signals`]).
    coefs: Vec<f32>,
}

/// A synthesis being made a block of signals at a time ([`Model::refresh`]): the bases and the
/// block layout as they were when it began; each block's signals from the coefficients as they
/// are when it is made.
#[derive(Clone)]
struct Refreshing {
    /// The cluster's generation when it began.
    generation: u64,
    bases: [DMatrix<f32>; 3],
    /// N x (the bases' columns summed), vertex-major, the blocks before `next` filled in.
    coefs: Vec<f32>,
    blocks: Vec<SignalBlock>,
    next: usize,
}

/// What a step of [`ProgressiveDecoder::refresh`](crate::ProgressiveDecoder::refresh) did.
///
/// ```
/// use dms_core::{encode, synth, EncoderConfig, Limits, ProgressiveDecoder, Refresh};
/// let seq = synth::twisting_cylinder(10, 8, 24);
/// let file = encode(&seq, &EncoderConfig::default()).unwrap();
/// let mut d = ProgressiveDecoder::new(Limits::default());
/// d.feed(0, &file).unwrap();
/// let mut steps = 0;
/// while d.refresh(3).unwrap().unwrap() != Refresh::Current {
///     steps += 1; // Working, ..., then Made
/// }
/// assert!(steps >= 1);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Refresh {
    /// Nothing: the frames shown are the current state's.
    Current,
    /// It completed a synthesis, now the one shown (chunks that came while it was made may have
    /// changed the cluster since: the next step begins another).
    Made,
    /// It made one block of signals; more steps complete the synthesis.
    Working,
}

/// Signals `j0..j1` (within 0..c) of a cluster, at column `col` of the N x c' signals.
#[derive(Clone, Copy)]
struct SignalBlock {
    j0: usize,
    j1: usize,
    col: usize,
}

/// The [`SIGNAL_BLOCK`]-wide blocks of the introduced signals `present` (per group; no block
/// across two groups), and their count c'.
fn signal_blocks(present: &[std::ops::Range<usize>; 3]) -> (Vec<SignalBlock>, usize) {
    let mut blocks = Vec::new();
    let mut col = 0;
    for r in present {
        for j0 in r.clone().step_by(SIGNAL_BLOCK) {
            let j1 = (j0 + SIGNAL_BLOCK).min(r.end);
            blocks.push(SignalBlock { j0, j1, col });
            col += j1 - j0;
        }
    }
    (blocks, col)
}

/// Rounds block `b`'s signals (N x its width, vertex-major) into its columns of `x` (N x width).
fn put_block(x: &mut [f32], width: usize, b: SignalBlock, part: &[f64]) {
    let w = b.j1 - b.j0;
    for (row, from) in x.chunks_exact_mut(width).zip(part.chunks_exact(w)) {
        for (to, &v) in row[b.col..b.col + w].iter_mut().zip(from) {
            *to = v as f32;
        }
    }
}

/// Frames `frames` of cluster `cl` (within 0..its length) from `syn` into `out` (`frames.len()
/// * n` positions); nothing if they do not fit.
fn synthesize_frames(cl: &ClusterState, syn: &Synthesis, n: usize, joint: bool, frames: std::ops::Range<usize>, out: &mut [[f32; 3]]) {
    if frames.end > cl.rec.len as usize || out.len() < frames.len() * n {
        return;
    }
    let coefs = coef_views(&syn.coefs, syn.bases.each_ref().map(|b| b.ncols()), n);
    pca::synthesize_range(&syn.bases, &coefs, &cl.means, &cl.rotation, joint, frames, out);
}

impl ClusterState {
    /// The signals (indices within 0..c) whose basis column has arrived, per group: group g's
    /// first columns, in order. The others are zero in every reconstruction, so they are neither
    /// transformed nor multiplied: before the first chunk a frame is its mean trajectories.
    fn introduced_channels(&self) -> [std::ops::Range<usize>; 3] {
        let have = self.columns.introduced();
        let mut col0 = 0;
        std::array::from_fn(|g| {
            let pg = self.rec.components[g] as usize;
            let r = col0..col0 + have[g].min(pg);
            col0 += pg;
            r
        })
    }

    /// The basis columns of the introduced components in f32 (rows x introduced, per group), as
    /// synthesis takes them; `None` if the state is inconsistent (fewer columns than introduced,
    /// or means of another length than the cluster).
    fn introduced_bases(&mut self) -> Option<[DMatrix<f32>; 3]> {
        let introduced = self.introduced_channels().map(|r| r.len());
        let m = self.rec.len as usize;
        let all = self.columns.matrices();
        if (0..3).any(|g| all[g].ncols() < introduced[g] || self.means[g].len() != m) {
            return None;
        }
        Some(std::array::from_fn(|g| all[g].columns(0, introduced[g]).map(|v| v as f32)))
    }

    /// Marks the cluster changed by a chunk.
    fn touch(&mut self) {
        self.dirty = true;
        self.synthesis = None;
        self.generation += 1;
    }
}

/// A decoded base layer plus the coefficient state of every cluster.
pub(crate) struct Model {
    pub header: Header,
    pub faces: Vec<[u32; 3]>,
    /// The ATTR section, aligned with `faces` (`None` in a file without one).
    pub attributes: Option<Attributes>,
    pub clusters: Vec<ClusterState>,
    /// Shared with the encoder's per-cluster replays (built once per file, not per cluster).
    spatial: Arc<Spatial>,
    band_lens: Vec<usize>,
    weights: Vec<f64>,
}

impl Model {
    pub fn new(base: &BaseLayer, _limits: &Limits) -> Result<Model, Error> {
        let h = &base.header;
        let n = h.vertices as usize;
        let faces = connectivity::decode(&base.connectivity, n, h.triangles as usize)?;
        let attributes = match base.attributes.is_empty() {
            true => None,
            false => Some(attributes::decode(&base.attributes, n, &faces, container::PREAMBLE_LEN as u64)?),
        };
        let spatial = Spatial::new(&h.transform, n, &faces).map_err(|e| FormatError::invalid(0, e.0))?;
        let mut model = Model::from_parts(h.clone(), faces, Arc::new(spatial), &base.clusters, &base.side, &base.keys, None)?;
        model.attributes = attributes;
        Ok(model)
    }

    /// A model from its parts: the encoder replays one cluster at a time on the file's spatial
    /// transform (records' `start` fields are not used), a predicted one with its key's
    /// coefficients given as `key` (the values of `keys` are then not used).
    pub fn from_parts(
        header: Header,
        faces: Vec<[u32; 3]>,
        spatial: Arc<Spatial>,
        records: &[ClusterRecord],
        sides: &[Vec<u8>],
        keys: &[Option<u16>],
        key: Option<Arc<KeyCoefs>>,
    ) -> Result<Model, Error> {
        let h = &header;
        let band_lens = spatial.band_lens();
        let bands = band_lens.len();
        if h.weights.len() != bands {
            return Err(FormatError::invalid(0, format!("{} band weights for a {bands}-band transform", h.weights.len())).into());
        }
        let weights: Vec<f64> = h.weights.iter().map(|&w| w as f64).collect();
        let mut clusters = Vec::with_capacity(records.len());
        for (k, rec) in records.iter().enumerate() {
            let p = rec.components.map(usize::from);
            let blob = sides.get(k).map(Vec::as_slice).unwrap_or_default();
            let m = rec.len as usize;
            let (rotation, means) = side::decode_frame(blob, m, h.step, 0)?;
            let c: usize = p.iter().sum();
            let channels: Vec<Vec<usize>> = stream_channels(rec.groups as usize, rec.split as usize, bands, c)
                .iter()
                .map(|ch| ch.iter().map(|&(b, _)| band_lens.get(b).copied().unwrap_or(0)).collect())
                .collect();
            let groups = channels
                .iter()
                .map(|ch| {
                    match h.coder.bit_coder() {
                        None => GroupState::Plain { coefs: None },
                        Some(coder) => {
                            GroupState::Speck { dec: speck::Decoder::with_coder(ch, rec.planes, coder), next_level: 0, ended: false }
                        }
                    }
                })
                .collect();
            clusters.push(ClusterState {
                rec: *rec,
                rotation,
                means,
                columns: side::Columns::new(pca::group_rows(m, h.joint), p),
                channels,
                groups,
                first_level: h.levels - rec.planes,
                dirty: true,
                synthesis: None,
                generation: 0,
                shown: None,
                refresh: None,
                prediction: None,
            });
        }
        for (k, p) in keys.iter().enumerate() {
            let Some(p) = p else { continue };
            let (source, ck) = match &key {
                Some(fixed) => (KeySource::Fixed(fixed.clone()), fixed.signals),
                None => {
                    let key = *p as usize;
                    let valid = key < k && keys.get(key).is_some_and(Option::is_none);
                    let Some(rec) = records.get(key).filter(|_| valid && h.coder.is_embedded()) else {
                        return Err(FormatError::invalid(0, format!("cluster {k}: key {key} is not an earlier key cluster")).into());
                    };
                    (KeySource::Cluster(key), rec.components.iter().map(|&c| c as usize).sum())
                }
            };
            let Some(cl) = clusters.get_mut(k) else { continue };
            let c: usize = cl.rec.components.iter().map(|&c| c as usize).sum();
            cl.prediction = Some(Pred { key: source, shape: (ck, c), weights: None });
        }
        Ok(Model { header, faces, attributes: None, clusters, spatial, band_lens, weights })
    }

    /// Applies one chunk whose checksum has been verified.
    pub fn apply(&mut self, rec: &ChunkRecord, data: &[u8]) -> Result<(), ChunkProblem> {
        let mut stream = self.stream(rec).ok_or(ChunkProblem::Corrupt)?;
        stream.apply(rec, data)
    }

    /// Whether `rec` could be applied now (its predecessors are in).
    pub fn is_next(&self, rec: &ChunkRecord) -> bool {
        let Some(cl) = self.clusters.get(rec.cluster as usize) else { return false };
        cl.groups.get(rec.group as usize).is_some_and(|g| g.is_next(cl.first_level, rec))
    }

    /// Applies every job `(id, record, bytes)` (checksums verified) that comes next in its
    /// stream, each stream's in level order, and returns the outcome of each job tried, by id.
    /// Jobs that are not next (a predecessor is missing or was rejected) are not tried.
    ///
    /// The (cluster, stream) streams are independent, so they run on up to
    /// `available_parallelism` threads (one where that is unknown, as on wasm32, or when the
    /// jobs hold less than [`PARALLEL_BYTES`]): a cluster of a million coefficients has four
    /// streams of about equal work (`encode::build::Streams`), which keep two cores busy.
    pub fn apply_all(&mut self, jobs: &[Job<'_>]) -> Vec<(usize, Result<(), ChunkProblem>)> {
        let mut per_stream: Vec<(Stream<'_>, Vec<Job<'_>>)> = Vec::new();
        let mut by_cluster: Vec<Vec<Job<'_>>> = vec![Vec::new(); self.clusters.len()];
        for &job in jobs {
            if let Some(list) = by_cluster.get_mut(job.1.cluster as usize) {
                list.push(job);
            }
        }
        let touched: Vec<usize> = (0..by_cluster.len()).filter(|&k| by_cluster.get(k).is_some_and(|l| !l.is_empty())).collect();
        self.touch_dependents(&touched);
        for (cl, mine) in self.clusters.iter_mut().zip(by_cluster) {
            if mine.is_empty() {
                continue;
            }
            cl.touch();
            let mut columns = Some((&mut cl.columns, cl.prediction.as_mut()));
            for (g, (state, channels)) in cl.groups.iter_mut().zip(&cl.channels).enumerate() {
                let mut chain: Vec<_> = mine.iter().filter(|j| j.1.group as usize == g).copied().collect();
                chain.sort_by_key(|j| j.1.level);
                let (columns, prediction) = match if g == 0 { columns.take() } else { None } {
                    Some((c, p)) => (Some(c), p),
                    None => (None, None),
                };
                if !chain.is_empty() {
                    per_stream.push((Stream { state, columns, prediction, channels, first: cl.first_level }, chain));
                }
            }
        }

        let run = |work: &mut [(Stream<'_>, Vec<Job<'_>>)]| {
            let mut done = Vec::new();
            for (stream, chain) in work {
                for &(id, rec, data) in chain.iter() {
                    if stream.state.is_next(stream.first, rec) {
                        done.push((id, stream.apply(rec, data)));
                    }
                }
            }
            done
        };
        let mut out = Vec::new();
        // A thread costs tens of microseconds: below PARALLEL_BYTES the streams run here.
        let bytes: usize = per_stream.iter().flat_map(|(_, chain)| chain.iter().map(|j| j.2.len())).sum();
        let threads = if bytes < PARALLEL_BYTES { 1 } else { cores().min(per_stream.len()) };
        if threads <= 1 {
            out.extend(run(&mut per_stream));
        } else {
            // Balance the threads by bytes: largest stream first, onto the lightest thread.
            per_stream.sort_by_key(|(_, chain)| std::cmp::Reverse(chain.iter().map(|j| j.2.len()).sum::<usize>()));
            let mut bins: Vec<(usize, Vec<_>)> = (0..threads).map(|_| (0, Vec::new())).collect();
            for work in per_stream {
                let bytes: usize = work.1.iter().map(|j| j.2.len()).sum();
                if let Some(bin) = bins.iter_mut().min_by_key(|b| b.0) {
                    bin.0 += bytes;
                    bin.1.push(work);
                }
            }
            std::thread::scope(|s| {
                let mut bins = bins.into_iter();
                let mine = bins.next();
                let handles: Vec<_> = bins.map(|mut bin| s.spawn(move || run(&mut bin.1))).collect();
                if let Some(mut bin) = mine {
                    out.extend(run(&mut bin.1));
                }
                for h in handles {
                    // A panic in a worker is a bug: re-raise it here rather than lose the results.
                    out.extend(h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)));
                }
            });
        }
        out.sort_by_key(|r| r.0);
        out
    }

    /// Marks the clusters predicted from any of `keys` changed: their prediction reads the key.
    fn touch_dependents(&mut self, keys: &[usize]) {
        let mut is_key = vec![false; self.clusters.len()];
        for &k in keys {
            if let Some(x) = is_key.get_mut(k) {
                *x = true;
            }
        }
        for cl in &mut self.clusters {
            if cl.prediction.as_ref().is_some_and(|p| matches!(p.key, KeySource::Cluster(j) if is_key.get(j) == Some(&true))) {
                cl.touch();
            }
        }
    }

    fn stream(&mut self, rec: &ChunkRecord) -> Option<Stream<'_>> {
        self.touch_dependents(&[rec.cluster as usize]);
        let cl = self.clusters.get_mut(rec.cluster as usize)?;
        cl.touch();
        let g = rec.group as usize;
        Some(Stream {
            state: cl.groups.get_mut(g)?,
            columns: if g == 0 { Some(&mut cl.columns) } else { None },
            prediction: if g == 0 { cl.prediction.as_mut() } else { None },
            channels: cl.channels.get(g)?,
            first: cl.first_level,
        })
    }

    /// The current basis of cluster `k` (rows x p_g per group; columns not received are zero).
    pub fn bases(&mut self, k: usize) -> Option<&[DMatrix<f64>; 3]> {
        self.clusters.get_mut(k).map(|c| c.columns.matrices())
    }

    /// Reconstructs cluster `k` into `out` (its `len * N` positions, frame-major).
    pub fn reconstruct_cluster(&mut self, k: usize, out: &mut [[f32; 3]]) {
        let len = self.clusters.get(k).map_or(0, |c| c.rec.len as usize);
        self.reconstruct_frames(k, 0..len, false, out);
    }

    /// Reconstructs frames `frames` of cluster `k` (within 0..its length) into `out`
    /// (`frames.len() * N` positions), bit for bit those frames of
    /// [`Model::reconstruct_cluster`]; zeros if the cluster's state is inconsistent. `keep`:
    /// keep the cluster's synthesis inputs for the next call (one frame or block at a time).
    pub fn reconstruct_frames(&mut self, k: usize, frames: std::ops::Range<usize>, keep: bool, out: &mut [[f32; 3]]) {
        let n = self.header.vertices as usize;
        let joint = self.header.joint;
        let Some((cl, syn)) = self.synthesis(k, keep) else {
            out.fill([0.0; 3]);
            return;
        };
        synthesize_frames(cl, &syn, n, joint, frames, out);
    }

    /// Frames `frames` of cluster `k` as [`Model::reconstruct_frames`] gives them, but from the
    /// cluster's last complete synthesis (made by it or by [`Model::refresh`]) even if chunks
    /// changed the cluster since: a player draws these while `refresh` makes the next one. The
    /// first time, or if the cluster was never synthesized, the current state's.
    pub fn reconstruct_frames_shown(&mut self, k: usize, frames: std::ops::Range<usize>, out: &mut [[f32; 3]]) {
        let n = self.header.vertices as usize;
        let joint = self.header.joint;
        let shown = self.clusters.get(k).and_then(|cl| cl.shown.as_ref().map(|(_, s)| s.clone()));
        let Some(syn) = shown else {
            return self.reconstruct_frames(k, frames, true, out);
        };
        if let Some(cl) = self.clusters.get(k) {
            synthesize_frames(cl, &syn, n, joint, frames, out);
        }
    }

    /// One step of making cluster `k`'s next synthesis for [`Model::reconstruct_frames_shown`]:
    /// the signals of one block of [`SIGNAL_BLOCK`] channels (on this thread), the last step
    /// making it the one shown. A chunk that arrives while a synthesis is being made does not
    /// restart it: the blocks made after it use its coefficients, so the one shown never waits
    /// for the stream to pause.
    pub fn refresh(&mut self, k: usize) -> Refresh {
        let n = self.header.vertices as usize;
        let Some(cl) = self.clusters.get_mut(k) else { return Refresh::Current };
        if cl.shown.as_ref().is_some_and(|(g, _)| *g == cl.generation) {
            return Refresh::Current;
        }
        let mut r = match cl.refresh.take() {
            Some(r) => r,
            None => {
                let Some(bases) = cl.introduced_bases() else { return Refresh::Current };
                let (blocks, width) = signal_blocks(&cl.introduced_channels());
                Box::new(Refreshing { generation: cl.generation, bases, coefs: vec![0.0; n * width], blocks, next: 0 })
            }
        };
        if let Some(&b) = r.blocks.get(r.next) {
            if let Some(part) = self.with_signal_blocks(k, true, |_, block| block(b.j0, b.j1)) {
                let width = r.bases.iter().map(|b| b.ncols()).sum();
                put_block(&mut r.coefs, width, b, &part);
            }
            r.next += 1;
        }
        let Some(cl) = self.clusters.get_mut(k) else { return Refresh::Current };
        if r.next < r.blocks.len() {
            cl.refresh = Some(r);
            return Refresh::Working;
        }
        let Refreshing { generation, bases, coefs, .. } = *r;
        cl.shown = Some((generation, Arc::new(Synthesis { bases, coefs })));
        Refresh::Made
    }

    /// Drops the synthesis inputs kept for every cluster outside `keep` (cluster indices).
    pub fn release_synthesis(&mut self, keep: std::ops::Range<usize>) {
        for (k, cl) in self.clusters.iter_mut().enumerate() {
            if !keep.contains(&k) {
                cl.synthesis = None;
                cl.shown = None;
                cl.refresh = None;
            }
        }
    }

    /// Cluster `k` and its synthesis inputs (made now if a chunk changed it since), if its
    /// state is consistent. Kept for the next call if `keep` (one frame at a time: a player);
    /// a whole-cluster synthesis does not keep them, so a batch decode holds no second copy of
    /// every cluster's signals.
    fn synthesis(&mut self, k: usize, keep: bool) -> Option<(&ClusterState, Arc<Synthesis>)> {
        let n = self.header.vertices as usize;
        let made = match &self.clusters.get(k)?.synthesis {
            Some(s) => s.clone(),
            None => {
                let x = self.signals(k);
                let cl = self.clusters.get_mut(k)?;
                let bases = cl.introduced_bases()?;
                if x.len() != n * bases.iter().map(|b| b.ncols()).sum::<usize>() {
                    return None;
                }
                let made = Arc::new(Synthesis { bases, coefs: x });
                if keep {
                    cl.synthesis = Some(made.clone());
                    cl.shown = Some((cl.generation, made.clone()));
                    cl.refresh = None;
                }
                made
            }
        };
        Some((self.clusters.get(k)?, made))
    }

    /// Cluster `k`'s coefficient estimates as a key's, for the encoder's replay of a cluster
    /// predicted from it.
    pub fn key_coefs(&self, k: usize) -> KeyCoefs {
        let Some(cl) = self.clusters.get(k) else { return KeyCoefs::default() };
        let bands = self.band_estimates(cl).into_iter().map(|o| o.map(|(e, _)| e.whole().into_owned())).collect();
        KeyCoefs { bands, signals: cl.rec.components.iter().map(|&c| c as usize).sum() }
    }

    /// Cluster `cl`'s coefficient estimates per band (its c signals' channels of that band, one
    /// after another) with the threshold of the last plane its stream has begun (1 for the
    /// range coder), `None` for a band whose stream has no plane yet.
    ///
    /// A band of split streams (format 2.6) is a view of its signals in its group's streams
    /// ([`Band::Signals`]), with the coarsest threshold begun (thresholds only matter to a
    /// predicted cluster's own bands, and those are never split); a stream that has not begun
    /// gives its zeros.
    fn band_estimates<'a>(&self, cl: &'a ClusterState) -> Vec<Option<(Band<'a>, f64)>> {
        let bands = self.spatial.bands();
        let c: usize = cl.rec.components.iter().map(|&p| p as usize).sum();
        let mut out = vec![None; bands];
        if c == 0 {
            return out;
        }
        // Each stream's estimates and threshold (0: no plane begun; its estimates are zeros).
        let streams = cl.groups.iter().zip(&cl.channels).map(|(g, ch)| {
            let (est, t): (Cow<'a, [f64]>, f64) = match g {
                GroupState::Speck { dec, .. } => {
                    let begun = dec.planes_decoded() + dec.is_cut() as u8;
                    (dec.estimates().into(), if begun > 0 { f64::powi(2.0, dec.nbp() as i32 - begun as i32) } else { 0.0 })
                }
                GroupState::Plain { coefs: Some(q) } => (q.iter().map(|&k| k as f64).collect::<Vec<_>>().into(), 1.0),
                GroupState::Plain { coefs: None } => (Cow::Borrowed(&[][..]), 0.0),
            };
            (est.len() >= ch.iter().sum::<usize>() && t > 0.0).then_some((est, t))
        });
        let split = usize::from(cl.rec.split.max(1));
        if split == 1 {
            // Each band's channels are consecutive in its group's stream: borrowed, not copied.
            for (bs, stream) in group_bands(cl.rec.groups as usize, bands).iter().zip(streams) {
                let Some((est, t)) = stream else { continue };
                let mut at = 0;
                for &b in bs {
                    let len = self.band_lens.get(b).copied().unwrap_or(0);
                    let whole = match &est {
                        Cow::Borrowed(e) => e.get(at..at + len * c).map(Cow::Borrowed),
                        Cow::Owned(e) => e.get(at..at + len * c).map(|p| Cow::Owned(p.to_vec())),
                    };
                    if let (Some(slot), Some(whole)) = (out.get_mut(b), whole) {
                        *slot = Some((Band::Whole(whole), t));
                    }
                    at += len * c;
                }
            }
            return out;
        }
        // Split streams are CSPECK's (the reader refuses others): their estimates are borrowed.
        let layout = stream_channels(cl.rec.groups as usize, split, bands, c);
        // Per band: a slice per signal, and the coarsest threshold begun.
        type Views<'a> = Vec<Option<(Vec<&'a [f64]>, f64)>>;
        let mut views: Views<'a> = vec![None; bands];
        for (chans, stream) in layout.iter().zip(streams) {
            let Some((Cow::Borrowed(est), t)) = stream else { continue };
            let mut at = 0;
            for &(b, j) in chans {
                let len = self.band_lens.get(b).copied().unwrap_or(0);
                let (Some(slot), Some(from)) = (views.get_mut(b), est.get(at..at + len)) else { break };
                let (signals, bt) = slot.get_or_insert_with(|| (vec![&[][..]; c], 0.0));
                if let Some(to) = signals.get_mut(j) {
                    *to = from;
                }
                *bt = bt.max(t);
                at += len;
            }
        }
        // The signals of a stream not begun are empty slices, which readers take as zeros.
        for (slot, v) in out.iter_mut().zip(views) {
            *slot = v.map(|(signals, t)| (Band::Signals(signals), t));
        }
        out
    }

    /// The current estimate of cluster `k`'s PCA coefficient signals in f32, as synthesis takes
    /// them: only the components whose basis column has arrived
    /// ([`ClusterState::introduced_channels`]; the others contribute nothing), N x c' vertex-major
    /// (`x[v * c' + j]`, j over group 0's introduced components, then group 1's, then group 2's).
    ///
    /// Computed [`SIGNAL_BLOCK`] channels at a time, the blocks shared out to the threads as
    /// they come free, each block rounded to f32 into its columns as soon as it is done: the
    /// lifting steps read every vertex's neighbours' rows, so a block's rows should stay in
    /// cache across the steps, and no f64 N x c whole is made. Early in a stream few columns
    /// have arrived (jump: 38 of 291 after the first 4 KB of levels), and neither the others'
    /// transform nor their zeros are paid for.
    pub fn signals(&self, k: usize) -> Vec<f32> {
        let n = self.header.vertices as usize;
        let present = self.clusters.get(k).map(ClusterState::introduced_channels).unwrap_or_default();
        let (blocks, width) = signal_blocks(&present);
        self.with_signal_blocks(k, false, |_, block| {
            let x = std::sync::Mutex::new(vec![0.0f32; n * width]);
            let next = std::sync::atomic::AtomicUsize::new(0);
            let work = || {
                while let Some(&b) = blocks.get(next.fetch_add(1, std::sync::atomic::Ordering::Relaxed)) {
                    // A block that is all zero (no coefficient yet) stays as it is.
                    let Some(part) = block(b.j0, b.j1) else { continue };
                    // A worker that panicked holding the lock poisoned it: keep going, its panic
                    // is re-raised below.
                    put_block(&mut x.lock().unwrap_or_else(std::sync::PoisonError::into_inner), width, b, &part);
                }
            };
            let threads = cores().min(blocks.len()).max(1);
            if threads == 1 {
                work();
            } else {
                std::thread::scope(|s| {
                    let handles: Vec<_> = (1..threads).map(|_| s.spawn(work)).collect();
                    work();
                    for h in handles {
                        h.join().unwrap_or_else(|e| std::panic::resume_unwind(e));
                    }
                });
            }
            x.into_inner().unwrap_or_else(std::sync::PoisonError::into_inner)
        })
    }

    /// Cluster `k`'s signals as [`Model::signals`] gives them, `width` channels at a time in
    /// this thread: `f(j0, block)` with `block` the N x w vertex-major signals j0..j0 + w. The
    /// encoder's KG replay measures a cluster after every chunk this way, without the N x c
    /// whole (on cow's clusters of 250 frames, 31 MB of a replay's peak).
    pub fn for_signal_blocks(&self, k: usize, width: usize, mut f: impl FnMut(usize, &[f64])) {
        let n = self.header.vertices as usize;
        self.with_signal_blocks(k, true, |c, block| {
            for j0 in (0..c).step_by(width.max(1)) {
                let j1 = (j0 + width.max(1)).min(c);
                f(j0, &block(j0, j1).unwrap_or_else(|| vec![0.0; n * (j1 - j0)]));
            }
        })
    }

    /// Runs `with(c, block)` where `block(j0, j1)` gives cluster `k`'s signals j0..j1 (N x
    /// (j1 - j0), vertex-major; zero for the components whose basis column has not arrived),
    /// or `None` when they are all zero (no coefficient yet, or none of them has its basis
    /// column): nothing is transformed then. Every transform acts on each channel alone, so
    /// any split into blocks gives bit for bit the whole-width result.
    fn with_signal_blocks<R>(
        &self,
        k: usize,
        block_prediction: bool,
        with: impl FnOnce(usize, &(dyn Fn(usize, usize) -> Option<Vec<f64>> + Sync)) -> R,
    ) -> R {
        let n = self.header.vertices as usize;
        let Some(cl) = self.clusters.get(k) else { return with(0, &|_, _| None) };
        let c: usize = cl.rec.components.iter().map(|&p| p as usize).sum();
        let bands = self.spatial.bands();
        let step = self.header.step;
        let own = self.band_estimates(cl);
        let mut ests: Vec<Option<Band>> = own.iter().map(|o| o.as_ref().map(|(e, _)| e.view())).collect();
        let mut per_block = BlockPrediction { keyed: Vec::new(), weights: &[], c };
        if let Some((pred, w)) = cl.prediction.as_ref().and_then(|p| Some((p, p.weights.as_ref()?))) {
            let key: Vec<Option<Cow<[f64]>>> = match &pred.key {
                KeySource::Cluster(j) => {
                    self.clusters.get(*j).map(|kc| self.band_estimates(kc).into_iter().map(|o| o.map(|(e, _)| e.whole())).collect()).unwrap_or_default()
                }
                KeySource::Fixed(f) => f.bands.iter().map(|b| b.as_deref().map(Cow::Borrowed)).collect(),
            };
            let keyed: Vec<Option<(Cow<[f64]>, f64)>> = key.into_iter().enumerate().map(|(b, key)| Some((key?, own.get(b)?.as_ref()?.1))).collect();
            if block_prediction {
                per_block = BlockPrediction { keyed, weights: w, c };
            } else {
                for (b, est) in ests.iter_mut().enumerate() {
                    let (Some(Some((key, t))), Some(est)) = (keyed.get(b), est.as_mut()) else { continue };
                    let mut whole = est.view().whole().into_owned();
                    predict::add_prediction(&mut whole, key, w, c, *t);
                    *est = Band::Whole(Cow::Owned(whole));
                }
            }
        }
        // Per band: its estimates and dequantization scale.
        let sources: Vec<Option<(&Band, f64)>> = ests
            .iter()
            .enumerate()
            .map(|(b, e)| e.as_ref().map(|e| (e, step / self.weights.get(b).copied().unwrap_or(1.0))))
            .collect();
        debug_assert_eq!(sources.len(), bands);
        let any = sources.iter().any(Option::is_some);
        // The channels of components whose basis column has arrived; the others contribute
        // nothing: each group's after its introduced ones.
        let present = cl.introduced_channels();
        let mut col0 = 0;
        let absent: Vec<std::ops::Range<usize>> = present
            .iter()
            .zip(cl.rec.components)
            .map(|(r, pa)| {
                col0 += pa as usize;
                r.end..col0
            })
            .collect();
        let block = |j0: usize, j1: usize| -> Option<Vec<f64>> {
            let w = j1 - j0;
            if !any || !present.iter().any(|r| r.start < j1 && j0 < r.end) {
                return None;
            }
            let band_data: Vec<Option<Vec<f64>>> = sources
                .iter()
                .zip(&self.band_lens)
                .enumerate()
                .map(|(b, (src, &len))| {
                    src.map(|(est, scale)| {
                        let predicted = per_block.channels(b, est, len, j0..j1);
                        let chans: Vec<&[f64]> = match &predicted {
                            Some(own) => (0..w).map(|j| own.get(j * len..(j + 1) * len).unwrap_or_default()).collect(),
                            None => (j0..j1).map(|j| est.channel(j, len)).collect(),
                        };
                        let mut x = vec![0.0f64; len * w];
                        // Channel-major to vertex-major, a tile of vertices at a time (cache lines).
                        // An empty channel (a split stream not begun) stays zero.
                        for p0 in (0..len).step_by(64) {
                            let p1 = (p0 + 64).min(len);
                            for (j, ch) in chans.iter().enumerate() {
                                let from = ch.get(p0..p1).unwrap_or_default();
                                for (pos, &e) in (p0..p1).zip(from) {
                                    x[pos * w + j] = e * scale;
                                }
                            }
                        }
                        x
                    })
                })
                .collect();
            let mut x = self.spatial.inverse(&band_data, n, w);
            for r in &absent {
                let (a, b) = (r.start.max(j0), r.end.min(j1));
                if a < b {
                    for row in x.chunks_exact_mut(w.max(1)) {
                        row[a - j0..b - j0].fill(0.0);
                    }
                }
            }
            Some(x)
        };
        with(c, &block)
    }
}


/// Probes of the decoder's stages for `examples/decode_stages.rs` (the `bench` feature only).
#[cfg(feature = "bench")]
impl Model {
    /// Every CSPECK stream: its channel lengths, plane count and the decoder itself.
    pub fn speck_streams(&self) -> Vec<(Vec<usize>, speck::Decoder)> {
        let mut out = Vec::new();
        for cl in &self.clusters {
            for (g, ch) in cl.groups.iter().zip(&cl.channels) {
                if let GroupState::Speck { dec, .. } = g {
                    out.push((ch.clone(), dec.clone()));
                }
            }
        }
        out
    }
}

/// A predicted cluster's prediction applied a block of channels at a time
/// ([`Model::for_signal_blocks`]): per band, the key's estimates and the cluster's threshold
/// there (none: the prediction is already in the estimates), and the weights (c_key x c).
struct BlockPrediction<'k> {
    keyed: Vec<Option<(Cow<'k, [f64]>, f64)>>,
    weights: &'k [f64],
    c: usize,
}

impl BlockPrediction<'_> {
    /// Band `b`'s channels `js` of its estimates `est`, predicted, one after another; `None`
    /// when no prediction applies there (read the channels from `est`).
    fn channels(&self, b: usize, est: &Band, len: usize, js: std::ops::Range<usize>) -> Option<Vec<f64>> {
        let (key, t) = self.keyed.get(b)?.as_ref()?;
        let w = predict::weight_columns(self.weights, self.c, js.clone(), 1.0);
        let mut own = est.gather(js.clone(), len);
        predict::add_prediction(&mut own, key, &w, js.len(), *t);
        Some(own)
    }
}

/// One band's estimates of a cluster's c signals, `len` each.
#[derive(Clone, Debug)]
enum Band<'a> {
    /// The c channels one after another.
    Whole(Cow<'a, [f64]>),
    /// Channel j is `signals[j]`, in the split streams of format 2.6 (empty: zeros, a stream
    /// with no plane yet).
    Signals(Vec<&'a [f64]>),
}

impl<'a> Band<'a> {
    /// Channel `j` (empty if it is not there).
    fn channel(&self, j: usize, len: usize) -> &[f64] {
        match self {
            Band::Whole(e) => e.get(j * len..(j + 1) * len).unwrap_or_default(),
            Band::Signals(s) => s.get(j).copied().unwrap_or_default(),
        }
    }

    /// The same band, borrowed.
    fn view(&self) -> Band<'_> {
        match self {
            Band::Whole(e) => Band::Whole(Cow::Borrowed(e)),
            Band::Signals(s) => Band::Signals(s.clone()),
        }
    }

    /// Channels `js`, `len` each, one after another (a channel that is not there: zeros).
    fn gather(&self, js: std::ops::Range<usize>, len: usize) -> Vec<f64> {
        let mut out = vec![0.0; js.len() * len];
        for (to, j) in out.chunks_exact_mut(len.max(1)).zip(js) {
            let from = self.channel(j, len);
            if from.len() == to.len() {
                to.copy_from_slice(from);
            }
        }
        out
    }

    /// The c channels one after another (gathered from split streams).
    fn whole(self) -> Cow<'a, [f64]> {
        match self {
            Band::Whole(e) => e,
            Band::Signals(ref s) => {
                let len = s.iter().map(|x| x.len()).max().unwrap_or(0);
                Cow::Owned(self.gather(0..s.len(), len))
            }
        }
    }
}

/// Reads a chunk unit's column blob (format.md, section 3) into `columns` and returns the
/// plane bytes that follow, or `None` if the header or the columns are damaged or cut. Only the
/// units of stream 0 carry columns (`columns` is `None` for the others, whose blob must be
/// empty). The first unit of a predicted cluster's stream 0 (`prediction` given) ends its
/// column region with the prediction weights and their u32 length (format.md, section 2.3a).
fn take_columns<'a>(unit: &'a [u8], columns: Option<&mut side::Columns>, prediction: Option<&mut Pred>) -> Option<&'a [u8]> {
    let (head, rest) = unit.split_first_chunk::<10>()?;
    let now: [usize; 3] = std::array::from_fn(|a| u16::from_le_bytes([head[2 * a], head[2 * a + 1]]) as usize);
    let len = u32::from_le_bytes([head[6], head[7], head[8], head[9]]) as usize;
    if rest.len() < len {
        return None;
    }
    let (mut blob, plane) = rest.split_at(len);
    let mut weights = None;
    if let Some(p) = prediction.as_deref() {
        let (front, wlen) = blob.split_last_chunk::<4>()?;
        let at = front.len().checked_sub(u32::from_le_bytes(*wlen) as usize)?;
        let (cols, w) = front.split_at(at);
        weights = Some(predict::decode_weights(w, p.shape.0, p.shape.1)?);
        blob = cols;
    }
    match columns {
        Some(columns) => columns.decode_unit(blob, now).ok()?,
        None if !blob.is_empty() => return None,
        None => {}
    }
    if let (Some(p), Some(w)) = (prediction, weights) {
        p.weights = Some(Arc::new(w));
    }
    Some(plane)
}

impl From<ChunkProblem> for FormatError {
    fn from(p: ChunkProblem) -> Self {
        FormatError::invalid(0, format!("chunk rejected: {p:?}"))
    }
}
