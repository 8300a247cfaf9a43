//! [`ServeError`]: everything a handler can fail with, and the status each one gets.

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};

/// A handler failure. Messages name what was wrong; the response is a small JSON object
/// `{"error": "..."}` marked `Cache-Control: no-store`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ServeError {
    /// The id is not a sequence name (path traversal attempts end here).
    #[error("invalid sequence id {0:?} (expected 1 to 128 characters of A-Z a-z 0-9 . _ -, not starting with '.')")]
    BadId(String),
    /// No such sequence (also: a symlink leading outside the root, a non-regular file).
    #[error("no sequence {0:?}")]
    NotFound(String),
    /// The URL named a version (`?v=`) that is not the current content.
    #[error("sequence {id:?} is at version {current}, not {asked}")]
    VersionGone { id: String, asked: String, current: String },
    /// The stored file is not a readable `.dms` file.
    #[error("sequence {id:?} is not a valid .dms file: {reason}")]
    Corrupt { id: String, reason: String },
    /// The object changed between two reads of one request (object stores; a retry sees the new one).
    #[error("sequence {0:?} changed while being read; retry")]
    Changed(String),
    /// The object store failed.
    #[error("storage backend error: {0}")]
    Backend(String),
    #[error("I/O error: {0}")]
    Io(#[from] std::io::Error),
}

impl ServeError {
    pub fn status(&self) -> StatusCode {
        match self {
            ServeError::BadId(_) => StatusCode::BAD_REQUEST,
            ServeError::NotFound(_) => StatusCode::NOT_FOUND,
            ServeError::VersionGone { .. } => StatusCode::PRECONDITION_FAILED,
            ServeError::Changed(_) => StatusCode::SERVICE_UNAVAILABLE,
            ServeError::Backend(_) => StatusCode::BAD_GATEWAY,
            ServeError::Corrupt { .. } | ServeError::Io(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }
}

impl IntoResponse for ServeError {
    fn into_response(self) -> Response {
        let status = self.status();
        // A corrupt file is logged once per version, when judged (`manifest.rs`), not per request.
        if status.is_server_error() && !matches!(self, ServeError::Corrupt { .. }) {
            tracing::error!(error = %self, "request failed");
        }
        let body = serde_json::json!({ "error": self.to_string() }).to_string();
        let mut res = (status, body).into_response();
        let h = res.headers_mut();
        h.insert(header::CONTENT_TYPE, HeaderValue::from_static("application/json"));
        h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
        if status == StatusCode::SERVICE_UNAVAILABLE {
            h.insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
        }
        res
    }
}
