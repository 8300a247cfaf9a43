//! One connection below the router: its timeouts and the checks of its request heads.
//!
//! [`ConnIo`] wraps the socket that hyper reads and writes, and enforces what hyper does not:
//! - **send timeout** (nginx `send_timeout`): a write that makes no progress for this long ends
//!   the connection. Without it a client that requests a large file and never reads keeps its
//!   connection slot, descriptor and file forever (issue 21: 60 such sockets with
//!   `--max-connections 20` made `/healthz` time out). Only the time between two successful
//!   writes counts, so a slow but steady reader is not cut off.
//! - **keep-alive timeout** (nginx `keepalive_timeout`): an idle connection (no request in
//!   progress, no byte of a next one) is closed after this long.
//! - **header timeout** (nginx `client_header_timeout`): a request head must arrive within this
//!   time from its first byte (from the accept, for a connection's first request); else 408.
//!   hyper's own header timer is off, since it starts when a connection goes idle and so would
//!   cap the keep-alive timeout.
//! - **request-head checks**, before hyper sees the bytes: a request line over the URL limit is
//!   414, a head over the header limit 431, a head that does not parse (or an HTTP/1.1 request
//!   without exactly one `Host`, RFC 9112 section 3.2, or with an ambiguous body length,
//!   section 6) 400. hyper would answer the size cases
//!   with 431 and the others with 200 or an empty 400; these answers carry the JSON error body
//!   of every other error, and every rejection is counted in `/metrics`.
//!
//! Whether a request is in progress comes from [`ConnService`], which marks the connection
//! busy from the request's dispatch until its response body is done or dropped.

use crate::metrics::{Metrics, Rejection, Route};
use axum::body::Body;
use axum::Router;
use bytes::Bytes;
use http_body::{Frame, SizeHint};
use std::convert::Infallible;
use std::future::Future;
use std::io;
use std::pin::Pin;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::time::{Instant, Sleep};

/// Most headers in a request head (hyper's limit too).
const MAX_HEADERS: usize = 100;
/// After a rejection is sent, unread request bytes are drained for at most this long before
/// the socket is closed, so the close does not reset the connection (and destroy the answer)
/// while the client is still sending (nginx's lingering close).
const LINGER: Duration = Duration::from_secs(2);
/// ... and at most this many bytes.
const LINGER_BYTES: usize = 1 << 20;

/// The limits of every connection of one server.
#[derive(Debug, Clone)]
pub(crate) struct Limits {
    pub header_timeout: Duration,
    pub keepalive_timeout: Duration,
    pub send_timeout: Duration,
    pub max_head_bytes: usize,
    pub max_line_bytes: usize,
}

/// Requests of one connection between dispatch and the end of their response body, and the
/// connection's reader to wake when that drops to 0 (its read deadline then starts).
#[derive(Default)]
pub(crate) struct Busy {
    count: AtomicUsize,
    idle: futures_util::task::AtomicWaker,
}

/// Holds the connection busy while alive.
struct BusyGuard(Arc<Busy>);

impl BusyGuard {
    fn new(b: &Arc<Busy>) -> Self {
        b.count.fetch_add(1, Ordering::Relaxed);
        BusyGuard(Arc::clone(b))
    }
}

impl Drop for BusyGuard {
    fn drop(&mut self) {
        if self.0.count.fetch_sub(1, Ordering::AcqRel) == 1 {
            self.0.idle.wake();
        }
    }
}

/// The hyper service of one connection: the router, with the connection marked busy until the
/// response body ends.
#[derive(Clone)]
pub(crate) struct ConnService {
    pub app: Router,
    pub busy: Arc<Busy>,
}

impl hyper::service::Service<http::Request<hyper::body::Incoming>> for ConnService {
    type Response = http::Response<TrackedBody>;
    type Error = Infallible;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, Infallible>> + Send>>;

    fn call(&self, req: http::Request<hyper::body::Incoming>) -> Self::Future {
        let guard = BusyGuard::new(&self.busy);
        // A Router is always ready (axum documents `poll_ready` as always `Ready`).
        let fut = tower::Service::call(&mut self.app.clone(), req);
        Box::pin(async move {
            let res = fut.await?;
            Ok(res.map(|inner| TrackedBody { inner, _guard: guard }))
        })
    }
}

/// A response body that keeps its connection busy until it is done or dropped.
pub(crate) struct TrackedBody {
    inner: Body,
    _guard: BusyGuard,
}

impl http_body::Body for TrackedBody {
    type Data = Bytes;
    type Error = axum::Error;

    fn poll_frame(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Result<Frame<Bytes>, axum::Error>>> {
        Pin::new(&mut self.inner).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}

/// Which read deadline runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// A request head is awaited (its first byte came, or it is the connection's first).
    Header,
    /// Between requests.
    Idle,
}

/// A rejection being sent, then the lingering close.
struct Rejecting {
    out: Vec<u8>,
    sent: usize,
    shut: bool,
    linger: Option<Pin<Box<Sleep>>>,
    drained: usize,
}

/// The socket as hyper sees it (see the module doc).
pub(crate) struct ConnIo<T> {
    io: T,
    limits: Arc<Limits>,
    busy: Arc<Busy>,
    metrics: Option<Arc<Metrics>>,
    scan: HeadScan,
    /// A whole request head has been seen (later heads wait under the keep-alive timeout).
    seen_request: bool,
    read_phase: Option<Phase>,
    read_timer: Option<Pin<Box<Sleep>>>,
    write_armed: bool,
    write_timer: Option<Pin<Box<Sleep>>>,
    rejecting: Option<Rejecting>,
}

impl<T> ConnIo<T> {
    pub(crate) fn new(io: T, limits: Arc<Limits>, busy: Arc<Busy>, metrics: Option<Arc<Metrics>>) -> Self {
        ConnIo {
            io,
            limits,
            busy,
            metrics,
            scan: HeadScan::default(),
            seen_request: false,
            read_phase: None,
            read_timer: None,
            write_armed: false,
            write_timer: None,
            rejecting: None,
        }
    }

    fn busy(&self) -> bool {
        self.busy.count.load(Ordering::Acquire) > 0
    }

    fn count(&self, r: Rejection) {
        if let Some(m) = &self.metrics {
            m.reject(r);
            if let Some(status) = r.status() {
                m.observe(Route::Other, status, 0.0);
            }
        }
    }

    /// Starts answering `r` (counted): the JSON error if no response is in progress (else the
    /// connection just ends: the answer would interleave with that response).
    fn reject(&mut self, r: Rejection) {
        self.count(r);
        let out = if self.busy() { Vec::new() } else { r.response() };
        self.rejecting = Some(Rejecting { out, sent: 0, shut: false, linger: None, drained: 0 });
    }
}

/// Arms `timer` to fire `after` from now (allocated once per connection, then reset).
fn arm(timer: &mut Option<Pin<Box<Sleep>>>, after: Duration) {
    let at = Instant::now() + after;
    match timer {
        Some(t) => t.as_mut().reset(at),
        None => *timer = Some(Box::pin(tokio::time::sleep_until(at))),
    }
}

fn fired(timer: &mut Option<Pin<Box<Sleep>>>, cx: &mut Context<'_>) -> bool {
    timer.as_mut().is_some_and(|t| t.as_mut().poll(cx).is_ready())
}

impl<T: AsyncRead + AsyncWrite + Unpin> ConnIo<T> {
    /// The send timeout around one write-side poll.
    fn timed<R>(&mut self, cx: &mut Context<'_>, r: Poll<io::Result<R>>) -> Poll<io::Result<R>> {
        match r {
            Poll::Pending => {
                if !self.write_armed {
                    self.write_armed = true;
                    arm(&mut self.write_timer, self.limits.send_timeout);
                }
                if fired(&mut self.write_timer, cx) {
                    self.count(Rejection::SendTimeout);
                    return Poll::Ready(Err(io::Error::new(io::ErrorKind::TimedOut, "send timeout: the client read nothing")));
                }
                Poll::Pending
            }
            ready => {
                self.write_armed = false;
                ready
            }
        }
    }

    /// Sends the rejection, shuts the write side, drains what the client still sends (bounded),
    /// then fails the read so hyper drops the connection without answering itself.
    fn poll_rejecting(&mut self, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let aborted = || Poll::Ready(Err(io::Error::new(io::ErrorKind::ConnectionAborted, "request rejected")));
        loop {
            let Some(rj) = self.rejecting.as_mut() else { return aborted() };
            if rj.sent < rj.out.len() {
                let r = Pin::new(&mut self.io).poll_write(cx, &rj.out[rj.sent..]);
                match self.timed(cx, r) {
                    Poll::Ready(Ok(0)) | Poll::Ready(Err(_)) => return aborted(),
                    Poll::Ready(Ok(n)) => {
                        if let Some(rj) = self.rejecting.as_mut() {
                            rj.sent += n;
                        }
                        continue;
                    }
                    Poll::Pending => return Poll::Pending,
                }
            }
            if !rj.shut {
                let r = Pin::new(&mut self.io).poll_shutdown(cx);
                match self.timed(cx, r) {
                    Poll::Ready(Ok(())) => {}
                    Poll::Ready(Err(_)) => return aborted(),
                    Poll::Pending => return Poll::Pending,
                }
                let Some(rj) = self.rejecting.as_mut() else { return aborted() };
                rj.shut = true;
                let mut t = None;
                arm(&mut t, LINGER);
                rj.linger = t;
            }
            let Some(rj) = self.rejecting.as_mut() else { return aborted() };
            let mut scratch = [0u8; 4096];
            let mut rb = ReadBuf::new(&mut scratch);
            match Pin::new(&mut self.io).poll_read(cx, &mut rb) {
                Poll::Ready(Ok(())) if !rb.filled().is_empty() && rj.drained < LINGER_BYTES => {
                    rj.drained += rb.filled().len();
                }
                Poll::Pending if !fired(&mut rj.linger, cx) => return Poll::Pending,
                _ => return aborted(),
            }
        }
    }

    /// The read deadline for the current state: none while a request is with the handler or its
    /// response is being sent (the handler has its own timeout, the writes the send timeout).
    fn poll_read_deadline(&mut self, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        // Registered before checking, so a response ending right after is not missed.
        self.busy.idle.register(cx.waker());
        let want = if self.busy() {
            None
        } else if self.scan.in_head() || !self.seen_request {
            Some(Phase::Header)
        } else {
            Some(Phase::Idle)
        };
        if want != self.read_phase {
            self.read_phase = want;
            match want {
                Some(Phase::Header) => arm(&mut self.read_timer, self.limits.header_timeout),
                Some(Phase::Idle) => arm(&mut self.read_timer, self.limits.keepalive_timeout),
                None => {}
            }
        }
        if want.is_none() || !fired(&mut self.read_timer, cx) {
            return Poll::Pending;
        }
        match want {
            Some(Phase::Header) if self.scan.in_head() => {
                self.reject(Rejection::HeaderTimeout);
                self.poll_rejecting(cx)
            }
            Some(Phase::Header) => {
                // Nothing sent at all: close without an answer (nginx does the same).
                self.count(Rejection::HeaderTimeout);
                Poll::Ready(Err(io::Error::new(io::ErrorKind::TimedOut, "no request within the header timeout")))
            }
            _ => {
                if let Some(m) = &self.metrics {
                    m.idle_closed.fetch_add(1, Ordering::Relaxed);
                }
                // End of stream: hyper closes an idle connection quietly.
                Poll::Ready(Ok(()))
            }
        }
    }
}

impl<T: AsyncRead + AsyncWrite + Unpin> AsyncRead for ConnIo<T> {
    fn poll_read(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        if this.rejecting.is_some() {
            return this.poll_rejecting(cx);
        }
        let before = buf.filled().len();
        match Pin::new(&mut this.io).poll_read(cx, buf) {
            Poll::Ready(Ok(())) => {
                let scanned = this.scan.feed(&buf.filled()[before..], &this.limits);
                match scanned {
                    Ok(heads) => {
                        this.seen_request |= heads > 0;
                        Poll::Ready(Ok(()))
                    }
                    Err(r) => {
                        // hyper never sees the rejected bytes.
                        buf.set_filled(before);
                        this.reject(r);
                        this.poll_rejecting(cx)
                    }
                }
            }
            Poll::Ready(Err(e)) => Poll::Ready(Err(e)),
            Poll::Pending => this.poll_read_deadline(cx),
        }
    }
}

impl<T: AsyncRead + AsyncWrite + Unpin> AsyncWrite for ConnIo<T> {
    fn poll_write(self: Pin<&mut Self>, cx: &mut Context<'_>, data: &[u8]) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        if this.rejecting.is_some() {
            return Poll::Ready(Err(io::ErrorKind::BrokenPipe.into()));
        }
        let r = Pin::new(&mut this.io).poll_write(cx, data);
        this.timed(cx, r)
    }

    fn poll_write_vectored(self: Pin<&mut Self>, cx: &mut Context<'_>, bufs: &[io::IoSlice<'_>]) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        if this.rejecting.is_some() {
            return Poll::Ready(Err(io::ErrorKind::BrokenPipe.into()));
        }
        let r = Pin::new(&mut this.io).poll_write_vectored(cx, bufs);
        this.timed(cx, r)
    }

    fn is_write_vectored(&self) -> bool {
        self.io.is_write_vectored()
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        let r = Pin::new(&mut this.io).poll_flush(cx);
        this.timed(cx, r)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        let r = Pin::new(&mut this.io).poll_shutdown(cx);
        this.timed(cx, r)
    }
}

/// Follows request heads through the bytes read: where each ends, how long its request line
/// and the whole head are, and (parsed with httparse when complete) whether it is acceptable.
/// Request bodies (`Content-Length`) are skipped; after a chunked one nothing more is checked
/// (the router answers it with 413 and closes).
#[derive(Default)]
struct HeadScan {
    /// The head so far (at most the head limit).
    head: Vec<u8>,
    /// The request line has ended.
    line_done: bool,
    /// Body bytes still to skip (`u64::MAX`: the rest of the connection).
    skip: u64,
}

impl HeadScan {
    fn in_head(&self) -> bool {
        !self.head.is_empty()
    }

    /// Scans `data`; returns how many heads ended in it.
    fn feed(&mut self, mut data: &[u8], lim: &Limits) -> Result<usize, Rejection> {
        let mut heads = 0;
        while !data.is_empty() {
            if self.skip > 0 {
                let n = usize::try_from(self.skip).unwrap_or(usize::MAX).min(data.len());
                self.skip -= n as u64;
                data = &data[n..];
                continue;
            }
            let b = data[0];
            data = &data[1..];
            // RFC 9112 section 2.2: empty lines before a request line are ignored.
            if self.head.is_empty() && (b == b'\r' || b == b'\n') {
                continue;
            }
            if self.head.len() >= lim.max_head_bytes {
                return Err(if self.line_done { Rejection::HeadersTooLarge } else { Rejection::UriTooLong });
            }
            self.head.push(b);
            if b != b'\n' {
                if !self.line_done && self.head.len() > lim.max_line_bytes {
                    return Err(Rejection::UriTooLong);
                }
                continue;
            }
            self.line_done = true;
            if self.head.ends_with(b"\n\r\n") || self.head.ends_with(b"\n\n") {
                self.skip = check_head(&self.head)?;
                self.head.clear();
                self.line_done = false;
                heads += 1;
            }
        }
        Ok(heads)
    }
}

/// Parses a complete head; returns the body bytes that follow it.
fn check_head(head: &[u8]) -> Result<u64, Rejection> {
    let mut headers = [httparse::EMPTY_HEADER; MAX_HEADERS];
    let mut req = httparse::Request::new(&mut headers);
    match req.parse(head) {
        Ok(httparse::Status::Complete(_)) => {}
        Err(httparse::Error::TooManyHeaders) => return Err(Rejection::HeadersTooLarge),
        _ => return Err(Rejection::Malformed),
    }
    let mut hosts = 0;
    let mut length: Option<u64> = None;
    // Whether there is a Transfer-Encoding, and whether its last coding is chunked.
    let mut chunked: Option<bool> = None;
    for h in req.headers.iter() {
        if h.name.eq_ignore_ascii_case("host") {
            hosts += 1;
        } else if h.name.eq_ignore_ascii_case("transfer-encoding") {
            let last = h.value.rsplit(|&b| b == b',').next().unwrap_or_default();
            chunked = Some(last.trim_ascii().eq_ignore_ascii_case(b"chunked"));
        } else if h.name.eq_ignore_ascii_case("content-length") {
            // RFC 9110 section 8.6: digits only. A list ("5, 5") may be refused, and hyper
            // refuses it (with a bare 400): refused here. Repeated fields must agree.
            let v = h.value.trim_ascii();
            if v.is_empty() || !v.iter().all(u8::is_ascii_digit) {
                return Err(Rejection::Malformed);
            }
            let v = std::str::from_utf8(v).ok().and_then(|v| v.parse().ok()).ok_or(Rejection::Malformed)?;
            if length.is_some_and(|l| l != v) {
                return Err(Rejection::Malformed);
            }
            length = Some(v);
        }
    }
    // RFC 9112 section 3.2: a server MUST answer 400 to an HTTP/1.1 request without a Host
    // field or with more than one.
    if req.version == Some(1) && hosts != 1 {
        return Err(Rejection::Host);
    }
    // RFC 9112 section 6.3: a request body whose length cannot be known (a last coding other
    // than chunked) is a 400; both framings at once are refused too (section 6.1 allows it),
    // since a front end that reads the other one would see a different next request.
    match (chunked, length) {
        (Some(false), _) | (Some(true), Some(_)) => Err(Rejection::Malformed),
        (Some(true), None) => Ok(u64::MAX),
        (None, l) => Ok(l.unwrap_or(0)),
    }
}

impl Rejection {
    /// The answer on the wire: status line, JSON error, `Connection: close`.
    fn response(self) -> Vec<u8> {
        let Some(status) = self.status() else { return Vec::new() };
        let reason = http::StatusCode::from_u16(status).ok().and_then(|s| s.canonical_reason()).unwrap_or("");
        let body = serde_json::json!({ "error": self.message() }).to_string();
        format!(
            "HTTP/1.1 {status} {reason}\r\ncontent-type: application/json\r\ncache-control: no-store\r\n\
             access-control-allow-origin: *\r\nconnection: close\r\ncontent-length: {}\r\ndate: {}\r\n\r\n{body}",
            body.len(),
            http_date(std::time::SystemTime::now())
        )
        .into_bytes()
    }
}

/// IMF-fixdate (RFC 9110 section 5.6.7), e.g. `Sun, 06 Nov 1994 08:49:37 GMT`.
fn http_date(t: std::time::SystemTime) -> String {
    let secs = t.duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's days_from_civil, inverted).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    const WEEKDAYS: [&str; 7] = ["Thu", "Fri", "Sat", "Sun", "Mon", "Tue", "Wed"];
    const MONTHS: [&str; 12] = ["Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec"];
    format!(
        "{}, {day:02} {} {year} {:02}:{:02}:{:02} GMT",
        WEEKDAYS[(days % 7) as usize],
        MONTHS[(month - 1) as usize],
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> Limits {
        Limits {
            header_timeout: Duration::from_secs(1),
            keepalive_timeout: Duration::from_secs(1),
            send_timeout: Duration::from_secs(1),
            max_head_bytes: 1024,
            max_line_bytes: 256,
        }
    }

    #[test]
    fn http_date_is_imf_fixdate() {
        let t = std::time::UNIX_EPOCH + Duration::from_secs(784_111_777);
        assert_eq!(http_date(t), "Sun, 06 Nov 1994 08:49:37 GMT");
        assert_eq!(http_date(std::time::UNIX_EPOCH + Duration::from_secs(951_782_400)), "Tue, 29 Feb 2000 00:00:00 GMT");
    }

    #[test]
    fn heads_split_anywhere_bodies_skipped_limits_enforced() {
        let lim = limits();
        let two = b"GET /a HTTP/1.1\r\nHost: x\r\nContent-Length: 5\r\n\r\nhelloGET /b HTTP/1.1\r\nHost: x\r\n\r\n";
        for cut in 0..two.len() {
            let mut s = HeadScan::default();
            let n = s.feed(&two[..cut], &lim).unwrap() + s.feed(&two[cut..], &lim).unwrap();
            assert_eq!(n, 2, "cut at {cut}");
            assert!(!s.in_head());
        }
        let mut s = HeadScan::default();
        assert_eq!(s.feed(b"\r\nGET / HTTP/1.0\n\n", &lim), Ok(1), "leading empty line, bare LF");
        let long = format!("GET /{} HTTP/1.1\r\n", "a".repeat(300));
        assert_eq!(HeadScan::default().feed(long.as_bytes(), &lim), Err(Rejection::UriTooLong));
        let big = format!("GET / HTTP/1.1\r\nHost: x\r\nX: {}\r\n\r\n", "a".repeat(2000));
        assert_eq!(HeadScan::default().feed(big.as_bytes(), &lim), Err(Rejection::HeadersTooLarge));
        for bad in [&b"GET / HTTP/1.1\r\n\r\n"[..], b"GET / HTTP/1.1\r\nHost: a\r\nHOST: b\r\n\r\n", b"GET / HTTP/1.1\r\nNo colon\r\n\r\n"] {
            assert!(HeadScan::default().feed(bad, &lim).is_err(), "{}", String::from_utf8_lossy(bad));
        }
        let mut s = HeadScan::default();
        assert_eq!(s.feed(b"GET / HTTP/1.1\r\nHost: a\r\nTransfer-Encoding: chunked\r\n\r\n5\r\nhello\r\n0\r\n\r\n", &lim), Ok(1));
    }
}
