//! Test helpers for `dms fetch`: a tiny loopback HTTP/1.1 file server on std's TcpListener with
//! switchable misbehaviour (ignoring Range, no multipart, corrupt bytes, dropped connections,
//! 503s), recording every request; the `dms` binary, a local decode to compare fetches with,
//! and readers for the CLI's outputs. Temporary folders are the workspace's
//! ([`dms_e2e::TempDir`]).
//!
//! Every connection gets one response and `Connection: close`, so the behaviour per request is
//! exact. The server only listens on 127.0.0.1 and stops when dropped.

#![allow(dead_code)]

pub use dms_e2e::TempDir;
use dms_core::{FileInfo, Limits, ProgressiveDecoder};
use std::io::{BufRead, BufReader, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::ops::Range;
use std::process::{Command, Output};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

/// How the server behaves.
#[derive(Clone, Debug, Default)]
pub struct Behaviour {
    /// Answer Range requests with 200 and the whole file.
    pub ignore_range: bool,
    /// Answer multi-range requests with multipart/byteranges; otherwise with the first range only.
    pub multipart: bool,
    /// Flip the byte at this file offset in the first `corrupt_times` responses holding it.
    pub corrupt_at: Option<u64>,
    pub corrupt_times: u32,
    /// In the first `drop_times` file responses, send only this many body bytes, then close.
    pub drop_after: Option<usize>,
    pub drop_times: u32,
    /// Answer the first `fail_first` requests with 503.
    pub fail_first: u32,
    /// After this many body bytes served in all, answer everything with 503 (a server gone bad).
    pub die_after_bytes: Option<u64>,
    /// Serve a JSON manifest at `/manifest` naming `/file.dms` as the stream.
    pub manifest: bool,
}

/// One request as the server saw it.
#[derive(Clone, Debug)]
pub struct Seen {
    pub path: String,
    pub range: Option<String>,
    pub status: u16,
    pub body_bytes: u64,
}

#[derive(Default)]
struct Counters {
    requests: u32,
    corrupted: u32,
    dropped: u32,
    served: u64,
    log: Vec<Seen>,
}

pub struct TestServer {
    pub url: String,
    pub base: String,
    stop: Arc<AtomicBool>,
    state: Arc<Mutex<Counters>>,
    addr: std::net::SocketAddr,
    thread: Option<JoinHandle<()>>,
}

impl TestServer {
    /// Serves `file` at `/file.dms`.
    pub fn start(file: Vec<u8>, b: Behaviour) -> TestServer {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let state = Arc::new(Mutex::new(Counters::default()));
        let file = Arc::new(file);
        let (stop2, state2) = (stop.clone(), state.clone());
        let thread = std::thread::spawn(move || {
            for conn in listener.incoming() {
                if stop2.load(Ordering::SeqCst) {
                    break;
                }
                let Ok(conn) = conn else { continue };
                let (file, b, state) = (file.clone(), b.clone(), state2.clone());
                std::thread::spawn(move || {
                    let _ = handle(conn, &file, &b, &state);
                });
            }
        });
        let base = format!("http://{addr}");
        TestServer { url: format!("{base}/file.dms"), base, stop, state, addr, thread: Some(thread) }
    }

    pub fn log(&self) -> Vec<Seen> {
        self.state.lock().unwrap().log.clone()
    }

    /// Body bytes sent in all.
    pub fn served(&self) -> u64 {
        self.state.lock().unwrap().served
    }
}

impl Drop for TestServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        let _ = TcpStream::connect(self.addr);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn handle(conn: TcpStream, file: &[u8], b: &Behaviour, state: &Mutex<Counters>) -> std::io::Result<()> {
    conn.set_read_timeout(Some(std::time::Duration::from_secs(10)))?;
    let mut reader = BufReader::new(conn.try_clone()?);
    let mut line = String::new();
    reader.read_line(&mut line)?;
    let path = line.split_whitespace().nth(1).unwrap_or("/").to_string();
    let mut range = None;
    loop {
        let mut h = String::new();
        if reader.read_line(&mut h)? == 0 || h == "\r\n" {
            break;
        }
        if let Some((k, v)) = h.split_once(':') {
            if k.trim().eq_ignore_ascii_case("range") {
                range = Some(v.trim().to_string());
            }
        }
    }
    let mut w = conn;
    let mut st = state.lock().unwrap();
    st.requests += 1;
    let mut seen = Seen { path: path.clone(), range: range.clone(), status: 0, body_bytes: 0 };
    let dead = b.die_after_bytes.is_some_and(|n| st.served >= n);
    if st.requests <= b.fail_first || dead {
        seen.status = 503;
        st.log.push(seen);
        drop(st);
        return respond(&mut w, 503, &[("Content-Type", "text/plain".into())], b"busy\n", None);
    }
    if b.manifest && path == "/manifest" {
        let body = format!("{{\"id\":\"file\",\"size\":{},\"stream\":\"/file.dms\"}}", file.len());
        seen.status = 200;
        st.log.push(seen);
        drop(st);
        return respond(&mut w, 200, &[("Content-Type", "application/json".into())], body.as_bytes(), None);
    }
    if path != "/file.dms" {
        seen.status = 404;
        st.log.push(seen);
        drop(st);
        return respond(&mut w, 404, &[], b"not found\n", None);
    }
    let ranges = if b.ignore_range { None } else { range.as_deref().and_then(|r| parse_ranges(r, file.len() as u64)) };
    let total = file.len() as u64;
    let (status, headers, mut body): (u16, Vec<(&str, String)>, Vec<u8>) = match ranges {
        None => (200, vec![("Content-Type", "application/octet-stream".into())], file.to_vec()),
        Some(rs) if rs.len() == 1 || !b.multipart => {
            let r = rs[0].clone();
            (
                206,
                vec![("Content-Type", "application/octet-stream".into()), ("Content-Range", format!("bytes {}-{}/{total}", r.start, r.end - 1))],
                file[r.start as usize..r.end as usize].to_vec(),
            )
        }
        Some(rs) => {
            let mut body = Vec::new();
            for r in &rs {
                body.extend_from_slice(
                    format!("\r\n--BOUNDARY42\r\nContent-Type: application/octet-stream\r\nContent-Range: bytes {}-{}/{total}\r\n\r\n", r.start, r.end - 1)
                        .as_bytes(),
                );
                body.extend_from_slice(&file[r.start as usize..r.end as usize]);
            }
            body.extend_from_slice(b"\r\n--BOUNDARY42--\r\n");
            (206, vec![("Content-Type", "multipart/byteranges; boundary=BOUNDARY42".into())], body)
        }
    };
    // Corruption: flip the byte at the offset wherever this body carries it.
    if let Some(at) = b.corrupt_at {
        if st.corrupted < b.corrupt_times {
            if let Some(i) = body_index(&body, status, &headers, at, file) {
                body[i] ^= 0x5a;
                st.corrupted += 1;
            }
        }
    }
    let cut = match b.drop_after {
        Some(n) if st.dropped < b.drop_times && n < body.len() => {
            st.dropped += 1;
            Some(n)
        }
        _ => None,
    };
    let sent = cut.unwrap_or(body.len()) as u64;
    st.served += sent;
    seen.status = status;
    seen.body_bytes = sent;
    st.log.push(seen);
    drop(st);
    respond(&mut w, status, &headers, &body, cut)
}

/// Where file offset `at` sits in a response body, if it does.
fn body_index(body: &[u8], status: u16, headers: &[(&str, String)], at: u64, file: &[u8]) -> Option<usize> {
    if status == 200 {
        return (at < file.len() as u64).then_some(at as usize);
    }
    let ct = &headers.iter().find(|(k, _)| *k == "Content-Type")?.1;
    if !ct.starts_with("multipart") {
        let cr = &headers.iter().find(|(k, _)| *k == "Content-Range")?.1;
        let (a, b) = cr.strip_prefix("bytes ")?.split('/').next()?.split_once('-')?;
        let (a, b): (u64, u64) = (a.parse().ok()?, b.parse().ok()?);
        return (a <= at && at <= b).then(|| (at - a) as usize);
    }
    // Multipart: find the part holding it by scanning the part headers.
    let text = body;
    let mut i = 0;
    while let Some(p) = find(text, b"Content-Range: bytes ", i) {
        let line_end = find(text, b"\r\n", p)?;
        let spec = std::str::from_utf8(&text[p + 21..line_end]).ok()?;
        let (a, b) = spec.split('/').next()?.split_once('-')?;
        let (a, b): (u64, u64) = (a.parse().ok()?, b.parse().ok()?);
        let data = find(text, b"\r\n\r\n", p)? + 4;
        if a <= at && at <= b {
            return Some(data + (at - a) as usize);
        }
        i = data + (b - a + 1) as usize;
    }
    None
}

fn find(hay: &[u8], needle: &[u8], from: usize) -> Option<usize> {
    hay.get(from..)?.windows(needle.len()).position(|w| w == needle).map(|p| p + from)
}

fn respond(w: &mut TcpStream, status: u16, headers: &[(&str, String)], body: &[u8], cut: Option<usize>) -> std::io::Result<()> {
    let reason = match status {
        200 => "OK",
        206 => "Partial Content",
        404 => "Not Found",
        _ => "Service Unavailable",
    };
    let mut head = format!("HTTP/1.1 {status} {reason}\r\nContent-Length: {}\r\nConnection: close\r\n", body.len());
    for (k, v) in headers {
        head.push_str(&format!("{k}: {v}\r\n"));
    }
    head.push_str("\r\n");
    w.write_all(head.as_bytes())?;
    w.write_all(&body[..cut.unwrap_or(body.len())])?;
    w.flush()?;
    let _ = w.shutdown(Shutdown::Both);
    Ok(())
}

/// `bytes=a-b,c-d,-n,e-` against a file of `len` bytes; None if not satisfiable or malformed.
fn parse_ranges(h: &str, len: u64) -> Option<Vec<Range<u64>>> {
    let spec = h.strip_prefix("bytes=")?;
    let mut out = Vec::new();
    for s in spec.split(',') {
        let (a, b) = s.trim().split_once('-')?;
        let r = match (a, b) {
            ("", n) => len.saturating_sub(n.parse().ok()?)..len,
            (a, "") => a.parse().ok()?..len,
            (a, b) => a.parse().ok()?..(b.parse::<u64>().ok()? + 1).min(len),
        };
        if r.start < r.end {
            out.push(r);
        }
    }
    (!out.is_empty()).then_some(out)
}

/// The positions in a PC2 file written by `dms`, frame-major.
pub fn read_pc2(path: &std::path::Path) -> Vec<[f32; 3]> {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..12], b"POINTCACHE2\0");
    b[32..].chunks_exact(12).map(|c| std::array::from_fn(|k| f32::from_le_bytes(c[4 * k..4 * k + 4].try_into().unwrap()))).collect()
}

/// A local decode of `f`'s base layer and its chunks `idx`, fed in that order (what a fetch of
/// those chunks must give, bit for bit).
pub fn local_decode(f: &[u8], idx: &[usize]) -> Vec<[f32; 3]> {
    let info = info_of(f);
    let mut d = ProgressiveDecoder::new(Limits::default());
    d.feed(0, &f[..info.base_len as usize]).unwrap();
    for &i in idx {
        let c = &info.chunks[i];
        d.feed(c.offset, &f[c.offset as usize..(c.offset + c.len as u64) as usize]).unwrap();
    }
    assert_eq!(d.applied().0, idx.len(), "local decode applied every chunk");
    d.frames().unwrap().to_vec()
}

/// What the index of `f` says.
pub fn info_of(f: &[u8]) -> FileInfo {
    let mut d = ProgressiveDecoder::new(Limits::default());
    d.feed(0, f).unwrap();
    d.info().unwrap().clone()
}

/// The same positions, bit for bit.
pub fn assert_same(got: &[[f32; 3]], want: &[[f32; 3]]) {
    assert_eq!(got.len(), want.len());
    let bad = got.iter().zip(want).filter(|(a, b)| a.map(f32::to_bits) != b.map(f32::to_bits)).count();
    assert_eq!(bad, 0, "{bad} positions differ");
}

/// Runs the `dms` binary.
pub fn dms(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dms")).args(args).output().unwrap()
}
