//! Step 2 of a candidate, per cluster: p, side info, coefficients against the decoder's
//! quantized mean and basis, spatial transform, quantization, CSPECK (or the plain range
//! coder), and the basis columns put into the units of stream 0 (format.md, section 3).

use super::analysis::{signals, Analyses, Analysis, Motion};
use super::reference::{Chosen, Keys};
use super::Context;
use crate::config::{Coder, Components};
use crate::container::ClusterRecord;
use crate::model::KeyCoefs;
use crate::transform::stream_channels;
use crate::{pca, plain, side, speck};
use nalgebra::DMatrix;
use std::sync::Arc;

/// Which clusters are coded as several CSPECK streams, so that decoders run them on several
/// cores: from `from` coefficients (N x c) on, a cluster of a file without a budget has two band
/// groups, its finest band on its own (`transform::group_bands`), each split into `split`
/// streams by signal (`transform::stream_channels`, format 2.6), unless it is predicted.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Streams {
    pub from: usize,
    pub split: u8,
}

impl Streams {
    /// A million coefficients, two streams per band group. Below a million the decode time
    /// saved is worth less than the extra streams' index records; a file cut to a budget
    /// decodes fast anyway, and there a second stream's cut costs error (`docs/experiments.md`,
    /// the pipeline's coefficients entry). Two per group: jump's full-quality file's CSPECK
    /// work on two cores 255 -> about 155 ms for 0.09 % more bytes (`transform::stream_channels`).
    pub const DEFAULT: Streams = Streams { from: 1 << 20, split: 2 };
}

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

/// One cluster's coded data: its record, side info and units (per stream, per plane; units of
/// stream 0 carry the basis columns), its truth, and its prediction if it has one.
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
    let several = n * c >= ctx.streams.from && cfg.coder.is_embedded() && cfg.budget.is_none();
    let groups = if cfg.band_chunks {
        bands
    } else if several {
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
    // A predicted cluster's prediction is applied per band at one threshold: not split.
    // A power of two (the format stores its log), at most 8 and at most c.
    let split = match (several, &prediction) {
        (true, None) => {
            let most = ctx.streams.split.clamp(1, 8).min(c.clamp(1, 8) as u8);
            1 << most.ilog2()
        }
        _ => 1,
    };
    let layout = stream_channels(groups, split as usize, bands, c);
    let by_group = |per_band: &[Vec<i32>]| -> Vec<Vec<i32>> {
        layout
            .iter()
            .map(|ch| ch.iter().flat_map(|&(b, j)| per_band[b][j * band_lens[b]..(j + 1) * band_lens[b]].iter().copied()).collect())
            .collect()
    };
    let group_channels: Vec<Vec<usize>> = layout.iter().map(|ch| ch.iter().map(|&(b, _)| band_lens[b]).collect()).collect();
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
    let peak = peaks(&group_total, &layout, &band_lens, c);
    drop(group_total);
    let units = with_columns(&qb, &p, planes, &peak, (nbp, target), prediction.as_ref().map(|c| c.blob.as_slice()));
    let record = ClusterRecord {
        start: an.motion.range.start as u32,
        len: m as u32,
        components: p.map(|x| x as u16),
        planes: nbp,
        groups: groups as u8,
        split,
    };
    Ok(ClusterStream { record, side, units, truth, prediction })
}

/// Largest magnitude of every signal over all streams and bands (`layout`: each stream's
/// channels as (band, signal)).
fn peaks(group_coefs: &[Vec<i32>], layout: &[Vec<(usize, usize)>], band_lens: &[usize], c: usize) -> Vec<u32> {
    let mut peak = vec![0u32; c];
    for (q, ch) in group_coefs.iter().zip(layout) {
        let mut at = 0;
        for &(b, j) in ch {
            let len = band_lens[b];
            let m = q[at..at + len].iter().map(|k| k.unsigned_abs()).max().unwrap_or(0);
            peak[j] = peak[j].max(m);
            at += len;
        }
    }
    peak
}

/// Prefixes every plane with its column blob (format.md, section 3): column j of an axis is
/// introduced by the first plane in which its component (or a later one of the same axis:
/// columns arrive in index order) has a significant coefficient, coarse enough that one bit per
/// plane refines it to its target precision at plane `target`. A predicted cluster's `weights`
/// end the column region of its first unit of stream 0 (then their u32 length).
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

#[cfg(test)]
mod tests {
    use super::Streams;
    use crate::config::{Components, EncoderConfig, Limits, Transform};
    use crate::encode::encode_streams_from;
    use crate::metrics::distortion;
    use crate::{container, decode, decode_prefix, ProgressiveDecoder};

    /// Splitting a band group's signals into streams (format 2.6) changes only the order in
    /// which the same CSPECK symbols travel: the full-quality file decodes bit for bit as the
    /// unsplit one, fed whole (streams on threads) or a chunk at a time, and every chunk
    /// boundary of it is a prefix that decodes, its index's KG never rising.
    #[test]
    fn split_streams_decode_as_the_unsplit_file() {
        let s = crate::synth::twisting_cylinder(24, 20, 30);
        // (signals, streams asked per band group, streams got: a power of two, at most 8 and c).
        for (c, split, got) in [(9, 2, 2), (9, 4, 4), (9, 9, 8), (3, 4, 2), (3, 3, 2)] {
            let cfg = EncoderConfig::default().with_components(Components::Fixed(c)).with_transform(Transform::Lifting { levels: 3 });
            let file = |split| encode_streams_from(&s, &cfg, Streams { from: 0, split }).unwrap();
            let want = decode(&file(1), &Limits::default()).unwrap();
            // Nine signals reconstruct the cylinder closely (three are there for the split rule).
            let kg = distortion(&s, want.positions()).kg;
            assert!(c < 9 || kg < 0.05, "c {c}: KG {kg}");
            let bytes = file(split);
            let (pre, base) = container::parse_head(&bytes, &Limits::default()).unwrap();
            let rec = base.clusters[0];
            let case = format!("c {c}, split {split}");
            assert_eq!((pre.minor, rec.groups, rec.split), (6, 2, got), "{case}");
            assert_eq!(base.chunks.iter().map(|c| c.group as usize).max(), Some(rec.streams() - 1), "{case}");
            assert_eq!(decode(&bytes, &Limits::default()).unwrap().positions(), want.positions(), "{case}");

            let mut d = ProgressiveDecoder::new(Limits::default());
            d.feed(0, &bytes[..pre.base_len as usize]).unwrap();
            let mut last = f32::INFINITY;
            for c in &base.chunks {
                let end = (c.offset + c.len as u64) as usize;
                d.feed(c.offset, &bytes[c.offset as usize..end]).unwrap();
                let prefix = decode_prefix(&bytes[..end], &Limits::default()).unwrap();
                assert_eq!(prefix.positions(), d.frames().unwrap(), "{case}: prefix to {end}");
                assert!(c.kg_after <= last, "{case}: KG rises to {} at {end}", c.kg_after);
                last = c.kg_after;
            }
            assert_eq!(d.frames().unwrap(), want.positions(), "{case}: a chunk at a time");
        }
    }
}
