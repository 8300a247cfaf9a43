//! Over a real loopback socket: `dms_server::serve` with a hyper client, the `dms-server`
//! binary with SIGTERM, graceful shutdown and the header timeout.

mod common;

use bytes::Bytes;
use common::*;
use dms_server::ServeOptions;
use http_body_util::{BodyExt, Empty};
use hyper::{Method, Request, StatusCode};
use hyper_util::client::legacy::Client;
use hyper_util::rt::TokioExecutor;
use std::io::{BufRead, Read, Write};
use std::time::{Duration, Instant};

type HttpClient = Client<hyper_util::client::legacy::connect::HttpConnector, Empty<Bytes>>;

fn client() -> HttpClient {
    Client::builder(TokioExecutor::new()).build_http()
}

async fn fetch(c: &HttpClient, method: Method, url: &str, headers: &[(&str, &str)]) -> (hyper::http::response::Parts, Vec<u8>) {
    let mut b = Request::builder().method(method).uri(url);
    for (k, v) in headers {
        b = b.header(*k, *v);
    }
    let res = c.request(b.body(Empty::new()).unwrap()).await.expect("request");
    let (parts, body) = res.into_parts();
    (parts, body.collect().await.expect("body").to_bytes().to_vec())
}

fn hv<'a>(p: &'a hyper::http::response::Parts, name: &str) -> Option<&'a str> {
    p.headers.get(name).map(|v| v.to_str().unwrap())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn socket_ranges_conditionals_and_head() {
    let s = start(ServeOptions::default()).await;
    let c = client();
    let url = format!("http://{}/v1/sequences/cyl/stream", s.addr);
    let len = small().len();

    let (p, body) = fetch(&c, Method::GET, &url, &[]).await;
    assert_eq!(p.status, StatusCode::OK);
    assert_eq!(body, small());
    let tag = hv(&p, "etag").unwrap().to_owned();

    let (p, body) = fetch(&c, Method::HEAD, &url, &[]).await;
    assert_eq!(p.status, StatusCode::OK);
    assert_eq!(hv(&p, "content-length"), Some(len.to_string().as_str()), "HEAD keeps Content-Length on the wire");
    assert!(body.is_empty());

    let (p, body) = fetch(&c, Method::GET, &url, &[("range", "bytes=-100")]).await;
    assert_eq!(p.status, StatusCode::PARTIAL_CONTENT);
    assert_eq!(hv(&p, "content-range"), Some(format!("bytes {}-{}/{len}", len - 100, len - 1).as_str()));
    assert_eq!(body, &small()[len - 100..]);

    let (p, body) = fetch(&c, Method::GET, &url, &[("range", "bytes=0-31,100-199,-5")]).await;
    assert_eq!(p.status, StatusCode::PARTIAL_CONTENT);
    let parts = parse_multipart(&body, &boundary(hv(&p, "content-type").unwrap()));
    assert_eq!(parts.len(), 3);
    for part in parts {
        assert_eq!(part.data, &small()[part.range.start as usize..part.range.end as usize]);
    }

    let (p, _) = fetch(&c, Method::GET, &url, &[("range", &format!("bytes={len}-"))]).await;
    assert_eq!(p.status, StatusCode::RANGE_NOT_SATISFIABLE);
    assert_eq!(hv(&p, "content-range"), Some(format!("bytes */{len}").as_str()));

    let (p, body) = fetch(&c, Method::GET, &url, &[("if-none-match", &tag)]).await;
    assert_eq!(p.status, StatusCode::NOT_MODIFIED);
    assert!(body.is_empty());

    let (p, body) = fetch(&c, Method::GET, &url, &[("range", "bytes=0-9"), ("if-range", "\"old\"")]).await;
    assert_eq!(p.status, StatusCode::OK);
    assert_eq!(body, small());
    let (p, body) = fetch(&c, Method::GET, &url, &[("range", "bytes=0-9"), ("if-range", &tag)]).await;
    assert_eq!(p.status, StatusCode::PARTIAL_CONTENT);
    assert_eq!(body, &small()[..10]);

    let (p, _) = fetch(&c, Method::GET, &format!("http://{}/v1/sequences/..%2F..%2Fetc%2Fpasswd/stream", s.addr), &[]).await;
    assert_eq!(p.status, StatusCode::BAD_REQUEST);

    s.stop.unwrap().send(()).unwrap();
    s.done.await.unwrap().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn socket_progressive_client_reconstructs_the_local_decode() {
    let s = start(ServeOptions::default()).await;
    let c = client();
    let base = format!("http://{}", s.addr);
    for (id, bytes, per_request) in [("cyl", small(), 3), ("big", large(), 1)] {
        let (p, body) = fetch(&c, Method::GET, &format!("{base}/v1/sequences/{id}"), &[("accept-encoding", "identity")]).await;
        assert_eq!(p.status, StatusCode::OK);
        let m: serde_json::Value = serde_json::from_slice(&body).unwrap();
        let fetcher = |url: String, range: String| {
            let c = c.clone();
            let url = format!("{base}{url}");
            async move {
                let (p, body) = fetch(&c, Method::GET, &url, &[("range", &range)]).await;
                let ct = hv(&p, "content-type").unwrap_or("").to_owned();
                let cr = hv(&p, "content-range").map(str::to_owned);
                (p.status.as_u16(), ct, cr, body)
            }
        };
        let (frames, _) = progressive(m, fetcher, per_request).await;
        let local = dms_core::decode(bytes, &dms_core::Limits::default()).unwrap();
        assert_eq!(frames, local.positions(), "{id}");
    }
    s.stop.unwrap().send(()).unwrap();
    s.done.await.unwrap().unwrap();
}

/// Shutdown stops accepting, lets the response in flight finish, then `serve` returns.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn socket_graceful_shutdown_finishes_the_response_in_flight() {
    let mut s = start(ServeOptions { grace: Duration::from_secs(5), ..Default::default() }).await;
    let addr = s.addr;
    // A raw client that reads the large body slowly.
    let reader = std::thread::spawn(move || {
        let mut t = std::net::TcpStream::connect(addr).unwrap();
        t.write_all(b"GET /v1/sequences/big/stream HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").unwrap();
        let mut r = std::io::BufReader::with_capacity(1024, t);
        let mut line = String::new();
        let mut len = 0usize;
        loop {
            line.clear();
            r.read_line(&mut line).unwrap();
            if line == "\r\n" {
                break;
            }
            if let Some(v) = line.to_ascii_lowercase().strip_prefix("content-length:") {
                len = v.trim().parse().unwrap();
            }
        }
        let mut body = Vec::new();
        let mut buf = [0u8; 8192];
        loop {
            let n = r.read(&mut buf).unwrap();
            if n == 0 {
                break;
            }
            body.extend_from_slice(&buf[..n]);
            std::thread::sleep(Duration::from_millis(2));
        }
        (len, body)
    });
    tokio::time::sleep(Duration::from_millis(100)).await;
    s.stop.take().unwrap().send(()).unwrap();
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert!(std::net::TcpStream::connect(addr).is_err(), "no new connections after the signal");
    let (len, body) = tokio::task::spawn_blocking(move || reader.join().unwrap()).await.unwrap();
    assert_eq!(len, large().len());
    assert_eq!(body, large(), "the response in flight completed");
    tokio::time::timeout(Duration::from_secs(5), s.done).await.expect("serve returned").unwrap().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn socket_slow_request_headers_are_cut_off() {
    let s = start(ServeOptions { header_timeout: Duration::from_millis(300), ..Default::default() }).await;
    let addr = s.addr;
    let t0 = Instant::now();
    let got = tokio::task::spawn_blocking(move || {
        let mut t = std::net::TcpStream::connect(addr).unwrap();
        t.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        t.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n").unwrap(); // never finished
        let mut buf = Vec::new();
        let _ = t.read_to_end(&mut buf);
        buf
    })
    .await
    .unwrap();
    let waited = t0.elapsed();
    assert!(waited < Duration::from_secs(3), "connection closed after the header timeout ({waited:?})");
    let text = String::from_utf8_lossy(&got);
    assert!(text.is_empty() || text.starts_with("HTTP/1.1 408"), "{text}");
    s.stop.unwrap().send(()).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn socket_oversized_request_headers_are_refused() {
    let s = start(ServeOptions::default()).await;
    let addr = s.addr;
    let got = tokio::task::spawn_blocking(move || {
        let mut t = std::net::TcpStream::connect(addr).unwrap();
        t.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let big = "x".repeat(100 * 1024);
        let _ = t.write_all(format!("GET /healthz HTTP/1.1\r\nHost: x\r\nX-Big: {big}\r\n\r\n").as_bytes());
        let mut buf = Vec::new();
        let _ = t.read_to_end(&mut buf);
        buf
    })
    .await
    .unwrap();
    let text = String::from_utf8_lossy(&got);
    assert!(text.starts_with("HTTP/1.1 431"), "{text}");
    s.stop.unwrap().send(()).unwrap();
}

/// Our child server, killed (by its pid) if the test fails before it exits.
struct KillOnDrop(std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// The binary: `dms-server --root DIR --listen 127.0.0.1:0` serves, and exits 0 on SIGTERM; its
/// log, written to a pipe, has no terminal colour codes.
#[test]
fn binary_serves_and_exits_on_sigterm() {
    let dir = root();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_dms-server"))
        .args(["--root", dir.path().to_str().unwrap(), "--listen", "127.0.0.1:0", "--grace", "2"])
        .env("RUST_LOG", "info")
        .env_remove("NO_COLOR")
        .stderr(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let out = child.stderr.take().unwrap();
    let mut child = KillOnDrop(child);
    let mut lines = std::io::BufReader::new(out).lines();
    let mut log = Vec::new();
    let addr = loop {
        let line = lines.next().expect("server printed its address").unwrap();
        log.push(line.clone());
        if let Some(i) = line.find("http://") {
            break line[i + 7..].split_whitespace().next().unwrap().to_owned();
        }
    };
    let mut t = std::net::TcpStream::connect(&addr).unwrap();
    t.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").unwrap();
    let mut resp = String::new();
    t.read_to_string(&mut resp).unwrap();
    assert!(resp.starts_with("HTTP/1.1 200"), "{resp}");
    assert!(resp.ends_with("ok\n"));
    let st = std::process::Command::new("kill").args(["-TERM", &child.0.id().to_string()]).status().unwrap();
    assert!(st.success());
    let t0 = Instant::now();
    loop {
        if let Some(status) = child.0.try_wait().unwrap() {
            assert!(status.success(), "exit status {status}");
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "server did not stop on SIGTERM");
        std::thread::sleep(Duration::from_millis(50));
    }
    log.extend(lines.map_while(Result::ok));
    assert!(log.len() >= 2, "{log:?}");
    assert!(log.iter().all(|l| !l.contains('\x1b')), "colour codes in a piped log: {log:?}");
}
