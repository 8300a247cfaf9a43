//! The browser viewer at `/`: the page, its four scripts (the page's, the stream's Web Worker, the
//! network's module and Web Worker, and the decoder's) and the wasm decoder.
//!
//! Built in (the default): the six files of `web/viewer` are compiled into the binary with
//! `include_bytes!`, so `cargo install` gives a server whose `/` plays any sequence it serves.
//! `web/viewer/dms.wasm` is a committed build of `crates/dms-wasm`; `scripts/build-wasm.sh
//! --check` (run by `.ci/run`) rebuilds it from the source and fails if the bytes differ (the
//! build is reproducible; README, "Viewer"). Each file is served under a content-hashed name
//! (`dms.0123456789abcdef.wasm`) with `Cache-Control: public, max-age=31536000, immutable`; the
//! page (`/`, `/index.html`) names the hashed scripts and is revalidated (`no-cache`, ETag), so a
//! new server version is picked up on the next load and an unchanged one costs one 304. The
//! references are rewritten at startup (each must occur exactly once in its file, or the server
//! refuses to build the table: a test catches an edit that breaks it). The unhashed names
//! (`/dms.wasm`, `/dms.js`, `/net.js`, `/stream.js`, `/viewer.js`) are served too, revalidated, for pages of one's own.
//! Every file is also held compressed, brotli (quality 11) and gzip (level 9), and sent so to
//! clients that accept either, brotli first: the wasm is 325 KB, 131 KB gzipped and 110 KB with
//! brotli. The wasm's compressed forms are made at build time (`build.rs`: brotli at quality 11
//! takes over a second), the rest at startup, once per distinct body (about 0.1 s). (binaryen's `wasm-opt -Oz` makes the wasm 12 % smaller but its
//! compressed forms 2 % larger, so it is not used; `docs/experiments.md`, 2026-12-24.)
//!
//! `dms-server --web DIR` (development) serves the same six names from DIR instead, read on each
//! request with `no-cache`, so an edited script or a rebuilt `dms.wasm` shows on reload.

use axum::extract::State;
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use bytes::Bytes;
use std::io::Write;
use std::path::PathBuf;
use std::sync::{Arc, OnceLock};

/// The files of the viewer and their media types.
const FILES: [(&str, &str); 6] = [
    ("index.html", "text/html; charset=utf-8"),
    ("viewer.js", "text/javascript; charset=utf-8"),
    ("stream.js", "text/javascript; charset=utf-8"),
    ("net.js", "text/javascript; charset=utf-8"),
    ("dms.js", "text/javascript; charset=utf-8"),
    ("dms.wasm", "application/wasm"),
];

/// The viewer as compiled in: (index.html, viewer.js, stream.js, net.js, dms.js, dms.wasm).
pub const EMBEDDED: Sources = Sources {
    page: include_bytes!("../../../web/viewer/index.html"),
    viewer_js: include_bytes!("../../../web/viewer/viewer.js"),
    stream_js: include_bytes!("../../../web/viewer/stream.js"),
    net_js: include_bytes!("../../../web/viewer/net.js"),
    dms_js: include_bytes!("../../../web/viewer/dms.js"),
    wasm: include_bytes!("../../../web/viewer/dms.wasm"),
    wasm_br: Some(include_bytes!(concat!(env!("OUT_DIR"), "/dms.wasm.br"))),
    wasm_gz: Some(include_bytes!(concat!(env!("OUT_DIR"), "/dms.wasm.gz"))),
};

const IMMUTABLE: &str = "public, max-age=31536000, immutable";
const REVALIDATE: &str = "no-cache";

/// The viewer's six source files.
#[derive(Clone, Copy)]
pub struct Sources {
    pub page: &'static [u8],
    pub viewer_js: &'static [u8],
    pub stream_js: &'static [u8],
    pub net_js: &'static [u8],
    pub dms_js: &'static [u8],
    pub wasm: &'static [u8],
    /// `wasm` brotli-compressed and gzipped, if done beforehand (else at [`Assets::build`]).
    pub wasm_br: Option<&'static [u8]>,
    pub wasm_gz: Option<&'static [u8]>,
}

/// One servable file: its bytes, its brotli and gzip forms (when smaller), media type, caching
/// and ETag.
#[derive(Debug)]
pub struct Asset {
    pub path: String,
    pub media: &'static str,
    pub body: Bytes,
    pub br: Option<Bytes>,
    pub gzip: Option<Bytes>,
    pub cache: &'static str,
    pub etag: HeaderValue,
}

/// The table of built-in files, by URL path.
#[derive(Debug)]
pub struct Assets {
    pub files: Vec<Asset>,
}

/// FNV-1a, 64 bits: names versions for caches (not a security hash).
fn fnv64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3))
}

/// `text` with its one occurrence of `from` replaced by `to`; an error if it occurs 0 or 2+ times.
fn replace_once(text: &[u8], file: &str, from: &str, to: &str) -> Result<Vec<u8>, String> {
    let s = std::str::from_utf8(text).map_err(|e| format!("{file}: not UTF-8: {e}"))?;
    match s.matches(from).count() {
        1 => Ok(s.replacen(from, to, 1).into_bytes()),
        n => Err(format!("{file}: expected one reference {from}, found {n}")),
    }
}

fn gzip(bytes: &[u8]) -> Option<Bytes> {
    let mut z = flate2::write::GzEncoder::new(Vec::with_capacity(bytes.len() / 2), flate2::Compression::best());
    z.write_all(bytes).ok()?;
    let out = z.finish().ok()?;
    (out.len() < bytes.len()).then(|| Bytes::from(out))
}

/// Brotli at its best setting (quality 11, window 2^22): about 100 ms for the viewer's scripts.
fn brotli(bytes: &[u8]) -> Option<Bytes> {
    let mut out = Vec::with_capacity(bytes.len() / 2);
    {
        let mut w = brotli::CompressorWriter::new(&mut out, 1 << 16, 11, 22);
        w.write_all(bytes).ok()?;
    }
    (out.len() < bytes.len()).then(|| Bytes::from(out))
}

/// A file's body and its compressed forms (when smaller), made once per distinct body: the
/// page and the wasm are served under two names each.
#[derive(Clone)]
struct Forms {
    body: Bytes,
    br: Option<Bytes>,
    gzip: Option<Bytes>,
}

impl Forms {
    fn of(body: Vec<u8>, made: &mut Vec<Forms>) -> Forms {
        if let Some(f) = made.iter().find(|f| f.body == body) {
            return f.clone();
        }
        let f = Forms { br: brotli(&body), gzip: gzip(&body), body: Bytes::from(body) };
        made.push(f.clone());
        f
    }
}

impl Asset {
    fn new(path: String, media: &'static str, forms: Forms, cache: &'static str) -> Asset {
        let etag = HeaderValue::from_str(&format!("W/\"{:016x}\"", fnv64(&forms.body))).expect("hex is a header value");
        Asset { path, media, body: forms.body, br: forms.br, gzip: forms.gzip, cache, etag }
    }
}

impl Assets {
    /// The table for `src`: hashed names for the four the page loads (each file rewritten to
    /// name the next one's hashed name), the page at `/` and `/index.html`, the originals.
    pub fn build(src: Sources) -> Result<Assets, String> {
        let hashed = |stem: &str, ext: &str, bytes: &[u8]| format!("{stem}.{:016x}.{ext}", fnv64(bytes));
        let wasm_name = hashed("dms", "wasm", src.wasm);
        let dms_js = replace_once(src.dms_js, "dms.js", "'dms.wasm'", &format!("'{wasm_name}'"))?;
        let dms_name = hashed("dms", "js", &dms_js);
        let net_name = hashed("net", "js", src.net_js);
        let stream_js = replace_once(src.stream_js, "stream.js", "'./dms.js'", &format!("'./{dms_name}'"))?;
        let stream_js = replace_once(&stream_js, "stream.js", "'./net.js'", &format!("'./{net_name}'"))?;
        let stream_name = hashed("stream", "js", &stream_js);
        let viewer_js = replace_once(src.viewer_js, "viewer.js", "'./stream.js'", &format!("'./{stream_name}'"))?;
        let viewer_js = replace_once(&viewer_js, "viewer.js", "'./net.js'", &format!("'./{net_name}'"))?;
        let viewer_name = hashed("viewer", "js", &viewer_js);
        let page = replace_once(src.page, "index.html", "src=\"viewer.js\"", &format!("src=\"{viewer_name}\""))?;
        let [(_, html), (_, js), _, _, _, (_, wasm)] = FILES;
        // The wasm's compressed forms come from the build script where given (smaller only).
        let smaller = |z: &'static [u8]| (z.len() < src.wasm.len()).then(|| Bytes::from_static(z));
        let wasm_forms = match (src.wasm_br, src.wasm_gz) {
            (Some(br), Some(gz)) => Forms { body: Bytes::from_static(src.wasm), br: smaller(br), gzip: smaller(gz) },
            _ => Forms::of(src.wasm.to_vec(), &mut Vec::new()),
        };
        let mut made = Vec::new();
        let files = vec![
            Asset::new("/".into(), html, Forms::of(page.clone(), &mut made), REVALIDATE),
            Asset::new("/index.html".into(), html, Forms::of(page, &mut made), REVALIDATE),
            Asset::new(format!("/{viewer_name}"), js, Forms::of(viewer_js, &mut made), IMMUTABLE),
            Asset::new(format!("/{stream_name}"), js, Forms::of(stream_js, &mut made), IMMUTABLE),
            Asset::new(format!("/{net_name}"), js, Forms::of(src.net_js.to_vec(), &mut made), IMMUTABLE),
            Asset::new(format!("/{dms_name}"), js, Forms::of(dms_js, &mut made), IMMUTABLE),
            Asset::new(format!("/{wasm_name}"), wasm, wasm_forms.clone(), IMMUTABLE),
            Asset::new("/viewer.js".into(), js, Forms::of(src.viewer_js.to_vec(), &mut made), REVALIDATE),
            Asset::new("/stream.js".into(), js, Forms::of(src.stream_js.to_vec(), &mut made), REVALIDATE),
            Asset::new("/net.js".into(), js, Forms::of(src.net_js.to_vec(), &mut made), REVALIDATE),
            Asset::new("/dms.js".into(), js, Forms::of(src.dms_js.to_vec(), &mut made), REVALIDATE),
            Asset::new("/dms.wasm".into(), wasm, wasm_forms, REVALIDATE),
        ];
        Ok(Assets { files })
    }

    /// The compiled-in viewer's table, built on first use.
    pub fn embedded() -> &'static Assets {
        static TABLE: OnceLock<Assets> = OnceLock::new();
        TABLE.get_or_init(|| Assets::build(EMBEDDED).expect("the built-in viewer's references (a test checks them)"))
    }

    pub fn get(&self, path: &str) -> Option<&Asset> {
        self.files.iter().find(|a| a.path == path)
    }
}

/// Does `Accept-Encoding` allow `coding` (listed or `*`, and not with q=0)?
fn accepts(headers: &HeaderMap, coding: &str) -> bool {
    headers.get_all(header::ACCEPT_ENCODING).iter().filter_map(|v| v.to_str().ok()).flat_map(|v| v.split(',')).any(|item| {
        let mut parts = item.split(';').map(str::trim);
        let name = parts.next().unwrap_or("");
        let q0 = parts.any(|p| p.strip_prefix("q=").is_some_and(|q| q.trim().parse::<f32>().is_ok_and(|q| q == 0.0)));
        (name.eq_ignore_ascii_case(coding) || name == "*") && !q0
    })
}

fn serve_asset(a: &Asset, req: &HeaderMap) -> Response {
    let tag = a.etag.as_bytes();
    let weak = |t: &[u8]| t.strip_prefix(b"W/").unwrap_or(t).to_vec();
    let matched = req.get_all(header::IF_NONE_MATCH).iter().flat_map(|v| v.as_bytes().split(|&c| c == b',')).any(|t| {
        let t = t.trim_ascii();
        t == b"*" || weak(t) == weak(tag)
    });
    let mut h = HeaderMap::new();
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static(a.cache));
    h.insert(header::ETAG, a.etag.clone());
    if a.gzip.is_some() || a.br.is_some() {
        h.insert(header::VARY, HeaderValue::from_static("accept-encoding"));
    }
    if matched {
        return (StatusCode::NOT_MODIFIED, h).into_response();
    }
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(a.media));
    // Brotli where accepted (the smaller), else gzip, else the bytes as they are.
    let body = match (&a.br, &a.gzip) {
        (Some(b), _) if accepts(req, "br") => {
            h.insert(header::CONTENT_ENCODING, HeaderValue::from_static("br"));
            b.clone()
        }
        (_, Some(z)) if accepts(req, "gzip") => {
            h.insert(header::CONTENT_ENCODING, HeaderValue::from_static("gzip"));
            z.clone()
        }
        _ => a.body.clone(),
    };
    (StatusCode::OK, h, body).into_response()
}

/// Routes every path of `assets`. Merge it into [`crate::app`]'s router.
pub fn embedded_router(assets: &'static Assets) -> Router {
    let mut r = Router::new();
    for a in &assets.files {
        r = r.route(&a.path, get(move |req: HeaderMap| async move { serve_asset(a, &req) }));
    }
    r
}

/// Routes `/` and the viewer's files, served from `dir`. Merge it into [`crate::app`]'s router.
pub fn router(dir: impl Into<PathBuf>) -> Router {
    let dir = Arc::new(dir.into());
    let mut r = Router::new().route("/", get(|State(d): State<Arc<PathBuf>>| async move { file(&d, 0).await }));
    for (i, (name, _)) in FILES.iter().enumerate() {
        r = r.route(&format!("/{name}"), get(move |State(d): State<Arc<PathBuf>>| async move { file(&d, i).await }));
    }
    r.with_state(dir)
}

/// `app` with the viewer merged in: from `dir` when given (`dms-server --web DIR`), else the
/// built-in one.
pub fn with_viewer(app: Router, dir: Option<&std::path::Path>) -> Router {
    match dir {
        Some(d) => app.merge(router(d)),
        None => app.merge(embedded_router(Assets::embedded())),
    }
}

async fn file(dir: &std::path::Path, i: usize) -> Response {
    let (name, media) = FILES[i];
    match tokio::fs::read(dir.join(name)).await {
        Ok(bytes) => (StatusCode::OK, [(header::CONTENT_TYPE, media), (header::CACHE_CONTROL, REVALIDATE)], bytes).into_response(),
        Err(e) => {
            tracing::warn!(file = %dir.join(name).display(), error = %e, "viewer file missing");
            let hint = if name == "dms.wasm" { " (build it with scripts/build-wasm.sh)" } else { "" };
            (StatusCode::NOT_FOUND, [(header::CONTENT_TYPE, "text/plain; charset=utf-8")], format!("{name}: not found{hint}\n")).into_response()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::body::Body;
    use axum::http::Request;
    use tower::ServiceExt;

    struct Got {
        status: StatusCode,
        headers: HeaderMap,
        body: Vec<u8>,
    }

    impl Got {
        fn header(&self, name: header::HeaderName) -> &str {
            self.headers.get(name).map_or("", |v| v.to_str().unwrap())
        }
    }

    async fn get_with(app: Router, path: &str, headers: &[(header::HeaderName, &str)]) -> Got {
        let mut req = Request::get(path);
        for (k, v) in headers {
            req = req.header(k, *v);
        }
        let res = app.oneshot(req.body(Body::empty()).unwrap()).await.unwrap();
        let (status, headers) = (res.status(), res.headers().clone());
        let body = http_body_util::BodyExt::collect(res.into_body()).await.unwrap().to_bytes().to_vec();
        Got { status, headers, body }
    }

    async fn get(app: Router, path: &str) -> (StatusCode, String, Vec<u8>) {
        let g = get_with(app, path, &[]).await;
        (g.status, g.header(header::CONTENT_TYPE).to_owned(), g.body)
    }

    fn gunzip(z: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        std::io::Read::read_to_end(&mut flate2::read::GzDecoder::new(z), &mut out).unwrap();
        out
    }

    /// The `name="..."`/`'...'` reference after `key` in `text`.
    fn reference(text: &[u8], key: &str, end: char) -> String {
        let s = std::str::from_utf8(text).unwrap();
        let at = s.find(key).unwrap_or_else(|| panic!("no {key}")) + key.len();
        s[at..].split(end).next().unwrap().to_owned()
    }

    #[tokio::test]
    async fn built_in_viewer_chain_of_hashed_names_ends_at_the_committed_wasm() {
        let assets = Assets::build(EMBEDDED).expect("the built-in files keep their references");
        let app = embedded_router(Box::leak(Box::new(assets)));
        let page = get_with(app.clone(), "/", &[]).await;
        assert_eq!((page.status, page.header(header::CONTENT_TYPE)), (StatusCode::OK, "text/html; charset=utf-8"));
        assert_eq!(page.header(header::CACHE_CONTROL), "no-cache");
        let viewer = reference(&page.body, "src=\"", '"');
        assert!(viewer.starts_with("viewer.") && viewer.ends_with(".js") && viewer.len() == "viewer..js".len() + 16, "{viewer}");
        let v = get_with(app.clone(), &format!("/{viewer}"), &[]).await;
        assert_eq!((v.status, v.header(header::CONTENT_TYPE)), (StatusCode::OK, "text/javascript; charset=utf-8"));
        assert_eq!(v.header(header::CACHE_CONTROL), IMMUTABLE);
        let stream = reference(&v.body, "new URL('./", '\'');
        assert!(stream.starts_with("stream.") && stream.ends_with(".js"), "{stream}");
        let st = get_with(app.clone(), &format!("/{stream}"), &[]).await;
        assert_eq!((st.status, st.header(header::CONTENT_TYPE)), (StatusCode::OK, "text/javascript; charset=utf-8"));
        assert_eq!(st.header(header::CACHE_CONTROL), IMMUTABLE);
        let dms = reference(&st.body, "from './", '\'');
        assert!(dms.starts_with("dms.") && dms.ends_with(".js"), "{dms}");
        let net = reference(&v.body, "import('./net", '\'');
        assert_eq!(format!("net{net}"), format!("net.{:016x}.js", fnv64(EMBEDDED.net_js)));
        assert_eq!(reference(&st.body, "import('./net", '\''), net, "the page lists with the network module the worker starts");
        let n = get_with(app.clone(), &format!("/net{net}"), &[]).await;
        assert_eq!((n.status, n.header(header::CACHE_CONTROL), n.body.as_slice()), (StatusCode::OK, IMMUTABLE, EMBEDDED.net_js));
        let d = get_with(app.clone(), &format!("/{dms}"), &[]).await;
        assert_eq!((d.status, d.header(header::CACHE_CONTROL)), (StatusCode::OK, IMMUTABLE));
        let wasm = reference(&d.body, "new URL('", '\'');
        assert_eq!(wasm, format!("dms.{:016x}.wasm", fnv64(EMBEDDED.wasm)));
        let w = get_with(app.clone(), &format!("/{wasm}"), &[]).await;
        assert_eq!((w.status, w.header(header::CONTENT_TYPE), w.header(header::CACHE_CONTROL)), (StatusCode::OK, "application/wasm", IMMUTABLE));
        assert_eq!(w.body, EMBEDDED.wasm, "the committed web/viewer/dms.wasm");
        assert_eq!(&w.body[..4], b"\0asm");
        // The unhashed names: the original files, revalidated.
        for (path, want) in [("/viewer.js", EMBEDDED.viewer_js), ("/stream.js", EMBEDDED.stream_js), ("/net.js", EMBEDDED.net_js), ("/dms.js", EMBEDDED.dms_js), ("/dms.wasm", EMBEDDED.wasm)] {
            let g = get_with(app.clone(), path, &[]).await;
            assert_eq!((g.status, g.header(header::CACHE_CONTROL), g.body.as_slice()), (StatusCode::OK, "no-cache", want), "{path}");
        }
        assert_eq!(get_with(app, "/secret.txt", &[]).await.status, StatusCode::NOT_FOUND);
    }

    fn unbrotli(b: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        std::io::Read::read_to_end(&mut brotli::Decompressor::new(b, 1 << 16), &mut out).unwrap();
        out
    }

    #[tokio::test]
    async fn built_in_files_compress_when_accepted_and_revalidate_with_304() {
        let app = embedded_router(Assets::embedded());
        let plain = get_with(app.clone(), "/dms.wasm", &[]).await;
        assert_eq!(plain.header(header::CONTENT_ENCODING), "");
        let z = get_with(app.clone(), "/dms.wasm", &[(header::ACCEPT_ENCODING, "gzip, deflate")]).await;
        assert_eq!((z.header(header::CONTENT_ENCODING), z.header(header::VARY)), ("gzip", "accept-encoding"));
        assert!(z.body.len() < plain.body.len() * 6 / 10, "{} of {} bytes", z.body.len(), plain.body.len());
        assert_eq!(gunzip(&z.body), plain.body);
        // Brotli first where accepted: the build script's wasm, and the scripts rewritten at
        // startup, decompress to what is served plain.
        for path in ["/dms.wasm", "/", "/viewer.js", "/stream.js", "/net.js", "/dms.js"] {
            let b = get_with(app.clone(), path, &[(header::ACCEPT_ENCODING, "gzip, deflate, br")]).await;
            assert_eq!((b.header(header::CONTENT_ENCODING), b.header(header::VARY)), ("br", "accept-encoding"), "{path}");
            assert_eq!(unbrotli(&b.body), get_with(app.clone(), path, &[]).await.body, "{path}");
            if path == "/dms.wasm" {
                assert!(b.body.len() < z.body.len() * 9 / 10, "br {} against gzip {} bytes", b.body.len(), z.body.len());
            }
        }
        let no_br = get_with(app.clone(), "/dms.wasm", &[(header::ACCEPT_ENCODING, "br;q=0, gzip")]).await;
        assert_eq!(no_br.header(header::CONTENT_ENCODING), "gzip");
        let refused = get_with(app.clone(), "/", &[(header::ACCEPT_ENCODING, "gzip;q=0, identity")]).await;
        assert_eq!(refused.header(header::CONTENT_ENCODING), "");
        // The ETag of either encoding revalidates.
        let tag = z.header(header::ETAG).to_owned();
        assert!(tag.starts_with("W/\""), "{tag}");
        let again = get_with(app.clone(), "/dms.wasm", &[(header::IF_NONE_MATCH, tag.as_str())]).await;
        assert_eq!((again.status, again.body.len()), (StatusCode::NOT_MODIFIED, 0));
        assert_eq!(again.header(header::CACHE_CONTROL), "no-cache");
        let other = get_with(app, "/dms.wasm", &[(header::IF_NONE_MATCH, "W/\"0\"")]).await;
        assert_eq!(other.status, StatusCode::OK);
    }

    #[test]
    fn a_viewer_file_that_loses_its_reference_is_refused_at_build() {
        let broken = Sources { dms_js: b"fetch('other.wasm')", ..EMBEDDED };
        let e = Assets::build(broken).unwrap_err();
        assert!(e.contains("dms.js") && e.contains("found 0"), "{e}");
        let broken = Sources { stream_js: b"import { Decoder } from './other.js';", ..EMBEDDED };
        assert!(Assets::build(broken).unwrap_err().contains("stream.js"));
        let lost = String::from_utf8(EMBEDDED.viewer_js.to_vec()).unwrap().replace("'./net.js'", "'./other.js'");
        let e = Assets::build(Sources { viewer_js: Box::leak(lost.into_bytes().into_boxed_slice()), ..EMBEDDED }).unwrap_err();
        assert!(e.contains("viewer.js") && e.contains("net.js"), "{e}");
        let twice = Sources { page: b"<script src=\"viewer.js\"></script><script src=\"viewer.js\"></script>", ..EMBEDDED };
        assert!(Assets::build(twice).unwrap_err().contains("found 2"));
    }

    #[test]
    fn accepted_codings_parsing() {
        let h = |v: &str, coding: &str| {
            let mut m = HeaderMap::new();
            m.insert(header::ACCEPT_ENCODING, HeaderValue::from_str(v).unwrap());
            accepts(&m, coding)
        };
        assert!(h("gzip", "gzip") && h("br, gzip;q=0.5", "gzip") && h("*", "gzip") && h("GZIP", "gzip"));
        assert!(!h("br", "gzip") && !h("gzip;q=0", "gzip") && !h("gzip; q=0.0", "gzip") && !h("identity", "gzip"));
        assert!(!accepts(&HeaderMap::new(), "gzip"));
        assert!(h("gzip, deflate, br", "br") && h("br;q=0.5", "br") && !h("br;q=0, gzip", "br") && !h("gzip", "br"));
    }

    #[tokio::test]
    async fn viewer_files_are_served_and_nothing_else() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("index.html"), "<!doctype html>hi").unwrap();
        std::fs::write(dir.path().join("secret.txt"), "no").unwrap();
        let app = router(dir.path());
        let (s, ct, body) = get(app.clone(), "/").await;
        assert_eq!((s, ct.as_str(), body.as_slice()), (StatusCode::OK, "text/html; charset=utf-8", &b"<!doctype html>hi"[..]));
        let (s, _, body) = get(app.clone(), "/dms.wasm").await;
        assert_eq!(s, StatusCode::NOT_FOUND);
        assert!(String::from_utf8(body).unwrap().contains("build-wasm.sh"));
        let (s, _, _) = get(app.clone(), "/secret.txt").await;
        assert_eq!(s, StatusCode::NOT_FOUND);
        let (s, _, _) = get(app, "/../Cargo.toml").await;
        assert_eq!(s, StatusCode::NOT_FOUND);
    }

    #[tokio::test]
    async fn viewer_merges_with_the_api() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("viewer.js"), "//").unwrap();
        let state = crate::AppState::dir(dir.path(), crate::Config::default()).unwrap();
        let app = crate::app(state.clone()).merge(router(dir.path()));
        let (s, ct, _) = get(app.clone(), "/viewer.js").await;
        assert_eq!((s, ct.as_str()), (StatusCode::OK, "text/javascript; charset=utf-8"));
        let (s, ct, _) = get(app, "/v1/sequences").await;
        assert_eq!((s, ct.as_str()), (StatusCode::OK, "application/json"));
        // Without --web: the built-in viewer at `/`, the API beside it.
        let app = with_viewer(crate::app(state), None);
        let (s, ct, body) = get(app.clone(), "/").await;
        assert_eq!((s, ct.as_str()), (StatusCode::OK, "text/html; charset=utf-8"));
        assert!(String::from_utf8(body).unwrap().contains("dms viewer"));
        let (s, ct, _) = get(app, "/v1/sequences").await;
        assert_eq!((s, ct.as_str()), (StatusCode::OK, "application/json"));
    }
}
