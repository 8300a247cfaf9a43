//! A decoder's current reconstruction read as a [`FrameSource`]: frames synthesized when they
//! are read, so that a writer streams a long file's frames (PC2, MDD, OBJ) without its F x N
//! positions in memory.

use crate::attributes::Attributes;
use crate::error::{InputError, InputErrorKind};
use crate::progressive::ProgressiveDecoder;
use crate::source::FrameSource;
use std::borrow::Cow;
use std::ops::Range;
use std::sync::Mutex;

/// The frames of a [`ProgressiveDecoder`] (whatever it has applied), read a window at a time
/// with [`ProgressiveDecoder::window`]: reading in frame order holds the synthesis inputs of
/// one or two clusters, not the file's positions.
///
/// ```
/// use dms_core::{encode, synth, EncoderConfig, FrameSource, Limits, ProgressiveDecoder, Reconstruction};
/// let seq = synth::twisting_cylinder(10, 8, 24);
/// let file = encode(&seq, &EncoderConfig::default()).unwrap();
/// let mut d = ProgressiveDecoder::of_file(&file, &Limits::default()).unwrap();
/// let whole = d.frames().unwrap().to_vec();
/// let src = Reconstruction::new(&mut d).unwrap();
/// assert_eq!((src.vertex_count(), src.frame_count()), (80, 24));
/// assert_eq!(&src.read(5..9).unwrap()[..], &whole[5 * 80..9 * 80]);
/// ```
pub struct Reconstruction<'d> {
    decoder: Mutex<&'d mut ProgressiveDecoder>,
    vertices: usize,
    frames: usize,
    faces: Vec<[u32; 3]>,
    fps: Option<f64>,
    attributes: Option<Attributes>,
}

impl<'d> Reconstruction<'d> {
    /// The reconstruction of `decoder`; `None` before its base layer is in.
    pub fn new(decoder: &'d mut ProgressiveDecoder) -> Option<Reconstruction<'d>> {
        let info = decoder.info()?;
        let (vertices, frames, fps) = (info.vertices, info.frames, info.fps);
        let faces = decoder.faces()?.to_vec();
        let attributes = decoder.attributes().cloned();
        Some(Reconstruction { decoder: Mutex::new(decoder), vertices, frames, faces, fps, attributes })
    }
}

impl FrameSource for Reconstruction<'_> {
    fn vertex_count(&self) -> usize {
        self.vertices
    }
    fn frame_count(&self) -> usize {
        self.frames
    }
    fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }
    fn read(&self, frames: Range<usize>) -> Result<Cow<'_, [[f32; 3]]>, InputError> {
        crate::source::check_range(&frames, self.frames)?;
        let mut d = self.decoder.lock().unwrap_or_else(|e| e.into_inner());
        match d.window(frames) {
            Some(Ok(w)) => Ok(Cow::Owned(w)),
            Some(Err(e)) => Err(InputError::new(InputErrorKind::Parse(e.to_string()))),
            None => Err(InputError::new(InputErrorKind::Parse("no base layer".into()))),
        }
    }
    fn frame_rate(&self) -> Option<f64> {
        self.fps
    }
    fn attributes(&self) -> Option<&Attributes> {
        self.attributes.as_ref()
    }
}
