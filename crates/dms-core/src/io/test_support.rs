//! Helpers for the io tests: a sequence that catches reordering and rounding (vertex 0
//! unreferenced, faces out of first-use order, awkward floats), and test files written in a
//! folder. Temporary folders are the workspace's ([`dms_e2e::TempDir`]).

pub use dms_e2e::TempDir;
use std::path::{Path, PathBuf};

use crate::sequence::Sequence;

/// 6 vertices, `frames` frames. Vertex 0 is in no face and faces use vertices in the order
/// 4, 2, 5, 1, 3, so a reader that renumbers by first use or drops unused vertices fails.
/// Frame 0 holds edge-case values; later frames hold pseudo-random finite bit patterns.
pub fn sample_sequence(frames: usize) -> Sequence {
    let faces = vec![[4, 2, 5], [1, 5, 2], [3, 1, 2]];
    let special = [
        [0.1, -0.0, 1.0 / 3.0],
        [f32::MAX, f32::MIN, f32::MIN_POSITIVE],
        [1e-45, -1e-40, 16_777_217.0],
        [123_456.79, -2.5e-20, 7.0e30],
        [0.0, 1.0, -1.0],
        [std::f32::consts::PI, -std::f32::consts::E, 1e-7],
    ];
    let mut positions = special.to_vec();
    let mut rng = dms_e2e::Rng(0x9e37_79b9_7f4a_7c15);
    while positions.len() < 6 * frames {
        let mut p = [0.0f32; 3];
        for c in &mut p {
            loop {
                let v = f32::from_bits((rng.next_u64() >> 32) as u32);
                if v.is_finite() {
                    *c = v;
                    break;
                }
            }
        }
        positions.push(p);
    }
    positions.truncate(6 * frames);
    Sequence::new(6, faces, positions).expect("valid sample")
}

/// Writes `text` to `dir/name` and returns the path.
pub fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write test file");
    p
}
