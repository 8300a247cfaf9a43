//! Wavefront OBJ frames: a hand-written reader of the two statements the codec needs, and a
//! writer whose output reads back bit-exactly.
//!
//! # What is read
//! - `v x y z`: a vertex. Vertices keep the order of the file, including vertices no face uses:
//!   the sequence's vertex numbering *is* the file's (tobj and most loaders renumber by first
//!   use and drop unused vertices, which would break per-vertex correspondence between frames).
//!   Numbers after the third (a `w`, or `r g b` colours) are ignored.
//! - `f c1 c2 c3 ...`: a polygon. A corner is `i`, `i/t`, `i//n` or `i/t/n`; `n` is not used.
//!   `i` counts from 1; a negative `i` counts back from the last vertex defined so far (`-1` is
//!   that vertex). A positive `i` may point past the vertices read so far (some exporters write
//!   faces first): it is checked against the file's final vertex count. `t` works the same way
//!   for `vt` lines.
//! - A polygon with k ≥ 3 corners becomes k − 2 triangles, a fan around its first corner:
//!   (c1, c2, c3), (c1, c3, c4), ... This is exact for convex polygons, which is what exporters
//!   write for quads and pentagons (walking-cat); the orientation of the polygon is kept.
//! - In the file that gives the connectivity (frame 0, or the `--faces` file of a point cache),
//!   the attributes ([`crate::attributes`]): `vt u [v [w]]` texture coordinates (`w` ignored,
//!   `v` 0 when absent) with the corners' `t`, `usemtl NAME` and `g NAMES` (the label of the
//!   faces that follow; a line's words after the statement are its name), and `mtllib` lines
//!   (kept as written) with the text of the `.mtl` file each names, looked up beside the OBJ
//!   file (its texture paths made absolute: [`super::mtl`]). Normals are not kept: the
//!   writers recompute them from the decoded positions.
//! - Everything else is ignored: `vn`, `vp`, `o`, `s`, `l`, `p` and any other statement, `#`
//!   comments (also after the corners of an `f` line), blank lines. Lines may end in `\r\n`; a
//!   UTF-8 byte-order mark is skipped.
//!
//! # Numbers
//! Coordinates go through the standard library's `f32` parser: correctly rounded (every decimal
//! becomes the nearest `f32`, so `{}`-formatted `f32`s read back bit-exactly) and fast (it is
//! the Eisel–Lemire/fast-float algorithm). On cow's 1.8 M coordinates the `fast-float2` crate
//! was within 5% of it, with identical bits, so no crate is used. The file is UTF-8-checked once
//! and tokenized by hand; cow (204 files, 53 MB) reads in about 0.1 s (`cargo bench --bench io`).
//! Files are parsed on up to 2 threads.
//!
//! # Errors
//! Every error names the file and, in a sequence, the frame (from 0); errors tied to a line name
//! it (from 1). Face numbers count triangles after triangulation, from 0; the vertex index in
//! [`InputErrorKind::FaceIndexOutOfRange`] is as written in the file.
//! - a malformed number or index, a `v` with fewer than 3 numbers, a corner without a vertex
//!   index: `Parse`;
//! - index 0, past the last vertex, or negative reaching before the first: `FaceIndexOutOfRange`;
//! - fewer than 3 corners: `TooFewCorners`; `nan`, `inf` or an overflowing number: `NonFinite`;
//! - in frame k > 0: a vertex count other than frame 0's (`VertexCountMismatch`), a triangle
//!   count other than frame 0's (`FaceCountMismatch`), or a triangle that differs from frame 0's
//!   (`FaceMismatch`, at its line).
//!
//! # Writing
//! [`write_obj_sequence`] writes `frame_00001.obj`, `frame_00002.obj`, ... (1-based, at least
//! five digits) with `v` lines in shortest round-trip form and 1-based `f` lines; with the
//! source's attributes, `mtllib` lines first, `vt` lines (shortest round-trip form) after the
//! vertices, `f v/t` corners, and `g` / `usemtl` where a face's label changes; `vn` lines
//! (each frame's [`super::normals::vertex_normals`], one per vertex) and corners `v/t/n`. The
//! `.mtl` files whose text the attributes hold are written beside the frames (a name `mtllib`
//! gave with folders is written as its file name), their absolute texture paths made relative
//! to the output folder.

use std::fs::File;
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};

use super::atomic::{self, with_path};
use crate::attributes::{Attributes, Labels, MaterialLibrary, TexCoords, UvOrigin, NONE};
use crate::error::{InputError, InputErrorKind};
use crate::source::FrameSource;
use crate::sequence::{Sequence, MAX_VERTICES};

/// The file that marks a directory as written by [`write_obj_sequence`].
pub const OUTPUT_MARKER: &str = ".dms-obj-sequence";

/// One OBJ file: positions in file order, fan-triangulated faces (0-based, not yet cleaned)
/// and their attributes.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ObjMesh {
    pub positions: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
    pub attributes: Attributes,
}

impl ObjMesh {
    /// The mesh validated as a sequence of `n`-vertex frames: its `positions`, frame-major
    /// (one frame as read, more where the caller appended them).
    pub fn into_sequence(self, n: usize) -> Result<Sequence, InputError> {
        Sequence::with_face_attributes(n, self.triangles, self.positions, self.attributes)
    }
}

/// Reads one OBJ file (its connectivity, for a point cache, or a one-frame input).
pub(crate) fn read_obj_mesh(path: &Path) -> Result<ObjMesh, InputError> {
    let mut buf = Vec::new();
    read_into(path, &mut buf)?;
    let mut mesh = parse_mesh(&buf).map_err(|e| e.in_file(path))?;
    let dir = path.parent().unwrap_or(Path::new("."));
    for lib in &mut mesh.attributes.material_libraries {
        lib.text = super::mtl::load(dir, &lib.name);
    }
    Ok(mesh)
}

fn parse_mesh(bytes: &[u8]) -> Result<ObjMesh, InputError> {
    let mut positions = Vec::new();
    let mut collected = Collected::default();
    parse(bytes, &mut positions, Faces::Collect(&mut collected))?;
    if positions.is_empty() {
        return Err(InputError::new(InputErrorKind::NoVertices));
    }
    let triangles = std::mem::take(&mut collected.triangles);
    Ok(ObjMesh { positions, triangles, attributes: collected.attributes()? })
}

/// One OBJ file's bytes as a one-frame sequence (what [`read_obj_sequence`] does with a single
/// file, without the file): for the fuzz harness.
#[cfg(feature = "fuzzing")]
pub(crate) fn parse_one(bytes: &[u8]) -> Result<Sequence, InputError> {
    let mesh = parse_mesh(bytes)?;
    let n = mesh.positions.len();
    mesh.into_sequence(n)
}

/// Reads one frame per OBJ file, in the order given. Frame 0 defines N and the faces; the other
/// frames must match them (module docs).
///
/// # Errors
/// `NoFrames` for an empty list; otherwise the first problem, in frame order, with its file,
/// frame and line.
pub fn read_obj_sequence(paths: &[PathBuf]) -> Result<Sequence, InputError> {
    read_with_threads(paths, reader_threads())
}

fn read_with_threads(paths: &[PathBuf], threads: usize) -> Result<Sequence, InputError> {
    let Some(first) = paths.first() else {
        return Err(InputError::new(InputErrorKind::NoFrames));
    };
    let mut frame0 = read_obj_mesh(first).map_err(|e| e.at_frame(0))?;
    let n = frame0.positions.len();
    read_frames_on(&paths[1..], 1, n, &frame0.triangles, threads, &mut frame0.positions)?;
    frame0.into_sequence(n).map_err(|e| {
        let frame = e.location.frame.unwrap_or(0);
        match paths.get(frame) {
            Some(p) if e.location.file.is_none() => e.in_file(p).at_frame(frame),
            _ => e,
        }
    })
}

/// Threads that parse OBJ frames: at most two, because the machines this runs on are small and
/// shared, and with two, reading is already a small part of an encode.
fn reader_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |p| p.get()).min(2)
}

/// [`read_frames`] on up to `threads` threads, appended to `out`.
fn read_frames_on(
    paths: &[PathBuf],
    first: usize,
    n: usize,
    reference: &[[u32; 3]],
    threads: usize,
    out: &mut Vec<[f32; 3]>,
) -> Result<(), InputError> {
    let parts: Vec<Result<Vec<[f32; 3]>, InputError>> = if threads < 2 || paths.len() < 4 {
        vec![read_frames(paths, first, n, reference)]
    } else {
        // Contiguous halves: frames are about equally costly, and the first error of the first
        // half is the first error overall, so errors do not depend on thread timing.
        let chunk = paths.len().div_ceil(threads);
        std::thread::scope(|s| {
            let handles: Vec<_> = paths
                .chunks(chunk)
                .enumerate()
                .map(|(i, part)| s.spawn(move || read_frames(part, first + i * chunk, n, reference)))
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic)))
                .collect()
        })
    };
    let _ = out.try_reserve_exact(parts.iter().map(|p| p.as_ref().map_or(0, Vec::len)).sum());
    for part in parts {
        out.extend_from_slice(&part?);
    }
    Ok(())
}

/// One OBJ file per frame, read when asked for ([`FrameSource`]): frame 0 is read when the
/// source is opened (it defines N and the faces); every other frame is parsed, and checked
/// against frame 0 as [`read_obj_sequence`] checks it, each time it is read.
pub struct ObjFrames {
    paths: Vec<PathBuf>,
    n: usize,
    /// Frame 0's triangles as written (what other frames are compared with).
    reference: Vec<[u32; 3]>,
    /// Frame 0's triangles validated ([`Sequence::new`]'s rules).
    faces: Vec<[u32; 3]>,
    cleanup: crate::sequence::Cleanup,
    attributes: Option<Attributes>,
}

impl ObjFrames {
    /// Opens the frames `paths` (in that order), reading frame 0.
    ///
    /// # Errors
    /// As [`read_obj_sequence`] for frame 0; `NoFrames` for an empty list.
    pub fn open(paths: Vec<PathBuf>) -> Result<ObjFrames, InputError> {
        let Some(first) = paths.first() else {
            return Err(InputError::new(InputErrorKind::NoFrames));
        };
        let frame0 = read_obj_mesh(first).map_err(|e| e.at_frame(0))?;
        let n = frame0.positions.len();
        let reference = frame0.triangles.clone();
        let seq = frame0.into_sequence(n).map_err(|e| e.in_file(first).at_frame(0))?;
        let attributes = seq.attributes().cloned();
        Ok(ObjFrames { paths, n, reference, faces: seq.faces().to_vec(), cleanup: seq.cleanup(), attributes })
    }
}

impl crate::source::FrameSource for ObjFrames {
    fn vertex_count(&self) -> usize {
        self.n
    }
    fn frame_count(&self) -> usize {
        self.paths.len()
    }
    fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }
    fn read(&self, frames: std::ops::Range<usize>) -> Result<std::borrow::Cow<'_, [[f32; 3]]>, InputError> {
        crate::source::check_range(&frames, self.paths.len())?;
        let mut out = Vec::new();
        read_frames_on(&self.paths[frames.clone()], frames.start, self.n, &self.reference, reader_threads(), &mut out)?;
        Ok(std::borrow::Cow::Owned(out))
    }
    fn cleanup(&self) -> crate::sequence::Cleanup {
        self.cleanup
    }
    fn attributes(&self) -> Option<&Attributes> {
        self.attributes.as_ref()
    }
}

/// Frames `first..first + paths.len()`, each checked against frame 0's `n` and `reference`.
fn read_frames(paths: &[PathBuf], first: usize, n: usize, reference: &[[u32; 3]]) -> Result<Vec<[f32; 3]>, InputError> {
    let mut out = Vec::new();
    // Only a hint: a failed reservation (absurd sizes) leaves growth to `push`.
    let _ = out.try_reserve_exact(n.saturating_mul(paths.len()));
    let mut buf = Vec::new();
    for (k, path) in paths.iter().enumerate() {
        let locate = |e: InputError| e.in_file(path).at_frame(first + k);
        read_into(path, &mut buf).map_err(locate)?;
        parse(&buf, &mut out, Faces::Compare { reference, vertices: n }).map_err(locate)?;
    }
    Ok(out)
}

fn read_into(path: &Path, buf: &mut Vec<u8>) -> Result<(), InputError> {
    buf.clear();
    File::open(path)
        .and_then(|mut f| f.read_to_end(buf))
        .map(drop)
        .map_err(|e| InputError::new(InputErrorKind::Io(e)).in_file(path))
}

/// What the parser does with the triangles of a file.
enum Faces<'a> {
    /// Keep them, with their attributes (frame 0, or a single file).
    Collect(&'a mut Collected),
    /// Check them against frame 0's triangles and vertex count.
    Compare { reference: &'a [[u32; 3]], vertices: usize },
}

/// What the file giving the connectivity holds besides positions.
#[derive(Default)]
struct Collected {
    triangles: Vec<[u32; 3]>,
    uv_values: Vec<[f32; 2]>,
    /// Per triangle, its corners' `vt` (0-based) or [`NONE`].
    uv_corners: Vec<[u32; 3]>,
    /// The largest positive `vt` index used (1-based) and its line, checked at the end.
    max_uv: Option<(u64, usize)>,
    materials: LabelRun,
    groups: LabelRun,
    libraries: Vec<MaterialLibrary>,
}

/// A face label as statements set it: the names seen, the current one, one per triangle.
#[derive(Default)]
struct LabelRun {
    names: Vec<String>,
    index: std::collections::HashMap<String, u32>,
    current: Option<u32>,
    faces: Vec<u32>,
}

impl LabelRun {
    fn set(&mut self, name: &str) {
        let next = self.names.len() as u32;
        let i = *self.index.entry(name.to_string()).or_insert(next);
        if i == next {
            self.names.push(name.to_string());
        }
        self.current = Some(i);
    }
    fn labels(self) -> Option<Labels> {
        (!self.names.is_empty()).then_some(Labels { names: self.names, faces: self.faces })
    }
}

impl Collected {
    fn attributes(self) -> Result<Attributes, InputError> {
        if let Some((t, line)) = self.max_uv.filter(|&(t, _)| t > self.uv_values.len() as u64) {
            let msg = format!("texture coordinate {t} used, but the file has {} `vt` lines", self.uv_values.len());
            return Err(InputError::new(parse_kind(msg)).at_line(line));
        }
        let uv = self
            .uv_corners
            .iter()
            .flatten()
            .any(|&t| t != NONE)
            .then_some(TexCoords::PerCorner { values: self.uv_values, corners: self.uv_corners });
        Ok(Attributes { uv, uv_origin: UvOrigin::BottomLeft, materials: self.materials.labels(), groups: self.groups.labels(), material_libraries: self.libraries })
    }
}

/// Where the largest vertex index of a file was used, to check it once the count is known.
struct MaxIndex {
    index: u32,
    face: usize,
    line: usize,
}

/// Parses one file's text, appending its vertices to `positions`. Errors carry the line only.
fn parse(bytes: &[u8], positions: &mut Vec<[f32; 3]>, mut faces: Faces<'_>) -> Result<(), InputError> {
    // OBJ is text: a NUL byte means another kind of file (a binary mesh, a cache, an image),
    // which would otherwise read as an OBJ file without vertices.
    if let Some(at) = bytes.iter().position(|&b| b == 0) {
        return Err(InputError::new(parse_kind(format!("not an OBJ file: binary data (a zero byte at offset {at})"))));
    }
    // One UTF-8 check for the whole file is much cheaper than one per number; invalid bytes
    // (in comments, say) become U+FFFD without moving any line.
    let text = match std::str::from_utf8(bytes) {
        Ok(t) => std::borrow::Cow::Borrowed(t),
        Err(_) => String::from_utf8_lossy(bytes),
    };
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let base = positions.len();
    let mut triangles = 0usize;
    let mut max_index: Option<MaxIndex> = None;
    let mut first_diff: Option<(usize, usize)> = None;
    let mut cur = Cursor { text, pos: 0 };
    let mut line_no = 0;
    loop {
        line_no += 1;
        let at = |kind: InputErrorKind| InputError::new(kind).at_line(line_no);
        match cur.token() {
            Some("v") => {
                let mut p = [0f32; 3];
                for (k, c) in p.iter_mut().enumerate() {
                    let Some(tok) = cur.token() else {
                        return Err(at(parse_kind(format!("a `v` line needs 3 coordinates, found {k}"))));
                    };
                    *c = tok.parse().map_err(|_| at(parse_kind(format!("bad number {tok:?}"))))?;
                }
                let vertex = positions.len() - base;
                if !p.iter().all(|c| c.is_finite()) {
                    return Err(at(InputErrorKind::NonFinite { vertex }));
                }
                if vertex >= MAX_VERTICES {
                    return Err(at(InputErrorKind::TooManyVertices { found: vertex + 1, max: MAX_VERTICES }));
                }
                positions.push(p);
            }
            Some("vt") => {
                if let Faces::Collect(c) = &mut faces {
                    let mut uv = [0f32; 2];
                    for (k, x) in uv.iter_mut().enumerate() {
                        match cur.token().filter(|t| !t.starts_with('#')) {
                            Some(tok) => *x = tok.parse().map_err(|_| at(parse_kind(format!("bad number {tok:?}"))))?,
                            None if k == 0 => return Err(at(parse_kind("a `vt` line needs a coordinate".into()))),
                            None => break,
                        }
                    }
                    if !uv.iter().all(|x| x.is_finite()) {
                        return Err(at(parse_kind(format!("texture coordinate {} is not finite", c.uv_values.len() + 1))));
                    }
                    c.uv_values.push(uv);
                }
            }
            Some(statement @ ("usemtl" | "g" | "mtllib")) => {
                if let Faces::Collect(c) = &mut faces {
                    let name = cur.rest();
                    match statement {
                        "usemtl" => c.materials.set(name),
                        "g" => c.groups.set(name),
                        _ => c.libraries.push(MaterialLibrary::named(name)),
                    }
                }
            }
            Some("f") => {
                let defined = positions.len() - base;
                let mut corners = 0usize;
                let (mut c0, mut prev) = (0u32, 0u32);
                let (mut t0, mut tprev) = (NONE, NONE);
                while let Some(tok) = cur.token().filter(|t| !t.starts_with('#')) {
                    let v = corner_vertex(tok, defined, triangles).map_err(at)?;
                    let uv = match &mut faces {
                        Faces::Collect(c) => corner_uv(tok, c, line_no).map_err(at)?,
                        Faces::Compare { .. } => NONE,
                    };
                    corners += 1;
                    if corners == 1 {
                        (c0, t0) = (v, uv);
                    } else if corners > 2 {
                        let t = [c0, prev, v];
                        let face = triangles;
                        triangles += 1;
                        match &mut faces {
                            Faces::Collect(c) => {
                                c.uv_corners.push([t0, tprev, uv]);
                                for l in [&mut c.materials, &mut c.groups] {
                                    l.faces.push(l.current.unwrap_or(NONE));
                                }
                                let out = &mut c.triangles;
                                out.push(t);
                                let top = t[0].max(t[1]).max(t[2]);
                                if max_index.as_ref().filter(|m| m.index >= top).is_none() {
                                    max_index = Some(MaxIndex { index: top, face, line: line_no });
                                }
                            }
                            Faces::Compare { reference, .. } => {
                                if first_diff.is_none() && reference.get(face).is_some_and(|r| *r != t) {
                                    first_diff = Some((face, line_no));
                                }
                            }
                        }
                    }
                    (prev, tprev) = (v, uv);
                }
                if corners < 3 {
                    return Err(at(InputErrorKind::TooFewCorners { corners }));
                }
            }
            _ => {}
        }
        if !cur.next_line() {
            break;
        }
    }
    let n = positions.len() - base;
    match faces {
        Faces::Collect(_) => {
            if let Some(m) = max_index.filter(|m| m.index as usize >= n) {
                let kind = InputErrorKind::FaceIndexOutOfRange { face: m.face, index: i64::from(m.index) + 1, vertices: n };
                return Err(InputError::new(kind).at_line(m.line));
            }
        }
        Faces::Compare { reference, vertices } => {
            if n != vertices {
                return Err(InputErrorKind::VertexCountMismatch { expected: vertices, found: n }.into());
            }
            if triangles != reference.len() {
                return Err(InputErrorKind::FaceCountMismatch { expected: reference.len(), found: triangles }.into());
            }
            if let Some((face, line)) = first_diff {
                return Err(InputError::new(InputErrorKind::FaceMismatch { face }).at_line(line));
            }
        }
    }
    Ok(())
}

/// The 0-based vertex of a corner token (`i`, `i/t`, `i//n`, `i/t/n`), with `defined` vertices
/// read so far. Positive indices are only bounded here by `MAX_VERTICES`; the caller checks them
/// against the final count.
fn corner_vertex(tok: &str, defined: usize, face: usize) -> Result<u32, InputErrorKind> {
    let digits = tok.split('/').next().unwrap_or(tok);
    let Some(written) = parse_index(digits.as_bytes()) else {
        return Err(parse_kind(format!("bad vertex index {tok:?}")));
    };
    let out_of_range = InputErrorKind::FaceIndexOutOfRange { face, index: written, vertices: defined };
    let zero_based = if written > 0 {
        written.unsigned_abs() - 1
    } else {
        // 0 is never valid; -k is the k-th vertex counting back from the last one read.
        match (defined as u64).checked_sub(written.unsigned_abs()) {
            Some(v) if written < 0 => v,
            _ => return Err(out_of_range),
        }
    };
    if zero_based >= MAX_VERTICES as u64 {
        return Err(out_of_range);
    }
    u32::try_from(zero_based).map_err(|_| out_of_range)
}

/// The 0-based `vt` of a corner token (`i/t`, `i/t/n`), or [`NONE`] if it has none; a positive
/// index past the `vt` lines read so far is recorded for the check at the end of the file.
fn corner_uv(tok: &str, c: &mut Collected, line: usize) -> Result<u32, InputErrorKind> {
    let Some(t) = tok.split('/').nth(1).filter(|t| !t.is_empty()) else { return Ok(NONE) };
    let written = parse_index(t.as_bytes()).ok_or_else(|| parse_kind(format!("bad texture coordinate index {tok:?}")))?;
    let defined = c.uv_values.len() as u64;
    let bad = || parse_kind(format!("texture coordinate index {written} in {tok:?} with {defined} `vt` lines so far"));
    let zero_based = match written {
        0 => return Err(bad()),
        w if w > 0 => {
            if c.max_uv.is_none_or(|(m, _)| m < w as u64) {
                c.max_uv = Some((w as u64, line));
            }
            w as u64 - 1
        }
        w => defined.checked_sub(w.unsigned_abs()).ok_or_else(bad)?,
    };
    u32::try_from(zero_based).ok().filter(|&t| t != NONE).ok_or_else(bad)
}

/// A decimal integer with an optional sign; `None` if malformed or beyond `i64`.
fn parse_index(s: &[u8]) -> Option<i64> {
    let (neg, digits) = match s.first()? {
        b'-' => (true, &s[1..]),
        b'+' => (false, &s[1..]),
        _ => (false, s),
    };
    if digits.is_empty() {
        return None;
    }
    let mut v: i64 = 0;
    for &d in digits {
        if !d.is_ascii_digit() {
            return None;
        }
        v = v.checked_mul(10)?.checked_add(i64::from(d - b'0'))?;
    }
    Some(if neg { -v } else { v })
}

fn parse_kind(msg: String) -> InputErrorKind {
    InputErrorKind::Parse(msg)
}

/// Splits lines into tokens in one pass over the bytes (no per-line slicing or iterator
/// adapters: this loop is most of the reading time).
struct Cursor<'a> {
    text: &'a str,
    pos: usize,
}

impl<'a> Cursor<'a> {
    /// The next token of the current line; `None` at its end (the `\n` is left to `next_line`).
    fn token(&mut self) -> Option<&'a str> {
        let b = self.text.as_bytes();
        while self.pos < b.len() && matches!(b[self.pos], b' ' | b'\t' | b'\r' | b'\x0b' | b'\x0c') {
            self.pos += 1;
        }
        let start = self.pos;
        while self.pos < b.len() && !matches!(b[self.pos], b' ' | b'\t' | b'\r' | b'\n' | b'\x0b' | b'\x0c') {
            self.pos += 1;
        }
        // Tokens start and end at ASCII bytes or the ends of the text, so `get` cannot fail;
        // were it to, the token would be rejected as malformed rather than panic.
        (self.pos > start).then(|| self.text.get(start..self.pos).unwrap_or("\u{fffd}"))
    }

    /// The rest of the current line, without surrounding blanks (the `\n` is left to
    /// `next_line`).
    fn rest(&mut self) -> &'a str {
        let b = self.text.as_bytes();
        let start = self.pos;
        while self.pos < b.len() && b[self.pos] != b'\n' {
            self.pos += 1;
        }
        self.text.get(start..self.pos).unwrap_or_default().trim()
    }

    /// Moves past the end of the current line; `false` once the text is exhausted.
    fn next_line(&mut self) -> bool {
        let rest = self.text.as_bytes().get(self.pos..).unwrap_or_default();
        match rest.iter().position(|&c| c == b'\n') {
            Some(i) => {
                self.pos += i + 1;
                true
            }
            None => {
                self.pos = self.text.len();
                false
            }
        }
    }
}

/// Writes `seq` as `dir/frame_00001.obj`, ... plus the marker file [`OUTPUT_MARKER`] and the
/// `.mtl` files whose text `seq`'s attributes hold (module docs).
///
/// Nothing half-written: the frames go into a hidden sibling directory, which is renamed to `dir`
/// when complete. `dir` may be absent (its parents are created), an empty directory, or a
/// previous output of this function (it holds the marker and only `frame_<digits>.obj` and
/// `.mtl` files), which is replaced whole. Anything else is refused with
/// `ErrorKind::AlreadyExists`, so user files are never deleted.
///
/// # Errors
/// I/O errors, with the path in the message.
pub fn write_obj_sequence(dir: &Path, seq: &dyn FrameSource) -> io::Result<()> {
    check_replaceable(dir)?;
    let n = seq.vertex_count();
    let libraries = library_files(seq.attributes());
    // Everything but the `v` and `vn` lines is the same in every frame: made once.
    let (head, tail) = frame_text(seq.faces(), seq.attributes(), &libraries);
    atomic::replace_dir(dir, |tmp| {
        // The folder's parents exist now: its absolute path is where texture paths start.
        let here = super::mtl::absolute_folder(dir)?.join(dir.file_name().unwrap_or_default());
        for (file, text) in libraries.iter().flatten() {
            let path = tmp.join(file);
            std::fs::write(&path, super::mtl::relativize(text, &here)).map_err(|e| with_path(e, &path))?;
        }
        super::for_each_block(seq, |first, frames| {
            for (k, frame) in frames.chunks_exact(n.max(1)).enumerate() {
                let path = tmp.join(frame_file_name(first + k));
                write_frame(&path, &head, frame, seq.faces(), &tail).map_err(|e| with_path(e, &path))?;
            }
            Ok(())
        })?;
        let marker = tmp.join(OUTPUT_MARKER);
        std::fs::write(&marker, "written by dms write_obj_sequence; the directory is replaced whole on rewrite\n")
            .map_err(|e| with_path(e, &marker))
    })
}

/// `frame_00001.obj` for frame 0: 1-based, like most exporters.
fn frame_file_name(frame: usize) -> String {
    format!("frame_{:05}.obj", frame + 1)
}

/// Per material library, the file written beside the frames and its text: libraries with a
/// text whose name ends in `.mtl`, by file name (the first of each name).
fn library_files(attrs: Option<&Attributes>) -> Vec<Option<(String, &str)>> {
    let mut taken = Vec::new();
    let Some(a) = attrs else { return Vec::new() };
    a.material_libraries
        .iter()
        .map(|l| {
            let text = l.text.as_deref()?;
            let file = Path::new(&l.name).file_name()?.to_str()?.to_string();
            if !is_library_file_name(&file) || taken.contains(&file) {
                return None;
            }
            taken.push(file.clone());
            Some((file, text))
        })
        .collect()
}

/// What a frame's file holds before its `v` lines (`mtllib`) and after its `vn` lines (`vt`
/// lines, then the faces with their `usemtl` and `g` statements where the label changes).
fn frame_text(faces: &[[u32; 3]], attrs: Option<&Attributes>, libraries: &[Option<(String, &str)>]) -> (String, String) {
    use std::fmt::Write as _;
    let (mut head, mut tail) = (String::new(), String::new());
    let none = Attributes::default();
    let a = attrs.unwrap_or(&none);
    for (k, lib) in a.material_libraries.iter().enumerate() {
        let name = libraries.get(k).and_then(Option::as_ref).map_or(lib.name.as_str(), |(file, _)| file);
        let _ = writeln!(head, "mtllib {name}");
    }
    let (values, corners): (&[[f32; 2]], Option<&[[u32; 3]]>) = match &a.uv {
        Some(TexCoords::PerVertex(v)) => (v, None),
        Some(TexCoords::PerCorner { values, corners }) => (values, Some(corners)),
        None => (&[], None),
    };
    // `{}` on f32 prints the shortest decimal that parses back to the same bits. OBJ's origin
    // is the image's bottom-left: glTF's UVs are turned over.
    for &uv in values {
        let uv = a.uv_origin.convert(uv, UvOrigin::BottomLeft);
        let _ = writeln!(tail, "vt {} {}", uv[0], uv[1]);
    }
    let (mut material, mut group) = (NONE, NONE);
    for (t, f) in faces.iter().enumerate() {
        for (label, now, statement) in [(&a.groups, &mut group, "g"), (&a.materials, &mut material, "usemtl")] {
            let Some(l) = label else { continue };
            let this = l.faces.get(t).copied().unwrap_or(NONE);
            if this != *now {
                *now = this;
                let name = l.names.get(this as usize).map_or("", String::as_str);
                let _ = writeln!(tail, "{statement} {name}");
            }
        }
        tail.push('f');
        for j in 0..3 {
            let v = u64::from(f[j]) + 1;
            let uv = match (corners, a.uv.is_some()) {
                (Some(c), _) => c.get(t).map_or(NONE, |c| c[j]),
                (None, true) => f[j],
                (None, false) => NONE,
            };
            // Vertex v's normal is `vn` line v.
            let _ = match uv {
                NONE => write!(tail, " {v}//{v}"),
                uv => write!(tail, " {v}/{}/{v}", u64::from(uv) + 1),
            };
        }
        tail.push('\n');
    }
    (head, tail)
}

fn write_frame(path: &Path, head: &str, positions: &[[f32; 3]], faces: &[[u32; 3]], tail: &str) -> io::Result<()> {
    let file = File::create_new(path)?;
    let mut w = io::BufWriter::with_capacity(1 << 16, file);
    w.write_all(head.as_bytes())?;
    // `{}` on f32 prints the shortest decimal that parses back to the same bits (and never an
    // exponent), which is what makes the round trip exact.
    for p in positions {
        writeln!(w, "v {} {} {}", p[0], p[1], p[2])?;
    }
    // Normals need no exactness: four decimals are within 0.01 degrees.
    for n in super::normals::vertex_normals(positions, faces) {
        writeln!(w, "vn {:.4} {:.4} {:.4}", n[0], n[1], n[2])?;
    }
    w.write_all(tail.as_bytes())?;
    w.into_inner().map_err(io::IntoInnerError::into_error)?.sync_all()
}

fn check_replaceable(dir: &Path) -> io::Result<()> {
    let meta = match std::fs::symlink_metadata(dir) {
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(with_path(e, dir)),
        Ok(m) => m,
    };
    let refuse = |why: &str| Err(io::Error::new(io::ErrorKind::AlreadyExists, format!("{}: {why}", dir.display())));
    if !meta.is_dir() {
        return refuse("exists and is not a directory");
    }
    let (mut entries, mut has_marker, mut foreign) = (0usize, false, false);
    for entry in std::fs::read_dir(dir).map_err(|e| with_path(e, dir))? {
        let entry = entry.map_err(|e| with_path(e, dir))?;
        entries += 1;
        let name = entry.file_name();
        let name = name.to_string_lossy();
        let is_file = entry.file_type().map_err(|e| with_path(e, &entry.path()))?.is_file();
        if name == OUTPUT_MARKER {
            has_marker = true;
        } else if !(is_file && (is_frame_file_name(&name) || is_library_file_name(&name))) {
            foreign = true;
        }
    }
    if entries > 0 && (foreign || !has_marker) {
        return refuse(&format!(
            "not empty and not a previous dms output (which holds {OUTPUT_MARKER}, frame_*.obj and *.mtl files only); \
             refusing to replace it"
        ));
    }
    Ok(())
}

/// A material file the writer may write or replace.
fn is_library_file_name(name: &str) -> bool {
    name.to_ascii_lowercase().ends_with(".mtl") && !name.starts_with('.')
}

fn is_frame_file_name(name: &str) -> bool {
    name.strip_prefix("frame_")
        .and_then(|r| r.strip_suffix(".obj"))
        .is_some_and(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()))
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{sample_sequence, write, TempDir};
    use super::super::{obj_files_in_dir, read_input};
    use super::*;

    fn bits(s: &Sequence) -> Vec<[u32; 3]> {
        s.positions().iter().map(|p| p.map(f32::to_bits)).collect()
    }

    fn read_one(text: &str) -> Result<Sequence, InputError> {
        let t = TempDir::new("obj-one");
        let p = write(t.path(), "a.obj", text);
        read_obj_sequence(&[p])
    }

    /// Writes frames `texts` as 1.obj, 2.obj, ... and reads them as a sequence, on one thread
    /// and on two: the outcome, errors included, must not depend on the thread count.
    fn read_many(texts: &[String]) -> (TempDir, Result<Sequence, InputError>) {
        let t = TempDir::new("obj-many");
        for (i, text) in texts.iter().enumerate() {
            write(t.path(), &format!("{}.obj", i + 1), text);
        }
        let files = obj_files_in_dir(t.path()).unwrap();
        let one = read_with_threads(&files, 1);
        let two = read_with_threads(&files, 2);
        assert_eq!(format!("{one:?}"), format!("{two:?}"));
        (t, two)
    }

    fn assert_at(e: &InputError, file: &str, line: Option<usize>, frame: Option<usize>) {
        let got = e.location.file.as_ref().and_then(|f| f.file_name()).map(|n| n.to_string_lossy().into_owned());
        assert_eq!(got.as_deref(), Some(file), "{e}");
        assert_eq!((e.location.line, e.location.frame), (line, frame), "{e}");
    }

    const QUAD: &str = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n";

    #[test]
    fn round_trip_keeps_order_and_bits() {
        let t = TempDir::new("obj-round-trip");
        let seq = sample_sequence(6);
        let dir = t.path().join("out");
        write_obj_sequence(&dir, &seq).unwrap();
        let files = obj_files_in_dir(&dir).unwrap();
        assert_eq!(files.len(), 6);
        assert!(files[0].ends_with("frame_00001.obj"));
        let back = read_obj_sequence(&files).unwrap();
        assert_eq!(back.vertex_count(), 6);
        assert_eq!(back.faces(), seq.faces());
        assert_eq!(bits(&back), bits(&seq));
        // Frame 0 has the edge cases: the text is what `{}` printed, and no exponent appears.
        let text = std::fs::read_to_string(&files[0]).unwrap();
        assert!(text.starts_with("v 0.1 -0 0.33333334\n"), "{text}");
        assert!(text.ends_with("f 5//5 3//3 6//6\nf 2//2 6//6 3//3\nf 4//4 2//2 3//3\n"), "{text}");
        assert!(!text.contains('e'));
        // One unit normal per vertex, from the frame's positions.
        let normals: Vec<[f64; 3]> = text
            .lines()
            .filter_map(|l| l.strip_prefix("vn "))
            .map(|l| {
                let v: Vec<f64> = l.split(' ').map(|x| x.parse().unwrap()).collect();
                [v[0], v[1], v[2]]
            })
            .collect();
        assert_eq!(normals.len(), 6);
        assert!(normals.iter().all(|n| ((n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt() - 1.0).abs() < 1e-3), "{normals:?}");
    }

    #[test]
    fn material_files_are_written_beside_the_frames_with_texture_paths_from_there() {
        let t = TempDir::new("obj-mtl");
        let tex = t.path().join("assets/skin.png");
        let text = format!("newmtl skin\nmap_Kd {}\nmap_Ks rel.png\n", tex.display());
        let libraries = vec![
            MaterialLibrary { name: "sub/skin.mtl".into(), text: Some(text) },
            MaterialLibrary::named("missing.mtl"),
            MaterialLibrary { name: "frame_00001.obj".into(), text: Some("not a material file name".into()) },
        ];
        let seq = sample_sequence(2).with_attributes(Attributes { material_libraries: libraries, ..Attributes::default() });
        let dir = t.path().join("out/frames");
        write_obj_sequence(&dir, &seq).unwrap();
        let written = std::fs::read_to_string(dir.join("skin.mtl")).unwrap();
        assert_eq!(written, "newmtl skin\nmap_Kd ../../assets/skin.png\nmap_Ks rel.png\n");
        let frame = std::fs::read_to_string(dir.join("frame_00001.obj")).unwrap();
        assert!(frame.starts_with("mtllib skin.mtl\nmtllib missing.mtl\nmtllib frame_00001.obj\nv "), "{frame}");
        assert!(frame.contains("\nf "), "a library named like a frame is not written over it");
        // A folder holding .mtl files it wrote is replaced on the next write.
        write_obj_sequence(&dir, &seq).unwrap();
    }

    #[test]
    fn output_directory_rules() {
        let t = TempDir::new("obj-out-dir");
        let seq = sample_sequence(3);
        let dir = t.path().join("a/b/out");
        write_obj_sequence(&dir, &seq).unwrap();
        // A previous output is replaced whole (fewer frames now: no stale frame_00003.obj).
        let shorter = seq.with_positions(seq.positions()[..12].to_vec()).unwrap();
        write_obj_sequence(&dir, &shorter).unwrap();
        assert_eq!(obj_files_in_dir(&dir).unwrap().len(), 2);
        // An empty directory is fine.
        let empty = t.path().join("empty");
        std::fs::create_dir(&empty).unwrap();
        write_obj_sequence(&empty, &seq).unwrap();
        // Foreign content, or an extra file in an output, is refused and left alone.
        let user = t.path().join("user");
        std::fs::create_dir(&user).unwrap();
        write(&user, "frame_00001.obj", "mine");
        let e = write_obj_sequence(&user, &seq).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::AlreadyExists);
        assert!(e.to_string().contains("user"), "{e}");
        write(&dir, "notes.txt", "mine");
        assert_eq!(write_obj_sequence(&dir, &seq).unwrap_err().kind(), io::ErrorKind::AlreadyExists);
        assert_eq!(std::fs::read_to_string(dir.join("notes.txt")).unwrap(), "mine");
        let file = write(t.path(), "plain", "x");
        assert_eq!(write_obj_sequence(&file, &seq).unwrap_err().kind(), io::ErrorKind::AlreadyExists);
        // No temporary sibling is left behind.
        let hidden: Vec<_> = std::fs::read_dir(t.path().join("a/b"))
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
            .collect();
        assert!(hidden.is_empty());
    }

    #[test]
    fn syntax_that_is_accepted() {
        let text = "\u{feff}# comment\r\nmtllib m.mtl\r\no obj\r\ng grp\r\ns 1\r\nusemtl red\r\n\r\n\
                    v 1 2 3\r\nv 4 5 6 1.0\r\n  v\t7 8 9 0.5 0.5 0.5\r\nvt 0.5 0.5\r\nvt 1 0 0\r\nvt 0.25\r\nvn 0 0 1\r\n\
                    v -1e-3 +2.5 .5\r\nf 1/1/1 2/2/2 3/-1/3 # tail\r\nf 2//1 -1//1 -2//1\r\nl 1 2\r\np 1\r\n";
        let s = read_one(text).unwrap();
        assert_eq!(s.positions(), &[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0], [-1e-3, 2.5, 0.5]]);
        assert_eq!(s.faces(), &[[0, 1, 2], [1, 3, 2]]);
        let a = s.attributes().unwrap();
        let uv = TexCoords::PerCorner { values: vec![[0.5, 0.5], [1.0, 0.0], [0.25, 0.0]], corners: vec![[0, 1, 2], [NONE; 3]] };
        assert_eq!(a.uv, Some(uv));
        assert_eq!(a.material_libraries, [MaterialLibrary::named("m.mtl")]);
        assert_eq!(a.materials, Some(Labels { names: vec!["red".into()], faces: vec![0, 0] }));
        assert_eq!(a.groups, Some(Labels { names: vec!["grp".into()], faces: vec![0, 0] }));
    }

    #[test]
    fn negative_indices_count_back_from_the_last_vertex_so_far() {
        let s = read_one("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\nv 1 1 0\nf -3 -2 -1\n").unwrap();
        assert_eq!(s.faces(), &[[0, 1, 2], [1, 2, 3]]);
        let e = read_one("v 0 0 0\nv 1 0 0\nf -1 -2 -3\nv 0 1 0\n").unwrap_err();
        assert!(matches!(e.kind, InputErrorKind::FaceIndexOutOfRange { face: 0, index: -3, vertices: 2 }), "{e}");
        assert_at(&e, "a.obj", Some(3), Some(0));
    }

    #[test]
    fn polygons_become_fans() {
        let s = read_one(QUAD).unwrap();
        assert_eq!(s.faces(), &[[0, 1, 2], [0, 2, 3]]);
        let s = read_one("v 0 0 0\nv 1 0 0\nv 2 1 0\nv 1 2 0\nv 0 1 0\nf 5 4 3 2 1\n").unwrap();
        assert_eq!(s.faces(), &[[4, 3, 2], [4, 2, 1], [4, 1, 0]]);
        // Faces may come before the vertices they use.
        let s = read_one("f 1 2 3\nv 0 0 0\nv 1 0 0\nv 0 1 0\n").unwrap();
        assert_eq!(s.faces(), &[[0, 1, 2]]);
    }

    #[test]
    fn bad_files_name_file_and_line() {
        type Check = fn(&InputErrorKind) -> bool;
        let cases: [(&str, usize, Check); 9] = [
            ("v 0 0 0\nv 1 0.5x 0\n", 2, |k| matches!(k, InputErrorKind::Parse(m) if m.contains("0.5x"))),
            ("v 0 0 0\n\nv 1 0\n", 3, |k| matches!(k, InputErrorKind::Parse(m) if m.contains("found 2"))),
            ("v 0 0 0\nv 1 nan 0\n", 2, |k| matches!(k, InputErrorKind::NonFinite { vertex: 1 })),
            ("v 0 0 0\nv 1 1e39 0\n", 2, |k| matches!(k, InputErrorKind::NonFinite { vertex: 1 })),
            ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 0 1 2\n", 5, |k| {
                matches!(k, InputErrorKind::FaceIndexOutOfRange { face: 1, index: 0, vertices: 3 })
            }),
            ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3 4 9\nf 1 2 4\n", 4, |k| {
                matches!(k, InputErrorKind::FaceIndexOutOfRange { face: 2, index: 9, vertices: 3 })
            }),
            ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999\n", 4, |k| matches!(k, InputErrorKind::Parse(_))),
            ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2/ /3\n", 4, |k| matches!(k, InputErrorKind::Parse(_))),
            ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", 4, |k| matches!(k, InputErrorKind::TooFewCorners { corners: 2 })),
        ];
        for (text, line, want) in cases {
            let e = read_one(text).unwrap_err();
            assert!(want(&e.kind), "{text:?}: {e}");
            assert_at(&e, "a.obj", Some(line), Some(0));
            assert!(e.to_string().contains(&format!("a.obj:{line}: frame 0: ")), "{e}");
        }
        let e = read_one("# nothing\n").unwrap_err();
        assert!(matches!(e.kind, InputErrorKind::NoVertices));
        let e = read_obj_sequence(&[]).unwrap_err();
        assert!(matches!(e.kind, InputErrorKind::NoFrames));
    }

    #[test]
    fn later_frames_must_match_frame_0() {
        let frames = |k: usize, bad: &str| -> Vec<String> {
            (0..8).map(|i| if i == k { bad.to_string() } else { QUAD.to_string() }).collect()
        };
        let (_t, r) = read_many(&frames(0, QUAD));
        assert_eq!(r.unwrap().frame_count(), 8);

        let (_t, r) = read_many(&frames(6, "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3 4\n"));
        let e = r.unwrap_err();
        assert!(matches!(e.kind, InputErrorKind::VertexCountMismatch { expected: 4, found: 3 }), "{e}");
        assert_at(&e, "7.obj", None, Some(6));

        let (_t, r) = read_many(&frames(2, "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\n"));
        let e = r.unwrap_err();
        assert!(matches!(e.kind, InputErrorKind::FaceCountMismatch { expected: 2, found: 1 }), "{e}");
        assert_at(&e, "3.obj", None, Some(2));

        let (_t, r) = read_many(&frames(5, "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n\nf 2 3 4 1\n"));
        let e = r.unwrap_err();
        assert!(matches!(e.kind, InputErrorKind::FaceMismatch { face: 0 }), "{e}");
        assert_at(&e, "6.obj", Some(6), Some(5));

        // The same triangles written as two triangles instead of one quad are the same faces.
        let (_t, r) = read_many(&frames(3, "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n"));
        assert!(r.is_ok());

        // With errors in several frames (on both threads), the first frame's is reported.
        let mut texts = frames(7, "v 0 0 0\nv 1 x 0\n");
        texts[4] = "v 0 0 0\n".into();
        let (_t, r) = read_many(&texts);
        assert_at(&r.unwrap_err(), "5.obj", None, Some(4));
        let (_t, r) = read_many(&frames(7, "v 0 0 0\nv 1 x 0\n"));
        assert_at(&r.unwrap_err(), "8.obj", Some(2), Some(7));
    }

    #[test]
    fn missing_file_is_an_io_error_naming_it() {
        let t = TempDir::new("obj-missing");
        let a = write(t.path(), "a.obj", QUAD);
        let e = read_obj_sequence(&[a, t.path().join("b.obj")]).unwrap_err();
        assert!(matches!(e.kind, InputErrorKind::Io(_)));
        assert_at(&e, "b.obj", None, Some(1));
    }

    /// Real data (optional): the INRIA walking cat, quads and pentagons, 35 frames.
    #[test]
    fn walking_cat() {
        let Some(root) = dms_e2e::data_root() else {
            eprintln!("skipping walking_cat: real data not found (set DMS_DATA or provide ../shared/data)");
            return;
        };
        let dir = root.join("walking-cat/OBJ");
        if !dir.is_dir() {
            eprintln!("skipping walking_cat: {} not found (set DMS_DATA)", dir.display());
            return;
        }
        let s = read_input(dir.to_str().unwrap(), None).unwrap();
        assert_eq!((s.vertex_count(), s.frame_count()), (1297, 35));
        // 59 triangles, 1175 quads, 37 pentagons, 14 hexagons, fanned.
        assert_eq!(s.faces().len() + s.cleanup().degenerate_faces + s.cleanup().duplicate_faces, 59 + 2 * 1175 + 3 * 37 + 4 * 14);
    }
}
