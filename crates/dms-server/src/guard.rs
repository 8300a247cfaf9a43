//! The one layer around the router: metrics, request timeout, body-size limit, load shedding
//! over a concurrency limit, CORS and a debug trace line per request.
//!
//! Deviation (from the style guide's stack of tower-http layers: TraceLayer, TimeoutLayer,
//! CorsLayer, ConcurrencyLimit, RequestBodyLimit): those five layers, each cloned and boxed per
//! request, cost more than the rest of a chunk-sized range request together. Measured with
//! `scripts/loadtest.sh` on 2 shared cores: about 45-55 k requests/s with them against 77-91 k
//! without any layer, so this layer does the same work with one shared `Arc` and one boxed
//! future per request.
//!
//! CORS: every response says `Access-Control-Allow-Origin: *` and exposes the range headers, so a
//! cached response is valid for any origin (no `Vary: Origin` needed); a preflight (`OPTIONS` with
//! `Origin` and `Access-Control-Request-Method`) gets 204 and the allowed methods and headers.

use crate::metrics::{Counted, Metrics, Route};
use axum::body::Body;
use axum::http::{header, HeaderValue, Method, Request, StatusCode};
use axum::response::{IntoResponse, Response};
use std::convert::Infallible;
use std::future::Future;
use std::pin::Pin;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

const EXPOSE: &str = "content-range, content-length, etag, accept-ranges, content-encoding";
const ALLOW_HEADERS: &str = "range, if-range, if-none-match, if-match";
const ALLOW_METHODS: &str = "GET, HEAD, OPTIONS";

/// Settings shared by every clone of the [`Guard`].
pub struct Shared {
    pub metrics: Arc<Metrics>,
    pub timeout: Duration,
    pub max_body: u64,
    pub max_in_flight: usize,
}

impl Shared {
    pub fn new(metrics: Arc<Metrics>, timeout: Duration, max_body: u64, max_in_flight: usize) -> Arc<Self> {
        Arc::new(Shared { metrics, timeout, max_body, max_in_flight: max_in_flight.max(1) })
    }
}

/// `tower::Layer` for [`Guard`].
#[derive(Clone)]
pub struct GuardLayer(pub Arc<Shared>);

impl<S> tower::Layer<S> for GuardLayer {
    type Service = Guard<S>;
    fn layer(&self, inner: S) -> Guard<S> {
        Guard { inner, shared: Arc::clone(&self.0) }
    }
}

#[derive(Clone)]
pub struct Guard<S> {
    inner: S,
    shared: Arc<Shared>,
}

/// Releases a concurrency slot when the response headers are ready (or the request is dropped).
struct Slot(Arc<Shared>);

impl Drop for Slot {
    fn drop(&mut self) {
        self.0.metrics.in_flight.fetch_sub(1, Ordering::Relaxed);
    }
}

fn cors(res: &mut Response) {
    let h = res.headers_mut();
    h.insert(header::ACCESS_CONTROL_ALLOW_ORIGIN, HeaderValue::from_static("*"));
    h.insert(header::ACCESS_CONTROL_EXPOSE_HEADERS, HeaderValue::from_static(EXPOSE));
}

/// The JSON error `{"error": msg}`, `no-store` (and `Retry-After: 1` on 503).
pub(crate) fn plain(status: StatusCode, msg: &'static str) -> Response {
    let body = format!("{{\"error\":\"{msg}\"}}");
    let mut r = (status, [(header::CONTENT_TYPE, "application/json"), (header::CACHE_CONTROL, "no-store")], body).into_response();
    if status == StatusCode::SERVICE_UNAVAILABLE {
        r.headers_mut().insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
    }
    r
}

impl<S> tower::Service<Request<Body>> for Guard<S>
where
    S: tower::Service<Request<Body>, Response = Response, Error = Infallible> + Send + 'static,
    S::Future: Send + 'static,
{
    type Response = Response;
    type Error = Infallible;
    type Future = Pin<Box<dyn Future<Output = Result<Response, Infallible>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Infallible>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: Request<Body>) -> Self::Future {
        let t0 = Instant::now();
        let shared = Arc::clone(&self.shared);
        let route = Route::of(req.uri().path());
        let early = if req.method() == Method::OPTIONS
            && req.headers().contains_key(header::ORIGIN)
            && req.headers().contains_key(header::ACCESS_CONTROL_REQUEST_METHOD)
        {
            let mut r = StatusCode::NO_CONTENT.into_response();
            let h = r.headers_mut();
            h.insert(header::ACCESS_CONTROL_ALLOW_METHODS, HeaderValue::from_static(ALLOW_METHODS));
            h.insert(header::ACCESS_CONTROL_ALLOW_HEADERS, HeaderValue::from_static(ALLOW_HEADERS));
            h.insert(header::ACCESS_CONTROL_MAX_AGE, HeaderValue::from_static("86400"));
            Some(r)
        } else if body_too_large(&req, shared.max_body) {
            // Closed after the answer: the unread body must not be taken for the next request.
            let mut r = plain(StatusCode::PAYLOAD_TOO_LARGE, "request body too large (no endpoint takes one)");
            r.headers_mut().insert(header::CONNECTION, HeaderValue::from_static("close"));
            Some(r)
        } else if shared.metrics.in_flight.fetch_add(1, Ordering::Relaxed) >= shared.max_in_flight as i64 {
            shared.metrics.in_flight.fetch_sub(1, Ordering::Relaxed);
            Some(plain(StatusCode::SERVICE_UNAVAILABLE, "too many requests in flight; retry"))
        } else {
            None
        };
        let (method, path) = if tracing::enabled!(tracing::Level::DEBUG) {
            (Some(req.method().clone()), Some(req.uri().path().to_owned()))
        } else {
            (None, None)
        };
        let slot = early.is_none().then(|| Slot(Arc::clone(&shared)));
        let fut = if early.is_none() { Some(self.inner.call(req)) } else { None };
        Box::pin(async move {
            let res = match (early, fut) {
                (Some(r), _) => r,
                (None, Some(fut)) => {
                    let _slot = slot;
                    match tokio::time::timeout(shared.timeout, fut).await {
                        Ok(Ok(r)) => r,
                        Ok(Err(never)) => match never {},
                        Err(_) => plain(StatusCode::REQUEST_TIMEOUT, "request timed out"),
                    }
                }
                (None, None) => plain(StatusCode::INTERNAL_SERVER_ERROR, "no handler"),
            };
            let mut res = errors_uncached(res);
            cors(&mut res);
            let status = res.status().as_u16();
            let elapsed = t0.elapsed();
            shared.metrics.observe(route, status, elapsed.as_secs_f64());
            if let (Some(m), Some(p)) = (method, path) {
                tracing::debug!(method = %m, path = p, status, micros = elapsed.as_micros() as u64, "request");
            }
            let m = Arc::clone(&shared.metrics);
            // A 304 has no body and no Content-Length (RFC 9110 section 15.4.5); without a size
            // hint axum adds none either, so HEAD's 304 has the same headers as GET's.
            let not_modified = res.status() == StatusCode::NOT_MODIFIED;
            if not_modified {
                res.headers_mut().remove(header::CONTENT_LENGTH);
            }
            Ok(res.map(|b| Body::new(Counted::new(b, m, route, not_modified))))
        })
    }
}

/// Every answer that is not 2xx or 304 says `Cache-Control: no-store`, whatever the handler
/// set (a 416 or 412 on a versioned, immutable URL must not be kept for a year), and the
/// router's bare 405 gets the JSON error body of every other error.
fn errors_uncached(mut res: Response) -> Response {
    let status = res.status();
    if status.is_success() || status == StatusCode::NOT_MODIFIED {
        return res;
    }
    if status == StatusCode::METHOD_NOT_ALLOWED && !res.headers().contains_key(header::CONTENT_TYPE) {
        let allow = res.headers_mut().remove(header::ALLOW);
        res = plain(status, "method not allowed (GET and HEAD only)");
        if let Some(a) = allow {
            res.headers_mut().insert(header::ALLOW, a);
        }
    }
    res.headers_mut().insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    res
}

/// A declared `Content-Length` over the limit, or a chunked body (no GET endpoint takes one).
fn body_too_large(req: &Request<Body>, max: u64) -> bool {
    let h = req.headers();
    if h.contains_key(header::TRANSFER_ENCODING) {
        return true;
    }
    h.get(header::CONTENT_LENGTH).and_then(|v| v.to_str().ok()).and_then(|v| v.parse::<u64>().ok()).is_some_and(|n| n > max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tower::{Layer, Service, ServiceExt};

    fn guard(timeout_ms: u64, max_in_flight: usize) -> (Arc<Metrics>, impl Service<Request<Body>, Response = Response, Error = Infallible> + Clone) {
        let m = Arc::new(Metrics::default());
        let shared = Shared::new(Arc::clone(&m), Duration::from_millis(timeout_ms), 4096, max_in_flight);
        // A handler that never answers.
        let inner = tower::service_fn(|_req: Request<Body>| async { std::future::pending::<Result<Response, Infallible>>().await });
        (m, GuardLayer(shared).layer(inner))
    }

    fn get() -> Request<Body> {
        Request::get("/v1/sequences/x/stream").body(Body::empty()).unwrap()
    }

    #[tokio::test]
    async fn slow_handler_times_out_with_408() {
        let (m, svc) = guard(50, 10);
        let res = svc.oneshot(get()).await.unwrap();
        assert_eq!(res.status(), StatusCode::REQUEST_TIMEOUT);
        assert_eq!(m.requests(Route::Stream, 408), 1);
        assert_eq!(m.in_flight.load(Ordering::Relaxed), 0, "slot released");
    }

    #[tokio::test]
    async fn over_the_concurrency_limit_is_503() {
        let (m, mut svc) = guard(10_000, 1);
        let first = svc.ready().await.unwrap().call(get());
        let second = svc.ready().await.unwrap().call(get()).await.unwrap();
        assert_eq!(second.status(), StatusCode::SERVICE_UNAVAILABLE);
        assert_eq!(second.headers().get(header::RETRY_AFTER).unwrap(), "1");
        drop(first);
        assert_eq!(m.in_flight.load(Ordering::Relaxed), 0, "a dropped request frees its slot");
    }

    #[tokio::test]
    async fn chunked_or_large_bodies_are_413_and_preflight_is_204() {
        let (_, svc) = guard(10_000, 10);
        let req = Request::get("/").header(header::TRANSFER_ENCODING, "chunked").body(Body::empty()).unwrap();
        assert_eq!(svc.clone().oneshot(req).await.unwrap().status(), StatusCode::PAYLOAD_TOO_LARGE);
        let req = Request::options("/v1/sequences/x/stream")
            .header(header::ORIGIN, "https://a.example")
            .header(header::ACCESS_CONTROL_REQUEST_METHOD, "GET")
            .body(Body::empty())
            .unwrap();
        let res = svc.oneshot(req).await.unwrap();
        assert_eq!(res.status(), StatusCode::NO_CONTENT);
        assert_eq!(res.headers().get(header::ACCESS_CONTROL_ALLOW_ORIGIN).unwrap(), "*");
    }
}
