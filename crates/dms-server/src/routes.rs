//! Handlers: extractors in, a response out (the decisions live in `range.rs`, the responses in
//! `response.rs`). See `docs/http-api.md` for what each endpoint returns.

use crate::error::ServeError;
use crate::manifest::Summary;
use crate::metrics::RangeOutcome;
use crate::range::{self, Conditions, Decision, Whole};
use crate::response::{self, Meta};
use crate::AppState;
use axum::extract::rejection::PathRejection;
use axum::extract::{Path, Query, State};
use axum::http::{header, HeaderMap, HeaderName, HeaderValue, Method, StatusCode};
use axum::response::{IntoResponse, Response};
use bytes::Bytes;
use serde::{Deserialize, Serialize};

/// `Cache-Control` of a versioned stream URL (`?v=` equal to the current ETag): its bytes can
/// never change, so caches may keep it for a year without revalidating.
pub const IMMUTABLE: &str = "public, max-age=31536000, immutable";

/// `GET /healthz`.
pub async fn healthz() -> impl IntoResponse {
    ([(header::CACHE_CONTROL, "no-store")], "ok\n")
}

/// `GET /metrics`.
pub async fn metrics(State(s): State<AppState>) -> impl IntoResponse {
    let c = s.cache();
    let text = s.metrics().render(c.len(), c.hits.load(std::sync::atomic::Ordering::Relaxed), c.misses.load(std::sync::atomic::Ordering::Relaxed));
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4; charset=utf-8"), (header::CACHE_CONTROL, "no-store")], text)
}

/// Anything else: 404 as JSON.
pub async fn not_found() -> Response {
    let body = serde_json::json!({ "error": "no such endpoint" }).to_string();
    (StatusCode::NOT_FOUND, [(header::CONTENT_TYPE, "application/json"), (header::CACHE_CONTROL, "no-store")], body).into_response()
}

#[derive(Serialize)]
struct ListEntry<'a> {
    id: &'a str,
    vertices: u32,
    frames: u32,
    bytes: u64,
    /// The preamble and base layer are bytes `0..base_len`: a client fetches them in one request
    /// and can show the whole animation coarsely after it.
    base_len: u64,
    fps: Option<f64>,
    duration_s: Option<f64>,
    etag: &'a str,
    manifest: String,
    stream: String,
}

/// `GET /v1/sequences`: every valid `.dms` file of the store. Files that fail to parse are left
/// out (and logged).
pub async fn list(State(s): State<AppState>, headers: HeaderMap) -> Result<Response, ServeError> {
    let ids = s.store().list().await?;
    let mut rows = Vec::with_capacity(ids.len());
    for id in &ids {
        match s.open(id).await {
            Ok((_, sum)) => {
                let fps = fps(&s, id).await.or(sum.fps);
                rows.push((id, sum, fps));
            }
            // Debug only: a corrupt file was logged when judged, and listings are frequent.
            Err(e) => tracing::debug!(id, error = %e, "left out of the list"),
        }
    }
    let entries: Vec<ListEntry> = rows
        .iter()
        .map(|(id, sum, fps)| ListEntry {
            id,
            vertices: sum.vertices,
            frames: sum.frames,
            bytes: sum.file_len,
            base_len: sum.base_len,
            fps: *fps,
            duration_s: fps.map(|f| f64::from(sum.frames) / f),
            etag: &sum.etag,
            manifest: format!("/v1/sequences/{id}"),
            stream: stream_url(id, sum),
        })
        .collect();
    #[derive(Serialize)]
    struct List<'a> {
        sequences: Vec<ListEntry<'a>>,
    }
    let body = serde_json::to_vec(&List { sequences: entries }).map_err(|e| ServeError::Io(e.into()))?;
    Ok(json(body, &headers))
}

#[derive(Serialize)]
struct Span {
    offset: u64,
    length: u64,
}

#[derive(Serialize)]
struct Chunk {
    offset: u64,
    length: u32,
    crc32: u32,
    cluster: u16,
    /// Band group (0 when all bands share one stream).
    band: u8,
    /// Its cluster's CSPECK stream: the band group when the cluster's `split` is 1.
    stream: u8,
    /// Bit-plane level (0 = most significant).
    plane: u8,
    /// KG error (%) after this chunk and every one before it in file order; null if unknown.
    kg_after: Option<f32>,
}

#[derive(Serialize)]
struct Manifest<'a> {
    id: &'a str,
    format: String,
    vertices: u32,
    frames: u32,
    triangles: u32,
    clusters: usize,
    planes: u8,
    coder: &'a str,
    transform: &'a str,
    fps: Option<f64>,
    duration_s: Option<f64>,
    size: u64,
    etag: &'a str,
    stream: String,
    /// Bytes 0..32: the fixed preamble.
    preamble: Span,
    /// Bytes 32..base_len: header, connectivity, cluster table, side info, chunk index.
    base_layer: Span,
    /// Bytes 0..base_len: what a decoder needs before any chunk (preamble + base layer).
    base: Span,
    cluster_table: &'a [crate::manifest::ClusterRow],
    chunks: Vec<Chunk>,
}

/// `GET /v1/sequences/{id}`: the manifest.
pub async fn manifest(State(s): State<AppState>, id: Result<Path<String>, PathRejection>, headers: HeaderMap) -> Result<Response, ServeError> {
    let id = path_id(id)?;
    let (_, sum) = s.open(&id).await?;
    let fps = fps(&s, &id).await.or(sum.fps);
    let pre = dms_core::container::PREAMBLE_LEN as u64;
    let m = Manifest {
        id: &id,
        format: format!("{}.{}", sum.major, sum.minor),
        vertices: sum.vertices,
        frames: sum.frames,
        triangles: sum.triangles,
        clusters: sum.clusters.len(),
        planes: sum.levels,
        coder: sum.coder,
        transform: sum.transform,
        fps,
        duration_s: fps.map(|f| f64::from(sum.frames) / f),
        size: sum.file_len,
        etag: &sum.etag,
        stream: stream_url(&id, &sum),
        preamble: Span { offset: 0, length: pre },
        base_layer: Span { offset: pre, length: sum.base_len - pre },
        base: Span { offset: 0, length: sum.base_len },
        cluster_table: &sum.clusters,
        chunks: sum
            .chunks
            .iter()
            .map(|c| Chunk {
                offset: c.offset,
                length: c.len,
                crc32: c.crc,
                cluster: c.cluster,
                band: c.group / sum.clusters.get(c.cluster as usize).map_or(1, |r| r.split.max(1)),
                stream: c.group,
                plane: c.level,
                kg_after: c.kg_after.is_finite().then_some(c.kg_after),
            })
            .collect(),
    };
    let body = serde_json::to_vec(&m).map_err(|e| ServeError::Io(e.into()))?;
    Ok(json(body, &headers))
}

/// The `{id}` path segment, or `BadId` (the JSON 400) when it is not UTF-8 after
/// percent-decoding, instead of axum's plain-text rejection.
fn path_id(p: Result<Path<String>, PathRejection>) -> Result<String, ServeError> {
    p.map(|Path(id)| id).map_err(|e| ServeError::BadId(e.body_text()))
}

fn stream_url(id: &str, sum: &Summary) -> String {
    format!("/v1/sequences/{id}/stream?v={}", sum.token)
}

#[derive(Deserialize)]
struct Sidecar {
    fps: Option<f64>,
}

/// Frame rates a sidecar may give: outside, it is a mistake (or `1e308`, `5e-324`), and would
/// make `duration_s` meaningless (0 or infinite).
pub const MIN_FPS: f64 = 0.001;
/// See [`MIN_FPS`].
pub const MAX_FPS: f64 = 1000.0;

/// Frames per second from the optional sidecar `ID.json` (it overrides the file's own rate):
/// a number from [`MIN_FPS`] to [`MAX_FPS`]; anything else (not a number, out of range) is ignored.
async fn fps(s: &AppState, id: &str) -> Option<f64> {
    let bytes = s.store().sidecar(id).await.ok()??;
    match serde_json::from_slice::<Sidecar>(&bytes) {
        Ok(Sidecar { fps: Some(f) }) if (MIN_FPS..=MAX_FPS).contains(&f) => Some(f),
        Ok(Sidecar { fps: Some(f) }) => {
            tracing::warn!(id, fps = f, "sidecar fps ignored (expected a number from {MIN_FPS} to {MAX_FPS})");
            None
        }
        Ok(_) => None,
        Err(e) => {
            tracing::warn!(id, error = %e, "sidecar ignored");
            None
        }
    }
}

/// A JSON response with a weak ETag (the representation may be compressed on the way out) and
/// revalidation on every use.
fn json(body: Vec<u8>, req: &HeaderMap) -> Response {
    let tag = format!("W/\"j{:016x}\"", fnv(&body));
    let inm = joined(req, &header::IF_NONE_MATCH);
    let c = Conditions { get: true, if_none_match: inm.as_deref(), ..Default::default() };
    let status_body = if range::decide(&c, &tag, body.len() as u64) == Decision::NotModified {
        (StatusCode::NOT_MODIFIED, Bytes::new())
    } else {
        (StatusCode::OK, Bytes::from(body))
    };
    let mut res = (status_body.0, status_body.1).into_response();
    let h = res.headers_mut();
    if let Ok(v) = HeaderValue::from_str(&tag) {
        h.insert(header::ETAG, v);
    }
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    if status_body.0 == StatusCode::OK {
        h.insert(header::CONTENT_TYPE, HeaderValue::from_static("application/json"));
    }
    res
}

fn fnv(b: &[u8]) -> u64 {
    b.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &x| (h ^ u64::from(x)).wrapping_mul(0x0000_0100_0000_01b3))
}

/// A list header that may arrive in several field lines (section 5.3), joined with commas. A
/// value that is not visible ASCII becomes "" (it can match nothing).
fn joined(h: &HeaderMap, name: &HeaderName) -> Option<String> {
    let mut it = h.get_all(name).iter().peekable();
    it.peek()?;
    Some(it.map(|v| v.to_str().unwrap_or("")).collect::<Vec<_>>().join(", "))
}

/// A singleton header: None if absent, "" (invalid) if repeated or not visible ASCII.
fn single<'a>(h: &'a HeaderMap, name: &HeaderName) -> Option<&'a str> {
    let mut it = h.get_all(name).iter();
    let first = it.next()?;
    if it.next().is_some() {
        return Some("");
    }
    Some(first.to_str().unwrap_or(""))
}

#[derive(Deserialize)]
pub struct StreamQuery {
    /// The version (ETag without quotes) the client expects.
    v: Option<String>,
}

/// `GET|HEAD /v1/sequences/{id}/stream`: the file, with byte ranges.
pub async fn stream(
    State(s): State<AppState>,
    id: Result<Path<String>, PathRejection>,
    Query(q): Query<StreamQuery>,
    req: axum::extract::Request,
) -> Result<Response, ServeError> {
    let id = path_id(id)?;
    // Take the parts, not a `HeaderMap` extractor (that one clones the map).
    let (parts, _) = req.into_parts();
    let (method, headers) = (parts.method, parts.headers);
    let (obj, sum) = s.open(&id).await?;
    let cache_control = match q.v {
        None => s.unversioned_cache_control(),
        Some(v) if v == sum.token => HeaderValue::from_static(IMMUTABLE),
        Some(v) => return Err(ServeError::VersionGone { id, asked: v, current: sum.token.clone() }),
    };
    let if_match = joined(&headers, &header::IF_MATCH);
    let if_none_match = joined(&headers, &header::IF_NONE_MATCH);
    let cond = Conditions {
        get: method == Method::GET,
        range: single(&headers, &header::RANGE),
        if_range: single(&headers, &header::IF_RANGE),
        if_match: if_match.as_deref(),
        if_none_match: if_none_match.as_deref(),
    };
    let decision = range::decide(&cond, &sum.etag, obj.len());
    if cond.range.is_some() {
        s.metrics().range(match &decision {
            Decision::Partial(r) if r.len() == 1 => RangeOutcome::Single,
            Decision::Partial(_) => RangeOutcome::Multipart,
            Decision::Unsatisfiable => RangeOutcome::Unsatisfiable,
            Decision::Full(Whole::Ignored) => RangeOutcome::Ignored,
            Decision::Full(Whole::IfRangeFailed) => RangeOutcome::IfRangeFailed,
            _ => RangeOutcome::NotEvaluated,
        });
    }
    let meta = Meta { etag: &sum.etag_header, cache_control, head: method == Method::HEAD };
    response::build(&decision, &obj, &meta).await
}
