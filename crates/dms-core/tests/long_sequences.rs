//! Long sequences: clusters bounded in length, frames read on demand, the file's properties
//! (every prefix decodes, the index's KG never rises, the decoder's KG is the index's) at many
//! clusters. Small N keeps these fast; `scripts/scale.sh` measures the real sizes.

use dms_core::metrics::distortion;
use dms_core::synth::Wander;
use dms_core::{container, decode, decode_prefix, encode, encode_source, encode_to, source, Budget, EncoderConfig, FrameSource, Limits};

fn clusters(bytes: &[u8]) -> Vec<container::ClusterRecord> {
    container::parse_head(bytes, &Limits::default()).unwrap().1.clusters
}

#[test]
fn a_long_sequence_gets_as_few_clusters_as_the_bound_allows() {
    let src = Wander::new(64, 1000, 5);
    let cfg = EncoderConfig::default().with_max_cluster_len(90);
    let bytes = encode_source(&src, &cfg).unwrap();
    let c = clusters(&bytes);
    assert_eq!(c.len(), 1000usize.div_ceil(90));
    assert!(c.iter().all(|r| r.len <= 90 && r.len >= cfg.min_cluster_len as u32));
    assert_eq!(c.iter().map(|r| r.len).sum::<u32>(), 1000);
    let seq = src.sequence();
    let dec = decode(&bytes, &Limits::default()).unwrap();
    let kg = distortion(&seq, dec.positions()).kg;
    let (_, base) = container::parse_head(&bytes, &Limits::default()).unwrap();
    let recorded = base.chunks.last().unwrap().kg_after as f64;
    assert!((kg - recorded).abs() <= 1e-3 * recorded.max(1e-6) + 1e-6, "decoder {kg} vs index {recorded}");
    assert!(kg < 0.05, "KG {kg}");
    // The index's KG never rises along the file, whatever the number of clusters.
    let mut prev = f32::INFINITY;
    for r in &base.chunks {
        assert!(r.kg_after <= prev, "KG rises at {r:?}");
        prev = r.kg_after;
    }
}

#[test]
fn a_short_clip_keeps_one_cluster() {
    let src = Wander::new(64, 200, 5);
    let bytes = encode_source(&src, &EncoderConfig::default()).unwrap();
    assert_eq!(clusters(&bytes).len(), 1);
}

#[test]
fn frames_read_on_demand_encode_as_the_sequence_in_memory() {
    let src = Wander::new(80, 400, 9);
    let seq = src.sequence();
    for cfg in [
        EncoderConfig::default().with_max_cluster_len(150),
        EncoderConfig::default().with_max_cluster_len(150).with_budget(Budget::Bpfv(1.5)),
        EncoderConfig::default().with_max_cluster_len(150).with_budget(Budget::Kg(0.2)),
    ] {
        assert_eq!(encode_source(&src, &cfg).unwrap(), encode(&seq, &cfg).unwrap(), "{:?}", cfg.budget);
    }
    assert_eq!(source::to_sequence(&src).unwrap(), seq);
}

#[test]
fn chunks_kept_in_a_scratch_file_make_the_file_made_in_memory() {
    // Cut by a byte budget, searched for a KG, and whole: rate control reads the chunks back.
    let src = Wander::new(80, 400, 4);
    let path = std::env::temp_dir().join(format!("dms-scratch-test-{}", std::process::id()));
    let scratch = std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(true).open(&path).unwrap();
    let full = encode_source(&src, &EncoderConfig::default().with_max_cluster_len(120)).unwrap().len() as u64;
    for budget in [None, Some(Budget::Bytes(6000)), Some(Budget::Kg(0.2))] {
        let cfg = EncoderConfig::default().with_max_cluster_len(120).with_budget(budget);
        let mut out = Vec::new();
        let done = encode_to(&src, &cfg, &mut out, Some(&scratch)).unwrap();
        let mem = encode_source(&src, &cfg).unwrap();
        assert_eq!(out, mem, "{budget:?}");
        assert_eq!(done.bytes, mem.len() as u64);
        let recorded = container::parse_head(&mem, &Limits::default()).unwrap().1.chunks.last().unwrap().kg_after as f64;
        assert_eq!(done.kg, recorded);
        // The chunks went to the scratch file; of the candidates a search tried, only the
        // winner's stay there (a finer step's file at most doubles in size).
        let used = scratch.metadata().unwrap().len();
        assert!(used > 0 && used <= 3 * full, "{budget:?}: {used} bytes of scratch, full file {full}");
    }
    std::fs::remove_file(path).unwrap();
}

#[test]
fn budgets_hold_and_prefixes_decode_over_many_clusters() {
    let src = Wander::new(60, 600, 2);
    let seq = src.sequence();
    let n = (60f64.sqrt().round() as usize) * (60 / 8);
    assert_eq!(src.vertex_count(), n);
    let budget = 600 * n / 8; // 1 bpfv
    let cfg = EncoderConfig::default().with_max_cluster_len(64).with_budget(Budget::Bytes(budget as u64));
    let bytes = encode(&seq, &cfg).unwrap();
    assert!(bytes.len() <= budget && bytes.len() as f64 >= 0.9 * budget as f64, "{} of {budget}", bytes.len());
    assert_eq!(clusters(&bytes).len(), 10);
    let base_len = container::parse_head(&bytes, &Limits::default()).unwrap().0.base_len as usize;
    let mut last = f64::INFINITY;
    for frac in [0.0, 0.3, 0.5, 0.8, 1.0] {
        let cut = base_len + ((bytes.len() - base_len) as f64 * frac) as usize;
        let dec = decode_prefix(&bytes[..cut], &Limits::default()).unwrap();
        let kg = distortion(&seq, dec.positions()).kg;
        assert!(kg <= last * 1.0001, "{frac}: KG {kg} after {last}");
        last = kg;
    }
}

#[test]
fn a_bad_frame_read_late_is_named() {
    /// A source whose frame 700 cannot be read.
    struct Broken(Wander);
    impl FrameSource for Broken {
        fn vertex_count(&self) -> usize {
            self.0.vertex_count()
        }
        fn frame_count(&self) -> usize {
            self.0.frame_count()
        }
        fn faces(&self) -> &[[u32; 3]] {
            self.0.faces()
        }
        fn read(&self, frames: std::ops::Range<usize>) -> Result<std::borrow::Cow<'_, [[f32; 3]]>, dms_core::InputError> {
            if frames.contains(&700) {
                return Err(dms_core::InputError::new(dms_core::InputErrorKind::NoFrames).at_frame(700));
            }
            self.0.read(frames)
        }
    }
    let e = encode_source(&Broken(Wander::new(30, 900, 1)), &EncoderConfig::default()).unwrap_err();
    assert!(e.to_string().contains("frame 700"), "{e}");
}

/// Feeds the base layer and then the ranges `want` asks for; returns the bytes transferred.
fn fetch(file: &[u8], d: &mut dms_core::ProgressiveDecoder, want: dms_core::Want) -> u64 {
    let mut moved = 0;
    while d.info().is_none() {
        let r = d.next_wanted().unwrap();
        d.feed(r.start, &file[r.start as usize..r.end as usize]).unwrap();
        moved += r.end - r.start;
    }
    for r in d.wanted(want) {
        d.feed(r.start, &file[r.start as usize..r.end as usize]).unwrap();
        moved += r.end - r.start;
    }
    moved
}

#[test]
fn a_window_fetches_only_its_clusters_and_their_keys_and_decodes_as_the_whole_file() {
    let src = Wander::new(40, 3000, 4);
    let cfg = EncoderConfig::default().with_max_cluster_len(100).with_prediction(true);
    let file = encode_source(&src, &cfg).unwrap();
    let full = decode(&file, &Limits::default()).unwrap();
    let n = src.vertex_count();
    let (pre, base) = container::parse_head(&file, &Limits::default()).unwrap();
    let chunk_bytes = pre.file_len - pre.base_len;
    for window in [1450..1550, 0..1, 2999..3000, 1500..1600] {
        let mut d = dms_core::ProgressiveDecoder::new(Limits::default());
        let moved = fetch(&file, &mut d, dms_core::Want::Frames { start: window.start, end: window.end });
        // Only the clusters holding the window and their keys: their chunk bytes plus the base
        // layer.
        let holds = |c: &container::ClusterRecord| (c.start as usize) < window.end && window.start < (c.start + c.len) as usize;
        let key_of = |k: usize| base.keys.get(k).copied().flatten().map(usize::from);
        let touched: Vec<_> = base
            .clusters
            .iter()
            .enumerate()
            .filter(|&(k, c)| holds(c) || base.clusters.iter().enumerate().any(|(j, cj)| holds(cj) && key_of(j) == Some(k)))
            .collect();
        let theirs: u64 = base.chunks.iter().filter(|r| touched.iter().any(|(k, _)| *k == r.cluster as usize)).map(|r| r.len as u64).sum();
        assert_eq!(moved, pre.base_len + theirs, "{window:?}");
        let frames: usize = touched.iter().map(|(_, c)| c.len as usize).sum();
        assert!(theirs <= chunk_bytes * 2 * frames as u64 / 3000, "{window:?}: {theirs} bytes for {frames} frames");
        let got = d.window(window.clone()).unwrap().unwrap();
        assert_eq!(&got[..], &full.positions()[window.start * n..window.end * n], "{window:?}");
    }
    let mut d = dms_core::ProgressiveDecoder::new(Limits::default());
    fetch(&file, &mut d, dms_core::Want::Frames { start: 0, end: 1 });
    assert!(d.window(2990..3001).unwrap().is_err());
}

#[test]
fn a_player_draws_the_last_synthesis_until_its_refresh_is_complete_then_the_current_one() {
    // Several clusters, joint and per axis, and motion with noise in it, so that the signals
    // are many blocks of 32 (a refresh of several steps). After each run of chunks `frame_shown`
    // gives what it gave before them; every other run the refresh is left after one step, to be
    // carried on after the next run's chunks; a refresh carried to the end gives every frame
    // bit for bit as `frames()` does.
    let cylinder = dms_core::synth::twisting_cylinder(12, 16, 96);
    let mut noise = 0x9e37_79b9_7f4a_7c15u64;
    let noisy: Vec<[f32; 3]> = cylinder
        .positions()
        .iter()
        .map(|p| {
            p.map(|x| {
                noise ^= noise << 13;
                noise ^= noise >> 7;
                noise ^= noise << 17;
                x + (noise % 1000) as f32 * 2e-5
            })
        })
        .collect();
    let noisy = cylinder.with_positions(noisy).unwrap();
    for cfg in [EncoderConfig::default().with_max_cluster_len(48), EncoderConfig::default().with_max_cluster_len(32).with_trajectories(dms_core::Trajectories::PerAxis)] {
        let file = encode(&noisy, &cfg).unwrap();
        let (pre, base) = container::parse_head(&file, &Limits::default()).unwrap();
        let (n, f) = (noisy.vertex_count(), noisy.frame_count());
        assert!(base.clusters.len() > 1);
        let starts: Vec<usize> = base.clusters.iter().scan(0, |at, c| Some(std::mem::replace(at, *at + c.len as usize))).collect();
        let mut d = dms_core::ProgressiveDecoder::new(Limits::default());
        d.feed(0, &file[..pre.base_len as usize]).unwrap();
        let mut frame = vec![[0.0f32; 3]; n];
        let mut shown: Vec<Vec<[f32; 3]>> = starts
            .iter()
            .map(|&t| {
                d.frame_shown(t, &mut frame).unwrap().unwrap();
                frame.clone()
            })
            .collect();
        let mut order: Vec<_> = base.chunks.iter().collect();
        order.sort_by_key(|c| c.offset);
        let mut most_steps = 0;
        for (i, run) in order.chunks(3).enumerate() {
            for c in run {
                let at = c.offset as usize;
                d.feed(c.offset, &file[at..at + c.len as usize]).unwrap();
            }
            for (k, &t) in starts.iter().enumerate() {
                d.frame_shown(t, &mut frame).unwrap().unwrap();
                assert_eq!(frame, shown[k], "cluster {k} after run {i}: the synthesis shown before");
                let mut steps = 0;
                if i % 2 == 0 {
                    while d.refresh(t).unwrap().unwrap() != dms_core::Refresh::Current {
                        steps += 1;
                    }
                } else {
                    d.refresh(t).unwrap().unwrap();
                }
                most_steps = most_steps.max(steps);
                d.frame_shown(t, &mut frame).unwrap().unwrap();
                shown[k] = frame.clone();
            }
            if i % 2 == 0 {
                let all = d.frames().unwrap().to_vec();
                for t in 0..f {
                    d.frame_shown(t, &mut frame).unwrap().unwrap();
                    assert!(frame.iter().zip(&all[t * n..(t + 1) * n]).all(|(a, b)| a.map(f32::to_bits) == b.map(f32::to_bits)), "frame {t} after run {i}");
                }
            }
        }
        assert!(most_steps > 2, "a refresh of several blocks ({most_steps} steps)");
    }
}

#[test]
fn one_frame_synthesized_alone_is_that_frame_of_the_whole_reconstruction() {
    // After every chunk (file order, several clusters, both band groups of a two-stream
    // cluster, per-axis and joint PCA), every frame equals its slice of `frames()` bit for bit.
    for (src, cfg) in [
        (Wander::new(40, 240, 3), EncoderConfig::default().with_max_cluster_len(80)),
        (Wander::new(30, 120, 4), EncoderConfig::default().with_max_cluster_len(60).with_band_chunks(true).with_trajectories(dms_core::Trajectories::PerAxis)),
    ] {
        let file = encode_source(&src, &cfg).unwrap();
        let (pre, base) = container::parse_head(&file, &Limits::default()).unwrap();
        let n = src.vertex_count();
        let mut d = dms_core::ProgressiveDecoder::new(Limits::default());
        d.feed(0, &file[..pre.base_len as usize]).unwrap();
        let mut frame = vec![[0.0f32; 3]; n];
        let mut order: Vec<_> = base.chunks.iter().collect();
        order.sort_by_key(|c| c.offset);
        for (i, c) in order.iter().enumerate() {
            let at = c.offset as usize;
            d.feed(c.offset, &file[at..at + c.len as usize]).unwrap();
            if i % 3 != 0 && i + 1 != order.len() {
                continue;
            }
            let all = d.frames().unwrap().to_vec();
            for t in 0..src.frame_count() {
                d.frame(t, &mut frame).unwrap().unwrap();
                assert!(frame.iter().zip(&all[t * n..(t + 1) * n]).all(|(a, b)| a.map(f32::to_bits) == b.map(f32::to_bits)), "frame {t} after chunk {i}");
            }
        }
        assert!(d.frame(src.frame_count(), &mut frame).unwrap().is_err());
        assert!(d.frame(0, &mut frame[1..]).unwrap().is_err());
    }
}

/// Cross-cluster prediction (format 2.4): on a long sequence most clusters are predicted from a
/// key, the file is smaller than with every cluster on its own at the same error, and the
/// decoder's error after every chunk is the one the index records.
#[test]
fn predicted_clusters_cost_less_and_decode_as_recorded() {
    let src = Wander::new(120, 1200, 6);
    let seq = src.sequence();
    let off = EncoderConfig::default().with_max_cluster_len(100).with_prediction(false);
    let on = off.clone().with_prediction(true);
    let (a, b) = (encode_source(&src, &on).unwrap(), encode_source(&src, &off).unwrap());
    let (pre, base) = container::parse_head(&a, &Limits::default()).unwrap();
    let predicted = base.keys.iter().filter(|p| p.is_some()).count();
    assert!(pre.minor == 4 && predicted >= base.clusters.len() / 2, "{predicted} of {} predicted", base.clusters.len());
    let (pre_b, base_b) = container::parse_head(&b, &Limits::default()).unwrap();
    assert!(pre_b.minor == 3 && base_b.keys.is_empty());
    let kg = |f: &[u8]| distortion(&seq, decode(f, &Limits::default()).unwrap().positions()).kg;
    assert!(kg(&a) <= 1.05 * kg(&b), "KG {} against {}", kg(&a), kg(&b));
    // Small N: the basis columns, which prediction does not touch, are most of the file.
    assert!((a.len() as f64) < 0.95 * b.len() as f64, "{} bytes against {}", a.len(), b.len());
    // Every chunk boundary: the decode of the prefix has the index's KG, which never rises.
    let mut prev = f64::INFINITY;
    for (i, r) in base.chunks.iter().enumerate().step_by(7).chain(base.chunks.iter().enumerate().next_back()) {
        let end = (r.offset + r.len as u64) as usize;
        let got = distortion(&seq, decode_prefix(&a[..end], &Limits::default()).unwrap().positions()).kg;
        let rec = r.kg_after as f64;
        assert!((got - rec).abs() <= 1e-3 * rec + 1e-6, "chunk {i}: decoder {got} against index {rec}");
        assert!(rec <= prev);
        prev = rec;
    }
    // Under a KG budget too.
    let kg_on = encode_source(&src, &on.with_budget(Budget::Kg(0.3))).unwrap();
    let kg_off = encode_source(&src, &off.with_budget(Budget::Kg(0.3))).unwrap();
    assert!(kg(&kg_on) <= 0.3 && kg_on.len() < kg_off.len(), "{} against {} bytes", kg_on.len(), kg_off.len());
}

/// Chunks fed in any order, with a key's chunks arriving after its dependents', end at the
/// sequential decode; before that, a dependent shows its own planes and the key as far as
/// both have come.
#[test]
fn predicted_clusters_decode_the_same_whatever_the_order_of_chunks() {
    let src = Wander::new(50, 400, 2);
    let file = encode_source(&src, &EncoderConfig::default().with_max_cluster_len(100).with_prediction(true)).unwrap();
    let (pre, base) = container::parse_head(&file, &Limits::default()).unwrap();
    assert!(base.keys.iter().any(Option::is_some));
    let full = decode(&file, &Limits::default()).unwrap();
    let mut d = dms_core::ProgressiveDecoder::new(Limits::default());
    d.feed(0, &file[..pre.base_len as usize]).unwrap();
    // Reverse file order: the last cluster's chunks first, the key's last.
    for r in base.chunks.iter().rev() {
        let (s, e) = (r.offset as usize, (r.offset + r.len as u64) as usize);
        d.feed(r.offset, &file[s..e]).unwrap();
        assert!(d.frames().unwrap().iter().all(|p| p.iter().all(|v| v.is_finite())));
    }
    assert_eq!(d.frames().unwrap(), full.positions());
}

/// A cluster table whose key is a later cluster, the cluster itself or a predicted cluster, and
/// prediction weights that do not decode, are format errors, not panics or wrong decodes.
#[test]
fn bad_predictions_are_format_errors() {
    fn refs(c: &[Vec<u8>]) -> Vec<&[u8]> {
        c.iter().map(Vec::as_slice).collect()
    }
    let src = Wander::new(40, 400, 2);
    let file = encode_source(&src, &EncoderConfig::default().with_max_cluster_len(100).with_prediction(true)).unwrap();
    let (_, base) = container::parse_head(&file, &Limits::default()).unwrap();
    let chunks: Vec<Vec<u8>> = base.chunks.iter().map(|r| file[r.offset as usize..(r.offset + r.len as u64) as usize].to_vec()).collect();
    let k = base.keys.iter().rposition(Option::is_some).unwrap();
    let dependent = base.keys.iter().position(Option::is_some).unwrap();
    assert!(dependent < k, "two predicted clusters");
    for key in [k as u16, k as u16 + 1, dependent as u16] {
        let mut b = base.clone();
        b.keys[k] = Some(key);
        let e = decode(&container::write(&b, &refs(&chunks)), &Limits::default()).unwrap_err();
        assert!(matches!(e, dms_core::Error::Format(_)), "key {key}: {e}");
    }
    // The weights' length (the last 4 bytes of the first unit's column region) made too long:
    // the cluster's first chunk is rejected.
    let first = base.chunks.iter().position(|r| r.cluster as usize == k).unwrap();
    let mut bad = chunks.clone();
    let len = u32::from_le_bytes(bad[first][6..10].try_into().unwrap()) as usize;
    bad[first][10 + len - 4..10 + len].copy_from_slice(&u32::MAX.to_le_bytes());
    let e = decode(&container::write(&base, &refs(&bad)), &Limits::default()).unwrap_err();
    assert!(e.to_string().contains("chunk"), "{e}");
}
