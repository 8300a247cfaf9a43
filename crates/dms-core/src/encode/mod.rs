//! The encoder, laid out by stage:
//!
//! - this file, the pipeline: scan the frames once (centroids -> clusters, bounding box, the KG
//!   denominator); for each candidate design, analyse and build every cluster (on all cores,
//!   one cluster's frames in memory per worker), put the chunks in level-major order;
//! - [`analysis`]: rotation and trajectory PCA of one cluster, and what is kept between builds;
//! - [`build`]: one cluster's stream (side info, coefficients, CSPECK, basis columns);
//! - [`replay`]: the KG error after each chunk, with the decoder's own model, per cluster;
//! - [`rate`]: rate control, the owner of the budget (which chunks a file keeps, where the last
//!   one is cut, which candidate wins, the level and component searches);
//! - [`chunks`]: where the built chunks wait for the file to be written (memory, or a scratch
//!   file).
//!
//! Cost: clusters are at most `EncoderConfig::max_cluster_len` frames (`cluster::segment_bounded`),
//! and a cluster of m frames costs O(N m^2 + m^3), so an encode is O(F) in time; memory holds
//! the clusters in flight (one per worker) and, unless [`encode_to`] is given a scratch file,
//! the compressed chunks.

mod analysis;
mod build;
#[cfg(feature = "fuzzing")]
pub(crate) use build::Streams;
mod chunks;
mod rate;
mod reference;
mod replay;

use crate::cluster;
use crate::config::{Clusters, Coder, EncoderConfig, Limits, Trajectories, Transform, MAX_QUANT_BITS};
use crate::container::{BaseLayer, ChunkRecord, ClusterRecord, Header, TransformSpec};
use crate::model::{KeyCoefs, Model};
use crate::error::{ConfigError, Error, InputError, InputErrorKind};
use crate::sequence::{Bounds, Sequence};
use crate::source::{self, FrameSource};
use crate::transform::{sgwt_lambda_max, Spatial};
use crate::attributes;
use crate::connectivity;
use analysis::Analyses;
use build::{Design, Truth};
use chunks::{Chunk, Store};
use rate::{Candidate, Index, RateControl};
use std::borrow::Cow;
use std::ops::Range;
use std::sync::{Arc, Mutex};

/// Encodes a sequence into a `.dms` file.
///
/// # Errors
/// `Config` for settings out of range or a budget smaller than the base layer; `Input` for a
/// sequence the format cannot hold (more than 2^32 - 1 frames or triangles).
///
/// ```
/// use dms_core::{decode, encode, synth, EncoderConfig, Limits};
/// let seq = synth::twisting_cylinder(10, 8, 24);
/// let bytes = encode(&seq, &EncoderConfig::default()).unwrap();
/// let back = decode(&bytes, &Limits::default()).unwrap();
/// assert_eq!(back.frame_count(), 24);
/// ```
pub fn encode(seq: &Sequence, cfg: &EncoderConfig) -> Result<Vec<u8>, Error> {
    encode_source(seq, cfg)
}

/// Encodes frames read on demand from `src` (a PC2 cache, an OBJ list, a generator): at most
/// one cluster's frames per core are in memory at a time.
///
/// # Errors
/// As [`encode`], and the source's read errors (naming the file and frame).
///
/// ```
/// use dms_core::{encode_source, synth, EncoderConfig, FrameSource};
/// let src = synth::Wander::new(200, 300, 7);
/// let bytes = encode_source(&src, &EncoderConfig::default().with_max_cluster_len(120)).unwrap();
/// let (_, base) = dms_core::container::parse_head(&bytes, &Default::default()).unwrap();
/// assert_eq!(base.clusters.len(), 3); // 300 frames, at most 120 per cluster
/// ```
pub fn encode_source(src: &dyn FrameSource, cfg: &EncoderConfig) -> Result<Vec<u8>, Error> {
    let mut out = Vec::new();
    encode_with(src, cfg, build::Streams::DEFAULT, None, &mut out)?;
    Ok(out)
}

/// What [`encode_to`] wrote.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Encoded {
    /// The file's length in bytes.
    pub bytes: u64,
    /// The KG error (percent) the file's index records for the whole file (NaN for a file
    /// without chunks).
    pub kg: f64,
    /// The stream's bit-plane levels (what `planes` counts; a `planes` above it kept them all).
    pub levels: u8,
}

/// [`encode_source`] into `out`, with memory that does not grow with the frame count: each
/// cluster's chunks go to `scratch` (read, write and seek; a temporary file, its contents are
/// of no use afterwards) as soon as the cluster is built, and the file is streamed into `out`
/// from there at the end. It holds the chunks of the candidates kept (under a budget, a search
/// gives back the space of each candidate it drops). Without `scratch` the chunks wait in
/// memory.
///
/// # Errors
/// As [`encode_source`], and [`Error::Output`] if writing `out` or `scratch` fails (`out` then
/// holds part of a file).
///
/// ```
/// use dms_core::{encode_source, encode_to, synth, EncoderConfig};
/// let src = synth::Wander::new(200, 300, 7);
/// let cfg = EncoderConfig::default().with_max_cluster_len(100);
/// let scratch = std::env::temp_dir().join(format!("dms-doctest-{}.scratch", std::process::id()));
/// let file = std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(true).open(&scratch).unwrap();
/// let mut out = Vec::new();
/// let done = encode_to(&src, &cfg, &mut out, Some(&file)).unwrap();
/// std::fs::remove_file(&scratch).unwrap();
/// assert_eq!(done.bytes, out.len() as u64);
/// assert_eq!(out, encode_source(&src, &cfg).unwrap()); // the same file as in memory
/// ```
pub fn encode_to(src: &dyn FrameSource, cfg: &EncoderConfig, out: &mut dyn std::io::Write, scratch: Option<&std::fs::File>) -> Result<Encoded, Error> {
    encode_with(src, cfg, build::Streams::DEFAULT, scratch, out)
}

/// [`encode`] with another rule for which clusters are coded as several streams (the encoder's
/// is [`build::Streams::DEFAULT`]): the fuzz seeds' and the tests' small split files.
#[cfg(any(test, feature = "fuzzing"))]
pub(crate) fn encode_streams_from(seq: &Sequence, cfg: &EncoderConfig, streams: build::Streams) -> Result<Vec<u8>, Error> {
    let mut out = Vec::new();
    encode_with(seq, cfg, streams, None, &mut out)?;
    Ok(out)
}

fn encode_with(
    src: &dyn FrameSource,
    cfg: &EncoderConfig,
    streams: build::Streams,
    scratch: Option<&std::fs::File>,
    out: &mut dyn std::io::Write,
) -> Result<Encoded, Error> {
    cfg.validate()?;
    // Every file is one a decoder with the default limits reads.
    Limits::default().check_counts(src.vertex_count() as u64, src.frame_count() as u64, src.faces().len() as u64)?;
    // A budget the design cannot use (the file at the finest step q allows is smaller, or its
    // error is above the target) gets a finer step: q + 2 until it can, or q = 24.
    let mut ctx = Context::new(src, cfg, Store::new(scratch))?;
    ctx.streams = streams;
    loop {
        let mark = ctx.store.mark();
        let best = match encode_at(&ctx) {
            // Predicted clusters' table is 2 bytes per cluster larger: a budget that only the
            // 2.3 layout's base layer fits gets that layout.
            Err(Error::Config(_)) if cfg.prediction && cfg.budget.is_some() => {
                return encode_with(src, &EncoderConfig { prediction: false, ..cfg.clone() }, streams, scratch, out);
            }
            other => other?,
        };
        if !ctx.rate.leaves_room(&best) || ctx.quant_bits + 2 > MAX_QUANT_BITS || cfg.planes.is_some() {
            return best.write(&ctx.store, out);
        }
        drop(best);
        ctx.store.rewind(mark);
        ctx.quant_bits += 2;
    }
}

/// The best file at the context's q (its K candidates; under a budget, the level search).
fn encode_at(ctx: &Context) -> Result<Candidate, Error> {
    let cfg = ctx.cfg;
    let ks: Vec<usize> = match cfg.clusters {
        Clusters::Fixed(k) => vec![k],
        Clusters::Auto => {
            // Distinct segmentations only (a short sequence may not split further).
            let mut seen = Vec::new();
            [1usize, 2, 3, 4, 6, 8]
                .into_iter()
                .filter(|&k| {
                    let len = ctx.ranges(k).len();
                    let new = !seen.contains(&len);
                    seen.push(len);
                    new
                })
                .collect()
        }
    };
    let mut best: Option<Candidate> = None;
    for k in ks {
        let mark = ctx.store.mark();
        let c = if cfg.budget.is_some() && cfg.planes.is_none() && cfg.coder.is_embedded() {
            rate::search_levels(ctx, k)?
        } else {
            candidate(ctx, k, cfg.planes, &[], Index::Full)?
        };
        if best.as_ref().is_none_or(|b| ctx.rate.better(&c, b)) {
            best = Some(c);
        } else {
            ctx.store.rewind(mark); // c's chunks, the last kept
        }
    }
    best.ok_or_else(|| ConfigError("no cluster count fits".into()).into())
}

/// One file: `k` clusters designed for `planes` levels (`None`: all), cluster i's component
/// threshold scaled by `factors[i]` (missing: 1), through rate control.
fn candidate(ctx: &Context, k: usize, planes: Option<u8>, factors: &[f64], index: Index) -> Result<Candidate, Error> {
    let mark = ctx.store.mark();
    let c = (|| {
        let analysed = analysis::analyse(ctx, k)?;
        let design = Design::new(ctx, &analysed, planes);
        let built = build_all(ctx, analysed, &design, planes, factors, index)?;
        ctx.rate.finish(ctx, built, index)
    })();
    // A candidate that is only compared keeps no chunks (nor does a failed one).
    if !c.as_ref().is_ok_and(Candidate::keeps_chunks) {
        ctx.store.rewind(mark);
    }
    c
}

/// What one encode shares between its candidates.
struct Context<'a> {
    src: &'a dyn FrameSource,
    /// Where built chunks wait for the file.
    store: Store<'a>,
    cfg: &'a EncoderConfig,
    scan: Scan,
    spec: TransformSpec,
    spatial: Arc<Spatial>,
    weights: Vec<f32>,
    connectivity: Vec<u8>,
    /// The ATTR section (empty without attributes).
    attributes: Vec<u8>,
    /// Joint PCA of the three axes (`pca::group_rows`).
    joint: bool,
    /// q in use: `cfg.quant_bits`, raised by [`encode_source`] for a budget it cannot use.
    quant_bits: u8,
    /// The last [`analysis::analyse`] result.
    analysed: Mutex<Option<Arc<Analyses>>>,
    /// Whether the encode builds more than one candidate (analyses are then worth keeping).
    searches: bool,
    threads: usize,
    /// Held by a cluster's eigensolve (faer's workspace and the eigenvectors, about 4 (3m)^2 f64):
    /// one at a time, so that the workers' peaks do not add up. Measured with heaptrack on
    /// `builtin:wander:3030x10000`: peak heap 95 -> 83 MB, no change in wall time (the other
    /// worker is elsewhere in its cluster; docs/experiments.md, 2026-12-22).
    solving: Mutex<()>,
    /// Which clusters are coded as several CSPECK streams.
    streams: build::Streams,
    rate: RateControl,
}

/// The source's attributes coded for the decoder's triangle order (which is the order that
/// `connectivity`, the coded triangles, decodes to), checked against the mesh first.
fn attribute_section(src: &dyn FrameSource, connectivity: &[u8]) -> Result<Vec<u8>, Error> {
    let Some(a) = src.attributes().filter(|a| !a.is_empty()) else { return Ok(Vec::new()) };
    let (n, faces) = (src.vertex_count(), src.faces());
    a.check(n, faces).map_err(|e| InputError::new(InputErrorKind::Parse(format!("attributes: {e}"))))?;
    let decoded = connectivity::decode(connectivity, n, faces.len())?;
    Ok(attributes::encode(faces, a, &decoded))
}

/// What one pass over the frames gives.
struct Scan {
    /// Curvature of the centroid path, per frame (`cluster::curvature`).
    curvature: Vec<f64>,
    bbox_diagonal: f64,
    /// The KG denominator ||A - E(A)||_F^2 with per-frame centroids, at least the smallest
    /// positive f64.
    dev2: f64,
}

/// Frames read at once by the scan.
const SCAN_BLOCK: usize = 64;

impl Scan {
    fn new(src: &dyn FrameSource) -> Result<Scan, InputError> {
        let n = src.vertex_count();
        let mut centroids = Vec::with_capacity(src.frame_count());
        let mut bounds = Bounds::default();
        let mut dev2 = 0.0;
        source::for_each_block(src, SCAN_BLOCK, |_, frames| -> Result<(), InputError> {
            bounds.add(frames);
            for fr in frames.chunks_exact(n) {
                let c = cluster::centroid(fr);
                centroids.push(c);
                dev2 += fr.iter().map(|p| (0..3).map(|a| (p[a] as f64 - c[a]).powi(2)).sum::<f64>()).sum::<f64>();
            }
            Ok(())
        })?;
        Ok(Scan {
            curvature: cluster::curvature(&centroids),
            bbox_diagonal: bounds.diagonal(),
            dev2: dev2.max(f64::MIN_POSITIVE),
        })
    }
}

impl<'a> Context<'a> {
    fn new(src: &'a dyn FrameSource, cfg: &'a EncoderConfig, store: Store<'a>) -> Result<Self, Error> {
        let n = src.vertex_count();
        let connectivity = connectivity::encode(n, src.faces());
        let attributes = attribute_section(src, &connectivity)?;
        let spec = match cfg.transform {
            Transform::None => TransformSpec::None,
            Transform::Sgwt(s) => TransformSpec::Sgwt {
                scales: s.scales,
                order: s.order,
                dual_order: s.dual_order,
                k: s.k,
                lambda_max: sgwt_lambda_max(n, src.faces()),
            },
            Transform::Lifting { levels } => TransformSpec::Lifting { levels, staged: true },
        };
        let spatial = Spatial::new(&spec, n, src.faces())?;
        // Stored as f32 and used as stored on both sides.
        let w = cfg.weighting.unwrap_or_else(|| cfg.transform.default_weighting());
        let weights = spatial.gains().iter().map(|g| g.powf(w) as f32).collect();
        Ok(Context {
            src,
            store,
            cfg,
            scan: Scan::new(src)?,
            spatial: Arc::new(spatial),
            spec,
            weights,
            connectivity,
            attributes,
            joint: cfg.trajectories.unwrap_or_else(|| cfg.transform.default_trajectories()) == Trajectories::Joint,
            quant_bits: cfg.quant_bits,
            analysed: Mutex::default(),
            searches: cfg.budget.is_some() || cfg.clusters == Clusters::Auto,
            threads: std::thread::available_parallelism().map_or(1, |t| t.get()),
            solving: Mutex::default(),
            streams: build::Streams::DEFAULT,
            rate: RateControl::new(cfg.budget, n, src.frame_count()),
        })
    }

    fn ranges(&self, k: usize) -> Vec<Range<usize>> {
        cluster::segment_bounded(&self.scan.curvature, k, self.cfg.min_cluster_len, self.cfg.max_cluster_len)
    }

    /// The file's header for a design and its level count.
    fn header(&self, design: &Design, levels: u8) -> Header {
        Header {
            vertices: self.src.vertex_count() as u32,
            frames: self.src.frame_count() as u32,
            triangles: self.src.faces().len() as u32,
            coder: self.cfg.coder,
            quant_bits: self.quant_bits,
            levels,
            step: design.step,
            side_step: design.side_step,
            bbox_diagonal: self.scan.bbox_diagonal,
            transform: self.spec,
            joint: self.joint,
            weights: self.weights.clone(),
            // A rate outside what the format holds is left out (the CLI refuses such --fps).
            fps: self.src.frame_rate().filter(|f| crate::container::FPS_RANGE.contains(f)),
        }
    }
}

/// A candidate file before rate control: base layer (index without offsets), every chunk in
/// file order, and what rate control needs to measure its KG error.
struct Built {
    base: BaseLayer,
    chunks: Vec<Chunk>,
    /// Keep only levels below this.
    planes: Option<u8>,
    /// Per cluster: its squared error from the base layer alone (NaN: not measured).
    err0: Vec<f64>,
    /// Per chunk: its cluster's squared error once it is applied (NaN: not measured).
    err_after: Vec<f64>,
    /// Per cluster: its truth, if kept (else rate control reads it again when it needs it).
    truth: Vec<Option<Truth>>,
    analysed: Arc<Analyses>,
}

impl Built {
    /// The KG error (percent) from the base layer alone and after each chunk, from the
    /// measured per-cluster errors.
    fn kg_each(&self, dev2: f64) -> (f64, Vec<f64>) {
        let mut cur = self.err0.clone();
        let kg = |cur: &[f64]| replay::kg(cur, dev2);
        let kg0 = kg(&cur);
        let after = self
            .base
            .chunks
            .iter()
            .zip(&self.err_after)
            .map(|(rec, &e)| {
                cur[rec.cluster as usize] = e;
                kg(&cur)
            })
            .collect();
        (kg0, after)
    }

    /// The indices of cluster `k`'s chunks, in file order.
    fn chunks_of(&self, k: usize) -> Vec<usize> {
        (0..self.chunks.len()).filter(|&i| self.base.chunks[i].cluster as usize == k).collect()
    }

    /// Keeps the chunks whose `keep` is true (missing: false).
    fn retain(&mut self, keep: &[bool]) {
        let keep = |i: usize| keep.get(i).copied().unwrap_or(false);
        let mut i = 0;
        self.chunks.retain(|_| (keep(i), i += 1).0);
        let mut i = 0;
        self.base.chunks.retain(|_| (keep(i), i += 1).0);
        let mut i = 0;
        self.err_after.retain(|_| (keep(i), i += 1).0);
    }

    /// Runs `f` with cluster `k`'s truth: the kept one, or computed again from its frames.
    fn with_truth<R>(&self, ctx: &Context, k: usize, f: impl FnOnce(&Truth) -> R) -> Result<R, Error> {
        if let Some(t) = self.truth.get(k).and_then(Option::as_ref) {
            return Ok(f(t));
        }
        let (centred, motion) = match self.analysed.motion(ctx, k)? {
            analysis::MotionRef::Kept(a) => (a.motion.centred.clone(), analysis::MotionRef::Kept(a)),
            analysis::MotionRef::Read(mut m) => (std::mem::take(&mut m.centred), analysis::MotionRef::Read(m)),
        };
        let (truth, _) = Truth::new(ctx, centred, &motion, self.base.header.step);
        drop(motion);
        Ok(f(&truth))
    }

    /// A replay of cluster `k` (with its truth) fed with its chunks before file index `upto`;
    /// `f` gets it.
    fn replay<R>(
        &self,
        ctx: &Context,
        k: usize,
        upto: usize,
        f: impl FnOnce(&mut replay::ClusterReplay<'_>) -> Result<R, Error>,
    ) -> Result<R, Error> {
        let key = self.base.keys.get(k).copied().flatten().map(|key| self.key_coefs(ctx, key as usize)).transpose()?;
        self.with_truth(ctx, k, |truth| {
            let cluster = (&self.base.clusters[k], self.base.side[k].as_slice());
            let mut r = replay::ClusterReplay::new(&self.base.header, &ctx.spatial, cluster, key, truth)?;
            for i in self.chunks_of(k).into_iter().filter(|&i| i < upto) {
                r.apply(&self.base.chunks[i], &ctx.store.bytes(&self.chunks[i])?)?;
            }
            f(&mut r)
        })?
    }

    /// Key cluster `key`'s coefficients after all its chunks in the file, decoded again (a
    /// predicted cluster's replay needs them; they are not kept, so memory stays flat in F).
    fn key_coefs(&self, ctx: &Context, key: usize) -> Result<Arc<KeyCoefs>, Error> {
        let (h, rec, side) = (&self.base.header, &self.base.clusters[key], &self.base.side[key]);
        let mut model = Model::from_parts(h.clone(), Vec::new(), ctx.spatial.clone(), &[*rec], std::slice::from_ref(side), &[], None)?;
        for i in self.chunks_of(key) {
            let mut r = self.base.chunks[i];
            r.cluster = 0;
            model.apply(&r, &ctx.store.bytes(&self.chunks[i])?).map_err(crate::error::FormatError::from)?;
        }
        Ok(Arc::new(model.key_coefs(0)))
    }

    /// Measures cluster `k` again (after a merge changed what its chunks see).
    fn remeasure(&mut self, ctx: &Context, k: usize) -> Result<(), Error> {
        let ids = self.chunks_of(k);
        let data: Vec<Cow<[u8]>> = ids.iter().map(|&i| ctx.store.bytes(&self.chunks[i])).collect::<Result<_, _>>()?;
        let (before, after) = self.replay(ctx, k, 0, |r| {
            replay::errors(r, ids.iter().zip(&data).map(|(&i, d)| (&self.base.chunks[i], &**d)))
        })?;
        self.err0[k] = before;
        for (i, e) in ids.into_iter().zip(after) {
            self.err_after[i] = e;
        }
        Ok(())
    }
}

/// One cluster's part of a candidate, as its worker leaves it.
struct ClusterOut {
    record: ClusterRecord,
    side: Vec<u8>,
    /// Per stream, per plane.
    units: Vec<Vec<Chunk>>,
    /// Its truth, if the analyses are kept (else dropped by the worker).
    truth: Option<Truth>,
    /// Squared errors before and after each of its chunks, if measured.
    errors: Option<(f64, Vec<f64>)>,
    /// The key it is predicted from.
    key: Option<u16>,
}

/// Builds every cluster (on all cores) and puts the chunks in level-major order: level l of
/// every cluster has the same threshold, so any prefix is uniform quality over the whole
/// animation. The stream's level count (the largest cluster's plane count) is needed inside
/// each cluster's build: it is taken from the analyses and checked, and the clusters are built
/// again in the rare case it was wrong.
fn build_all(
    ctx: &Context,
    analysed: Arc<Analyses>,
    design: &Design,
    planes: Option<u8>,
    factors: &[f64],
    index: Index,
) -> Result<Built, Error> {
    let count = analysed.ranges.len();
    let keep_truth = analysed.keeps();
    let measure = index == Index::Full || ctx.rate.needs_each_error();
    let mut levels = if ctx.cfg.coder == Coder::Range { 1 } else { analysed.levels(ctx).clamp(0, 32) as u8 };
    let outs = loop {
        let header = ctx.header(design, levels);
        let keys = reference::Keys::new(ctx.cfg.prediction && ctx.cfg.coder.is_embedded() && count > 1);
        let outs = par_map(ctx.threads, count, |i| -> Result<Result<ClusterOut, u8>, Error> {
            let an = analysed.get(ctx, i)?;
            let factor = factors.get(i).copied().unwrap_or(1.0);
            let build::ClusterStream { record, side, units, truth, prediction } = match build::cluster(ctx, an, (i, &keys), design, factor, levels) {
                Ok(s) => s,
                Err(planes) => return Ok(Err(planes)),
            };
            let (key, coefs) = prediction.map_or((None, None), |c| (Some(c.key), Some(c.coefs)));
            let errors = if measure {
                let mut r = replay::ClusterReplay::new(&header, &ctx.spatial, (&record, &side), coefs, &truth)?;
                let chunks = cluster_chunks(&record, &units, Vec::len, levels, 0);
                Some(replay::errors(&mut r, chunks.iter().map(|(rec, g, i)| (rec, units[*g][*i].as_slice())))?)
            } else {
                None
            };
            let units = units.into_iter().map(|g| g.into_iter().map(|u| ctx.store.keep(u)).collect()).collect::<Result<_, _>>()?;
            Ok(Ok(ClusterOut { record, side, units, truth: keep_truth.then_some(truth), errors, key }))
        })?;
        let actual = outs.iter().map(|o| o.as_ref().map_or_else(|&p| p, |o| o.record.planes)).max().unwrap_or(0);
        if actual == levels && outs.iter().all(Result::is_ok) {
            break outs.into_iter().filter_map(Result::ok).collect::<Vec<_>>();
        }
        levels = actual;
    };

    let header = ctx.header(design, levels);
    let mut records = Vec::with_capacity(count);
    let mut sides = Vec::with_capacity(count);
    let mut err0 = Vec::with_capacity(count);
    let mut truth = Vec::with_capacity(count);
    let mut per_cluster = Vec::with_capacity(count);
    let mut keys = Vec::with_capacity(count);
    for (k, mut out) in outs.into_iter().enumerate() {
        keys.push(out.key);
        // The units move into the file's chunk list (no copy).
        let chunks: Vec<(ChunkRecord, Chunk)> = cluster_chunks(&out.record, &out.units, Chunk::len, levels, k)
            .into_iter()
            .map(|(r, g, i)| (r, std::mem::replace(&mut out.units[g][i], Chunk::Held(Vec::new()))))
            .collect();
        let (e0, after) = out.errors.unwrap_or((f64::NAN, vec![f64::NAN; chunks.len()]));
        records.push(out.record);
        sides.push(out.side);
        err0.push(e0);
        truth.push(out.truth);
        per_cluster.push(chunks.into_iter().zip(after).collect::<Vec<_>>().into_iter());
    }
    // Level-major: each cluster's chunks are already in (level, group) order.
    let mut index_records = Vec::new();
    let mut chunks = Vec::new();
    let mut err_after = Vec::new();
    for level in 0..levels {
        for it in per_cluster.iter_mut() {
            while let Some(((rec, _), _)) = it.as_slice().first() {
                if rec.level != level {
                    break;
                }
                let Some(((rec, data), e)) = it.next() else { break };
                index_records.push(rec);
                chunks.push(data);
                err_after.push(e);
            }
        }
    }
    let base = BaseLayer {
        header,
        connectivity: ctx.connectivity.clone(),
        clusters: records,
        keys,
        side: sides,
        chunks: index_records,
        attributes: ctx.attributes.clone(),
    };
    Ok(Built { base, chunks, planes, err0, err_after, truth, analysed })
}

/// A cluster's chunks in its own order (by level, then stream), one plane each, as cluster
/// `k` of a stream of `levels` levels: each record with the (stream, plane) of its unit
/// (`units` per stream, per plane; `len` a unit's length).
fn cluster_chunks<T>(record: &ClusterRecord, units: &[Vec<T>], len: impl Fn(&T) -> usize, levels: u8, k: usize) -> Vec<(ChunkRecord, usize, usize)> {
    let nbp = record.planes;
    let first = levels - nbp;
    let mut out = Vec::new();
    for i in 0..nbp as usize {
        for (g, gp) in units.iter().enumerate() {
            if let Some(data) = gp.get(i) {
                let rec = ChunkRecord {
                    offset: 0,
                    len: len(data) as u32,
                    crc: 0,
                    cluster: k as u16,
                    group: g as u8,
                    level: first + i as u8,
                    span: 1,
                    kg_after: f32::NAN,
                };
                out.push((rec, g, i));
            }
        }
    }
    out
}

/// `f(0..count)` on up to `threads` threads (one on targets without threads), results in
/// order; the first error in order wins.
fn par_map<T: Send, E: Send>(threads: usize, count: usize, f: impl Fn(usize) -> Result<T, E> + Sync) -> Result<Vec<T>, E> {
    let threads = threads.min(count).max(1);
    if threads == 1 {
        return (0..count).map(f).collect();
    }
    let next = std::sync::atomic::AtomicUsize::new(0);
    let work = || {
        let mut done = Vec::new();
        loop {
            let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            if i >= count {
                return done;
            }
            done.push((i, f(i)));
        }
    };
    let mut all: Vec<(usize, Result<T, E>)> = std::thread::scope(|s| {
        let handles: Vec<_> = (1..threads).map(|_| s.spawn(work)).collect();
        let mut all = work();
        for h in handles {
            // A panic in a worker is a bug: re-raise it here rather than lose the results.
            all.extend(h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)));
        }
        all
    });
    all.sort_by_key(|r| r.0);
    all.into_iter().map(|r| r.1).collect()
}
