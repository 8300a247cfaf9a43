//! `dms`: batch encode, decode, inspect, evaluate and fetch dynamic mesh sequence streams.
//!
//! Exit codes: 0 success, 2 any error (bad input, bad settings, unreadable or corrupt file).
//! Outputs are written to a temporary name and renamed into place: an error never leaves a
//! half-written file.

#[macro_use]
mod output;
mod decode;
mod encode;
mod eval;
mod fetch;
mod http;
mod info;
mod input;
mod plot;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "dms", version, about = "Dynamic mesh sequence codec with progressive streaming")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Encode a mesh sequence (OBJ directory, glob, list file, .pc2 + --faces, or builtin:NAME).
    Encode(encode::Args),
    /// Decode a .dms file (or a prefix of it) to OBJ frames or a .pc2 point cache.
    Decode(decode::Args),
    /// Describe a .dms file: sizes, clusters, chunks.
    Info(info::Args),
    /// Encode at several settings, decode, and print a rate-distortion table.
    Eval(eval::Args),
    /// Download a .dms stream by byte range (dms-server or any HTTP server), decode, write.
    Fetch(fetch::Args),
}

fn main() -> ExitCode {
    return_large_blocks();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Encode(a) => encode::run(a),
        Command::Decode(a) => decode::run(a),
        Command::Info(a) => info::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Fetch(a) => fetch::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// Makes glibc give every block of 4 MiB or more its own mapping, returned to the system when
/// freed. Its default threshold grows to 32 MiB after the first such free, after which the
/// encoder's cluster-sized matrices (3030 vertices x 250 frames: 18 MB of trajectories, 14 MB
/// of eigensolver workspace per worker) came from the heap and fragmented it: the default
/// encode of `builtin:wander:3030x4000` peaked at 176 MB against 85 MB at 400 frames; with
/// this, 108 against 73 MB, for 13 % more wall time (fresh pages are zeroed; a 1 MiB threshold
/// cost 30 %). See docs/experiments.md, 2026-12-19.
fn return_large_blocks() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets a malloc parameter; called first thing in main, before any
    // other thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 4 << 20);
    }
}
