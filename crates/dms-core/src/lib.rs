//! dms-core: a codec for dynamic mesh sequences (one fixed triangle connectivity, F frames of N
//! vertex positions) with progressive, byte-range-addressable streams.
//!
//! Based on: B. Yang et al., "Compressed Dynamic Mesh Sequence for Progressive Streaming"
//! (temporal frame clustering, coordinate decorrelation, trajectory PCA, spectral graph wavelets,
//! CSPECK). The pipeline stages are modules named after the paper's steps; see `docs/` for the
//! file format.

#![forbid(unsafe_code)]
// Every public item is documented; the `bench` feature exposes internal stages to the benches only.
#![cfg_attr(not(feature = "bench"), deny(missing_docs))]

mod config;
mod decode;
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
pub mod container;
pub mod sparse;
pub mod synth;
#[cfg(feature = "io")]
pub mod io;

/// Declares pipeline-stage modules: private, public only for benches and fuzzing (rav1e's way).
macro_rules! stages {
    ($($(#[$m:meta])* $name:ident),* $(,)?) => {$(
        $(#[$m])* #[cfg(feature = "bench")] pub mod $name;
        $(#[$m])* #[cfg(not(feature = "bench"))] #[allow(dead_code)] mod $name;
    )*};
}

stages!(entropy, cluster, pca, graph, sgwt, lifting, speck, connectivity);
pub mod metrics;
#[cfg(feature = "fuzzing")]
#[doc(hidden)]
pub mod fuzzing;

pub use config::{Budget, Clusters, Coder, Components, EncoderConfig, Limits, SgwtConfig, Trajectories, Transform};
pub use decode::ChunkProblem;
pub use encode::{encode, encode_source, encode_to, Encoded};
pub use progressive::{coder_name, decode, decode_prefix, ChunkId, Event, FileInfo, ProgressiveDecoder, Want};
pub use error::{
    ConfigError, Error, FormatError, FormatErrorKind, InputError, InputErrorKind, Location, Result,
};
pub use sequence::{Cleanup, Frame, Sequence, MAX_VERTICES};
pub use reconstruction::Reconstruction;
pub use source::FrameSource;
