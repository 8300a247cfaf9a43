//! Turns a [`Decision`] into a response for one opened [`Object`]: 200, 206 (one part, or
//! `multipart/byteranges` per RFC 9110 section 14.6), 304, 412, 416. Bodies are read through the
//! object as they are sent, in blocks of at most [`BLOCK`] bytes; a single range or a whole file
//! of at most [`INLINE`] bytes is read in one go before the headers (one read, no stream).

use crate::error::ServeError;
use crate::range::Decision;
use crate::store::{ByteStream, Object, BLOCK};
use axum::body::Body;
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::Response;
use bytes::Bytes;
use futures_util::stream::{self, StreamExt};
use std::hash::{BuildHasher, Hasher};
use std::ops::Range;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// Ranges up to this size are read before the headers are sent (one read, a `Full` body).
pub const INLINE: u64 = BLOCK;

/// The representation's media type.
pub const MEDIA_TYPE: &str = "application/octet-stream";

/// What every stream response carries.
pub struct Meta<'a> {
    pub etag: &'a HeaderValue,
    pub cache_control: HeaderValue,
    pub head: bool,
}

/// Builds the response. For `Partial`, the ranges must be within `obj.len()` (the range parser
/// guarantees it).
///
/// # Errors
/// An inline read failed (a streamed read failing later aborts the connection instead).
pub async fn build(decision: &Decision, obj: &Arc<dyn Object>, meta: &Meta<'_>) -> Result<Response, ServeError> {
    let len = obj.len();
    let mut h = HeaderMap::with_capacity(8);
    // ETag and Cache-Control go on 200, 206 and 304 alike (RFC 9110 section 15.4.5); a 412 or
    // 416 is an error, never to be cached, even on a versioned URL.
    h.insert(header::ETAG, meta.etag.clone());
    let error = matches!(decision, Decision::PreconditionFailed | Decision::Unsatisfiable);
    h.insert(header::CACHE_CONTROL, if error { HeaderValue::from_static("no-store") } else { meta.cache_control.clone() });
    h.insert(header::ACCEPT_RANGES, HeaderValue::from_static("bytes"));
    let (status, body) = match decision {
        Decision::NotModified => (StatusCode::NOT_MODIFIED, Body::empty()),
        Decision::PreconditionFailed => {
            h.insert(header::CONTENT_LENGTH, HeaderValue::from(0));
            (StatusCode::PRECONDITION_FAILED, Body::empty())
        }
        Decision::Unsatisfiable => {
            // 15.5.17: a 416 to a byte-range request SHOULD carry Content-Range: bytes */LEN.
            h.insert(header::CONTENT_RANGE, HeaderValue::from_str(&format!("bytes */{len}")).map_err(io_other)?);
            h.insert(header::CONTENT_LENGTH, HeaderValue::from(0));
            (StatusCode::RANGE_NOT_SATISFIABLE, Body::empty())
        }
        Decision::Full(_) => {
            h.insert(header::CONTENT_TYPE, HeaderValue::from_static(MEDIA_TYPE));
            h.insert(header::CONTENT_LENGTH, HeaderValue::from(len));
            (StatusCode::OK, if meta.head { Body::empty() } else { body_for(obj, 0..len).await? })
        }
        Decision::Partial(ranges) => match ranges.as_slice() {
            [] => return Err(io_other("empty range set")),
            [r] => {
                h.insert(header::CONTENT_TYPE, HeaderValue::from_static(MEDIA_TYPE));
                h.insert(header::CONTENT_RANGE, HeaderValue::from_str(&content_range(r, len)).map_err(io_other)?);
                h.insert(header::CONTENT_LENGTH, HeaderValue::from(r.end - r.start));
                (StatusCode::PARTIAL_CONTENT, if meta.head { Body::empty() } else { body_for(obj, r.clone()).await? })
            }
            many => {
                let boundary = boundary();
                let (total, body) = multipart(obj, many, len, &boundary);
                let ct = format!("multipart/byteranges; boundary={boundary}");
                h.insert(header::CONTENT_TYPE, HeaderValue::from_str(&ct).map_err(io_other)?);
                h.insert(header::CONTENT_LENGTH, HeaderValue::from(total));
                (StatusCode::PARTIAL_CONTENT, if meta.head { Body::empty() } else { Body::from_stream(body) })
            }
        },
    };
    let mut res = Response::new(body);
    *res.status_mut() = status;
    *res.headers_mut() = h;
    res.headers_mut().insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    Ok(res)
}

fn io_other<E: Into<Box<dyn std::error::Error + Send + Sync>>>(e: E) -> ServeError {
    ServeError::Io(std::io::Error::other(e))
}

/// `bytes FIRST-LAST/LEN` (section 14.4) for a half-open range.
pub fn content_range(r: &Range<u64>, len: u64) -> String {
    format!("bytes {}-{}/{len}", r.start, r.end - 1)
}

async fn body_for(obj: &Arc<dyn Object>, r: Range<u64>) -> Result<Body, ServeError> {
    if r.end - r.start <= INLINE {
        let b = obj.read(r).await.map_err(ServeError::Io)?;
        Ok(Body::from(b))
    } else {
        Ok(Body::from_stream(obj.stream(r)))
    }
}

/// A boundary unlikely to occur in the parts (section 14.6 and RFC 2046 section 5.1.1: 1 to 70
/// characters). Random per response, so no file can be crafted to contain it.
fn boundary() -> String {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u64(COUNTER.fetch_add(1, Ordering::Relaxed));
    let a = h.finish();
    h.write_u64(a);
    format!("dms-{a:016x}{:016x}", h.finish())
}

/// The header block that opens one part. The first part starts the body; later ones start with
/// the CRLF that ends the previous part's data (RFC 2046: the CRLF belongs to the delimiter).
fn part_head(first: bool, boundary: &str, r: &Range<u64>, len: u64) -> String {
    format!(
        "{}--{boundary}\r\nContent-Type: {MEDIA_TYPE}\r\nContent-Range: {}\r\n\r\n",
        if first { "" } else { "\r\n" },
        content_range(r, len)
    )
}

/// The multipart body (exact total length, lazily read parts).
fn multipart(obj: &Arc<dyn Object>, ranges: &[Range<u64>], len: u64, boundary: &str) -> (u64, ByteStream) {
    let mut total = 0u64;
    let mut pieces: Vec<ByteStream> = Vec::with_capacity(ranges.len() * 2 + 1);
    for (i, r) in ranges.iter().enumerate() {
        let head = part_head(i == 0, boundary, r, len);
        total += head.len() as u64 + (r.end - r.start);
        pieces.push(stream::once(std::future::ready(Ok(Bytes::from(head)))).boxed());
        pieces.push(obj.stream(r.clone()));
    }
    let tail = format!("\r\n--{boundary}--\r\n");
    total += tail.len() as u64;
    pieces.push(stream::once(std::future::ready(Ok(Bytes::from(tail)))).boxed());
    (total, stream::iter(pieces).flatten().boxed())
}
