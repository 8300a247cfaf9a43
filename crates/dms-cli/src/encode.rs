//! `dms encode`.

use crate::{input, output};
use anyhow::{bail, Context, Result};
use dms_core::{metrics, Budget, Clusters, Coder, Components, EncoderConfig, SgwtConfig, Trajectories, Transform};
use std::path::PathBuf;

/// Codec settings shared by `encode` and `eval`.
#[derive(clap::Args, Clone, Debug)]
pub struct CodecArgs {
    /// Spatial transform: lifting (critically sampled, default), sgwt (the paper's), none.
    #[arg(long, default_value = "lifting")]
    pub transform: String,
    /// Lifting levels.
    #[arg(long, default_value_t = 4)]
    pub lifting_levels: u8,
    /// Band weights = (synthesis gain)^W (default: lifting 1, sgwt 0.5).
    #[arg(long)]
    pub weighting: Option<f64>,
    /// Coefficient coder: speck-adaptive (embedded bit planes, context-coded symbols),
    /// speck (the paper's raw CSPECK bits), range (one pass, not progressive) or
    /// speck-adaptive-2.0 (format 2.0's adaptive coder, without sibling contexts).
    #[arg(long, default_value = "speck-adaptive")]
    pub coder: String,
    /// Temporal clusters K, or "auto" (smallest file among several K, 1 included).
    #[arg(long, default_value = "1")]
    pub clusters: String,
    /// Shortest cluster in frames.
    #[arg(long, default_value_t = 10)]
    pub min_cluster_len: usize,
    /// Longest cluster in frames: longer clusters are split at the motion's turns, which keeps
    /// the encode's time linear in the frame count and its memory flat.
    #[arg(long, default_value_t = EncoderConfig::default().max_cluster_len)]
    pub max_cluster_len: usize,
    /// Principal trajectories per PCA p, or "auto" (components worth at least one step).
    #[arg(long, default_value = "auto")]
    pub components: String,
    /// Trajectory PCA: joint (the three axes together) or axis (one per axis, the paper's).
    /// Default: joint, axis with --transform sgwt.
    #[arg(long)]
    pub pca: Option<String>,
    /// Quantization bits q: step = max |PCA coefficient| / 2^q.
    #[arg(long, default_value_t = 16)]
    pub quant_bits: u8,
    /// One chunk per (cluster, band, level), so clients can fetch low bands first.
    #[arg(long)]
    pub band_chunks: bool,
    /// Code every cluster on its own, none predicted from an earlier key cluster: a 2.3 file,
    /// for readers older than 2.4.
    #[arg(long)]
    pub no_prediction: bool,
    /// SGWT scales J.
    #[arg(long, default_value_t = SgwtConfig::default().scales)]
    pub sgwt_scales: u8,
    /// SGWT Chebyshev order (analysis).
    #[arg(long, default_value_t = SgwtConfig::default().order)]
    pub sgwt_order: u16,
}

impl CodecArgs {
    pub fn config(&self) -> Result<EncoderConfig> {
        let transform = match self.transform.as_str() {
            "none" => Transform::None,
            "sgwt" => Transform::Sgwt(SgwtConfig::default().with_scales(self.sgwt_scales).with_order(self.sgwt_order)),
            "lifting" => Transform::Lifting { levels: self.lifting_levels },
            t => bail!("unknown transform {t:?} (expected lifting, sgwt or none)"),
        };
        let coder: Coder = self.coder.parse()?;
        let clusters = match self.clusters.as_str() {
            "auto" => Clusters::Auto,
            k => Clusters::Fixed(k.parse().with_context(|| format!("--clusters {k:?}: expected a number or auto"))?),
        };
        let components = match self.components.as_str() {
            "auto" => Components::Auto,
            p => Components::Fixed(p.parse().with_context(|| format!("--components {p:?}: expected a number or auto"))?),
        };
        let trajectories = match self.pca.as_deref() {
            None => None,
            Some("joint") => Some(Trajectories::Joint),
            Some("axis") => Some(Trajectories::PerAxis),
            Some(p) => bail!("unknown --pca {p:?} (expected joint or axis)"),
        };
        Ok(EncoderConfig::default()
            .with_clusters(clusters)
            .with_min_cluster_len(self.min_cluster_len)
            .with_max_cluster_len(self.max_cluster_len)
            .with_components(components)
            .with_trajectories(trajectories)
            .with_transform(transform)
            .with_coder(coder)
            .with_quant_bits(self.quant_bits)
            .with_weighting(self.weighting)
            .with_band_chunks(self.band_chunks)
            .with_prediction(!self.no_prediction))
    }
}

#[derive(clap::Args)]
pub struct Args {
    /// OBJ directory, glob ("dir/*.obj"), list file (.txt/.lst), .pc2 (with --faces), .gltf/.glb, builtin:cylinder.
    pub input: String,
    /// Output .dms file (its folder must exist; an existing file is replaced, atomically).
    #[arg(short, long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub source: input::InputArgs,
    #[command(flatten)]
    pub codec: CodecArgs,
    /// Keep only the first N bit-plane levels (the paper's sm).
    #[arg(long)]
    pub planes: Option<u8>,
    /// Whole-file byte budget (exact truncation of the embedded stream).
    #[arg(long, conflicts_with_all = ["bpfv", "kg"])]
    pub bytes: Option<u64>,
    /// Whole-file rate budget in bits per frame and vertex.
    #[arg(long, conflicts_with = "kg")]
    pub bpfv: Option<f64>,
    /// Smallest prefix whose KG error (percent) is at most this.
    #[arg(long)]
    pub kg: Option<f64>,
    /// No progress messages.
    #[arg(short, long)]
    pub quiet: bool,
    /// Print the result on stdout as JSON (output, bytes, bpfv, kg, seconds, vertices,
    /// frames, triangles, fps, levels), for scripts.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: Args) -> Result<()> {
    let progress = output::Progress::new(a.quiet);
    output::check_file_output(&a.output)?;
    progress.step(format!("reading {}", a.input));
    input::check_fps(&a.source)?;
    let opened = input::open(&a.input, &a.source)?;
    // A glTF source is sampled at --fps already; the others get it as their recorded rate.
    // Texture paths are stored relative to the .dms file.
    let attributes = crate::materials::for_encode(opened.attributes(), &a.output, &progress)?;
    let src = dms_core::source::Overridden { frame_rate: a.source.fps, attributes, ..dms_core::source::Overridden::of(&*opened) };
    let src: &dyn dms_core::FrameSource = &src;
    let cleanup = src.cleanup();
    progress.step(format!(
        "{} vertices, {} frames{}, {} triangles{}",
        src.vertex_count(),
        src.frame_count(),
        src.frame_rate().map_or(String::new(), |r| format!(" at {r} fps")),
        src.faces().len(),
        if cleanup.degenerate_faces + cleanup.duplicate_faces > 0 {
            format!(" ({} degenerate and {} duplicate faces dropped)", cleanup.degenerate_faces, cleanup.duplicate_faces)
        } else {
            String::new()
        }
    ));
    let mut cfg = a.codec.config()?;
    cfg.planes = a.planes;
    cfg.budget = match (a.bytes, a.bpfv, a.kg) {
        (Some(b), _, _) => Some(Budget::Bytes(b)),
        (_, Some(r), _) => Some(Budget::Bpfv(r)),
        (_, _, Some(e)) => Some(Budget::Kg(e)),
        _ => None,
    };
    progress.step("encoding");
    // Each cluster's chunks go to a scratch file as it is built, so that memory does not grow
    // with the frame count; the file is streamed from there.
    let scratch = output::scratch_for(&a.output)?;
    let reading = crate::memory::Trimmed::new(src);
    let bar = output::Bar::new(&progress, "encoding", 2 * src.frame_count() as u64, "frame reads");
    let started = std::time::Instant::now();
    let done = output::with_bar(&bar, &reading.frames_read, || {
        output::write_atomic(&a.output, |out| {
            dms_core::encode_to(&reading, &cfg, out, Some(&scratch)).with_context(|| format!("encoding {}", a.input))
        })
    })?;
    let rate = metrics::bpfv(done.bytes, src.vertex_count(), src.frame_count());
    progress.step(format!("wrote {} ({} bytes, {rate:.3} bpfv, KG {:.4} %)", a.output.display(), done.bytes, done.kg));
    if let Some(p) = a.planes.filter(|&p| p > done.levels) {
        progress.step(format!("--planes {p}: the stream has {} levels, all of them kept", done.levels));
    }
    if a.json {
        let v = serde_json::json!({
            "output": a.output, "bytes": done.bytes, "bpfv": rate, "kg": done.kg, "seconds": started.elapsed().as_secs_f64(),
            "vertices": src.vertex_count(), "frames": src.frame_count(), "triangles": src.faces().len(), "fps": src.frame_rate(),
            "levels": done.levels,
        });
        say!("{v}");
    }
    Ok(())
}
