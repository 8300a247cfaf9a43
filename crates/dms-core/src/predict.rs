//! Cross-cluster prediction (format 2.4, `docs/format.md` section 2.3a): a cluster's
//! coefficient signals predicted from an earlier *key* cluster's.
//!
//! Clusters of one long sequence move the same mesh, so their principal signals (N-vertex
//! spatial patterns, one per component) span nearly the same space. A predicted cluster codes
//! its coefficients Y (weighted, in the integer domain of the step) as the residual
//! `Y - K W`: K the key's coefficients as the decoder has them, W a c_key x c matrix sent in
//! the cluster's first chunk (the base layer holds only which key). Only a cluster that is not itself predicted can be a key, so a window of
//! frames needs at most one other cluster's chunks.
//!
//! Drift: the decoder's K depends on how much of the key it has. Here the rule is that a
//! predicted cluster uses the key *truncated to its own bit plane*: with its planes begun down to
//! threshold T, every key coefficient is taken as it was once the key's plane T was in
//! ([`truncate`]). In file order (level-major, keys first) the key is always that far, so a
//! predicted cluster's reconstruction depends on its own chunks only, and the encoder measures
//! its KG error after each chunk one cluster at a time, as for any other cluster. At the last
//! plane (T = 1) the key's coefficients are exact and so is the prediction.

use crate::entropy::{Decoder, Encoder, SInt, UInt};
use nalgebra::{DMatrix, DMatrixViewMut};

/// Exponents of a row's step are sent offset by this (steps 2^-40 to 2^23).
const EXP_OFFSET: i32 = 40;
const EXP_MAX: u32 = 63;

/// A key coefficient `e` (a CSPECK estimate: the midpoint of its known interval) as it was
/// once the plane of threshold `t` (a power of two, >= 1) was decoded: its magnitude bits
/// below `t` dropped, the estimate the middle of what is then known, 0 if not yet significant.
#[inline]
pub(crate) fn truncate(e: f64, t: f64) -> f64 {
    let known = ((e.abs() + 0.5) / t).floor() * t;
    if known < t {
        0.0
    } else {
        (known + 0.5 * t - 0.5).copysign(e)
    }
}

/// The weights W (c_key x c, row-major: row i is key signal i) quantized row by row and coded
/// (format.md 2.3a): a row's step 2^-s is chosen so that its error adds under 1/4 of the
/// rounding error to a predicted coefficient, from the key signal's RMS `key_rms[i]` (integer
/// domain). Returns the blob and the weights as the decoder gets them.
pub(crate) fn encode_weights(w: &[f64], key_rms: &[f64], c: usize) -> (Vec<u8>, Vec<f64>) {
    let ck = key_rms.len();
    debug_assert_eq!(w.len(), ck * c);
    let mut e = Encoder::new();
    let (mut exp, mut val) = (UInt::default(), SInt::default());
    let mut out = vec![0.0; w.len()];
    for i in 0..ck {
        // Per row an error of variance step^2 / 12 times rms^2, summed over ck rows, against the
        // rounding's 1 / 12: step = 1 / (2 rms sqrt(ck)).
        let want = (2.0 * key_rms[i].max(1e-30) * (ck as f64).sqrt()).log2().ceil() as i32;
        let s = want.clamp(-EXP_OFFSET, EXP_MAX as i32 - EXP_OFFSET);
        exp.encode(&mut e, (s + EXP_OFFSET) as u32);
        let scale = f64::powi(2.0, s);
        for j in 0..c {
            let q = (w[i * c + j] * scale).round().clamp(-(i32::MAX as f64), i32::MAX as f64) as i32;
            val.encode(&mut e, q);
            out[i * c + j] = q as f64 / scale;
        }
    }
    (e.finish(), out)
}

/// The inverse of [`encode_weights`]: `None` if the blob ends early or holds an exponent out
/// of range.
pub(crate) fn decode_weights(blob: &[u8], ck: usize, c: usize) -> Option<Vec<f64>> {
    let mut d = Decoder::new(blob);
    let (mut exp, mut val) = (UInt::default(), SInt::default());
    let mut out = Vec::with_capacity(ck.checked_mul(c)?);
    for _ in 0..ck {
        let s = exp.decode(&mut d);
        if s > EXP_MAX {
            return None;
        }
        let scale = f64::powi(2.0, s as i32 - EXP_OFFSET);
        for _ in 0..c {
            out.push(val.decode(&mut d) as f64 / scale);
        }
        if d.overrun() {
            return None;
        }
    }
    Some(out)
}

/// Adds the prediction `K W` to one band's coefficients: `own` holds c channels of `len`, `key`
/// ck channels of `len`, each key coefficient truncated to threshold `t` ([`truncate`]).
/// Lengths that do not fit together (a damaged file) add nothing.
pub(crate) fn add_prediction(own: &mut [f64], key: &[f64], w: &[f64], c: usize, t: f64) {
    if c == 0 || !own.len().is_multiple_of(c) || !w.len().is_multiple_of(c) {
        return;
    }
    let (len, ck) = (own.len() / c, w.len() / c);
    if key.len() != ck * len || len == 0 || ck == 0 {
        return;
    }
    // Channel-major slices are column-major matrices: own (len x c) += K (len x ck) W (ck x c),
    // a matrix product per block of key channels (cow's clusters: ck, c ~ 220, where per-pair
    // loops were memory-bound), so that only one block of K is truncated at a time.
    let mut out = DMatrixViewMut::from_slice(own, len, c);
    for i0 in (0..ck).step_by(KEY_BLOCK) {
        let kb = KEY_BLOCK.min(ck - i0);
        let k = DMatrix::from_iterator(len, kb, key[i0 * len..(i0 + kb) * len].iter().map(|&e| truncate(e, t)));
        let w = DMatrix::from_row_slice(kb, c, &w[i0 * c..(i0 + kb) * c]);
        out.gemm(1.0, &k, &w, 1.0);
    }
}

/// Key channels truncated and multiplied at once by [`add_prediction`].
const KEY_BLOCK: usize = 64;

/// Columns `js` of the weights `w` (ck x c, row-major), scaled by `scale`: the weights of a
/// block of a cluster's channels, for [`add_prediction`] on those channels alone.
pub(crate) fn weight_columns(w: &[f64], c: usize, js: std::ops::Range<usize>, scale: f64) -> Vec<f64> {
    let ck = w.len() / c.max(1);
    (0..ck).flat_map(|i| w[i * c + js.start..i * c + js.end].iter().map(move |&x| x * scale)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncation_is_the_estimate_after_that_plane() {
        // 13 = 0b1101. After plane 8: known [8, 15], estimate 1.5 * 8 - 0.5 = 11.5. After plane
        // 4 (bit 4 set): [12, 15], 13.5. After plane 2 (bit 2 clear): [12, 13], 12.5. Exact at 1.
        assert_eq!(truncate(13.0, 16.0), 0.0);
        assert_eq!(truncate(13.0, 8.0), 11.5);
        assert_eq!(truncate(-13.0, 4.0), -13.5);
        assert_eq!(truncate(13.0, 2.0), 12.5);
        assert_eq!(truncate(13.0, 1.0), 13.0);
        // Truncating an estimate again to the same or a coarser plane changes nothing further.
        for e in [11.5, 13.5, 12.5, -27.5, 1.0, 0.0] {
            for t in [1.0, 2.0, 4.0, 8.0, 16.0] {
                let once = truncate(e, t);
                assert_eq!(truncate(once, t), once, "{e} at {t}");
            }
        }
    }

    #[test]
    fn truncation_matches_the_speck_decoder_plane_by_plane() {
        // A stream of known integers; after each plane the decoder's estimates must equal the
        // full-precision values truncated to that plane's threshold.
        let q: Vec<i32> = (0..64).map(|i| ((i * 37 % 61) - 30) * (i % 3)).collect();
        let nbp = crate::speck::plane_count(&q);
        let planes = crate::speck::encode_coded(&q, &[64], nbp, crate::speck::BitCoder::Siblings);
        let mut dec = crate::speck::Decoder::with_coder(&[64], nbp, crate::speck::BitCoder::Siblings);
        for (i, p) in planes.iter().enumerate() {
            dec.decode_plane(p).unwrap();
            let t = f64::powi(2.0, (nbp as usize - 1 - i) as i32);
            let want: Vec<f64> = q.iter().map(|&v| truncate(v as f64, t)).collect();
            assert_eq!(dec.estimates(), &want[..], "plane {i}");
        }
    }

    #[test]
    fn weights_round_trip_at_their_step() {
        let w: Vec<f64> = (0..12).map(|i| (i as f64 * 0.731).sin()).collect();
        let rms = [3000.0, 40.0, 0.5];
        let (blob, dq) = encode_weights(&w, &rms, 4);
        assert_eq!(decode_weights(&blob, 3, 4).unwrap(), dq);
        for i in 0..3 {
            for j in 0..4 {
                let step = 1.0 / (2.0 * rms[i] * 3f64.sqrt());
                assert!((dq[i * 4 + j] - w[i * 4 + j]).abs() <= step, "{i} {j}");
            }
        }
        assert!(decode_weights(&[], 3, 4).is_none());
    }
}
