//! Where the encoder's frames come from: [`FrameSource`], a sequence read on demand.
//!
//! The encoder never needs all F frames at once: it scans them once (centroids, bounding box,
//! the KG denominator), then reads one temporal cluster at a time. A source that reads frames
//! lazily (a PC2 cache by seek, one OBJ file per frame) keeps the encoder's memory bounded by
//! the longest cluster, not by F. An in-memory [`Sequence`] is a source that lends its frames
//! without copying them.

use crate::attributes::Attributes;
use crate::error::{InputError, InputErrorKind};
use crate::sequence::{Cleanup, Sequence};
use std::borrow::Cow;
use std::ops::Range;

/// A mesh sequence whose frames are read on demand: one connectivity, F frames of N positions.
///
/// Implementations validate what they read: every coordinate finite, every frame N positions;
/// errors name the file and frame. The connectivity is validated once, when the source is made
/// (face indices below N, degenerate and duplicate triangles removed, as [`Sequence::new`]).
///
/// ```
/// use dms_core::{synth, FrameSource};
/// let seq = synth::twisting_cylinder(8, 6, 10);
/// let src: &dyn FrameSource = &seq;
/// let frames = src.read(2..4).unwrap();
/// assert_eq!(frames.len(), 2 * src.vertex_count());
/// assert_eq!(&frames[..], &seq.positions()[2 * 48..4 * 48]);
/// ```
pub trait FrameSource: Sync {
    /// N, the number of vertices per frame.
    fn vertex_count(&self) -> usize;
    /// F, the number of frames.
    fn frame_count(&self) -> usize;
    /// The triangles (validated).
    fn faces(&self) -> &[[u32; 3]];
    /// Frames `frames` (frame-major, `frames.len() * N` positions), borrowed where the source
    /// holds them.
    ///
    /// # Errors
    /// [`InputError`] naming the file and frame that could not be read or is invalid; also for
    /// a range past the last frame.
    fn read(&self, frames: Range<usize>) -> Result<Cow<'_, [[f32; 3]]>, InputError>;
    /// What validating the connectivity removed.
    fn cleanup(&self) -> Cleanup {
        Cleanup::default()
    }
    /// Frames per second, where the input says (a PC2 sample rate, MDD frame times, glTF
    /// keyframe times); `None` where it does not.
    fn frame_rate(&self) -> Option<f64> {
        None
    }
    /// UVs, face labels and material libraries, aligned with [`FrameSource::faces`]; `None`
    /// where the input has none (the encoder stores them in the file's ATTR section).
    fn attributes(&self) -> Option<&Attributes> {
        None
    }
}

impl FrameSource for Sequence {
    fn vertex_count(&self) -> usize {
        Sequence::vertex_count(self)
    }
    fn frame_count(&self) -> usize {
        Sequence::frame_count(self)
    }
    fn faces(&self) -> &[[u32; 3]] {
        Sequence::faces(self)
    }
    fn read(&self, frames: Range<usize>) -> Result<Cow<'_, [[f32; 3]]>, InputError> {
        let n = Sequence::vertex_count(self);
        check_range(&frames, Sequence::frame_count(self))?;
        Ok(Cow::Borrowed(&self.positions()[frames.start * n..frames.end * n]))
    }
    fn cleanup(&self) -> Cleanup {
        Sequence::cleanup(self)
    }
    fn attributes(&self) -> Option<&Attributes> {
        Sequence::attributes(self)
    }
    fn frame_rate(&self) -> Option<f64> {
        Sequence::frame_rate(self)
    }
}

/// A source with its frame rate or attributes replaced (where set; the source's own where
/// `None`): `dms encode --fps` for OBJ folders and built-in sequences, whose files carry no
/// rate, and the texture paths of material files rebased for the file written
/// ([`crate::io::mtl`]).
///
/// ```
/// use dms_core::{source::Overridden, synth, FrameSource};
/// let seq = synth::twisting_cylinder(8, 6, 10);
/// let src = Overridden { frame_rate: Some(25.0), ..Overridden::of(&seq) };
/// assert_eq!((src.frame_rate(), src.frame_count()), (Some(25.0), 10));
/// ```
pub struct Overridden<'a> {
    /// The source that gives everything else.
    pub source: &'a dyn FrameSource,
    /// Frames per second to report instead of the source's; `None` keeps the source's.
    pub frame_rate: Option<f64>,
    /// Attributes to report instead of the source's; `None` keeps the source's.
    pub attributes: Option<Attributes>,
}

impl<'a> Overridden<'a> {
    /// `source` as it is.
    pub fn of(source: &'a dyn FrameSource) -> Overridden<'a> {
        Overridden { source, frame_rate: None, attributes: None }
    }
}

impl FrameSource for Overridden<'_> {
    fn vertex_count(&self) -> usize {
        self.source.vertex_count()
    }
    fn frame_count(&self) -> usize {
        self.source.frame_count()
    }
    fn faces(&self) -> &[[u32; 3]] {
        self.source.faces()
    }
    fn read(&self, frames: Range<usize>) -> Result<Cow<'_, [[f32; 3]]>, InputError> {
        self.source.read(frames)
    }
    fn cleanup(&self) -> Cleanup {
        self.source.cleanup()
    }
    fn frame_rate(&self) -> Option<f64> {
        self.frame_rate.or_else(|| self.source.frame_rate())
    }
    fn attributes(&self) -> Option<&Attributes> {
        self.attributes.as_ref().or_else(|| self.source.attributes())
    }
}

/// An error unless `frames` lies within `0..count` (and is not reversed).
pub(crate) fn check_range(frames: &Range<usize>, count: usize) -> Result<(), InputError> {
    if frames.start > frames.end || frames.end > count {
        return Err(InputError::new(InputErrorKind::Parse(format!(
            "frames {}..{} requested from a sequence of {count} frames",
            frames.start, frames.end
        ))));
    }
    Ok(())
}

/// Reads a whole source into memory (for small inputs, tests and tools that need every frame).
///
/// # Errors
/// The source's read errors; [`InputError`] from [`Sequence::new`].
///
/// ```
/// use dms_core::{source, synth};
/// let seq = synth::twisting_cylinder(8, 6, 10);
/// assert_eq!(source::to_sequence(&seq).unwrap(), seq);
/// ```
pub fn to_sequence(src: &dyn FrameSource) -> Result<Sequence, InputError> {
    let positions = src.read(0..src.frame_count())?.into_owned();
    let seq = Sequence::new(src.vertex_count(), src.faces().to_vec(), positions)?;
    // The faces are validated already, so the cleanup kept them all, in order.
    let seq = seq.with_frame_rate(src.frame_rate());
    Ok(match src.attributes() {
        Some(a) => seq.with_attributes(a.clone()),
        None => seq,
    })
}

/// The frames of a source seen in blocks of at most `block` frames, in order (`visit` gets each
/// block's first frame and positions). One block is in memory at a time.
///
/// # Errors
/// The first read error, or the first error `visit` returns.
pub(crate) fn for_each_block<E: From<InputError>>(
    src: &dyn FrameSource,
    block: usize,
    mut visit: impl FnMut(usize, &[[f32; 3]]) -> Result<(), E>,
) -> Result<(), E> {
    let f = src.frame_count();
    let mut start = 0;
    while start < f {
        let end = (start + block.max(1)).min(f);
        let frames = src.read(start..end)?;
        visit(start, &frames)?;
        start = end;
    }
    Ok(())
}
