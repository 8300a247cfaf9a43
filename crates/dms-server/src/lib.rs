//! dms-server: serves `.dms` files over HTTP with RFC 9110 byte ranges, a JSON manifest per
//! sequence, a listing, health and Prometheus metrics (`docs/http-api.md`).
//!
//! ```no_run
//! # async fn run() -> std::io::Result<()> {
//! let state = dms_server::AppState::dir("/srv/dms", dms_server::Config::default())?;
//! let listener = tokio::net::TcpListener::bind("127.0.0.1:8080").await?;
//! dms_server::serve(listener, dms_server::app(state), dms_server::shutdown_signal(), &Default::default()).await
//! # }
//! ```
//!
//! Layout (after tower-http's ServeDir): `range.rs` decides (pure), `response.rs` builds 200/206/
//! 304/412/416 and multipart bodies, `store.rs` opens versions (directory or object store;
//! `store/beneath.rs` opens a name without leaving the root), `manifest.rs` derives the ETag and
//! caches each version's verdict (parsed base layer, or why it is corrupt), `routes.rs` has the
//! handlers, `guard.rs` the layer around them, `conn.rs` what happens below the router (timeouts,
//! request-head checks), `metrics.rs` the counters, `error.rs` the error-to-status mapping. `dms-core` stays free of
//! async; everything async is here.

#![forbid(unsafe_code)]

mod conn;
pub mod error;
pub mod guard;
pub mod manifest;
pub mod metrics;
pub mod range;
pub mod response;
pub mod routes;
pub mod store;
pub mod viewer;

pub use error::ServeError;
pub use store::{DirStore, Object, Store};
#[cfg(feature = "object-store")]
pub use store::ObjectStoreBackend;

use axum::http::HeaderValue;
use axum::routing::get;
use axum::Router;
use manifest::{Cache, Summary};
use metrics::Metrics;
use std::future::Future;
use std::io;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use tower_http::compression::CompressionLayer;

/// Server settings (all have defaults fit for a public deployment).
#[derive(Debug, Clone)]
pub struct Config {
    /// `max-age` (seconds) of an unversioned stream URL; versioned URLs (`?v=ETAG`) are immutable.
    pub max_age: u32,
    /// A handler must produce its response headers within this time (408 otherwise).
    pub request_timeout: Duration,
    /// Requests handled at once (until their response headers); more get 503 with Retry-After.
    pub concurrency: usize,
    /// Parsed manifests kept (one per sequence).
    pub cache_entries: usize,
    /// Largest base layer the server reads and parses (bytes, `--max-base-layer`): a file whose
    /// preamble claims more is refused (500) after reading only its preamble.
    pub max_base_bytes: u64,
    /// Largest request body accepted (no endpoint takes one): a larger Content-Length, or a
    /// chunked body, gets 413.
    pub max_body_bytes: u64,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            max_age: 60,
            request_timeout: Duration::from_secs(30),
            concurrency: 1024,
            cache_entries: 1024,
            max_base_bytes: 16 << 20,
            max_body_bytes: 4096,
        }
    }
}

/// Shared state of the handlers: the store, the manifest cache, the metrics.
#[derive(Clone)]
pub struct AppState {
    inner: Arc<Inner>,
}

struct Inner {
    store: Arc<dyn Store>,
    cache: Cache,
    metrics: Arc<Metrics>,
    config: Config,
    unversioned_cc: HeaderValue,
}

impl AppState {
    pub fn new(store: Arc<dyn Store>, config: Config) -> Self {
        let unversioned_cc = HeaderValue::from_str(&format!("public, max-age={}", config.max_age))
            .unwrap_or_else(|_| HeaderValue::from_static("no-cache"));
        AppState {
            inner: Arc::new(Inner {
                store,
                cache: Cache::new(config.cache_entries),
                metrics: Arc::new(Metrics::default()),
                config,
                unversioned_cc,
            }),
        }
    }

    /// A state serving the `.dms` files of directory `root`.
    ///
    /// # Errors
    /// `root` does not exist or is not a directory.
    pub fn dir(root: impl AsRef<Path>, config: Config) -> io::Result<Self> {
        Ok(Self::new(Arc::new(Arc::new(DirStore::new(root)?)), config))
    }

    pub fn store(&self) -> &dyn Store {
        &*self.inner.store
    }

    pub fn metrics(&self) -> &Metrics {
        &self.inner.metrics
    }

    /// The metrics, shared: give them to [`ServeOptions::metrics`] so that what is refused
    /// below the router (and the open connections) is counted in `/metrics` too.
    pub fn metrics_handle(&self) -> Arc<Metrics> {
        Arc::clone(&self.inner.metrics)
    }

    pub fn cache(&self) -> &Cache {
        &self.inner.cache
    }

    pub fn config(&self) -> &Config {
        &self.inner.config
    }

    fn unversioned_cache_control(&self) -> HeaderValue {
        self.inner.unversioned_cc.clone()
    }

    /// Validates `id`, opens its current version and returns it with its summary (cached).
    ///
    /// # Errors
    /// `BadId`, `NotFound`, `Corrupt`, `Io`, `Backend`.
    pub async fn open(&self, id: &str) -> Result<(Arc<dyn Object>, Arc<Summary>), ServeError> {
        if !store::valid_id(id) {
            return Err(ServeError::BadId(id.to_owned()));
        }
        let obj = self.inner.store.open(id).await?;
        let sum = self.inner.cache.summary(id, &*obj, self.inner.config.max_base_bytes).await?;
        Ok((obj, sum))
    }
}

/// The router: every endpoint, wrapped in the [`guard`] layer (metrics, timeout, body limit,
/// load shedding, CORS, trace). Tests call it with `tower::ServiceExt::oneshot`.
pub fn app(state: AppState) -> Router {
    let c = state.config();
    let shared = guard::Shared::new(Arc::clone(&state.inner.metrics), c.request_timeout, c.max_body_bytes, c.concurrency);
    // JSON only: `.dms` bodies are never compressed (ranges address the stored bytes).
    let json = || CompressionLayer::new().gzip(true);
    Router::new()
        .route("/v1/sequences", get(routes::list).layer(json()))
        .route("/v1/sequences/{id}", get(routes::manifest).layer(json()))
        .route("/v1/sequences/{id}/stream", get(routes::stream))
        .route("/healthz", get(routes::healthz))
        .route("/metrics", get(routes::metrics))
        .fallback(routes::not_found)
        .with_state(state)
        .layer(guard::GuardLayer(shared))
}

/// Connection-level settings of [`serve`] (see `conn.rs`).
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// A request's head must arrive within this time from its first byte (from the accept for a
    /// connection's first request): slow-loris guard (408).
    pub header_timeout: Duration,
    /// An idle keep-alive connection (no request in progress) is closed after this long.
    pub keepalive_timeout: Duration,
    /// A response write that makes no progress for this long closes the connection (nginx's
    /// `send_timeout`: only the time between two successful writes counts).
    pub send_timeout: Duration,
    /// Open connections at most, for the whole process (all worker threads of
    /// [`run_per_core`] together); further accepts wait.
    pub max_connections: usize,
    /// After the shutdown signal, in-flight responses get this long to finish.
    pub grace: Duration,
    /// Request line and headers at most this many bytes (431 beyond); at most 100 headers.
    pub max_header_bytes: usize,
    /// Request line at most this many bytes (414 beyond).
    pub max_url_bytes: usize,
    /// Where rejections below the router and open connections are counted
    /// ([`AppState::metrics_handle`]); `None`: not counted.
    pub metrics: Option<Arc<Metrics>>,
}

impl Default for ServeOptions {
    fn default() -> Self {
        ServeOptions {
            header_timeout: Duration::from_secs(10),
            keepalive_timeout: Duration::from_secs(75),
            send_timeout: Duration::from_secs(60),
            max_connections: 4096,
            grace: Duration::from_secs(10),
            max_header_bytes: 64 * 1024,
            max_url_bytes: 8 * 1024,
            metrics: None,
        }
    }
}

/// Serves `app` on `listener` (HTTP/1.1, keep-alive) until `shutdown` completes, then stops
/// accepting and lets open connections finish their current response for up to `opts.grace`.
///
/// # Errors
/// None so far: accept errors (e.g. out of file descriptors) are logged and retried.
pub async fn serve(
    listener: tokio::net::TcpListener,
    app: Router,
    shutdown: impl Future<Output = ()> + Send,
    opts: &ServeOptions,
) -> io::Result<()> {
    let slots = Arc::new(tokio::sync::Semaphore::new(opts.max_connections.max(1)));
    serve_with_slots(listener, app, shutdown, opts, slots).await
}

/// [`serve`] taking its connection slots from `slots`, which several listeners may share.
async fn serve_with_slots(
    listener: tokio::net::TcpListener,
    app: Router,
    shutdown: impl Future<Output = ()> + Send,
    opts: &ServeOptions,
    slots: Arc<tokio::sync::Semaphore>,
) -> io::Result<()> {
    use hyper_util::rt::{TokioIo, TokioTimer};
    let graceful = hyper_util::server::graceful::GracefulShutdown::new();
    let limits = Arc::new(conn::Limits {
        header_timeout: opts.header_timeout,
        keepalive_timeout: opts.keepalive_timeout,
        send_timeout: opts.send_timeout,
        max_head_bytes: opts.max_header_bytes,
        max_line_bytes: opts.max_url_bytes.min(opts.max_header_bytes),
    });
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder
        .timer(TokioTimer::new())
        // Off: `conn.rs` times heads from their first byte (hyper's timer would start when a
        // connection goes idle, capping the keep-alive timeout).
        .header_read_timeout(None)
        .keep_alive(true)
        // A backstop only: `conn.rs` refuses longer heads first, with a JSON 431.
        .max_header_size(opts.max_header_bytes + 4096)
        .max_buf_size((opts.max_header_bytes + 8192).max(16 * 1024));
    let mut shutdown = std::pin::pin!(shutdown);
    loop {
        // Accept, then wait for a slot: with listeners sharing `slots`, one waiting for a slot
        // before accepting could leave a connection in its backlog while the others hold every
        // slot idle in `accept`. So each listener holds at most one accepted connection
        // waiting for a slot, and at most `max_connections` are served.
        let (tcp, _peer) = tokio::select! {
            r = listener.accept() => match r {
                Ok(x) => x,
                Err(e) => {
                    tracing::warn!(error = %e, "accept failed");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            () = &mut shutdown => break,
        };
        let permit = tokio::select! {
            p = Arc::clone(&slots).acquire_owned() => match p { Ok(p) => p, Err(_) => break },
            () = &mut shutdown => break,
        };
        let _ = tcp.set_nodelay(true);
        let busy = Arc::new(conn::Busy::default());
        let metrics = opts.metrics.clone();
        let io = conn::ConnIo::new(tcp, Arc::clone(&limits), Arc::clone(&busy), metrics.clone());
        let svc = conn::ConnService { app: app.clone(), busy };
        let conn = graceful.watch(builder.serve_connection(TokioIo::new(io), svc));
        tokio::spawn(async move {
            if let Some(m) = &metrics {
                m.connections.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            }
            if let Err(e) = conn.await {
                tracing::debug!(error = %e, "connection ended with an error");
                // hyper's own parse errors (what `conn.rs` let through): a bare 400 or 431.
                if let Some(m) = &metrics {
                    let r = if e.is_parse_too_large() {
                        Some(metrics::Rejection::HeadersTooLarge)
                    } else if e.is_parse() {
                        Some(metrics::Rejection::Malformed)
                    } else {
                        None
                    };
                    if let Some(r) = r {
                        m.reject(r);
                        m.observe(metrics::Route::Other, r.status().unwrap_or(0), 0.0);
                    }
                }
            }
            if let Some(m) = &metrics {
                m.connections.fetch_sub(1, std::sync::atomic::Ordering::Relaxed);
            }
            drop(permit);
        });
    }
    drop(listener);
    tracing::info!("shutting down: no new connections");
    tokio::select! {
        () = graceful.shutdown() => tracing::info!("all connections closed"),
        () = tokio::time::sleep(opts.grace) => tracing::warn!("grace period over; closing remaining connections"),
    }
    Ok(())
}

/// Serves `app` on `addr` with `threads` single-threaded runtimes, each accepting on its own
/// `SO_REUSEPORT` listener (the kernel spreads connections over them): nginx's worker-per-core
/// model. One multi-threaded runtime spends much of a small request's time waking and parking
/// workers; measured on 2 cores with chunk-sized ranges it served about half the requests of this.
/// `on_bound` gets the bound address (useful with port 0). Blocks until `shutdown` completes and
/// every runtime has drained (see [`serve`]).
///
/// # Errors
/// Binding fails, or a runtime cannot start.
pub fn run_per_core(
    addr: std::net::SocketAddr,
    app: Router,
    threads: usize,
    opts: &ServeOptions,
    shutdown: impl Future<Output = ()>,
    on_bound: impl FnOnce(std::net::SocketAddr),
) -> io::Result<()> {
    let threads = threads.max(1);
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    // Bind every listener up front (the first one picks the port when `addr` has port 0).
    let listeners = rt.block_on(async {
        let mut bound = addr;
        let mut out = Vec::with_capacity(threads);
        for _ in 0..threads {
            let s = if bound.is_ipv4() { tokio::net::TcpSocket::new_v4()? } else { tokio::net::TcpSocket::new_v6()? };
            s.set_reuseaddr(true)?;
            #[cfg(unix)]
            if threads > 1 {
                s.set_reuseport(true)?;
            }
            s.bind(bound)?;
            let l = s.listen(1024)?;
            bound = l.local_addr()?;
            out.push(l.into_std()?);
        }
        io::Result::Ok((bound, out))
    });
    let (bound, listeners) = listeners?;
    on_bound(bound);
    let (tx, rx) = tokio::sync::watch::channel(false);
    let mut handles = Vec::with_capacity(threads);
    // One set of connection slots for every worker: `--max-connections` is the process's limit.
    let slots = Arc::new(tokio::sync::Semaphore::new(opts.max_connections.max(1)));
    for (i, l) in listeners.into_iter().enumerate() {
        let (app, opts, mut rx, slots) = (app.clone(), opts.clone(), rx.clone(), Arc::clone(&slots));
        let h = std::thread::Builder::new().name(format!("dms-worker-{i}")).spawn(move || -> io::Result<()> {
            let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
            rt.block_on(async move {
                let listener = tokio::net::TcpListener::from_std(l)?;
                let stop = async move {
                    let _ = rx.wait_for(|v| *v).await;
                };
                serve_with_slots(listener, app, stop, &opts, slots).await
            })
        })?;
        handles.push(h);
    }
    drop(rx);
    rt.block_on(shutdown);
    let _ = tx.send(true);
    let mut result = Ok(());
    for h in handles {
        match h.join() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => result = Err(e),
            Err(_) => result = Err(io::Error::other("a worker thread panicked")),
        }
    }
    result
}

/// Completes on SIGINT (Ctrl-C) or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => tracing::info!("SIGINT received"),
        () = term => tracing::info!("SIGTERM received"),
    }
}
