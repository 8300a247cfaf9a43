//! MDD point caches (LightWave, Blender, Houdini, Maya exporters): per-frame positions without
//! connectivity, which comes from an OBJ file, as for PC2.
//!
//! Layout, all big-endian: i32 frame count F, i32 point count N, F f32 frame times (seconds),
//! then F x N x (x, y, z) as f32, frame-major. The frame rate is taken from the times when
//! they are evenly spaced (`1 / spacing`), else none. As for PC2, the counts are checked
//! against the file's length before anything is allocated, and the file must be exactly as
//! long as they say.

use std::fs::File;
use std::io::{self, Read, Write};
use std::path::Path;

use super::atomic;
use super::pc2::Pc2Frames;
use crate::error::{InputError, InputErrorKind};
use crate::source::FrameSource;
use crate::sequence::{Sequence, MAX_VERTICES};

/// Opens the cache `path` for reading frames on demand, with the faces of the OBJ file
/// `faces_obj`; its frame rate comes from the frame times.
///
/// # Errors
/// [`InputError`] naming the cache: shorter or longer than its counts say, negative or zero
/// counts, more than [`MAX_VERTICES`] points, non-finite or decreasing times; a point count
/// other than the OBJ's vertex count names both files. Non-finite coordinates are found when
/// their frame is read.
///
/// ```
/// use dms_core::{io, synth, FrameSource};
/// let seq = synth::twisting_cylinder(8, 6, 5);
/// let dir = std::env::temp_dir().join(format!("dms-doc-mdd-{}", std::process::id()));
/// io::write_mdd(&dir.join("c.mdd"), &seq, Some(24.0)).unwrap();
/// io::write_obj_sequence(&dir.join("obj"), &seq.with_positions(seq.frame(0).to_vec()).unwrap()).unwrap();
/// let src = io::mdd::open_mdd(&dir.join("c.mdd"), &dir.join("obj/frame_00001.obj")).unwrap();
/// assert_eq!((src.frame_count(), src.frame_rate()), (5, Some(24.0)));
/// assert_eq!(&src.read(0..5).unwrap()[..], seq.positions());
/// # std::fs::remove_dir_all(&dir).unwrap();
/// ```
pub fn open_mdd(path: &Path, faces_obj: &Path) -> Result<Pc2Frames, InputError> {
    let in_file = |e: InputError| e.in_file(path);
    let io_err = |e: io::Error| InputError::new(InputErrorKind::Io(e)).in_file(path);
    let mut file = File::open(path).map_err(io_err)?;
    let len = file.metadata().map_err(io_err)?.len();
    let mut head = [0u8; 8];
    if len < 8 {
        return Err(in_file(parse(format!("truncated: {len} bytes, but an MDD header takes 8"))));
    }
    file.read_exact(&mut head).map_err(io_err)?;
    let frames = i32::from_be_bytes([head[0], head[1], head[2], head[3]]);
    let points = i32::from_be_bytes([head[4], head[5], head[6], head[7]]);
    if frames < 0 || points < 0 {
        return Err(in_file(parse(format!("negative count in header: {frames} frames, {points} points (is it an MDD file?)"))));
    }
    let (f, n) = (frames as u64, points as u64);
    if n == 0 {
        return Err(in_file(InputErrorKind::NoVertices.into()));
    }
    if n as usize > MAX_VERTICES {
        return Err(in_file(InputErrorKind::TooManyVertices { found: n as usize, max: MAX_VERTICES }.into()));
    }
    if f == 0 {
        return Err(in_file(InputErrorKind::NoFrames.into()));
    }
    let data_start = 8 + 4 * f;
    let expected = data_start + f * n * 12;
    if len != expected {
        let msg = format!("the header says {f} frames of {n} points ({expected} bytes), the file has {len} bytes");
        let e = parse(if len < expected { format!("truncated: {msg}") } else { msg });
        let complete = len.saturating_sub(data_start) / (n * 12);
        return Err(in_file(if len < expected { e.at_frame(complete.min(f) as usize) } else { e }));
    }
    // The length matches the counts, so the times fit in the file.
    let mut times = vec![0u8; 4 * f as usize];
    file.read_exact(&mut times).map_err(io_err)?;
    let times: Vec<f64> = times.chunks_exact(4).map(|c| f32::from_be_bytes([c[0], c[1], c[2], c[3]]) as f64).collect();
    if let Some(k) = (0..times.len()).find(|&k| !times[k].is_finite() || (k > 0 && times[k] < times[k - 1])) {
        return Err(in_file(parse(format!("frame time {} is not finite or goes back in time", times[k])).at_frame(k)));
    }
    Pc2Frames::with_cache(file, path, faces_obj, (n as usize, f as usize), (data_start, true), rate_of(&times))
}

/// Reads a whole MDD cache (see [`open_mdd`]).
///
/// # Errors
/// As [`open_mdd`], and non-finite coordinates.
///
/// ```
/// use dms_core::{io, synth};
/// let seq = synth::twisting_cylinder(8, 6, 3);
/// let dir = std::env::temp_dir().join(format!("dms-doc-read-mdd-{}", std::process::id()));
/// io::write_mdd(&dir.join("c.mdd"), &seq, None).unwrap();
/// io::write_obj_sequence(&dir.join("obj"), &seq).unwrap();
/// let back = io::read_mdd(&dir.join("c.mdd"), &dir.join("obj/frame_00001.obj")).unwrap();
/// // The same frames, and the rate of the frame times written (30 fps without one).
/// assert_eq!(back, seq.clone().with_frame_rate(Some(30.0)));
/// # std::fs::remove_dir_all(&dir).unwrap();
/// ```
pub fn read_mdd(path: &Path, faces_obj: &Path) -> Result<Sequence, InputError> {
    crate::source::to_sequence(&open_mdd(path, faces_obj)?).map_err(|e| if e.location.file.is_none() { e.in_file(path) } else { e })
}

/// `1 / spacing` for evenly spaced times (to 0.1 %), rounded to an integer within 0.1 %.
fn rate_of(times: &[f64]) -> Option<f64> {
    let (first, last) = (*times.first()?, *times.last()?);
    if times.len() < 2 || last <= first {
        return None;
    }
    let dt = (last - first) / (times.len() - 1) as f64;
    if !times.windows(2).all(|w| ((w[1] - w[0]) - dt).abs() <= 1e-3 * dt) {
        return None;
    }
    let rate = 1.0 / dt;
    Some(if (rate - rate.round()).abs() <= 1e-3 * rate { rate.round() } else { rate })
}

/// Writes `seq` as an MDD file, atomically, frame k at time k / `fps` (30 fps when `None`).
///
/// # Errors
/// I/O errors with the path; `InvalidInput` for counts beyond i32 or a non-positive `fps`.
///
/// ```
/// use dms_core::{io, synth};
/// let path = std::env::temp_dir().join(format!("dms-doc-write-mdd-{}.mdd", std::process::id()));
/// io::write_mdd(&path, &synth::twisting_cylinder(8, 6, 3), Some(25.0)).unwrap();
/// assert_eq!(std::fs::metadata(&path).unwrap().len(), 8 + 3 * 4 + 3 * 48 * 12);
/// # std::fs::remove_file(&path).unwrap();
/// ```
pub fn write_mdd(path: &Path, seq: &dyn FrameSource, fps: Option<f64>) -> io::Result<()> {
    let invalid = |m: String| io::Error::new(io::ErrorKind::InvalidInput, m);
    let fps = fps.unwrap_or(super::gltf::DEFAULT_FPS);
    if !(fps.is_finite() && fps > 0.0) {
        return Err(invalid(format!("frame rate {fps}: expected > 0")));
    }
    let count = |v: usize, what: &str| i32::try_from(v).map_err(|_| invalid(format!("{what} {v} does not fit an MDD header")));
    let frames = count(seq.frame_count(), "frame count")?;
    let points = count(seq.vertex_count(), "vertex count")?;
    atomic::write_file(path, |w| {
        w.write_all(&frames.to_be_bytes())?;
        w.write_all(&points.to_be_bytes())?;
        for k in 0..seq.frame_count() {
            w.write_all(&((k as f64 / fps) as f32).to_be_bytes())?;
        }
        super::for_each_block(seq, |_, frames| {
            for p in frames {
                for c in p {
                    w.write_all(&c.to_be_bytes())?;
                }
            }
            Ok(())
        })
    })
}

fn parse(msg: String) -> InputError {
    InputError::new(InputErrorKind::Parse(msg))
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{sample_sequence, write, TempDir};
    use super::super::write_obj_sequence;
    use super::*;
    use crate::source::FrameSource;

    fn fixture(t: &TempDir, seq: &Sequence, fps: Option<f64>) -> (std::path::PathBuf, std::path::PathBuf) {
        let mdd = t.path().join("seq.mdd");
        write_mdd(&mdd, seq, fps).unwrap();
        write_obj_sequence(&t.path().join("obj"), &seq.with_positions(seq.frame(0).to_vec()).unwrap()).unwrap();
        (mdd, t.path().join("obj/frame_00001.obj"))
    }

    #[test]
    fn round_trip_is_bit_exact_and_big_endian() {
        let t = TempDir::new("mdd-round-trip");
        let seq = sample_sequence(7);
        let (mdd, faces) = fixture(&t, &seq, Some(25.0));
        let bytes = std::fs::read(&mdd).unwrap();
        assert_eq!(&bytes[..8], &[0, 0, 0, 7, 0, 0, 0, 6]);
        assert_eq!(&bytes[12..16], &0.04f32.to_be_bytes());
        assert_eq!(bytes.len(), 8 + 7 * 4 + 7 * 6 * 12);
        let back = read_mdd(&mdd, &faces).unwrap();
        let bits = |s: &Sequence| s.positions().iter().map(|p| p.map(f32::to_bits)).collect::<Vec<_>>();
        assert_eq!((back.faces(), bits(&back)), (seq.faces(), bits(&seq)));
        assert_eq!(open_mdd(&mdd, &faces).unwrap().frame_rate(), Some(25.0));
        // Uneven times: no rate.
        let mut b = bytes.clone();
        b[8 + 4..8 + 8].copy_from_slice(&0.001f32.to_be_bytes());
        std::fs::write(&mdd, &b).unwrap();
        assert_eq!(open_mdd(&mdd, &faces).unwrap().frame_rate(), None);
        // Times that go back are an error at that frame.
        b[8 + 8..8 + 12].copy_from_slice(&(-1.0f32).to_be_bytes());
        std::fs::write(&mdd, &b).unwrap();
        let e = open_mdd(&mdd, &faces).err().unwrap();
        assert_eq!(e.location.frame, Some(2), "{e}");
    }

    #[test]
    fn bad_headers_and_lengths_fail_before_allocating() {
        let t = TempDir::new("mdd-bad");
        let faces = write(t.path(), "f.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
        let p = t.path().join("x.mdd");
        let cases: [(&[u8], &str); 6] = [
            (&[0, 0], "truncated: 2 bytes"),
            (&[0x7f, 0xff, 0xff, 0xff, 0x7f, 0xff, 0xff, 0xff], "too many vertices"),
            (&[0x7f, 0xff, 0xff, 0xff, 0, 0, 0, 3], "truncated: the header says 2147483647 frames"),
            (&[0xff, 0, 0, 0, 0, 0, 0, 3], "negative count"),
            (&[0, 0, 0, 1, 0, 0, 0, 0], "no vertices"),
            (&[0, 0, 0, 0, 0, 0, 0, 3], "no frames"),
        ];
        for (bytes, want) in cases {
            std::fs::write(&p, bytes).unwrap();
            let e = open_mdd(&p, &faces).err().unwrap();
            assert!(e.to_string().to_lowercase().contains(want), "{bytes:?}: {e}");
            assert_eq!(e.location.file.as_deref(), Some(p.as_path()));
        }
        // One byte long, one short; a NaN found at its frame.
        let (mdd, faces) = fixture(&t, &sample_sequence(3), None);
        let mut bytes = std::fs::read(&mdd).unwrap();
        bytes.push(0);
        std::fs::write(&mdd, &bytes).unwrap();
        assert!(open_mdd(&mdd, &faces).err().unwrap().to_string().contains("the file has"));
        bytes.truncate(bytes.len() - 30);
        std::fs::write(&mdd, &bytes).unwrap();
        let e = open_mdd(&mdd, &faces).err().unwrap();
        assert_eq!(e.location.frame, Some(2), "{e}");
        bytes.extend_from_slice(&[0; 29]);
        let at = 8 + 12 + (6 + 1) * 12;
        bytes[at..at + 4].copy_from_slice(&f32::NAN.to_be_bytes());
        std::fs::write(&mdd, &bytes).unwrap();
        let e = read_mdd(&mdd, &faces).unwrap_err();
        assert!(matches!(e.kind, InputErrorKind::NonFinite { vertex: 1 }) && e.location.frame == Some(1), "{e}");
    }
}
