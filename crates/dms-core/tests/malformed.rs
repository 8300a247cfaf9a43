//! Hostile and damaged `.dms` bytes: typed errors, never panics. Random bytes and garbage that
//! passes every checksum are the fuzz harnesses' (`dms_core::fuzzing`, run by the top-level
//! `tests/fuzz_harness.rs` and by `cargo fuzz`).

use dms_core::synth::twisting_cylinder;
use dms_core::{decode, decode_prefix, encode, EncoderConfig, Error, FormatErrorKind, Limits, ProgressiveDecoder};

fn sample() -> Vec<u8> {
    let s = twisting_cylinder(8, 10, 24);
    encode(&s, &EncoderConfig::default().with_min_cluster_len(6).with_clusters(dms_core::Clusters::Fixed(2))).unwrap()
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
    let tiny = Limits::default().with_max_positions(10);
    assert!(matches!(decode(&b, &tiny).unwrap_err(), Error::LimitsExceeded { .. }));
    let small_file = Limits::default().with_max_bytes(100);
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

/// The cluster table's streams per band group (format 2.6, `CLUS` byte 15 bits 5-7), rewritten
/// with valid checksums: more than 8, more than the cluster's signals, with the range coder or in
/// a predicted cluster are format errors naming the field.
#[test]
fn split_streams_out_of_range_are_refused() {
    use dms_core::container;
    let rewrite = |bytes: &[u8], split: u8| {
        let (_, mut base) = container::parse_head(bytes, &Limits::default()).unwrap();
        base.clusters[0].split = split;
        let chunks: Vec<&[u8]> = base.chunks.iter().map(|c| &bytes[c.offset as usize..(c.offset + c.len as u64) as usize]).collect();
        container::write(&base, &chunks)
    };
    let plain = sample();
    let signals: u16 = container::parse_head(&plain, &Limits::default()).unwrap().1.clusters[0].components.iter().sum();
    assert!((2..32).contains(&signals));
    // The file stores log2: a split that is not a power of two is written as the one below it.
    for (asked, stored) in [(1, 1), (2, 2), (3, 2)] {
        let (_, b) = container::parse_head(&rewrite(&plain, asked), &Limits::default()).unwrap();
        assert_eq!(b.clusters[0].split, stored, "split {asked}");
    }
    for (split, why) in [(16, "16 streams per band group"), (32, "32 streams per band group")] {
        let e = decode(&rewrite(&plain, split), &Limits::default()).unwrap_err().to_string();
        assert!(e.contains(why), "split {split}: {e}");
    }
    let too_many = (signals as u32 + 1).next_power_of_two().min(8) as u8;
    if u16::from(too_many) > signals {
        let e = decode(&rewrite(&plain, too_many), &Limits::default()).unwrap_err().to_string();
        assert!(e.contains(&format!("for {signals} signals")), "{e}");
    }
    let range = encode(&twisting_cylinder(8, 10, 24), &EncoderConfig::default().with_coder(dms_core::Coder::Range)).unwrap();
    let e = decode(&rewrite(&range, 2), &Limits::default()).unwrap_err().to_string();
    assert!(e.contains("coder range"), "{e}");
    let cfg = EncoderConfig::default().with_clusters(dms_core::Clusters::Fixed(3)).with_min_cluster_len(4).with_prediction(true);
    let predicted = encode(&twisting_cylinder(8, 10, 24), &cfg).unwrap();
    let (_, base) = container::parse_head(&predicted, &Limits::default()).unwrap();
    let k = base.keys.iter().position(Option::is_some).expect("a predicted cluster");
    let (_, mut base) = container::parse_head(&predicted, &Limits::default()).unwrap();
    base.clusters[k].split = 2;
    let chunks: Vec<&[u8]> = base.chunks.iter().map(|c| &predicted[c.offset as usize..(c.offset + c.len as u64) as usize]).collect();
    let e = decode(&container::write(&base, &chunks), &Limits::default()).unwrap_err().to_string();
    assert!(e.contains("predicted and split"), "{e}");
}
