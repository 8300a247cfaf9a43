//! Encoder settings and decoder limits.

use crate::error::ConfigError;

/// How many temporal clusters (paper eq. 8).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Clusters {
    /// Try several K (1 included) and keep the one whose file is smallest at this quality.
    Auto,
    /// At most this many (fewer if the sequence is too short for `min_cluster_len`).
    Fixed(usize),
}

/// How many principal trajectories p per axis and cluster.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Components {
    /// Keep component j while its RMS coefficient is at least two quantization steps: a smaller
    /// one quantizes mostly to zero or one and its basis column would cost more than it restores.
    Auto,
    /// Exactly this many (capped at min(m, N)).
    Fixed(usize),
}

/// The spatial transform applied to each PCA coefficient signal on the mesh graph.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Transform {
    /// Coefficients coded as they are, vertices in a locality-preserving order.
    None,
    /// The paper's spectral graph wavelet transform (Hammond et al. 2011): J + 1 bands of N.
    Sgwt(SgwtConfig),
    /// A critically sampled multilevel lifting transform on the mesh graph (`lifting.rs`).
    Lifting {
        /// Lifting levels, 1 to 16: `levels + 1` bands (the default: 4).
        levels: u8,
    },
}

/// SGWT settings (the paper's: J = 4, K = 20).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SgwtConfig {
    /// J, the number of wavelet scales (bands = J + 1).
    pub scales: u8,
    /// lambda_max / lambda_min.
    pub k: f64,
    /// Chebyshev order of the analysis kernels.
    pub order: u16,
    /// Chebyshev order of the canonical dual synthesis kernels.
    pub dual_order: u16,
}

impl Default for SgwtConfig {
    fn default() -> Self {
        SgwtConfig { scales: 4, k: 20.0, order: 50, dual_order: 150 }
    }
}

/// How quantized coefficients are entropy coded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Coder {
    /// Adaptive range coding of each quantized coefficient: one chunk per cluster, not embedded.
    Range,
    /// CSPECK bit planes: one chunk per (cluster, bit plane), any prefix decodes.
    Speck,
    /// CSPECK with its symbols range coded by adaptive context models (carried from plane to
    /// plane of a stream): the same embedding, 5-7 % smaller (cow, lifting: 0.72 / 0.28 / 0.096
    /// % KG at 1.21 / 2.68 / 5.74 bpfv against 0.77 / 0.31 / 0.108 with raw bits), and every
    /// significance bit conditioned on the same vertices of the previous PCA signals (1.5-5 %
    /// lower KG at equal rate; `speck::Lists::siblings`). The default.
    SpeckAdaptive,
}

impl Coder {
    /// Whether the coder is embedded (bit planes, prefixes decode).
    pub fn is_embedded(self) -> bool {
        self != Coder::Range
    }
}

/// A size or quality target for the whole file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Budget {
    /// At most this many bytes, base layer included.
    Bytes(u64),
    /// At most this many bits per frame and vertex, whole file counted.
    Bpfv(f64),
    /// The smallest prefix whose KG error (percent) is at most this.
    Kg(f64),
}

/// Encoder settings. `Default` is the recommended configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct EncoderConfig {
    /// How many temporal clusters K (the default: 1, split further by `max_cluster_len`).
    pub clusters: Clusters,
    /// Shortest cluster, in frames.
    pub min_cluster_len: usize,
    /// Longest cluster, in frames: longer clusters are split at their frame of largest
    /// centroid curvature. A cluster's PCA costs O(N m^2 + m^3) for m frames, so this bound
    /// makes an encode's cost linear in F and its memory independent of F.
    pub max_cluster_len: usize,
    /// Principal trajectories per axis (per group: see `trajectories`).
    pub components: Components,
    /// Trajectory PCA per axis (the paper) or of the three axes jointly. `None`: the measured
    /// best for the transform (joint; per axis for the paper's SGWT mode).
    pub trajectories: Option<Trajectories>,
    /// The spatial transform (the default: lifting with 4 levels).
    pub transform: Transform,
    /// How the coefficients are coded (the default: [`Coder::SpeckAdaptive`]).
    pub coder: Coder,
    /// q: the quantization step is max |PCA coefficient| / 2^q. Under a budget that the finest
    /// step cannot use (`Budget` above the file with every level at q), the encoder raises q by 2s.
    pub quant_bits: u8,
    /// Keep only the first N bit planes (the paper's sm). `None` keeps all.
    pub planes: Option<u8>,
    /// A size or quality target for the whole file (needs an embedded coder). `None`: no
    /// target; `quant_bits` and `planes` alone set the file's size.
    pub budget: Option<Budget>,
    /// Band weights are (RMS synthesis gain)^weighting: 1 spends bits where they lower the
    /// reconstruction error most, 0 ignores the transform's gains. `None`: the transform's
    /// measured best (lifting 1; SGWT 0.5, which tied with 0 and beat 1 on cow).
    pub weighting: Option<f64>,
    /// One CSPECK stream (and chunk per level) per band instead of one per cluster, so that a
    /// client can fetch the low-frequency bands first (`dms fetch --order band`). Costs a few
    /// bytes per chunk.
    pub band_chunks: bool,
    /// Clusters may be predicted from an earlier key cluster (format 2.4): each cluster after
    /// the first codes its coefficients as the residual of the best key's prediction where
    /// that is estimated to save bits: long sequences cost up to 60 % less (`docs/experiments.md`,
    /// 2026-12-22). Off writes a 2.3 file (for readers older than 2.4).
    pub prediction: bool,
}

impl Default for EncoderConfig {
    fn default() -> Self {
        EncoderConfig {
            clusters: Clusters::Fixed(1),
            min_cluster_len: 10,
            max_cluster_len: 256,
            components: Components::Auto,
            trajectories: None,
            transform: Transform::Lifting { levels: 4 },
            coder: Coder::SpeckAdaptive,
            quant_bits: 16,
            planes: None,
            budget: None,
            weighting: None,
            band_chunks: false,
            prediction: true,
        }
    }
}

/// Largest `quant_bits`: a step of 2^-24 of the largest coefficient is below f32 precision.
pub const MAX_QUANT_BITS: u8 = 24;

/// How trajectories are grouped for PCA (`pca::group_rows`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trajectories {
    /// Three PCAs of m-frame trajectories, one per (decorrelated) axis: the paper's method.
    PerAxis,
    /// One PCA of 3m-entry trajectories (x, y, z stacked): principal motions that move a vertex
    /// in several axes at once cost one component instead of up to three. On cow (lifting, KG %
    /// at 1.21 / 2.68 bpfv): 0.39 / 0.148 against 0.625 / 0.264 per axis.
    Joint,
}

impl Transform {
    /// The trajectory grouping measured best for this transform (see `trajectories`); SGWT
    /// keeps the paper's per-axis PCA so that its mode stays the paper's method.
    pub fn default_trajectories(&self) -> Trajectories {
        match self {
            Transform::Sgwt(_) => Trajectories::PerAxis,
            _ => Trajectories::Joint,
        }
    }

    /// The band weighting exponent measured best for this transform (see `weighting`).
    pub fn default_weighting(&self) -> f64 {
        match self {
            Transform::Sgwt(_) => 0.5,
            _ => 1.0,
        }
    }
}

impl EncoderConfig {
    /// The paper's configuration: K = 6 clusters, SGWT with J = 4, CSPECK.
    pub fn paper() -> Self {
        EncoderConfig {
            clusters: Clusters::Fixed(6),
            transform: Transform::Sgwt(SgwtConfig::default()),
            ..EncoderConfig::default()
        }
    }

    /// Checks every field's range.
    ///
    /// # Errors
    /// [`ConfigError`] naming the field and its allowed range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |s: String| Err(ConfigError(s));
        if let Clusters::Fixed(k) = self.clusters {
            if !(1..=4096).contains(&k) {
                return bad(format!("clusters {k} (expected 1..=4096)"));
            }
        }
        if self.min_cluster_len == 0 {
            return bad("min_cluster_len 0 (expected >= 1)".into());
        }
        if !(1..=1 << 16).contains(&self.max_cluster_len) {
            return bad(format!("max_cluster_len {} (expected 1..=65536)", self.max_cluster_len));
        }
        if let Components::Fixed(p) = self.components {
            if p > 4096 {
                return bad(format!("components {p} (expected 0..=4096)"));
            }
        }
        if !(1..=MAX_QUANT_BITS).contains(&self.quant_bits) {
            return bad(format!("quant_bits {} (expected 1..={MAX_QUANT_BITS})", self.quant_bits));
        }
        if let Some(p) = self.planes {
            if p == 0 {
                return bad("planes 0 (expected >= 1)".into());
            }
            if !self.coder.is_embedded() {
                return bad("planes needs the speck coder (the range coder is not embedded)".into());
            }
        }
        if let Transform::Sgwt(s) = self.transform {
            if !(1..=8).contains(&s.scales) {
                return bad(format!("sgwt scales {} (expected 1..=8)", s.scales));
            }
            if !(s.k.is_finite() && s.k > 1.0 && s.k <= 1e4) {
                return bad(format!("sgwt k {} (expected 1 < k <= 10000)", s.k));
            }
            if !(2..=1000).contains(&s.order) || !(2..=2000).contains(&s.dual_order) {
                return bad(format!("sgwt orders {}/{} (expected 2..=1000 / 2..=2000)", s.order, s.dual_order));
            }
        }
        if let Transform::Lifting { levels } = self.transform {
            if !(1..=16).contains(&levels) {
                return bad(format!("lifting levels {levels} (expected 1..=16)"));
            }
        }
        if let Some(w) = self.weighting.filter(|w| !(0.0..=2.0).contains(w)) {
            return bad(format!("weighting {w} (expected 0..=2)"));
        }
        if self.band_chunks && !self.coder.is_embedded() {
            return bad("band_chunks needs the speck coder".into());
        }
        match self.budget {
            Some(Budget::Bytes(0)) => return bad("byte budget 0 (expected > 0)".into()),
            Some(Budget::Bpfv(r)) if !(r.is_finite() && r > 0.0) => {
                return bad(format!("bpfv {r} (expected a finite rate > 0)"));
            }
            // KG is a percentage of the motion's energy: 100 % is what a decoder that knows
            // nothing but the per-frame centroids reaches, so a target at or above it asks for
            // nothing.
            Some(Budget::Kg(e)) if !(e.is_finite() && e > 0.0 && e < 100.0) => {
                return bad(format!("kg target {e} (expected a percentage above 0 and below 100)"));
            }
            Some(_) if !self.coder.is_embedded() => {
                return bad("a byte, bpfv or kg budget needs the speck coder".into());
            }
            _ => {}
        }
        Ok(())
    }
}

/// Bounds a decoder enforces on untrusted streams before it allocates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Largest N (`docs/format.md`, 2.1).
    pub max_vertices: u64,
    /// Largest F.
    pub max_frames: u64,
    /// Largest T, the number of triangles.
    pub max_triangles: u64,
    /// N * F, the number of decoded positions.
    pub max_positions: u64,
    /// The whole file.
    pub max_bytes: u64,
}

impl Default for Limits {
    /// Generous enough for film-sized caches (2^28 positions = 3 GiB of f32 output).
    fn default() -> Self {
        Limits {
            max_vertices: 1 << 24,
            max_frames: 1 << 20,
            max_triangles: 1 << 25,
            max_positions: 1 << 28,
            max_bytes: 1 << 34,
        }
    }
}
