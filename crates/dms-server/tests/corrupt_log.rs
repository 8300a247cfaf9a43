//! A corrupt file logs at ERROR once per file version, not once per request (issue 21). Alone
//! in this binary because it installs the global log subscriber.

mod common;

use axum::body::Body;
use axum::http::{Request, StatusCode};
use common::*;
use dms_server::{app, AppState, Config};
use std::sync::Arc;
use tower::ServiceExt;

async fn get(st: &AppState, uri: &str) -> (StatusCode, Vec<u8>) {
    let res = app(st.clone()).oneshot(Request::get(uri).body(Body::empty()).unwrap()).await.unwrap();
    (res.status(), Vec::new())
}

/// Collects formatted log lines.
#[derive(Clone, Default)]
struct Logs(Arc<std::sync::Mutex<Vec<u8>>>);

impl std::io::Write for Logs {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Issue 21: a corrupt file logs at ERROR once per file version, not once per request.
#[tokio::test]
async fn corrupt_file_logs_once_per_version() {
    let logs = Logs::default();
    let w = logs.clone();
    let sub = tracing_subscriber::fmt().with_ansi(false).with_max_level(tracing::Level::WARN).with_writer(move || w.clone()).finish();
    // Global, and alone in its test binary: a thread-local subscriber can miss events whose
    // callsite interest another test thread cached without it.
    tracing::subscriber::set_global_default(sub).unwrap();
    // Only the corrupt file: no fixture to encode.
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "broken.dms", b"\x89DMS this is not a valid file at all");
    let st = AppState::dir(d.path(), Config::default()).unwrap();
    for _ in 0..10 {
        assert_eq!(get(&st, "/v1/sequences/broken/stream").await.0, StatusCode::INTERNAL_SERVER_ERROR);
        assert_eq!(get(&st, "/v1/sequences/broken").await.0, StatusCode::INTERNAL_SERVER_ERROR);
    }
    let count = |logs: &Logs| String::from_utf8_lossy(&logs.0.lock().unwrap()).lines().filter(|l| l.contains("ERROR") && l.contains("broken")).count();
    assert_eq!(count(&logs), 1, "{}", String::from_utf8_lossy(&logs.0.lock().unwrap()));
    // Another bad version of the same id: one more line.
    replace(d.path(), "broken.dms", b"\x89DMS still not a valid file, but another one");
    for _ in 0..5 {
        assert_eq!(get(&st, "/v1/sequences/broken/stream").await.0, StatusCode::INTERNAL_SERVER_ERROR);
    }
    assert_eq!(count(&logs), 2);
}
