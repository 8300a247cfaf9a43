//! Resolving INPUT: a mesh sequence on disk (see `dms_core::io::read_input`) or a built-in one.

use anyhow::{bail, Context, Result};
use dms_core::{synth, FrameSource, Sequence};
use std::path::PathBuf;

/// Built-in sequences, so that the CLI can be tried without data: `builtin:cylinder`
/// (a twisting, bending cylinder, 1200 vertices x 120 frames), `builtin:grid`, and
/// `builtin:wander[:NxF]`, a tube whose motion never repeats (`synth::Wander`, default
/// 3000 x 1600), generated frame by frame.
pub fn read(input: &str, faces: Option<&PathBuf>) -> Result<Sequence> {
    if input.starts_with("builtin:") {
        return Ok(dms_core::source::to_sequence(&*open(input, faces)?)?);
    }
    dms_core::io::read_input(input, faces.map(PathBuf::as_path)).with_context(|| format!("reading {input}"))
}

/// INPUT opened for reading frames on demand (`dms_core::io::open_input`), or a built-in one.
pub fn open(input: &str, faces: Option<&PathBuf>) -> Result<Box<dyn FrameSource>> {
    if let Some(name) = input.strip_prefix("builtin:") {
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
    dms_core::io::open_input(input, faces.map(PathBuf::as_path)).with_context(|| format!("reading {input}"))
}
