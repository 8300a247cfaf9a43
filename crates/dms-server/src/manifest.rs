//! What the server knows about one stored version: its strong ETag and the parsed base layer
//! (sizes and the chunk table), read once per version through the request's own [`Object`] and
//! kept in a bounded cache keyed by (id, [`Version`]).
//!
//! # The ETag
//! `"dms1-PPPPPPPPBBBBBBBB-LEN-HHHHHHHHHHHHHHHH"`: the preamble CRC (P, which covers the version,
//! `base_len`, `file_len` and the base-layer CRC), the base-layer CRC (B), the file length in hex,
//! and a 64-bit FNV-1a hash of the base layer (H). It is derived from content, not from file
//! metadata, so every replica and every copy of a file has the same tag, and it identifies the
//! whole file: the base layer ends with the chunk index, whose records carry every chunk's
//! offset, length and CRC-32. Two files with equal tags have the same preamble, the same base
//! layer (CRC-32 and a 64-bit hash agree) and the same chunk table; they can differ only in a
//! chunk altered without changing its CRC-32, a file a decoder would reject only by luck. That is
//! an accidental-change guarantee, not an adversarial one (whoever can forge files on the server's
//! disk controls its answers anyway), and it costs one read of the base layer per version instead
//! of hashing every chunk.

use crate::error::ServeError;
use crate::store::{Object, Version};
use dms_core::container::{self, ChunkRecord, PREAMBLE_LEN};
use dms_core::Limits;
use serde::Serialize;
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// One version of a sequence, as the base layer describes it.
#[derive(Debug, Clone)]
pub struct Summary {
    /// Strong entity-tag, with its quotes.
    pub etag: String,
    /// The same, ready to send.
    pub etag_header: http::HeaderValue,
    /// The tag without quotes, for versioned URLs (`?v=`).
    pub token: String,
    pub major: u16,
    pub minor: u16,
    pub vertices: u32,
    pub frames: u32,
    pub triangles: u32,
    pub levels: u8,
    pub coder: &'static str,
    pub transform: &'static str,
    pub base_len: u64,
    pub file_len: u64,
    pub clusters: Vec<ClusterRow>,
    pub chunks: Vec<ChunkRecord>,
    /// Frames per second recorded in the file (format 2.3), if any.
    pub fps: Option<f64>,
}

/// One row of the cluster table, for the manifest.
#[derive(Debug, Clone, Serialize)]
pub struct ClusterRow {
    pub start_frame: u32,
    pub frames: u32,
    pub planes: u8,
    /// Band groups.
    pub bands: u8,
    /// CSPECK streams per band group (format 2.6; 1 before).
    pub split: u8,
}

/// Reads and checks the preamble and base layer of `obj`, through `obj` (so the summary and ETag
/// belong to the very version the request serves).
///
/// # Errors
/// `Corrupt` if the object is not a valid `.dms` file (bad preamble, a length that disagrees with
/// the stored size, a base layer over `max_base` bytes or failing to parse); `Io` if reading fails.
pub async fn load(id: &str, obj: &dyn Object, max_base: u64) -> Result<Summary, ServeError> {
    let corrupt = |reason: String| ServeError::Corrupt { id: id.to_owned(), reason };
    let len = obj.len();
    let pre_len = PREAMBLE_LEN as u64;
    if len < pre_len {
        return Err(corrupt(format!("{len} bytes (expected >= {pre_len})")));
    }
    let limits = Limits::default();
    let pre_bytes = obj.read(0..pre_len).await?;
    let pre = container::parse_preamble(&pre_bytes, &limits).map_err(|e| corrupt(e.to_string()))?;
    if pre.file_len != len {
        return Err(corrupt(format!("preamble says {} bytes, the stored file has {len}", pre.file_len)));
    }
    if pre.base_len - pre_len > max_base {
        // Refused before reading it: the limit bounds what one bad file can cost.
        return Err(corrupt(format!("base layer of {} bytes (expected <= {max_base}, --max-base-layer)", pre.base_len - pre_len)));
    }
    let base_bytes = obj.read(pre_len..pre.base_len).await?;
    let base = container::parse_base(&pre, &base_bytes, &limits).map_err(|e| corrupt(e.to_string()))?;
    let (etag, token) = etag(&pre_bytes, &base_bytes);
    let etag_header = http::HeaderValue::from_str(&etag).map_err(|e| corrupt(e.to_string()))?;
    let h = &base.header;
    Ok(Summary {
        etag,
        etag_header,
        token,
        major: pre.major,
        minor: pre.minor,
        vertices: h.vertices,
        frames: h.frames,
        triangles: h.triangles,
        levels: h.levels,
        coder: h.coder.name(),
        transform: dms_core::Transform::from(h.transform).name(),
        base_len: pre.base_len,
        file_len: pre.file_len,
        clusters: base
            .clusters
            .iter()
            .map(|c| ClusterRow { start_frame: c.start, frames: c.len, planes: c.planes, bands: c.groups, split: c.split })
            .collect(),
        chunks: base.chunks,
        fps: h.fps,
    })
}

/// The strong ETag (quoted) and its token (unquoted) of a file, from its preamble and base layer.
pub fn etag(preamble: &[u8], base: &[u8]) -> (String, String) {
    let word = |r: std::ops::Range<usize>| preamble.get(r).map_or(0, |b| b.iter().rev().fold(0u64, |n, &x| n << 8 | u64::from(x)));
    let (file_len, base_crc, pre_crc) = (word(16..24), word(24..28), word(28..32));
    let token = format!("dms1-{pre_crc:08x}{base_crc:08x}-{file_len:x}-{:016x}", fnv1a64(base));
    (format!("\"{token}\""), token)
}

/// FNV-1a, 64 bits.
fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3))
}

/// What one version of a file was judged to be. A bad file stays bad until it changes, so the
/// verdict is kept like a summary: a corrupt file, or one claiming a huge base layer, costs one
/// read per version, not one per request (issue 21: a 48 MB base layer re-read on every
/// request took RSS to 733 MB with 16 clients).
#[derive(Clone)]
enum Verdict {
    Valid(Arc<Summary>),
    /// Why it is not a valid `.dms` file.
    Corrupt(Arc<str>),
}

/// One version's verdict, computed by the first request that needs it while later ones wait
/// (so concurrent first requests read the file once). I/O errors are not verdicts: the next
/// request tries again.
type Slot = Arc<tokio::sync::OnceCell<Verdict>>;

/// A cache entry: the version, its verdict, the tick of its last use.
type Entry = (Version, Slot, u64);

/// A bounded cache of verdicts (summaries, or why a file is corrupt): one version per id (the
/// latest seen), least recently used evicted first. A replaced file gets a new [`Version`], so
/// its first request misses and judges it anew.
pub struct Cache {
    cap: usize,
    tick: AtomicU64,
    map: Mutex<HashMap<String, Entry>>,
    pub hits: AtomicU64,
    pub misses: AtomicU64,
}

impl Cache {
    pub fn new(cap: usize) -> Self {
        Cache { cap: cap.max(1), tick: AtomicU64::new(0), map: Mutex::new(HashMap::new()), hits: AtomicU64::new(0), misses: AtomicU64::new(0) }
    }

    pub fn len(&self) -> usize {
        self.map.lock().map_or(0, |m| m.len())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The slot of (`id`, `v`): the cached one, or a new empty one put in its place.
    fn slot(&self, id: &str, v: &Version) -> Slot {
        let t = self.tick.fetch_add(1, Ordering::Relaxed);
        let Ok(mut m) = self.map.lock() else { return Slot::default() };
        if let Some(e) = m.get_mut(id).filter(|e| e.0 == *v) {
            e.2 = t;
            self.hits.fetch_add(1, Ordering::Relaxed);
            return Arc::clone(&e.1);
        }
        self.misses.fetch_add(1, Ordering::Relaxed);
        if m.len() >= self.cap && !m.contains_key(id) {
            if let Some(old) = m.iter().min_by_key(|(_, e)| e.2).map(|(k, _)| k.clone()) {
                m.remove(&old);
            }
        }
        let slot = Slot::default();
        m.insert(id.to_owned(), (v.clone(), Arc::clone(&slot), t));
        slot
    }

    /// The summary of `obj`, from the cache or read through `obj` (once per version).
    ///
    /// # Errors
    /// As [`load`]; `Corrupt` comes from the cached verdict after the first time, which alone
    /// is logged (at ERROR).
    pub async fn summary(&self, id: &str, obj: &dyn Object, max_base: u64) -> Result<Arc<Summary>, ServeError> {
        let slot = self.slot(id, obj.version());
        let verdict = slot
            .get_or_try_init(|| async {
                match load(id, obj, max_base).await {
                    Ok(s) => Ok(Verdict::Valid(Arc::new(s))),
                    Err(ServeError::Corrupt { reason, .. }) => {
                        tracing::error!(id, reason, "not a valid .dms file (logged once per file version)");
                        Ok(Verdict::Corrupt(reason.into()))
                    }
                    Err(e) => Err(e),
                }
            })
            .await?;
        match verdict {
            Verdict::Valid(s) => Ok(Arc::clone(s)),
            Verdict::Corrupt(reason) => Err(ServeError::Corrupt { id: id.to_owned(), reason: reason.to_string() }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn etag_reads_the_preamble_fields() {
        let mut pre = [0u8; 32];
        pre[16..24].copy_from_slice(&0x1234u64.to_le_bytes());
        pre[24..28].copy_from_slice(&0xdead_beefu32.to_le_bytes());
        pre[28..32].copy_from_slice(&0x0102_0304u32.to_le_bytes());
        let (tag, token) = etag(&pre, b"");
        assert_eq!(token, "dms1-01020304deadbeef-1234-cbf29ce484222325");
        assert_eq!(tag, format!("\"{token}\""));
        assert_ne!(etag(&pre, b"a").0, tag);
    }
}
