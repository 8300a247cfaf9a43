//! Step 2 of a candidate, per cluster: p, side info, coefficients against the decoder's
//! quantized mean and basis, spatial transform, quantization, CSPECK (or the plain range
//! coder), and the basis columns put into the units of band group 0 (format.md, section 3).

use super::analysis::{signals, Analyses, Analysis, Motion};
use super::reference::{Chosen, Keys};
use super::Context;
use crate::config::{Coder, Components};
use crate::container::ClusterRecord;
use crate::model::KeyCoefs;
use crate::transform::group_bands;
use crate::{pca, plain, side, speck};
use nalgebra::DMatrix;
use std::sync::Arc;

/// From this many coefficients (N x c) on, a cluster of a file without a budget is coded as two
/// CSPECK streams, its finest band on its own (`transform::group_bands`), which decoders run on
/// two cores. Below it the decode time saved is worth less than the second stream's index
/// records; a file cut to a budget decodes fast anyway, and there the second stream's cut costs
/// error (`docs/experiments.md`, the pipeline's coefficients entry, has the figures).
pub(super) const TWO_STREAMS: usize = 1 << 20;

/// What every cluster of one candidate shares.
pub(super) struct Design {
    pub step: f64,
    /// The step the side info is quantized for (>= step when only the top planes are kept).
    pub side_step: f64,
    /// Levels the side info is designed for: the columns are complete at the last of them.
    pub kept_levels: i32,
    /// Levels the file keeps, if not all.
    pub planes: Option<u8>,
}

impl Design {
    /// Bits below the kept planes are never sent: p and the side info are sized for the
    /// coarsest step used. The side info is at its finest for the last three levels.
    pub fn new(ctx: &Context, analysed: &Analyses, planes: Option<u8>) -> Design {
        let step = analysed.step(ctx);
        let q = ctx.quant_bits as i32;
        let design = (q + 1).max(analysed.levels(ctx) - 2);
        let kept_levels = planes.map_or(design, |p| (p as i32).min(design));
        Design { step, side_step: step * f64::powi(2.0, design - kept_levels), kept_levels, planes }
    }
}

/// A cluster's rotated trajectories minus the decoder's mean trajectories, per group (see
/// `pca::group_rows`; f32, as the encoder keeps them), and their squared norms: what its
/// reconstruction is compared with.
pub(super) struct Truth {
    pub centred: [DMatrix<f32>; 3],
    pub norm2: [f64; 3],
}

impl Truth {
    /// The truth of a cluster's motion against the means the decoder gets at `step` (its
    /// side info, returned too): the exactly centred trajectories moved by the difference of
    /// the two means, in place.
    pub fn new(ctx: &Context, mut centred: [DMatrix<f32>; 3], motion: &Motion, step: f64) -> (Truth, Vec<u8>) {
        let (blob, _, dq_means) = side::encode_frame(&motion.rotation, &motion.means, step);
        let shift: [Vec<f64>; 3] = std::array::from_fn(|a| motion.means[a].iter().zip(&dq_means[a]).map(|(mu, dq)| dq - mu).collect());
        pca::centre_in_place(&mut centred, &shift, ctx.joint);
        let norm2 = std::array::from_fn(|a| centred[a].iter().map(|&x| x as f64 * x as f64).sum());
        (Truth { norm2, centred }, blob)
    }
}

/// One cluster's stream: its record, side info and units (per band group, per plane; units of
/// group 0 carry the basis columns), its truth, and its prediction if it has one.
pub(super) struct ClusterStream {
    pub record: ClusterRecord,
    pub side: Vec<u8>,
    pub units: Vec<Vec<Vec<u8>>>,
    pub truth: Truth,
    pub prediction: Option<Chosen>,
}

/// Builds cluster `an` (number `index`) for a stream of `levels` levels (the largest plane
/// count of all the candidate's clusters), predicted from a key of `keys` where that pays.
/// `factor` scales its component threshold ([`choose_p`]). Returns the cluster's own plane
/// count instead if it exceeds `levels`.
pub(super) fn cluster(
    ctx: &Context,
    an: Arc<Analysis>,
    (index, keys): (usize, &Keys),
    design: &Design,
    factor: f64,
    levels: u8,
) -> Result<ClusterStream, u8> {
    let cfg = ctx.cfg;
    let n = ctx.src.vertex_count();
    let step = design.step;
    let m = an.motion.range.len();
    let threshold = design.side_step * factor;
    let p: [usize; 3] = std::array::from_fn(|g| choose_p(&an.rms[g], cfg.components, threshold, an.bases[g].nrows().min(n)));
    let bases: [DMatrix<f64>; 3] = std::array::from_fn(|g| an.bases[g].columns(0, p[g]).clone_owned());
    let rms: [Vec<f64>; 3] = std::array::from_fn(|g| an.rms[g][..p[g]].to_vec());
    // An analysis nobody else holds gives its trajectories to the truth (no copy).
    let (an, (truth, side)) = match Arc::try_unwrap(an) {
        Ok(mut own) => {
            let centred = std::mem::take(&mut own.motion.centred);
            let t = Truth::new(ctx, centred, &own.motion, step);
            (Arc::new(own), t)
        }
        Err(shared) => {
            let t = Truth::new(ctx, shared.motion.centred.clone(), &shared.motion, step);
            (shared, t)
        }
    };
    let qb: [side::QuantBasis; 3] = std::array::from_fn(|a| side::quantize_basis(&bases[a], &rms[a], design.side_step));

    // Coefficients against the decoder's (quantized) mean and basis.
    let (x, c) = signals(qb.each_ref().map(|b| &b.matrix), &truth.centred, n);
    let band_data = ctx.spatial.forward(x, c);
    let band_lens = ctx.spatial.band_lens();
    let bands = band_lens.len();
    let groups = if cfg.band_chunks {
        bands
    } else if n * c >= ctx.two_streams && cfg.coder.is_embedded() && cfg.budget.is_none() {
        bands.min(2)
    } else {
        1
    };
    // Weighted coefficients per band, channel-major (a band's layout within a stream).
    // Each band's vertex-major data is dropped once it is laid out.
    let y: Vec<Vec<f64>> = band_data
        .into_iter()
        .enumerate()
        .map(|(b, data)| {
            let (w, len) = (ctx.weights[b] as f64 / step, band_lens[b]);
            let mut v = vec![0.0; len * c];
            for (pos, row) in data.chunks_exact(c.max(1)).enumerate().take(len) {
                for (j, &x) in row.iter().enumerate() {
                    v[j * len + pos] = x * w;
                }
            }
            v
        })
        .collect();
    // The threshold of the file's last kept level (1 when every level is kept).
    let last_kept = design.planes.map_or(1.0, |p| f64::powi(2.0, (levels as i32 - p as i32).max(0)));
    let (prediction, publish) = keys.choose(index, &y, c, last_kept);
    let total: Vec<Vec<i32>> = y.iter().map(|v| v.iter().map(|&x| quantize(x)).collect()).collect();
    // What is coded: the coefficients, or their residual after the key's prediction.
    let residual: Option<Vec<Vec<i32>>> = match &prediction {
        Some(p) => {
            drop(publish);
            let neg: Vec<f64> = p.weights.iter().map(|w| -w).collect();
            Some(
                y.into_iter()
                    .enumerate()
                    .map(|(b, mut v)| {
                        if let Some(Some(kb)) = p.seen.bands.get(b) {
                            crate::predict::add_prediction(&mut v, kb, &neg, c, 1.0);
                        }
                        v.into_iter().map(quantize).collect()
                    })
                    .collect(),
            )
        }
        None => {
            drop(y);
            publish.key(|| KeyCoefs { bands: total.iter().map(|q| Some(q.iter().map(|&v| v as f64).collect())).collect(), signals: c });
            None
        }
    };
    let by_group = |per_band: &[Vec<i32>]| -> Vec<Vec<i32>> {
        group_bands(groups, bands).iter().map(|bs| bs.iter().flat_map(|&b| per_band[b].iter().copied()).collect()).collect()
    };
    let group_channels: Vec<Vec<usize>> =
        group_bands(groups, bands).iter().map(|bs| bs.iter().flat_map(|&b| std::iter::repeat_n(band_lens[b], c)).collect()).collect();
    let group_total = by_group(&total);
    drop(total);
    let group_coefs = residual.map(|r| by_group(&r));
    let group_coefs = group_coefs.as_ref().unwrap_or(&group_total);
    // A predicted cluster's stream starts where its whole coefficients would (its prediction
    // arrives with its planes: `predict.rs`).
    let nbp = group_coefs.iter().chain(&group_total).map(|q| speck::plane_count(q)).max().unwrap_or(0);
    // The range coder sends one chunk per cluster, at level 0 of a one-level stream.
    let stream_planes = if cfg.coder == Coder::Range { 1 } else { nbp };
    if stream_planes > levels {
        return Err(stream_planes);
    }
    let planes: Vec<Vec<Vec<u8>>> = match cfg.coder.bit_coder() {
        Some(coder) => group_coefs.iter().zip(&group_channels).map(|(q, ch)| speck::encode_coded(q, ch, nbp, coder)).collect(),
        None => group_coefs.iter().zip(&group_channels).map(|(q, ch)| vec![plain::encode(q, ch)]).collect(),
    };
    let nbp = stream_planes;
    // The columns are complete at the design's last level (the step side_step stands for).
    let last = (design.kept_levels - 1) as usize;
    let target = last.saturating_sub((levels.max(nbp) - nbp) as usize).min(nbp.max(1) as usize - 1);
    // Columns arrive with their components' first significant coefficients, predicted or not.
    let peak = peaks(&group_total, &group_channels, c);
    drop(group_total);
    let units = with_columns(&qb, &p, planes, &peak, (nbp, target), prediction.as_ref().map(|c| c.blob.as_slice()));
    let record = ClusterRecord {
        start: an.motion.range.start as u32,
        len: m as u32,
        components: p.map(|x| x as u16),
        planes: nbp,
        groups: groups as u8,
    };
    Ok(ClusterStream { record, side, units, truth, prediction })
}

/// Largest magnitude of every signal over all groups and bands (channels cycle over signals).
fn peaks(group_coefs: &[Vec<i32>], group_channels: &[Vec<usize>], c: usize) -> Vec<u32> {
    let mut peak = vec![0u32; c];
    for (q, ch) in group_coefs.iter().zip(group_channels) {
        let mut at = 0;
        for (i, &len) in ch.iter().enumerate() {
            let m = q[at..at + len].iter().map(|k| k.unsigned_abs()).max().unwrap_or(0);
            peak[i % c.max(1)] = peak[i % c.max(1)].max(m);
            at += len;
        }
    }
    peak
}

/// Prefixes every plane with its column blob (format.md, section 3): column j of an axis is
/// introduced by the first plane in which its component (or a later one of the same axis:
/// columns arrive in index order) has a significant coefficient, coarse enough that one bit per
/// plane refines it to its target precision at plane `target`. A predicted cluster's `weights`
/// end the column region of its first unit of band group 0 (then their u32 length).
fn with_columns(
    qb: &[side::QuantBasis; 3],
    p: &[usize; 3],
    planes: Vec<Vec<Vec<u8>>>,
    peak: &[u32],
    (nbp, target): (u8, usize),
    weights: Option<&[u8]>,
) -> Vec<Vec<Vec<u8>>> {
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
                    let mut blob = if g == 0 {
                        columns.unit(now, target.saturating_sub(i) as u32)
                    } else {
                        Vec::new()
                    };
                    if let (0, 0, Some(w)) = (g, i, weights) {
                        blob.extend_from_slice(w);
                        blob.extend_from_slice(&(w.len() as u32).to_le_bytes());
                    }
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

/// p for one group (see [`Components`]): under `Auto`, components whose RMS coefficient is at
/// least two steps (thresholds of 0.5 to 4 steps, measured on cow with per-axis PCA, were
/// within 4 % of each other at 1.21 / 2.68 / 5.74 bpfv).
fn choose_p(rms: &[f64], c: Components, step: f64, cap: usize) -> usize {
    let cap = cap.min(rms.len());
    match c {
        Components::Fixed(p) => p.min(cap),
        Components::Auto => rms.iter().take(cap).take_while(|&&r| r >= 2.0 * step).count(),
    }
}
