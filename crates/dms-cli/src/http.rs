//! The HTTP side of `dms fetch`: byte-range GETs through a small blocking client (ureq).
//!
//! - One request asks for one range (`bytes=a-b`) or several (`bytes=a-b,c-d`, answered as
//!   `multipart/byteranges`, RFC 9110 section 14.6). Whatever comes back is clipped to what was
//!   asked; bytes outside it (a server that coalesces ranges, or sends the whole file) are kept
//!   in a cache and served from there when asked for later, never fed unasked.
//! - A `200` to a range request means the server ignores Range (section 14.2): the body is the
//!   whole file, read once and then served from the cache. A server that answers a multi-range
//!   request with fewer parts than asked is asked one range at a time from then on.
//! - Transient failures (connection refused or reset, timeouts, 5xx, 408, 429, a body cut
//!   short) are retried with exponential backoff. A cut body keeps the bytes that arrived, so the
//!   next request asks only for the rest. Anything else (404, 416, ...) is fatal.

use dms_core::byteranges::{self, multipart_boundary, parse_content_range};
use dms_core::sparse::{RangeSet, SparseBytes};
use std::io::Read;
use std::ops::Range;
use std::time::Duration;

/// Bytes found at a file offset.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Part {
    pub offset: u64,
    pub bytes: Vec<u8>,
}

impl Part {
    pub fn range(&self) -> Range<u64> {
        self.offset..self.offset + self.bytes.len() as u64
    }
}

/// Why a request failed.
#[derive(Debug)]
pub enum HttpError {
    /// Worth retrying: the network, a timeout, a 5xx.
    Transient(String),
    /// Retrying cannot help: a 4xx, a malformed reply, a body that is not a `.dms` stream.
    Fatal(String),
}

impl std::fmt::Display for HttpError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            HttpError::Transient(m) | HttpError::Fatal(m) => f.write_str(m),
        }
    }
}

/// Retry settings: `attempts` tries without progress, waiting `base * 2^i` (at most `max`).
#[derive(Debug, Clone, Copy)]
pub struct Retry {
    pub attempts: u32,
    pub base: Duration,
    pub max: Duration,
}

/// What happened on the wire so far.
#[derive(Debug, Default, Clone, Copy)]
pub struct Stats {
    pub requests: u64,
    pub wire_bytes: u64,
    pub retries: u64,
    /// The server answered a range request with the whole file.
    pub ignored_range: bool,
    /// Whether the server sent a multipart reply to a multi-range request (None: never asked).
    pub multipart: Option<bool>,
}

/// Most ranges in one request: far below common server caps (dms-server takes 1024), and it
/// keeps the `Range` header a few kilobytes long.
const MAX_RANGES_PER_REQUEST: usize = 64;

/// A remote file read by byte range.
pub struct Source {
    agent: ureq::Agent,
    pub url: String,
    retry: Retry,
    cache: Sparse,
    single_only: bool,
    pub stats: Stats,
    /// Called before each retry wait, with the message (for progress output).
    pub on_retry: Box<dyn FnMut(&str)>,
}

/// The first answer from the URL the user gave.
pub enum Opened {
    /// A `.dms` stream: the parts of the range asked for that arrived.
    Stream(Vec<Part>),
    /// A dms-server manifest (JSON): the stream URL it names, resolved against the manifest's.
    Manifest(String),
}

impl Source {
    pub fn new(url: &str, retry: Retry, timeout: Duration) -> Self {
        let config = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .timeout_connect(Some(timeout.min(Duration::from_secs(10))))
            .timeout_recv_response(Some(timeout))
            .timeout_per_read(Some(timeout))
            .max_redirects(5)
            .build();
        Source {
            agent: ureq::Agent::new_with_config(config),
            url: url.to_owned(),
            retry,
            cache: Sparse::default(),
            single_only: false,
            stats: Stats::default(),
            on_retry: Box::new(|_| {}),
        }
    }

    /// Asks the URL for `range`. A JSON answer is taken for a dms-server manifest.
    ///
    /// # Errors
    /// As [`Source::fetch`]; a JSON body without a `stream` field is fatal.
    pub fn open(&mut self, range: Range<u64>) -> Result<Opened, HttpError> {
        let mut tries = 0;
        loop {
            match self.request(std::slice::from_ref(&range)) {
                Ok(Reply::Json(body)) => {
                    let v: serde_json::Value = serde_json::from_slice(&body)
                        .map_err(|e| HttpError::Fatal(format!("{}: JSON that does not parse: {e}", self.url)))?;
                    let stream = v.get("stream").and_then(|s| s.as_str()).ok_or_else(|| {
                        HttpError::Fatal(format!("{}: JSON without a \"stream\" field (not a dms-server manifest)", self.url))
                    })?;
                    return Ok(Opened::Manifest(resolve(&self.url, stream)));
                }
                Ok(Reply::Data { parts, cut }) => {
                    let got = self.take(&parts, std::slice::from_ref(&range));
                    if !got.is_empty() || !cut {
                        return Ok(Opened::Stream(got));
                    }
                    self.backoff(&mut tries, "reply cut before any byte arrived")?;
                }
                Err(HttpError::Transient(m)) => self.backoff(&mut tries, &m)?,
                Err(e) => return Err(e),
            }
        }
    }

    /// Fetches `ranges` (sorted, disjoint, non-empty): from the cache where it has them, else in
    /// as few requests as the server allows. Returns the parts that arrived, each inside an asked
    /// range; it may be less than asked (a cut body), never nothing unless retries ran out.
    ///
    /// # Errors
    /// A fatal reply, or transient failures without progress `retry.attempts` times in a row.
    pub fn fetch(&mut self, ranges: &[Range<u64>]) -> Result<Vec<Part>, HttpError> {
        let mut out = self.cache.take_covered(ranges);
        let missing = out.iter().map(Part::range).collect::<RangeSet>().missing(ranges);
        if missing.is_empty() {
            return Ok(out);
        }
        let batch = if self.single_only { 1 } else { MAX_RANGES_PER_REQUEST };
        let mut tries = 0;
        for group in missing.chunks(batch) {
            loop {
                match self.request(group) {
                    Ok(Reply::Data { parts, cut }) => {
                        if group.len() > 1 {
                            let multipart = parts.len() > 1;
                            self.stats.multipart.get_or_insert(multipart);
                            if !multipart && !self.stats.ignored_range {
                                self.single_only = true;
                            }
                        }
                        let got = self.take(&parts, group);
                        if got.is_empty() {
                            let why = if cut { "reply cut before any asked byte arrived" } else { "reply without any asked byte" };
                            self.backoff(&mut tries, why)?;
                            continue;
                        }
                        out.extend(got);
                        tries = 0;
                        break;
                    }
                    Ok(Reply::Json(_)) => {
                        return Err(HttpError::Fatal(format!("{}: JSON where a .dms stream was expected", self.url)))
                    }
                    Err(HttpError::Transient(m)) => {
                        if !out.is_empty() {
                            // Progress so far goes back to the caller, which asks again for the rest.
                            (self.on_retry)(&m);
                            self.stats.retries += 1;
                            return Ok(out);
                        }
                        self.backoff(&mut tries, &m)?;
                    }
                    Err(e) => return Err(e),
                }
            }
            if self.single_only && group.len() > 1 {
                // Found out mid-way: the rest goes one range at a time, on the caller's next call.
                break;
            }
        }
        out.sort_by_key(|p| p.offset);
        Ok(out)
    }

    /// Keeps bytes received but not wanted yet, for a later [`Source::fetch`].
    pub fn stash(&mut self, p: &Part) {
        self.cache.insert(p.offset, &p.bytes);
    }

    /// Puts everything that arrived in the cache, then takes out the asked part of it.
    fn take(&mut self, parts: &[Part], asked: &[Range<u64>]) -> Vec<Part> {
        for p in parts {
            self.cache.insert(p.offset, &p.bytes);
        }
        self.cache.take_covered(asked)
    }

    fn backoff(&mut self, tries: &mut u32, why: &str) -> Result<(), HttpError> {
        // Errors already name the URL; the message names it once.
        let prefix = format!("{}: ", self.url);
        let why = why.strip_prefix(&prefix).unwrap_or(why);
        *tries += 1;
        if *tries >= self.retry.attempts.max(1) {
            return Err(HttpError::Transient(format!("{}: {why} (gave up after {} tries)", self.url, *tries)));
        }
        let wait = self.retry.base.saturating_mul(1 << (*tries - 1).min(16)).min(self.retry.max);
        (self.on_retry)(&format!("{why}; retrying in {:.1} s", wait.as_secs_f64()));
        self.stats.retries += 1;
        std::thread::sleep(wait);
        Ok(())
    }

    /// One GET with a Range header for `ranges`.
    fn request(&mut self, ranges: &[Range<u64>]) -> Result<Reply, HttpError> {
        let spec: Vec<String> = ranges.iter().map(|r| format!("{}-{}", r.start, r.end - 1)).collect();
        let header = format!("bytes={}", spec.join(","));
        self.stats.requests += 1;
        let res = self.agent.get(&self.url).header("Range", &header).call().map_err(|e| classify(&self.url, e))?;
        let status = res.status().as_u16();
        let text = |name: &str| res.headers().get(name).and_then(|v| v.to_str().ok()).map(str::to_owned);
        let content_type = text("content-type").unwrap_or_default();
        let content_range = text("content-range");
        let asked: u64 = ranges.iter().map(|r| r.end - r.start).sum();
        let (_, body) = res.into_parts();
        match status {
            206 => {
                let (bytes, cut) = read_body(body, asked + 1024 * ranges.len() as u64 + 65536, &mut self.stats);
                if let Some(boundary) = multipart_boundary(&content_type) {
                    let m = byteranges::parse_multipart(&bytes, &boundary)
                        .map_err(|m| HttpError::Fatal(format!("{}: malformed multipart reply: {m}", self.url)))?;
                    let parts = m.parts.into_iter().map(|p| Part { offset: p.range.start, bytes: p.data }).collect();
                    Ok(Reply::Data { parts, cut: cut || m.cut })
                } else {
                    let cr = content_range.ok_or_else(|| HttpError::Fatal(format!("{}: 206 without Content-Range", self.url)))?;
                    let (r, _) = parse_content_range(&cr)
                        .ok_or_else(|| HttpError::Fatal(format!("{}: bad Content-Range {cr:?}", self.url)))?;
                    let short = (bytes.len() as u64) < r.end - r.start;
                    let mut bytes = bytes;
                    bytes.truncate(usize::try_from(r.end - r.start).unwrap_or(usize::MAX));
                    Ok(Reply::Data { parts: vec![Part { offset: r.start, bytes }], cut: cut || short })
                }
            }
            200 => {
                let json = content_type.starts_with("application/json");
                let (bytes, cut) = read_body(body, if json { 64 << 20 } else { 1 << 34 }, &mut self.stats);
                if json {
                    if cut {
                        return Err(HttpError::Transient(format!("{}: manifest cut short", self.url)));
                    }
                    return Ok(Reply::Json(bytes));
                }
                self.stats.ignored_range = true;
                Ok(Reply::Data { parts: vec![Part { offset: 0, bytes }], cut })
            }
            408 | 425 | 429 | 500..=599 => Err(HttpError::Transient(format!("{}: HTTP {status}", self.url))),
            _ => Err(HttpError::Fatal(format!("{}: HTTP {status} for Range: {}", self.url, abbreviate(&header)))),
        }
    }
}

enum Reply {
    Data { parts: Vec<Part>, cut: bool },
    Json(Vec<u8>),
}

fn abbreviate(s: &str) -> String {
    if s.len() > 80 {
        format!("{}...", &s[..s.char_indices().nth(77).map_or(s.len(), |(i, _)| i)])
    } else {
        s.to_owned()
    }
}

fn classify(url: &str, e: ureq::Error) -> HttpError {
    match e {
        ureq::Error::BadUri(m) => HttpError::Fatal(format!("{url}: bad URL: {m}")),
        ureq::Error::Http(m) => HttpError::Fatal(format!("{url}: {m}")),
        ureq::Error::TooManyRedirects | ureq::Error::RedirectFailed => HttpError::Fatal(format!("{url}: {e}")),
        ureq::Error::Protocol(m) => HttpError::Transient(format!("{url}: protocol error: {m}")),
        e => HttpError::Transient(format!("{url}: {e}")),
    }
}

/// Reads a body to its end or to the first error, keeping what arrived. `cut` is true when the
/// body ended early (the connection dropped, a timeout, more than `limit` bytes).
fn read_body(body: ureq::Body, limit: u64, stats: &mut Stats) -> (Vec<u8>, bool) {
    let mut reader = body.into_reader();
    let mut out = Vec::new();
    let mut buf = vec![0u8; 64 * 1024];
    loop {
        match reader.read(&mut buf) {
            Ok(0) => return (out, false),
            Ok(n) => {
                stats.wire_bytes += n as u64;
                out.extend_from_slice(&buf[..n]);
                if out.len() as u64 > limit {
                    return (out, true);
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(_) => return (out, true),
        }
    }
}

/// `reference` resolved against `base` (absolute URL, absolute path, or relative path).
pub fn resolve(base: &str, reference: &str) -> String {
    if reference.contains("://") {
        return reference.to_owned();
    }
    let scheme_end = base.find("://").map_or(0, |i| i + 3);
    let origin_end = base[scheme_end..].find('/').map_or(base.len(), |i| i + scheme_end);
    if reference.starts_with('/') {
        return format!("{}{reference}", &base[..origin_end]);
    }
    let path = base.split(['?', '#']).next().unwrap_or(base);
    let dir_end = path.rfind('/').filter(|&i| i >= origin_end).map_or(path.len(), |i| i + 1);
    let dir = &path[..dir_end];
    if dir.ends_with('/') {
        format!("{dir}{reference}")
    } else {
        format!("{dir}/{reference}")
    }
}

/// Bytes at offsets, as disjoint segments (later inserts win where they overlap): dms-core's
/// [`SparseBytes`], with removal by parts.
#[derive(Default)]
pub struct Sparse(SparseBytes);

impl Sparse {
    pub fn insert(&mut self, start: u64, bytes: &[u8]) {
        self.0.insert(start, bytes);
    }

    /// Takes out every stored byte inside `ranges` (sorted, disjoint), as parts.
    pub fn take_covered(&mut self, ranges: &[Range<u64>]) -> Vec<Part> {
        let out = self.copy_covered(ranges);
        for p in &out {
            self.0.remove(p.range());
        }
        out
    }

    /// Copies out every stored byte inside `ranges`, as parts.
    pub fn copy_covered(&self, ranges: &[Range<u64>]) -> Vec<Part> {
        self.0.covered(ranges).into_iter().map(|(offset, bytes)| Part { offset, bytes }).collect()
    }

    /// The stored segments, as ranges.
    #[cfg(test)]
    pub fn ranges(&self) -> Vec<Range<u64>> {
        self.0.ranges()
    }

    #[cfg(test)]
    pub fn remove(&mut self, r: Range<u64>) {
        self.0.remove(r);
    }
}

#[cfg(test)]
#[allow(clippy::single_range_in_vec_init)] // ranges of bytes, not lists of integers
mod tests {
    use super::*;

    #[test]
    fn urls_resolve() {
        assert_eq!(resolve("http://h:1/v1/sequences/a", "/v1/sequences/a/stream?v=x"), "http://h:1/v1/sequences/a/stream?v=x");
        assert_eq!(resolve("http://h/d/m.json", "f.dms"), "http://h/d/f.dms");
        assert_eq!(resolve("http://h", "f.dms"), "http://h/f.dms");
        assert_eq!(resolve("http://h/x", "https://o/y"), "https://o/y");
    }

    #[test]
    fn sparse_by_parts() {
        let mut s = Sparse::default();
        s.insert(10, b"abcd");
        s.insert(14, b"ef");
        s.insert(0, b"01");
        assert_eq!(s.ranges(), vec![0..2, 10..16]);
        assert_eq!(s.copy_covered(&[1..12]), vec![Part { offset: 1, bytes: b"1".to_vec() }, Part { offset: 10, bytes: b"ab".to_vec() }]);
        s.remove(11..13);
        assert_eq!(s.ranges(), vec![0..2, 10..11, 13..16]);
        assert_eq!(s.take_covered(&[0..11]).len(), 2);
        assert_eq!(s.ranges(), vec![13..16]);
    }
}
