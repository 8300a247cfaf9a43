//! A validated dynamic mesh sequence: one triangle connectivity, F frames of N positions.
//!
//! Validation rules (the behaviour the readers and the encoder rely on):
//! - at least one frame and one vertex; every frame has exactly N positions; all coordinates finite;
//! - every face index is `< N`;
//! - degenerate faces (a vertex repeated within one triangle) carry no surface and are removed;
//!   exact duplicates (the same three corners in the same cyclic order) are removed too.
//!   Both counts are kept in [`Cleanup`] so tools can report them;
//! - unreferenced vertices are kept: vertex numbering is never changed.

use crate::attributes::Attributes;
use crate::error::{InputError, InputErrorKind};

/// Vertex positions of one frame.
pub type Frame = [[f32; 3]];

/// Upper bound on N (vertex indices are u32 everywhere, and the codec allocates per vertex).
pub const MAX_VERTICES: usize = 1 << 28;

/// A validated mesh sequence. Positions are stored frame-major: frame f, vertex i is
/// `positions[f * N + i]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Sequence {
    vertex_count: usize,
    faces: Vec<[u32; 3]>,
    positions: Vec<[f32; 3]>,
    cleanup: Cleanup,
    attributes: Option<Box<Attributes>>,
    fps: Option<f64>,
}

/// What validation removed from the connectivity.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Cleanup {
    /// Triangles removed because they repeat a vertex.
    pub degenerate_faces: usize,
    /// Triangles removed as exact copies of an earlier one (same corners, same cyclic order).
    pub duplicate_faces: usize,
}

impl Sequence {
    /// Builds a sequence from triangles and frame-major positions (`F * N` entries).
    ///
    /// # Errors
    /// [`InputError`] naming the frame, vertex or face at fault (see the module docs for the rules).
    pub fn new(
        vertex_count: usize,
        faces: Vec<[u32; 3]>,
        positions: Vec<[f32; 3]>,
    ) -> Result<Self, InputError> {
        Sequence::validated(vertex_count, faces, positions).map(|(s, _)| s)
    }

    /// [`Sequence::new`], and the indices of the triangles that validation kept.
    fn validated(
        vertex_count: usize,
        faces: Vec<[u32; 3]>,
        positions: Vec<[f32; 3]>,
    ) -> Result<(Self, Vec<usize>), InputError> {
        if vertex_count == 0 {
            return Err(InputErrorKind::NoVertices.into());
        }
        if vertex_count > MAX_VERTICES {
            return Err(InputErrorKind::TooManyVertices { found: vertex_count, max: MAX_VERTICES }.into());
        }
        if positions.is_empty() {
            return Err(InputErrorKind::NoFrames.into());
        }
        if !positions.len().is_multiple_of(vertex_count) {
            let frame = positions.len() / vertex_count;
            return Err(InputError::new(InputErrorKind::VertexCountMismatch {
                expected: vertex_count,
                found: positions.len() % vertex_count,
            })
            .at_frame(frame));
        }
        for (k, p) in positions.iter().enumerate() {
            if !p.iter().all(|c| c.is_finite()) {
                return Err(InputError::new(InputErrorKind::NonFinite { vertex: k % vertex_count })
                    .at_frame(k / vertex_count));
            }
        }
        let (faces, cleanup, kept) = clean_faces(vertex_count, faces)?;
        Ok((Sequence { vertex_count, faces, positions, cleanup, attributes: None, fps: None }, kept))
    }

    /// [`Sequence::new`] for triangles that carry attributes (aligned with `faces` as given):
    /// the attributes of the triangles validation removes go with them.
    ///
    /// # Errors
    /// As [`Sequence::new`]; attributes that do not fit the mesh ([`Attributes::check`]).
    pub fn with_face_attributes(
        vertex_count: usize,
        faces: Vec<[u32; 3]>,
        positions: Vec<[f32; 3]>,
        attributes: Attributes,
    ) -> Result<Self, InputError> {
        attributes.check(vertex_count, &faces).map_err(|e| InputError::new(InputErrorKind::Parse(e)))?;
        let t = faces.len();
        let (seq, kept) = Sequence::validated(vertex_count, faces, positions)?;
        Ok(seq.with_attributes(if kept.len() == t { attributes } else { attributes.retain(&kept) }))
    }

    /// The same sequence with `attributes` (aligned with [`Sequence::faces`]; empty ones are
    /// dropped).
    ///
    /// ```
    /// use dms_core::{attributes::{Attributes, TexCoords}, synth};
    /// let seq = synth::twisting_cylinder(8, 6, 2);
    /// let uv = TexCoords::PerVertex(vec![[0.5, 0.5]; seq.vertex_count()]);
    /// let seq = seq.with_attributes(Attributes { uv: Some(uv), ..Attributes::default() });
    /// assert!(seq.attributes().is_some());
    /// ```
    pub fn with_attributes(mut self, attributes: Attributes) -> Self {
        self.attributes = (!attributes.is_empty()).then(|| Box::new(attributes));
        self
    }

    /// UVs, face labels and material libraries, aligned with [`Sequence::faces`].
    pub fn attributes(&self) -> Option<&Attributes> {
        self.attributes.as_deref()
    }

    /// The same sequence with a frame rate (frames per second; `None`: unknown).
    ///
    /// ```
    /// use dms_core::{synth, FrameSource};
    /// let seq = synth::twisting_cylinder(8, 6, 2).with_frame_rate(Some(24.0));
    /// assert_eq!(seq.frame_rate(), Some(24.0));
    /// ```
    pub fn with_frame_rate(mut self, fps: Option<f64>) -> Self {
        self.fps = fps;
        self
    }

    /// Frames per second, where the input said.
    pub fn frame_rate(&self) -> Option<f64> {
        self.fps
    }

    /// Builds a sequence from one position vector per frame.
    ///
    /// # Errors
    /// As [`Sequence::new`]; a frame whose length differs from frame 0's is named.
    pub fn from_frames(faces: Vec<[u32; 3]>, frames: Vec<Vec<[f32; 3]>>) -> Result<Self, InputError> {
        let n = frames.first().map(Vec::len).ok_or(InputError::new(InputErrorKind::NoFrames))?;
        for (f, fr) in frames.iter().enumerate() {
            if fr.len() != n {
                return Err(InputError::new(InputErrorKind::VertexCountMismatch { expected: n, found: fr.len() })
                    .at_frame(f));
            }
        }
        Sequence::new(n, faces, frames.concat())
    }

    /// N, the number of vertices per frame.
    pub fn vertex_count(&self) -> usize {
        self.vertex_count
    }
    /// F, the number of frames.
    pub fn frame_count(&self) -> usize {
        self.positions.len() / self.vertex_count
    }
    /// The triangles (after validation's cleanup).
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }
    /// Positions of frame `f`. Panics if `f >= frame_count()`.
    pub fn frame(&self, f: usize) -> &Frame {
        &self.positions[f * self.vertex_count..(f + 1) * self.vertex_count]
    }
    /// All positions, frame-major.
    pub fn positions(&self) -> &[[f32; 3]] {
        &self.positions
    }
    /// What validation removed.
    pub fn cleanup(&self) -> Cleanup {
        self.cleanup
    }
    /// Same connectivity, new positions (frame-major, any frame count).
    ///
    /// # Errors
    /// As [`Sequence::new`].
    pub fn with_positions(&self, positions: Vec<[f32; 3]>) -> Result<Self, InputError> {
        Ok(Sequence { attributes: self.attributes.clone(), fps: self.fps, ..Sequence::new(self.vertex_count, self.faces.clone(), positions)? })
    }

    /// Length of the diagonal of the bounding box of all frames.
    pub fn bbox_diagonal(&self) -> f64 {
        let mut b = Bounds::default();
        b.add(&self.positions);
        b.diagonal()
    }
}

/// An axis-aligned bounding box grown by the positions added (so that a sequence read in
/// blocks of frames gets the same box as one in memory).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Bounds {
    lo: [f64; 3],
    hi: [f64; 3],
}

impl Default for Bounds {
    fn default() -> Self {
        Bounds { lo: [f64::INFINITY; 3], hi: [f64::NEG_INFINITY; 3] }
    }
}

impl Bounds {
    pub fn add(&mut self, positions: &[[f32; 3]]) {
        for p in positions {
            for ((lo, hi), &x) in self.lo.iter_mut().zip(&mut self.hi).zip(p) {
                *lo = lo.min(f64::from(x));
                *hi = hi.max(f64::from(x));
            }
        }
    }

    /// The lowest and highest corner (as f32: the positions' own values).
    #[cfg_attr(not(feature = "io"), allow(dead_code))]
    pub fn corners(&self) -> ([f32; 3], [f32; 3]) {
        (self.lo.map(|x| x as f32), self.hi.map(|x| x as f32))
    }

    pub fn diagonal(&self) -> f64 {
        (0..3).map(|a| (self.hi[a] - self.lo[a]).powi(2)).sum::<f64>().sqrt()
    }
}

/// The triangles kept, what was dropped, and the indices of those kept.
type Cleaned = (Vec<[u32; 3]>, Cleanup, Vec<usize>);

/// Checks indices, drops degenerate and duplicate triangles, keeps the original order
/// otherwise; also returns the indices of the triangles kept.
fn clean_faces(n: usize, faces: Vec<[u32; 3]>) -> Result<Cleaned, InputError> {
    let mut cleanup = Cleanup::default();
    for (i, f) in faces.iter().enumerate() {
        if let Some(&bad) = f.iter().find(|&&v| v as usize >= n) {
            return Err(InputErrorKind::FaceIndexOutOfRange { face: i, index: bad as i64, vertices: n }.into());
        }
    }
    let mut seen = std::collections::HashSet::with_capacity(faces.len());
    let mut out = Vec::with_capacity(faces.len());
    let mut kept = Vec::new();
    for (t, f) in faces.into_iter().enumerate() {
        if f[0] == f[1] || f[1] == f[2] || f[0] == f[2] {
            cleanup.degenerate_faces += 1;
            continue;
        }
        if !seen.insert(canonical(f)) {
            cleanup.duplicate_faces += 1;
            continue;
        }
        out.push(f);
        kept.push(t);
    }
    Ok((out, cleanup, kept))
}

/// The rotation of a triangle that starts at its smallest index (orientation kept).
pub(crate) fn canonical(f: [u32; 3]) -> [u32; 3] {
    let m = (0..3).min_by_key(|&k| f[k]).unwrap_or(0);
    [f[m], f[(m + 1) % 3], f[(m + 2) % 3]]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tri() -> Vec<[u32; 3]> {
        vec![[0, 1, 2]]
    }

    #[test]
    fn rejects_empty_and_mismatched() {
        assert!(matches!(Sequence::new(3, tri(), vec![]).unwrap_err().kind, InputErrorKind::NoFrames));
        assert!(matches!(Sequence::new(0, vec![], vec![]).unwrap_err().kind, InputErrorKind::NoVertices));
        let e = Sequence::from_frames(tri(), vec![vec![[0.0; 3]; 3], vec![[0.0; 3]; 4]]).unwrap_err();
        assert_eq!(e.location.frame, Some(1));
        assert!(matches!(e.kind, InputErrorKind::VertexCountMismatch { expected: 3, found: 4 }));
    }

    #[test]
    fn rejects_bad_index_and_nan() {
        let e = Sequence::new(3, vec![[0, 1, 3]], vec![[0.0; 3]; 3]).unwrap_err();
        assert!(matches!(e.kind, InputErrorKind::FaceIndexOutOfRange { face: 0, index: 3, vertices: 3 }));
        let mut p = vec![[0.0; 3]; 6];
        p[4][1] = f32::NAN;
        let e = Sequence::new(3, tri(), p).unwrap_err();
        assert_eq!(e.location.frame, Some(1));
        assert!(matches!(e.kind, InputErrorKind::NonFinite { vertex: 1 }));
    }

    #[test]
    fn drops_degenerate_and_duplicates_keeps_unreferenced() {
        let faces = vec![[0, 1, 2], [1, 2, 0], [2, 1, 0], [0, 0, 1]];
        let s = Sequence::new(5, faces, vec![[0.0; 3]; 5]).unwrap();
        assert_eq!(s.faces(), &[[0, 1, 2], [2, 1, 0]]);
        assert_eq!(s.cleanup(), Cleanup { degenerate_faces: 1, duplicate_faces: 1 });
        assert_eq!(s.vertex_count(), 5);
    }
}
