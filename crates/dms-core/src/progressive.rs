//! A sans-I/O progressive decoder (the `png` crate's `StreamingDecoder` pattern): the caller
//! feeds byte ranges of a `.dms` file in any order, as they arrive; the decoder says which
//! ranges it wants next and yields the current reconstruction at any time.
//!
//! States: the 32-byte preamble, then the base layer, then chunks. A bad preamble or base
//! layer is fatal: the decoder stays failed and every later call says so. A chunk whose bytes
//! fail their checksum is dropped and reported ([`Event::ChunkRejected`]); it can be fed again.
//! A verified chunk whose predecessors (earlier levels of its cluster and band group) are not
//! in yet is held until they are.

#![deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use crate::attributes::Attributes;
use crate::config::{Coder, Limits, Transform};
use crate::container::{self, BaseLayer, ChunkRecord, Preamble, PREAMBLE_LEN};
use crate::model::{ChunkProblem, Job, Model, Refresh};
use crate::error::{Error, FormatError, FormatErrorKind};
use crate::sequence::Sequence;
use crate::sparse::SparseBytes;
use std::ops::Range;

/// A chunk, by its position in the index and what it holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChunkId {
    /// Its position in the index ([`FileInfo::chunks`]), from 0.
    pub index: usize,
    /// The cluster it belongs to, from 0.
    pub cluster: u16,
    /// Its band group within the cluster, from 0 (`docs/format.md`, 2.3).
    pub group: u8,
    /// Its first bit-plane level (0 = the most significant of the stream).
    pub level: u8,
}

/// What the base layer says about the stream.
///
/// ```
/// use dms_core::{encode, synth, Coder, EncoderConfig, Limits, ProgressiveDecoder, Transform};
/// let cfg = EncoderConfig::default().with_coder(Coder::Speck).with_transform(Transform::None);
/// let file = encode(&synth::twisting_cylinder(8, 10, 20), &cfg).unwrap();
/// let d = ProgressiveDecoder::of_file(&file, &Limits::default()).unwrap();
/// let info = d.info().unwrap();
/// assert_eq!((info.coder, info.transform), (Coder::Speck, Transform::None));
/// assert_eq!(format!("{} / {}", info.coder, info.transform), "speck / none");
/// ```
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct FileInfo {
    /// N, the vertices of every frame.
    pub vertices: usize,
    /// F, the number of frames.
    pub frames: usize,
    /// T, the number of triangles.
    pub triangles: usize,
    /// K, the number of temporal clusters.
    pub clusters: usize,
    /// The frames of every cluster, in order (they cover `0..frames`).
    pub cluster_frames: Vec<Range<usize>>,
    /// Q, the bit-plane levels of the whole stream.
    pub levels: u8,
    /// Size of the preamble and base layer in bytes: the offset of the first chunk.
    pub base_len: u64,
    /// Size of the whole file in bytes.
    pub file_len: u64,
    /// The chunk index, in file order.
    pub chunks: Vec<ChunkRecord>,
    /// The encoder's coefficient coder.
    pub coder: Coder,
    /// The spatial transform and its settings, as stored.
    pub transform: Transform,
    /// Frames per second, where the file records it (format 2.3); `None` otherwise.
    pub fps: Option<f64>,
    /// Per cluster, the key cluster it is predicted from (format 2.4), if any.
    pub keys: Vec<Option<u16>>,
    /// Per cluster, its CSPECK streams per band group (format 2.6; 1 before): a chunk's `group`
    /// is its stream, and [`FileInfo::band_group`] its band group.
    pub split: Vec<u8>,
}

impl FileInfo {
    /// Whether cluster `cluster` holds any of frames `frames` (its chunks are what a decoder
    /// needs for them, with the base layer).
    ///
    /// ```
    /// use dms_core::{encode, synth, EncoderConfig, Limits, ProgressiveDecoder};
    /// let seq = synth::Wander::new(50, 300, 1).sequence();
    /// let file = encode(&seq, &EncoderConfig::default().with_max_cluster_len(100)).unwrap();
    /// let mut d = ProgressiveDecoder::new(Limits::default());
    /// d.feed(0, &file).unwrap();
    /// let info = d.info().unwrap();
    /// assert!(info.holds(0, &(99..101)) && info.holds(1, &(99..101)) && !info.holds(2, &(99..101)));
    /// ```
    pub fn holds(&self, cluster: u16, frames: &Range<usize>) -> bool {
        self.cluster_frames.get(cluster as usize).is_some_and(|c| c.start < frames.end && frames.start < c.end)
    }

    /// Whether a decoder needs cluster `cluster`'s chunks for frames `frames`: it holds some of
    /// them, or is the key of a cluster that does (format 2.4).
    ///
    /// ```
    /// use dms_core::{encode, synth, EncoderConfig, Limits, ProgressiveDecoder};
    /// let seq = synth::Wander::new(300, 400, 1).sequence();
    /// let file = encode(&seq, &EncoderConfig::default().with_max_cluster_len(100).with_prediction(true)).unwrap();
    /// let mut d = ProgressiveDecoder::new(Limits::default());
    /// d.feed(0, &file).unwrap();
    /// let info = d.info().unwrap();
    /// // Cluster 3 (frames 300..400) is predicted from an earlier key cluster.
    /// let key = info.keys[3].unwrap();
    /// assert!(!info.holds(key, &(350..360)) && info.needs(key, &(350..360)));
    /// ```
    pub fn needs(&self, cluster: u16, frames: &Range<usize>) -> bool {
        self.holds(cluster, frames)
            || self.keys.iter().enumerate().any(|(c, &key)| key == Some(cluster) && self.holds(c as u16, frames))
    }

    /// The band group of chunk `c`: its stream (`c.group`) divided by its cluster's streams
    /// per band group (format 2.6).
    ///
    /// ```
    /// use dms_core::{encode, synth, EncoderConfig, Limits, ProgressiveDecoder};
    /// let file = encode(&synth::twisting_cylinder(8, 10, 20), &EncoderConfig::default().with_band_chunks(true)).unwrap();
    /// let info = ProgressiveDecoder::of_file(&file, &Limits::default()).unwrap().info().unwrap().clone();
    /// // One stream per band (no split): the band group is the stream.
    /// assert!(info.chunks.iter().all(|c| info.band_group(c) == c.group));
    /// ```
    pub fn band_group(&self, c: &ChunkRecord) -> u8 {
        c.group / self.split.get(c.cluster as usize).copied().unwrap_or(1).max(1)
    }
}

/// What a call to [`ProgressiveDecoder::feed`] achieved.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// The preamble and base layer have arrived and passed their checks: from now on
    /// [`ProgressiveDecoder::info`] and the reconstruction (every cluster's mean trajectory)
    /// are available.
    BaseLayerReady,
    /// A chunk passed its checksum and was applied to the reconstruction.
    ChunkApplied(ChunkId),
    /// A chunk was dropped. After a checksum mismatch it can be fed again; a chunk that failed
    /// to apply is not taken again.
    ChunkRejected {
        /// The chunk.
        id: ChunkId,
        /// Why it was dropped.
        reason: ChunkProblem,
    },
}

/// Which chunks a caller wants (see [`ProgressiveDecoder::wanted`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Want {
    /// Everything.
    All,
    /// The file-order prefix that fits in this many bytes (whole file, base layer included).
    Bytes(u64),
    /// The file-order prefix whose recorded KG error (percent) reaches this target.
    Kg(f64),
    /// The first `n` bit-plane levels of every cluster.
    Levels(u8),
    /// Every chunk of the clusters that hold frames `start..end` and of their keys (seeking:
    /// with the base layer, everything [`ProgressiveDecoder::window`] needs for those frames).
    Frames {
        /// The first frame, from 0.
        start: usize,
        /// One past the last frame.
        end: usize,
    },
}

#[derive(Debug, Clone, PartialEq)]
enum Slot {
    Missing,
    Held(Vec<u8>),
    Applied,
    /// Applied from a truncated prefix of its bytes (after [`ProgressiveDecoder::apply_partial`]).
    Partial,
    Bad,
}

struct Ready {
    info: FileInfo,
    model: Model,
    slots: Vec<Slot>,
    /// Every frame's reconstruction, allocated by the first [`ProgressiveDecoder::frames`].
    positions: Vec<[f32; 3]>,
}

enum State {
    Preamble,
    Base(Preamble),
    Ready(Box<Ready>),
    Failed(Error),
}

/// The progressive decoder. See the module docs.
pub struct ProgressiveDecoder {
    limits: Limits,
    state: State,
    bytes: SparseBytes,
}

impl ProgressiveDecoder {
    /// A decoder that has received nothing yet and holds streams to `limits`.
    ///
    /// ```
    /// use dms_core::{Limits, ProgressiveDecoder};
    /// let d = ProgressiveDecoder::new(Limits::default());
    /// assert_eq!(d.next_wanted(), Some(0..32));
    /// ```
    pub fn new(limits: Limits) -> Self {
        ProgressiveDecoder { limits, state: State::Preamble, bytes: SparseBytes::default() }
    }

    /// Accepts `bytes` found at file offset `offset`.
    ///
    /// # Errors
    /// A fatal problem with the preamble or base layer (the decoder stays failed and returns it
    /// again on every call), or `LimitsExceeded` when more bytes are fed than the limits allow.
    pub fn feed(&mut self, offset: u64, bytes: &[u8]) -> Result<Vec<Event>, Error> {
        if let State::Failed(e) = &self.state {
            return Err(clone_error(e));
        }
        let cap = match &self.state {
            State::Base(p) => p.file_len,
            State::Ready(r) => r.info.file_len,
            _ => self.limits.max_bytes,
        };
        // Bytes past the end of the file are ignored (a server may pad or a client over-read).
        let end = offset.saturating_add(bytes.len() as u64).min(cap);
        if offset < end {
            let len = usize::try_from(end - offset).unwrap_or(0);
            self.bytes.insert(offset, bytes.get(..len).unwrap_or_default());
        }
        if self.bytes.len() > self.limits.max_bytes {
            let e = Error::LimitsExceeded { what: "buffered bytes", value: self.bytes.len(), limit: self.limits.max_bytes };
            self.state = State::Failed(clone_error(&e));
            return Err(e);
        }
        match self.advance() {
            Ok(ev) => Ok(ev),
            Err(e) => {
                self.state = State::Failed(clone_error(&e));
                Err(e)
            }
        }
    }

    fn advance(&mut self) -> Result<Vec<Event>, Error> {
        let mut events = Vec::new();
        if let State::Preamble = self.state {
            let Some(b) = self.bytes.get(0..PREAMBLE_LEN as u64) else { return Ok(events) };
            let pre = container::parse_preamble(b, &self.limits)?;
            self.state = State::Base(pre);
        }
        if let State::Base(pre) = self.state {
            let Some(b) = self.bytes.get(PREAMBLE_LEN as u64..pre.base_len) else { return Ok(events) };
            let base = container::parse_base(&pre, b, &self.limits)?;
            let model = Model::new(&base, &self.limits)?;
            self.bytes.remove(0..pre.base_len);
            let info = file_info(&pre, &base);
            let slots = vec![Slot::Missing; info.chunks.len()];
            let mut ready = Ready { info, model, slots, positions: Vec::new() };
            for cl in &mut ready.model.clusters {
                cl.dirty = true;
            }
            self.state = State::Ready(Box::new(ready));
            events.push(Event::BaseLayerReady);
        }
        if let State::Ready(r) = &mut self.state {
            collect_chunks(r, &mut self.bytes, &mut events);
            apply_held(r, &mut events);
        }
        Ok(events)
    }

    /// Applies the received prefix of every chunk that is next in its stream but incomplete,
    /// without a checksum (none covers a prefix): CSPECK decodes any prefix. Opt-in, for a file
    /// cut at an arbitrary byte (`dms decode --bytes`). Those streams end there.
    pub fn apply_partial(&mut self) -> Vec<Event> {
        let mut events = Vec::new();
        let State::Ready(r) = &mut self.state else { return events };
        if !r.info.coder.is_embedded() {
            return events;
        }
        for i in 0..r.slots.len() {
            let Some(rec) = r.info.chunks.get(i).copied() else { continue };
            if r.slots.get(i) != Some(&Slot::Missing) || !r.model.is_next(&rec) {
                continue;
            }
            let range = rec.offset..rec.offset + rec.len as u64;
            let data = self.bytes.prefix(range.clone()).to_vec();
            if data.is_empty() {
                continue;
            }
            if r.model.apply(&rec, &data).is_ok() {
                if let Some(s) = r.slots.get_mut(i) {
                    *s = Slot::Partial;
                }
                self.bytes.remove(range);
                events.push(Event::ChunkApplied(chunk_id(i, &rec)));
            }
        }
        apply_held(r, &mut events);
        events
    }

    /// The next missing byte range in file order, if any: the preamble, the base layer, then
    /// chunks. A client that only follows this reads the file front to back.
    pub fn next_wanted(&self) -> Option<Range<u64>> {
        self.wanted(Want::All).into_iter().next()
    }

    /// Missing byte ranges for a goal, neighbouring chunks coalesced, in file order. Before the
    /// base layer is known this is the preamble or the base layer.
    #[allow(clippy::single_range_in_vec_init)] // one range, not the list of its integers
    pub fn wanted(&self, want: Want) -> Vec<Range<u64>> {
        let r = match &self.state {
            State::Preamble => return vec![0..PREAMBLE_LEN as u64],
            State::Base(p) => return vec![PREAMBLE_LEN as u64..p.base_len],
            State::Failed(_) => return vec![],
            State::Ready(r) => r,
        };
        let mut out: Vec<Range<u64>> = Vec::new();
        let mut reached = false;
        for (i, rec) in r.info.chunks.iter().enumerate() {
            let end = rec.offset + rec.len as u64;
            let take = match want {
                Want::All => true,
                Want::Bytes(b) => end <= b,
                Want::Levels(l) => rec.level < l,
                Want::Frames { start, end } => r.info.needs(rec.cluster, &(start..end)),
                Want::Kg(t) => {
                    let t_ok = !reached;
                    reached |= (rec.kg_after as f64) <= t;
                    t_ok
                }
            };
            if !take {
                continue;
            }
            if matches!(r.slots.get(i), Some(Slot::Missing)) && rec.len > 0 {
                match out.last_mut() {
                    Some(last) if last.end == rec.offset => last.end = end,
                    _ => out.push(rec.offset..end),
                }
            }
        }
        out
    }

    /// What the base layer says, once it has arrived.
    pub fn info(&self) -> Option<&FileInfo> {
        match &self.state {
            State::Ready(r) => Some(&r.info),
            _ => None,
        }
    }

    /// Whether every chunk of the index has been applied.
    pub fn is_complete(&self) -> bool {
        match &self.state {
            State::Ready(r) => r.slots.iter().all(|s| *s == Slot::Applied),
            _ => false,
        }
    }

    /// Number of chunks applied so far, and their bytes.
    pub fn applied(&self) -> (usize, u64) {
        let State::Ready(r) = &self.state else { return (0, 0) };
        let mut n = 0;
        let mut bytes = 0;
        for (s, c) in r.slots.iter().zip(&r.info.chunks) {
            if matches!(s, Slot::Applied | Slot::Partial) {
                n += 1;
                bytes += c.len as u64;
            }
        }
        (n, bytes)
    }

    /// The current reconstruction (frame-major, N * F positions), once the base layer is in.
    /// Clusters without coefficients yet show their mean trajectory.
    pub fn frames(&mut self) -> Option<&[[f32; 3]]> {
        let State::Ready(r) = &mut self.state else { return None };
        let n = r.info.vertices;
        if r.positions.is_empty() {
            r.positions = vec![[0.0; 3]; n * r.info.frames];
            for cl in &mut r.model.clusters {
                cl.dirty = true;
            }
        }
        for k in 0..r.model.clusters.len() {
            let Some(cl) = r.model.clusters.get(k) else { continue };
            if !cl.dirty {
                continue;
            }
            let (s, m) = (cl.rec.start as usize * n, cl.rec.len as usize * n);
            if let Some(out) = r.positions.get_mut(s..s + m) {
                r.model.reconstruct_cluster(k, out);
            }
            if let Some(cl) = r.model.clusters.get_mut(k) {
                cl.dirty = false;
            }
        }
        Some(&r.positions)
    }

    /// The current reconstruction of frames `frames` only (frame-major, `frames.len() * N`
    /// positions), bit for bit those frames of [`ProgressiveDecoder::frames`]: only those frames
    /// are synthesized, so seeking in a long file costs the window, not the file. The synthesis
    /// inputs of the window's clusters are kept for the next call and those of every other
    /// cluster dropped, so reading a long file window by window holds one or two clusters'.
    /// Clusters without coefficients yet show their mean trajectory.
    ///
    /// # Errors
    /// `None` before the base layer; [`Error::Format`] for frames outside the sequence.
    ///
    /// ```
    /// use dms_core::{encode, synth, EncoderConfig, Limits, ProgressiveDecoder, Want};
    /// let seq = synth::Wander::new(100, 300, 1).sequence();
    /// let file = encode(&seq, &EncoderConfig::default().with_max_cluster_len(100)).unwrap();
    /// let mut d = ProgressiveDecoder::new(Limits::default());
    /// d.feed(0, &file[..32]).unwrap();
    /// let base = d.next_wanted().unwrap();
    /// d.feed(base.start, &file[base.start as usize..base.end as usize]).unwrap();
    /// for r in d.wanted(Want::Frames { start: 150, end: 160 }) {
    ///     d.feed(r.start, &file[r.start as usize..r.end as usize]).unwrap();
    /// }
    /// let window = d.window(150..160).unwrap().unwrap();
    /// assert_eq!(window.len(), 10 * seq.vertex_count());
    /// ```
    pub fn window(&mut self, frames: Range<usize>) -> Option<Result<Vec<[f32; 3]>, Error>> {
        let State::Ready(r) = &mut self.state else { return None };
        let n = r.info.vertices;
        if frames.start > frames.end || frames.end > r.info.frames {
            let msg = format!("frames {}..{} of a {}-frame sequence", frames.start, frames.end, r.info.frames);
            return Some(Err(FormatError::invalid(0, msg).into()));
        }
        let mut out = vec![[0.0f32; 3]; frames.len() * n];
        // Clusters are in frame order and cover the sequence (checked when the base is read).
        let first = r.info.cluster_frames.partition_point(|c| c.end <= frames.start);
        let mut last = first;
        for (k, c) in r.info.cluster_frames.iter().enumerate().skip(first) {
            let (lo, hi) = (c.start.max(frames.start), c.end.min(frames.end));
            if lo >= hi {
                break;
            }
            last = k + 1;
            if let Some(to) = out.get_mut((lo - frames.start) * n..(hi - frames.start) * n) {
                r.model.reconstruct_frames(k, lo - c.start..hi - c.start, true, to);
            }
        }
        r.model.release_synthesis(first..last);
        Some(Ok(out))
    }

    /// The current reconstruction of one frame `t` into `out` (N positions): only that frame
    /// is synthesized (N x p products), bit for bit the frame [`ProgressiveDecoder::frames`]
    /// gives. A player draws with this: applying a chunk then costs nothing until a frame of
    /// its cluster is drawn, and a long file needs no F x N buffer.
    ///
    /// # Errors
    /// `None` before the base layer; [`Error::Format`] for a frame outside the sequence or an
    /// `out` that is not N positions long.
    ///
    /// ```
    /// use dms_core::{encode, synth, EncoderConfig, Limits, ProgressiveDecoder};
    /// let seq = synth::twisting_cylinder(10, 8, 24);
    /// let file = encode(&seq, &EncoderConfig::default()).unwrap();
    /// let mut d = ProgressiveDecoder::new(Limits::default());
    /// d.feed(0, &file).unwrap();
    /// let mut frame = vec![[0.0f32; 3]; seq.vertex_count()];
    /// d.frame(5, &mut frame).unwrap().unwrap();
    /// assert_eq!(frame[..], d.frames().unwrap()[5 * 80..6 * 80]);
    /// ```
    pub fn frame(&mut self, t: usize, out: &mut [[f32; 3]]) -> Option<Result<(), Error>> {
        let State::Ready(r) = &mut self.state else { return None };
        Some(frame_of(r, t, Some(out.len())).map(|(k, i)| r.model.reconstruct_frames(k, i..i + 1, true, out)))
    }

    /// Frame `t` into `out` (N positions) as of the last complete synthesis of its cluster: a
    /// player draws this while [`ProgressiveDecoder::refresh`] makes the next one a step at a
    /// time, so that a chunk arriving never stalls playback for a whole inverse transform (on
    /// jump in wasm, 130-240 ms against 9 ms a frame). The first time (or after
    /// [`ProgressiveDecoder::window`] let it go) the cluster is synthesized as
    /// [`ProgressiveDecoder::frame`] does. Once `refresh` says the cluster is current, the
    /// frames are bit for bit those of [`ProgressiveDecoder::frames`].
    ///
    /// # Errors
    /// As [`ProgressiveDecoder::frame`].
    ///
    /// ```
    /// use dms_core::{encode, synth, EncoderConfig, Limits, ProgressiveDecoder};
    /// let seq = synth::twisting_cylinder(10, 8, 24);
    /// let file = encode(&seq, &EncoderConfig::default()).unwrap();
    /// let half = file.len() / 2;
    /// let mut d = ProgressiveDecoder::new(Limits::default());
    /// d.feed(0, &file[..half]).unwrap();
    /// let mut frame = vec![[0.0f32; 3]; seq.vertex_count()];
    /// d.frame_shown(5, &mut frame).unwrap().unwrap(); // synthesized now: the first half's
    /// let first_half = frame.clone();
    /// d.feed(half as u64, &file[half..]).unwrap();
    /// d.frame_shown(5, &mut frame).unwrap().unwrap();
    /// assert_eq!(frame, first_half); // still the synthesis of the first half
    /// while d.refresh(5).unwrap().unwrap() != dms_core::Refresh::Current {} // a block at a time
    /// d.frame_shown(5, &mut frame).unwrap().unwrap();
    /// assert_eq!(frame[..], d.frames().unwrap()[5 * 80..6 * 80]);
    /// ```
    pub fn frame_shown(&mut self, t: usize, out: &mut [[f32; 3]]) -> Option<Result<(), Error>> {
        let State::Ready(r) = &mut self.state else { return None };
        Some(frame_of(r, t, Some(out.len())).map(|(k, i)| r.model.reconstruct_frames_shown(k, i..i + 1, out)))
    }

    /// One step (the signals of a block of 32 channels, on this thread) of making the next
    /// synthesis of the cluster holding frame `t`, for [`ProgressiveDecoder::frame_shown`]:
    /// [`Refresh::Current`] when what it shows is the current state (nothing done),
    /// [`Refresh::Made`] when this step completed a synthesis (what it shows changed),
    /// [`Refresh::Working`] otherwise. A chunk arriving meanwhile does not restart the synthesis
    /// being made; its blocks made after the chunk use it, and the next synthesis begins once
    /// this one is complete.
    ///
    /// # Errors
    /// `None` before the base layer; [`Error::Format`] for a frame outside the sequence.
    ///
    /// ```
    /// use dms_core::{encode, synth, EncoderConfig, Limits, ProgressiveDecoder, Refresh};
    /// let seq = synth::twisting_cylinder(10, 8, 24);
    /// let file = encode(&seq, &EncoderConfig::default()).unwrap();
    /// let mut d = ProgressiveDecoder::new(Limits::default());
    /// d.feed(0, &file).unwrap();
    /// // One block here (the cylinder has few signals), which completes the synthesis.
    /// assert_eq!(d.refresh(0).unwrap().unwrap(), Refresh::Made);
    /// assert_eq!(d.refresh(0).unwrap().unwrap(), Refresh::Current); // nothing to do
    /// let mut frame = vec![[0.0f32; 3]; seq.vertex_count()];
    /// d.frame_shown(0, &mut frame).unwrap().unwrap();
    /// assert_eq!(frame[..], d.frames().unwrap()[..80]);
    /// assert!(d.refresh(24).unwrap().is_err()); // frames 0..24
    /// ```
    pub fn refresh(&mut self, t: usize) -> Option<Result<Refresh, Error>> {
        let State::Ready(r) = &mut self.state else { return None };
        Some(frame_of(r, t, None).map(|(k, _)| r.model.refresh(k)))
    }

    /// The decoded connectivity (T triangles), once the base layer is in.
    pub fn faces(&self) -> Option<&[[u32; 3]]> {
        match &self.state {
            State::Ready(r) => Some(&r.model.faces),
            _ => None,
        }
    }

    /// The file's UVs, face labels and material libraries, aligned with
    /// [`ProgressiveDecoder::faces`]; `None` before the base layer is in or in a file without
    /// them.
    ///
    /// ```
    /// use dms_core::{attributes::{Attributes, TexCoords}, synth, EncoderConfig, ProgressiveDecoder, Limits};
    /// let seq = synth::twisting_cylinder(8, 6, 4);
    /// let uv = (0..seq.vertex_count()).map(|i| [i as f32 / 48.0, 0.5]).collect();
    /// let seq = seq.with_attributes(Attributes { uv: Some(TexCoords::PerVertex(uv)), ..Attributes::default() });
    /// let file = dms_core::encode(&seq, &EncoderConfig::default()).unwrap();
    /// let mut d = ProgressiveDecoder::new(Limits::default());
    /// d.feed(0, &file).unwrap();
    /// assert_eq!(d.attributes(), seq.attributes());
    /// ```
    pub fn attributes(&self) -> Option<&Attributes> {
        match &self.state {
            State::Ready(r) => r.model.attributes.as_ref(),
            _ => None,
        }
    }

    /// The current reconstruction as a [`Sequence`] (with the decoded connectivity,
    /// attributes and frame rate).
    pub fn sequence(&mut self) -> Option<Result<Sequence, Error>> {
        let (n, fps) = self.info().map(|i| (i.vertices, i.fps))?;
        let (faces, attributes) = match &self.state {
            State::Ready(r) => (r.model.faces.clone(), r.model.attributes.clone()),
            _ => return None,
        };
        let pos = self.frames()?.to_vec();
        Some(Sequence::new(n, faces, pos).map(|s| s.with_attributes(attributes.unwrap_or_default()).with_frame_rate(fps)).map_err(Error::from))
    }

    /// [`ProgressiveDecoder::sequence`] of a decoder that is done: the positions are moved out,
    /// not copied (F x N x 12 bytes, and as many fresh pages to fault in).
    fn into_sequence(mut self) -> Result<Sequence, Error> {
        self.frames(); // fills the positions of a decoder that is ready, and only of one
        let State::Ready(r) = self.state else { return Err(FormatError::invalid(0, "no base layer").into()) };
        let Ready { info, model, positions, .. } = *r;
        let attributes = model.attributes.unwrap_or_default();
        Ok(Sequence::new(info.vertices, model.faces, positions)?.with_attributes(attributes).with_frame_rate(info.fps))
    }
}

/// Probes of the decoder's stages for `examples/decode_stages.rs` (the `bench` feature only).
#[cfg(feature = "bench")]
impl ProgressiveDecoder {
    /// Every CSPECK stream of the file: its channel lengths and its decoder.
    pub fn speck_streams(&self) -> Vec<(Vec<usize>, crate::speck::Decoder)> {
        match &self.state {
            State::Ready(r) => r.model.speck_streams(),
            _ => Vec::new(),
        }
    }

    /// The inverse spatial transform of every cluster (the first half of [`ProgressiveDecoder::frames`]),
    /// its output's length summed.
    pub fn inverse_transform_all(&self) -> usize {
        match &self.state {
            State::Ready(r) => (0..r.model.clusters.len()).map(|k| r.model.signals(k).len()).sum(),
            _ => 0,
        }
    }
}

/// The cluster holding frame `t` and the frame's index in it, if `t` is a frame and `len` (the
/// length of the caller's buffer, if any) the vertex count.
fn frame_of(r: &Ready, t: usize, len: Option<usize>) -> Result<(usize, usize), Error> {
    let n = r.info.vertices;
    if t >= r.info.frames || len.is_some_and(|len| len != n) {
        let into = len.map(|len| format!(" into {len} positions")).unwrap_or_default();
        let msg = format!("frame {t}{into}: the sequence has {} frames of {n} vertices", r.info.frames);
        return Err(FormatError::invalid(0, msg).into());
    }
    // Clusters are in frame order and cover the sequence (checked when the base is read).
    let k = r.info.cluster_frames.partition_point(|c| c.end <= t);
    match r.info.cluster_frames.get(k).filter(|c| c.contains(&t)) {
        Some(c) => Ok((k, t - c.start)),
        None => Err(FormatError::invalid(0, format!("no cluster holds frame {t}")).into()),
    }
}

fn chunk_id(index: usize, rec: &ChunkRecord) -> ChunkId {
    ChunkId { index, cluster: rec.cluster, group: rec.group, level: rec.level }
}

fn collect_chunks(r: &mut Ready, bytes: &mut SparseBytes, events: &mut Vec<Event>) {
    for (i, rec) in r.info.chunks.iter().enumerate() {
        let Some(slot) = r.slots.get_mut(i) else { continue };
        if *slot != Slot::Missing {
            continue;
        }
        let range = rec.offset..rec.offset + rec.len as u64;
        let Some(data) = bytes.get(range.clone()) else { continue };
        if container::crc32(data) == rec.crc {
            *slot = Slot::Held(data.to_vec());
        } else {
            events.push(Event::ChunkRejected { id: chunk_id(i, rec), reason: ChunkProblem::Checksum });
        }
        bytes.remove(range);
    }
}

/// Applies every held chunk that is next in its stream, and those that then follow, streams in
/// parallel ([`Model::apply_all`]); events in file order.
fn apply_held(r: &mut Ready, events: &mut Vec<Event>) {
    let jobs: Vec<Job<'_>> = r
        .slots
        .iter()
        .zip(&r.info.chunks)
        .enumerate()
        .filter_map(|(i, (slot, rec))| match slot {
            Slot::Held(data) => Some((i, rec, data.as_slice())),
            _ => None,
        })
        .collect();
    if jobs.is_empty() {
        return;
    }
    let outcomes = r.model.apply_all(&jobs);
    for (i, outcome) in outcomes {
        let (Some(slot), Some(rec)) = (r.slots.get_mut(i), r.info.chunks.get(i)) else { continue };
        match outcome {
            Ok(()) => {
                *slot = Slot::Applied;
                events.push(Event::ChunkApplied(chunk_id(i, rec)));
            }
            Err(reason) => {
                *slot = Slot::Bad;
                events.push(Event::ChunkRejected { id: chunk_id(i, rec), reason });
            }
        }
    }
}

fn file_info(pre: &Preamble, base: &BaseLayer) -> FileInfo {
    let h = &base.header;
    FileInfo {
        vertices: h.vertices as usize,
        frames: h.frames as usize,
        triangles: h.triangles as usize,
        clusters: base.clusters.len(),
        cluster_frames: base.clusters.iter().map(|c| c.start as usize..(c.start as usize + c.len as usize)).collect(),
        levels: h.levels,
        base_len: pre.base_len,
        file_len: pre.file_len,
        chunks: base.chunks.clone(),
        coder: h.coder,
        transform: h.transform.into(),
        fps: h.fps,
        keys: (0..base.clusters.len()).map(|k| base.keys.get(k).copied().flatten()).collect(),
        split: base.clusters.iter().map(|c| c.split).collect(),
    }
}

/// Errors are not `Clone` (they may hold `io::Error`); a failed decoder repeats a description.
fn clone_error(e: &Error) -> Error {
    match e {
        Error::Format(f) => Error::Format(f.clone()),
        Error::UnsupportedVersion { found, max } => Error::UnsupportedVersion { found: *found, max: *max },
        Error::LimitsExceeded { what, value, limit } => Error::LimitsExceeded { what, value: *value, limit: *limit },
        other => Error::Format(FormatError::new(0, FormatErrorKind::Invalid(other.to_string()))),
    }
}

/// Decodes a whole `.dms` file.
///
/// # Errors
/// Any format error, a chunk failing its checksum, or a file with chunks missing.
pub fn decode(bytes: &[u8], limits: &Limits) -> Result<Sequence, Error> {
    ProgressiveDecoder::of_file(bytes, limits)?.into_sequence()
}

/// Decodes whatever a prefix of a file holds (at least the base layer), the last chunk cut
/// anywhere: the coarser reconstruction an interrupted download gives.
///
/// # Errors
/// As [`decode`], except that missing chunks are not an error.
pub fn decode_prefix(bytes: &[u8], limits: &Limits) -> Result<Sequence, Error> {
    ProgressiveDecoder::of_prefix(bytes, limits)?.into_sequence()
}

impl ProgressiveDecoder {
    /// A decoder fed a whole `.dms` file, every chunk applied: [`decode`] without its F x N
    /// output, for reading frames a window at a time ([`crate::Reconstruction`]).
    ///
    /// # Errors
    /// As [`decode`].
    ///
    /// ```
    /// use dms_core::{encode, synth, EncoderConfig, Limits, ProgressiveDecoder};
    /// let seq = synth::twisting_cylinder(10, 8, 24);
    /// let file = encode(&seq, &EncoderConfig::default()).unwrap();
    /// let mut d = ProgressiveDecoder::of_file(&file, &Limits::default()).unwrap();
    /// assert!(d.is_complete());
    /// assert!(ProgressiveDecoder::of_file(&file[..file.len() - 1], &Limits::default()).is_err());
    /// ```
    pub fn of_file(bytes: &[u8], limits: &Limits) -> Result<ProgressiveDecoder, Error> {
        let mut d = ProgressiveDecoder::new(*limits);
        let events = d.feed(0, bytes)?;
        if let Some(Event::ChunkRejected { id, reason }) = events.iter().find(|e| matches!(e, Event::ChunkRejected { .. })) {
            return Err(FormatError::new(
                d.info().and_then(|i| i.chunks.get(id.index)).map_or(0, |c| c.offset),
                FormatErrorKind::Checksum { what: format!("chunk {} ({reason:?})", id.index) },
            )
            .into());
        }
        if d.info().is_none() {
            let need = container::parse_preamble(bytes, limits).map_or(PREAMBLE_LEN as u64, |p| p.base_len);
            return Err(FormatError::new(bytes.len() as u64, FormatErrorKind::Truncated { needed: need.saturating_sub(bytes.len() as u64) }).into());
        }
        let extra = d.info().map_or(0, |i| (bytes.len() as u64).saturating_sub(i.file_len));
        if extra > 0 {
            return Err(FormatError::new(bytes.len() as u64 - extra, FormatErrorKind::TrailingBytes(extra)).into());
        }
        if !d.is_complete() {
            let file_len = d.info().map_or(0, |i| i.file_len);
            return Err(FormatError::new(
                bytes.len() as u64,
                FormatErrorKind::Truncated { needed: file_len.saturating_sub(bytes.len() as u64) },
            )
            .into());
        }
        Ok(d)
    }

    /// A decoder fed a prefix of a file (at least the base layer), its last chunk applied as
    /// far as it goes: [`decode_prefix`] without its F x N output.
    ///
    /// # Errors
    /// As [`decode_prefix`].
    ///
    /// ```
    /// use dms_core::{encode, synth, EncoderConfig, Limits, ProgressiveDecoder};
    /// let seq = synth::twisting_cylinder(10, 8, 24);
    /// let file = encode(&seq, &EncoderConfig::default()).unwrap();
    /// let d = ProgressiveDecoder::of_prefix(&file[..file.len() / 2], &Limits::default()).unwrap();
    /// assert!(!d.is_complete());
    /// ```
    pub fn of_prefix(bytes: &[u8], limits: &Limits) -> Result<ProgressiveDecoder, Error> {
        let mut d = ProgressiveDecoder::new(*limits);
        d.feed(0, bytes)?;
        if d.info().is_none() {
            return Err(FormatError::new(bytes.len() as u64, FormatErrorKind::Truncated { needed: 1 }).into());
        }
        d.apply_partial();
        Ok(d)
    }
}
