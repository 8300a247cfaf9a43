//! PC2 point caches (Blender, 3ds Max): per-frame positions without connectivity, which comes
//! from an OBJ file instead.
//!
//! Layout, all little-endian: the 12 bytes `POINTCACHE2\0`, i32 version (1), i32 numPoints,
//! f32 startFrame, f32 sampleRate, i32 numSamples, then numSamples × numPoints × (x, y, z) as f32,
//! sample-major (the same order as [`Sequence::positions`]).
//!
//! Reading trusts nothing in the header: the counts are checked against the file's length before
//! anything is allocated, so a hostile header (say 2³¹ samples in a 44-byte file) is an error,
//! not an allocation. The file must be exactly as long as the header says; errors for a short
//! file name the first incomplete frame. startFrame and sampleRate have no place in a
//! [`Sequence`]: they are ignored on read and written as 0 and 1.

use std::fs::File;
use std::io::{self, Read, Write};
use std::path::Path;

use super::atomic;
use super::obj::{read_obj_mesh, ObjMesh};
use crate::error::{InputError, InputErrorKind};
use crate::source::FrameSource;
use crate::sequence::{Sequence, MAX_VERTICES};

/// The first 12 bytes of every PC2 file.
pub const MAGIC: &[u8; 12] = b"POINTCACHE2\0";
const HEADER_LEN: u64 = 32;
const POINT_LEN: u64 = 12;

/// Reads the point cache `path`, with the faces (and the vertex count they must agree on) of
/// the OBJ file `faces_obj`. The OBJ's own positions are not used.
///
/// # Errors
/// Errors of the OBJ file name it; errors of the cache name the cache (and the frame for a
/// short file or a non-finite coordinate); a point count other than the OBJ's vertex count is a
/// `Parse` error naming both.
pub fn read_pc2(path: &Path, faces_obj: &Path) -> Result<Sequence, InputError> {
    let mesh = read_obj_mesh(faces_obj)?;
    let (points, positions) = read_points(path)?;
    if points != mesh.positions.len() {
        return Err(points_mismatch(points, faces_obj, mesh.positions.len()).in_file(path));
    }
    ObjMesh { positions, ..mesh }.into_sequence(points).map_err(|e| if e.location.file.is_none() { e.in_file(path) } else { e })
}

/// A point cache read by seek, a block of frames at a time ([`FrameSource`]): the header and
/// the faces are checked when it is opened, every frame's coordinates when it is read.
///
/// [`FrameSource`]: crate::source::FrameSource
pub struct Pc2Frames {
    file: std::sync::Mutex<File>,
    path: std::path::PathBuf,
    points: usize,
    samples: usize,
    faces: Vec<[u32; 3]>,
    cleanup: crate::sequence::Cleanup,
    /// The attributes of the faces' OBJ file.
    attributes: Option<crate::attributes::Attributes>,
    /// Where the first sample starts, and the byte order (MDD caches are read by this too).
    data_start: u64,
    big_endian: bool,
    fps: Option<f64>,
}

impl Pc2Frames {
    /// Opens the cache `path` with the faces of the OBJ file `faces_obj`.
    ///
    /// # Errors
    /// As [`read_pc2`], except that non-finite coordinates are found when their frame is read.
    pub fn open(path: &Path, faces_obj: &Path) -> Result<Pc2Frames, InputError> {
        let (file, points, samples) = open_checked(path)?;
        Pc2Frames::with_cache(file, path, faces_obj, (points, samples), (HEADER_LEN, false), None)
    }

    /// A cache already opened and checked: `counts` (points, samples), `layout` (offset of
    /// the first sample, big-endian), with the faces of `faces_obj`.
    pub(super) fn with_cache(
        file: File,
        path: &Path,
        faces_obj: &Path,
        (points, samples): (usize, usize),
        (data_start, big_endian): (u64, bool),
        fps: Option<f64>,
    ) -> Result<Pc2Frames, InputError> {
        let mesh = read_obj_mesh(faces_obj)?;
        if points != mesh.positions.len() {
            return Err(points_mismatch(points, faces_obj, mesh.positions.len()).in_file(path));
        }
        // The faces' own positions only serve validation of the connectivity.
        let seq = mesh.into_sequence(points).map_err(|e| e.in_file(faces_obj))?;
        let (faces, cleanup, attributes) = (seq.faces().to_vec(), seq.cleanup(), seq.attributes().cloned());
        let file = std::sync::Mutex::new(file);
        Ok(Pc2Frames { file, path: path.to_path_buf(), points, samples, faces, cleanup, attributes, data_start, big_endian, fps })
    }
}

impl crate::source::FrameSource for Pc2Frames {
    fn vertex_count(&self) -> usize {
        self.points
    }
    fn frame_count(&self) -> usize {
        self.samples
    }
    fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }
    fn read(&self, frames: std::ops::Range<usize>) -> Result<std::borrow::Cow<'_, [[f32; 3]]>, InputError> {
        use std::io::{Seek, SeekFrom};
        crate::source::check_range(&frames, self.samples)?;
        let n = self.points;
        let io_err = |e: io::Error, frame: usize| InputError::new(InputErrorKind::Io(e)).in_file(&self.path).at_frame(frame);
        let mut file = self.file.lock().unwrap_or_else(|e| e.into_inner());
        file.seek(SeekFrom::Start(self.data_start + (frames.start * n) as u64 * POINT_LEN)).map_err(|e| io_err(e, frames.start))?;
        let mut out = Vec::with_capacity(frames.len() * n);
        let mut block = vec![0u8; n * POINT_LEN as usize];
        for f in frames {
            file.read_exact(&mut block).map_err(|e| io_err(e, f))?;
            for (v, c) in block.chunks_exact(POINT_LEN as usize).enumerate() {
                let p = std::array::from_fn(|i| {
                    let b = [c[4 * i], c[4 * i + 1], c[4 * i + 2], c[4 * i + 3]];
                    if self.big_endian { f32::from_be_bytes(b) } else { f32::from_le_bytes(b) }
                });
                if !p.iter().all(|x: &f32| x.is_finite()) {
                    return Err(InputError::new(InputErrorKind::NonFinite { vertex: v }).in_file(&self.path).at_frame(f));
                }
                out.push(p);
            }
        }
        Ok(std::borrow::Cow::Owned(out))
    }
    fn attributes(&self) -> Option<&crate::attributes::Attributes> {
        self.attributes.as_ref()
    }
    fn cleanup(&self) -> crate::sequence::Cleanup {
        self.cleanup
    }
    fn frame_rate(&self) -> Option<f64> {
        self.fps
    }
}

fn points_mismatch(points: usize, faces_obj: &Path, vertices: usize) -> InputError {
    InputError::new(InputErrorKind::Parse(format!(
        "{points} points per sample, but the faces file {} has {vertices} vertices",
        faces_obj.display()
    )))
}

/// The cache opened, its header checked against its length, positioned at the first sample;
/// with its point and sample counts.
fn open_checked(path: &Path) -> Result<(File, usize, usize), InputError> {
    let io_err = |e: io::Error| InputError::new(InputErrorKind::Io(e)).in_file(path);
    let mut file = File::open(path).map_err(io_err)?;
    let len = file.metadata().map_err(io_err)?.len();
    if len < HEADER_LEN {
        return Err(parse(format!("truncated: {len} bytes, but a PC2 header takes {HEADER_LEN}")).in_file(path));
    }
    let mut header = [0u8; HEADER_LEN as usize];
    file.read_exact(&mut header).map_err(io_err)?;
    let (points, samples) = check_header(&header, len).map_err(|e| e.in_file(path))?;
    Ok((file, points, samples))
}

/// The point count and all positions of a cache.
fn read_points(path: &Path) -> Result<(usize, Vec<[f32; 3]>), InputError> {
    let io_err = |e: io::Error| InputError::new(InputErrorKind::Io(e)).in_file(path);
    let (mut file, points, samples) = open_checked(path)?;

    // The header now agrees with the file's length, so this allocation is bounded by the input.
    let total = points * samples;
    let mut positions = Vec::new();
    positions
        .try_reserve_exact(total)
        .map_err(|_| io_err(io::Error::new(io::ErrorKind::OutOfMemory, format!("cannot hold {total} points"))))?;
    const BLOCK: usize = 1 << 13;
    let mut block = vec![0u8; BLOCK * POINT_LEN as usize];
    while positions.len() < total {
        let k = (total - positions.len()).min(BLOCK);
        let bytes = &mut block[..k * POINT_LEN as usize];
        file.read_exact(bytes).map_err(|e| {
            // Only if the file shrank after its length was checked.
            io_err(e).at_frame(positions.len() / points)
        })?;
        positions.extend(bytes.chunks_exact(POINT_LEN as usize).map(|c| {
            let f = |i: usize| f32::from_le_bytes([c[i], c[i + 1], c[i + 2], c[i + 3]]);
            [f(0), f(4), f(8)]
        }));
    }
    Ok((points, positions))
}

/// Validates the header against the file length; returns (numPoints, numSamples).
fn check_header(h: &[u8; HEADER_LEN as usize], file_len: u64) -> Result<(usize, usize), InputError> {
    let i32_at = |i: usize| i32::from_le_bytes([h[i], h[i + 1], h[i + 2], h[i + 3]]);
    if &h[..12] != MAGIC {
        return Err(parse("not a PC2 file (it does not start with POINTCACHE2)".into()));
    }
    let version = i32_at(12);
    if version != 1 {
        return Err(parse(format!("unsupported PC2 version {version} (expected 1)")));
    }
    let (points, samples) = (i32_at(16), i32_at(28));
    if points < 0 || samples < 0 {
        return Err(parse(format!("negative count in header: {points} points, {samples} samples")));
    }
    let (points, samples) = (points.unsigned_abs() as usize, samples.unsigned_abs() as usize);
    if points == 0 {
        return Err(InputErrorKind::NoVertices.into());
    }
    if points > MAX_VERTICES {
        return Err(InputErrorKind::TooManyVertices { found: points, max: MAX_VERTICES }.into());
    }
    if samples == 0 {
        return Err(InputErrorKind::NoFrames.into());
    }
    // Both counts are below 2^31, so this cannot overflow a u64.
    let frame_len = points as u64 * POINT_LEN;
    let expected = HEADER_LEN + samples as u64 * frame_len;
    if file_len < expected {
        let complete = (file_len - HEADER_LEN) / frame_len;
        return Err(parse(format!(
            "truncated: the header promises {samples} samples of {points} points ({expected} bytes), \
             the file has {file_len} bytes"
        ))
        .at_frame(usize::try_from(complete).unwrap_or(usize::MAX)));
    }
    if file_len > expected {
        return Err(parse(format!(
            "{} bytes after the last sample (header: {samples} samples of {points} points)",
            file_len - expected
        )));
    }
    Ok((points, samples))
}

fn parse(msg: String) -> InputError {
    InputError::new(InputErrorKind::Parse(msg))
}

/// Writes `seq` (a [`Sequence`] or any source, read a block of frames at a
/// time) as a PC2 file (startFrame 0, sampleRate 1), atomically: a complete file appears under
/// `path` or nothing changes. Parent directories are created.
///
/// # Errors
/// I/O errors with the path in the message; `InvalidInput` if F does not fit PC2's i32 count;
/// the source's read errors.
pub fn write_pc2(path: &Path, seq: &dyn FrameSource) -> io::Result<()> {
    let count = |v: usize, what: &str| {
        i32::try_from(v)
            .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, format!("{what} {v} does not fit a PC2 header")))
    };
    let points = count(seq.vertex_count(), "vertex count")?;
    let samples = count(seq.frame_count(), "frame count")?;
    atomic::write_file(path, |w| {
        w.write_all(MAGIC)?;
        w.write_all(&1i32.to_le_bytes())?;
        w.write_all(&points.to_le_bytes())?;
        w.write_all(&0f32.to_le_bytes())?;
        w.write_all(&1f32.to_le_bytes())?;
        w.write_all(&samples.to_le_bytes())?;
        super::for_each_block(seq, |_, frames| {
            for p in frames {
                for c in p {
                    w.write_all(&c.to_le_bytes())?;
                }
            }
            Ok(())
        })
    })
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{sample_sequence, write, TempDir};
    use super::super::write_obj_sequence;
    use super::*;

    fn bits(s: &Sequence) -> Vec<[u32; 3]> {
        s.positions().iter().map(|p| p.map(f32::to_bits)).collect()
    }

    /// A cache of `seq` plus an OBJ with its faces, in `t`.
    fn fixture(t: &TempDir, seq: &Sequence) -> (std::path::PathBuf, std::path::PathBuf) {
        let pc2 = t.path().join("seq.pc2");
        write_pc2(&pc2, seq).unwrap();
        write_obj_sequence(&t.path().join("obj"), &seq.with_positions(seq.frame(0).to_vec()).unwrap()).unwrap();
        (pc2, t.path().join("obj/frame_00001.obj"))
    }

    fn header(points: i32, samples: i32) -> Vec<u8> {
        let mut h = MAGIC.to_vec();
        for v in [1i32.to_le_bytes(), points.to_le_bytes(), 0f32.to_le_bytes(), 1f32.to_le_bytes(), samples.to_le_bytes()] {
            h.extend_from_slice(&v);
        }
        h
    }

    #[test]
    fn round_trip_is_bit_exact() {
        let t = TempDir::new("pc2-round-trip");
        let seq = sample_sequence(7);
        let (pc2, faces) = fixture(&t, &seq);
        let bytes = std::fs::read(&pc2).unwrap();
        assert_eq!(&bytes[..32], header(6, 7).as_slice());
        assert_eq!(bytes.len(), 32 + 7 * 6 * 12);
        let back = read_pc2(&pc2, &faces).unwrap();
        assert_eq!(back.faces(), seq.faces());
        assert_eq!(bits(&back), bits(&seq));
        // No temp file is left beside it.
        assert_eq!(std::fs::read_dir(t.path()).unwrap().count(), 2);
    }

    #[test]
    fn short_and_long_files() {
        let t = TempDir::new("pc2-truncated");
        let seq = sample_sequence(5);
        let (pc2, faces) = fixture(&t, &seq);
        let bytes = std::fs::read(&pc2).unwrap();

        std::fs::write(&pc2, &bytes[..bytes.len() - 5]).unwrap();
        let e = read_pc2(&pc2, &faces).unwrap_err();
        assert!(matches!(e.kind, InputErrorKind::Parse(ref m) if m.starts_with("truncated")), "{e}");
        assert_eq!((e.location.file.as_deref(), e.location.frame), (Some(pc2.as_path()), Some(4)));

        std::fs::write(&pc2, &bytes[..20]).unwrap();
        let e = read_pc2(&pc2, &faces).unwrap_err();
        assert!(matches!(e.kind, InputErrorKind::Parse(ref m) if m.starts_with("truncated")), "{e}");

        let mut longer = bytes.clone();
        longer.push(0);
        std::fs::write(&pc2, &longer).unwrap();
        assert!(read_pc2(&pc2, &faces).unwrap_err().to_string().contains("1 bytes after the last sample"));
    }

    #[test]
    fn hostile_headers_fail_before_allocating() {
        let t = TempDir::new("pc2-hostile");
        let faces = write(t.path(), "f.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
        type Check = fn(&InputErrorKind) -> bool;
        let cases: [(i32, i32, Check); 6] = [
            (i32::MAX, i32::MAX, |k| matches!(k, InputErrorKind::TooManyVertices { .. })),
            (1 << 28, i32::MAX, |k| matches!(k, InputErrorKind::Parse(m) if m.starts_with("truncated"))),
            (3, i32::MAX, |k| matches!(k, InputErrorKind::Parse(m) if m.starts_with("truncated"))),
            (-3, 1, |k| matches!(k, InputErrorKind::Parse(m) if m.contains("negative"))),
            (0, 1, |k| matches!(k, InputErrorKind::NoVertices)),
            (3, 0, |k| matches!(k, InputErrorKind::NoFrames)),
        ];
        for (points, samples, want) in cases {
            let mut bytes = header(points, samples);
            bytes.extend_from_slice(&[0u8; 36]);
            let p = t.path().join("h.pc2");
            std::fs::write(&p, &bytes).unwrap();
            let e = read_pc2(&p, &faces).unwrap_err();
            assert!(want(&e.kind), "{points} x {samples}: {e}");
            assert_eq!(e.location.file.as_deref(), Some(p.as_path()));
        }
    }

    #[test]
    fn bad_magic_version_and_values() {
        let t = TempDir::new("pc2-bad");
        let faces = write(t.path(), "f.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
        let p = t.path().join("x.pc2");
        let mut bytes = header(3, 1);
        bytes.extend_from_slice(&[0u8; 36]);

        let mut b = bytes.clone();
        b[0] = b'X';
        std::fs::write(&p, &b).unwrap();
        assert!(read_pc2(&p, &faces).unwrap_err().to_string().contains("not a PC2 file"));

        let mut b = bytes.clone();
        b[12] = 2;
        std::fs::write(&p, &b).unwrap();
        assert!(read_pc2(&p, &faces).unwrap_err().to_string().contains("version 2"));

        let mut b = bytes.clone();
        b[32 + 16..32 + 20].copy_from_slice(&f32::NAN.to_le_bytes());
        std::fs::write(&p, &b).unwrap();
        let e = read_pc2(&p, &faces).unwrap_err();
        assert!(matches!(e.kind, InputErrorKind::NonFinite { vertex: 1 }), "{e}");
        assert_eq!((e.location.file.as_deref(), e.location.frame), (Some(p.as_path()), Some(0)));

        std::fs::write(&p, &bytes).unwrap();
        assert_eq!(read_pc2(&p, &faces).unwrap().vertex_count(), 3);
    }

    #[test]
    fn vertex_count_must_match_the_faces_file() {
        let t = TempDir::new("pc2-count");
        let (pc2, _) = fixture(&t, &sample_sequence(2));
        let faces = write(t.path(), "f.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
        let e = read_pc2(&pc2, &faces).unwrap_err();
        assert!(matches!(e.kind, InputErrorKind::Parse(ref m) if m.contains("6 points") && m.contains("3 vertices")), "{e}");
        assert_eq!(e.location.file.as_deref(), Some(pc2.as_path()));

        let bad = write(t.path(), "bad.obj", "v 0 0 0\nf 1 2 3\n");
        let e = read_pc2(&pc2, &bad).unwrap_err();
        assert_eq!((e.location.file.as_deref(), e.location.line), (Some(bad.as_path()), Some(2)));
    }
}
