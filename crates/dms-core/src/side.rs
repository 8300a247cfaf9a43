//! Side info of a cluster: the rotation U_k, the mean trajectories t_a and the bases B
//! (paper: "we use the arithmetic coding principle to encode the characteristic matrix B and t").
//!
//! Precision follows the error each quantity adds to the reconstruction, tied to the coefficient
//! step `step` (an equal-slope rule):
//! - a coefficient error e adds e^2 to the squared error (B is orthonormal); a channel of N
//!   coefficients quantized with `step` adds about N step^2 / 12;
//! - t_a moves every vertex of a frame: an error d per entry adds N m d^2 / 12, so its step is
//!   step / (2 sqrt m), a quarter of one coefficient channel's error, always at the finest
//!   coefficient step (means are cheap, and a coarse mean makes the coarsest prefix jitter);
//! - column j of B multiplies s_j (RMS r_j over vertices): an entry error d adds about
//!   m d^2 N r_j^2 / 12, which equals one coefficient channel's error at d = step / (sqrt(m) r_j).
//!   The column's final step is the power of two nearest 2 step / (sqrt(m) r_j). Measured on cow
//!   (lifting, KG % at 1.21 / 2.68 / 5.74 bpfv) for final steps f step / (sqrt(m) r_j), with the
//!   dead-zone quantizer below: f = 4: 0.629 / 0.268 / 0.087; f = 2.83: 0.639 / 0.262 / 0.087;
//!   f = 2 (chosen): 0.625 / 0.264 / 0.088, and the full-quality file ends at KG 0.023 instead
//!   of 0.033 (with a rounding quantizer, f = 4 had been best: 0.629 / 0.261 / 0.086).
//!
//! The dequantized basis is re-orthonormalized (modified Gram-Schmidt, column order) on both
//! sides, so that coefficients s = B^T (t - t_a) computed by the encoder with the decoder's B
//! stay optimal. Entries are coded along time with a per-column predictor and adaptive models.
//!
//! Streaming: the rotation and means go in the base layer ([`encode_frame`]); the basis
//! columns travel in the chunks ([`ColumnEncoder`], [`Columns`]). A column is introduced by the
//! first bit plane in which its component has a significant coefficient (columns of an axis
//! arrive in index order), at the precision the equal-slope rule gives for that plane's step
//! (each plane halves the step, so one bit coarser per plane still to come), and every later
//! plane refines it by one bit until it reaches its final precision. Entries are quantized with a
//! dead zone, sign(b) floor(|b| 2^e), which is what makes this embedded: the entries at an
//! exponent do not depend on where the column started. So a prefix carries only the columns it
//! can use, at the precision it can use: on cow, 62 % of the 5 % prefix of the full-quality
//! file was basis columns at full precision; now that prefix decodes to KG 1.23 % instead of
//! about 2 %, and the full file is 1 % larger (931 KB against 923 KB, ending at a lower KG).

use crate::entropy::{Bit, Decoder, Encoder, SInt, UInt};
use crate::error::{FormatError, FormatErrorKind};
use crate::pca::{orthonormalize_columns, Rotation};
use nalgebra::DMatrix;

/// Largest quantized magnitude we let a mean reach before coarsening its step.
const MAX_Q: f64 = (1u64 << 30) as f64;

/// Codes U_k (as f32) and the mean trajectories; returns the bytes and the decoder's values.
pub fn encode_frame(rotation: &Rotation, means: &[Vec<f64>; 3], step: f64) -> (Vec<u8>, Rotation, [Vec<f64>; 3]) {
    let mut e = Encoder::new();
    let mut rot = [[0.0; 3]; 3];
    for (r, row) in rotation.iter().enumerate() {
        for (c, &x) in row.iter().enumerate() {
            let q = x as f32;
            e.direct(q.to_bits(), 32);
            rot[r][c] = q as f64;
        }
    }
    let mut shift_model = UInt::default();
    let mut mean_model = SInt::default();
    let mut dq_means: [Vec<f64>; 3] = Default::default();
    for a in 0..3 {
        let mean = &means[a];
        let peak = mean.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let fine = mean_step(step, mean.len());
        let mut shift = 0u32;
        while peak / (fine * f64::powi(2.0, shift as i32)) > MAX_Q && shift < 60 {
            shift += 1;
        }
        let qstep = fine * f64::powi(2.0, shift as i32);
        shift_model.encode(&mut e, shift);
        let mut prev = 0i32;
        for &t in mean {
            let q = (t / qstep).round() as i32;
            mean_model.encode(&mut e, q.wrapping_sub(prev));
            prev = q;
            dq_means[a].push(q as f64 * qstep);
        }
    }
    (e.finish(), rot, dq_means)
}

/// Decodes what [`encode_frame`] wrote for a cluster of `m` frames.
///
/// # Errors
/// A `FormatError` at `offset` if the bytes run out or hold impossible values.
pub fn decode_frame(bytes: &[u8], m: usize, step: f64, offset: u64) -> Result<(Rotation, [Vec<f64>; 3]), FormatError> {
    let mut d = Decoder::new(bytes);
    let mut rotation = [[0.0; 3]; 3];
    for row in &mut rotation {
        for x in row.iter_mut() {
            *x = f32::from_bits(d.direct(32)) as f64;
            if !x.is_finite() || x.abs() > 1.0 + 1e-5 {
                return Err(FormatError::invalid(offset, "side info: rotation entry out of range"));
            }
        }
    }
    let mut shift_model = UInt::default();
    let mut mean_model = SInt::default();
    let mut means: [Vec<f64>; 3] = Default::default();
    for mean in &mut means {
        let shift = shift_model.decode(&mut d);
        if shift > 60 {
            return Err(FormatError::invalid(offset, "side info: mean step exponent out of range"));
        }
        let qstep = mean_step(step, m) * f64::powi(2.0, shift as i32);
        let mut prev = 0i32;
        mean.reserve_exact(m);
        for _ in 0..m {
            prev = prev.wrapping_add(mean_model.decode(&mut d));
            mean.push(prev as f64 * qstep);
        }
        if d.overrun() {
            return Err(FormatError::new(offset, FormatErrorKind::Truncated { needed: 1 }));
        }
    }
    Ok((rotation, means))
}

/// One axis's basis on the encoder side: the exact columns, the precision each column ends at
/// (its target exponent) and the dequantized, re-orthonormalized matrix at those targets: the
/// basis the encoder projects on and the one a decoder holds once every column is complete.
#[derive(Debug, Clone)]
pub struct QuantBasis {
    pub raw: DMatrix<f64>,
    pub targets: Vec<u32>,
    pub matrix: DMatrix<f64>,
}

/// Quantizes the kept columns `basis` (rows x p); `rms[j]` is the RMS of coefficient j.
pub fn quantize_basis(basis: &DMatrix<f64>, rms: &[f64], step: f64) -> QuantBasis {
    let (m, p) = basis.shape();
    let targets: Vec<u32> = (0..p).map(|j| column_exponent(rms.get(j).copied().unwrap_or(0.0), step, m)).collect();
    let mut matrix = DMatrix::from_fn(m, p, |f, j| dequantize(quantize(basis[(f, j)], targets[j]), targets[j]));
    orthonormalize_columns(&mut matrix, 0..p);
    QuantBasis { raw: basis.clone(), targets, matrix }
}

/// One column as a decoder holds it: integer entries at the current exponent, the exponent it
/// will end at, and its predictor.
#[derive(Debug, Clone)]
struct Column {
    q: Vec<i32>,
    exp: u32,
    target: u32,
    kind: usize,
}

/// The basis columns of one cluster as they arrive (both sides track it).
///
/// A column is introduced by the first unit that needs it, at a coarse exponent; every later
/// unit of band group 0 refines every incomplete column by one bit (exponent + 1) until it
/// reaches its target. So a stream's prefix holds its columns at the precision that prefix's
/// coefficient step warrants (the equal-slope rule of the module docs applied per plane), and a
/// full stream holds them at the precision of the whole file's design.
#[derive(Debug, Clone)]
pub struct Columns {
    /// Rows of every group's columns.
    rows: [usize; 3],
    cols: [Vec<Column>; 3],
    /// rows x p_a per group: the introduced columns dequantized and orthonormalized, the rest zero
    /// (rebuilt on demand: a stream's units refine them many times between two uses).
    matrix: [DMatrix<f64>; 3],
    stale: [bool; 3],
}

impl Columns {
    pub fn new(rows: [usize; 3], p: [usize; 3]) -> Columns {
        Columns { rows, cols: Default::default(), matrix: std::array::from_fn(|a| DMatrix::zeros(rows[a], p[a])), stale: [false; 3] }
    }

    /// Columns introduced so far, per group.
    pub fn introduced(&self) -> [usize; 3] {
        std::array::from_fn(|a| self.cols[a].len())
    }

    fn incomplete(&self) -> bool {
        self.cols.iter().flatten().any(|c| c.exp < c.target)
    }

    /// The basis as it stands: rows x p_a per group, columns not received yet are zero.
    pub fn matrices(&mut self) -> &[DMatrix<f64>; 3] {
        for a in 0..3 {
            if std::mem::take(&mut self.stale[a]) {
                self.rebuild(a);
            }
        }
        &self.matrix
    }

    /// Applies one unit's column blob: refinements of the incomplete columns, then the new
    /// columns up to `now`.
    ///
    /// # Errors
    /// `Err(())` if the bytes run out or hold impossible values (the chunk is then rejected;
    /// `self` is left unchanged).
    pub fn decode_unit(&mut self, blob: &[u8], now: [usize; 3]) -> Result<(), ()> {
        if (0..3).any(|a| now[a] < self.cols[a].len() || now[a] > self.matrix[a].ncols()) {
            return Err(());
        }
        if !self.incomplete() && now == self.introduced() {
            return Ok(());
        }
        let mut next = self.cols.clone();
        let mut d = Decoder::new(blob);
        let mut models = Models::default();
        for (a, cols) in next.iter_mut().enumerate() {
            for (j, col) in cols.iter_mut().enumerate() {
                if col.exp < col.target {
                    refine(col, None, &mut |ctx, _| models.refine_decode(&mut d, column_ctx(j), ctx));
                }
            }
            for j in cols.len()..now[a] {
                let exp = models.exponent.decode(&mut d);
                let target = exp.saturating_add(models.exponent.decode(&mut d));
                if target > MAX_EXP {
                    return Err(());
                }
                let kind = models.decode_predictor(&mut d);
                let ctx = column_ctx(j);
                let mut q = Vec::with_capacity(self.rows[a]);
                for f in 0..self.rows[a] {
                    let v = models.basis[kind][ctx].decode(&mut d) as i64 + predict(kind, &q, f);
                    q.push(v.clamp(-LIMIT, LIMIT) as i32);
                }
                cols.push(Column { q, exp, target, kind });
            }
            if d.overrun() {
                return Err(());
            }
        }
        for ((cols, next), stale) in self.cols.iter_mut().zip(next).zip(&mut self.stale) {
            *stale |= next.len() > cols.len() || cols.iter().any(|c| c.exp < c.target);
            *cols = next;
        }
        Ok(())
    }

    /// The matrix of axis `a` from scratch: every introduced column dequantized, then modified
    /// Gram-Schmidt in column order (the arithmetic of [`quantize_basis`] once all are complete).
    fn rebuild(&mut self, a: usize) {
        let mat = &mut self.matrix[a];
        mat.fill(0.0);
        for (j, col) in self.cols[a].iter().enumerate() {
            for (f, &v) in col.q.iter().enumerate() {
                mat[(f, j)] = dequantize(v, col.exp);
            }
        }
        orthonormalize_columns(mat, 0..self.cols[a].len());
    }
}

/// The encoder's side of [`Columns`]: writes the column blobs of band group 0's units, in order.
pub struct ColumnEncoder<'a> {
    bases: &'a [QuantBasis; 3],
    state: Columns,
}

impl<'a> ColumnEncoder<'a> {
    pub fn new(bases: &'a [QuantBasis; 3]) -> Self {
        let rows = bases.each_ref().map(|b| b.raw.nrows());
        ColumnEncoder { bases, state: Columns::new(rows, [0; 3]) }
    }

    /// The next unit's blob: one bit of refinement of every incomplete column, then the columns
    /// up to `now`, each introduced `later` bits below its target (as many as the later units up
    /// to the design's last level will refine). Empty when there is nothing to send.
    pub fn unit(&mut self, now: [usize; 3], later: u32) -> Vec<u8> {
        if !self.state.incomplete() && (0..3).all(|a| now[a] <= self.state.cols[a].len()) {
            return Vec::new();
        }
        let mut e = Encoder::new();
        let mut models = Models::default();
        for ((base, cols), &now) in self.bases.iter().zip(&mut self.state.cols).zip(&now) {
            let raw = &base.raw;
            for (j, col) in cols.iter_mut().enumerate() {
                if col.exp < col.target {
                    let exact: Vec<i32> = (0..raw.nrows()).map(|f| quantize(raw[(f, j)], col.exp + 1)).collect();
                    refine(col, Some(&exact), &mut |ctx, bit| {
                        models.refine_encode(&mut e, column_ctx(j), ctx, bit);
                        bit
                    });
                }
            }
            for j in cols.len()..now {
                let target = base.targets[j];
                // The equal-slope rule, applied at this level, but never so coarse that the
                // column's shape is lost (it would raise the error instead of lowering it).
                let exp = target.saturating_sub(later).max(min_exponent(raw.nrows()).min(target));
                let q: Vec<i32> = (0..raw.nrows()).map(|f| quantize(raw[(f, j)], exp)).collect();
                models.exponent.encode(&mut e, exp);
                models.exponent.encode(&mut e, target - exp);
                // Low components are smooth in time (differences pay), high ones oscillate
                // (raw values pay): the encoder picks the cheapest predictor per column.
                let kind = (0..PREDICTORS)
                    .min_by_key(|&k| (0..q.len()).map(|f| bit_len(q[f] as i64 - predict(k, &q, f))).sum::<u32>())
                    .unwrap_or(1);
                models.encode_predictor(&mut e, kind);
                let ctx = column_ctx(j);
                for f in 0..q.len() {
                    models.basis[kind][ctx].encode(&mut e, (q[f] as i64 - predict(kind, &q, f)) as i32);
                }
                cols.push(Column { q, exp, target, kind });
            }
        }
        e.finish()
    }
}

/// Refines `col` by one bit (format.md, section 3). Entries are sign and magnitude: a nonzero
/// entry q becomes sign(q) (2 |q| + bit); a zero entry gets a significance bit and, if it
/// becomes +-1, a sign bit. `exact` holds the encoder's entries at the next exponent (the
/// decoder passes `None`); `code(context, bit)` codes the bit (encoder) or returns the decoded
/// one (decoder, which ignores `bit`). Contexts: where the column's predictor, applied to the
/// entries already refined, falls (smooth columns make the bits predictable), and for zero
/// entries whether their neighbours are significant.
fn refine(col: &mut Column, exact: Option<&[i32]>, code: &mut impl FnMut(usize, bool) -> bool) {
    let m = col.q.len();
    for f in 0..m {
        let old = col.q[f];
        let want = exact.map_or(0, |e| e.get(f).copied().unwrap_or(0));
        let pred = (col.kind != 0 && f > 0).then(|| predict(col.kind, &col.q, f));
        let new = if old != 0 {
            let ctx = match pred {
                None => 0,
                Some(p) => {
                    let aligned = if (p < 0) == (old < 0) { p.abs() } else { 0 };
                    (2 + (aligned - 2 * old.unsigned_abs() as i64).clamp(-1, 2)) as usize
                }
            };
            let bit = code(ctx, want.unsigned_abs() & 1 == 1);
            let mag = (2 * old.unsigned_abs() as i64 + bit as i64).min(LIMIT);
            if old < 0 { -mag } else { mag }
        } else {
            let left = f > 0 && col.q[f - 1] != 0;
            let right = f + 1 < m && col.q[f + 1] != 0;
            let near = pred.is_some_and(|p| p != 0);
            let ctx = 5 + left as usize + right as usize + 3 * near as usize;
            if code(ctx, want != 0) {
                let hint = match pred {
                    Some(p) if p != 0 => 1 + (p < 0) as usize,
                    _ if f > 0 && col.q[f - 1] != 0 => 1 + (col.q[f - 1] < 0) as usize,
                    _ => 0,
                };
                if code(11 + hint, want < 0) { -1 } else { 1 }
            } else {
                0
            }
        };
        col.q[f] = new as i32;
    }
    col.exp += 1;
}

/// The coarsest exponent a column may be introduced at: entries of a unit column of m entries
/// have RMS 1/sqrt(m), and 2^-e stays below 8 / sqrt(m) (about one significant bit: a sign
/// pattern). Measured on cow, KG % of the 5 % / 10 % prefixes of the full-quality file with
/// the floor at ceil(log2 sqrt(m)) + k: k = 3: 2.0 / -, k = 0: 1.6 / -, k = -2: 1.29 / 0.65,
/// k = -3 (chosen): 1.23 / 0.63; coarser first columns raise the first levels' error.
fn min_exponent(m: usize) -> u32 {
    ((m.max(1) as f64).sqrt().log2().ceil() as i32 - 3).clamp(0, MAX_EXP as i32) as u32
}

/// Largest column exponent: entries of a unit column times 2^30 fit an i32.
const MAX_EXP: u32 = 30;
const LIMIT: i64 = i32::MAX as i64;

fn scale(exp: u32) -> f64 {
    f64::powi(2.0, exp as i32)
}

/// Entries are quantized with a dead zone, sign(b) floor(|b| 2^exp), and restored at the middle
/// of their interval (0 for 0): one more bit halves every interval, so the entries at an
/// exponent do not depend on the exponent a column was introduced at.
fn quantize(b: f64, exp: u32) -> i32 {
    let mag = (b.abs() * scale(exp)).floor().min(LIMIT as f64) as i32;
    if b < 0.0 { -mag } else { mag }
}

fn dequantize(q: i32, exp: u32) -> f64 {
    if q == 0 {
        0.0
    } else {
        q.signum() as f64 * (q.unsigned_abs() as f64 + 0.5) / scale(exp)
    }
}

/// Step of the mean trajectory of an m-frame cluster (module docs).
fn mean_step(step: f64, m: usize) -> f64 {
    step / (2.0 * (m.max(1) as f64).sqrt())
}

/// Exponent e with 2^-e the nearest power of two to 2 step / (sqrt(m) r), clamped to [0, 30].
fn column_exponent(rms: f64, step: f64, m: usize) -> u32 {
    if rms.is_nan() || rms <= 0.0 {
        return 0;
    }
    let e = ((m.max(1) as f64).sqrt() * rms / (2.0 * step)).log2().round();
    e.clamp(0.0, MAX_EXP as f64) as u32
}

/// Predictors of a basis entry from the column's earlier entries: none, previous, linear.
const PREDICTORS: usize = 3;

fn predict(kind: usize, q: &[i32], f: usize) -> i64 {
    let at = |i: usize| q.get(i).copied().unwrap_or(0) as i64;
    match (kind, f) {
        (0, _) | (_, 0) => 0,
        (1, _) | (2, 1) => at(f - 1),
        _ => 2 * at(f - 1) - at(f - 2),
    }
}

fn bit_len(v: i64) -> u32 {
    64 - v.unsigned_abs().leading_zeros()
}

#[derive(Default)]
struct Models {
    exponent: UInt,
    predictor: [Bit; 2],
    basis: [[SInt; 3]; PREDICTORS],
    /// Refinement bits, per column class and context.
    refine: [[Bit; 14]; 3],
}

impl Models {
    fn refine_encode(&mut self, e: &mut Encoder, class: usize, ctx: usize, bit: bool) {
        e.bit(&mut self.refine[class][ctx], bit);
    }

    fn refine_decode(&mut self, d: &mut Decoder, class: usize, ctx: usize) -> bool {
        d.bit(&mut self.refine[class][ctx])
    }

    fn encode_predictor(&mut self, e: &mut Encoder, kind: usize) {
        e.bit(&mut self.predictor[0], kind != 0);
        if kind != 0 {
            e.bit(&mut self.predictor[1], kind == 2);
        }
    }

    fn decode_predictor(&mut self, d: &mut Decoder) -> usize {
        if !d.bit(&mut self.predictor[0]) {
            0
        } else if d.bit(&mut self.predictor[1]) {
            2
        } else {
            1
        }
    }
}

fn column_ctx(j: usize) -> usize {
    match j {
        0..=3 => 0,
        4..=15 => 1,
        _ => 2,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pca::orthonormalize;

    #[test]
    fn frame_roundtrip_and_truncation() {
        let m = 30;
        let rot = [[0.0, 0.6, 0.8], [1.0, 0.0, 0.0], [0.0, 0.8, -0.6]];
        let means: [Vec<f64>; 3] = std::array::from_fn(|a| (0..m).map(|f| (f as f64 * 0.1 + a as f64).sin() * 3.0).collect());
        let step = 1e-3;
        let (bytes, r, dq) = encode_frame(&rot, &means, step);
        let (r2, dq2) = decode_frame(&bytes, m, step, 0).unwrap();
        assert_eq!((r, dq.clone()), (r2, dq2));
        for a in 0..3 {
            for (x, y) in dq[a].iter().zip(&means[a]) {
                assert!((x - y).abs() <= mean_step(step, m) / 2.0 + 1e-12);
            }
        }
        for cut in 0..bytes.len() {
            let _ = decode_frame(&bytes[..cut], m, step, 0);
        }
        assert!(decode_frame(&bytes[..bytes.len() / 2], m, step, 0).is_err());
    }

    #[test]
    fn progressive_columns_end_at_the_batch_basis() {
        let m = 25;
        let mut b = DMatrix::from_fn(m, 6, |f, j| ((f + 1) as f64 * (j + 1) as f64 * 0.37).cos());
        orthonormalize(&mut b);
        let rms = vec![10.0, 5.0, 1.0, 0.3, 0.1, 0.01];
        let step = 1e-3;
        let qb = [quantize_basis(&b, &rms, step), quantize_basis(&b.columns(0, 2).clone_owned(), &rms, step), quantize_basis(&DMatrix::zeros(m, 0), &[], step)];
        assert!(qb[0].targets[0] > 8, "{:?}", qb[0].targets);
        // Units: (columns each axis has afterwards, refinements later units will bring).
        let plan: [([usize; 3], u32); 6] = [([1, 1, 0], 4), ([1, 1, 0], 3), ([4, 1, 0], 2), ([4, 2, 0], 1), ([6, 2, 0], 0), ([6, 2, 0], 0)];
        let mut enc = ColumnEncoder::new(&qb);
        let mut dec = Columns::new([m; 3], [6, 2, 0]);
        let mut errors = Vec::new();
        for (i, &(now, later)) in plan.iter().enumerate() {
            let blob = enc.unit(now, later);
            for cut in 0..blob.len() {
                let mut d = dec.clone();
                if d.decode_unit(&blob[..cut], now).is_ok() {
                    // A cut blob that still decodes must leave a consistent state.
                    assert_eq!(d.introduced(), now);
                }
            }
            dec.decode_unit(&blob, now).unwrap();
            assert_eq!(dec.introduced(), now, "unit {i}");
            errors.push((dec.matrices()[0].column(0) - qb[0].matrix.column(0)).amax());
            if i == plan.len() - 1 {
                assert!(blob.is_empty(), "nothing left to send");
            }
        }
        for (a, q) in qb.iter().enumerate() {
            assert_eq!(dec.matrices()[a], q.matrix, "axis {a}");
        }
        // Column 0 gets finer with every unit until it is complete.
        assert!(errors.windows(2).all(|w| w[1] <= w[0]), "{errors:?}");
        assert!(errors[0] > 0.0 && errors[4] == 0.0, "{errors:?}");
        assert!((qb[0].matrix.column(0) - b.column(0)).amax() < 1e-3);
        // Counts that shrink or exceed p are rejected.
        assert!(dec.clone().decode_unit(&[], [5, 2, 0]).is_err());
        assert!(dec.clone().decode_unit(&[], [7, 2, 0]).is_err());
    }
}
