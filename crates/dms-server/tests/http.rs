//! In-process tests of the router (`tower::ServiceExt::oneshot`, no socket): endpoints, every
//! range form of RFC 9110, conditional requests, multipart bodies parsed back and compared with
//! the file byte for byte, traversal attempts, replacement while serving, and a progressive client.

mod common;

use axum::body::Body;
use axum::http::{header, Method, Request, StatusCode};
use axum::response::Response;
use common::*;
use dms_server::{app, AppState, Config};
use http_body_util::BodyExt;
use std::path::Path;
use tower::ServiceExt;

const S: &str = "/v1/sequences/cyl/stream";

fn state(dir: &Path) -> AppState {
    AppState::dir(dir, Config::default()).expect("state")
}

async fn send(st: &AppState, req: Request<Body>) -> Response {
    app(st.clone()).oneshot(req).await.expect("infallible")
}

async fn get(st: &AppState, uri: &str, headers: &[(&str, &str)]) -> (Response, Vec<u8>) {
    let mut b = Request::get(uri);
    for (k, v) in headers {
        b = b.header(*k, *v);
    }
    let res = send(st, b.body(Body::empty()).unwrap()).await;
    let (parts, body) = res.into_parts();
    let bytes = body.collect().await.expect("body").to_bytes().to_vec();
    (Response::from_parts(parts, Body::empty()), bytes)
}

fn h<'a>(r: &'a Response, name: &str) -> Option<&'a str> {
    r.headers().get(name).map(|v| v.to_str().expect("ascii header"))
}

async fn etag(st: &AppState) -> String {
    let (r, _) = get(st, S, &[]).await;
    h(&r, "etag").expect("etag").to_owned()
}

async fn manifest(st: &AppState, id: &str) -> serde_json::Value {
    let (r, body) = get(st, &format!("/v1/sequences/{id}"), &[]).await;
    assert_eq!(r.status(), StatusCode::OK);
    serde_json::from_slice(&body).expect("manifest JSON")
}

#[tokio::test]
async fn healthz_is_ok() {
    let d = root();
    let (r, body) = get(&state(d.path()), "/healthz", &[]).await;
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(body, b"ok\n");
}

#[tokio::test]
async fn list_shows_valid_sequences_only() {
    let d = root();
    write(d.path(), "cyl.json", br#"{"fps": 20}"#);
    let (r, body) = get(&state(d.path()), "/v1/sequences", &[]).await;
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(h(&r, "content-type"), Some("application/json"));
    let v: serde_json::Value = serde_json::from_slice(&body).unwrap();
    let seqs = v["sequences"].as_array().unwrap();
    let ids: Vec<&str> = seqs.iter().map(|s| s["id"].as_str().unwrap()).collect();
    assert_eq!(ids, ["big", "cyl"], "broken.dms and notes.txt are left out");
    let cyl = &seqs[1];
    assert_eq!(cyl["vertices"], 12 * 16);
    assert_eq!(cyl["frames"], 40);
    assert_eq!(cyl["bytes"], small().len());
    let (pre, _) = dms_core::container::parse_head(small(), &Default::default()).unwrap();
    assert_eq!(cyl["base_len"], pre.base_len, "the preamble and base layer: one range request");
    assert_eq!(cyl["fps"], 20.0);
    assert_eq!(cyl["duration_s"], 2.0);
    assert!(seqs[0]["duration_s"].is_null(), "no sidecar: duration unknown");
}

#[tokio::test]
async fn manifest_matches_the_base_layer() {
    let d = root();
    let st = state(d.path());
    let m = manifest(&st, "cyl").await;
    let mut dec = dms_core::ProgressiveDecoder::new(dms_core::Limits::default());
    dec.feed(0, small()).unwrap();
    let info = dec.info().unwrap();
    assert_eq!(m["vertices"], info.vertices);
    assert_eq!(m["frames"], info.frames);
    assert_eq!(m["triangles"], info.triangles);
    assert_eq!(m["clusters"], info.clusters);
    assert_eq!(m["planes"], info.levels);
    assert_eq!(m["size"], small().len());
    assert_eq!(m["base"]["offset"], 0);
    assert_eq!(m["base"]["length"], info.base_len);
    assert_eq!(m["base_layer"]["offset"], 32);
    assert_eq!(m["base_layer"]["length"], info.base_len - 32);
    assert_eq!(m["coder"], info.coder.name());
    let chunks = m["chunks"].as_array().unwrap();
    assert!(chunks.len() > 3, "fixture has several chunks");
    assert_eq!(chunks.len(), info.chunks.len());
    for (c, r) in chunks.iter().zip(&info.chunks) {
        assert_eq!(c["offset"], r.offset);
        assert_eq!(c["length"], r.len);
        assert_eq!(c["crc32"], r.crc);
        assert_eq!(c["cluster"], r.cluster);
        assert_eq!(c["stream"], r.group);
        let split = m["cluster_table"][r.cluster as usize]["split"].as_u64().unwrap();
        assert_eq!(c["band"], r.group as u64 / split);
        assert_eq!(c["plane"], r.level);
        let b = &small()[r.offset as usize..(r.offset + r.len as u64) as usize];
        assert_eq!(crc32fast::hash(b), r.crc);
    }
    assert_eq!(m["etag"].as_str(), Some(etag(&st).await.as_str()));
    let token = m["etag"].as_str().unwrap().trim_matches('"');
    assert_eq!(m["stream"], format!("{S}?v={token}"));
}

#[tokio::test]
async fn manifest_revalidates_and_compresses() {
    let d = root();
    let st = state(d.path());
    let (r, body) = get(&st, "/v1/sequences/big", &[]).await;
    let tag = h(&r, "etag").unwrap().to_owned();
    assert!(tag.starts_with("W/\""), "JSON gets a weak tag: {tag}");
    assert_eq!(h(&r, "cache-control"), Some("no-cache"));
    let (r, b) = get(&st, "/v1/sequences/big", &[("if-none-match", &tag)]).await;
    assert_eq!(r.status(), StatusCode::NOT_MODIFIED);
    assert!(b.is_empty());
    let (r, gz) = get(&st, "/v1/sequences/big", &[("accept-encoding", "gzip")]).await;
    assert_eq!(h(&r, "content-encoding"), Some("gzip"));
    assert!(gz.len() < body.len(), "gzip {} < {}", gz.len(), body.len());
}

#[tokio::test]
async fn unknown_ids_and_paths_are_404() {
    let d = root();
    let st = state(d.path());
    for uri in ["/v1/sequences/nope", "/v1/sequences/nope/stream", "/v1/sequences/broken.dms/stream", "/nothing", "/v1/sequences/cyl/chunks"] {
        let (r, body) = get(&st, uri, &[]).await;
        assert_eq!(r.status(), StatusCode::NOT_FOUND, "{uri}");
        assert_eq!(h(&r, "content-type"), Some("application/json"), "{uri}");
        assert!(serde_json::from_slice::<serde_json::Value>(&body).unwrap()["error"].is_string());
    }
}

#[tokio::test]
async fn corrupt_file_is_500() {
    let d = root();
    let (r, body) = get(&state(d.path()), "/v1/sequences/broken/stream", &[]).await;
    assert_eq!(r.status(), StatusCode::INTERNAL_SERVER_ERROR);
    assert!(String::from_utf8_lossy(&body).contains("not a valid .dms file"));
    // A file whose preamble promises more bytes than it has (truncated copy).
    write(d.path(), "cut.dms", &small()[..small().len() - 1]);
    let (r, _) = get(&state(d.path()), "/v1/sequences/cut", &[]).await;
    assert_eq!(r.status(), StatusCode::INTERNAL_SERVER_ERROR);
}

#[tokio::test]
async fn full_get_has_the_stream_headers() {
    let d = root();
    let st = state(d.path());
    let (r, body) = get(&st, S, &[("accept-encoding", "gzip, br")]).await;
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(body, small());
    assert_eq!(h(&r, "content-length"), Some(small().len().to_string().as_str()));
    assert_eq!(h(&r, "accept-ranges"), Some("bytes"));
    assert_eq!(h(&r, "content-type"), Some("application/octet-stream"));
    assert_eq!(h(&r, "content-encoding"), None, ".dms bodies are never compressed");
    assert_eq!(h(&r, "cache-control"), Some("public, max-age=60"));
    let tag = h(&r, "etag").unwrap();
    assert!(tag.starts_with("\"dms1-") && tag.ends_with('"'), "strong tag: {tag}");
    // The large file streams in blocks and still arrives whole.
    let (r, body) = get(&st, "/v1/sequences/big/stream", &[]).await;
    assert_eq!(r.status(), StatusCode::OK);
    assert!(large().len() > 3 * 65536, "fixture spans several blocks: {}", large().len());
    assert_eq!(body, large());
}

#[tokio::test]
async fn head_has_headers_and_no_body_and_ignores_range() {
    let d = root();
    let st = state(d.path());
    for range in [None, Some("bytes=0-9")] {
        let mut b = Request::head(S);
        if let Some(r) = range {
            b = b.header("range", r);
        }
        let res = send(&st, b.body(Body::empty()).unwrap()).await;
        assert_eq!(res.status(), StatusCode::OK, "HEAD ignores Range (RFC 9110 14.2)");
        assert_eq!(h(&res, "content-length"), Some(small().len().to_string().as_str()));
        assert_eq!(h(&res, "accept-ranges"), Some("bytes"));
        assert!(h(&res, "etag").is_some());
        assert!(res.into_body().collect().await.unwrap().to_bytes().is_empty());
    }
}

/// Single ranges: (Range header, expected half-open range).
#[tokio::test]
async fn range_single_forms() {
    let d = root();
    let st = state(d.path());
    let len = small().len() as u64;
    let cases: Vec<(String, std::ops::Range<u64>)> = vec![
        ("bytes=0-31".into(), 0..32),
        ("bytes=32-99".into(), 32..100),
        (format!("bytes={}-", len - 10), len - 10..len),
        ("bytes=100-".into(), 100..len),
        ("bytes=-10".into(), len - 10..len),
        (format!("bytes=-{}", len * 2), 0..len),
        (format!("bytes=10-{}", len * 5), 10..len),
        ("bytes=0-0".into(), 0..1),
        (format!("bytes={}-{}", len - 1, len - 1), len - 1..len),
        ("Bytes=5-9".into(), 5..10),
        ("bytes=0-9,2-5".into(), 0..10),
    ];
    for (range, want) in cases {
        let (r, body) = get(&st, S, &[("range", &range)]).await;
        assert_eq!(r.status(), StatusCode::PARTIAL_CONTENT, "{range}");
        assert_eq!(h(&r, "content-range"), Some(format!("bytes {}-{}/{len}", want.start, want.end - 1).as_str()), "{range}");
        assert_eq!(h(&r, "content-length"), Some((want.end - want.start).to_string().as_str()), "{range}");
        assert_eq!(h(&r, "content-type"), Some("application/octet-stream"));
        assert_eq!(body, &small()[want.start as usize..want.end as usize], "{range}");
    }
}

#[tokio::test]
async fn range_spanning_blocks_streams_exactly() {
    let d = root();
    let st = state(d.path());
    let len = large().len() as u64;
    for (a, b) in [(1, 200_000), (65_535, 131_073), (0, len - 1)] {
        let (r, body) = get(&st, "/v1/sequences/big/stream", &[("range", &format!("bytes={a}-{b}"))]).await;
        assert_eq!(r.status(), StatusCode::PARTIAL_CONTENT);
        assert_eq!(body, &large()[a as usize..=b as usize]);
    }
}

#[tokio::test]
#[allow(clippy::single_range_in_vec_init)]
async fn range_multipart_parsed_back_byte_for_byte() {
    let d = root();
    let st = state(d.path());
    let len = small().len() as u64;
    let cases: Vec<(String, Vec<std::ops::Range<u64>>)> = vec![
        ("bytes=0-0,-1".into(), vec![0..1, len - 1..len]),
        ("bytes=0-31,32-63,64-".into(), vec![0..32, 32..64, 64..len]),
        ("bytes=500-600,10-20".into(), vec![500..601, 10..21]),
        ("bytes=0-9, 20-29 ,, 40-49".into(), vec![0..10, 20..30, 40..50]),
        ("bytes=0-9,100-99999999,999999999-".into(), vec![0..10, 100..len]),
        ("bytes=50-60,0-9,5-55".into(), vec![0..61]),
        ("bytes=40-49,0-9,5-15".into(), vec![0..16, 40..50]),
    ];
    for (range, want) in cases {
        let (r, body) = get(&st, S, &[("range", &range)]).await;
        assert_eq!(r.status(), StatusCode::PARTIAL_CONTENT, "{range}");
        assert_eq!(h(&r, "content-length"), Some(body.len().to_string().as_str()), "exact Content-Length");
        if want.len() == 1 {
            assert!(h(&r, "content-type").unwrap().starts_with("application/octet-stream"), "coalesced to one part");
            assert_eq!(body, &small()[want[0].start as usize..want[0].end as usize]);
            continue;
        }
        assert!(h(&r, "content-range").is_none(), "multipart has no top-level Content-Range");
        let parts = parse_multipart(&body, &boundary(h(&r, "content-type").unwrap()));
        let got: Vec<_> = parts.iter().map(|p| p.range.clone()).collect();
        assert_eq!(got, want, "{range}");
        for p in &parts {
            assert_eq!(p.total, len);
            assert_eq!(p.content_type, "application/octet-stream");
            assert_eq!(p.data, &small()[p.range.start as usize..p.range.end as usize]);
        }
    }
}

#[tokio::test]
async fn range_multipart_of_every_chunk_of_a_large_file() {
    let d = root();
    let st = state(d.path());
    let m = manifest(&st, "big").await;
    let spec: Vec<String> = m["chunks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| format!("{}-{}", c["offset"], c["offset"].as_u64().unwrap() + c["length"].as_u64().unwrap() - 1))
        .collect();
    let (r, body) = get(&st, "/v1/sequences/big/stream", &[("range", &format!("bytes=0-31,{}", spec.join(",")))]).await;
    assert_eq!(r.status(), StatusCode::PARTIAL_CONTENT);
    let parts = parse_multipart(&body, &boundary(h(&r, "content-type").unwrap()));
    assert_eq!(parts.len(), spec.len() + 1);
    for p in &parts {
        assert_eq!(p.data, &large()[p.range.start as usize..p.range.end as usize]);
    }
}

#[tokio::test]
async fn range_unsatisfiable_is_416_with_length() {
    let d = root();
    let st = state(d.path());
    let len = small().len();
    for range in [format!("bytes={len}-"), format!("bytes={len}-{}", len + 10), "bytes=-0".into(), format!("bytes={}-,-0", len * 3)] {
        let (r, body) = get(&st, S, &[("range", &range)]).await;
        assert_eq!(r.status(), StatusCode::RANGE_NOT_SATISFIABLE, "{range}");
        assert_eq!(h(&r, "content-range"), Some(format!("bytes */{len}").as_str()));
        assert!(body.is_empty());
    }
}

#[tokio::test]
async fn range_garbage_header_is_ignored() {
    let d = root();
    let st = state(d.path());
    for range in ["bytes=abc", "bytes=5-2", "bytes=", "pages=1-2", "bytes 0-1", "bytes=0-1,zz", "bytes=--5", "bytes=1-2-3"] {
        let (r, body) = get(&st, S, &[("range", range)]).await;
        assert_eq!(r.status(), StatusCode::OK, "{range}: malformed Range is ignored (RFC 9110 14.2)");
        assert_eq!(body, small(), "{range}");
        assert!(h(&r, "content-range").is_none());
    }
    // Two Range fields: not a valid singleton, ignored.
    let req = Request::get(S).header("range", "bytes=0-1").header("range", "bytes=2-3").body(Body::empty()).unwrap();
    assert_eq!(send(&st, req).await.status(), StatusCode::OK);
}

#[tokio::test]
async fn if_range_cases() {
    let d = root();
    let st = state(d.path());
    let tag = etag(&st).await;
    let weak = format!("W/{tag}");
    let cases: [(&str, StatusCode); 5] = [
        (&tag, StatusCode::PARTIAL_CONTENT),
        ("\"dms1-0000\"", StatusCode::OK),
        (&weak, StatusCode::OK),
        ("Sat, 12 Dec 2026 06:48:21 GMT", StatusCode::OK),
        ("garbage", StatusCode::OK),
    ];
    for (if_range, want) in cases {
        let (r, body) = get(&st, S, &[("range", "bytes=0-9"), ("if-range", if_range)]).await;
        assert_eq!(r.status(), want, "If-Range: {if_range}");
        if want == StatusCode::OK {
            assert_eq!(body, small(), "If-Range mismatch gives the whole body");
        } else {
            assert_eq!(body, &small()[..10]);
        }
    }
    // If-Range without Range: ignored.
    let (r, _) = get(&st, S, &[("if-range", "\"x\"")]).await;
    assert_eq!(r.status(), StatusCode::OK);
}

#[tokio::test]
async fn if_none_match_gives_304() {
    let d = root();
    let st = state(d.path());
    let tag = etag(&st).await;
    for inm in [tag.clone(), format!("W/{tag}"), format!("\"a\", {tag}"), "*".into()] {
        let (r, body) = get(&st, S, &[("if-none-match", &inm), ("range", "bytes=0-9")]).await;
        assert_eq!(r.status(), StatusCode::NOT_MODIFIED, "{inm}");
        assert!(body.is_empty());
        assert_eq!(h(&r, "etag"), Some(tag.as_str()));
        assert!(h(&r, "cache-control").is_some());
    }
    let (r, body) = get(&st, S, &[("if-none-match", "\"stale\"")]).await;
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(body, small());
    let req = Request::head(S).header("if-none-match", &tag).body(Body::empty()).unwrap();
    assert_eq!(send(&st, req).await.status(), StatusCode::NOT_MODIFIED);
}

#[tokio::test]
async fn if_match_mismatch_is_412() {
    let d = root();
    let st = state(d.path());
    let tag = etag(&st).await;
    let (r, _) = get(&st, S, &[("if-match", "\"other\""), ("range", "bytes=0-9")]).await;
    assert_eq!(r.status(), StatusCode::PRECONDITION_FAILED);
    let (r, b) = get(&st, S, &[("if-match", &tag), ("range", "bytes=0-9")]).await;
    assert_eq!(r.status(), StatusCode::PARTIAL_CONTENT);
    assert_eq!(b, &small()[..10]);
}

#[tokio::test]
async fn versioned_url_is_immutable_and_a_stale_one_is_412() {
    let d = root();
    let st = state(d.path());
    let m = manifest(&st, "cyl").await;
    let url = m["stream"].as_str().unwrap();
    let (r, body) = get(&st, url, &[("range", "bytes=0-31")]).await;
    assert_eq!(r.status(), StatusCode::PARTIAL_CONTENT);
    assert_eq!(h(&r, "cache-control"), Some("public, max-age=31536000, immutable"));
    assert_eq!(body, &small()[..32]);
    let (r, _) = get(&st, &format!("{S}?v=dms1-00-0-0"), &[]).await;
    assert_eq!(r.status(), StatusCode::PRECONDITION_FAILED);
    assert_eq!(h(&r, "cache-control"), Some("no-store"));
}

#[tokio::test]
async fn etag_is_derived_from_content() {
    let d = root();
    write(d.path(), "copy.dms", small());
    let st = state(d.path());
    let a = etag(&st).await;
    let (r, _) = get(&st, "/v1/sequences/copy/stream", &[]).await;
    assert_eq!(h(&r, "etag"), Some(a.as_str()), "same bytes, same tag, whatever the file");
    let (r, _) = get(&st, "/v1/sequences/big/stream", &[]).await;
    assert_ne!(h(&r, "etag"), Some(a.as_str()));
    // Rewriting the same bytes (new mtime, new inode) keeps the tag.
    replace(d.path(), "cyl.dms", small());
    assert_eq!(etag(&st).await, a);
}

#[tokio::test]
async fn traversal_attempts_are_rejected() {
    let d = tempfile::tempdir().unwrap();
    let root_dir = d.path().join("root");
    std::fs::create_dir(&root_dir).unwrap();
    write(&root_dir, "cyl.dms", small());
    // A secret next to the root, reachable only by escaping it.
    write(d.path(), "secret.dms", other());
    write(d.path(), "secret2.dms", other());
    std::os::unix::fs::symlink(d.path().join("secret.dms"), root_dir.join("escape.dms")).unwrap();
    std::os::unix::fs::symlink("../secret2.dms", root_dir.join("rel.dms")).unwrap();
    std::os::unix::fs::symlink(root_dir.join("cyl.dms"), root_dir.join("alias.dms")).unwrap();
    std::fs::create_dir(root_dir.join("dir.dms")).unwrap();
    let st = state(&root_dir);
    let attempts = [
        "/v1/sequences/..%2Fsecret/stream",
        "/v1/sequences/..%2fsecret/stream",
        "/v1/sequences/%2e%2e%2fsecret/stream",
        "/v1/sequences/..%5Csecret/stream",
        "/v1/sequences/../secret/stream",
        "/v1/sequences/..%2F..%2Fetc%2Fpasswd",
        "/v1/sequences/%2Fetc%2Fpasswd/stream",
        "/v1/sequences/..",
        "/v1/sequences/.%2E/stream",
        "/v1/sequences/cyl%00/stream",
        "/v1/sequences/.hidden/stream",
        "/v1/sequences/escape/stream",
        "/v1/sequences/escape",
        "/v1/sequences/rel/stream",
        "/v1/sequences/dir/stream",
        "/v1/sequences/root%2Fcyl/stream",
    ];
    for uri in attempts {
        let (r, body) = get(&st, uri, &[]).await;
        assert!(
            r.status() == StatusCode::BAD_REQUEST || r.status() == StatusCode::NOT_FOUND,
            "{uri}: {} {}",
            r.status(),
            String::from_utf8_lossy(&body)
        );
        assert_ne!(body, other(), "{uri} leaked the file outside the root");
    }
    // A symlink that stays inside the root is served.
    let (r, body) = get(&st, "/v1/sequences/alias/stream", &[]).await;
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(body, small());
    let (_, body) = get(&st, "/v1/sequences", &[]).await;
    let v: serde_json::Value = serde_json::from_slice(&body).unwrap();
    let ids: Vec<&str> = v["sequences"].as_array().unwrap().iter().map(|s| s["id"].as_str().unwrap()).collect();
    assert_eq!(ids, ["alias", "cyl"], "escaping links and directories are not listed");
}

#[tokio::test]
async fn replaced_file_never_mixes_versions() {
    let d = root();
    let st = state(d.path());
    let old_tag = {
        let (r, _) = get(&st, "/v1/sequences/big/stream", &[("range", "bytes=0-0")]).await;
        h(&r, "etag").unwrap().to_owned()
    };
    // Start a whole-file response, read its first block, replace the file, read the rest.
    let res = send(&st, Request::get("/v1/sequences/big/stream").body(Body::empty()).unwrap()).await;
    assert_eq!(h(&res, "etag"), Some(old_tag.as_str()));
    let mut body = res.into_body();
    let first = body.frame().await.unwrap().unwrap().into_data().unwrap();
    assert!(first.len() < large().len());
    let mut replacement = other().to_vec();
    replacement.resize(large().len(), 0); // same length, other content: only content can tell
    replace(d.path(), "big.dms", &replacement);
    let mut all = first.to_vec();
    while let Some(f) = body.frame().await {
        all.extend_from_slice(&f.unwrap().into_data().unwrap());
    }
    assert_eq!(all, large(), "one response, one version");
    // The same for a multipart response in flight.
    replace(d.path(), "big.dms", large());
    let req = Request::get("/v1/sequences/big/stream").header("range", "bytes=0-9,100000-300000").body(Body::empty()).unwrap();
    let res = send(&st, req).await;
    let ct = h(&res, "content-type").unwrap().to_owned();
    let mut body = res.into_body();
    let mut all = body.frame().await.unwrap().unwrap().into_data().unwrap().to_vec();
    replace(d.path(), "big.dms", other());
    while let Some(f) = body.frame().await {
        all.extend_from_slice(&f.unwrap().into_data().unwrap());
    }
    for p in parse_multipart(&all, &boundary(&ct)) {
        assert_eq!(p.data, &large()[p.range.start as usize..p.range.end as usize]);
    }
    // New requests see the new file, with its own tag.
    let (r, body) = get(&st, "/v1/sequences/big/stream", &[]).await;
    assert_eq!(body, other());
    assert_ne!(h(&r, "etag"), Some(old_tag.as_str()));
}

#[tokio::test]
async fn cors_preflight_and_exposed_headers() {
    let d = root();
    let st = state(d.path());
    let req = Request::builder()
        .method(Method::OPTIONS)
        .uri(S)
        .header("origin", "https://player.example")
        .header("access-control-request-method", "GET")
        .header("access-control-request-headers", "range, if-range")
        .body(Body::empty())
        .unwrap();
    let r = send(&st, req).await;
    assert!(r.status().is_success());
    assert_eq!(h(&r, "access-control-allow-origin"), Some("*"));
    let allow = h(&r, "access-control-allow-headers").unwrap().to_ascii_lowercase();
    assert!(allow.contains("range") && allow.contains("if-range"), "{allow}");
    let (r, _) = get(&st, S, &[("origin", "https://player.example"), ("range", "bytes=0-9")]).await;
    assert_eq!(h(&r, "access-control-allow-origin"), Some("*"));
    let expose = h(&r, "access-control-expose-headers").unwrap().to_ascii_lowercase();
    for name in ["content-range", "content-length", "etag", "accept-ranges"] {
        assert!(expose.contains(name), "{name} not exposed: {expose}");
    }
}

#[tokio::test]
async fn request_body_over_the_limit_is_413() {
    let d = root();
    let req = Request::get(S).header(header::CONTENT_LENGTH, "100000").body(Body::from(vec![0u8; 100_000])).unwrap();
    assert_eq!(send(&state(d.path()), req).await.status(), StatusCode::PAYLOAD_TOO_LARGE);
}

#[tokio::test]
async fn metrics_count_requests_bytes_and_ranges() {
    let d = root();
    let st = state(d.path());
    get(&st, S, &[("range", "bytes=0-99")]).await;
    get(&st, S, &[("range", "bytes=0-9,20-29")]).await;
    get(&st, S, &[("range", "bytes=999999-")]).await;
    get(&st, S, &[("range", "nonsense")]).await;
    get(&st, S, &[]).await;
    let (r, body) = get(&st, "/metrics", &[]).await;
    assert!(h(&r, "content-type").unwrap().starts_with("text/plain; version=0.0.4"));
    let text = String::from_utf8(body).unwrap();
    for line in [
        "dms_http_requests_total{route=\"stream\",status=\"206\"} 2",
        "dms_http_requests_total{route=\"stream\",status=\"416\"} 1",
        "dms_http_requests_total{route=\"stream\",status=\"200\"} 2",
        "dms_http_range_requests_total{outcome=\"single\"} 1",
        "dms_http_range_requests_total{outcome=\"multipart\"} 1",
        "dms_http_range_requests_total{outcome=\"unsatisfiable\"} 1",
        "dms_http_range_requests_total{outcome=\"ignored\"} 1",
        "dms_http_request_duration_seconds_count{route=\"stream\"} 5",
    ] {
        assert!(text.contains(line), "missing {line:?} in\n{text}");
    }
    let sent = st.metrics().bytes(dms_server::metrics::Route::Stream);
    assert!(sent >= 100 + 20 + 2 * small().len() as u64, "{sent}");
}

#[tokio::test]
async fn progressive_client_reconstructs_the_local_decode() {
    let d = root();
    let st = state(d.path());
    for (id, bytes, per_request) in [("cyl", small(), 1), ("big", large(), 5)] {
        let m = manifest(&st, id).await;
        let fetch = |url: String, range: String| {
            let st = st.clone();
            async move {
                let (r, body) = get(&st, &url, &[("range", &range)]).await;
                let ct = h(&r, "content-type").unwrap_or("").to_owned();
                let cr = h(&r, "content-range").map(str::to_owned);
                (r.status().as_u16(), ct, cr, body)
            }
        };
        let (frames, requests) = progressive(m, fetch, per_request).await;
        let local = dms_core::decode(bytes, &dms_core::Limits::default()).unwrap();
        assert_eq!(frames, local.positions(), "{id}: same reconstruction as a local decode");
        assert!(requests >= 2);
    }
}

#[tokio::test]
async fn kept_handles_are_revalidated_and_swept() {
    let d = root();
    let store = std::sync::Arc::new(dms_server::DirStore::new(d.path()).unwrap());
    let st = AppState::new(std::sync::Arc::new(std::sync::Arc::clone(&store)), Config::default());
    let (r, body) = get(&st, S, &[]).await;
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(body, small());
    assert_eq!(store.kept_handles(), 1, "the handle is kept for the next request");
    let (_, body) = get(&st, S, &[("range", "bytes=0-9")]).await;
    assert_eq!(body, &small()[..10]);
    // Deleted: the kept handle must not answer for a path that names nothing.
    std::fs::remove_file(d.path().join("cyl.dms")).unwrap();
    let (r, _) = get(&st, S, &[]).await;
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
    // ... and the sweeper releases it (the old inode's space) within a few seconds.
    let t0 = std::time::Instant::now();
    while store.kept_handles() > 0 {
        assert!(t0.elapsed() < std::time::Duration::from_secs(8), "stale handle not swept");
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    // Recreated with other content (possibly the same inode number): the new bytes.
    write(d.path(), "cyl.dms", other());
    let (r, body) = get(&st, S, &[]).await;
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(body, other());
}

/// Issue 21: an error on a versioned (immutable) URL must not be cached: 416 and 412 say
/// `no-store`, like every answer that is not 2xx or 304.
#[tokio::test]
async fn errors_on_versioned_urls_are_not_cached() {
    let d = root();
    let st = state(d.path());
    let m = manifest(&st, "cyl").await;
    let url = m["stream"].as_str().unwrap().to_owned();
    let cases: [(&[(&str, &str)], StatusCode); 3] = [
        (&[("range", "bytes=999999-")], StatusCode::RANGE_NOT_SATISFIABLE),
        (&[("if-match", "\"other\"")], StatusCode::PRECONDITION_FAILED),
        (&[("if-match", "\"other\""), ("range", "bytes=0-9")], StatusCode::PRECONDITION_FAILED),
    ];
    for (headers, status) in cases {
        for uri in [url.as_str(), S] {
            let (r, _) = get(&st, uri, headers).await;
            assert_eq!(r.status(), status, "{uri} {headers:?}");
            assert_eq!(h(&r, "cache-control"), Some("no-store"), "{uri} {headers:?}");
        }
    }
    // 405 from the router, too, and with the documented JSON body.
    let res = send(&st, Request::post(S).body(Body::empty()).unwrap()).await;
    assert_eq!(res.status(), StatusCode::METHOD_NOT_ALLOWED);
    assert_eq!(h(&res, "cache-control"), Some("no-store"));
    assert_eq!(h(&res, "content-type"), Some("application/json"));
    assert!(h(&res, "allow").is_some_and(|a| a.contains("GET")));
    let body = res.into_body().collect().await.unwrap().to_bytes();
    assert!(serde_json::from_slice::<serde_json::Value>(&body).unwrap()["error"].is_string());
}

/// Issue 21: a path segment that is not UTF-8 is an invalid id, answered with the JSON error.
#[tokio::test]
async fn id_with_invalid_utf8_is_a_json_400() {
    let d = root();
    let st = state(d.path());
    for uri in ["/v1/sequences/%FF/stream", "/v1/sequences/%C3%28", "/v1/sequences/a%80b/stream"] {
        let (r, body) = get(&st, uri, &[]).await;
        assert_eq!(r.status(), StatusCode::BAD_REQUEST, "{uri}");
        assert_eq!(h(&r, "content-type"), Some("application/json"), "{uri}");
        assert_eq!(h(&r, "cache-control"), Some("no-store"), "{uri}");
        let v: serde_json::Value = serde_json::from_slice(&body).unwrap_or_else(|_| panic!("{uri}: {}", String::from_utf8_lossy(&body)));
        assert!(v["error"].as_str().unwrap().contains("invalid sequence id"), "{uri}: {v}");
    }
}

/// Issue 21: a sidecar frame rate must be a plausible number; anything else is ignored.
#[tokio::test]
async fn absurd_sidecar_frame_rates_are_ignored() {
    let d = root();
    let st = state(d.path());
    for (json, fps) in [
        (r#"{"fps": 1e308}"#, None),
        (r#"{"fps": 1e400}"#, None),
        (r#"{"fps": 0}"#, None),
        (r#"{"fps": -30}"#, None),
        (r#"{"fps": 5e-324}"#, None),
        (r#"{"fps": 1001}"#, None),
        (r#"{"fps": "30"}"#, None),
        (r#"{"fps": 29.97}"#, Some(29.97)),
        (r#"{"fps": 1000}"#, Some(1000.0)),
    ] {
        write(d.path(), "cyl.json", json.as_bytes());
        let m = manifest(&st, "cyl").await;
        assert_eq!(m["fps"].as_f64(), fps, "{json}");
        assert_eq!(m["duration_s"].is_null(), fps.is_none(), "{json}");
    }
}
