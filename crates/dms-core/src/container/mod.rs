//! The `.dms` container, version 2.6 (`MAJOR`.`MINOR`; byte layout: `docs/format.md`).
//!
//! A file is a fixed 32-byte preamble, a base layer of tagged sections (header, connectivity,
//! cluster table, side info, chunk index) and then the chunks: byte-aligned, individually
//! checksummed pieces of coefficient data, one per (cluster, band group, bit-plane level).
//! The preamble gives the base layer's size, so a client needs two range requests (or one
//! speculative one) to know where every chunk is; the file is immutable and range-addressable
//! like COPC and other cloud-optimized formats.

#![deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

mod read;
mod write;

pub use read::{parse_base, parse_head, parse_preamble};
pub use write::{write, write_base};

use crate::config::{Coder, SgwtConfig, Transform};

/// First four bytes of every `.dms` file (0x89 keeps text tools from taking it for text).
pub const MAGIC: [u8; 4] = [0x89, b'D', b'M', b'S'];
/// The major version this build reads and writes: a file of another one is refused
/// ([`crate::Error::UnsupportedVersion`]).
pub const MAJOR: u16 = 2;
/// 2.3: the optional RATE section (frames per second); 2.2 files are 2.3 files without it.
/// 2.4: predicted clusters (the CLUP section in place of CLUS); files without any are 2.3 files.
/// 2.5: the optional ATTR section (UVs, face labels: `attributes`); readers before it skip it
/// and decode the positions as before.
/// 2.6: band groups split by signal into several CSPECK streams (`ClusterRecord::split`, the high
/// bits of the cluster table's group byte); readers before it refuse such a file by its group
/// count. Files without a split cluster are written as 2.5, 2.4 or 2.3.
pub const MINOR: u16 = 6;
/// Size of the preamble in bytes (`docs/format.md`, 1).
pub const PREAMBLE_LEN: usize = 32;
/// Size of one INDX record in bytes (`docs/format.md`, 2.5).
pub const CHUNK_RECORD_LEN: usize = 28;
/// Size of one CLUS record in bytes (`docs/format.md`, 2.3); a CLUP record adds 2 (2.3a).
pub const CLUSTER_RECORD_LEN: usize = 16;

pub(crate) const TAG_HEAD: [u8; 4] = *b"HEAD";
pub(crate) const TAG_CONN: [u8; 4] = *b"CONN";
pub(crate) const TAG_CLUS: [u8; 4] = *b"CLUS";
pub(crate) const TAG_CLUP: [u8; 4] = *b"CLUP";
pub(crate) const TAG_SIDE: [u8; 4] = *b"SIDE";
pub(crate) const TAG_INDX: [u8; 4] = *b"INDX";
pub(crate) const TAG_RATE: [u8; 4] = *b"RATE";
pub(crate) const TAG_ATTR: [u8; 4] = *b"ATTR";

/// The frame rates a RATE section may hold (frames per second).
pub const FPS_RANGE: std::ops::RangeInclusive<f64> = 0.001..=1000.0;

/// The fixed-size start of a file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Preamble {
    /// Major version ([`MAJOR`]).
    pub major: u16,
    /// Minor version: the lowest that has what the file uses (this build writes 3, 4 or 5;
    /// `docs/format.md`, 1). Informational: readers skip the sections they do not know.
    pub minor: u16,
    /// Offset of the first chunk = size of preamble + base layer.
    pub base_len: u64,
    /// Total file size in bytes (>= `base_len`).
    pub file_len: u64,
    /// CRC-32 of bytes `[PREAMBLE_LEN, base_len)`, checked before any section is parsed.
    pub base_crc: u32,
}

/// Spatial transform id and its parameters, as stored.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TransformSpec {
    /// Transform 0: coefficients as they are, one band of N.
    None,
    /// Transform 1: the spectral graph wavelet transform, `scales + 1` bands of N
    /// (`docs/format.md`, 2.1).
    Sgwt {
        /// J, the number of wavelet scales (1 to 8).
        scales: u8,
        /// Chebyshev order of the analysis kernels (2 to 1000).
        order: u16,
        /// Chebyshev order of the dual synthesis kernels (2 to 2000).
        dual_order: u16,
        /// K = lambda_max / lambda_min (> 1).
        k: f64,
        /// The encoder's upper bound of the Laplacian spectrum (> 0): the decoder uses it as
        /// stored and never recomputes it, so both sides build the same kernels.
        lambda_max: f64,
    },
    /// `staged`: transform 3, the staged prediction of format 2.2 (`lifting::Predict`); 2 is
    /// the prediction from even neighbours only.
    Lifting {
        /// Lifting levels (1 to 16): `levels + 1` bands, coarse first.
        levels: u8,
        /// Transform 3 if true, transform 2 if false.
        staged: bool,
    },
}

/// The HEAD section.
#[derive(Debug, Clone, PartialEq)]
pub struct Header {
    /// N, the vertices of every frame.
    pub vertices: u32,
    /// F, the number of frames.
    pub frames: u32,
    /// T, the number of triangles in the CONN section.
    pub triangles: u32,
    /// The coefficient coder, stored as its id ([`coder_id`]).
    pub coder: Coder,
    /// q, the encoder's quantization bits (1 to 24). Informational: decoding uses `step`.
    pub quant_bits: u8,
    /// Q: number of bit-plane levels of the whole stream (level 0 has threshold 2^(Q-1)).
    pub levels: u8,
    /// Quantization step of the (weighted) coefficients, in position units.
    pub step: f64,
    /// Step the side info was quantized for (>= step when only the top planes are kept).
    pub side_step: f64,
    /// Bounding-box diagonal of the original (informational: relative error reports).
    pub bbox_diagonal: f64,
    /// The spatial transform and its parameters (`docs/format.md`, 2.1: bytes 12 and 40 on).
    pub transform: TransformSpec,
    /// Trajectory PCA of the three axes jointly (`pca::group_rows`) instead of per axis.
    pub joint: bool,
    /// Synthesis weight of every band: coefficients are `round(value * weight / step)`.
    pub weights: Vec<f32>,
    /// Frames per second (the RATE section, format 2.3), within [`FPS_RANGE`]; `None` when the
    /// input gave none (and in every earlier file).
    pub fps: Option<f64>,
}

/// A coder's id in the HEAD section (`docs/format.md`, 2.1): 0 range, 1 CSPECK raw bits,
/// 2 CSPECK adaptive (format 2.0), 3 CSPECK adaptive with sibling contexts (2.1).
///
/// ```
/// use dms_core::{container, Coder};
/// assert_eq!(container::coder_id(Coder::SpeckAdaptive), 3);
/// assert_eq!(container::coder_of_id(2), Some(Coder::SpeckAdaptive20));
/// assert_eq!(container::coder_of_id(4), None);
/// ```
pub fn coder_id(coder: Coder) -> u8 {
    match coder {
        Coder::Range => 0,
        Coder::Speck => 1,
        Coder::SpeckAdaptive20 => 2,
        Coder::SpeckAdaptive => 3,
    }
}

/// The coder of a HEAD id ([`coder_id`]), `None` for an id no version wrote.
pub fn coder_of_id(id: u8) -> Option<Coder> {
    Coder::ALL.into_iter().find(|&c| coder_id(c) == id)
}

impl From<TransformSpec> for Transform {
    /// The transform a stored one is, without what only the container needs (SGWT's
    /// lambda_max, lifting's prediction variant).
    ///
    /// ```
    /// use dms_core::{container::TransformSpec, Transform};
    /// let t = Transform::from(TransformSpec::Lifting { levels: 3, staged: true });
    /// assert_eq!(t, Transform::Lifting { levels: 3 });
    /// ```
    fn from(spec: TransformSpec) -> Transform {
        match spec {
            TransformSpec::None => Transform::None,
            TransformSpec::Sgwt { scales, order, dual_order, k, .. } => Transform::Sgwt(SgwtConfig { scales, k, order, dual_order }),
            TransformSpec::Lifting { levels, .. } => Transform::Lifting { levels },
        }
    }
}

/// One row of the CLUS section.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClusterRecord {
    /// First frame, from 0: cluster 0 starts at 0, every next one where the previous ends.
    pub start: u32,
    /// m, the number of frames (>= 1).
    pub len: u32,
    /// Principal trajectories kept per axis.
    pub components: [u16; 3],
    /// Bit planes of this cluster's coefficients (its first level is `levels - planes`).
    pub planes: u8,
    /// Band groups, 1 to the band count (`transform::group_bands`).
    pub groups: u8,
    /// CSPECK streams per band group, a power of two: 1, 2, 4 or 8 (format 2.6; 1 before). The
    /// file stores its log, so [`write()`] writes any other value as the power of two below it.
    /// Each group's signals are split by residue (`transform::stream_channels`), so that the
    /// streams a decoder runs on its cores hold about the same work. A cluster has
    /// `groups * split` streams.
    pub split: u8,
}

impl ClusterRecord {
    /// The cluster's CSPECK streams: `groups * split`. A chunk's `group` is its stream.
    ///
    /// ```
    /// use dms_core::container::ClusterRecord;
    /// let c = ClusterRecord { start: 0, len: 10, components: [4, 0, 0], planes: 12, groups: 2, split: 2 };
    /// assert_eq!(c.streams(), 4);
    /// ```
    pub fn streams(&self) -> usize {
        usize::from(self.groups) * usize::from(self.split)
    }
}

/// One row of the INDX section.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChunkRecord {
    /// File offset of the chunk's first byte: the first chunk starts at `base_len`, every next
    /// one where the previous ends.
    pub offset: u64,
    /// Length of the chunk in bytes.
    pub len: u32,
    /// CRC-32 (IEEE) of the chunk's bytes.
    pub crc: u32,
    /// The cluster it belongs to: an index into [`BaseLayer::clusters`].
    pub cluster: u16,
    /// Its band group, from 0 and below the cluster's `groups`. Group 0 holds the coarsest
    /// bands and carries the basis columns (`docs/format.md`, 2.3 and 3).
    pub group: u8,
    /// First bit-plane level (0 = most significant of the whole stream).
    pub level: u8,
    /// Number of consecutive levels in the chunk (>= 1). The encoder merges a plane that would
    /// raise the KG error with the next plane of its stream, so that the error never rises
    /// along the file order; the planes are then stored as `u32 length` + bytes, except the
    /// last, which takes the rest of the chunk.
    pub span: u8,
    /// KG error (percent) of the reconstruction from all chunks up to this one in file order;
    /// NaN if the encoder did not measure it.
    pub kg_after: f32,
}

/// Everything before the chunks.
#[derive(Debug, Clone, PartialEq)]
pub struct BaseLayer {
    /// The HEAD section, with the frame rate of the RATE section.
    pub header: Header,
    /// The CONN payload as stored: the coded triangles (`docs/format.md`, 2.2).
    pub connectivity: Vec<u8>,
    /// The cluster table (CLUS or CLUP), in frame order.
    pub clusters: Vec<ClusterRecord>,
    /// Per cluster, the key cluster it is predicted from (format 2.4, `predict.rs`): an earlier
    /// cluster that is not predicted itself. Empty, or all `None`, in a file without any.
    pub keys: Vec<Option<u16>>,
    /// One side-info blob per cluster.
    pub side: Vec<Vec<u8>>,
    /// The chunk index (INDX), in file order.
    pub chunks: Vec<ChunkRecord>,
    /// The ATTR section's payload (format 2.5, coded by `attributes`); empty when the file has
    /// none.
    pub attributes: Vec<u8>,
}

/// CRC-32 (IEEE 802.3), the checksum of every chunk and of the base layer.
pub fn crc32(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}

/// The units (one per level) of a chunk of `span` levels (format.md, sections 2.5 and 3). A length that runs past the
/// data yields what is there, which decodes as a cut plane.
pub fn split_units(data: &[u8], span: u8) -> Vec<&[u8]> {
    let mut out = Vec::with_capacity(span as usize);
    let mut rest = data;
    for _ in 1..span.max(1) {
        let Some((len, tail)) = rest.split_first_chunk::<4>() else { break };
        let len = (u32::from_le_bytes(*len) as usize).min(tail.len());
        let (plane, tail) = tail.split_at(len);
        out.push(plane);
        rest = tail;
    }
    out.push(rest);
    out
}

/// The inverse of [`split_units`].
pub fn join_units(planes: &[Vec<u8>]) -> Vec<u8> {
    let mut out = Vec::new();
    for (i, p) in planes.iter().enumerate() {
        if i + 1 < planes.len() {
            out.extend_from_slice(&(p.len() as u32).to_le_bytes());
        }
        out.extend_from_slice(p);
    }
    out
}

/// Where the first plane's coefficient bytes start in a chunk of `span` levels: after its
/// first unit's length (if `span > 1`), header and column blob (format.md, section 3).
pub fn plane_start(chunk: &[u8], span: u8) -> usize {
    let at = if span > 1 { 4 } else { 0 };
    let blob = chunk.get(at + 6..at + 10).and_then(|b| <[u8; 4]>::try_from(b).ok()).map_or(0, |b| u32::from_le_bytes(b) as usize);
    at + 10 + blob
}

/// Bytes of basis columns (side info) a chunk carries.
pub fn column_bytes(chunk: &[u8], span: u8) -> u64 {
    split_units(chunk, span)
        .iter()
        .map(|u| u.get(6..10).and_then(|b| <[u8; 4]>::try_from(b).ok()).map_or(0, |b| 10 + u32::from_le_bytes(b) as u64))
        .sum()
}
