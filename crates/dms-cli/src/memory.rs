//! The encoder's memory policy on glibc (the allocator of the Linux builds): blocks of 4 MiB
//! or more get their own mapping, and the memory freed by a cluster goes back to the system
//! before the next cluster's frames are read. Elsewhere both are no-ops.
//!
//! Why: the encoder frees cluster-sized matrices (3030 vertices x 250 frames: 18 MB of
//! trajectories, about 24 MB of eigensolver workspace per worker) after each cluster, while
//! the compressed chunks it keeps are allocated among them. glibc's mmap threshold grows to
//! 32 MiB after the first large free, so those matrices came from its arenas, and the kept
//! chunks pinned the freed space: peak RSS grew with the frame count although the live heap
//! did not (`docs/experiments.md`, 2026-12-19 and 2026-12-22).

use dms_core::source::FrameSource;
use dms_core::{Cleanup, InputError};
use std::borrow::Cow;
use std::ops::Range;

/// Sets the mmap threshold: called first thing in `main`. The default encode of
/// `builtin:wander:3030x4000` peaked at 176 MB against 85 MB at 400 frames; with this, 108
/// against 73 MB, for 13 % more wall time (fresh pages are zeroed; a 1 MiB threshold cost
/// 30 %).
pub fn return_large_blocks() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets a malloc parameter; called first thing in main, before any
    // other thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 4 << 20);
    }
}

/// A frame source that returns freed memory to the system (`malloc_trim`) before each read:
/// the encoder reads a cluster's frames when it starts the cluster. With it, the default
/// encode of `builtin:wander:3030x10000` peaked at 89 MB against 74 MB at 400 frames (122 -
/// 127 MB without, at the same wall time; `scripts/scale.sh`, 2026-12-22).
pub struct Trimmed<'a> {
    pub src: &'a dyn FrameSource,
    /// Frames read so far (the encode's progress: it reads every frame once to scan the
    /// sequence and once more to build its cluster, more under a budget's search).
    pub frames_read: std::sync::atomic::AtomicU64,
}

impl<'a> Trimmed<'a> {
    pub fn new(src: &'a dyn FrameSource) -> Self {
        Trimmed { src, frames_read: Default::default() }
    }
}

impl FrameSource for Trimmed<'_> {
    fn vertex_count(&self) -> usize {
        self.src.vertex_count()
    }
    fn frame_count(&self) -> usize {
        self.src.frame_count()
    }
    fn faces(&self) -> &[[u32; 3]] {
        self.src.faces()
    }
    fn read(&self, frames: Range<usize>) -> Result<Cow<'_, [[f32; 3]]>, InputError> {
        #[cfg(all(target_os = "linux", target_env = "gnu"))]
        // SAFETY: malloc_trim only releases free memory, under the allocator's own locks.
        unsafe {
            libc::malloc_trim(0);
        }
        self.frames_read.fetch_add(frames.len() as u64, std::sync::atomic::Ordering::Relaxed);
        self.src.read(frames)
    }
    fn cleanup(&self) -> Cleanup {
        self.src.cleanup()
    }
    fn frame_rate(&self) -> Option<f64> {
        self.src.frame_rate()
    }
    fn attributes(&self) -> Option<&dms_core::attributes::Attributes> {
        self.src.attributes()
    }
}
