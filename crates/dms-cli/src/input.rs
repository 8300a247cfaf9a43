//! Resolving INPUT: a mesh sequence on disk (see `dms_core::io::read_input`) or a built-in one.

use anyhow::{bail, Context, Result};
use dms_core::{synth, FrameSource, Sequence};
use std::path::PathBuf;

/// How INPUT is read beyond its path (flattened into `encode` and `eval`).
#[derive(clap::Args, Clone, Debug, Default)]
pub struct InputArgs {
    /// OBJ file with the connectivity for a .pc2 or .mdd input.
    #[arg(long)]
    pub faces: Option<PathBuf>,
    /// glTF input: the mesh, by name or index (default: the file's only mesh).
    #[arg(long)]
    pub mesh: Option<String>,
    /// glTF input: the primitive of the mesh, by index (default: its only one).
    #[arg(long)]
    pub primitive: Option<usize>,
    /// glTF input: the animation, by name or index (default: the file's only one).
    #[arg(long)]
    pub animation: Option<String>,
    /// Frames per second: a glTF animation is sampled at this rate (default: at its keyframes
    /// when evenly spaced, else 30); for other inputs it is the rate recorded in the file
    /// (replacing an MDD's own).
    #[arg(long)]
    pub fps: Option<f64>,
}

impl InputArgs {
    /// Only the faces file (for `fetch --original`).
    pub fn faces(faces: Option<&PathBuf>) -> InputArgs {
        InputArgs { faces: faces.cloned(), ..Default::default() }
    }

    /// The first input flag that is set, if any.
    fn set_flag(&self) -> Option<&'static str> {
        [
            (self.faces.is_some(), "--faces"),
            (self.mesh.is_some(), "--mesh"),
            (self.primitive.is_some(), "--primitive"),
            (self.animation.is_some(), "--animation"),
        ]
        .into_iter()
        .find_map(|(set, flag)| set.then_some(flag))
    }

    fn options(&self) -> dms_core::io::InputOptions {
        dms_core::io::InputOptions {
            faces: self.faces.clone(),
            gltf: dms_core::io::gltf::GltfOptions {
                mesh: self.mesh.clone(),
                primitive: self.primitive,
                animation: self.animation.clone(),
                fps: self.fps,
            },
        }
    }
}

/// Built-in sequences, so that the CLI can be tried without data: `builtin:cylinder`
/// (a twisting, bending cylinder, 1200 vertices x 120 frames), `builtin:grid`, and
/// `builtin:wander[:NxF]`, a tube whose motion never repeats (`synth::Wander`, default
/// 3000 x 1600), generated frame by frame.
/// `--fps` checked against what the format records, before any frame is read.
pub fn check_fps(args: &InputArgs) -> Result<()> {
    match args.fps {
        Some(f) if !dms_core::container::FPS_RANGE.contains(&f) => {
            let r = dms_core::container::FPS_RANGE;
            bail!("--fps {f}: expected {} to {} frames per second", r.start(), r.end())
        }
        _ => Ok(()),
    }
}

pub fn read(input: &str, args: &InputArgs) -> Result<Sequence> {
    dms_core::source::to_sequence(&*open(input, args)?).with_context(|| format!("reading {input}"))
}

/// INPUT opened for reading frames on demand (`dms_core::io::open_input`), or a built-in one.
pub fn open(input: &str, args: &InputArgs) -> Result<Box<dyn FrameSource>> {
    if let Some(name) = input.strip_prefix("builtin:") {
        if let Some(flag) = args.set_flag() {
            bail!("{flag} does not apply to a built-in sequence");
        }
        return Ok(match name.split_once(':') {
            None if name == "cylinder" => Box::new(synth::twisting_cylinder(40, 30, 120)),
            None if name == "grid" => Box::new(synth::waving_grid(40, 30, 100)),
            None if name == "wander" => Box::new(synth::Wander::new(3000, 1600, 1)),
            Some(("wander", size)) => {
                let parsed = size.split_once('x').and_then(|(n, f)| Some((n.parse::<usize>().ok()?, f.parse::<usize>().ok()?)));
                let Some((n, f)) = parsed.filter(|&(n, f)| (3..=dms_core::MAX_VERTICES).contains(&n) && f >= 1) else {
                    bail!("builtin:wander:{size}: expected VERTICESxFRAMES, e.g. builtin:wander:3000x10000 (at least 3 vertices, 1 frame)")
                };
                Box::new(synth::Wander::new(n, f, 1))
            }
            _ => bail!("unknown built-in sequence {name:?} (expected cylinder, grid, wander or wander:NxF)"),
        });
    }
    if crate::usd::is_usd(input) {
        if let Some(flag) = [(args.faces.is_some(), "--faces"), (args.primitive.is_some(), "--primitive"), (args.animation.is_some(), "--animation")]
            .into_iter()
            .find_map(|(set, flag)| set.then_some(flag))
        {
            bail!("{flag} does not apply to a USD input (--mesh chooses its mesh)");
        }
        return Ok(Box::new(crate::usd::read(input, args.mesh.as_deref())?));
    }
    // An input error names its file already ("reading X: X: ..." said it twice).
    dms_core::io::open_input_with(input, &args.options()).map_err(|e| {
        if e.location.file.is_some() {
            anyhow::Error::new(e)
        } else {
            anyhow::Error::new(e).context(format!("reading {input}"))
        }
    })
}

/// `--frames A..B` (frames A to B - 1, from 0) or `--frames A` (one frame).
pub fn parse_frames(s: &str) -> Result<std::ops::Range<usize>, String> {
    let num = |t: &str| t.trim().parse::<usize>().map_err(|_| format!("{s:?}: expected A..B or A (frame numbers from 0)"));
    let r = match s.split_once("..") {
        Some((a, b)) => num(a)?..num(b)?,
        None => {
            let a = num(s)?;
            a..a.checked_add(1).ok_or_else(|| format!("{s:?}: frame number too large"))?
        }
    };
    if r.start >= r.end {
        return Err(format!("{s:?}: empty range (B must be above A)"));
    }
    Ok(r)
}

/// An error unless `frames` lies in a sequence of `count` frames.
pub fn check_frames(frames: &std::ops::Range<usize>, count: usize) -> Result<()> {
    if frames.end > count {
        bail!("--frames {}..{}: the sequence has {count} frames (0..{count})", frames.start, frames.end);
    }
    Ok(())
}

/// The window `frames` of a decoder as a sequence (with the decoded connectivity and
/// attributes).
pub fn window_sequence(d: &mut dms_core::ProgressiveDecoder, frames: std::ops::Range<usize>) -> Result<Sequence> {
    let n = d.info().map(|i| i.vertices).context("no base layer")?;
    let faces = d.faces().context("no base layer")?.to_vec();
    let attributes = d.attributes().cloned();
    let positions = d.window(frames).context("no base layer")??;
    Ok(match attributes {
        Some(a) => Sequence::with_face_attributes(n, faces, positions, a)?,
        None => Sequence::new(n, faces, positions)?,
    })
}
