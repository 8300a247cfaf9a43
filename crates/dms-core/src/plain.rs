//! The non-embedded coefficient coder (`Coder::Range`): every quantized coefficient coded once
//! with adaptive models, context = channel class x magnitude of the previous coefficient of the
//! same channel (neighbours in the locality order have similar magnitudes). It is the part-1
//! baseline beside CSPECK: smaller at one fixed quality, but not progressive.

use crate::entropy::{Decoder, Encoder, SInt};

const MAG_CTX: usize = 5;
const CHANNEL_CTX: usize = 3;

#[derive(Default)]
struct Models {
    m: [[SInt; MAG_CTX]; CHANNEL_CTX],
}

fn mag_ctx(prev: i32) -> usize {
    match prev.unsigned_abs() {
        0 => 0,
        1 => 1,
        2..=3 => 2,
        4..=15 => 3,
        _ => 4,
    }
}

fn channel_ctx(c: usize) -> usize {
    match c {
        0..=2 => 0,
        3..=23 => 1,
        _ => 2,
    }
}

/// Codes `coefs` (channels concatenated, lengths `channels`).
pub fn encode(coefs: &[i32], channels: &[usize]) -> Vec<u8> {
    let mut e = Encoder::new();
    let mut models = Models::default();
    let mut at = 0;
    for (c, &len) in channels.iter().enumerate() {
        let mut prev = 0;
        for &k in &coefs[at..at + len] {
            models.m[channel_ctx(c)][mag_ctx(prev)].encode(&mut e, k);
            prev = k;
        }
        at += len;
    }
    e.finish()
}

/// Decodes what [`encode`] wrote; `None` if the bytes run out (truncated or corrupt chunk).
pub fn decode(bytes: &[u8], channels: &[usize]) -> Option<Vec<i32>> {
    let mut d = Decoder::new(bytes);
    let mut models = Models::default();
    let mut out = Vec::with_capacity(channels.iter().sum());
    for (c, &len) in channels.iter().enumerate() {
        let mut prev = 0;
        for _ in 0..len {
            let k = models.m[channel_ctx(c)][mag_ctx(prev)].decode(&mut d);
            out.push(k);
            prev = k;
        }
        if d.overrun() {
            return None;
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    #[test]
    fn roundtrip_and_truncation() {
        let channels = [0, 50, 7, 300];
        let coefs: Vec<i32> = (0..357).map(|i: i32| (i * 7919) % 61 - 30).collect();
        let b = super::encode(&coefs, &channels);
        assert_eq!(super::decode(&b, &channels).unwrap(), coefs);
        assert!(super::decode(&b[..b.len() / 2], &channels).is_none());
    }
}
