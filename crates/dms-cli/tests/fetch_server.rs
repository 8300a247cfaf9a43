//! `dms fetch` against a real dms-server on loopback (in-process, `dms_server::serve`): a full
//! fetch through the manifest URL and a budgeted fetch through the stream URL, each equal to a
//! local decode of the same chunks; multi-range requests answered as multipart; a chunk
//! corrupted on the server's disk is detected and reported.

mod support;

use std::path::Path;
use std::process::Command;
use support::{assert_same, dms, info_of, local_decode, read_pc2, TempDir};

struct Server {
    base: String,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Server {
    fn start(root: &Path) -> Server {
        let state = dms_server::AppState::dir(root, dms_server::Config::default()).unwrap();
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let (addr_tx, addr_rx) = std::sync::mpsc::channel();
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
            rt.block_on(async move {
                let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
                addr_tx.send(listener.local_addr().unwrap()).unwrap();
                let shutdown = async move {
                    let _ = rx.await;
                };
                dms_server::serve(listener, dms_server::app(state), shutdown, &dms_server::ServeOptions::default()).await.unwrap();
            });
        });
        let addr = addr_rx.recv().unwrap();
        Server { base: format!("http://{addr}"), stop: Some(tx), thread: Some(thread) }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn encode(clusters: usize) -> Vec<u8> {
    let cfg = dms_core::EncoderConfig::default().with_clusters(dms_core::Clusters::Fixed(clusters));
    dms_core::encode(&dms_core::synth::twisting_cylinder(24, 20, 40), &cfg).unwrap()
}

/// A dms-server over `files` written into `tmp/seqs`.
fn serve(tmp: &TempDir, files: &[(&str, &[u8])]) -> Server {
    let root = tmp.join("seqs");
    std::fs::create_dir_all(&root).unwrap();
    for (name, bytes) in files {
        std::fs::write(root.join(name), bytes).unwrap();
    }
    Server::start(&root)
}

fn fetch(url: &str, out: &Path, extra: &[&str]) -> String {
    let mut args = vec!["fetch", url, "-o", out.to_str().unwrap(), "--first-bytes", "2048"];
    args.extend_from_slice(extra);
    let r = dms(&args);
    let err = String::from_utf8_lossy(&r.stderr).into_owned();
    assert!(r.status.success(), "{err}");
    err
}

#[test]
fn fetch_from_dms_server_equals_local_decode() {
    let tmp = TempDir::new("server");
    let one = encode(1);
    let three = encode(3);
    let s = serve(&tmp, &[("cyl.dms", &one), ("cyl3.dms", &three)]);

    // Full fetch through the manifest URL.
    let out = tmp.join("full.pc2");
    let err = fetch(&format!("{}/v1/sequences/cyl", s.base), &out, &[]);
    assert!(err.contains("manifest: stream at"), "{err}");
    let n = info_of(&one).chunks.len();
    assert_same(&read_pc2(&out), &local_decode(&one, &(0..n).collect::<Vec<_>>()));

    // Budgeted fetch through the (unversioned) stream URL.
    let info = info_of(&one);
    let budget = info.base_len + (info.file_len - info.base_len) / 3;
    let out = tmp.join("budget.pc2");
    fetch(&format!("{}/v1/sequences/cyl/stream", s.base), &out, &["--budget", &budget.to_string()]);
    let idx: Vec<usize> = (0..n).filter(|&i| info.chunks[i].offset + info.chunks[i].len as u64 <= budget).collect();
    assert!(!idx.is_empty() && idx.len() < n);
    assert_same(&read_pc2(&out), &local_decode(&one, &idx));

    // Time order on three clusters: multi-range requests, answered as multipart.
    let info3 = info_of(&three);
    let out = tmp.join("time.pc2");
    let err = fetch(&format!("{}/v1/sequences/cyl3", s.base), &out, &["--order", "time", "--report"]);
    assert!(!err.contains("one range per request"), "{err}");
    assert_same(&read_pc2(&out), &local_decode(&three, &(0..info3.chunks.len()).collect::<Vec<_>>()));
}

#[test]
fn chunk_corrupted_on_the_server_is_reported() {
    let tmp = TempDir::new("server-corrupt");
    let mut f = encode(1);
    let info = info_of(&f);
    let c = info.chunks[2];
    f[(c.offset + 3) as usize] ^= 0x40;
    let s = serve(&tmp, &[("bad.dms", &f)]);
    let out = tmp.join("bad.pc2");
    let r = dms(&["fetch", &format!("{}/v1/sequences/bad", s.base), "-o", out.to_str().unwrap(), "--retries", "2", "--backoff-ms", "1"]);
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("chunk 2 (cluster 0, level") && err.contains("failed its checksum: fetching it again"), "{err}");
    assert!(err.contains("chunk 2 (bytes") && err.contains("failed its checksum 2 times"), "{err}");
    assert!(!out.exists());
    // A budget that stops before the bad chunk still works.
    let out = tmp.join("ok.pc2");
    fetch(&format!("{}/v1/sequences/bad", s.base), &out, &["--budget", &c.offset.to_string()]);
    assert_same(&read_pc2(&out), &local_decode(&f, &[0, 1]));
}

/// `dms fetch URL --report | head`: the table's reader going away must not cut the download.
#[cfg(unix)]
#[test]
fn fetch_report_into_a_closed_pipe_still_completes() {
    use std::io::Read;
    let tmp = TempDir::new("pipe");
    let one = encode(1);
    let s = serve(&tmp, &[("cyl.dms", &one)]);
    let out = tmp.join("full.pc2");
    let mut child = Command::new(env!("CARGO_BIN_EXE_dms"))
        .args(["fetch", &format!("{}/v1/sequences/cyl", s.base), "-o", out.to_str().unwrap(), "--report"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let mut err = String::new();
    child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    assert!(child.wait().unwrap().success(), "{err}");
    let n = info_of(&one).chunks.len();
    assert_same(&read_pc2(&out), &local_decode(&one, &(0..n).collect::<Vec<_>>()));
}

/// Seeking: `dms fetch --frames` and `dms decode --frames` take the base layer and the chunks
/// of the clusters holding the window and of their keys, nothing else, and give the full
/// decode's positions there.
#[test]
fn a_frame_window_transfers_its_clusters_only() {
    // Seeking at scale (issue 16): a 100-frame window in the middle of 10 000 frames, clusters
    // of at most 25 frames (README, Scale: the setting for seeking), costs the base layer plus
    // at most twice the window's share, its key cluster included.
    let tmp = TempDir::new("window");
    let file = tmp.join("long.dms");
    let r = dms(&["encode", "builtin:wander:300x10000", "--max-cluster-len", "25", "-o", file.to_str().unwrap(), "-q"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let bytes = std::fs::read(&file).unwrap();
    let info = info_of(&bytes);
    assert_eq!(info.clusters, 400);
    assert!(info.keys.iter().any(Option::is_some), "predicted clusters");
    let full = local_decode(&bytes, &(0..info.chunks.len()).collect::<Vec<_>>());
    let n = info.vertices;
    let s = serve(&tmp, &[("long.dms", &bytes)]);
    let window = 4950..5050;
    let touched = |c: &dms_core::container::ChunkRecord| {
        let holds = |k: usize| info.cluster_frames[k].start < window.end && window.start < info.cluster_frames[k].end;
        holds(c.cluster as usize) || (0..info.clusters).any(|k| holds(k) && info.keys[k] == Some(c.cluster))
    };
    let theirs: u64 = info.chunks.iter().filter(|c| touched(c)).map(|c| c.len as u64).sum();
    let out = tmp.join("window.pc2");
    let err = fetch(&format!("{}/v1/sequences/long", s.base), &out, &["--frames", "4950..5050"]);
    // "... chunks, X of Y bytes in ..."
    let line = err.lines().find(|l| l.contains(" chunks, ") && l.contains(" requests")).unwrap_or_else(|| panic!("{err}"));
    let got: u64 = line.split(" chunks, ").nth(1).and_then(|t| t.split(' ').next()).and_then(|t| t.parse().ok()).unwrap_or_else(|| panic!("{err}"));
    assert!(got <= 2048.max(info.base_len) + theirs, "{got} bytes fetched, base {} + window clusters {theirs}\n{err}", info.base_len);
    let share = (info.file_len - info.base_len) as f64 * window.len() as f64 / info.frames as f64;
    assert!((got - info.base_len) as f64 <= 2.0 * share, "{got} bytes fetched: base {} + more than twice the window's share {share:.0}", info.base_len);
    assert_same(&read_pc2(&out), &full[window.start * n..window.end * n]);

    let out = tmp.join("decoded.pc2");
    let r = dms(&["decode", file.to_str().unwrap(), "--frames", "4950..5050", "-o", out.to_str().unwrap()]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_same(&read_pc2(&out), &full[window.start * n..window.end * n]);
    // One frame, and a window past the end (an error naming the flag, nothing written).
    let r = dms(&["decode", file.to_str().unwrap(), "--frames", "9999", "-o", out.to_str().unwrap()]);
    assert!(r.status.success());
    assert_same(&read_pc2(&out), &full[9999 * n..10000 * n]);
    let bad = tmp.join("bad.pc2");
    let r = dms(&["decode", file.to_str().unwrap(), "--frames", "9990..10001", "-o", bad.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("--frames 9990..10001: the sequence has 10000 frames"));
    assert!(!bad.exists());
}
