//! `dms-server --root DIR [--listen ADDR]`: serves every `.dms` file of DIR (see docs/http-api.md).

use anyhow::{Context, Result};
use clap::Parser;
use dms_server::{AppState, Config, ServeOptions};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Parser)]
#[command(name = "dms-server", version, about = "Serves .dms dynamic mesh sequences over HTTP with byte ranges")]
struct Args {
    /// Directory whose *.dms files are served (not recursive).
    #[arg(long)]
    root: Option<PathBuf>,
    /// Object store URL instead of a directory: s3://bucket/prefix, gs://..., az://..., file:///...
    /// (credentials and endpoint from the usual environment, e.g. AWS_ENDPOINT, AWS_ACCESS_KEY_ID).
    #[cfg(feature = "object-store")]
    #[arg(long, conflicts_with = "root")]
    store: Option<String>,
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:8080")]
    listen: SocketAddr,
    /// Cache-Control max-age (seconds) of unversioned stream URLs.
    #[arg(long, default_value_t = 60)]
    max_age: u32,
    /// Seconds a handler may take to produce the response headers.
    #[arg(long, default_value_t = 30)]
    timeout: u64,
    /// Requests handled at once.
    #[arg(long, default_value_t = 1024)]
    concurrency: usize,
    /// Open connections at most, for the whole process (all worker threads together).
    #[arg(long, default_value_t = 4096)]
    max_connections: usize,
    /// Seconds a response write may make no progress before the connection is closed (nginx's
    /// send_timeout: a client that stops reading frees its connection).
    #[arg(long, default_value_t = 60)]
    send_timeout: u64,
    /// Seconds an idle keep-alive connection is kept open.
    #[arg(long, default_value_t = 75)]
    keepalive_timeout: u64,
    /// Seconds a request's headers may take to arrive, from their first byte (408 after).
    #[arg(long, default_value_t = 10)]
    header_timeout: u64,
    /// Seconds open responses get to finish after SIGINT/SIGTERM.
    #[arg(long, default_value_t = 10)]
    grace: u64,
    /// Serve the browser viewer at `/` from this directory instead of the built-in one
    /// (development: normally `web/viewer`; files are read on each request).
    #[arg(long)]
    web: Option<PathBuf>,
    /// Worker threads, each a single-threaded runtime with its own listener (default: one per core).
    #[arg(long)]
    threads: Option<usize>,
    /// Largest base layer read from a file (bytes; K, M, G suffixes are powers of 1024): a file
    /// whose preamble claims more is refused (500) after reading its 32-byte preamble.
    #[arg(long, default_value = "16M", value_parser = parse_size)]
    max_base_layer: u64,
}

/// `4096`, `64K`, `16M`, `1G` (also `KiB`, `MiB`, `GiB`): bytes, suffixes in powers of 1024.
fn parse_size(s: &str) -> Result<u64, String> {
    let t = s.trim();
    let split = t.find(|c: char| !c.is_ascii_digit()).unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    let n: u64 = num.parse().map_err(|_| format!("{s:?} is not a size (expected e.g. 4096, 64K, 16M, 1G)"))?;
    let shift = match unit.trim().to_ascii_uppercase().as_str() {
        "" | "B" => 0,
        "K" | "KB" | "KIB" => 10,
        "M" | "MB" | "MIB" => 20,
        "G" | "GB" | "GIB" => 30,
        u => return Err(format!("unknown size unit {u:?} in {s:?} (expected K, M or G)")),
    };
    n.checked_mul(1 << shift).ok_or_else(|| format!("{s:?} is too large"))
}

#[cfg(feature = "object-store")]
impl Args {
    fn store(&self) -> Option<&str> {
        self.store.as_deref()
    }
}

fn main() -> Result<()> {
    let args = Args::parse();
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info,tower_http=warn".into()))
        .with_writer(std::io::stderr)
        // Colours only for a terminal that has not asked for none: a log written to a file or
        // a pipe stays plain text.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()) && std::env::var_os("NO_COLOR").is_none())
        .init();
    let config = Config {
        max_age: args.max_age,
        request_timeout: Duration::from_secs(args.timeout),
        concurrency: args.concurrency,
        max_base_bytes: args.max_base_layer,
        ..Config::default()
    };
    let secs = |name: &str, s: u64| if s == 0 { anyhow::bail!("--{name} must be at least 1 second") } else { Ok(Duration::from_secs(s)) };
    let mut opts = ServeOptions {
        max_connections: args.max_connections,
        grace: Duration::from_secs(args.grace),
        send_timeout: secs("send-timeout", args.send_timeout)?,
        keepalive_timeout: secs("keepalive-timeout", args.keepalive_timeout)?,
        header_timeout: secs("header-timeout", args.header_timeout)?,
        ..Default::default()
    };
    let threads = args.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    #[cfg(feature = "object-store")]
    if let Some(url) = args.store() {
        // Network-bound reads: one multi-threaded runtime, whose HTTP client pool it owns.
        let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(threads).enable_all().build()?;
        return rt.block_on(async {
            let backend = dms_server::ObjectStoreBackend::from_url(url).with_context(|| format!("opening store {url}"))?;
            let state = AppState::new(std::sync::Arc::new(backend), config);
            opts.metrics = Some(state.metrics_handle());
            let listener = tokio::net::TcpListener::bind(args.listen).await.with_context(|| format!("binding {}", args.listen))?;
            tracing::info!("serving {} on http://{}", state.store().describe(), listener.local_addr()?);
            dms_server::serve(listener, dms_server::viewer::with_viewer(dms_server::app(state), args.web.as_deref()), dms_server::shutdown_signal(), &opts).await?;
            Ok(())
        });
    }
    let Some(root) = &args.root else { anyhow::bail!("give --root DIR") };
    let state = AppState::dir(root, config).with_context(|| format!("serving {}", root.display()))?;
    let describe = state.store().describe();
    opts.metrics = Some(state.metrics_handle());
    // Local files: one single-threaded runtime per core, each with its own listener.
    dms_server::run_per_core(args.listen, dms_server::viewer::with_viewer(dms_server::app(state), args.web.as_deref()), threads, &opts, dms_server::shutdown_signal(), |addr| {
        tracing::info!("serving {describe} on http://{addr} ({threads} worker threads)");
    })
    .with_context(|| format!("serving on {}", args.listen))
}
