//! Encode -> decode round trips on synthetic sequences generated here.

use dms_core::metrics::{bpfv, distortion};
use dms_core::synth::{twisting_cylinder, waving_grid};
use dms_core::{decode, decode_prefix, encode, Clusters, Coder, Components, EncoderConfig, Limits, Sequence};

fn kg(orig: &Sequence, bytes: &[u8]) -> f64 {
    let dec = decode(bytes, &Limits::default()).expect("decode");
    assert_eq!(dec.vertex_count(), orig.vertex_count());
    assert_eq!(dec.frame_count(), orig.frame_count());
    distortion(orig, dec.positions()).kg
}

fn same_faces(a: &Sequence, b: &Sequence) {
    let canon = |s: &Sequence| {
        let mut v: Vec<[u32; 3]> = s
            .faces()
            .iter()
            .map(|f| {
                let m = (0..3).min_by_key(|&k| f[k]).unwrap();
                [f[m], f[(m + 1) % 3], f[(m + 2) % 3]]
            })
            .collect();
        v.sort();
        v
    };
    assert_eq!(canon(a), canon(b));
}

#[test]
fn cylinder_speck_default_is_accurate() {
    let s = twisting_cylinder(24, 20, 60);
    let bytes = encode(&s, &EncoderConfig::default()).unwrap();
    let dec = decode(&bytes, &Limits::default()).unwrap();
    same_faces(&s, &dec);
    let d = distortion(&s, dec.positions());
    let rate = bpfv(bytes.len() as u64, s.vertex_count(), s.frame_count());
    eprintln!("cylinder default: {} bytes, {rate:.3} bpfv, KG {:.5}%", bytes.len(), d.kg);
    assert!(d.kg < 0.05, "KG {}", d.kg);
}

#[test]
fn generous_settings_reach_kg_below_001_percent() {
    let s = waving_grid(30, 20, 48);
    for coder in [Coder::Speck, Coder::Range] {
        let cfg = EncoderConfig::default().with_coder(coder).with_quant_bits(16).with_components(Components::Fixed(48));
        let bytes = encode(&s, &cfg).unwrap();
        let e = kg(&s, &bytes);
        eprintln!("grid {coder:?} q16 p48: {} bytes, KG {e:.6}%", bytes.len());
        assert!(e < 0.01, "{coder:?}: KG {e}");
    }
}

#[test]
fn kg_falls_as_rate_rises() {
    let s = twisting_cylinder(20, 16, 50);
    let mut last = (0usize, f64::INFINITY);
    for q in [4u8, 6, 8, 10, 12] {
        let cfg = EncoderConfig::default().with_coder(Coder::Range).with_quant_bits(q);
        let bytes = encode(&s, &cfg).unwrap();
        let e = kg(&s, &bytes);
        eprintln!("range q={q}: {} bytes KG {e:.4}", bytes.len());
        assert!(bytes.len() > last.0 && e < last.1, "q={q}: {} bytes, KG {e}; before {last:?}", bytes.len());
        last = (bytes.len(), e);
    }
}

/// Decodes `bytes` at every chunk boundary: the KG error measured there and the one the index
/// records agree, and neither rises. Returns the last record.
fn check_index(s: &Sequence, bytes: &[u8], what: &str) -> f64 {
    let mut d = dms_core::ProgressiveDecoder::new(Limits::default());
    d.feed(0, bytes).unwrap();
    let (mut last, mut last_record) = (f64::INFINITY, f32::INFINITY);
    for c in &d.info().unwrap().chunks {
        let end = (c.offset + c.len as u64) as usize;
        let dec = decode_prefix(&bytes[..end], &Limits::default()).unwrap();
        let e = distortion(s, dec.positions()).kg;
        assert!(e <= last + 1e-9, "{what}: KG rose to {e} from {last} at byte {end}");
        assert!(c.kg_after <= last_record, "{what}: the index's KG rose at {c:?}");
        assert!((e - c.kg_after as f64).abs() < 1e-3 * e.max(1e-3), "{what}: index says {} measured {e}", c.kg_after);
        (last, last_record) = (e, c.kg_after);
    }
    last_record as f64
}

#[test]
fn every_prefix_decodes_and_error_never_rises_at_chunk_boundaries() {
    let s = twisting_cylinder(16, 12, 40);
    let cfg = EncoderConfig::default().with_clusters(Clusters::Fixed(3)).with_min_cluster_len(8);
    let bytes = encode(&s, &cfg).unwrap();
    let mut d = dms_core::ProgressiveDecoder::new(Limits::default());
    d.feed(0, &bytes[..64.min(bytes.len())]).unwrap();
    let mut d2 = dms_core::ProgressiveDecoder::new(Limits::default());
    d2.feed(0, &bytes).unwrap();
    let info = d2.info().unwrap().clone();
    assert!(info.clusters >= 2);
    check_index(&s, &bytes, "3 clusters");
    // Arbitrary cuts decode too (inside chunks, embedded).
    for cut in (info.base_len as usize..bytes.len()).step_by(97) {
        let dec = decode_prefix(&bytes[..cut], &Limits::default()).unwrap();
        assert!(distortion(&s, dec.positions()).kg.is_finite());
    }
}

#[test]
fn every_transform_round_trips_and_refines() {
    use dms_core::{SgwtConfig, Transform};
    let s = twisting_cylinder(14, 12, 30);
    for (name, transform, band_chunks) in [
        ("none", Transform::None, false),
        ("lifting", Transform::Lifting { levels: 4 }, false),
        ("lifting, band chunks", Transform::Lifting { levels: 4 }, true),
        ("sgwt", Transform::Sgwt(SgwtConfig::default()), false),
        ("sgwt, band chunks", Transform::Sgwt(SgwtConfig::default()), true),
    ] {
        let cfg = EncoderConfig::default().with_transform(transform).with_band_chunks(band_chunks).with_quant_bits(18).with_components(Components::Fixed(30));
        let bytes = encode(&s, &cfg).unwrap();
        let e = kg(&s, &bytes);
        eprintln!("{name}: {} bytes, KG {e:.5} %", bytes.len());
        // SGWT's dual synthesis is exact to ~1e-5 (sgwt.md); lifting and none to rounding.
        assert!(e < 0.01, "{name}: KG {e}");
        let mut d = dms_core::ProgressiveDecoder::new(Limits::default());
        d.feed(0, &bytes).unwrap();
        let info = d.info().unwrap().clone();
        let groups: std::collections::BTreeSet<u8> = info.chunks.iter().map(|c| c.group).collect();
        assert_eq!(groups.len() > 1, band_chunks, "{name}: groups {groups:?}");
        let mut last = f32::INFINITY;
        for c in &info.chunks {
            assert!(c.kg_after <= last, "{name}: KG rose at {c:?}");
            last = c.kg_after;
        }
    }
}

#[test]
fn budgets_are_met() {
    use dms_core::Budget;
    let s = twisting_cylinder(16, 12, 40);
    let n = (s.vertex_count() * s.frame_count()) as f64;
    let full = encode(&s, &EncoderConfig::default()).unwrap().len() as u64;
    for budget in [Budget::Bytes(full / 2), Budget::Bpfv(2.0), Budget::Kg(0.5)] {
        let cfg = EncoderConfig::default().with_budget(budget);
        let bytes = encode(&s, &cfg).unwrap();
        let e = kg(&s, &bytes);
        eprintln!("{budget:?}: {} bytes, KG {e:.4}", bytes.len());
        // The index records what a decode of every chunk boundary measures, the cut last
        // chunk included (the encoder measures the budget's cut once, not the whole file again).
        let last = check_index(&s, &bytes, &format!("{budget:?}"));
        assert!((e - last).abs() < 1e-3 * e, "{budget:?}: the last record {last} is the file's {e}");
        match budget {
            Budget::Bytes(b) => assert!(bytes.len() as u64 <= b && bytes.len() as u64 > b * 9 / 10),
            Budget::Bpfv(r) => assert!(bpfv(bytes.len() as u64, s.vertex_count(), s.frame_count()) <= r && bytes.len() as f64 > 0.9 * r * n / 8.0),
            Budget::Kg(t) => {
                assert!(e <= t * 1.001, "KG {e} above target {t}");
                // Tight: the last chunk is cut to the target, so a shorter prefix misses it.
                let shorter = dms_core::decode_prefix(&bytes[..bytes.len() * 97 / 100], &dms_core::Limits::default()).unwrap();
                let e_short = dms_core::metrics::distortion(&s, shorter.positions()).kg;
                assert!(e_short > t, "97 % of the file still gives KG {e_short} <= {t}");
            }
        }
    }
    let tiny = EncoderConfig::default().with_budget(Budget::Bytes(100));
    assert!(matches!(encode(&s, &tiny), Err(dms_core::Error::Config(_))));
    // A budget above what q allows is still used: the encoder refines the step.
    let coarse = EncoderConfig::default().with_quant_bits(8);
    let at_q = encode(&s, &coarse).unwrap();
    let more = encode(&s, &coarse.clone().with_budget(Budget::Bytes(2 * at_q.len() as u64))).unwrap();
    eprintln!("q = 8: {} bytes, KG {:.4}; budget twice that: {} bytes, KG {:.4}", at_q.len(), kg(&s, &at_q), more.len(), kg(&s, &more));
    assert!(more.len() > at_q.len() * 19 / 10 && kg(&s, &more) < kg(&s, &at_q) / 2.0);
    let reach = encode(&s, &coarse.with_budget(Budget::Kg(kg(&s, &at_q) / 4.0))).unwrap();
    assert!(kg(&s, &reach) <= kg(&s, &at_q) / 4.0 * 1.001);
}

/// A budget is designed for at every transform depth: the coarse bands' weights give the
/// stream more bit-plane levels than q + 1 (the 40 x 30 cylinder: 20 at q = 16), and the level
/// search and side-info design follow the stream's own count (`encode::Analyses::levels`). With
/// q + 2 as the search's top, no design reached a budget just under the full file: the encoder
/// raised q (finer step, larger side info), and 6 lifting levels on cow at 1.21 bpfv ended at
/// KG 0.79 % instead of 0.39 %.
#[test]
fn budgets_below_the_full_file_keep_q_at_every_lifting_depth() {
    use dms_core::{Budget, Transform};
    let s = twisting_cylinder(40, 30, 60);
    let q_of = |bytes: &[u8]| dms_core::container::parse_head(bytes, &Limits::default()).unwrap().1.header.quant_bits;
    for levels in [3, 4, 6] {
        let lifting = EncoderConfig::default().with_transform(Transform::Lifting { levels });
        let full = encode(&s, &lifting).unwrap();
        for share in [0.3, 0.9] {
            let b = (full.len() as f64 * share) as u64;
            let bytes = encode(&s, &lifting.clone().with_budget(Budget::Bytes(b))).unwrap();
            eprintln!("{levels} lifting levels, {share} of the full file: q = {}, KG {:.4} %", q_of(&bytes), kg(&s, &bytes));
            assert!(bytes.len() as u64 <= b && bytes.len() as f64 > 0.99 * b as f64, "{levels} levels: {} of {b} bytes", bytes.len());
            assert_eq!(q_of(&bytes), q_of(&full), "{levels} levels, {share} of the full file");
        }
    }
}

/// `Clusters::Auto` under a budget keeps the best of the cluster counts it tries, each coded as
/// `Clusters::Fixed(k)` codes it (the encoder keeps the PCAs of one cluster count at a time for
/// the candidates of a search). On this cylinder K = 1 wins by far, as on every real sequence.
#[test]
fn auto_cluster_count_is_the_best_fixed_count() {
    use dms_core::Budget;
    let s = twisting_cylinder(16, 12, 60);
    let full = encode(&s, &EncoderConfig::default()).unwrap().len() as u64;
    let at = |clusters| EncoderConfig::default().with_clusters(clusters).with_min_cluster_len(8).with_budget(Budget::Bytes(full / 3));
    let auto = encode(&s, &at(Clusters::Auto)).unwrap();
    let fixed: Vec<(usize, Vec<u8>)> = [1, 2, 3, 4, 6, 8].into_iter().map(|k| (k, encode(&s, &at(Clusters::Fixed(k))).unwrap())).collect();
    for (k, f) in &fixed {
        eprintln!("K = {k}: {} bytes, KG {:.4} %", f.len(), kg(&s, f));
    }
    assert!(fixed.iter().any(|(_, f)| *f == auto), "the auto file is none of the fixed-K files");
    let best = fixed.iter().map(|(_, f)| kg(&s, f)).fold(f64::INFINITY, f64::min);
    assert!(kg(&s, &auto) <= best * (1.0 + 1e-9), "auto KG {} above the best fixed K's {best}", kg(&s, &auto));
}

/// The decoder applies independent (cluster, band group) streams on several threads when it
/// holds their chunks at once (`feed` of a whole file). That must give exactly what applying
/// the chunks one at a time gives: one CSPECK stream per band (band
/// chunks), and the four streams (coarse bands, finest band, each split by signal) the encoder
/// writes for a cluster of more than 2^20 coefficients.
#[test]
fn parallel_streams_decode_as_one_chunk_at_a_time() {
    use dms_core::{ProgressiveDecoder, Transform};
    let cases = [
        ("band chunks", twisting_cylinder(14, 12, 30), EncoderConfig::default().with_band_chunks(true), 4),
        (
            "two streams",
            twisting_cylinder(128, 100, 40),
            EncoderConfig::default().with_components(Components::Fixed(90)).with_transform(Transform::Lifting { levels: 4 }),
            4,
        ),
    ];
    for (name, s, cfg, streams) in cases {
        let bytes = encode(&s, &cfg).unwrap();
        let mut whole = ProgressiveDecoder::new(Limits::default());
        whole.feed(0, &bytes).unwrap();
        let info = whole.info().unwrap().clone();
        let groups: std::collections::BTreeSet<u8> = info.chunks.iter().map(|c| c.group).collect();
        assert_eq!(groups.len(), streams, "{name}: groups {groups:?}");
        let expected = whole.frames().unwrap().to_vec();
        assert!(distortion(&s, &expected).kg < 0.05, "{name}");
        // Base layer first, then the chunks in file order: each is applied as it arrives, alone.
        let mut one = ProgressiveDecoder::new(Limits::default());
        one.feed(0, &bytes[..info.base_len as usize]).unwrap();
        for c in &info.chunks {
            let (a, b) = (c.offset as usize, c.offset as usize + c.len as usize);
            one.feed(a as u64, &bytes[a..b]).unwrap();
        }
        assert_eq!(one.frames().unwrap(), &expected[..], "{name}");
    }
}

/// `decode` and `decode_prefix` move the decoder's positions out instead of copying them: the
/// sequence must be the one `ProgressiveDecoder::sequence` gives, attributes and rate included.
#[test]
fn decode_gives_the_progressive_decoders_sequence() {
    use dms_core::{synth::textured_cylinder, ProgressiveDecoder};
    let s = textured_cylinder(12, 10, 24).with_frame_rate(Some(30.0));
    let bytes = encode(&s, &EncoderConfig::default()).unwrap();
    let cut = bytes.len() * 2 / 3;
    for (what, got, mut from) in [
        ("whole", decode(&bytes, &Limits::default()).unwrap(), ProgressiveDecoder::of_file(&bytes, &Limits::default()).unwrap()),
        (
            "prefix",
            decode_prefix(&bytes[..cut], &Limits::default()).unwrap(),
            ProgressiveDecoder::of_prefix(&bytes[..cut], &Limits::default()).unwrap(),
        ),
    ] {
        let want = from.sequence().unwrap().unwrap();
        assert_eq!(got.positions(), want.positions(), "{what}");
        assert_eq!(got.faces(), want.faces(), "{what}");
        assert_eq!(got.attributes(), want.attributes(), "{what}");
        assert!(got.attributes().is_some(), "{what}: the cylinder's UVs are kept");
        assert_eq!(got.frame_rate(), Some(30.0), "{what}");
    }
}

/// Every coder writes a file that says so ([`dms_core::FileInfo::coder`]) and decodes; the
/// 2.0 adaptive coder (no sibling contexts) is one the encoder still writes.
#[test]
fn every_coder_round_trips_and_is_named_by_the_file() {
    let s = twisting_cylinder(12, 10, 24);
    for coder in [Coder::Range, Coder::Speck, Coder::SpeckAdaptive, Coder::SpeckAdaptive20] {
        let transform = dms_core::Transform::Lifting { levels: 3 };
        let bytes = encode(&s, &EncoderConfig::default().with_coder(coder).with_transform(transform)).unwrap();
        let d = dms_core::ProgressiveDecoder::of_file(&bytes, &Limits::default()).unwrap();
        let info = d.info().unwrap();
        assert_eq!((info.coder, info.transform), (coder, transform));
        assert_eq!(info.coder.to_string().parse::<Coder>().unwrap(), coder);
        let e = kg(&s, &bytes);
        assert!(e < 0.05, "{coder}: KG {e}");
    }
}

/// An input larger than a default decoder reads is refused by the limit it exceeds, before a
/// frame is read.
#[test]
fn encoder_names_the_limit_an_input_exceeds() {
    struct Tall(Vec<[u32; 3]>);
    impl dms_core::FrameSource for Tall {
        fn vertex_count(&self) -> usize {
            3
        }
        fn frame_count(&self) -> usize {
            Limits::default().max_frames as usize + 1
        }
        fn faces(&self) -> &[[u32; 3]] {
            &self.0
        }
        fn read(&self, _: std::ops::Range<usize>) -> Result<std::borrow::Cow<'_, [[f32; 3]]>, dms_core::InputError> {
            panic!("read before the limits were checked")
        }
    }
    let err = dms_core::encode_source(&Tall(vec![[0, 1, 2]]), &EncoderConfig::default()).unwrap_err();
    let max = Limits::default().max_frames;
    assert!(matches!(err, dms_core::Error::LimitsExceeded { what: "frames", value, limit } if value == max + 1 && limit == max), "{err}");
}
