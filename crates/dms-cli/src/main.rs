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
mod materials;
mod memory;
mod plot;
mod usd;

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
    /// Encode a mesh sequence (OBJ frames, .pc2/.mdd + --faces, glTF, USD, or builtin:NAME).
    Encode(encode::Args),
    /// Decode a .dms file (or a prefix of it) to OBJ frames, PC2, MDD, glTF or USD.
    Decode(decode::Args),
    /// Describe a .dms file: sizes, clusters, chunks.
    Info(info::Args),
    /// Encode at several settings, decode, and print a rate-distortion table.
    Eval(eval::Args),
    /// Download a .dms stream by byte range (dms-server or any HTTP server), decode, write.
    Fetch(fetch::Args),
}

fn main() -> ExitCode {
    memory::return_large_blocks();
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

