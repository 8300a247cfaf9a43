//! Prometheus metrics in the text exposition format (version 0.0.4), kept in atomics: requests
//! by route and status, response body bytes by route (counted as the body is polled, so an
//! aborted download counts what was sent), a latency histogram by route (request to response
//! headers), range requests by outcome, requests in flight and manifest-cache hits. The
//! recording is done by `guard.rs`.

use axum::body::Body;
use bytes::Bytes;
use http_body::{Frame, SizeHint};
use std::fmt::Write as _;
use std::pin::Pin;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};
use std::sync::Arc;
use std::task::{Context, Poll};

/// Route labels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Route {
    List,
    Manifest,
    Stream,
    Health,
    Metrics,
    Other,
}

const ROUTES: [(Route, &str); 6] = [
    (Route::List, "list"),
    (Route::Manifest, "manifest"),
    (Route::Stream, "stream"),
    (Route::Health, "healthz"),
    (Route::Metrics, "metrics"),
    (Route::Other, "other"),
];

impl Route {
    /// Classifies a request path (the router has not matched yet when the outer layer runs).
    pub fn of(path: &str) -> Route {
        match path {
            "/healthz" => Route::Health,
            "/metrics" => Route::Metrics,
            "/v1/sequences" | "/v1/sequences/" => Route::List,
            p => match p.strip_prefix("/v1/sequences/") {
                Some(rest) => match rest.split_once('/') {
                    None => Route::Manifest,
                    Some((_, "stream")) => Route::Stream,
                    Some(_) => Route::Other,
                },
                None => Route::Other,
            },
        }
    }

    fn index(self) -> usize {
        ROUTES.iter().position(|(r, _)| *r == self).unwrap_or(ROUTES.len() - 1)
    }
}

const STATUSES: [u16; 17] = [200, 204, 206, 304, 400, 404, 405, 408, 412, 413, 414, 416, 431, 500, 502, 503, 0];

fn status_index(s: u16) -> usize {
    STATUSES.iter().position(|&x| x == s).unwrap_or(STATUSES.len() - 1)
}

/// What a request with a Range header got.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RangeOutcome {
    Single,
    Multipart,
    Unsatisfiable,
    /// Malformed, unknown unit, too many ranges: ignored, 200.
    Ignored,
    /// If-Range did not match: 200.
    IfRangeFailed,
    /// HEAD, 304 or 412: the range was not evaluated.
    NotEvaluated,
}

const OUTCOMES: [(RangeOutcome, &str); 6] = [
    (RangeOutcome::Single, "single"),
    (RangeOutcome::Multipart, "multipart"),
    (RangeOutcome::Unsatisfiable, "unsatisfiable"),
    (RangeOutcome::Ignored, "ignored"),
    (RangeOutcome::IfRangeFailed, "if_range_failed"),
    (RangeOutcome::NotEvaluated, "not_evaluated"),
];

/// A request or connection refused below the router (`conn.rs`): no handler saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// Request line over the URL limit: 414.
    UriTooLong,
    /// Head over the header limit, or over 100 fields: 431.
    HeadersTooLarge,
    /// A head that does not parse: 400.
    Malformed,
    /// HTTP/1.1 without exactly one Host field: 400.
    Host,
    /// A head not complete within the header timeout: 408 (or a silent close if nothing came).
    HeaderTimeout,
    /// A response write made no progress within the send timeout: the connection is closed.
    SendTimeout,
}

const REJECTIONS: [(Rejection, &str); 6] = [
    (Rejection::UriTooLong, "uri_too_long"),
    (Rejection::HeadersTooLarge, "headers_too_large"),
    (Rejection::Malformed, "malformed"),
    (Rejection::Host, "host"),
    (Rejection::HeaderTimeout, "header_timeout"),
    (Rejection::SendTimeout, "send_timeout"),
];

impl Rejection {
    /// The status answered, if any (a send timeout answers nothing: a response was under way).
    pub fn status(self) -> Option<u16> {
        match self {
            Rejection::UriTooLong => Some(414),
            Rejection::HeadersTooLarge => Some(431),
            Rejection::Malformed | Rejection::Host => Some(400),
            Rejection::HeaderTimeout => Some(408),
            Rejection::SendTimeout => None,
        }
    }

    /// The JSON error message.
    pub fn message(self) -> &'static str {
        match self {
            Rejection::UriTooLong => "request line too long (URL over the limit)",
            Rejection::HeadersTooLarge => "request header fields too large",
            Rejection::Malformed => "malformed request",
            Rejection::Host => "an HTTP/1.1 request needs exactly one Host header field (RFC 9112 section 3.2)",
            Rejection::HeaderTimeout => "request headers not received in time",
            Rejection::SendTimeout => "send timeout",
        }
    }
}

/// Upper bounds of the latency histogram, seconds.
const BUCKETS: [f64; 16] = [0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0];

#[derive(Debug, Default)]
struct PerRoute {
    requests: [AtomicU64; STATUSES.len()],
    bytes: AtomicU64,
    /// Cumulative counts are computed when rendering; these are per bucket (+Inf last).
    buckets: [AtomicU64; BUCKETS.len() + 1],
    sum_ns: AtomicU64,
}

/// The server's counters.
#[derive(Debug, Default)]
pub struct Metrics {
    routes: [PerRoute; ROUTES.len()],
    ranges: [AtomicU64; OUTCOMES.len()],
    pub(crate) in_flight: AtomicI64,
    rejections: [AtomicU64; REJECTIONS.len()],
    /// Connections closed by the keep-alive timeout.
    pub(crate) idle_closed: AtomicU64,
    /// Open connections (all worker threads).
    pub(crate) connections: AtomicI64,
}

impl Metrics {
    pub fn range(&self, o: RangeOutcome) {
        if let Some(i) = OUTCOMES.iter().position(|(x, _)| *x == o) {
            self.ranges[i].fetch_add(1, Ordering::Relaxed);
        }
    }

    pub(crate) fn reject(&self, r: Rejection) {
        if let Some(i) = REJECTIONS.iter().position(|(x, _)| *x == r) {
            self.rejections[i].fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Rejections below the router of kind `r` so far (for tests).
    pub fn rejections(&self, r: Rejection) -> u64 {
        REJECTIONS.iter().position(|(x, _)| *x == r).map_or(0, |i| self.rejections[i].load(Ordering::Relaxed))
    }

    /// Connections open now (for tests).
    pub fn connections(&self) -> i64 {
        self.connections.load(Ordering::Relaxed)
    }

    pub(crate) fn observe(&self, route: Route, status: u16, secs: f64) {
        let r = &self.routes[route.index()];
        r.requests[status_index(status)].fetch_add(1, Ordering::Relaxed);
        let b = BUCKETS.iter().position(|&le| secs <= le).unwrap_or(BUCKETS.len());
        r.buckets[b].fetch_add(1, Ordering::Relaxed);
        r.sum_ns.fetch_add((secs * 1e9) as u64, Ordering::Relaxed);
    }

    /// Requests answered with `status` on `route` so far (for tests).
    pub fn requests(&self, route: Route, status: u16) -> u64 {
        self.routes[route.index()].requests[status_index(status)].load(Ordering::Relaxed)
    }

    /// Body bytes sent on `route` so far (for tests).
    pub fn bytes(&self, route: Route) -> u64 {
        self.routes[route.index()].bytes.load(Ordering::Relaxed)
    }

    /// Renders the text exposition format.
    pub fn render(&self, cache_entries: usize, cache_hits: u64, cache_misses: u64) -> String {
        let mut o = String::with_capacity(8192);
        let _ = writeln!(o, "# HELP dms_http_requests_total HTTP requests answered, by route and status (\"0\": any other status).");
        let _ = writeln!(o, "# TYPE dms_http_requests_total counter");
        for (route, name) in ROUTES {
            for (i, s) in STATUSES.iter().enumerate() {
                let n = self.routes[route.index()].requests[i].load(Ordering::Relaxed);
                if n > 0 {
                    let _ = writeln!(o, "dms_http_requests_total{{route=\"{name}\",status=\"{s}\"}} {n}");
                }
            }
        }
        let _ = writeln!(o, "# HELP dms_http_response_body_bytes_total Response body bytes sent, by route.");
        let _ = writeln!(o, "# TYPE dms_http_response_body_bytes_total counter");
        for (route, name) in ROUTES {
            let n = self.routes[route.index()].bytes.load(Ordering::Relaxed);
            let _ = writeln!(o, "dms_http_response_body_bytes_total{{route=\"{name}\"}} {n}");
        }
        let _ = writeln!(o, "# HELP dms_http_range_requests_total Stream requests with a Range header, by outcome.");
        let _ = writeln!(o, "# TYPE dms_http_range_requests_total counter");
        for (i, (_, name)) in OUTCOMES.iter().enumerate() {
            let _ = writeln!(o, "dms_http_range_requests_total{{outcome=\"{name}\"}} {}", self.ranges[i].load(Ordering::Relaxed));
        }
        let _ = writeln!(o, "# HELP dms_http_request_duration_seconds Time from request to response headers, by route.");
        let _ = writeln!(o, "# TYPE dms_http_request_duration_seconds histogram");
        for (route, name) in ROUTES {
            let r = &self.routes[route.index()];
            let mut cum = 0u64;
            for (i, le) in BUCKETS.iter().enumerate() {
                cum += r.buckets[i].load(Ordering::Relaxed);
                let _ = writeln!(o, "dms_http_request_duration_seconds_bucket{{route=\"{name}\",le=\"{le}\"}} {cum}");
            }
            cum += r.buckets[BUCKETS.len()].load(Ordering::Relaxed);
            let _ = writeln!(o, "dms_http_request_duration_seconds_bucket{{route=\"{name}\",le=\"+Inf\"}} {cum}");
            let sum = r.sum_ns.load(Ordering::Relaxed) as f64 / 1e9;
            let _ = writeln!(o, "dms_http_request_duration_seconds_sum{{route=\"{name}\"}} {sum}");
            let _ = writeln!(o, "dms_http_request_duration_seconds_count{{route=\"{name}\"}} {cum}");
        }
        let _ = writeln!(o, "# HELP dms_http_requests_in_flight Requests whose response headers are not sent yet.");
        let _ = writeln!(o, "# TYPE dms_http_requests_in_flight gauge");
        let _ = writeln!(o, "dms_http_requests_in_flight {}", self.in_flight.load(Ordering::Relaxed));
        let _ = writeln!(o, "# HELP dms_http_connection_rejections_total Requests and connections refused below the router, by reason (also counted in dms_http_requests_total as route \"other\").");
        let _ = writeln!(o, "# TYPE dms_http_connection_rejections_total counter");
        for (i, (_, name)) in REJECTIONS.iter().enumerate() {
            let _ = writeln!(o, "dms_http_connection_rejections_total{{reason=\"{name}\"}} {}", self.rejections[i].load(Ordering::Relaxed));
        }
        let _ = writeln!(o, "# HELP dms_http_connections_idle_closed_total Connections closed by the keep-alive timeout.");
        let _ = writeln!(o, "# TYPE dms_http_connections_idle_closed_total counter");
        let _ = writeln!(o, "dms_http_connections_idle_closed_total {}", self.idle_closed.load(Ordering::Relaxed));
        let _ = writeln!(o, "# HELP dms_http_connections_open Open connections.");
        let _ = writeln!(o, "# TYPE dms_http_connections_open gauge");
        let _ = writeln!(o, "dms_http_connections_open {}", self.connections.load(Ordering::Relaxed));
        let _ = writeln!(o, "# HELP dms_manifest_cache_lookups_total Parsed-manifest cache lookups, by result.");
        let _ = writeln!(o, "# TYPE dms_manifest_cache_lookups_total counter");
        let _ = writeln!(o, "dms_manifest_cache_lookups_total{{result=\"hit\"}} {cache_hits}");
        let _ = writeln!(o, "dms_manifest_cache_lookups_total{{result=\"miss\"}} {cache_misses}");
        let _ = writeln!(o, "# HELP dms_manifest_cache_entries Parsed manifests cached.");
        let _ = writeln!(o, "# TYPE dms_manifest_cache_entries gauge");
        let _ = writeln!(o, "dms_manifest_cache_entries {cache_entries}");
        o
    }
}

/// A body that adds its data frames' sizes to its route's byte counter.
pub(crate) struct Counted {
    inner: Body,
    m: Arc<Metrics>,
    route: Route,
    /// Report no size (a 304: a size hint would make axum add `Content-Length: 0`).
    no_size: bool,
}

impl Counted {
    pub(crate) fn new(inner: Body, m: Arc<Metrics>, route: Route, no_size: bool) -> Self {
        Counted { inner, m, route, no_size }
    }
}

impl http_body::Body for Counted {
    type Data = Bytes;
    type Error = axum::Error;

    fn poll_frame(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Result<Frame<Bytes>, axum::Error>>> {
        let p = Pin::new(&mut self.inner).poll_frame(cx);
        if let Poll::Ready(Some(Ok(f))) = &p {
            if let Some(d) = f.data_ref() {
                self.m.routes[self.route.index()].bytes.fetch_add(d.len() as u64, Ordering::Relaxed);
            }
        }
        p
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        if self.no_size {
            return SizeHint::default();
        }
        self.inner.size_hint()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn routes_are_classified() {
        assert_eq!(Route::of("/v1/sequences"), Route::List);
        assert_eq!(Route::of("/v1/sequences/cow"), Route::Manifest);
        assert_eq!(Route::of("/v1/sequences/cow/stream"), Route::Stream);
        assert_eq!(Route::of("/v1/sequences/cow/other"), Route::Other);
        assert_eq!(Route::of("/healthz"), Route::Health);
        assert_eq!(Route::of("/"), Route::Other);
    }

    #[test]
    fn render_has_histogram_and_counters() {
        let m = Metrics::default();
        m.observe(Route::Stream, 206, 0.0003);
        m.observe(Route::Stream, 206, 20.0);
        m.range(RangeOutcome::Multipart);
        let t = m.render(3, 0, 0);
        assert!(t.contains("dms_http_requests_total{route=\"stream\",status=\"206\"} 2"), "{t}");
        assert!(t.contains("dms_http_request_duration_seconds_bucket{route=\"stream\",le=\"0.0005\"} 1"), "{t}");
        assert!(t.contains("dms_http_request_duration_seconds_bucket{route=\"stream\",le=\"+Inf\"} 2"), "{t}");
        assert!(t.contains("dms_http_range_requests_total{outcome=\"multipart\"} 1"), "{t}");
        assert!(t.contains("dms_manifest_cache_entries 3"), "{t}");
    }
}
