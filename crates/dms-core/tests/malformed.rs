//! Hostile and damaged `.dms` bytes: typed errors, never panics.

use dms_core::synth::twisting_cylinder;
use dms_core::{decode, decode_prefix, encode, EncoderConfig, Error, FormatErrorKind, Limits, ProgressiveDecoder};

fn sample() -> Vec<u8> {
    let s = twisting_cylinder(8, 10, 24);
    encode(&s, &EncoderConfig { min_cluster_len: 6, clusters: dms_core::Clusters::Fixed(2), ..Default::default() }).unwrap()
}

fn kind(e: Error) -> FormatErrorKind {
    match e {
        Error::Format(f) => f.kind,
        other => panic!("expected a format error, got {other}"),
    }
}

#[test]
fn bad_magic_and_version() {
    let mut b = sample();
    b[0] = b'X';
    assert_eq!(kind(decode(&b, &Limits::default()).unwrap_err()), FormatErrorKind::BadMagic);
    let mut b = sample();
    b[4] = 7; // major 7, preamble CRC not updated: version is checked first
    assert!(matches!(decode(&b, &Limits::default()).unwrap_err(), Error::UnsupportedVersion { found: 7, max: 2 }));
}

#[test]
fn every_truncation_is_an_error_and_never_panics() {
    let b = sample();
    for cut in 0..b.len() {
        assert!(decode(&b[..cut], &Limits::default()).is_err(), "cut at {cut} decoded");
        let _ = decode_prefix(&b[..cut], &Limits::default());
    }
    assert!(decode(&b, &Limits::default()).is_ok());
}

#[test]
fn every_flipped_byte_is_detected_or_harmless() {
    let b = sample();
    for i in 0..b.len() {
        for bit in [0x01u8, 0x80] {
            let mut c = b.clone();
            c[i] ^= bit;
            // Every byte is under a CRC: the preamble's, the base layer's or a chunk's.
            assert!(decode(&c, &Limits::default()).is_err(), "flip at byte {i} went unnoticed");
            let _ = decode_prefix(&c, &Limits::default());
        }
    }
}

#[test]
fn trailing_bytes_are_rejected() {
    let mut b = sample();
    b.extend_from_slice(&[0, 0, 0]);
    assert_eq!(kind(decode(&b, &Limits::default()).unwrap_err()), FormatErrorKind::TrailingBytes(3));
}

#[test]
fn limits_are_enforced_before_allocation() {
    let b = sample();
    let tiny = Limits { max_positions: 10, ..Limits::default() };
    assert!(matches!(decode(&b, &tiny).unwrap_err(), Error::LimitsExceeded { .. }));
    let small_file = Limits { max_bytes: 100, ..Limits::default() };
    assert!(matches!(decode(&b, &small_file).unwrap_err(), Error::LimitsExceeded { .. }));
}

#[test]
fn failed_decoder_stays_failed() {
    let mut b = sample();
    b[0] = 0;
    let mut d = ProgressiveDecoder::new(Limits::default());
    assert!(d.feed(0, &b).is_err());
    assert!(d.feed(0, &sample()).is_err());
}

#[test]
fn random_bytes_never_panic() {
    let mut s = 0x1234_5678_9abc_def0u64;
    let mut next = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    };
    let good = sample();
    for round in 0..400 {
        let len = (next() % 600) as usize;
        let mut b: Vec<u8> = (0..len).map(|_| next() as u8).collect();
        if round % 2 == 0 && b.len() >= 32 {
            // Keep a valid preamble prefix so parsing gets further.
            b[..32].copy_from_slice(&good[..32]);
        }
        let _ = decode(&b, &Limits::default());
        let _ = decode_prefix(&b, &Limits::default());
    }
}

/// Garbage that passes every checksum: the file is rebuilt with `container::write` after the
/// content was mutated, so the connectivity, side info and CSPECK decoders see it. No panics.
#[test]
fn mutated_content_with_valid_checksums_never_panics() {
    use dms_core::container::{parse_base, parse_preamble, write, PREAMBLE_LEN};
    let limits = Limits::default();
    let mut s = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    };
    for cfg in [
        EncoderConfig { clusters: dms_core::Clusters::Fixed(2), min_cluster_len: 6, ..Default::default() },
        EncoderConfig { transform: dms_core::Transform::None, coder: dms_core::Coder::Range, ..Default::default() },
        EncoderConfig { band_chunks: true, ..Default::default() },
    ] {
        let good = encode(&twisting_cylinder(8, 10, 24), &cfg).unwrap();
        let pre = parse_preamble(&good, &limits).unwrap();
        let base = parse_base(&pre, &good[PREAMBLE_LEN..pre.base_len as usize], &limits).unwrap();
        let chunks: Vec<Vec<u8>> =
            base.chunks.iter().map(|c| good[c.offset as usize..(c.offset + c.len as u64) as usize].to_vec()).collect();
        let rounds: usize = std::env::var("DMS_FUZZ_ROUNDS").ok().and_then(|r| r.parse().ok()).unwrap_or(300);
        for _ in 0..rounds {
            let mut b = base.clone();
            let mut ch = chunks.clone();
            for _ in 0..1 + next() % 4 {
                let flip = |v: &mut Vec<u8>, r: u64| {
                    if !v.is_empty() {
                        let i = (r as usize >> 8) % v.len();
                        v[i] ^= (r as u8) | 1;
                    }
                };
                match next() % 5 {
                    0 => flip(&mut b.connectivity, next()),
                    1 => {
                        let k = next() as usize % b.side.len();
                        flip(&mut b.side[k], next());
                    }
                    2 | 3 if !ch.is_empty() => {
                        let k = next() as usize % ch.len();
                        flip(&mut ch[k], next());
                    }
                    _ if !ch.is_empty() => {
                        let k = next() as usize % ch.len();
                        let cut = next() as usize % (ch[k].len() + 1);
                        ch[k].truncate(cut);
                    }
                    _ => {}
                }
            }
            let refs: Vec<&[u8]> = ch.iter().map(Vec::as_slice).collect();
            let f = write(&b, &refs);
            let _ = decode(&f, &limits);
            let cut = next() as usize % (f.len() + 1);
            let _ = decode_prefix(&f[..cut], &limits);
        }
    }
}
