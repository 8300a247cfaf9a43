//! Connection-level rules over a real loopback socket (issue 21): the Host header, request
//! heads that are too long, rejections counted in /metrics, HEAD 304, the process-wide
//! connection limit, the send and keep-alive timeouts.

mod common;

use common::*;
use dms_server::{app, AppState, Config, ServeOptions};
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

/// Sends `raw` on a new connection and returns everything the server sends until it closes
/// (or 5 s pass).
fn exchange(addr: SocketAddr, raw: &[u8]) -> String {
    let mut t = TcpStream::connect(addr).unwrap();
    t.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let _ = t.write_all(raw);
    let mut buf = Vec::new();
    let _ = t.read_to_end(&mut buf);
    String::from_utf8_lossy(&buf).into_owned()
}

async fn exchange_async(addr: SocketAddr, raw: Vec<u8>) -> String {
    tokio::task::spawn_blocking(move || exchange(addr, &raw)).await.unwrap()
}

/// The head (status line and header lines, lower-cased names) and the body of one response.
fn split(resp: &str) -> (String, Vec<(String, String)>, String) {
    let (head, body) = resp.split_once("\r\n\r\n").unwrap_or((resp, ""));
    let mut lines = head.split("\r\n");
    let status = lines.next().unwrap_or("").to_owned();
    let headers = lines.filter_map(|l| l.split_once(':')).map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_owned())).collect();
    (status, headers, body.to_owned())
}

fn header<'a>(headers: &'a [(String, String)], name: &str) -> Option<&'a str> {
    headers.iter().find(|(k, _)| k == name).map(|(_, v)| v.as_str())
}

/// A JSON error: the status, `application/json`, `no-store` and an `error` string.
fn assert_json_error(resp: &str, status: u16) {
    let (line, headers, body) = split(resp);
    assert!(line.starts_with(&format!("HTTP/1.1 {status} ")), "{resp}");
    assert_eq!(header(&headers, "content-type"), Some("application/json"), "{resp}");
    assert_eq!(header(&headers, "cache-control"), Some("no-store"), "{resp}");
    let v: serde_json::Value = serde_json::from_str(&body).unwrap_or_else(|e| panic!("{e}: {resp}"));
    assert!(v["error"].is_string(), "{resp}");
}

/// RFC 9112 section 3.2: an HTTP/1.1 request without Host, or with more than one, is 400.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn host_header_rules() {
    let s = start(ServeOptions::default()).await;
    let r = exchange_async(s.addr, b"GET /healthz HTTP/1.1\r\nConnection: close\r\n\r\n".to_vec()).await;
    assert_json_error(&r, 400);
    let r = exchange_async(s.addr, b"GET /healthz HTTP/1.1\r\nHost: a\r\nHost: b\r\nConnection: close\r\n\r\n".to_vec()).await;
    assert_json_error(&r, 400);
    let r = exchange_async(s.addr, b"GET /healthz HTTP/1.1\r\nHost: a\r\nConnection: close\r\n\r\n".to_vec()).await;
    assert!(r.starts_with("HTTP/1.1 200 "), "{r}");
    // HTTP/1.0 has no such rule.
    let r = exchange_async(s.addr, b"GET /healthz HTTP/1.0\r\n\r\n".to_vec()).await;
    assert!(r.starts_with("HTTP/1.0 200 ") || r.starts_with("HTTP/1.1 200 "), "{r}");
}

/// An over-long URL is 414, over-long headers 431, a malformed request 400: each with the JSON
/// error body, each counted in /metrics although no handler saw it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn oversized_and_malformed_heads_get_json_errors_and_are_counted() {
    let s = start(ServeOptions::default()).await;
    let long = format!("GET /v1/sequences/{}/stream HTTP/1.1\r\nHost: x\r\n\r\n", "a".repeat(64 * 1024));
    assert_json_error(&exchange_async(s.addr, long.into_bytes()).await, 414);
    let big = format!("GET /healthz HTTP/1.1\r\nHost: x\r\nX-Big: {}\r\n\r\n", "x".repeat(100 * 1024));
    assert_json_error(&exchange_async(s.addr, big.into_bytes()).await, 431);
    assert_json_error(&exchange_async(s.addr, b"GET /healthz HTTP/1.1\r\nHost: x\r\nBad Header\r\n\r\n".to_vec()).await, 400);
    assert_json_error(&exchange_async(s.addr, b"\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03\r\n\r\n".to_vec()).await, 400);
    let text = s.state.metrics().render(0, 0, 0);
    for line in [
        "dms_http_requests_total{route=\"other\",status=\"414\"} 1",
        "dms_http_requests_total{route=\"other\",status=\"431\"} 1",
        "dms_http_requests_total{route=\"other\",status=\"400\"} 2",
        "dms_http_connection_rejections_total{reason=\"uri_too_long\"} 1",
        "dms_http_connection_rejections_total{reason=\"headers_too_large\"} 1",
        "dms_http_connection_rejections_total{reason=\"malformed\"} 2",
    ] {
        assert!(text.contains(line), "missing {line:?} in\n{text}");
    }
}

/// Heads that parse but whose body framing is ambiguous (RFC 9112 section 6: two different
/// Content-Length values, a Content-Length that is not a number, a Transfer-Encoding whose last
/// coding is not chunked, both framings at once) are a JSON 400 from the connection layer, never
/// hyper's bare one, and nothing after them is read as a next request (request smuggling).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ambiguous_body_framing_is_a_json_400() {
    let s = start(ServeOptions::default()).await;
    let smuggled = "GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n";
    for framing in [
        "Content-Length: 5\r\nContent-Length: 6",
        "Content-Length: 5, 6",
        "Content-Length: 5, 5",
        "Content-Length: +5",
        "Content-Length: 0x5",
        "Transfer-Encoding: gzip",
        "Transfer-Encoding: chunked, gzip",
        "Transfer-Encoding: chunked\r\nContent-Length: 5",
    ] {
        let raw = format!("POST /healthz HTTP/1.1\r\nHost: x\r\n{framing}\r\n\r\n0\r\n\r\n{smuggled}");
        let r = exchange_async(s.addr, raw.into_bytes()).await;
        assert_json_error(&r, 400);
        assert_eq!(r.matches("HTTP/1.1 ").count(), 1, "{framing}: a second answer: {r}");
    }
    // Repeated equal fields are one length (RFC 9110 section 8.6), and chunked alone is fine.
    for framing in ["Content-Length: 2\r\nContent-Length: 2", "Transfer-Encoding: chunked\r\n\r\n2\r\nhi\r\n0"] {
        let raw = format!("POST /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n{framing}\r\n\r\nhi");
        let r = exchange_async(s.addr, raw.into_bytes()).await;
        assert!(!r.starts_with("HTTP/1.1 400 "), "{framing}: {r}");
    }
}

/// A request whose head never completes is cut off and counted.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn header_timeouts_are_counted() {
    let s = start(ServeOptions { header_timeout: Duration::from_millis(200), ..Default::default() }).await;
    let r = exchange_async(s.addr, b"GET /healthz HTTP/1.1\r\nHost: x\r\n".to_vec()).await;
    assert!(r.is_empty() || r.starts_with("HTTP/1.1 408 "), "{r}");
    let t0 = Instant::now();
    loop {
        let text = s.state.metrics().render(0, 0, 0);
        if text.contains("dms_http_connection_rejections_total{reason=\"header_timeout\"} 1") {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(3), "header timeout not counted:\n{text}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// HEAD with a matching If-None-Match gets the same 304 headers as GET: no Content-Length.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn head_304_has_the_headers_of_get_304() {
    let s = start(ServeOptions::default()).await;
    let r = exchange_async(s.addr, b"GET /v1/sequences/cyl/stream HTTP/1.1\r\nHost: x\r\nRange: bytes=0-0\r\nConnection: close\r\n\r\n".to_vec()).await;
    let (_, headers, _) = split(&r);
    let tag = header(&headers, "etag").unwrap().to_owned();
    let addr = s.addr;
    let names = move |method: &str| {
        let r = exchange(addr, format!("{method} /v1/sequences/cyl/stream HTTP/1.1\r\nHost: x\r\nIf-None-Match: {tag}\r\nConnection: close\r\n\r\n").as_bytes());
        let (line, headers, body) = split(&r);
        assert!(line.starts_with("HTTP/1.1 304 "), "{r}");
        assert!(body.is_empty(), "{r}");
        let mut names: Vec<String> = headers.into_iter().map(|(k, _)| k).filter(|k| k != "date").collect();
        names.sort();
        names
    };
    let (get, head) = tokio::task::spawn_blocking(move || (names("GET"), names("HEAD"))).await.unwrap();
    assert!(!head.contains(&"content-length".to_owned()), "{head:?}");
    assert_eq!(get, head);
}

/// `--max-connections` is one limit for the process, whatever the number of worker threads.
#[test]
fn max_connections_is_process_wide() {
    let dir = root();
    let state = AppState::dir(dir.path(), Config::default()).unwrap();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let (addr_tx, addr_rx) = std::sync::mpsc::channel();
    let opts = ServeOptions { max_connections: 3, ..Default::default() };
    let server = std::thread::spawn(move || {
        let addr: SocketAddr = "127.0.0.1:0".parse().unwrap();
        dms_server::run_per_core(addr, app(state), 4, &opts, async move { stop_rx.await.ok().unwrap_or(()) }, move |a| addr_tx.send(a).unwrap())
    });
    let addr = addr_rx.recv_timeout(Duration::from_secs(10)).unwrap();
    // Keep-alive connections, each proven accepted by one answered request: all ask at once,
    // and those served answer before a shared deadline.
    let answered = |t: &mut TcpStream, deadline: Instant| -> bool {
        let mut buf = [0u8; 512];
        let mut got = Vec::new();
        while !got.ends_with(b"ok\n") {
            let left = deadline.saturating_duration_since(Instant::now()).max(Duration::from_millis(1));
            t.set_read_timeout(Some(left)).unwrap();
            match t.read(&mut buf) {
                Ok(0) | Err(_) => return false,
                Ok(n) => got.extend_from_slice(&buf[..n]),
            }
        }
        true
    };
    let health = b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n";
    let mut open: Vec<TcpStream> = (0..8).map(|_| TcpStream::connect(addr).unwrap()).collect();
    for t in &mut open {
        t.write_all(health).unwrap();
    }
    let deadline = Instant::now() + Duration::from_secs(1);
    let served = open.iter_mut().map(|t| answered(t, deadline)).filter(|&ok| ok).count();
    assert_eq!(served, 3, "3 connections served at once with --max-connections 3 and 4 threads");
    // Slots free when connections close.
    drop(open);
    let mut t = TcpStream::connect(addr).unwrap();
    t.write_all(health).unwrap();
    assert!(answered(&mut t, Instant::now() + Duration::from_secs(5)), "served after others closed");
    stop_tx.send(()).unwrap();
    server.join().unwrap().unwrap();
}

/// A loopback connection with a small receive buffer (set before connecting, so the window
/// stays small): a client that never reads stalls the server's writes quickly.
fn small_window_client(addr: SocketAddr) -> TcpStream {
    use rustix::net::{connect, socket, sockopt, AddressFamily, SocketType};
    let fd = socket(AddressFamily::INET, SocketType::STREAM, None).unwrap();
    sockopt::set_socket_recv_buffer_size(&fd, 4096).unwrap();
    connect(&fd, &addr).unwrap();
    TcpStream::from(fd)
}

/// Issue 21: clients that request a large file and never read must not keep their connections:
/// with `--max-connections 4`, four of them would otherwise lock out everyone. The send timeout
/// closes them, and /healthz answers.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn clients_that_never_read_are_cut_off_by_the_send_timeout() {
    let send_timeout = Duration::from_millis(400);
    let s = start(ServeOptions { send_timeout, max_connections: 4, ..Default::default() }).await;
    let addr = s.addr;
    // Forty pipelined requests for the large file: megabytes that no socket buffer holds.
    let pipelined = "GET /v1/sequences/big/stream HTTP/1.1\r\nHost: x\r\n\r\n".repeat(40);
    let total = 40 * large().len();
    let stalled: Vec<TcpStream> = (0..4)
        .map(|_| {
            let mut t = small_window_client(addr);
            t.write_all(pipelined.as_bytes()).unwrap();
            t
        })
        .collect();
    let t0 = Instant::now();
    let health = tokio::task::spawn_blocking(move || {
        // Bounded: 10 s at most.
        loop {
            let r = exchange(addr, b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n");
            if r.starts_with("HTTP/1.1 200 ") || t0.elapsed() > Duration::from_secs(10) {
                return (r, t0.elapsed());
            }
        }
    })
    .await
    .unwrap();
    assert!(health.0.starts_with("HTTP/1.1 200 "), "/healthz not served within {:?}: {:?}", health.1, health.0);
    assert!(health.1 >= send_timeout.mul_f32(0.8), "served before any slot could free ({:?})", health.1);
    // Every stalled connection times out (reading one before would let it progress again).
    let timeouts = || s.state.metrics().rejections(dms_server::metrics::Rejection::SendTimeout);
    while timeouts() < 4 && t0.elapsed() < Duration::from_secs(10) {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(timeouts(), 4, "each stalled connection hit the send timeout");
    // They were closed: reading now gets what was buffered, then the end.
    for mut t in stalled {
        t.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut got = 0usize;
        let mut buf = vec![0u8; 64 * 1024];
        loop {
            match t.read(&mut buf) {
                Ok(0) | Err(_) => break,
                Ok(n) => got += n,
            }
        }
        eprintln!("stalled connection: {got} of {total} bytes arrived");
        assert!(got < total / 2, "the connection was still served: {got} of {total} bytes");
    }
    let t1 = Instant::now();
    while s.state.metrics().connections() > 0 && t1.elapsed() < Duration::from_secs(3) {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(s.state.metrics().connections(), 0, "every connection closed and counted");
}

/// An idle keep-alive connection is closed after the keep-alive timeout, not before; one that
/// keeps asking stays open.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_keepalive_connections_are_closed() {
    let keepalive = Duration::from_millis(300);
    let s = start(ServeOptions { keepalive_timeout: keepalive, ..Default::default() }).await;
    let addr = s.addr;
    let (kept, closed_after) = tokio::task::spawn_blocking(move || {
        let mut t = TcpStream::connect(addr).unwrap();
        t.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut buf = [0u8; 4096];
        // Requests 100 ms apart keep it open past the timeout.
        for _ in 0..6 {
            t.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
            let mut got = Vec::new();
            while !got.ends_with(b"ok\n") {
                let n = t.read(&mut buf).unwrap();
                assert!(n > 0, "closed while in use");
                got.extend_from_slice(&buf[..n]);
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let t0 = Instant::now();
        let end = t.read(&mut buf);
        (matches!(end, Ok(0)), t0.elapsed())
    })
    .await
    .unwrap();
    assert!(kept, "closed with an end of stream");
    assert!(closed_after < Duration::from_secs(2), "idle connection kept {closed_after:?}");
    assert!(s.state.metrics().render(0, 0, 0).contains("dms_http_connections_idle_closed_total 1"));
}
