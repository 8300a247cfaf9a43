use super::encode::encode_with;
use super::*;
use dms_e2e::Rng;

/// Spectral-like: Laplacian noise (scale 1) under the envelope `a exp(-10 i / n)`, rounded:
/// magnitudes fall by 2^14 over the vector, as low-to-high frequency coefficients do.
fn decaying(rng: &mut Rng, n: usize, a: f64) -> Vec<i32> {
    (0..n).map(|i| (rng.laplace(1.0) * a * (-10.0 * i as f64 / n as f64).exp()).round() as i32).collect()
}

fn laplacian(rng: &mut Rng, n: usize, b: f64) -> Vec<i32> {
    (0..n).map(|_| rng.laplace(b).round() as i32).collect()
}

/// Zeros except clusters (runs of 6..=37) of Laplacian values, covering ~`frac` of the vector.
fn sparse_clustered(rng: &mut Rng, n: usize, frac: f64, b: f64) -> Vec<i32> {
    let mut v = vec![0i32; n];
    let mut covered = 0usize;
    while (covered as f64) < frac * n as f64 {
        let len = 6 + rng.below(32) as usize;
        let at = rng.below(n as u64) as usize;
        for x in v.iter_mut().skip(at).take(len) {
            *x = rng.laplace(b).round() as i32;
        }
        covered += len;
    }
    v
}

fn uniform(rng: &mut Rng, n: usize, max: i32) -> Vec<i32> {
    (0..n).map(|_| (rng.below(2 * max as u64 + 1) as i64 - max as i64) as i32).collect()
}

/// Empirical zeroth-order entropy of the integers, bits per value.
fn entropy(v: &[i32]) -> f64 {
    let mut counts = std::collections::BTreeMap::new();
    for &k in v {
        *counts.entry(k).or_insert(0usize) += 1;
    }
    let n = v.len() as f64;
    counts.values().map(|&c| -(c as f64 / n) * (c as f64 / n).log2()).sum()
}

fn sq_err(est: &[f64], truth: &[i32]) -> f64 {
    est.iter().zip(truth).map(|(e, &k)| (e - k as f64).powi(2)).sum()
}

fn estimate(d: &Decoder) -> Vec<f64> {
    d.estimates().to_vec()
}

/// No spurious values: a nonzero estimate has the true sign and is closer than 0 was.
fn assert_consistent(est: &[f64], truth: &[i32], what: &str) {
    for (i, (&e, &k)) in est.iter().zip(truth).enumerate() {
        if e != 0.0 {
            let k = k as f64;
            assert!(e.signum() == k.signum() && (e - k).abs() < k.abs(), "{what}: coef {i} est {e} true {k}");
        }
    }
}

/// Splits `n` into channel lengths including zeros and ones.
fn layout(rng: &mut Rng, n: usize) -> Vec<usize> {
    let mut ch = Vec::new();
    let mut left = n;
    while left > 0 {
        let len = match rng.below(6) {
            0 => 0,
            1 => 1,
            2 => rng.below(5) as usize,
            _ => rng.below(n as u64 / 2 + 2) as usize,
        }
        .min(left);
        ch.push(len);
        left -= len;
    }
    ch.insert(rng.below(ch.len() as u64 + 1) as usize, 0);
    ch
}

/// Encodes, then decodes plane by plane: exact at the end, each plane consumed to its
/// exact bit count, error non-increasing at plane boundaries. Returns the total bits.
fn roundtrip(coefs: &[i32], channels: &[usize], nbp: u8) -> u64 {
    let (planes, w) = encode_with(coefs, channels, nbp, RawWriter::new());
    assert_eq!(planes.len(), usize::from(nbp));
    assert_eq!(planes, encode(coefs, channels, nbp), "encoder not deterministic");
    let mut dec = Decoder::new(channels, nbp);
    let mut prev = sq_err(&estimate(&dec), coefs);
    for (buf, &bits) in planes.iter().zip(&w.plane_bits) {
        assert_eq!(buf.len() as u64, bits.div_ceil(8));
        let mut r = RawReader::new(buf);
        assert_eq!(dec.decode_plane_with(&mut r), Ok(PlaneStatus::Complete));
        assert_eq!(r.position() as u64, bits, "decoder must consume exactly the encoder's bits");
        let est = estimate(&dec);
        assert_consistent(&est, coefs, "plane boundary");
        let err = sq_err(&est, coefs);
        assert!(err <= prev, "error rose at a plane boundary: {prev} -> {err}");
        prev = err;
    }
    let est = estimate(&dec);
    for (i, (&e, &k)) in est.iter().zip(coefs).enumerate() {
        assert_eq!(e, k as f64, "coef {i}");
    }
    assert_eq!(dec.planes_decoded(), nbp);
    assert_eq!(dec.decode_plane(&[0xff]), Err(DecodeError::NoMorePlanes { nbp }));
    w.plane_bits.iter().sum()
}

#[test]
fn plane_count_is_bit_length() {
    assert_eq!(plane_count(&[]), 0);
    assert_eq!(plane_count(&[0, 0]), 0);
    assert_eq!(plane_count(&[1]), 1);
    assert_eq!(plane_count(&[0, -4, 3]), 3);
    assert_eq!(plane_count(&[i32::MAX]), 31);
    assert_eq!(plane_count(&[i32::MIN]), 32);
}

#[test]
fn split_rule_and_classes() {
    assert_eq!(Set { start: 10, len: 5 }.split(), (Set { start: 10, len: 3 }, Set { start: 13, len: 2 }));
    let classes: Vec<usize> = [2u32, 3, 4, 5, 8, 9, 1 << 20].iter().map(|&len| Set { start: 0, len }.class()).collect();
    assert_eq!(classes, [1, 2, 2, 3, 3, 4, 20]);
    // Split points are distinct over a channel's whole tree and cover start+1..end.
    fn walk(s: Set, out: &mut Vec<u32>) {
        if s.len >= 2 {
            out.push(s.split_point());
            let (a, b) = s.split();
            walk(a, out);
            walk(b, out);
        }
    }
    for len in 2..200u32 {
        let mut pts = Vec::new();
        walk(Set { start: 7, len }, &mut pts);
        pts.sort_unstable();
        assert_eq!(pts, (8..7 + len).collect::<Vec<_>>());
    }
}

#[test]
fn lossless_on_all_kinds_and_layouts() {
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    for round in 0..24 {
        let n = 1 + rng.below(3000) as usize;
        let coefs = match round % 4 {
            0 => {
                let max = 1 << rng.below(20);
                uniform(&mut rng, n, max)
            }
            1 => decaying(&mut rng, n, 2000.0),
            2 => sparse_clustered(&mut rng, n, 0.05, 30.0),
            _ => vec![0; n],
        };
        let ch = layout(&mut rng, n);
        roundtrip(&coefs, &ch, plane_count(&coefs));
    }
}

#[test]
fn extremes_and_degenerate_layouts() {
    roundtrip(&[], &[], 0);
    roundtrip(&[], &[0, 0, 0], 3);
    roundtrip(&[0], &[1], 0);
    roundtrip(&[-1], &[1], 1);
    roundtrip(&[i32::MIN, i32::MAX, 0, -1, 1], &[2, 0, 3], 32);
    roundtrip(&[i32::MIN; 7], &[7], 32);
    let (planes, _) = encode_with(&[], &[0, 0], 4, RawWriter::new());
    assert!(planes.iter().all(Vec::is_empty));
    let mut d = Decoder::new(&[0, 0], 4);
    assert_eq!(d.decode_plane(&[]), Ok(PlaneStatus::Complete));
}

#[test]
fn nbp_above_plane_count() {
    let mut rng = Rng(77);
    let coefs = decaying(&mut rng, 500, 300.0);
    let ch = [100, 0, 1, 399];
    let pc = plane_count(&coefs);
    let base = roundtrip(&coefs, &ch, pc);
    for extra in [1u8, 3, 40] {
        let nbp = pc + extra;
        let bits = roundtrip(&coefs, &ch, nbp);
        // Each extra top plane costs one bit per root (3 non-empty channels).
        assert_eq!(bits, base + 3 * u64::from(extra));
    }
    // All zero, many planes: one bit per root per plane.
    assert_eq!(roundtrip(&[0; 10], &[4, 6], 5), 10);
}

/// Every bit prefix of every plane: decodes without panic, Cut exactly when short, no
/// spurious values, never worse than the previous plane boundary; a cut plane ends the
/// stream. Byte prefixes go through the public `decode_plane`.
#[test]
fn every_prefix_decodes_and_never_hurts() {
    let mut rng = Rng(12345);
    for round in 0..12 {
        let n = 40 + rng.below(300) as usize;
        let coefs = match round % 3 {
            0 => decaying(&mut rng, n, 500.0),
            1 => uniform(&mut rng, n, 100),
            _ => sparse_clustered(&mut rng, n, 0.1, 20.0),
        };
        let ch = layout(&mut rng, n);
        let nbp = plane_count(&coefs) + (round as u8 % 2);
        let (planes, w) = encode_with(&coefs, &ch, nbp, RawWriter::new());
        let mut dec = Decoder::new(&ch, nbp);
        for (buf, &bits) in planes.iter().zip(&w.plane_bits) {
            let before = sq_err(&estimate(&dec), &coefs);
            let mut errs = Vec::new();
            for cut in 0..=bits as usize {
                let mut d = dec.clone();
                let status = d.decode_plane_with(&mut RawReader::with_limit(buf, cut));
                let want = if cut < bits as usize { PlaneStatus::Cut } else { PlaneStatus::Complete };
                assert_eq!(status, Ok(want), "cut at bit {cut} of {bits}");
                let est = estimate(&d);
                assert_consistent(&est, &coefs, "bit prefix");
                let err = sq_err(&est, &coefs);
                assert!(err <= before, "prefix {cut}/{bits}: {err} > {before}");
                errs.push(err);
                if want == PlaneStatus::Cut {
                    let again = d.decode_plane(buf);
                    assert_eq!(again, Err(DecodeError::AfterCut { plane: d.planes_decoded() }));
                    assert_eq!(estimate(&d), est, "a refused plane must change nothing");
                }
            }
            // Monotone in expectation: the second half of the prefixes does better than
            // the first half on average.
            if errs.len() > 8 {
                let h = errs.len() / 2;
                let (a, b) = errs.split_at(h);
                assert!(b.iter().sum::<f64>() / b.len() as f64 <= a.iter().sum::<f64>() / a.len() as f64);
            }
            for cut in 0..=buf.len() {
                let mut d = dec.clone();
                let s = d.decode_plane(buf.get(..cut).unwrap_or(buf));
                assert_eq!(s, Ok(if cut == buf.len() { PlaneStatus::Complete } else { PlaneStatus::Cut }));
                assert_consistent(&estimate(&d), &coefs, "byte prefix");
            }
            assert_eq!(dec.decode_plane(buf), Ok(PlaneStatus::Complete));
            assert!(sq_err(&estimate(&dec), &coefs) <= before);
        }
    }
}

/// A truncated chunk whose data ends right after a significance bit: the coefficient
/// must stay 0, not become +(1.5T - 0.5) from a padded sign.
#[test]
fn cut_before_sign_leaves_zero() {
    // One coefficient, -5, nbp 3: plane T=4 is "significant (1), negative (1)".
    let (planes, w) = encode_with(&[-5], &[1], 3, RawWriter::new());
    assert_eq!(w.plane_bits, [2, 1, 1]);
    assert_eq!(planes[0], [0b1100_0000]);
    let mut d = Decoder::new(&[1], 3);
    assert_eq!(d.decode_plane_with(&mut RawReader::with_limit(&planes[0], 1)), Ok(PlaneStatus::Cut));
    assert_eq!(estimate(&d), [0.0]);
    let mut d = Decoder::new(&[1], 3);
    d.decode_plane(&planes[0]).ok();
    assert_eq!(estimate(&d), [-5.5]);
    d.decode_plane(&planes[1]).ok(); // bit T=2 of 5 is 0: [4, 5]
    assert_eq!(estimate(&d), [-4.5]);
    d.decode_plane(&planes[2]).ok();
    assert_eq!(estimate(&d), [-5.0]);
    // The empty chunk of a plane with bits: Cut, nothing changes.
    let mut d = Decoder::new(&[1], 3);
    assert_eq!(d.decode_plane(&[]), Ok(PlaneStatus::Cut));
    assert_eq!(estimate(&d), [0.0]);
    assert_eq!(d.decode_plane(&planes[0]), Err(DecodeError::AfterCut { plane: 0 }));
}

/// Sets never cross channels: a zero channel between large ones costs one bit per plane
/// and stays exactly zero at every prefix.
#[test]
fn zero_channel_stays_zero() {
    let mut rng = Rng(4242);
    let big = uniform(&mut rng, 300, 1 << 14);
    let mut coefs = big[..150].to_vec();
    coefs.extend(std::iter::repeat_n(0, 257));
    coefs.extend_from_slice(&big[150..]);
    let ch = [150, 257, 150];
    let nbp = plane_count(&coefs);
    let (planes, _) = encode_with(&coefs, &ch, nbp, RawWriter::new());
    let mut dec = Decoder::new(&ch, nbp);
    for buf in &planes {
        for cut in 0..=buf.len() * 8 {
            let mut d = dec.clone();
            let _ = d.decode_plane_with(&mut RawReader::with_limit(buf, cut));
            assert!(estimate(&d)[150..407].iter().all(|&e| e == 0.0));
        }
        dec.decode_plane(buf).ok();
    }
    // Its root costs exactly one "insignificant" bit per plane.
    let alone = |ch: &[usize], c: &[i32]| encode_with(c, ch, nbp, RawWriter::new()).1.plane_bits.iter().sum::<u64>();
    let without: Vec<i32> = big.clone();
    assert_eq!(alone(&ch, &coefs), alone(&[150, 150], &without) + u64::from(nbp));
}

/// Hostile input: random layouts, nbp and bytes. No panic, bounded work, typed refusals.
#[test]
fn fuzz_random_bytes_never_panic() {
    let mut rng = Rng(0xdead_beef);
    for round in 0..600 {
        let n = rng.below(700) as usize;
        let ch = layout(&mut rng, n);
        let nbp = rng.below(48) as u8;
        let coder = [BitCoder::Raw, BitCoder::Adaptive, BitCoder::Siblings][round % 3];
        let mut d = Decoder::with_coder(&ch, nbp, coder);
        for _ in 0..usize::from(nbp) + 2 {
            let cap = if rng.below(4) == 0 { 2000 } else { 40 };
            let len = rng.below(cap) as usize;
            let bytes: Vec<u8> = (0..len).map(|_| rng.next_u64() as u8).collect();
            let before = d.planes_decoded();
            match d.decode_plane(&bytes) {
                Ok(PlaneStatus::Complete) => assert_eq!(d.planes_decoded(), before + 1),
                Ok(PlaneStatus::Cut) => assert!(d.is_cut()),
                Err(DecodeError::AfterCut { .. }) => assert!(d.is_cut()),
                Err(DecodeError::NoMorePlanes { .. }) => assert_eq!(before, nbp),
            }
        }
        assert!(d.estimates().iter().all(|v| v.is_finite()));
    }
}

/// speck.md's table (N = 4096): SPECK raw bits vs the memoryless entropy of the integers.
/// The generators' parameters were chosen so that their memoryless entropy is close to the
/// table's column (4.01, 6.07, 2.05 bits).
#[test]
fn rates_in_line_with_notes() {
    let n = 4096;
    let mut rng = Rng(2024);
    let sources: [(&str, Vec<i32>, f64); 3] = [
        ("decaying envelope", decaying(&mut rng, n, 115.0), 3.29),
        ("stationary Laplacian", laplacian(&mut rng, n, 12.4), 6.48),
        ("sparse clustered", sparse_clustered(&mut rng, n, 0.2, 30.0), 1.85),
    ];
    for (name, v, table) in &sources {
        let bits = roundtrip(v, &[n], plane_count(v)) as f64 / n as f64;
        let padded = encode(v, &[n], plane_count(v)).iter().map(Vec::len).sum::<usize>() as f64 * 8.0 / n as f64;
        let h = entropy(v);
        println!("{name:22} speck {bits:.3} b/coef (padded {padded:.3}), memoryless entropy {h:.3}, notes {table}");
        // SPECK wins over the memoryless bound on structured sources, and stays near it on
        // a stationary one (where it cannot exploit any order).
        let ratio = bits / h;
        match *name {
            "stationary Laplacian" => assert!(ratio > 1.0 && ratio < 1.1, "{name}: {ratio}"),
            _ => assert!(ratio < 0.92, "{name}: {ratio}"),
        }
        // And close to the notes' own measurement on sources of the same entropy.
        assert!((bits / table - 1.0).abs() < 0.1, "{name}: {bits} vs {table}");
    }
}

/// Raw vs adaptive sizes (run with `--ignored --nocapture`); checks the adaptive stream
/// round-trips so the comparison is honest.
#[test]
#[ignore]
fn adaptive_context_gain() {
    let n = 4096;
    let mut rng = Rng(2024);
    let mut sources: Vec<(String, Vec<i32>, Vec<usize>)> = vec![
        ("decaying envelope 4096".into(), decaying(&mut rng, n, 115.0), vec![n]),
        ("stationary Laplacian 4096".into(), laplacian(&mut rng, n, 12.4), vec![n]),
        ("sparse clustered 4096".into(), sparse_clustered(&mut rng, n, 0.2, 30.0), vec![n]),
    ];
    for (peak, chans) in [(2000.0, 150), (100.0, 150), (20.0, 30)] {
        let mut coefs = Vec::new();
        let mut ch = Vec::new();
        for c in 0..chans {
            let len = 500 + rng.below(3000) as usize;
            coefs.extend(decaying(&mut rng, len, peak * (-(c as f64) / 40.0).exp()));
            ch.push(len);
        }
        sources.push((format!("{chans} decaying channels, peak {peak}"), coefs, ch));
    }
    for (name, v, ch) in &sources {
        let nbp = plane_count(v);
        let raw: usize = encode(v, ch, nbp).iter().map(Vec::len).sum();
        let planes = encode_coded(v, ch, nbp, BitCoder::Adaptive);
        let ac: usize = planes.iter().map(Vec::len).sum();
        let mut d = Decoder::with_coder(ch, nbp, BitCoder::Adaptive);
        for p in &planes {
            assert_eq!(d.decode_plane(p), Ok(PlaneStatus::Complete));
        }
        assert!(estimate(&d).iter().zip(v).all(|(&e, &k)| e == k as f64), "{name}: adaptive roundtrip");
        let len = v.len() as f64;
        println!(
            "{name:36} N {:8} planes {nbp:2}: raw {:.3} b/coef, adaptive {:.3} b/coef ({:+.1}%), flush overhead {:.3} b/coef",
            v.len(),
            raw as f64 * 8.0 / len,
            ac as f64 * 8.0 / len,
            (ac as f64 / raw as f64 - 1.0) * 100.0,
            4.0 * 8.0 * f64::from(nbp) / len
        );
    }
}

/// Bands of `signals` channels of one length each (as `transform.rs` lays them out), the
/// magnitudes of every signal following one envelope over positions when `shared` (large
/// coefficients on the same vertices in every signal), else one envelope per signal.
fn bands(rng: &mut Rng, lens: &[usize], signals: usize, shared: bool) -> (Vec<i32>, Vec<usize>) {
    let mut coefs = Vec::new();
    let mut ch = Vec::new();
    for &len in lens {
        // Hot positions: runs of 6..=37 (neighbouring vertices) covering about 15 %.
        let mask = |rng: &mut Rng| sparse_clustered(rng, len, 0.15, 1e9).iter().map(|&h| h != 0).collect::<Vec<bool>>();
        let mut hot = mask(rng);
        for j in 0..signals {
            if !shared {
                hot = mask(rng);
            }
            let scale = 400.0 * (-(j as f64) / 6.0).exp();
            coefs.extend(hot.iter().map(|&h| (rng.laplace(if h { scale } else { scale / 300.0 })).round() as i32));
            ch.push(len);
        }
    }
    (coefs, ch)
}

/// The sibling contexts pay where large coefficients share positions across signals, and
/// cost (almost) nothing where they do not.
#[test]
fn sibling_contexts_pay_on_shared_positions() {
    let mut rng = Rng(77);
    for shared in [true, false] {
        let (coefs, ch) = bands(&mut rng, &[700, 2100, 6300], 16, shared);
        let nbp = plane_count(&coefs);
        let size = |coder| encode_coded(&coefs, &ch, nbp, coder).iter().map(Vec::len).sum::<usize>() as f64;
        let gain = size(BitCoder::Siblings) / size(BitCoder::Adaptive) - 1.0;
        println!("shared {shared}: siblings {:+.2} % against adaptive", 100.0 * gain);
        if shared {
            assert!(gain < -0.02, "{gain}");
        } else {
            assert!(gain < 0.01, "{gain}");
        }
    }
}

/// The adaptive coders: lossless, and every byte prefix of every plane decodes with no
/// spurious value and never worse than the plane before; `Complete` on a short chunk only
/// when all its symbols were decodable anyway (then the estimate is the full plane's).
#[test]
fn adaptive_lossless_and_every_byte_prefix() {
    let mut rng = Rng(31337);
    for round in 0..12 {
        let n = 1 + rng.below(2500) as usize;
        let (coefs, ch) = match round % 4 {
            0 => (decaying(&mut rng, n, 800.0), layout(&mut rng, n)),
            1 => (uniform(&mut rng, n, 1000), layout(&mut rng, n)),
            2 => (sparse_clustered(&mut rng, n, 0.1, 20.0), layout(&mut rng, n)),
            _ => bands(&mut rng, &[1 + n / 40, n / 10], 8, true),
        };
        let coder = if round % 2 == 0 { BitCoder::Siblings } else { BitCoder::Adaptive };
        let nbp = plane_count(&coefs) + (round as u8 % 3).min(1);
        let planes = encode_coded(&coefs, &ch, nbp, coder);
        assert_eq!(planes, encode_coded(&coefs, &ch, nbp, coder));
        assert_eq!(encode_coded(&coefs, &ch, nbp, BitCoder::Raw), encode(&coefs, &ch, nbp));
        let mut dec = Decoder::with_coder(&ch, nbp, coder);
        for buf in &planes {
            let before = sq_err(&estimate(&dec), &coefs);
            let mut full = dec.clone();
            assert_eq!(full.decode_plane(buf), Ok(PlaneStatus::Complete));
            let full_est = estimate(&full);
            for cut in 0..buf.len() {
                let mut d = dec.clone();
                let status = d.decode_plane(buf.get(..cut).unwrap_or(buf));
                let est = estimate(&d);
                assert_consistent(&est, &coefs, "adaptive byte prefix");
                assert!(sq_err(&est, &coefs) <= before, "adaptive prefix {cut}/{}", buf.len());
                match status {
                    Ok(PlaneStatus::Cut) => {
                        assert_eq!(d.decode_plane(buf), Err(DecodeError::AfterCut { plane: d.planes_decoded() }))
                    }
                    Ok(PlaneStatus::Complete) => assert_eq!(est, full_est),
                    Err(e) => panic!("{e}"),
                }
            }
            dec = full;
            assert!(sq_err(&estimate(&dec), &coefs) <= before);
        }
        assert!(estimate(&dec).iter().zip(&coefs).all(|(&e, &k)| e == k as f64), "adaptive lossless");
    }
}
