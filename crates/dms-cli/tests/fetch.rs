//! `dms fetch` end to end against loopback servers: one that honours single ranges, one with
//! multipart, one that ignores Range, and misbehaving ones (corrupt bytes, dropped connections,
//! 503s). Every fetched result must equal a local decode of the same chunks, bit for bit.

mod support;

use dms_core::{FileInfo, Limits, ProgressiveDecoder, Want};
use std::process::Output;
use std::sync::OnceLock;
use support::{assert_same, dms, info_of, local_decode, read_pc2, Behaviour, TempDir, TestServer};

fn file() -> &'static [u8] {
    static F: OnceLock<Vec<u8>> = OnceLock::new();
    F.get_or_init(|| {
        dms_core::encode(&dms_core::synth::twisting_cylinder(24, 20, 40), &dms_core::EncoderConfig::default()).unwrap()
    })
}

/// The same sequence in 3 temporal clusters: time order differs from plane order.
fn file3() -> &'static [u8] {
    static F: OnceLock<Vec<u8>> = OnceLock::new();
    F.get_or_init(|| {
        let cfg = dms_core::EncoderConfig::default().with_clusters(dms_core::Clusters::Fixed(3));
        dms_core::encode(&dms_core::synth::twisting_cylinder(24, 20, 40), &cfg).unwrap()
    })
}

fn info() -> FileInfo {
    info_of(file())
}

/// A local decode of the base layer and the chunks `idx` (fed in that order).
fn local(idx: &[usize]) -> Vec<[f32; 3]> {
    local_decode(file(), idx)
}

/// Bytes a `bytes=a-b,c-d` header asks for.
fn range_bytes(h: &str) -> u64 {
    h.trim_start_matches("bytes=")
        .split(',')
        .map(|r| {
            let (a, b) = r.split_once('-').unwrap();
            b.parse::<u64>().unwrap() + 1 - a.parse::<u64>().unwrap()
        })
        .sum()
}

fn all_chunks() -> Vec<usize> {
    (0..info().chunks.len()).collect()
}

fn ok(out: &Output) -> String {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "dms fetch failed: {err}\n{}", String::from_utf8_lossy(&out.stdout));
    err
}

fn fetch_to(server: &TestServer, url: &str, tmp: &TempDir, extra: &[&str]) -> (Vec<[f32; 3]>, String) {
    let out = tmp.join("out.pc2");
    // A small first request (the test file is 15 KB), so that chunks come by range.
    let mut args = vec!["fetch", url, "-o", out.to_str().unwrap(), "--backoff-ms", "10", "--first-bytes", "2048"];
    args.extend_from_slice(extra);
    let err = ok(&dms(&args));
    let _ = server;
    (read_pc2(&out), err)
}

#[test]
fn full_fetch_equals_local_decode() {
    let s = TestServer::start(file().to_vec(), Behaviour::default());
    let tmp = TempDir::new("full");
    let (got, _) = fetch_to(&s, &s.url, &tmp, &[]);
    // With the default first request (64 KiB), the whole test file comes at once.
    let out = tmp.join("default.pc2");
    ok(&dms(&["fetch", &s.url, "-o", out.to_str().unwrap()]));
    assert_same(&read_pc2(&out), &got);
    assert_same(&got, &local(&all_chunks()));
    assert_same(&got, dms_core::decode(file(), &Limits::default()).unwrap().positions());
    // A 64 KiB first request, then one coalesced range per level: no byte fetched twice.
    assert_eq!(s.served(), 2 * file().len() as u64);
    assert!(!tmp.join("out.pc2.partial").exists(), "the resume log is removed after success");
}

#[test]
fn budgeted_fetch_equals_local_decode_of_the_same_chunks() {
    let s = TestServer::start(file().to_vec(), Behaviour::default());
    let info = info();
    let budget = info.base_len + (info.file_len - info.base_len) * 2 / 5;
    let tmp = TempDir::new("budget");
    let (got, _) = fetch_to(&s, &s.url, &tmp, &["--budget", &budget.to_string()]);
    let idx: Vec<usize> = (0..info.chunks.len()).filter(|&i| info.chunks[i].offset + info.chunks[i].len as u64 <= budget).collect();
    assert!(!idx.is_empty() && idx.len() < info.chunks.len());
    assert_same(&got, &local(&idx));
    // The same as the decoder's own notion of a byte budget.
    let mut d = ProgressiveDecoder::new(Limits::default());
    d.feed(0, &file()[..info.base_len as usize]).unwrap();
    for r in d.wanted(Want::Bytes(budget)) {
        d.feed(r.start, &file()[r.start as usize..r.end as usize]).unwrap();
    }
    assert_same(&got, d.frames().unwrap());
    assert!(s.served() <= budget, "served {} > budget {budget}", s.served());
}

#[test]
fn kg_target_fetches_the_recorded_prefix() {
    let s = TestServer::start(file().to_vec(), Behaviour::default());
    let info = info();
    let target = f64::from(info.chunks[info.chunks.len() / 2].kg_after);
    let tmp = TempDir::new("kg");
    let (got, _) = fetch_to(&s, &s.url, &tmp, &["--kg", &target.to_string()]);
    let n = info.chunks.iter().position(|c| f64::from(c.kg_after) <= target).unwrap() + 1;
    assert_same(&got, &local(&(0..n).collect::<Vec<_>>()));
}

#[test]
fn time_order_uses_multipart_and_budget_follows_the_order() {
    let s = TestServer::start(file3().to_vec(), Behaviour { multipart: true, ..Default::default() });
    let info = info_of(file3());
    assert_eq!(info.clusters, 3);
    let mut order: Vec<usize> = (0..info.chunks.len()).collect();
    order.sort_by_key(|&i| info.chunks[i].cluster);
    let budget = info.base_len + (info.file_len - info.base_len) / 2;
    let mut used = info.base_len;
    let idx: Vec<usize> = order
        .iter()
        .copied()
        .take_while(|&i| {
            used += info.chunks[i].len as u64;
            used <= budget
        })
        .collect();
    let tmp = TempDir::new("time");
    let (got, _) = fetch_to(&s, &s.url, &tmp, &["--order", "time", "--budget", &budget.to_string()]);
    assert_same(&got, &local_decode(file3(), &idx));
    // The first cluster's levels are scattered over the file: one multi-range request.
    let log = s.log();
    assert!(log.iter().any(|r| r.range.as_deref().is_some_and(|h| h.matches(',').count() >= 5)), "multi-range requests: {log:?}");
    let asked: u64 = log.iter().filter_map(|r| r.range.as_deref()).map(range_bytes).sum();
    assert!(asked <= budget, "asked for {asked} bytes, budget {budget}: {log:?}");
    // Unbudgeted, every order gives the whole file's decode.
    let all: Vec<usize> = (0..info.chunks.len()).collect();
    for order in ["time", "band", "plane"] {
        let (got, _) = fetch_to(&s, &s.url, &tmp, &["--order", order]);
        assert_same(&got, &local_decode(file3(), &all));
    }
}

#[test]
fn multi_range_falls_back_to_single_ranges() {
    // This server answers a multi-range request with its first range only.
    let s = TestServer::start(file3().to_vec(), Behaviour::default());
    let tmp = TempDir::new("single");
    let (got, err) = fetch_to(&s, &s.url, &tmp, &["--order", "time"]);
    let n = info_of(file3()).chunks.len();
    assert_same(&got, &local_decode(file3(), &(0..n).collect::<Vec<_>>()));
    assert!(err.contains("one range per request"), "{err}");
    let multi = s.log().iter().filter(|r| r.range.as_deref().is_some_and(|h| h.contains(','))).count();
    assert_eq!(multi, 1, "asked for several ranges once only: {:?}", s.log());
}

#[test]
fn server_ignoring_range_is_read_once() {
    let s = TestServer::start(file().to_vec(), Behaviour { ignore_range: true, ..Default::default() });
    let tmp = TempDir::new("norange");
    let (got, err) = fetch_to(&s, &s.url, &tmp, &[]);
    assert_same(&got, &local(&all_chunks()));
    assert_eq!(s.log().len(), 1, "one plain GET: {:?}", s.log());
    assert!(err.contains("ignores Range"), "{err}");
    // A budget is honoured from the whole body, too.
    let info = info();
    let budget = info.base_len + (info.file_len - info.base_len) / 4;
    let (got, _) = fetch_to(&s, &s.url, &tmp, &["--budget", &budget.to_string()]);
    let idx: Vec<usize> = (0..info.chunks.len()).filter(|&i| info.chunks[i].offset + info.chunks[i].len as u64 <= budget).collect();
    assert_same(&got, &local(&idx));
}

#[test]
fn corrupted_chunk_is_detected_and_refetched() {
    let info = info();
    let c = &info.chunks[info.chunks.len() / 2];
    let at = c.offset + c.len as u64 / 2;
    let s = TestServer::start(file().to_vec(), Behaviour { corrupt_at: Some(at), corrupt_times: 1, ..Default::default() });
    let tmp = TempDir::new("corrupt");
    let (got, err) = fetch_to(&s, &s.url, &tmp, &[]);
    assert!(err.contains("failed its checksum: fetching it again"), "{err}");
    assert_same(&got, &local(&all_chunks()));
    let again: Vec<_> = s.log().into_iter().filter(|r| r.range.as_deref() == Some(&format!("bytes={}-{}", c.offset, c.offset + c.len as u64 - 1))).collect();
    assert_eq!(again.len(), 2, "exactly the bad chunk is asked for again: {:?}", s.log());
}

#[test]
fn persistently_corrupt_chunk_is_reported() {
    let info = info();
    let c = &info.chunks[1];
    let s = TestServer::start(file().to_vec(), Behaviour { corrupt_at: Some(c.offset), corrupt_times: u32::MAX, ..Default::default() });
    let tmp = TempDir::new("corrupt2");
    let out = tmp.join("out.pc2");
    let r = dms(&["fetch", &s.url, "-o", out.to_str().unwrap(), "--retries", "3", "--backoff-ms", "1"]);
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("chunk 1 ") && err.contains("failed its checksum 3 times"), "{err}");
    assert!(!out.exists());
}

#[test]
fn corrupted_base_layer_is_fetched_again() {
    let s = TestServer::start(file().to_vec(), Behaviour { corrupt_at: Some(100), corrupt_times: 1, ..Default::default() });
    let tmp = TempDir::new("corruptbase");
    let (got, err) = fetch_to(&s, &s.url, &tmp, &[]);
    assert_same(&got, &local(&all_chunks()));
    assert!(err.contains("fetching the base layer again"), "{err}");
}

#[test]
fn transient_503s_are_retried_with_backoff() {
    let s = TestServer::start(file().to_vec(), Behaviour { fail_first: 3, ..Default::default() });
    let tmp = TempDir::new("503");
    let (got, err) = fetch_to(&s, &s.url, &tmp, &[]);
    assert_same(&got, &local(&all_chunks()));
    assert_eq!(err.matches("HTTP 503; retrying in").count(), 3, "{err}");
    // Without enough tries, a clear error.
    let s = TestServer::start(file().to_vec(), Behaviour { fail_first: 100, ..Default::default() });
    let r = dms(&["fetch", &s.url, "--retries", "2", "--backoff-ms", "1"]);
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("gave up after 2 tries"), "{err}");
    assert_eq!(err.matches(s.url.as_str()).count(), 1, "the URL once: {err}");
}

#[test]
fn dropped_connection_resumes_where_it_stopped() {
    let info = info();
    // The first response is cut inside the base layer or the first chunks; the next three too.
    let s = TestServer::start(file().to_vec(), Behaviour { drop_after: Some(700), drop_times: 4, ..Default::default() });
    let tmp = TempDir::new("drop");
    let (got, _) = fetch_to(&s, &s.url, &tmp, &[]);
    assert_same(&got, &local(&all_chunks()));
    let log = s.log();
    // The second request starts where the first stopped (byte 700), not at a chunk boundary.
    assert_eq!(log[1].range.as_deref().map(|r| r.starts_with("bytes=700-")), Some(true), "{log:?} (base {})", info.base_len);
    assert_eq!(s.served(), file().len() as u64, "no byte sent twice: {log:?}");
}

#[test]
fn interrupted_fetch_resumes_in_a_later_run() {
    let info = info();
    let half = info.base_len + (info.file_len - info.base_len) / 2;
    // This server dies (503 for ever) after serving about half the file.
    let s1 = TestServer::start(file().to_vec(), Behaviour { die_after_bytes: Some(half), ..Default::default() });
    let tmp = TempDir::new("resume");
    let out = tmp.join("frames");
    let out_s = out.to_str().unwrap();
    let r = dms(&["fetch", &s1.url, "-o", out_s, "--retries", "2", "--backoff-ms", "1", "--first-bytes", "32"]);
    assert_eq!(r.status.code(), Some(2), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(tmp.join("frames.partial").exists());
    let got_first = s1.served();
    assert!(got_first >= half && got_first < info.file_len);
    // A healthy server with the same file: the second run asks only for what is missing.
    let s2 = TestServer::start(file().to_vec(), Behaviour::default());
    let r = dms(&["fetch", &s2.url, "-o", out_s, "--backoff-ms", "1"]);
    let err = ok(&r);
    assert!(err.contains("resuming:"), "{err}");
    assert_eq!(s2.log()[0].range.as_deref(), Some("bytes=0-31"), "only the preamble, to check the version");
    assert_eq!(got_first + s2.served() - 32, info.file_len, "{:?}", s2.log());
    assert!(!tmp.join("frames.partial").exists());
    // The OBJ frames equal the full decode.
    let want = local(&all_chunks());
    let frame1 = std::fs::read_to_string(out.join("frame_00001.obj")).unwrap();
    let v: Vec<[f32; 3]> = frame1
        .lines()
        .filter_map(|l| l.strip_prefix("v "))
        .map(|l| {
            let x: Vec<f32> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
            [x[0], x[1], x[2]]
        })
        .collect();
    assert_eq!(v.len(), info.vertices);
    for (a, b) in v.iter().zip(&want) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() <= 1e-5 * b[k].abs().max(1.0), "{a:?} vs {b:?}");
        }
    }
}

#[test]
fn resume_log_of_another_file_is_discarded() {
    let tmp = TempDir::new("stale");
    let out = tmp.join("out.pc2");
    let mut stale = b"DMSPART1".to_vec();
    stale.extend_from_slice(&0u64.to_le_bytes());
    stale.extend_from_slice(&32u32.to_le_bytes());
    stale.extend_from_slice(&[7u8; 32]);
    std::fs::write(tmp.join("out.pc2.partial"), &stale).unwrap();
    let s = TestServer::start(file().to_vec(), Behaviour::default());
    let err = ok(&dms(&["fetch", &s.url, "-o", out.to_str().unwrap()]));
    assert!(err.contains("another version"), "{err}");
    assert_same(&read_pc2(&out), &local(&all_chunks()));
}

#[test]
fn manifest_url_leads_to_the_stream() {
    let s = TestServer::start(file().to_vec(), Behaviour { manifest: true, ..Default::default() });
    let tmp = TempDir::new("manifest");
    let (got, err) = fetch_to(&s, &format!("{}/manifest", s.base), &tmp, &[]);
    assert!(err.contains("manifest: stream at"), "{err}");
    assert_same(&got, &local(&all_chunks()));
}

#[test]
fn report_rows_fall_in_kg_against_the_original() {
    let s = TestServer::start(file().to_vec(), Behaviour::default());
    let out = dms(&["fetch", &s.url, "--report", "--original", "builtin:cylinder-test", "-q"]);
    // builtin:cylinder-test does not exist: a clear error.
    assert_eq!(out.status.code(), Some(2));
    let tmp = TempDir::new("report");
    // The original as a PC2 (written by `dms decode` would be the decode; write the source instead).
    let seq = dms_core::synth::twisting_cylinder(24, 20, 40);
    dms_core::io::write_pc2(&tmp.join("orig.pc2"), &seq).unwrap();
    dms_core::io::write_obj_sequence(&tmp.join("orig_obj"), &seq).unwrap();
    let faces = tmp.join("orig_obj/frame_00001.obj");
    let out = dms(&["fetch", &s.url, "--report", "--original", tmp.join("orig.pc2").to_str().unwrap(), "--faces", faces.to_str().unwrap(), "-q", "--first-bytes", "32"]);
    ok(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    let rows: Vec<Vec<&str>> = text.lines().skip(1).map(|l| l.split_whitespace().collect()).collect();
    let info = info();
    let levels: std::collections::BTreeSet<u8> = info.chunks.iter().map(|c| c.level).collect();
    assert_eq!(rows.len(), 1 + levels.len(), "{text}");
    let kg: Vec<f64> = rows.iter().map(|r| r[r.len() - 2].parse().unwrap()).collect();
    assert!(kg.windows(2).all(|w| w[1] <= w[0] + 1e-9), "KG falls: {kg:?}\n{text}");
    let last_recorded = f64::from(info.chunks.last().unwrap().kg_after);
    assert!((kg.last().unwrap() - last_recorded).abs() < 1e-3 * last_recorded.max(1.0), "{kg:?} vs recorded {last_recorded}");
    let bytes: u64 = rows.last().unwrap()[rows.last().unwrap().len() - 5].parse().unwrap();
    assert_eq!(bytes, info.file_len, "{text}");
}

/// `--order band`: band groups coarse to fine, each level by level. A file of split streams
/// (format 2.6: each band group's signals in two streams) fetches a group's two streams side by
/// side, level by level, not one stream's every level before the other's.
#[test]
fn band_order_fetches_coarse_bands_first() {
    use dms_core::{Components, EncoderConfig, Transform};
    let band_chunks = (dms_core::synth::twisting_cylinder(24, 20, 40), EncoderConfig::default().with_band_chunks(true), 1);
    // 12 800 vertices x 90 signals: over the million coefficients from which streams are split.
    let split = (
        dms_core::synth::twisting_cylinder(128, 100, 40),
        EncoderConfig::default().with_components(Components::Fixed(90)).with_transform(Transform::Lifting { levels: 4 }),
        2,
    );
    for (seq, cfg, per_group) in [band_chunks, split] {
        let f = dms_core::encode(&seq, &cfg).unwrap();
        let info = info_of(&f);
        assert_eq!(info.split, vec![per_group]);
        let groups = info.chunks.iter().map(|c| info.band_group(c)).max().unwrap() + 1;
        assert!(groups > 1, "several band groups");
        let mut order: Vec<usize> = (0..info.chunks.len()).collect();
        order.sort_by_key(|&i| (info.band_group(&info.chunks[i]), info.chunks[i].level));
        let budget = info.base_len + (info.file_len - info.base_len) / 3;
        let mut used = info.base_len;
        let idx: Vec<usize> = order
            .into_iter()
            .take_while(|&i| {
                used += info.chunks[i].len as u64;
                used <= budget
            })
            .collect();
        if per_group > 1 {
            // Both streams of band group 0 are in the budget's part, level by level.
            let streams: std::collections::BTreeSet<u8> = idx.iter().map(|&i| info.chunks[i].group).collect();
            assert!(streams.contains(&0) && streams.contains(&1), "{streams:?}");
        }
        let s = TestServer::start(f.clone(), Behaviour { multipart: true, ..Default::default() });
        let tmp = TempDir::new("band");
        let (got, _) = fetch_to(&s, &s.url, &tmp, &["--order", "band", "--budget", &budget.to_string()]);
        assert_same(&got, &local_decode(&f, &idx));
        let (got, _) = fetch_to(&s, &s.url, &tmp, &["--order", "band"]);
        assert_same(&got, &local_decode(&f, &(0..info.chunks.len()).collect::<Vec<_>>()));
    }
}
