//! `dms decode`.

use crate::output;
use anyhow::{bail, Context, Result};
use dms_core::source::Overridden;
use dms_core::{FrameSource, Limits, ProgressiveDecoder, Reconstruction, Want};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// The .dms file.
    pub input: PathBuf,
    /// A folder for OBJ frames (a path without an extension), a .pc2 or .mdd point cache, a
    /// .glb or .gltf glTF (frames as morph targets) or a .usda USD mesh (time-sampled points). Its
    /// folder must exist; an existing output is
    /// replaced, atomically (an OBJ folder only if dms wrote it).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Decode only the first B bytes of the file (as an interrupted download would).
    #[arg(long, conflicts_with = "planes")]
    pub bytes: Option<u64>,
    /// Decode only the first N bit-plane levels (0: the base layer alone; more than the file
    /// has: all of them).
    #[arg(long)]
    pub planes: Option<u8>,
    /// Decode only frames A..B (from 0; B excluded) or one frame A, reading only the base
    /// layer and the chunks of the clusters that hold them.
    #[arg(long, value_parser = crate::input::parse_frames, conflicts_with_all = ["bytes", "planes"])]
    pub frames: Option<std::ops::Range<usize>>,
    #[arg(short, long)]
    pub quiet: bool,
}

pub fn run(a: Args) -> Result<()> {
    let progress = output::Progress::new(a.quiet);
    let limits = Limits::default();
    use output::SequenceOutput as O;
    let textured = matches!(O::of(&a.output)?, O::ObjFolder | O::Glb | O::Gltf);
    // OBJ folders get the .mtl files and glTF files their textures, found from the .dms
    // file's folder.
    let materials = |src: &dyn FrameSource| if textured { crate::materials::for_decode(src.attributes(), &a.input, &progress) } else { Ok(None) };
    if let Some(frames) = a.frames.clone() {
        let (seq, fps) = decode_window(&a.input, frames.clone(), &limits).with_context(|| format!("decoding {}", a.input.display()))?;
        progress.step(format!("decoded {} vertices x frames {}..{}", seq.vertex_count(), frames.start, frames.end));
        let src = Overridden { attributes: materials(&seq)?, ..Overridden::of(&seq) };
        write_sequence(&a.output, &src, fps)?;
        progress.step(format!("wrote {}", a.output.display()));
        return Ok(());
    }
    let bytes = std::fs::read(&a.input).with_context(|| format!("reading {}", a.input.display()))?;
    check_length(&a.input, &bytes, a.bytes, &limits)?;
    let mut d = if let Some(b) = a.bytes {
        let cut = bytes.len().min(usize::try_from(b).unwrap_or(usize::MAX));
        ProgressiveDecoder::of_prefix(&bytes[..cut], &limits)
    } else if let Some(levels) = a.planes {
        if let Ok((_, base)) = dms_core::container::parse_head(&bytes, &limits) {
            if levels > base.header.levels {
                progress.step(format!("--planes {levels}: the file has {} levels; decoding all of them", base.header.levels));
            }
        }
        decode_levels(&bytes, levels, &limits)
    } else {
        ProgressiveDecoder::of_file(&bytes, &limits)
    }
    .with_context(|| format!("decoding {}", a.input.display()))?;
    drop(bytes);
    // Frames are synthesized as the writer reads them: no F x N buffer for a long file.
    let src = Reconstruction::new(&mut d).with_context(|| format!("decoding {}: no base layer", a.input.display()))?;
    let fps = src.frame_rate();
    progress.step(format!("decoded {} vertices x {} frames", src.vertex_count(), src.frame_count()));
    let src = Overridden { attributes: materials(&src)?, ..Overridden::of(&src) };
    write_sequence(&a.output, &src, fps)?;
    progress.step(format!("wrote {}", a.output.display()));
    Ok(())
}

/// Writes `seq` as `out` names it ([`output::SequenceOutput`]), reading its frames a block at
/// a time (a glTF needs them all at once).
/// `fps`: the file's frame rate (MDD frame times and the glTF animation; 30 fps where none).
pub fn write_sequence(out: &std::path::Path, seq: &dyn FrameSource, fps: Option<f64>) -> Result<()> {
    use output::SequenceOutput as O;
    match O::of(out)? {
        O::Pc2 => dms_core::io::write_pc2(out, seq),
        O::Mdd => dms_core::io::write_mdd(out, seq, fps),
        O::Glb | O::Gltf => {
            let whole = dms_core::source::to_sequence(seq).with_context(|| format!("decoding for {}", out.display()))?;
            match O::of(out)? {
                O::Glb => dms_core::io::gltf::write_glb(out, &whole, fps),
                _ => dms_core::io::gltf::write_gltf(out, &whole, fps),
            }
        }
        O::ObjFolder => dms_core::io::write_obj_sequence(out, seq),
        O::Usda => return crate::usd::write_usda(out, seq, fps).with_context(|| format!("writing {}", out.display())),
    }
    .with_context(|| format!("writing {}", out.display()))
}

/// The base layer and the first `levels` bit-plane levels of every cluster.
/// A file shorter than its preamble says, or a `--bytes` shorter than the base layer: what is
/// there, what is missing, and what the user can do (the decoder would say "needed N more
/// bytes" of the first piece it lacks).
fn check_length(path: &std::path::Path, bytes: &[u8], cut: Option<u64>, limits: &Limits) -> Result<()> {
    let Ok(pre) = dms_core::container::parse_preamble(bytes, limits) else { return Ok(()) };
    let present = bytes.len() as u64;
    let name = path.display();
    if let Some(b) = cut.filter(|&b| b < pre.base_len) {
        bail!("--bytes {b}: the base layer of {name} takes its first {} bytes; nothing decodes from fewer", pre.base_len);
    }
    if present < pre.file_len && cut.is_none_or(|b| b > present) {
        if present < pre.base_len {
            bail!("{name} is truncated: {present} of {} bytes, and its base layer needs the first {}; nothing can be decoded", pre.file_len, pre.base_len);
        }
        bail!(
            "{name} is truncated: {present} of {} bytes (the base layer and the chunks before byte {present} are there); \
             `--bytes {present}` decodes what is there, as an interrupted download would",
            pre.file_len
        );
    }
    Ok(())
}

fn decode_levels(bytes: &[u8], levels: u8, limits: &Limits) -> dms_core::Result<ProgressiveDecoder> {
    let pre = dms_core::container::parse_preamble(bytes, limits)?;
    let mut d = ProgressiveDecoder::new(*limits);
    d.feed(0, bytes.get(..pre.base_len as usize).unwrap_or(bytes))?;
    for r in d.wanted(Want::Levels(levels)) {
        if let Some(chunk) = bytes.get(r.start as usize..r.end as usize) {
            d.feed(r.start, chunk)?;
        }
    }
    match d.info() {
        Some(_) => Ok(d),
        None => ProgressiveDecoder::of_file(bytes, limits), // reports what is missing
    }
}

/// Frames `frames` of the file `path`: its preamble, base layer and the chunks of the clusters
/// holding them, each read by seek (a window of a long file costs the window).
fn decode_window(path: &std::path::Path, frames: std::ops::Range<usize>, limits: &Limits) -> Result<(dms_core::Sequence, Option<f64>)> {
    use std::io::{Read, Seek, SeekFrom};
    let mut file = std::fs::File::open(path).with_context(|| format!("reading {}", path.display()))?;
    let len = file.metadata().with_context(|| format!("reading {}", path.display()))?.len();
    let mut d = dms_core::ProgressiveDecoder::new(*limits);
    let mut read = |d: &mut dms_core::ProgressiveDecoder, r: std::ops::Range<u64>| -> Result<()> {
        // Ranges come from the file's own preamble and index: check them before allocating.
        if r.end > len {
            bail!("{}: {len} bytes, but its preamble or index points to bytes {}..{}", path.display(), r.start, r.end);
        }
        let mut buf = vec![0u8; usize::try_from(r.end - r.start)?];
        file.seek(SeekFrom::Start(r.start))?;
        file.read_exact(&mut buf).with_context(|| format!("reading bytes {}..{} of {}", r.start, r.end, path.display()))?;
        d.feed(r.start, &buf)?;
        Ok(())
    };
    while d.info().is_none() {
        let Some(r) = d.next_wanted() else { bail!("no base layer") };
        read(&mut d, r)?;
    }
    let count = d.info().map_or(0, |i| i.frames);
    crate::input::check_frames(&frames, count)?;
    for r in d.wanted(Want::Frames { start: frames.start, end: frames.end }) {
        read(&mut d, r)?;
    }
    let fps = d.info().and_then(|i| i.fps);
    Ok((crate::input::window_sequence(&mut d, frames)?, fps))
}
