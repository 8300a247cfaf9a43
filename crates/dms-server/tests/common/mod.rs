//! Shared by the integration tests: fixtures (encoded synthetic sequences in a temp dir), a
//! strict view of dms-core's multipart/byteranges parser, and the progressive client loop.
#![allow(dead_code)]

use dms_core::byteranges;
use dms_core::{EncoderConfig, Limits, ProgressiveDecoder};
use dms_server::{app, serve, AppState, Config, ServeOptions};
use std::net::SocketAddr;
use std::ops::Range;
use std::path::Path;
use std::sync::OnceLock;

/// A small sequence (a few KiB) with several chunks.
pub fn small() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| dms_core::encode(&dms_core::synth::twisting_cylinder(12, 16, 40), &EncoderConfig::default()).expect("encode"))
}

/// A different sequence (for replacement tests).
pub fn other() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| dms_core::encode(&dms_core::synth::twisting_cylinder(10, 12, 30), &EncoderConfig::default()).expect("encode"))
}

/// A larger cylinder (5120 vertices x 120 frames, finer quantization), several 64 KiB blocks.
pub fn large() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| {
        // Near-lossless so that the file stays several blocks long whatever the codec's gains.
        let cfg = EncoderConfig::default()
            .with_quant_bits(24)
            .with_components(dms_core::Components::Fixed(120))
            .with_trajectories(dms_core::Trajectories::PerAxis)
            .with_transform(dms_core::Transform::None)
            .with_coder(dms_core::Coder::Speck);
        dms_core::encode(&dms_core::synth::twisting_cylinder(80, 64, 120), &cfg).expect("encode")
    })
}

/// A temp dir holding `cyl.dms` (small), `big.dms` (large), a non-.dms file and a corrupt one.
pub fn root() -> tempfile::TempDir {
    let d = tempfile::tempdir().expect("tempdir");
    write(d.path(), "cyl.dms", small());
    write(d.path(), "big.dms", large());
    write(d.path(), "notes.txt", b"not a sequence");
    write(d.path(), "broken.dms", b"\x89DMS this is not a valid file at all");
    d
}

pub fn write(dir: &Path, name: &str, bytes: &[u8]) {
    std::fs::write(dir.join(name), bytes).expect("write fixture");
}

/// Replaces `dir/name` atomically (write a temporary file, rename over), as the dms CLI does.
pub fn replace(dir: &Path, name: &str, bytes: &[u8]) {
    let tmp = dir.join(format!(".{name}.tmp"));
    std::fs::write(&tmp, bytes).expect("write");
    std::fs::rename(&tmp, dir.join(name)).expect("rename");
}

/// One part of a multipart/byteranges body, as the server must write it (every field present).
#[derive(Debug)]
pub struct Part {
    pub range: Range<u64>,
    pub total: u64,
    pub content_type: String,
    pub data: Vec<u8>,
}

/// The boundary of `multipart/byteranges; boundary=B`.
pub fn boundary(content_type: &str) -> String {
    assert!(content_type.starts_with("multipart/byteranges;"), "{content_type:?}");
    byteranges::multipart_boundary(content_type).expect("boundary parameter")
}

/// Parses a multipart/byteranges body strictly (RFC 9110 section 14.6, RFC 2046) with the
/// client's parser, which names any departure from the plain form: every part has Content-Type
/// and Content-Range (`bytes A-B/LEN`) and no other header, exactly that many data bytes, then
/// the delimiter; the body starts with the first delimiter and ends with the close delimiter
/// and a CRLF.
pub fn parse_multipart(body: &[u8], boundary: &str) -> Vec<Part> {
    let m = byteranges::parse_multipart(body, boundary).expect("a multipart body");
    assert!(!m.cut, "the body ends early");
    assert_eq!(m.irregular, None);
    m.parts
        .into_iter()
        .map(|p| Part {
            range: p.range,
            total: p.total.expect("LEN in every Content-Range"),
            content_type: p.content_type.expect("Content-Type in every part"),
            data: p.data,
        })
        .collect()
}

/// `bytes A-B/LEN` as (A..B+1, LEN).
pub fn parse_content_range(v: &str) -> (Range<u64>, u64) {
    assert!(v.starts_with("bytes "), "{v:?}");
    let (r, total) = byteranges::parse_content_range(v).expect("bytes A-B/LEN");
    (r, total.expect("LEN"))
}

/// What a progressive client needs from the transport: GET with a Range header, returning
/// (status, Content-Type, Content-Range, body).
pub type Fetched = (u16, String, Option<String>, Vec<u8>);

/// The progressive client loop of a player: manifest, then the base layer (one range), then the
/// chunks in file order, several per request (multipart), each fed to the decoder at the offset
/// its Content-Range says. Returns the reconstruction and the number of range requests.
pub async fn progressive<F, Fut>(manifest: serde_json::Value, mut fetch: F, per_request: usize) -> (Vec<[f32; 3]>, usize)
where
    F: FnMut(String, String) -> Fut,
    Fut: std::future::Future<Output = Fetched>,
{
    let stream = manifest["stream"].as_str().expect("stream url").to_owned();
    let base_len = manifest["base"]["length"].as_u64().expect("base length");
    let mut dec = ProgressiveDecoder::new(Limits::default());
    let (status, _, cr, body) = fetch(stream.clone(), format!("bytes=0-{}", base_len - 1)).await;
    assert_eq!(status, 206);
    assert_eq!(parse_content_range(cr.as_deref().expect("Content-Range")).0, 0..base_len);
    dec.feed(0, &body).expect("base layer");
    let info = dec.info().expect("base layer ready").clone();
    let chunks = manifest["chunks"].as_array().expect("chunks");
    assert_eq!(chunks.len(), info.chunks.len());
    let mut requests = 1;
    for group in chunks.chunks(per_request.max(1)) {
        let spec: Vec<String> = group
            .iter()
            .map(|c| {
                let (o, l) = (c["offset"].as_u64().unwrap(), c["length"].as_u64().unwrap());
                format!("{}-{}", o, o + l - 1)
            })
            .collect();
        let (status, ct, cr, body) = fetch(stream.clone(), format!("bytes={}", spec.join(","))).await;
        requests += 1;
        assert_eq!(status, 206);
        if group.len() == 1 {
            let (r, _) = parse_content_range(cr.as_deref().expect("Content-Range"));
            dec.feed(r.start, &body).expect("feed");
        } else {
            let parts = parse_multipart(&body, &boundary(&ct));
            assert_eq!(parts.len(), group.len());
            for p in parts {
                dec.feed(p.range.start, &p.data).expect("feed");
            }
        }
    }
    assert!(dec.is_complete(), "every chunk applied");
    (dec.frames().expect("frames").to_vec(), requests)
}

/// `dms_server::serve` on a loopback port over a fresh [`root`], counting into the state's
/// metrics. Dropping `stop` (or sending on it) shuts it down.
pub struct Server {
    pub addr: SocketAddr,
    pub state: AppState,
    pub stop: Option<tokio::sync::oneshot::Sender<()>>,
    pub done: tokio::task::JoinHandle<std::io::Result<()>>,
    pub _dir: tempfile::TempDir,
}

pub async fn start(mut opts: ServeOptions) -> Server {
    let dir = root();
    let state = AppState::dir(dir.path(), Config::default()).expect("state");
    opts.metrics = Some(state.metrics_handle());
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let addr = listener.local_addr().expect("addr");
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let a = app(state.clone());
    let done = tokio::spawn(async move { serve(listener, a, async move { rx.await.ok().unwrap_or(()) }, &opts).await });
    Server { addr, state, stop: Some(tx), done, _dir: dir }
}
