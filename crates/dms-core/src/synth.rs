//! Synthetic animated meshes for tests, docs, benches and the built-in demo: a cylinder that
//! twists and bends, a grid with travelling waves, and [`Wander`], a tube whose smooth motion
//! never repeats, generated frame by frame for sequences of any length. Deterministic,
//! closed-form, any size.

use crate::error::InputError;
use crate::sequence::Sequence;
use crate::source::{check_range, FrameSource};
use std::borrow::Cow;
use std::f64::consts::PI;
use std::ops::Range;

/// A closed-side cylinder (`rings` x `segments` vertices, height 2, radius 0.3) that twists about
/// its axis and bends sideways over `frames` frames. The motion has a sharp change of direction
/// at the middle frame, which the temporal clustering should find.
pub fn twisting_cylinder(rings: usize, segments: usize, frames: usize) -> Sequence {
    let rings = rings.max(2);
    let segments = segments.max(3);
    let faces = tube_faces(rings, segments);
    let mut pos = Vec::with_capacity(frames * rings * segments);
    for f in 0..frames {
        let t = if frames > 1 { f as f64 / (frames - 1) as f64 } else { 0.0 };
        // Twist grows then reverses; bend goes one way, then the other.
        let twist = 1.5 * (PI * t).sin();
        let bend = 0.8 * (2.0 * PI * t).sin();
        for r in 0..rings {
            let h = r as f64 / (rings - 1) as f64;
            let z = 2.0 * h - 1.0;
            for s in 0..segments {
                let ang = 2.0 * PI * s as f64 / segments as f64 + twist * h;
                let (x, y) = (0.3 * ang.cos(), 0.3 * ang.sin());
                // Bend: rotate the point about the y axis by an angle that grows along the height.
                let phi = bend * h;
                let (sp, cp) = phi.sin_cos();
                let bx = x * cp + (z + 1.0) * sp;
                let bz = -x * sp + (z + 1.0) * cp - 1.0;
                pos.push([bx as f32, y as f32, bz as f32 + 0.2 * t as f32]);
            }
        }
    }
    Sequence::new(rings * segments, faces, pos).unwrap_or_else(|e| unreachable!("synthetic cylinder: {e}"))
}

/// [`twisting_cylinder`] with attributes, for the paths that carry them: UVs per corner that
/// wrap around it (u = segment / segments, v = ring / (rings - 1)), so the faces that close the
/// tube give its first segment's vertices a second UV (u = 1: a seam); materials `skin` and
/// `cloth` on the middle and last thirds of the faces (the first third has none); one group
/// `body`; the material library `cylinder.mtl`.
///
/// ```
/// use dms_core::{attributes::TexCoords, synth};
/// let seq = synth::textured_cylinder(5, 8, 3);
/// let Some(TexCoords::PerCorner { values, .. }) = &seq.attributes().unwrap().uv else { panic!() };
/// assert_eq!(values.len(), 5 * 8 + 5); // one more UV per ring, at the seam
/// ```
pub fn textured_cylinder(rings: usize, segments: usize, frames: usize) -> Sequence {
    use crate::attributes::{Attributes, Labels, MaterialLibrary, TexCoords, NONE};
    let seq = twisting_cylinder(rings, segments, frames);
    let (rings, segments) = (rings.max(2), segments.max(3));
    let n = (rings * segments) as u32;
    let uv = |ring: usize, u: f32| [u, ring as f32 / (rings - 1) as f32];
    let mut values: Vec<[f32; 2]> = (0..rings * segments).map(|v| uv(v / segments, (v % segments) as f32 / segments as f32)).collect();
    values.extend((0..rings).map(|ring| uv(ring, 1.0)));
    let last = segments as u32 - 1;
    let corners = seq
        .faces()
        .iter()
        .map(|f| {
            let closes = f.iter().any(|&v| v % segments as u32 == last);
            f.map(|v| if closes && v % segments as u32 == 0 { n + v / segments as u32 } else { v })
        })
        .collect();
    let t = seq.faces().len();
    let materials = Labels { names: vec!["skin".into(), "cloth".into()], faces: (0..t).map(|k| [NONE, 0, 1][k * 3 / t]).collect() };
    seq.with_attributes(Attributes {
        uv: Some(TexCoords::PerCorner { values, corners }),
        materials: Some(materials),
        groups: Some(Labels { names: vec!["body".into()], faces: vec![0; t] }),
        material_libraries: vec![MaterialLibrary::named("cylinder.mtl")],
        ..Attributes::default()
    })
}

/// The triangles of an open tube of `rings` rings of `segments` vertices, ring-major.
fn tube_faces(rings: usize, segments: usize) -> Vec<[u32; 3]> {
    let mut faces = Vec::with_capacity(2 * (rings - 1) * segments);
    for r in 0..rings - 1 {
        for s in 0..segments {
            let a = (r * segments + s) as u32;
            let b = (r * segments + (s + 1) % segments) as u32;
            let c = a + segments as u32;
            let d = b + segments as u32;
            faces.push([a, b, d]);
            faces.push([a, d, c]);
        }
    }
    faces
}

/// A `w` x `h` grid on [-1,1]^2 with two travelling waves of different speed and direction.
pub fn waving_grid(w: usize, h: usize, frames: usize) -> Sequence {
    let w = w.max(2);
    let h = h.max(2);
    let mut faces = Vec::with_capacity(2 * (w - 1) * (h - 1));
    for j in 0..h - 1 {
        for i in 0..w - 1 {
            let a = (j * w + i) as u32;
            let b = a + 1;
            let c = a + w as u32;
            let d = c + 1;
            faces.push([a, b, d]);
            faces.push([a, d, c]);
        }
    }
    let mut pos = Vec::with_capacity(frames * w * h);
    for f in 0..frames {
        let t = f as f64 / 24.0;
        for j in 0..h {
            for i in 0..w {
                let x = 2.0 * i as f64 / (w - 1) as f64 - 1.0;
                let y = 2.0 * j as f64 / (h - 1) as f64 - 1.0;
                let z = 0.15 * (3.0 * x - 2.0 * t).sin() + 0.08 * (4.0 * (x + y) + 3.1 * t).cos();
                pos.push([x as f32, y as f32, z as f32]);
            }
        }
    }
    Sequence::new(w * h, faces, pos).unwrap_or_else(|e| unreachable!("synthetic grid: {e}"))
}

/// A tube (`rings` x `segments` vertices, length 2, radius 0.3) that bends in two directions,
/// twists, breathes and drifts, each driven by a sum of sinusoids of incommensurate frequencies
/// (0.05-0.6 cycles per second at 30 frames per second): smooth, articulated-looking motion
/// that never repeats, so a long sequence has no loop for the codec to exploit. Frames are
/// computed when read ([`FrameSource`]), so any N and F fit in memory.
///
/// ```
/// use dms_core::{synth::Wander, FrameSource};
/// let w = Wander::new(1000, 10_000, 1);
/// assert_eq!((w.vertex_count(), w.frame_count()), (992, 10_000)); // 31 segments x 32 rings
/// let f = w.read(9_998..10_000).unwrap();
/// assert_eq!(f.len(), 2 * 992);
/// ```
#[derive(Debug, Clone)]
pub struct Wander {
    rings: usize,
    segments: usize,
    frames: usize,
    faces: Vec<[u32; 3]>,
    /// Phases of the drivers, from the seed.
    phase: [f64; 8],
}

impl Wander {
    /// About `vertices` vertices (`segments = round(sqrt(vertices))`, at least 3, and as many
    /// rings as fit, at least 2) and `frames` frames; `seed` sets the phases of the motion.
    pub fn new(vertices: usize, frames: usize, seed: u64) -> Wander {
        let segments = ((vertices as f64).sqrt().round() as usize).max(3);
        let rings = (vertices / segments).max(2);
        let faces = tube_faces(rings, segments);
        // A small LCG: the phases only need to differ between seeds.
        let mut x = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let phase = std::array::from_fn(|_| {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 * PI
        });
        Wander { rings, segments, frames: frames.max(1), faces, phase }
    }

    /// The whole sequence in memory.
    pub fn sequence(&self) -> Sequence {
        let positions = self.positions(0..self.frames);
        Sequence::new(self.vertex_count(), self.faces.clone(), positions).unwrap_or_else(|e| unreachable!("synthetic tube: {e}"))
    }

    fn positions(&self, frames: Range<usize>) -> Vec<[f32; 3]> {
        let p = &self.phase;
        // Frequencies in cycles per second, pairwise incommensurate (ratios of irrationals).
        let drive = |s: f64, f: [f64; 2], a: [f64; 2], i: usize| {
            a[0] * (2.0 * PI * f[0] * s + p[i]).sin() + a[1] * (2.0 * PI * f[1] * s + p[i + 1]).sin()
        };
        let mut out = Vec::with_capacity(frames.len() * self.rings * self.segments);
        for t in frames {
            let s = t as f64 / 30.0;
            let bend_y = drive(s, [0.13, 0.41 * std::f64::consts::SQRT_2], [0.7, 0.25], 0);
            let bend_x = drive(s, [0.071 * PI, 0.29 * std::f64::consts::E], [0.5, 0.2], 2);
            let twist = drive(s, [0.05 * std::f64::consts::SQRT_2, 0.37], [1.2, 0.3], 4);
            let breathe = drive(s, [0.23 * PI, 0.11 * std::f64::consts::E], [0.12, 0.06], 6);
            // A slow drift that never returns (the centroid path keeps turning).
            let drift = [0.3 * (0.021 * s).sin() + 0.01 * s, 0.2 * (0.017 * PI * s).cos(), 0.0];
            for r in 0..self.rings {
                let h = r as f64 / (self.rings - 1) as f64;
                let z = 2.0 * h;
                let radius = 0.3 * (1.0 + breathe * (6.0 * h - 1.3 * s).sin());
                let (sy, cy) = (bend_y * h).sin_cos();
                let (sx, cx) = (bend_x * h).sin_cos();
                for k in 0..self.segments {
                    let ang = 2.0 * PI * k as f64 / self.segments as f64 + twist * h;
                    let (x, y) = (radius * ang.cos(), radius * ang.sin());
                    // Bend about y, then about x, both growing along the tube.
                    let (x1, z1) = (x * cy + z * sy, -x * sy + z * cy);
                    let (y2, z2) = (y * cx - z1 * sx, y * sx + z1 * cx);
                    out.push([(x1 + drift[0]) as f32, (y2 + drift[1]) as f32, (z2 - 1.0 + drift[2]) as f32]);
                }
            }
        }
        out
    }
}

impl FrameSource for Wander {
    fn vertex_count(&self) -> usize {
        self.rings * self.segments
    }
    fn frame_count(&self) -> usize {
        self.frames
    }
    fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }
    fn read(&self, frames: Range<usize>) -> Result<Cow<'_, [[f32; 3]]>, InputError> {
        check_range(&frames, self.frames)?;
        Ok(Cow::Owned(self.positions(frames)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes() {
        let c = twisting_cylinder(10, 12, 20);
        assert_eq!((c.vertex_count(), c.frame_count(), c.faces().len()), (120, 20, 2 * 9 * 12));
        let g = waving_grid(8, 6, 5);
        assert_eq!((g.vertex_count(), g.frame_count(), g.faces().len()), (48, 5, 2 * 7 * 5));
        assert_eq!(c.cleanup(), Default::default());
    }

    #[test]
    fn wander_reads_any_window_alike_and_never_repeats() {
        let w = Wander::new(300, 2000, 3);
        let seq = w.sequence();
        assert_eq!(seq.cleanup(), Default::default());
        let n = w.vertex_count();
        assert_eq!(&w.read(1500..1510).unwrap()[..], &seq.positions()[1500 * n..1510 * n]);
        assert!(w.read(1990..2001).is_err());
        // No frame comes back to frame 100's shape within 1900 frames.
        let d = |a: usize, b: usize| seq.frame(a).iter().zip(seq.frame(b)).map(|(p, q)| (0..3).map(|i| (p[i] - q[i]).powi(2)).sum::<f32>()).sum::<f32>();
        let near = d(100, 101);
        assert!((110..2000).all(|b| d(100, b) > 4.0 * near), "a frame repeats");
        assert_ne!(Wander::new(300, 10, 4).sequence(), Wander::new(300, 10, 3).sequence());
    }
}
