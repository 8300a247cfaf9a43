//! dms-core: a codec for dynamic mesh sequences (one fixed triangle connectivity, F frames of N
//! vertex positions) with progressive, byte-range-addressable streams.
//!
//! Based on: B. Yang et al., "Compressed Dynamic Mesh Sequence for Progressive Streaming"
//! (temporal frame clustering, coordinate decorrelation, trajectory PCA, spectral graph wavelets,
//! CSPECK). The pipeline stages are modules named after the paper's steps; `docs/format.md` in
//! the repository gives the file format byte by byte.
//!
//! Encode, then decode progressively: ask the decoder which byte ranges it wants, feed it what
//! arrives, and draw whenever you like.
//!
//! ```
//! use dms_core::{encode, EncoderConfig, Limits, ProgressiveDecoder, Want};
//!
//! let seq = dms_core::synth::twisting_cylinder(12, 16, 30);
//! let file = encode(&seq, &EncoderConfig::default())?;
//! let get = |r: &std::ops::Range<u64>| &file[r.start as usize..r.end as usize]; // a range request
//!
//! let mut dec = ProgressiveDecoder::new(Limits::default());
//! while dec.info().is_none() {
//!     // The preamble, then the base layer: the whole animation, coarsely.
//!     let r = dec.next_wanted().unwrap();
//!     dec.feed(r.start, get(&r))?;
//! }
//! for r in dec.wanted(Want::Kg(1.0)) {
//!     // The chunks up to the first whose recorded KG error is 1 % or less.
//!     dec.feed(r.start, get(&r))?;
//! }
//! let coarse = dec.frames().unwrap().to_vec(); // every frame, at KG <= 1 %
//! for level in 1..=dec.info().unwrap().levels {
//!     // The rest, one bit-plane level of every cluster at a time.
//!     for r in dec.wanted(Want::Levels(level)) {
//!         dec.feed(r.start, get(&r))?;
//!     }
//! }
//! assert!(dec.is_complete());
//! assert_eq!(coarse.len(), seq.vertex_count() * seq.frame_count());
//! # Ok::<(), dms_core::Error>(())
//! ```

#![forbid(unsafe_code)]
// Every public item is documented; the `bench` feature exposes internal stages to the benches only.
#![cfg_attr(not(feature = "bench"), deny(missing_docs))]

mod config;
mod model;
mod encode;
mod error;
mod plain;
mod predict;
mod progressive;
mod reconstruction;
mod sequence;
pub mod source;
pub mod attributes;
mod side;
mod transform;
pub mod byteranges;
pub mod container;
pub mod sparse;
pub mod synth;
#[cfg(feature = "io")]
pub mod io;

/// Declares pipeline-stage modules: private, public only for benches and fuzzing (rav1e's way).
macro_rules! stages {
    ($($(#[$m:meta])* $name:ident),* $(,)?) => {$(
        $(#[$m])* #[cfg(feature = "bench")] pub mod $name;
        $(#[$m])* #[cfg(not(feature = "bench"))] mod $name;
    )*};
}

stages!(entropy, cluster, pca, graph, sgwt, lifting, speck, connectivity);
pub mod metrics;
#[cfg(feature = "fuzzing")]
#[doc(hidden)]
pub mod fuzzing;

/// The README's Rust example, run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../../../README.md")]
struct ReadmeDoctests;

pub use config::{Budget, Clusters, Coder, Components, EncoderConfig, Limits, SgwtConfig, Trajectories, Transform};
pub use model::{ChunkProblem, Refresh};
pub use encode::{encode, encode_source, encode_to, Encoded};
pub use progressive::{decode, decode_prefix, ChunkId, Event, FileInfo, ProgressiveDecoder, Want};
pub use error::{
    ConfigError, Error, FormatError, FormatErrorKind, InputError, InputErrorKind, Location, Result,
};
pub use sequence::{Cleanup, Frame, Sequence, MAX_VERTICES};
pub use reconstruction::Reconstruction;
pub use source::FrameSource;
