//! The encoder pipeline: cluster -> rotate -> trajectory PCA -> side info -> spatial transform
//! -> quantize -> CSPECK (or the plain range coder) -> chunks in level-major order -> KG error
//! measured after every chunk -> rate control -> container.

use crate::cluster;
use crate::config::{Budget, Clusters, Coder, Components, EncoderConfig, Limits, Trajectories, Transform, MAX_QUANT_BITS};
use crate::container::{self, BaseLayer, ChunkRecord, ClusterRecord, Header, TransformSpec};
use crate::container::{join_units, split_units};
use crate::decode::Model;
use crate::error::{ConfigError, Error, InputError, InputErrorKind};
use crate::metrics::bpfv;
use crate::sequence::Sequence;
use crate::transform::{group_bands, sgwt_lambda_max, Spatial};
use crate::{connectivity, pca, plain, side, speck};
use nalgebra::DMatrix;
use std::ops::Range;

/// Encodes a sequence into a `.dms` file.
///
/// # Errors
/// `Config` for settings out of range or a budget smaller than the base layer; `Input` for a
/// sequence the format cannot hold (more than 2^32 - 1 frames or triangles).
pub fn encode(seq: &Sequence, cfg: &EncoderConfig) -> Result<Vec<u8>, Error> {
    cfg.validate()?;
    let limits = Limits::default();
    if seq.frame_count() as u64 > limits.max_frames
        || seq.faces().len() as u64 > limits.max_triangles
        || seq.vertex_count() as u64 > limits.max_vertices
        || seq.positions().len() as u64 > limits.max_positions
    {
        return Err(InputError::new(InputErrorKind::Parse(format!(
            "{} vertices x {} frames, {} triangles exceed the decoder's default limits",
            seq.vertex_count(),
            seq.frame_count(),
            seq.faces().len()
        )))
        .into());
    }
    // A budget the design cannot use (the file at the finest step q allows is smaller, or its
    // error is above the target) gets a finer step: q + 2 until it can, or q = 24.
    let mut ctx = Context::new(seq, cfg)?;
    loop {
        let best = encode_at(&ctx)?;
        let short = match cfg.budget {
            Some(Budget::Bytes(b)) => (best.bytes.len() as f64) < 0.97 * b as f64,
            Some(Budget::Bpfv(r)) => bpfv(best.bytes.len() as u64, seq.vertex_count(), seq.frame_count()) < 0.97 * r,
            Some(Budget::Kg(t)) => best.kg > t,
            None => false,
        };
        if !short || ctx.quant_bits + 2 > MAX_QUANT_BITS || cfg.planes.is_some() {
            return Ok(best.bytes);
        }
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
            [1usize, 2, 3, 4, 6, 8].into_iter().filter(|&k| {
                let len = ctx.ranges(k).len();
                let new = !seen.contains(&len);
                seen.push(len);
                new
            }).collect()
        }
    };
    let mut best: Option<Candidate> = None;
    for k in ks {
        let c = if cfg.budget.is_some() && cfg.planes.is_none() && cfg.coder.is_embedded() {
            search_levels(ctx, k)?
        } else {
            finish(ctx, build(ctx, k, cfg.planes, &[])?, Index::Full)?
        };
        if best.as_ref().is_none_or(|b| c.better_than(b, cfg.budget)) {
            best = Some(c);
        }
    }
    best.ok_or_else(|| ConfigError("no cluster count fits".into()).into())
}

/// An encoded file and the KG error its index records for the whole file.
struct Candidate {
    bytes: Vec<u8>,
    kg: f64,
}

impl Candidate {
    /// With a size budget the better file has the lower error; with an error target, the
    /// smaller file among those that meet it; otherwise the smaller file.
    fn better_than(&self, other: &Candidate, budget: Option<Budget>) -> bool {
        match budget {
            Some(Budget::Bytes(_) | Budget::Bpfv(_)) => self.kg < other.kg,
            Some(Budget::Kg(t)) => match (self.kg <= t, other.kg <= t) {
                (true, true) => self.bytes.len() < other.bytes.len(),
                (a, b) if a != b => a,
                _ => self.kg < other.kg,
            },
            None => self.bytes.len() < other.bytes.len(),
        }
    }
}

/// Under a budget, how many bit-plane levels to design the stream for: more levels make the
/// side info and the kept components finer (and larger), fewer leave rate unused. Measured,
/// not guessed: a descending scan from q + 2 in steps of two while the result improves, then
/// the neighbours of the best, then every level above q + 2 the stream has ([`Analyses::levels`]:
/// deep transforms) and the neighbours of the best again. (Scanning from the stream's top
/// instead takes another path through a bumpy curve: cow at 2.68 bpfv 0.1496 % against 0.1452 %.)
fn search_levels(ctx: &Context, k: usize) -> Result<Candidate, Error> {
    let start = ctx.quant_bits + 2;
    let top = start.max(analyse(ctx, k).levels(ctx) as u8);
    let mut tried: Vec<(u8, Candidate)> = Vec::new();
    let eval = |l: u8, tried: &mut Vec<(u8, Candidate)>| -> Result<(), Error> {
        if l >= 1 && l <= top && !tried.iter().any(|t| t.0 == l) {
            match finish(ctx, build(ctx, k, Some(l), &[])?, Index::Last) {
                Ok(c) => tried.push((l, c)),
                // A design whose base layer alone exceeds the budget is not a candidate.
                Err(Error::Config(_)) => tried.push((l, Candidate { bytes: Vec::new(), kg: f64::INFINITY })),
                Err(e) => return Err(e),
            }
        }
        Ok(())
    };
    let best_level = |tried: &Vec<(u8, Candidate)>| {
        let mut b = 0;
        for i in 1..tried.len() {
            if tried[i].1.better_than(&tried[b].1, ctx.cfg.budget) {
                b = i;
            }
        }
        tried[b].0
    };
    let mut l = start;
    let mut worse = 0;
    while l >= 2 && worse < 2 {
        eval(l, &mut tried)?;
        let feasible = tried.iter().any(|t| !t.1.bytes.is_empty());
        worse = if !feasible || best_level(&tried) == l { 0 } else { worse + 1 };
        l -= 2;
    }
    let neighbours = |tried: &mut Vec<(u8, Candidate)>| -> Result<(), Error> {
        let b = best_level(tried);
        eval(b + 1, tried)?;
        eval(b.saturating_sub(1), tried)
    };
    neighbours(&mut tried)?;
    for l in start + 1..=top {
        eval(l, &mut tried)?;
    }
    neighbours(&mut tried)?;
    let b = best_level(&tried);
    let feasible = tried.iter().any(|t| t.0 == b && !t.1.bytes.is_empty());
    // The winner again, with every chunk's KG in its index (or, if nothing fits, the error).
    let level = if feasible { b } else { 1 };
    let factors = if feasible && ctx.cfg.components == Components::Auto {
        let best = tried.into_iter().find(|t| t.0 == b).map(|t| t.1);
        search_components(ctx, k, level, best)?
    } else {
        Vec::new()
    };
    finish(ctx, build(ctx, k, Some(level), &factors)?, Index::Full)
}

/// p per cluster by measured result: at the chosen level, each cluster in turn tries keeping
/// components down to half and to twice the default threshold ([`choose_p`]), keeping what
/// improves the file. Returns the threshold factors (relative to the default) per cluster.
fn search_components(ctx: &Context, k: usize, level: u8, mut best: Option<Candidate>) -> Result<Vec<f64>, Error> {
    let clusters = ctx.ranges(k).len();
    let mut factors = vec![1.0; clusters];
    for i in 0..clusters {
        for f in [0.5, 2.0] {
            let mut trial = factors.clone();
            trial[i] = f;
            let c = match finish(ctx, build(ctx, k, Some(level), &trial)?, Index::Last) {
                Ok(c) => c,
                Err(Error::Config(_)) => continue,
                Err(e) => return Err(e),
            };
            if best.as_ref().is_none_or(|b| c.better_than(b, ctx.cfg.budget)) {
                best = Some(c);
                factors = trial;
            }
        }
    }
    Ok(factors)
}

/// What every cluster-count candidate shares.
struct Context<'a> {
    seq: &'a Sequence,
    cfg: &'a EncoderConfig,
    curvature: Vec<f64>,
    spec: TransformSpec,
    spatial: Spatial,
    weights: Vec<f32>,
    connectivity: Vec<u8>,
    /// Joint PCA of the three axes (`pca::groups`).
    joint: bool,
    /// q in use: `cfg.quant_bits`, raised by [`encode`] for a budget it cannot use.
    quant_bits: u8,
    /// The last [`analyse`] result.
    analysed: std::cell::RefCell<Option<std::rc::Rc<Analyses>>>,
    /// The KG denominator ([`deviation2`], at least the smallest positive f64).
    dev2: f64,
}

impl<'a> Context<'a> {
    fn new(seq: &'a Sequence, cfg: &'a EncoderConfig) -> Result<Self, ConfigError> {
        let n = seq.vertex_count();
        let spec = match cfg.transform {
            Transform::None => TransformSpec::None,
            Transform::Sgwt(s) => TransformSpec::Sgwt {
                scales: s.scales,
                order: s.order,
                dual_order: s.dual_order,
                k: s.k,
                lambda_max: sgwt_lambda_max(n, seq.faces()),
            },
            Transform::Lifting { levels } => TransformSpec::Lifting { levels, staged: true },
        };
        let spatial = Spatial::new(&spec, n, seq.faces())?;
        // Stored as f32 and used as stored on both sides.
        let w = cfg.weighting.unwrap_or_else(|| cfg.transform.default_weighting());
        let weights = spatial.gains().iter().map(|g| g.powf(w) as f32).collect();
        Ok(Context {
            seq,
            cfg,
            curvature: cluster::curvature(&cluster::centroids(seq)),
            spatial,
            spec,
            weights,
            connectivity: connectivity::encode(n, seq.faces()),
            joint: cfg.trajectories.unwrap_or_else(|| cfg.transform.default_trajectories()) == Trajectories::Joint,
            quant_bits: cfg.quant_bits,
            analysed: Default::default(),
            dev2: deviation2(seq).max(f64::MIN_POSITIVE),
        })
    }

    fn ranges(&self, k: usize) -> Vec<Range<usize>> {
        cluster::segment(&self.curvature, k, self.cfg.min_cluster_len)
    }
}

/// A stream before rate control: base layer (index without offsets) and all chunks.
struct Built {
    base: BaseLayer,
    chunks: Vec<Vec<u8>>,
    /// Keep only levels below this.
    planes: Option<u8>,
    /// Per cluster: what the reconstruction is compared with, for [`measure`].
    truth: Vec<Truth>,
}

/// A cluster's rotated trajectories minus the decoder's mean trajectories, per group (see
/// `pca::groups`), and their squared norms.
struct Truth {
    centred: [DMatrix<f64>; 3],
    norm2: [f64; 3],
}

/// Per-cluster analysis (before quantization).
struct Analysis {
    range: Range<usize>,
    rotation: pca::Rotation,
    traj: [DMatrix<f64>; 3],
    /// Exact mean trajectories, per axis.
    means: [Vec<f64>; 3],
    /// Principal trajectories of every group (all candidates; callers keep the first p).
    bases: [DMatrix<f64>; 3],
    /// RMS over vertices of every candidate coefficient row, per group.
    rms: [Vec<f64>; 3],
}

/// From this many coefficients (N x c) on, a cluster of a file without a budget is coded as two
/// CSPECK streams, its finest band on its own (`transform::group_bands`), which decoders run on
/// two cores. Below it the decode time saved is worth less than the second stream's index
/// records; a file cut to a budget decodes fast anyway, and there the second stream's cut costs
/// error (samba at 1.21 bpfv: KG 0.1491 % with two streams, 0.147 % with one).
const TWO_STREAMS: usize = 1 << 20;

/// Step 1 of [`build`], for one cluster count: rotation and trajectory PCA per cluster, the
/// largest PCA coefficient (the step is it / 2^q) and the largest weighted transform
/// coefficient (the stream's level count). The same for every candidate of a search, so
/// [`analyse`] keeps the last one: the PCAs were 35 % of a budgeted encode's time.
struct Analyses {
    k: usize,
    clusters: Vec<Analysis>,
    max_coef: f64,
    /// Largest |transform coefficient x band weight|, estimated with the unquantized bases of
    /// the components that can reach the top plane.
    max_weighted: f64,
}

impl Analyses {
    /// The quantization step at q.
    fn step(&self, ctx: &Context) -> f64 {
        let q = ctx.quant_bits as i32;
        if self.max_coef > 0.0 { self.max_coef / f64::powi(2.0, q) } else { ctx.seq.bbox_diagonal().max(1.0) * 1e-9 }
    }

    /// The number of bit-plane levels the stream will have at q: the bit length of the largest
    /// weighted coefficient. It exceeds q + 1 by the transform's largest band weight (4 lifting
    /// levels: 19 levels at q = 16 on cow; 6 levels: 22). The level search and the side info's
    /// design follow it, so that deep transforms can be designed for their last levels: with
    /// q + 1 assumed instead, 6 lifting levels at `--bpfv 1.21` on cow found no design that fit,
    /// raised q to 24 and ended at KG 0.79 % (0.39 % now).
    fn levels(&self, ctx: &Context) -> i32 {
        speck::bit_len((self.max_weighted / self.step(ctx)).round().min(f64::from(u32::MAX)) as u32) as i32
    }
}

fn analyse(ctx: &Context, k: usize) -> std::rc::Rc<Analyses> {
    if let Some(a) = ctx.analysed.borrow().as_ref().filter(|a| a.k == k) {
        return a.clone();
    }
    let seq = ctx.seq;
    let n = seq.vertex_count();
    let ranges = ctx.ranges(k);
    let mut max_coef = 0.0f64;
    let mut max_weighted = 0.0f64;
    let mut clusters = Vec::with_capacity(ranges.len());
    for r in &ranges {
        let frames = &seq.positions()[r.start * n..r.end * n];
        // The decoder gets U_k as f32: rotate with exactly that.
        let rotation = pca::rotation(frames, n).map(|row| row.map(|x| x as f32 as f64));
        let traj = pca::trajectories(frames, n, &rotation);
        let centred = traj.each_ref().map(pca::mean_centre);
        let means = centred.each_ref().map(|c| c.0.clone());
        let groups = pca::groups(centred.map(|c| c.1), ctx.joint);
        let mut bases: [DMatrix<f64>; 3] = Default::default();
        let mut rms: [Vec<f64>; 3] = Default::default();
        for g in 0..3 {
            let (basis, eigenvalues) = pca::principal(&groups[g]);
            max_coef = max_coef.max(pca::project(&basis, &groups[g]).amax());
            rms[g] = eigenvalues.iter().map(|l| (l / n as f64).sqrt()).collect();
            bases[g] = basis;
        }
        // The components that can reach the top plane, through the transform.
        let top: [DMatrix<f64>; 3] = std::array::from_fn(|g| {
            let p = rms[g].iter().take(32.min(bases[g].ncols())).take_while(|&&r| r > 0.0 && r >= rms[g][0] / 64.0).count();
            bases[g].columns(0, p).clone_owned()
        });
        let (x, c) = signals(top.each_ref(), &groups, n);
        if c > 0 {
            for (b, band) in ctx.spatial.forward(&x, c).iter().enumerate() {
                let w = ctx.weights[b] as f64;
                max_weighted = band.iter().fold(max_weighted, |m, &y| m.max((y * w).abs()));
            }
        }
        clusters.push(Analysis { range: r.clone(), rotation, traj, means, bases, rms });
    }
    let a = std::rc::Rc::new(Analyses { k, clusters, max_coef, max_weighted });
    *ctx.analysed.borrow_mut() = Some(a.clone());
    a
}

/// The PCA coefficients of `centred` on `bases` (per group), N x c vertex-major with c the
/// total column count (`x[v * c + j]`, group 0's components first), and c.
fn signals(bases: [&DMatrix<f64>; 3], centred: &[DMatrix<f64>; 3], n: usize) -> (Vec<f64>, usize) {
    let c: usize = bases.iter().map(|b| b.ncols()).sum();
    let mut x = vec![0.0f64; n * c];
    let mut col0 = 0;
    for g in 0..3 {
        let s = pca::project(bases[g], &centred[g]);
        for j in 0..bases[g].ncols() {
            for v in 0..n {
                x[v * c + col0 + j] = s[(j, v)];
            }
        }
        col0 += bases[g].ncols();
    }
    (x, c)
}

/// `factors[i]` scales cluster i's component threshold (missing: 1).
fn build(ctx: &Context, k: usize, planes: Option<u8>, factors: &[f64]) -> Result<Built, Error> {
    let seq = ctx.seq;
    let cfg = ctx.cfg;
    let n = seq.vertex_count();
    let analysed = analyse(ctx, k);
    let (analyses, step) = (&analysed.clusters, analysed.step(ctx));
    let q = ctx.quant_bits as i32;
    // Bits below the kept planes are never sent: size p and side info for the coarsest step used.
    // The side info is at its finest for the last three levels (measured with 4 lifting levels).
    let design = (q + 1).max(analysed.levels(ctx) - 2);
    let kept_levels = planes.map_or(design, |p| (p as i32).min(design));
    let side_step = step * f64::powi(2.0, design - kept_levels);

    // 2. Per cluster: p, side info, coefficients, transform, quantization, coding.
    let band_lens = ctx.spatial.band_lens();
    let bands = band_lens.len();
    let mut records = Vec::with_capacity(analyses.len());
    let mut sides = Vec::with_capacity(analyses.len());
    let mut pending = Vec::with_capacity(analyses.len());
    let mut nbps = Vec::with_capacity(analyses.len());
    let mut truth = Vec::with_capacity(analyses.len());
    for (i, an) in analyses.iter().enumerate() {
        let m = an.range.len();
        let threshold = side_step * factors.get(i).copied().unwrap_or(1.0);
        let p: [usize; 3] = std::array::from_fn(|g| choose_p(&an.rms[g], cfg.components, threshold, an.bases[g].nrows().min(n)));
        let bases: [DMatrix<f64>; 3] = std::array::from_fn(|g| an.bases[g].columns(0, p[g]).clone_owned());
        let rms: [Vec<f64>; 3] = std::array::from_fn(|g| an.rms[g][..p[g]].to_vec());
        let (blob, _, dq_means) = side::encode_frame(&an.rotation, &an.means, step);
        sides.push(blob);
        let qb: [side::QuantBasis; 3] = std::array::from_fn(|a| side::quantize_basis(&bases[a], &rms[a], side_step));

        // Coefficients against the decoder's (quantized) mean and basis.
        let centred = pca::groups(std::array::from_fn(|a| pca::subtract_mean(&an.traj[a], &dq_means[a])), ctx.joint);
        let (x, c) = signals(qb.each_ref().map(|b| &b.matrix), &centred, n);
        let band_data = ctx.spatial.forward(&x, c);
        let groups = if cfg.band_chunks {
            bands
        } else if n * c >= TWO_STREAMS && cfg.coder.is_embedded() && cfg.budget.is_none() {
            bands.min(2)
        } else {
            1
        };
        truth.push(Truth { norm2: std::array::from_fn(|a| centred[a].norm_squared()), centred });
        let mut group_coefs = Vec::with_capacity(groups);
        let mut group_channels = Vec::with_capacity(groups);
        for bs in group_bands(groups, bands) {
            let mut q = Vec::with_capacity(bs.len() * n * c);
            let mut ch = Vec::new();
            for &b in &bs {
                let w = ctx.weights[b] as f64 / step;
                for j in 0..c {
                    for pos in 0..band_lens[b] {
                        q.push(quantize(band_data[b][pos * c + j] * w));
                    }
                    ch.push(band_lens[b]);
                }
            }
            group_coefs.push(q);
            group_channels.push(ch);
        }
        let nbp = group_coefs.iter().map(|q| speck::plane_count(q)).max().unwrap_or(0);
        let planes: Vec<Vec<Vec<u8>>> = match cfg.coder {
            Coder::Speck => group_coefs.iter().zip(&group_channels).map(|(q, ch)| speck::encode(q, ch, nbp)).collect(),
            Coder::SpeckAdaptive => group_coefs
                .iter()
                .zip(&group_channels)
                .map(|(q, ch)| speck::encode_coded(q, ch, nbp, speck::Coder::Siblings))
                .collect(),
            Coder::Range => group_coefs.iter().zip(&group_channels).map(|(q, ch)| vec![plain::encode(q, ch)]).collect(),
        };
        let nbp = if cfg.coder == Coder::Range { 1 } else { nbp };
        nbps.push(nbp);
        pending.push((qb, p, planes, group_coefs, group_channels, nbp, c));
        records.push(ClusterRecord {
            start: an.range.start as u32,
            len: m as u32,
            components: p.map(|x| x as u16),
            planes: nbp,
            groups: groups as u8,
        });
    }

    // 3. Level-major chunk order: level l of every cluster has the same threshold, so any
    // prefix is uniform quality over the whole animation.
    let levels = nbps.iter().copied().max().unwrap_or(0);
    // The columns are complete at the design's last level (the step side_step stands for).
    let last = (kept_levels - 1) as usize;
    let mut coded: Vec<Vec<Vec<Vec<u8>>>> = pending // [cluster][group][plane]
        .into_iter()
        .map(|(qb, p, planes, coefs, channels, nbp, c)| {
            let target = last.saturating_sub((levels - nbp) as usize).min(nbp.max(1) as usize - 1);
            with_columns(&qb, &p, planes, &coefs, &channels, nbp, c, target)
        })
        .collect();
    let mut index = Vec::new();
    let mut chunks = Vec::new();
    for level in 0..levels {
        for (k, planes) in coded.iter_mut().enumerate() {
            let first = levels - nbps[k];
            if level < first {
                continue;
            }
            for (g, gp) in planes.iter_mut().enumerate() {
                if let Some(data) = gp.get_mut((level - first) as usize) {
                    index.push(ChunkRecord {
                        offset: 0,
                        len: data.len() as u32,
                        crc: 0,
                        cluster: k as u16,
                        group: g as u8,
                        level,
                        span: 1,
                        kg_after: f32::NAN,
                    });
                    chunks.push(std::mem::take(data));
                }
            }
        }
    }
    let header = Header {
        vertices: n as u32,
        frames: seq.frame_count() as u32,
        triangles: seq.faces().len() as u32,
        coder: match cfg.coder {
            Coder::Range => 0,
            Coder::Speck => 1,
            Coder::SpeckAdaptive => 3,
        },
        quant_bits: ctx.quant_bits,
        levels,
        step,
        side_step,
        bbox_diagonal: seq.bbox_diagonal(),
        transform: ctx.spec,
        joint: ctx.joint,
        weights: ctx.weights.clone(),
    };
    let base = BaseLayer { header, connectivity: ctx.connectivity.clone(), clusters: records, side: sides, chunks: index };
    Ok(Built { base, chunks, planes, truth })
}

/// Prefixes every plane with its column blob (format.md, section 3): column j of an axis is
/// introduced by the first plane in which its component (or a later one of the same axis:
/// columns arrive in index order) has a significant coefficient, coarse enough that one bit per
/// plane refines it to its target precision at plane `target`.
#[allow(clippy::too_many_arguments)]
fn with_columns(
    qb: &[side::QuantBasis; 3],
    p: &[usize; 3],
    planes: Vec<Vec<Vec<u8>>>,
    group_coefs: &[Vec<i32>],
    group_channels: &[Vec<usize>],
    nbp: u8,
    c: usize,
    target: usize,
) -> Vec<Vec<Vec<u8>>> {
    // Largest magnitude of every signal over all groups and bands (channels cycle over signals).
    let mut peak = vec![0u32; c];
    for (q, ch) in group_coefs.iter().zip(group_channels) {
        let mut at = 0;
        for (i, &len) in ch.iter().enumerate() {
            let m = q[at..at + len].iter().map(|k| k.unsigned_abs()).max().unwrap_or(0);
            peak[i % c.max(1)] = peak[i % c.max(1)].max(m);
            at += len;
        }
    }
    // intro[a][i]: columns of axis a needed once plane i is in.
    let first_plane = |s: usize| (peak[s] > 0).then(|| nbp.saturating_sub((32 - peak[s].leading_zeros()) as u8));
    let mut intro = [vec![0usize; nbp as usize], vec![0; nbp as usize], vec![0; nbp as usize]];
    let mut col0 = 0;
    for a in 0..3 {
        for j in 0..p[a] {
            if let Some(i) = first_plane(col0 + j) {
                let i = (i as usize).min(nbp as usize - 1);
                for v in &mut intro[a][i..] {
                    *v = (*v).max(j + 1);
                }
            }
        }
        col0 += p[a];
    }
    let mut columns = side::ColumnEncoder::new(qb);
    planes
        .into_iter()
        .enumerate()
        .map(|(g, gp)| {
            gp.into_iter()
                .enumerate()
                .map(|(i, plane)| {
                    let now: [usize; 3] = std::array::from_fn(|a| intro[a].get(i).copied().unwrap_or(p[a]));
                    let blob = if g == 0 {
                        columns.unit(now, target.saturating_sub(i) as u32)
                    } else {
                        Vec::new()
                    };
                    let mut unit = Vec::with_capacity(10 + blob.len() + plane.len());
                    for v in now {
                        unit.extend_from_slice(&(v as u16).to_le_bytes());
                    }
                    unit.extend_from_slice(&(blob.len() as u32).to_le_bytes());
                    unit.extend_from_slice(&blob);
                    unit.extend_from_slice(&plane);
                    unit
                })
                .collect()
        })
        .collect()
}

fn quantize(y: f64) -> i32 {
    // Midtread; magnitudes are bounded by 2^(q+1) * transform gain, far below i32::MAX.
    y.round().clamp(-(1 << 30) as f64, (1 << 30) as f64) as i32
}

/// p for one axis (see [`Components`]).
fn choose_p(rms: &[f64], c: Components, step: f64, cap: usize) -> usize {
    let cap = cap.min(rms.len());
    match c {
        Components::Fixed(p) => p.min(cap),
        // Measured on cow (1.21 / 2.68 / 5.74 bpfv): thresholds of 0.5, 1, 2, 4 steps gave KG
        // 0.636 / 0.265 / 0.087, 0.632 / 0.263 / 0.087, 0.623 / 0.260 / 0.086, 0.610 / 0.263 / 0.087.
        Components::Auto => rms.iter().take(cap).take_while(|&&r| r >= 2.0 * step).count(),
    }
}

/// How much of the index to fill with measured KG errors.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Index {
    /// Every chunk (the file that is returned).
    Full,
    /// Only the last chunk (a candidate in a search: only its final quality matters).
    Last,
}

/// Rate control and KG measurement, then the container bytes and their final KG.
fn finish(ctx: &Context, mut built: Built, index: Index) -> Result<Candidate, Error> {
    let cfg = ctx.cfg;
    let seq = ctx.seq;
    if let Some(planes) = built.planes {
        let keep: Vec<bool> = built.base.chunks.iter().map(|c| c.level < planes).collect();
        retain(&mut built, &keep);
    }
    // Full: every chunk's KG is measured here and stays valid for the chunks a budget keeps
    // whole; `cut` marks a last chunk cut short, `known` the whole file's KG once measured.
    let kg0 = if index == Index::Full { make_monotone(ctx, &mut built)? } else { f64::NAN };
    let (mut cut, mut known) = (false, None);
    let budget = match cfg.budget {
        Some(Budget::Bpfv(r)) => Some(Budget::Bytes((r * (seq.vertex_count() * seq.frame_count()) as f64 / 8.0).floor() as u64)),
        b => b,
    };
    match budget {
        Some(Budget::Bytes(b)) => {
            let base_len = container::write(&built.base, &[]).len() as u64;
            let record = container::CHUNK_RECORD_LEN as u64;
            if base_len > b {
                return Err(ConfigError(format!("budget of {b} bytes is below the base layer ({base_len} bytes)")).into());
            }
            let mut total = base_len;
            let mut keep = 0usize;
            let mut cut_len = None;
            for c in &built.chunks {
                let need = record + c.len() as u64;
                if total + need <= b {
                    total += need;
                    keep += 1;
                } else {
                    // The rest of the budget goes to a prefix of this chunk (CSPECK is embedded),
                    // if it holds more than the chunk's basis columns.
                    let room = b.saturating_sub(total + record) as usize;
                    if room > plane_start(c, built.base.chunks[keep].span) {
                        cut_len = Some(room);
                    }
                    break;
                }
            }
            if let Some(len) = cut_len {
                built.chunks[keep].truncate(len);
                built.base.chunks[keep].len = len as u32;
                keep += 1;
                cut = true;
            }
            let mask: Vec<bool> = (0..built.chunks.len()).map(|i| i < keep).collect();
            retain(&mut built, &mask);
        }
        Some(Budget::Kg(target)) => {
            // The shortest prefix that meets the target: chunk by chunk in file order.
            let mut replay = Replay::new(ctx, &built)?;
            while replay.kg(&built) > target && replay.applied < built.chunks.len() {
                replay.apply(&built, replay.applied, None)?;
            }
            let lo = replay.applied;
            let mask: Vec<bool> = (0..built.chunks.len()).map(|i| i < lo).collect();
            retain(&mut built, &mask);
            known = Some(replay.kg(&built));
            // The last chunk is an embedded stream: keep its shortest prefix that still meets
            // the target (to 1/256 of the chunk), as a byte budget would cut it.
            if lo > 0 && known.is_some_and(|kg| kg <= target) {
                let last = lo - 1;
                // Cuts of the last chunk start from the state before it (replayed again rather
                // than copied at every chunk of the scan: the copy is the whole coefficient state).
                let mut replay = Replay::new(ctx, &built)?;
                for i in 0..last {
                    replay.apply(&built, i, None)?;
                }
                let before = replay.snapshot(&built);
                let full = built.chunks[last].len();
                let (mut short, mut long) = (plane_start(&built.chunks[last], built.base.chunks[last].span), full);
                let tolerance = (full / 256).max(16);
                while long - short > tolerance {
                    let mid = (short + long) / 2;
                    replay.restore(&before);
                    replay.apply(&built, last, Some(mid))?;
                    let kg = replay.kg(&built);
                    if kg <= target {
                        (long, known) = (mid, Some(kg));
                    } else {
                        short = mid;
                    }
                }
                if long < full {
                    built.chunks[last].truncate(long);
                    built.base.chunks[last].len = long as u32;
                    cut = true;
                }
            }
        }
        _ => {}
    }
    let n = built.chunks.len();
    // The error of the whole file, unless the budget's search measured it or nothing changed.
    let whole = |built: &Built| match known {
        Some(kg) => Ok(kg),
        None => prefix_kg(ctx, built, n),
    };
    match index {
        Index::Full if n >= 1 => {
            if cut {
                built.base.chunks[n - 1].kg_after = whole(&built)? as f32;
            }
            // A chunk cut by the budget may raise the error: then it goes.
            let before = if n >= 2 { built.base.chunks[n - 2].kg_after } else { kg0 as f32 };
            if built.base.chunks[n - 1].kg_after > before {
                built.chunks.pop();
                built.base.chunks.pop();
            }
        }
        Index::Full => {}
        Index::Last => {
            let kg = whole(&built)?;
            if let Some(last) = built.base.chunks.last_mut() {
                last.kg_after = kg as f32;
            }
        }
    }
    // The KG the index records for the whole file (NaN without chunks).
    let kg = built.base.chunks.last().map_or(f64::NAN, |c| c.kg_after as f64);
    let refs: Vec<&[u8]> = built.chunks.iter().map(Vec::as_slice).collect();
    Ok(Candidate { bytes: container::write(&built.base, &refs), kg })
}

/// Where the first plane's CSPECK bytes start in a chunk (after its unit header and columns).
fn plane_start(chunk: &[u8], span: u8) -> usize {
    let at = if span > 1 { 4 } else { 0 };
    let blob = chunk.get(at + 6..at + 10).map_or(0, |b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize);
    at + 10 + blob
}

fn retain(built: &mut Built, keep: &[bool]) {
    let mut it = keep.iter();
    built.chunks.retain(|_| *it.next().unwrap_or(&false));
    let mut it = keep.iter();
    built.base.chunks.retain(|_| *it.next().unwrap_or(&false));
}

/// Runs the decoder's model over the chunks in file order and records the KG error after each.
/// Returns the KG error before the first chunk (the base layer alone).
fn measure(ctx: &Context, built: &mut Built) -> Result<f64, Error> {
    let mut replay = Replay::new(ctx, built)?;
    let kg0 = replay.kg(built);
    for i in 0..built.chunks.len() {
        replay.apply(built, i, None)?;
        built.base.chunks[i].kg_after = replay.kg(built) as f32;
    }
    Ok(kg0)
}

/// The decoder's model fed with a file's chunks in order, and the KG error of what it holds:
/// one pass serves every prefix (no prefix is replayed from the base layer). Errors are
/// computed when asked for: each needs B^T t again once a chunk has changed the basis.
struct Replay {
    model: Model,
    cache: Projections,
    /// Squared error per cluster, `None` once a chunk has changed the cluster.
    err: Vec<Option<f64>>,
    dev2: f64,
    /// Chunks applied so far.
    applied: usize,
}

/// A [`Replay`] before its next chunk, to try several cuts of that chunk.
struct Snapshot {
    cluster: usize,
    state: crate::decode::ClusterState,
    err: Option<f64>,
    applied: usize,
}

impl Replay {
    fn new(ctx: &Context, built: &Built) -> Result<Replay, Error> {
        let model = Model::new(&built.base, &Limits::default())?;
        let err = vec![None; model.clusters.len()];
        Ok(Replay { model, cache: Projections::default(), err, dev2: ctx.dev2, applied: 0 })
    }

    /// The KG error (percent) of the chunks applied so far.
    fn kg(&mut self, built: &Built) -> f64 {
        let mut total = 0.0;
        for k in 0..self.err.len() {
            total += *self.err[k].get_or_insert_with(|| self.cache.error(built, &mut self.model, k));
        }
        100.0 * (total / self.dev2).sqrt()
    }

    /// Applies chunk `i` (the next one), or its first `len` bytes.
    fn apply(&mut self, built: &Built, i: usize, len: Option<usize>) -> Result<(), Error> {
        let mut rec = built.base.chunks[i];
        let data = &built.chunks[i][..len.unwrap_or(built.chunks[i].len())];
        rec.len = data.len() as u32;
        self.model.apply(&rec, data).map_err(crate::error::FormatError::from)?;
        self.err[rec.cluster as usize] = None;
        self.applied = i + 1;
        Ok(())
    }

    /// The state that the next chunk's cluster has before it.
    fn snapshot(&self, built: &Built) -> Snapshot {
        let cluster = built.base.chunks[self.applied].cluster as usize;
        Snapshot { cluster, state: self.model.clusters[cluster].clone(), err: self.err[cluster], applied: self.applied }
    }

    fn restore(&mut self, s: &Snapshot) {
        self.model.clusters[s.cluster] = s.state.clone();
        self.err[s.cluster] = s.err;
        self.applied = s.applied;
    }
}

/// The squared error of a cluster's reconstruction, computed without reconstructing it.
///
/// Per axis, with t the centred trajectories (m x N), B the decoder's current basis (its
/// columns orthonormal, or zero where not received) and s' its coefficients (p x N):
/// ||t - B s'||^2 = ||t||^2 - 2 <B^T t, s'> + sum_j ||B_j||^2 ||s'_j||^2; U_k is a rotation.
/// B^T t changes only when columns arrive or refine, so it is cached per cluster.
#[derive(Default)]
struct Projections {
    /// Per cluster: the basis B and B^T t, per axis.
    cached: Vec<Option<(Axes, Axes)>>,
}

type Axes = [DMatrix<f64>; 3];

impl Projections {
    fn error(&mut self, built: &Built, model: &mut Model, k: usize) -> f64 {
        let x = model.signals(k);
        let (Some(truth), Some(bases)) = (built.truth.get(k), model.bases(k)) else { return 0.0 };
        if self.cached.len() <= k {
            self.cached.resize_with(k + 1, || None);
        }
        let fresh = !matches!(&self.cached[k], Some((b, _)) if b == bases);
        if fresh {
            let g = std::array::from_fn(|a| bases[a].transpose() * &truth.centred[a]);
            self.cached[k] = Some((bases.clone(), g));
        }
        let Some((_, g)) = &self.cached[k] else { return 0.0 };
        let n = truth.centred[0].ncols();
        let c: usize = bases.iter().map(|b| b.ncols()).sum();
        let mut total = 0.0;
        let mut col0 = 0;
        for a in 0..3 {
            let p = bases[a].ncols();
            // Vertex by vertex: column v of g and vertex v's signals are both contiguous.
            let (mut cross, mut energy) = (vec![0.0; p], vec![0.0; p]);
            for v in 0..n {
                let gv = &g[a].as_slice()[v * p..(v + 1) * p];
                let sv = &x[v * c + col0..v * c + col0 + p];
                for (((cj, e), &gj), &s) in cross.iter_mut().zip(energy.iter_mut()).zip(gv).zip(sv) {
                    *cj += gj * s;
                    *e += s * s;
                }
            }
            let cross: f64 = cross.iter().sum();
            let energy: f64 = energy.iter().enumerate().map(|(j, e)| bases[a].column(j).norm_squared() * e).sum();
            total += truth.norm2[a] - 2.0 * cross + energy;
            col0 += p;
        }
        total.max(0.0)
    }
}

/// Makes the KG error non-increasing along the file order. CSPECK lowers the error of the
/// weighted coefficients at every plane, but the transforms are not orthogonal: rarely (seen
/// at the first planes of short clusters) a plane raises the signal error. Such a chunk is
/// merged with the next chunk of its stream, so no boundary shows the rise; a last chunk that
/// raises the error is dropped (it only makes things worse).
fn make_monotone(ctx: &Context, built: &mut Built) -> Result<f64, Error> {
    // Every pass removes a chunk, and a file without chunks passes.
    loop {
        let kg0 = measure(ctx, built)?;
        let mut prev = kg0 as f32;
        let bad = built.base.chunks.iter().position(|c| {
            let rise = c.kg_after > prev;
            prev = c.kg_after;
            rise
        });
        let Some(i) = bad else { return Ok(kg0) };
        let rec = built.base.chunks[i];
        let next = (i + 1..built.chunks.len())
            .find(|&j| built.base.chunks[j].cluster == rec.cluster && built.base.chunks[j].group == rec.group);
        if let Some(j) = next {
            let rj = built.base.chunks[j];
            let mut planes: Vec<Vec<u8>> = split_units(&built.chunks[i], rec.span).into_iter().map(<[u8]>::to_vec).collect();
            planes.extend(split_units(&built.chunks[j], rj.span).into_iter().map(<[u8]>::to_vec));
            built.chunks[j] = join_units(&planes);
            built.base.chunks[j].level = rec.level;
            built.base.chunks[j].span = rec.span + rj.span;
            built.base.chunks[j].len = built.chunks[j].len() as u32;
        }
        built.chunks.remove(i);
        built.base.chunks.remove(i);
    }
}

/// KG error (percent) after the first `count` chunks.
fn prefix_kg(ctx: &Context, built: &Built, count: usize) -> Result<f64, Error> {
    let mut replay = Replay::new(ctx, built)?;
    for i in 0..count {
        replay.apply(built, i, None)?;
    }
    Ok(replay.kg(built))
}

/// ||A - E(A)||_F^2 with per-frame centroids (the KG denominator).
fn deviation2(seq: &Sequence) -> f64 {
    let n = seq.vertex_count();
    let mut total = 0.0;
    for f in 0..seq.frame_count() {
        let fr = seq.frame(f);
        let c: [f64; 3] = std::array::from_fn(|a| fr.iter().map(|p| p[a] as f64).sum::<f64>() / n as f64);
        total += fr.iter().map(|p| (0..3).map(|a| (p[a] as f64 - c[a]).powi(2)).sum::<f64>()).sum::<f64>();
    }
    total
}
