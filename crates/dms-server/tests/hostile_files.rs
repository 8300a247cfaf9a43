//! Files an attacker (or a broken disk) puts in the root: a symlink swapped under the server
//! while it opens a path, a file whose preamble claims a huge base layer, a corrupt file
//! requested again and again. The server must never serve bytes from outside the root, and
//! must do bounded work per bad file version (issue 21).

mod common;

use axum::body::Body;
use axum::http::{Request, StatusCode};
use common::*;
use dms_server::store::{BoxFuture, ByteStream, Object, Store, Version};
use dms_server::{app, AppState, Config, DirStore, ServeError};
use futures_util::StreamExt;
use http_body_util::BodyExt;
use std::ops::Range;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tower::ServiceExt;

async fn get(st: &AppState, uri: &str) -> (StatusCode, Vec<u8>) {
    let res = app(st.clone()).oneshot(Request::get(uri).body(Body::empty()).unwrap()).await.unwrap();
    let status = res.status();
    (status, res.into_body().collect().await.unwrap().to_bytes().to_vec())
}

/// The race of issue 21: `ROOT/link.dms -> sub/x.dms`, while another thread swaps the directory
/// `ROOT/sub` with `ROOT/swap`, a symlink to a directory outside the root holding another
/// `x.dms` (renameat2 RENAME_EXCHANGE, atomic). Whatever the interleaving, the outside file
/// must never be served. Bounded: at most 20 000 requests and 4 s.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn symlink_swap_race_never_serves_outside_bytes() {
    use rustix::fs::{renameat_with, RenameFlags, CWD};
    let d = tempfile::tempdir().unwrap();
    let (root_dir, outside) = (d.path().join("root"), d.path().join("outside"));
    std::fs::create_dir_all(root_dir.join("sub")).unwrap();
    std::fs::create_dir(&outside).unwrap();
    write(&root_dir.join("sub"), "x.dms", small());
    write(&outside, "x.dms", other());
    std::os::unix::fs::symlink("sub/x.dms", root_dir.join("link.dms")).unwrap();
    std::os::unix::fs::symlink(&outside, root_dir.join("swap")).unwrap();
    let st = AppState::dir(&root_dir, Config::default()).unwrap();
    let (status, body) = get(&st, "/v1/sequences/link/stream").await;
    assert_eq!((status, body.as_slice()), (StatusCode::OK, small()), "an in-root symlink is served");

    let stop = Arc::new(AtomicBool::new(false));
    let swaps = Arc::new(AtomicU64::new(0));
    let swapper = {
        let (stop, swaps, root_dir) = (Arc::clone(&stop), Arc::clone(&swaps), root_dir.clone());
        std::thread::spawn(move || {
            let (a, b) = (root_dir.join("sub"), root_dir.join("swap"));
            let t0 = Instant::now();
            while !stop.load(Ordering::Relaxed) && t0.elapsed() < Duration::from_secs(6) && swaps.load(Ordering::Relaxed) < 5_000_000 {
                renameat_with(CWD, &a, CWD, &b, RenameFlags::EXCHANGE).expect("renameat2 RENAME_EXCHANGE");
                swaps.fetch_add(1, Ordering::Relaxed);
            }
        })
    };
    let (mut leaked, mut served, mut refused, mut requests) = (0u64, 0u64, 0u64, 0u64);
    let t0 = Instant::now();
    while requests < 20_000 && t0.elapsed() < Duration::from_secs(4) {
        let (status, body) = get(&st, "/v1/sequences/link/stream").await;
        requests += 1;
        match status {
            StatusCode::OK if body == other() => leaked += 1,
            StatusCode::OK => {
                assert_eq!(body, small());
                served += 1;
            }
            StatusCode::NOT_FOUND => refused += 1,
            s => panic!("unexpected {s}: {}", String::from_utf8_lossy(&body)),
        }
    }
    stop.store(true, Ordering::Relaxed);
    swapper.join().unwrap();
    let swaps = swaps.load(Ordering::Relaxed);
    eprintln!("{requests} requests, {swaps} swaps: {served} served from inside, {refused} refused, {leaked} leaked");
    assert!(swaps > 1000, "the swapper ran ({swaps} swaps)");
    assert_eq!(leaked, 0, "{leaked} of {requests} requests served the file outside the root");
    assert!(served > 0 && refused > 0, "both states were seen: {served} served, {refused} refused");
}

/// Counts the bytes read through its objects (reads and streams).
struct Counting {
    inner: Arc<DirStore>,
    read: Arc<AtomicU64>,
}

struct CountingObject {
    inner: Arc<dyn Object>,
    read: Arc<AtomicU64>,
}

impl Store for Counting {
    fn describe(&self) -> String {
        "counting".into()
    }
    fn list(&self) -> BoxFuture<'_, Result<Vec<String>, ServeError>> {
        self.inner.list()
    }
    fn open<'a>(&'a self, id: &'a str) -> BoxFuture<'a, Result<Arc<dyn Object>, ServeError>> {
        Box::pin(async move {
            let inner = self.inner.open(id).await?;
            let obj: Arc<dyn Object> = Arc::new(CountingObject { inner, read: Arc::clone(&self.read) });
            Ok(obj)
        })
    }
    fn sidecar<'a>(&'a self, id: &'a str) -> BoxFuture<'a, Result<Option<bytes::Bytes>, ServeError>> {
        self.inner.sidecar(id)
    }
}

impl Object for CountingObject {
    fn len(&self) -> u64 {
        self.inner.len()
    }
    fn version(&self) -> &Version {
        self.inner.version()
    }
    fn read(&self, range: Range<u64>) -> BoxFuture<'static, std::io::Result<bytes::Bytes>> {
        self.read.fetch_add(range.end - range.start, Ordering::Relaxed);
        self.inner.read(range)
    }
    fn stream(&self, range: Range<u64>) -> ByteStream {
        let read = Arc::clone(&self.read);
        self.inner
            .stream(range)
            .inspect(move |b| {
                if let Ok(b) = b {
                    read.fetch_add(b.len() as u64, Ordering::Relaxed);
                }
            })
            .boxed()
    }
}

/// A file whose preamble (with a valid CRC) claims a base layer of `base` bytes, followed by
/// zeros: sparse, so a 48 MB claim costs no disk.
fn claiming_base_layer(dir: &std::path::Path, name: &str, base: u64) {
    let mut pre = small()[..32].to_vec();
    let base_len = 32 + base;
    let file_len = base_len + 1000;
    pre[8..16].copy_from_slice(&base_len.to_le_bytes());
    pre[16..24].copy_from_slice(&file_len.to_le_bytes());
    let crc = crc32fast::hash(&pre[..28]);
    pre[28..32].copy_from_slice(&crc.to_le_bytes());
    let path = dir.join(name);
    std::fs::write(&path, &pre).unwrap();
    std::fs::OpenOptions::new().write(true).open(&path).unwrap().set_len(file_len).unwrap();
}

/// Issue 21: a preamble claiming a 48 MB base layer is refused without reading it, a bad file
/// is judged once per version (however many stream, manifest and listing requests ask), and
/// the verdict is logged once.
#[tokio::test]
async fn bad_files_cost_one_judgement_per_version() {
    let d = root();
    claiming_base_layer(d.path(), "huge.dms", 48 << 20);
    claiming_base_layer(d.path(), "zeros.dms", 1 << 20);
    let read = Arc::new(AtomicU64::new(0));
    let store = Counting { inner: Arc::new(DirStore::new(d.path()).unwrap()), read: Arc::clone(&read) };
    let st = AppState::new(Arc::new(store), Config::default());
    assert_eq!(Config::default().max_base_bytes, 16 << 20, "default --max-base-layer");

    let (status, body) = get(&st, "/v1/sequences/huge").await;
    assert_eq!(status, StatusCode::INTERNAL_SERVER_ERROR);
    let text = String::from_utf8_lossy(&body);
    assert!(text.contains("base layer of 50331648 bytes") && text.contains("16777216"), "{text}");
    assert_eq!(read.load(Ordering::Relaxed), 32, "only the preamble was read");

    for _ in 0..5 {
        for uri in ["/v1/sequences/huge/stream", "/v1/sequences/huge", "/v1/sequences/zeros/stream", "/v1/sequences/zeros", "/v1/sequences/broken"] {
            assert_eq!(get(&st, uri).await.0, StatusCode::INTERNAL_SERVER_ERROR, "{uri}");
        }
        let (status, _) = get(&st, "/v1/sequences").await;
        assert_eq!(status, StatusCode::OK);
    }
    let judged = 32 + (32 + (1 << 20)) + 32;
    let after_bad = read.load(Ordering::Relaxed);
    // The listing judged big and cyl too (their preambles and base layers, once each).
    let good: u64 = [small(), large()].iter().map(|f| dms_core::container::parse_preamble(f, &dms_core::Limits::default()).unwrap().base_len).sum();
    assert_eq!(after_bad, judged + good, "each file version read once");
    for _ in 0..5 {
        get(&st, "/v1/sequences").await;
    }
    assert_eq!(read.load(Ordering::Relaxed), after_bad, "the listing reads no base layer already judged");

    // A new version (replaced) is judged anew.
    replace(d.path(), "zeros.dms", small());
    assert_eq!(get(&st, "/v1/sequences/zeros").await.0, StatusCode::OK);
}
