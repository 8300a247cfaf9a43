//! dms-wasm: `dms_core::ProgressiveDecoder` behind raw `extern "C"` exports, for a browser
//! (wasm32-unknown-unknown, no wasm-bindgen). `web/viewer/dms.js` is the JavaScript side.
//!
//! Conventions: a decoder is an opaque pointer from [`dms_new`]; file offsets and lengths cross
//! as `f64` (exact below 2^53; JavaScript numbers, no BigInt); byte buffers are allocated in
//! the module's memory with [`dms_alloc`] and released with [`dms_free`]. Pointers returned into
//! decoder state ([`dms_frames`], [`dms_faces`], [`dms_wanted_ptr`], ...) stay valid until the
//! next call on that decoder; JavaScript must re-create its typed-array views after any call,
//! since memory may grow. Errors: calls return -1 (or 0 / NaN) and [`dms_error_ptr`] /
//! [`dms_error_len`] give the message as UTF-8.
//!
//! The decoder is safe for untrusted input (dms-core checks every count and checksum); the
//! unsafe code here is only the pointer handling at the JavaScript boundary.

use dms_core::{Event, Limits, ProgressiveDecoder, Refresh, Want};
use std::ops::Range;

/// One decoder and the buffers it hands out.
pub struct Decoder {
    dec: ProgressiveDecoder,
    wanted: Vec<f64>,
    events: Vec<i32>,
    error: String,
    faces: Vec<u32>,
    /// The mesh with one UV per vertex (`Attributes::uv_vertices`), for files with UVs.
    uv: Option<dms_core::attributes::UvVertices>,
    /// One frame's positions, for [`dms_frame`].
    frame: Vec<[f32; 3]>,
}

/// Limits for a browser tab: up to 2^25 decoded positions (400 MB of f32) and 1 GiB of file.
fn limits() -> Limits {
    Limits::default().with_max_positions(1 << 25).with_max_bytes(1 << 30)
}

/// Allocates `len` bytes in the module's memory (for [`dms_feed`] input).
#[no_mangle]
pub extern "C" fn dms_alloc(len: usize) -> *mut u8 {
    let mut v = Vec::<u8>::with_capacity(len.max(1));
    let p = v.as_mut_ptr();
    std::mem::forget(v);
    p
}

/// Frees a buffer from [`dms_alloc`] (same `len`).
///
/// # Safety
/// `ptr` and `len` must come from one `dms_alloc` call, freed once.
#[no_mangle]
pub unsafe extern "C" fn dms_free(ptr: *mut u8, len: usize) {
    if !ptr.is_null() {
        drop(Vec::from_raw_parts(ptr, 0, len.max(1)));
    }
}

/// A new decoder (free it with [`dms_drop`]).
#[no_mangle]
pub extern "C" fn dms_new() -> *mut Decoder {
    Box::into_raw(Box::new(Decoder {
        dec: ProgressiveDecoder::new(limits()),
        wanted: Vec::new(),
        events: Vec::new(),
        error: String::new(),
        faces: Vec::new(),
        uv: None,
        frame: Vec::new(),
    }))
}

/// # Safety
/// `d` from [`dms_new`], dropped once.
#[no_mangle]
pub unsafe extern "C" fn dms_drop(d: *mut Decoder) {
    if !d.is_null() {
        drop(Box::from_raw(d));
    }
}

impl Decoder {
    /// Keeps `ranges` for [`dms_wanted_ptr`] as (start, end) f64 pairs; returns their count.
    fn set_wanted(&mut self, ranges: Vec<Range<u64>>) -> u32 {
        self.wanted = ranges.into_iter().flat_map(|r| [r.start as f64, r.end as f64]).collect();
        (self.wanted.len() / 2) as u32
    }
}

unsafe fn dec<'a>(d: *mut Decoder) -> Option<&'a mut Decoder> {
    d.as_mut()
}

/// Feeds `len` bytes at `ptr`, found at file offset `offset`. Returns the number of events
/// (see [`dms_events_ptr`]) or -1 on a fatal error (the decoder stays failed).
///
/// # Safety
/// `d` from [`dms_new`]; `ptr..ptr+len` readable (from [`dms_alloc`]).
#[no_mangle]
pub unsafe extern "C" fn dms_feed(d: *mut Decoder, offset: f64, ptr: *const u8, len: usize) -> i32 {
    let Some(d) = dec(d) else { return -1 };
    let bytes = if len == 0 || ptr.is_null() { &[][..] } else { std::slice::from_raw_parts(ptr, len) };
    if !(0.0..=9.0e15).contains(&offset) {
        d.error = format!("offset {offset} out of range");
        return -1;
    }
    d.events.clear();
    match d.dec.feed(offset as u64, bytes) {
        Ok(events) => {
            for e in events {
                d.events.push(match e {
                    Event::BaseLayerReady => i32::MIN,
                    Event::ChunkApplied(id) => id.index as i32,
                    Event::ChunkRejected { id, .. } => -(id.index as i32) - 1,
                });
            }
            if d.dec.info().is_some() && d.faces.is_empty() {
                let faces = d.dec.faces().unwrap_or_default();
                d.faces = faces.iter().flatten().copied().collect();
                let n = d.dec.info().map_or(0, |i| i.vertices);
                // One convention for JavaScript: the origin at the image's bottom-left (OBJ's,
                // and three.js's with its default flipY); glTF's UVs are turned over.
                d.uv = d.dec.attributes().and_then(|a| {
                    let mut u = a.uv_vertices(n, faces)?;
                    u.uv.iter_mut().for_each(|uv| *uv = a.uv_origin.convert(*uv, dms_core::attributes::UvOrigin::BottomLeft));
                    Some(u)
                });
            }
            d.events.len() as i32
        }
        Err(e) => {
            d.error = e.to_string();
            -1
        }
    }
}

/// The events of the last [`dms_feed`]: `i32::MIN` = base layer ready, `i >= 0` = chunk `i`
/// applied, `-(i + 1)` = chunk `i` rejected (checksum or data: fetch it again).
///
/// # Safety
/// `d` from [`dms_new`].
#[no_mangle]
pub unsafe extern "C" fn dms_events_ptr(d: *mut Decoder) -> *const i32 {
    dec(d).map_or(std::ptr::null(), |d| d.events.as_ptr())
}

/// Missing byte ranges for a goal: `mode` 0 = all, 1 = bytes (`arg` = budget), 2 = KG error
/// target (`arg` percent), 3 = levels (`arg`). Returns the count; [`dms_wanted_ptr`] gives
/// `2 * count` f64 values (start, end) pairs.
///
/// # Safety
/// `d` from [`dms_new`].
#[no_mangle]
pub unsafe extern "C" fn dms_wanted(d: *mut Decoder, mode: u32, arg: f64) -> u32 {
    let Some(d) = dec(d) else { return 0 };
    let want = match mode {
        1 => Want::Bytes(arg.max(0.0) as u64),
        2 => Want::Kg(arg),
        3 => Want::Levels(arg.clamp(0.0, 255.0) as u8),
        _ => Want::All,
    };
    let ranges = d.dec.wanted(want);
    d.set_wanted(ranges)
}

/// Missing byte ranges of the chunks of the clusters that hold frames `start..end`, their first
/// `levels` bit-plane levels only: what a viewer seeking to those frames fetches, a level at a
/// time, so the frames sharpen while they play. The library's [`Want::Frames`] (which clusters)
/// and [`Want::Levels`] (how deep) intersected, so the layout is not re-derived here. Returns
/// the count, read like [`dms_wanted`]'s through [`dms_wanted_ptr`].
///
/// # Safety
/// `d` from [`dms_new`].
#[no_mangle]
pub unsafe extern "C" fn dms_wanted_frames(d: *mut Decoder, start: f64, end: f64, levels: f64) -> u32 {
    let Some(d) = dec(d) else { return 0 };
    // `as` saturates: a negative or NaN frame is 0, a huge one past the end (nothing held).
    let frames = d.dec.wanted(Want::Frames { start: start as usize, end: end as usize });
    let deep = d.dec.wanted(Want::Levels(levels.clamp(0.0, 255.0) as u8));
    d.set_wanted(intersect(&frames, &deep))
}

/// The byte ranges in both `a` and `b` (each sorted and disjoint, as `wanted` returns them).
/// Both are unions of whole chunks, so the result is the chunks in both.
fn intersect(a: &[Range<u64>], b: &[Range<u64>]) -> Vec<Range<u64>> {
    let (mut i, mut j, mut out) = (0, 0, Vec::new());
    while let (Some(x), Some(y)) = (a.get(i), b.get(j)) {
        let (lo, hi) = (x.start.max(y.start), x.end.min(y.end));
        if lo < hi {
            out.push(lo..hi);
        }
        // Drop whichever ends first: it cannot meet anything further on.
        if x.end <= y.end {
            i += 1;
        } else {
            j += 1;
        }
    }
    out
}

/// # Safety
/// `d` from [`dms_new`].
#[no_mangle]
pub unsafe extern "C" fn dms_wanted_ptr(d: *mut Decoder) -> *const f64 {
    dec(d).map_or(std::ptr::null(), |d| d.wanted.as_ptr())
}

/// A field of the base layer, NaN before it has arrived: 0 vertices, 1 frames, 2 triangles,
/// 3 clusters, 4 levels, 5 base_len, 6 file_len, 7 chunk count, 8 chunks applied, 9 bytes of
/// chunks applied, 10 complete (0/1), 11 frames per second (NaN where the file records none).
///
/// # Safety
/// `d` from [`dms_new`].
#[no_mangle]
pub unsafe extern "C" fn dms_info(d: *mut Decoder, field: u32) -> f64 {
    let Some(d) = dec(d) else { return f64::NAN };
    let Some(i) = d.dec.info() else { return f64::NAN };
    match field {
        0 => i.vertices as f64,
        1 => i.frames as f64,
        2 => i.triangles as f64,
        3 => i.clusters as f64,
        4 => f64::from(i.levels),
        5 => i.base_len as f64,
        6 => i.file_len as f64,
        7 => i.chunks.len() as f64,
        8 => d.dec.applied().0 as f64,
        9 => d.dec.applied().1 as f64,
        10 => f64::from(u8::from(d.dec.is_complete())),
        11 => i.fps.unwrap_or(f64::NAN),
        _ => f64::NAN,
    }
}

/// A field of chunk `index`: 0 offset, 1 length, 2 crc32, 3 cluster, 4 group, 5 level,
/// 6 kg_after (NaN if unknown or no such chunk).
///
/// # Safety
/// `d` from [`dms_new`].
#[no_mangle]
pub unsafe extern "C" fn dms_chunk(d: *mut Decoder, index: u32, field: u32) -> f64 {
    let Some(c) = dec(d).and_then(|d| d.dec.info()).and_then(|i| i.chunks.get(index as usize)) else { return f64::NAN };
    match field {
        0 => c.offset as f64,
        1 => f64::from(c.len),
        2 => f64::from(c.crc),
        3 => f64::from(c.cluster),
        4 => f64::from(c.group),
        5 => f64::from(c.level),
        6 => f64::from(c.kg_after),
        _ => f64::NAN,
    }
}

/// Frame `field` (0 first, 1 one past the last) of temporal cluster `index`, from the base
/// layer's [`dms_core::FileInfo::cluster_frames`]; NaN before the base layer or for no such
/// cluster. The count is [`dms_info`] field 3.
///
/// # Safety
/// `d` from [`dms_new`].
#[no_mangle]
pub unsafe extern "C" fn dms_cluster(d: *mut Decoder, index: u32, field: u32) -> f64 {
    let Some(c) = dec(d).and_then(|d| d.dec.info()).and_then(|i| i.cluster_frames.get(index as usize)) else { return f64::NAN };
    match field {
        0 => c.start as f64,
        1 => c.end as f64,
        _ => f64::NAN,
    }
}

/// The current reconstruction: `vertices * frames * 3` f32 (frame-major, x y z), recomputed
/// for clusters that changed. Null before the base layer.
///
/// # Safety
/// `d` from [`dms_new`].
#[no_mangle]
pub unsafe extern "C" fn dms_frames(d: *mut Decoder) -> *const f32 {
    dec(d).and_then(|d| d.dec.frames()).map_or(std::ptr::null(), |f| f.as_ptr().cast())
}

/// Frame `t` of the current reconstruction: `vertices * 3` f32 (x y z), synthesized alone
/// (what a player draws; bit for bit that frame of [`dms_frames`], without an F x N buffer).
/// Null before the base layer or for a frame outside the sequence (the error says which).
///
/// # Safety
/// `d` from [`dms_new`].
#[no_mangle]
pub unsafe extern "C" fn dms_frame(d: *mut Decoder, t: f64) -> *const f32 {
    one_frame(d, t, ProgressiveDecoder::frame)
}

/// Frame `t` as of the last complete synthesis of its cluster (`ProgressiveDecoder::frame_shown`:
/// what a player draws while [`dms_refresh`] makes the next one), like [`dms_frame`] otherwise.
///
/// # Safety
/// `d` from [`dms_new`].
#[no_mangle]
pub unsafe extern "C" fn dms_frame_shown(d: *mut Decoder, t: f64) -> *const f32 {
    one_frame(d, t, ProgressiveDecoder::frame_shown)
}

type FrameFn = fn(&mut ProgressiveDecoder, usize, &mut [[f32; 3]]) -> Option<Result<(), dms_core::Error>>;

/// Frame `t` by `f` into the decoder's frame buffer.
unsafe fn one_frame(d: *mut Decoder, t: f64, f: FrameFn) -> *const f32 {
    let Some(d) = dec(d) else { return std::ptr::null() };
    let Some(n) = d.dec.info().map(|i| i.vertices) else { return std::ptr::null() };
    d.frame.resize(n, [0.0; 3]);
    match f(&mut d.dec, frame_index(t), &mut d.frame) {
        Some(Ok(())) => d.frame.as_ptr().cast(),
        Some(Err(e)) => {
            d.error = e.to_string();
            std::ptr::null()
        }
        None => std::ptr::null(),
    }
}

/// A frame number as JavaScript gives it (a whole number, else none: `usize::MAX`).
fn frame_index(t: f64) -> usize {
    if t >= 0.0 && t.fract() == 0.0 {
        t as usize
    } else {
        usize::MAX
    }
}

/// One step of making the next synthesis of the cluster holding frame `t`
/// (`ProgressiveDecoder::refresh`): 2 when [`dms_frame_shown`] shows the current state (nothing
/// done), 1 when this step completed a synthesis (what it shows changed), 0 when it made one
/// block and more are to come, -1 before the base layer or for a frame outside the sequence
/// (the error says which).
///
/// # Safety
/// `d` from [`dms_new`].
#[no_mangle]
pub unsafe extern "C" fn dms_refresh(d: *mut Decoder, t: f64) -> i32 {
    let Some(d) = dec(d) else { return -1 };
    match d.dec.refresh(frame_index(t)) {
        Some(Ok(Refresh::Current)) => 2,
        Some(Ok(Refresh::Made)) => 1,
        Some(Ok(Refresh::Working)) => 0,
        Some(Err(e)) => {
            d.error = e.to_string();
            -1
        }
        None => {
            d.error = "no frame to refresh: the base layer is not in yet".into();
            -1
        }
    }
}

/// The triangles: `triangles * 3` u32 vertex indices. Null before the base layer.
///
/// # Safety
/// `d` from [`dms_new`].
#[no_mangle]
pub unsafe extern "C" fn dms_faces(d: *mut Decoder) -> *const u32 {
    match dec(d) {
        Some(d) if !d.faces.is_empty() => d.faces.as_ptr(),
        _ => std::ptr::null(),
    }
}

/// The vertices of the textured mesh (the decoded vertices, then copies where a vertex has
/// several UVs): 0 for a file without UVs, NaN before the base layer. [`dms_uv_source`],
/// [`dms_uvs`] and [`dms_uv_faces`] describe it.
///
/// # Safety
/// `d` from [`dms_new`].
#[no_mangle]
pub unsafe extern "C" fn dms_uv_count(d: *mut Decoder) -> f64 {
    match dec(d) {
        Some(d) if d.dec.info().is_some() => d.uv.as_ref().map_or(0.0, |u| u.source.len() as f64),
        _ => f64::NAN,
    }
}

/// The decoded vertex of each textured vertex: [`dms_uv_count`] u32 (the first N are 0..N).
///
/// # Safety
/// `d` from [`dms_new`].
#[no_mangle]
pub unsafe extern "C" fn dms_uv_source(d: *mut Decoder) -> *const u32 {
    dec(d).and_then(|d| d.uv.as_ref()).map_or(std::ptr::null(), |u| u.source.as_ptr())
}

/// Each textured vertex's UV: [`dms_uv_count`] * 2 f32, with (0, 0) at the image's
/// bottom-left (OBJ's convention; a glTF file's UVs are turned over: v to 1 - v).
///
/// # Safety
/// `d` from [`dms_new`].
#[no_mangle]
pub unsafe extern "C" fn dms_uvs(d: *mut Decoder) -> *const f32 {
    dec(d).and_then(|d| d.uv.as_ref()).map_or(std::ptr::null(), |u| u.uv.as_ptr().cast())
}

/// The triangles on the textured vertices: `triangles * 3` u32, in [`dms_faces`]' order.
///
/// # Safety
/// `d` from [`dms_new`].
#[no_mangle]
pub unsafe extern "C" fn dms_uv_faces(d: *mut Decoder) -> *const u32 {
    dec(d).and_then(|d| d.uv.as_ref()).map_or(std::ptr::null(), |u| u.faces.as_ptr().cast())
}

/// The last error message (UTF-8), [`dms_error_len`] bytes.
///
/// # Safety
/// `d` from [`dms_new`].
#[no_mangle]
pub unsafe extern "C" fn dms_error_ptr(d: *mut Decoder) -> *const u8 {
    dec(d).map_or(std::ptr::null(), |d| d.error.as_ptr())
}

/// # Safety
/// `d` from [`dms_new`].
#[no_mangle]
pub unsafe extern "C" fn dms_error_len(d: *mut Decoder) -> usize {
    dec(d).map_or(0, |d| d.error.len())
}

/// A small file (`dms encode builtin:wander:100x12 -o warm-up.dms`, 100 vertices x 12 frames,
/// 3 KB) for [`dms_warm_up`].
const WARM_UP: &[u8] = include_bytes!("../warm-up.dms");

/// Decodes a small built-in file the way a player does (the base layer, the chunks, a frame,
/// a frame shown and refreshed) and drops it. A browser compiles each wasm function when it is
/// first called; a page that calls this while it waits for its first bytes pays those compiles
/// then, not in its first frame. 0, or -1 if the file did not decode (a test checks it does).
#[no_mangle]
pub extern "C" fn dms_warm_up() -> i32 {
    let mut d = ProgressiveDecoder::new(limits());
    let Ok(pre) = dms_core::container::parse_preamble(WARM_UP, &limits()) else { return -1 };
    let base = (pre.base_len as usize).min(WARM_UP.len());
    if d.feed(0, &WARM_UP[..base]).is_err() || d.feed(base as u64, &WARM_UP[base..]).is_err() {
        return -1;
    }
    let Some(info) = d.info() else { return -1 };
    let mut frame = vec![[0.0f32; 3]; info.vertices];
    let drawn = d.frame(0, &mut frame).is_some_and(|r| r.is_ok()) && d.frame_shown(1, &mut frame).is_some_and(|r| r.is_ok());
    let refreshed = d.refresh(1).is_some_and(|r| r.is_ok());
    if drawn && refreshed && d.is_complete() {
        0
    } else {
        -1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_warm_up_file_decodes_whole() {
        assert_eq!(dms_warm_up(), 0);
    }

    /// The exports, driven as JavaScript drives them, give the native decoder's positions.
    #[test]
    fn exports_decode_like_the_native_decoder() {
        let seq = dms_core::synth::twisting_cylinder(24, 20, 40);
        let file = dms_core::encode(&seq, &dms_core::EncoderConfig::default()).unwrap();
        let want = dms_core::decode(&file, &Limits::default()).unwrap();
        unsafe {
            let d = dms_new();
            let feed = |off: usize, bytes: &[u8]| {
                let p = dms_alloc(bytes.len());
                std::ptr::copy_nonoverlapping(bytes.as_ptr(), p, bytes.len());
                let n = dms_feed(d, off as f64, p, bytes.len());
                dms_free(p, bytes.len());
                n
            };
            assert!(dms_info(d, 0).is_nan());
            assert_eq!(feed(0, &file[..32]), 0);
            let n = dms_wanted(d, 0, 0.0);
            assert_eq!(n, 1);
            let r = std::slice::from_raw_parts(dms_wanted_ptr(d), 2);
            assert_eq!(r[0], 32.0);
            assert_eq!(feed(32, &file[32..r[1] as usize]), 1);
            assert_eq!(*dms_events_ptr(d), i32::MIN);
            assert_eq!(dms_info(d, 0) as usize, seq.vertex_count());
            assert_eq!(dms_info(d, 2) as usize, want.faces().len());
            let faces = std::slice::from_raw_parts(dms_faces(d), want.faces().len() * 3);
            assert_eq!(faces, want.faces().iter().flatten().copied().collect::<Vec<_>>().as_slice());
            // A corrupted chunk is rejected, then accepted when fed again.
            let (off, len) = (dms_chunk(d, 0, 0) as usize, dms_chunk(d, 0, 1) as usize);
            let mut bad = file[off..off + len].to_vec();
            bad[0] ^= 1;
            assert_eq!(feed(off, &bad), 1);
            assert_eq!(*dms_events_ptr(d), -1);
            // The rest in reverse order of the wanted ranges, split in two.
            let n = dms_wanted(d, 0, 0.0) as usize;
            let ranges: Vec<f64> = std::slice::from_raw_parts(dms_wanted_ptr(d), 2 * n).to_vec();
            for pair in ranges.chunks(2).rev() {
                let (a, b) = (pair[0] as usize, pair[1] as usize);
                let m = (a + b) / 2;
                feed(m, &file[m..b]);
                feed(a, &file[a..m]);
            }
            assert_eq!(dms_info(d, 10), 1.0);
            let n = want.positions().len() * 3;
            let got = std::slice::from_raw_parts(dms_frames(d), n);
            let exp: Vec<f32> = want.positions().iter().flatten().copied().collect();
            assert_eq!(got.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), exp.iter().map(|x| x.to_bits()).collect::<Vec<_>>());
            // One frame alone is that frame of the whole.
            let per = seq.vertex_count() * 3;
            for t in [0, 17, seq.frame_count() - 1] {
                let one = std::slice::from_raw_parts(dms_frame(d, t as f64), per);
                assert_eq!(one.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), exp[t * per..(t + 1) * per].iter().map(|x| x.to_bits()).collect::<Vec<_>>());
            }
            assert!(dms_frame(d, seq.frame_count() as f64).is_null());
            assert!(dms_frame(d, 1.5).is_null());
            // Garbage is a fatal, reported error.
            let e = dms_new();
            let p = dms_alloc(32);
            std::ptr::write_bytes(p, 7, 32);
            assert_eq!(dms_feed(e, 0.0, p, 32), -1);
            let msg = std::str::from_utf8(std::slice::from_raw_parts(dms_error_ptr(e), dms_error_len(e))).unwrap();
            assert!(msg.contains("magic"), "{msg}");
            dms_free(p, 32);
            dms_drop(e);
            dms_drop(d);
        }
    }

    /// Seeking as the viewer does it: the clusters' frame ranges, then a middle cluster's
    /// chunks a level at a time (only that cluster's and its key's, only that level's), after
    /// which its frames are the full decode's.
    #[test]
    fn wanted_frames_fetches_one_cluster_and_its_key_level_by_level() {
        let seq = dms_core::synth::Wander::new(60, 300, 1).sequence();
        let file = dms_core::encode(&seq, &dms_core::EncoderConfig::default().with_max_cluster_len(100)).unwrap();
        let mut full = ProgressiveDecoder::new(Limits::default());
        full.feed(0, &file).unwrap();
        let info = full.info().unwrap().clone();
        assert!(info.clusters >= 3, "{} clusters", info.clusters);
        unsafe {
            let d = dms_new();
            let feed = |r: Range<usize>| {
                let p = dms_alloc(r.len());
                std::ptr::copy_nonoverlapping(file[r.clone()].as_ptr(), p, r.len());
                assert!(dms_feed(d, r.start as f64, p, r.len()) >= 0);
                dms_free(p, r.len());
            };
            let wanted = |n: u32| -> Vec<Range<usize>> {
                let v = std::slice::from_raw_parts(dms_wanted_ptr(d), 2 * n as usize);
                v.chunks(2).map(|p| p[0] as usize..p[1] as usize).collect()
            };
            assert!(dms_cluster(d, 0, 0).is_nan(), "no clusters before the base layer");
            assert_eq!(dms_wanted_frames(d, 0.0, 1.0, 1.0), 1, "the preamble first");
            feed(0..32);
            let base = wanted(dms_wanted_frames(d, 0.0, 1.0, 1.0));
            assert_eq!(base, vec![32..info.base_len as usize], "then the base layer");
            feed(base[0].clone());
            for (k, c) in info.cluster_frames.iter().enumerate() {
                assert_eq!((dms_cluster(d, k as u32, 0), dms_cluster(d, k as u32, 1)), (c.start as f64, c.end as f64));
            }
            assert!(dms_cluster(d, info.clusters as u32, 0).is_nan());
            let k = info.clusters / 2;
            let frames = info.cluster_frames[k].clone();
            let f = (frames.start + 1) as f64;
            for level in 0..info.levels {
                let got = wanted(dms_wanted_frames(d, f, f + 1.0, f64::from(level) + 1.0));
                let expect: Vec<&dms_core::container::ChunkRecord> =
                    info.chunks.iter().filter(|c| (c.cluster as usize == k || info.keys[k] == Some(c.cluster)) && c.level == level && c.len > 0).collect();
                let bytes: usize = got.iter().map(|r| r.len()).sum();
                assert_eq!(bytes, expect.iter().map(|c| c.len as usize).sum::<usize>(), "level {level}");
                // The ranges hold every expected chunk (adjacent ones may come as one range) and,
                // by the byte count above, nothing else.
                for c in &expect {
                    assert!(got.iter().any(|r| r.start <= c.offset as usize && (c.offset + u64::from(c.len)) as usize <= r.end), "{c:?}");
                }
                got.into_iter().for_each(feed);
            }
            assert_eq!(dms_wanted_frames(d, f, f + 1.0, 255.0), 0, "the cluster is complete");
            assert!(dms_wanted(d, 0, 0.0) > 0, "the others are not");
            let n = info.vertices;
            let got = std::slice::from_raw_parts(dms_frames(d).cast::<[f32; 3]>(), n * info.frames);
            let exp = full.window(frames.clone()).unwrap().unwrap();
            assert!(got[frames.start * n..frames.end * n] == exp[..], "the cluster decodes as in the full file");
            dms_drop(d);
        }
    }

    /// A file with per-corner UVs: the textured mesh the exports give is the decoder's split.
    #[test]
    fn uv_exports_give_the_split_mesh() {
        use dms_core::attributes::{Attributes, TexCoords};
        let seq = dms_core::synth::twisting_cylinder(6, 4, 3);
        let n = seq.vertex_count() as u32;
        let corners = seq.faces().iter().enumerate().map(|(t, f)| if t == 0 { [n, f[1], f[2]] } else { *f }).collect();
        let values = (0..=n).map(|i| [i as f32 / 32.0, 0.25]).collect();
        let seq = seq.with_attributes(Attributes { uv: Some(TexCoords::PerCorner { values, corners }), ..Attributes::default() });
        let file = dms_core::encode(&seq, &dms_core::EncoderConfig::default()).unwrap();
        let mut native = ProgressiveDecoder::new(Limits::default());
        native.feed(0, &file).unwrap();
        let want = native.attributes().unwrap().uv_vertices(n as usize, native.faces().unwrap()).unwrap();
        unsafe {
            let d = dms_new();
            assert!(dms_uv_count(d).is_nan());
            let p = dms_alloc(file.len());
            std::ptr::copy_nonoverlapping(file.as_ptr(), p, file.len());
            assert!(dms_feed(d, 0.0, p, file.len()) > 0);
            dms_free(p, file.len());
            let count = dms_uv_count(d) as usize;
            assert_eq!(count, want.source.len());
            assert!(count > n as usize, "a vertex was split");
            assert_eq!(std::slice::from_raw_parts(dms_uv_source(d), count), want.source.as_slice());
            assert_eq!(std::slice::from_raw_parts(dms_uvs(d).cast::<[f32; 2]>(), count), want.uv.as_slice());
            assert_eq!(std::slice::from_raw_parts(dms_uv_faces(d).cast::<[u32; 3]>(), want.faces.len()), want.faces.as_slice());
            dms_drop(d);
            // Without UVs: 0, and null pointers.
            let plain = dms_core::encode(&dms_core::synth::twisting_cylinder(6, 4, 3), &dms_core::EncoderConfig::default()).unwrap();
            let d = dms_new();
            let p = dms_alloc(plain.len());
            std::ptr::copy_nonoverlapping(plain.as_ptr(), p, plain.len());
            assert!(dms_feed(d, 0.0, p, plain.len()) > 0);
            dms_free(p, plain.len());
            assert_eq!(dms_uv_count(d), 0.0);
            assert!(dms_uvs(d).is_null());
            dms_drop(d);
        }
    }

    #[test]
    #[allow(clippy::single_range_in_vec_init)] // lists of one range, not the range's integers
    fn intersect_keeps_what_both_hold() {
        assert_eq!(intersect(&[0..10, 20..30], &[5..25]), vec![5..10, 20..25]);
        assert_eq!(intersect(&[0..10], &[10..20]), vec![]);
        assert_eq!(intersect(&[0..5, 6..9], &[0..100]), vec![0..5, 6..9]);
        assert_eq!(intersect(&[], &[0..1]), vec![]);
    }
}
