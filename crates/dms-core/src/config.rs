//! Encoder settings and decoder limits.

use crate::error::{ConfigError, Error};
use std::fmt;
use std::str::FromStr;

/// `with_*` methods that set one field each and return the value (rav1e's builder style),
/// each with its doctest.
macro_rules! builders {
    ($ty:ident { $($(#[$doc:meta])* $name:ident($field:ident: $arg:ty) $(into $opt:ty)?, $example:literal => $expect:literal;)* }) => {
        impl $ty {$(
            #[doc = concat!("Sets [`", stringify!($field), "`](Self::", stringify!($field), ").")]
            $(#[$doc])*
            #[doc = ""]
            #[doc = "```"]
            #[doc = "use dms_core::*;"]
            #[doc = concat!("let c = ", stringify!($ty), "::default().", stringify!($name), "(", $example, ");")]
            #[doc = concat!("assert_eq!(c.", stringify!($field), ", ", $expect, ");")]
            #[doc = "```"]
            #[must_use]
            pub fn $name(mut self, $field: builders!(@arg $arg $(, $opt)?)) -> Self {
                self.$field = builders!(@set $field $(, $opt)?);
                self
            }
        )*}
    };
    (@arg $arg:ty) => { $arg };
    (@arg $arg:ty, $opt:ty) => { impl Into<$opt> };
    (@set $field:ident) => { $field };
    (@set $field:ident, $opt:ty) => { $field.into() };
}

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

/// The spatial transform applied to each PCA coefficient signal on the mesh graph: the
/// encoder's choice ([`EncoderConfig::transform`]) and what a file was coded with
/// ([`crate::FileInfo::transform`]). Displays as its name ([`Transform::name`]).
///
/// ```
/// use dms_core::{SgwtConfig, Transform};
/// assert_eq!(Transform::Lifting { levels: 4 }.to_string(), "lifting");
/// assert_eq!(Transform::Sgwt(SgwtConfig::default()).name(), "sgwt");
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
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

/// SGWT settings. `Default` is the paper's J = 4, K = 20 with Chebyshev orders 50 and 150:
/// the one place these defaults are written (the transform's own parameters start from it).
///
/// ```
/// use dms_core::{SgwtConfig, Transform};
/// let sgwt = SgwtConfig::default().with_scales(3).with_order(40);
/// assert_eq!((sgwt.scales, sgwt.k, sgwt.order, sgwt.dual_order), (3, 20.0, 40, 150));
/// let transform = Transform::Sgwt(sgwt);
/// # assert_eq!(transform.name(), "sgwt");
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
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

builders!(SgwtConfig {
    with_scales(scales: u8), "3" => "3";
    with_k(k: f64), "10.0" => "10.0";
    with_order(order: u16), "40" => "40";
    with_dual_order(dual_order: u16), "120" => "120";
});

/// How quantized coefficients are entropy coded: the encoder's choice
/// ([`EncoderConfig::coder`]) and what a file was coded with ([`crate::FileInfo::coder`]; the
/// container stores it as a one-byte id, `docs/format.md`, 2.1). Displays and parses as the
/// CLI spells it: "range", "speck", "speck-adaptive", "speck-adaptive-2.0".
///
/// ```
/// use dms_core::Coder;
/// assert_eq!(Coder::default(), Coder::SpeckAdaptive);
/// assert_eq!(Coder::SpeckAdaptive.to_string(), "speck-adaptive");
/// assert_eq!("speck-adaptive-2.0".parse::<Coder>().unwrap(), Coder::SpeckAdaptive20);
/// assert!("adaptive".parse::<Coder>().is_err());
/// assert!(Coder::Speck.is_embedded() && !Coder::Range.is_embedded());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[non_exhaustive]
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
    #[default]
    SpeckAdaptive,
    /// What format 2.0 wrote for [`Coder::SpeckAdaptive`]: the adaptive context models without
    /// the sibling contexts, "speck-adaptive-2.0". Decoders read such files; the encoder writes
    /// it when asked, at 1.5-5 % higher KG for the rate.
    SpeckAdaptive20,
}

impl Coder {
    /// Every coder, in the order of their container ids.
    pub(crate) const ALL: [Coder; 4] = [Coder::Range, Coder::Speck, Coder::SpeckAdaptive20, Coder::SpeckAdaptive];

    /// Whether the coder is embedded (bit planes, prefixes decode).
    pub fn is_embedded(self) -> bool {
        self != Coder::Range
    }

    /// The name as the CLI spells it (what `Display` writes and `FromStr` reads).
    ///
    /// ```
    /// assert_eq!(dms_core::Coder::Range.name(), "range");
    /// ```
    pub fn name(self) -> &'static str {
        match self {
            Coder::Range => "range",
            Coder::Speck => "speck",
            Coder::SpeckAdaptive => "speck-adaptive",
            Coder::SpeckAdaptive20 => "speck-adaptive-2.0",
        }
    }

    /// The CSPECK bit coder, `None` for the range coder.
    pub(crate) fn bit_coder(self) -> Option<crate::speck::BitCoder> {
        match self {
            Coder::Range => None,
            Coder::Speck => Some(crate::speck::BitCoder::Raw),
            Coder::SpeckAdaptive20 => Some(crate::speck::BitCoder::Adaptive),
            Coder::SpeckAdaptive => Some(crate::speck::BitCoder::Siblings),
        }
    }
}

impl fmt::Display for Coder {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Coder {
    type Err = ConfigError;

    /// A coder by its [`Coder::name`].
    fn from_str(s: &str) -> Result<Self, ConfigError> {
        Coder::ALL.into_iter().find(|c| c.name() == s).ok_or_else(|| {
            let names: Vec<&str> = Coder::ALL.iter().map(|c| c.name()).collect();
            ConfigError(format!("unknown coder {s:?} (expected one of {})", names.join(", ")))
        })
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

/// Encoder settings. `Default` is the recommended configuration; the `with_*` methods change
/// one setting each, and the fields say what is set.
///
/// ```
/// use dms_core::{encode, synth, Budget, EncoderConfig, Transform};
/// let cfg = EncoderConfig::default().with_budget(Budget::Bpfv(1.21)).with_transform(Transform::None);
/// assert_eq!((cfg.budget, cfg.transform), (Some(Budget::Bpfv(1.21)), Transform::None));
/// let seq = synth::twisting_cylinder(16, 24, 60);
/// let file = encode(&seq, &cfg).unwrap();
/// assert!(dms_core::metrics::bpfv(file.len() as u64, seq.vertex_count(), seq.frame_count()) <= 1.21);
/// ```
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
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

builders!(EncoderConfig {
    with_clusters(clusters: Clusters), "Clusters::Auto" => "Clusters::Auto";
    with_min_cluster_len(min_cluster_len: usize), "4" => "4";
    with_max_cluster_len(max_cluster_len: usize), "100" => "100";
    with_components(components: Components), "Components::Fixed(8)" => "Components::Fixed(8)";
    /// `None` restores the transform's default.
    with_trajectories(trajectories: Trajectories) into Option<Trajectories>, "Trajectories::PerAxis" => "Some(Trajectories::PerAxis)";
    with_transform(transform: Transform), "Transform::Sgwt(SgwtConfig::default())" => "Transform::Sgwt(SgwtConfig::default())";
    with_coder(coder: Coder), "Coder::Range" => "Coder::Range";
    with_quant_bits(quant_bits: u8), "12" => "12";
    /// `None` keeps every plane.
    with_planes(planes: u8) into Option<u8>, "6" => "Some(6)";
    /// `None` removes the target.
    with_budget(budget: Budget) into Option<Budget>, "Budget::Kg(0.5)" => "Some(Budget::Kg(0.5))";
    /// `None` restores the transform's default.
    with_weighting(weighting: f64) into Option<f64>, "0.5" => "Some(0.5)";
    with_band_chunks(band_chunks: bool), "true" => "true";
    with_prediction(prediction: bool), "false" => "false";
});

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

    /// The name as the CLI spells it: "none", "sgwt" or "lifting" (what `Display` writes).
    ///
    /// ```
    /// assert_eq!(dms_core::Transform::None.name(), "none");
    /// ```
    pub fn name(&self) -> &'static str {
        match self {
            Transform::None => "none",
            Transform::Sgwt(_) => "sgwt",
            Transform::Lifting { .. } => "lifting",
        }
    }
}

impl fmt::Display for Transform {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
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

/// Bounds a decoder enforces on untrusted streams before it allocates. The encoder holds its
/// input to the defaults, so that every file it writes is one a default decoder reads.
///
/// ```
/// use dms_core::Limits;
/// let browser = Limits::default().with_max_positions(1 << 25).with_max_bytes(1 << 30);
/// assert_eq!(browser.max_vertices, Limits::default().max_vertices);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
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

builders!(Limits {
    with_max_vertices(max_vertices: u64), "1000" => "1000";
    with_max_frames(max_frames: u64), "1000" => "1000";
    with_max_triangles(max_triangles: u64), "1000" => "1000";
    with_max_positions(max_positions: u64), "1000" => "1000";
    with_max_bytes(max_bytes: u64), "1000" => "1000";
});

impl Limits {
    /// Checks a stream's counts, N vertices of F frames and T triangles, against the bounds.
    pub(crate) fn check_counts(&self, vertices: u64, frames: u64, triangles: u64) -> Result<(), Error> {
        within("vertices", vertices, self.max_vertices)?;
        within("frames", frames, self.max_frames)?;
        within("triangles", triangles, self.max_triangles)?;
        within("positions (vertices x frames)", vertices.saturating_mul(frames), self.max_positions)
    }
}

/// `Error::LimitsExceeded` if `value` is above `limit`.
pub(crate) fn within(what: &'static str, value: u64, limit: u64) -> Result<(), Error> {
    if value > limit {
        Err(Error::LimitsExceeded { what, value, limit })
    } else {
        Ok(())
    }
}
