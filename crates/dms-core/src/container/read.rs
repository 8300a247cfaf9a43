//! Parses and checks the preamble and base layer (docs/format.md). Every count is checked
//! against the bytes present and the caller's [`Limits`] before anything is allocated by it.

use super::*;
use crate::config::{within, Limits};
use crate::error::{Error, FormatError, FormatErrorKind};

/// A bounds-checked little-endian cursor; `at` is the absolute file offset of `data[0]`.
struct Cursor<'a> {
    data: &'a [u8],
    pos: usize,
    at: u64,
}

impl<'a> Cursor<'a> {
    fn new(data: &'a [u8], at: u64) -> Self {
        Cursor { data, pos: 0, at }
    }
    fn offset(&self) -> u64 {
        self.at + self.pos as u64
    }
    fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], FormatError> {
        match self.data.get(self.pos..self.pos.saturating_add(n)) {
            Some(s) if self.pos.checked_add(n).is_some() => {
                self.pos += n;
                Ok(s)
            }
            _ => Err(FormatError::new(
                self.offset(),
                FormatErrorKind::Truncated { needed: (n - self.remaining().min(n)) as u64 },
            )),
        }
    }
    fn array<const K: usize>(&mut self) -> Result<[u8; K], FormatError> {
        let s = self.take(K)?;
        let mut a = [0u8; K];
        a.copy_from_slice(s);
        Ok(a)
    }
    fn u8(&mut self) -> Result<u8, FormatError> {
        Ok(self.array::<1>()?[0])
    }
    fn u16(&mut self) -> Result<u16, FormatError> {
        Ok(u16::from_le_bytes(self.array()?))
    }
    fn u32(&mut self) -> Result<u32, FormatError> {
        Ok(u32::from_le_bytes(self.array()?))
    }
    fn u64(&mut self) -> Result<u64, FormatError> {
        Ok(u64::from_le_bytes(self.array()?))
    }
    fn f32(&mut self) -> Result<f32, FormatError> {
        Ok(f32::from_le_bytes(self.array()?))
    }
    fn f64(&mut self) -> Result<f64, FormatError> {
        Ok(f64::from_le_bytes(self.array()?))
    }
    fn finish(&self) -> Result<(), FormatError> {
        match self.remaining() {
            0 => Ok(()),
            r => Err(FormatError::new(self.offset(), FormatErrorKind::TrailingBytes(r as u64))),
        }
    }
}

/// Checks the first [`PREAMBLE_LEN`] bytes of a file (more may be passed; they are ignored).
///
/// # Errors
/// `Format` for bad magic, checksum or inconsistent sizes (or fewer than 32 bytes),
/// `UnsupportedVersion` for an unknown major version, `LimitsExceeded` for a file larger than
/// `limits.max_bytes`.
pub fn parse_preamble(bytes: &[u8], limits: &Limits) -> Result<Preamble, Error> {
    let mut c = Cursor::new(bytes.get(..PREAMBLE_LEN).unwrap_or(bytes), 0);
    let magic = c.array::<4>()?;
    if magic != MAGIC {
        return Err(FormatError::new(0, FormatErrorKind::BadMagic).into());
    }
    let major = c.u16()?;
    let minor = c.u16()?;
    if major != MAJOR {
        return Err(Error::UnsupportedVersion { found: major, max: MAJOR });
    }
    let base_len = c.u64()?;
    let file_len = c.u64()?;
    let base_crc = c.u32()?;
    let pre_crc = c.u32()?;
    if crc32(bytes.get(..28).unwrap_or_default()) != pre_crc {
        return Err(FormatError::new(28, FormatErrorKind::Checksum { what: "preamble".into() }).into());
    }
    if base_len < PREAMBLE_LEN as u64 || file_len < base_len {
        return Err(FormatError::invalid(8, format!("base length {base_len}, file length {file_len}")).into());
    }
    within("file bytes", file_len, limits.max_bytes)?;
    Ok(Preamble { major, minor, base_len, file_len, base_crc })
}

/// Parses the preamble and base layer at the start of `file` (a whole file or a prefix that
/// holds the base layer).
///
/// # Errors
/// As [`parse_preamble`] and [`parse_base`]; a prefix shorter than the base layer is truncated.
pub fn parse_head(file: &[u8], limits: &Limits) -> Result<(Preamble, BaseLayer), Error> {
    let pre = parse_preamble(file, limits)?;
    let end = usize::try_from(pre.base_len).unwrap_or(usize::MAX).min(file.len());
    let base = parse_base(&pre, file.get(PREAMBLE_LEN.min(end)..end).unwrap_or_default(), limits)?;
    Ok((pre, base))
}

/// Parses the base layer: `base` is bytes `[PREAMBLE_LEN, pre.base_len)` of the file.
///
/// # Errors
/// `Format` for a checksum mismatch, truncation, trailing bytes, or any inconsistent field
/// (named in the message); `LimitsExceeded` for sizes beyond `limits`.
pub fn parse_base(pre: &Preamble, base: &[u8], limits: &Limits) -> Result<BaseLayer, Error> {
    let expected = pre.base_len - PREAMBLE_LEN as u64;
    if base.len() as u64 != expected {
        return Err(FormatError::new(
            PREAMBLE_LEN as u64,
            FormatErrorKind::Truncated { needed: expected.saturating_sub(base.len() as u64) },
        )
        .into());
    }
    if crc32(base) != pre.base_crc {
        return Err(FormatError::new(24, FormatErrorKind::Checksum { what: "base layer".into() }).into());
    }
    let mut c = Cursor::new(base, PREAMBLE_LEN as u64);
    let mut header = None;
    let mut connectivity = None;
    let mut clusters = None;
    let mut keys = Vec::new();
    let mut side = None;
    let mut chunks = None;
    let mut fps = None;
    let mut attributes = Vec::new();
    while c.remaining() > 0 {
        let tag = c.array::<4>()?;
        let len = c.u32()? as usize;
        let at = c.offset();
        let payload = c.take(len)?;
        let mut s = Cursor::new(payload, at);
        match tag {
            TAG_HEAD => header = Some(head(&mut s, limits)?),
            TAG_CONN => connectivity = Some(s.take(len)?.to_vec()),
            TAG_ATTR => attributes = s.take(len)?.to_vec(),
            TAG_RATE => {
                let f = s.f64()?;
                if !FPS_RANGE.contains(&f) {
                    return Err(FormatError::invalid(at, format!("frame rate {f} (expected {} to {} fps)", FPS_RANGE.start(), FPS_RANGE.end())).into());
                }
                fps = Some(f);
            }
            TAG_CLUS | TAG_CLUP => {
                let h = header.as_ref().ok_or_else(|| order_err(at, "cluster table before HEAD"))?;
                if clusters.is_some() {
                    return Err(order_err(at, "a second cluster table").into());
                }
                let (c, k) = clus(&mut s, h, tag == TAG_CLUP)?;
                clusters = Some(c);
                keys = k;
            }
            TAG_SIDE => {
                let k = clusters.as_ref().map(Vec::len).ok_or_else(|| order_err(at, "SIDE before CLUS"))?;
                side = Some(side_blobs(&mut s, k)?);
            }
            TAG_INDX => {
                let (h, cl) = match (&header, &clusters) {
                    (Some(h), Some(cl)) => (h, cl),
                    _ => return Err(order_err(at, "INDX before HEAD and CLUS").into()),
                };
                chunks = Some(index(&mut s, pre, h, cl)?);
            }
            // Unknown sections come from newer minor versions and are skipped (PNG's rule).
            _ => continue,
        }
        s.finish()?;
    }
    let missing = |name: &str| FormatError::invalid(pre.base_len, format!("missing {name} section"));
    let mut header = header.ok_or_else(|| missing("HEAD"))?;
    header.fps = fps;
    Ok(BaseLayer {
        header,
        connectivity: connectivity.ok_or_else(|| missing("CONN"))?,
        clusters: clusters.ok_or_else(|| missing("CLUS"))?,
        keys,
        side: side.ok_or_else(|| missing("SIDE"))?,
        chunks: chunks.ok_or_else(|| missing("INDX"))?,
        attributes,
    })
}

fn order_err(at: u64, msg: &str) -> FormatError {
    FormatError::invalid(at, msg.to_string())
}

fn head(c: &mut Cursor, limits: &Limits) -> Result<Header, Error> {
    let at = c.offset();
    let vertices = c.u32()?;
    let frames = c.u32()?;
    let triangles = c.u32()?;
    let [transform, coder, quant_bits, levels] = c.array::<4>()?;
    let step = c.f64()?;
    let side_step = c.f64()?;
    let bbox_diagonal = c.f64()?;
    if vertices == 0 || frames == 0 {
        return Err(FormatError::invalid(at, format!("{vertices} vertices, {frames} frames (expected >= 1)")).into());
    }
    limits.check_counts(vertices.into(), frames.into(), triangles.into())?;
    let Some(coder) = super::coder_of_id(coder).filter(|_| levels <= 32 && (1..=24).contains(&quant_bits)) else {
        return Err(FormatError::invalid(at + 12, format!("coder {coder}, levels {levels}, quant bits {quant_bits}")).into());
    };
    if !(step.is_finite() && step > 0.0 && side_step.is_finite() && side_step >= step && bbox_diagonal.is_finite() && bbox_diagonal >= 0.0) {
        return Err(FormatError::invalid(at + 16, format!("step {step}, diagonal {bbox_diagonal}")).into());
    }
    let transform = match transform {
        0 => TransformSpec::None,
        1 => {
            let scales = c.u8()?;
            let _ = c.u8()?;
            let order = c.u16()?;
            let dual_order = c.u16()?;
            let _ = c.u16()?;
            let k = c.f64()?;
            let lambda_max = c.f64()?;
            let ok = (1..=8).contains(&scales)
                && (2..=1000).contains(&order)
                && (2..=2000).contains(&dual_order)
                && k.is_finite()
                && k > 1.0
                && lambda_max.is_finite()
                && lambda_max > 0.0;
            if !ok {
                return Err(FormatError::invalid(at + 40, "SGWT parameters out of range").into());
            }
            TransformSpec::Sgwt { scales, order, dual_order, k, lambda_max }
        }
        2 | 3 => {
            let levels = c.u8()?;
            let _ = c.array::<7>()?;
            if !(1..=16).contains(&levels) {
                return Err(FormatError::invalid(at + 40, format!("lifting levels {levels} (expected 1..=16)")).into());
            }
            TransformSpec::Lifting { levels, staged: transform == 3 }
        }
        t => return Err(FormatError::invalid(at + 12, format!("unknown transform {t}")).into()),
    };
    let wat = c.offset();
    let bands = c.u8()? as usize;
    let joint = match c.u8()? {
        0 => false,
        1 => true,
        j => return Err(FormatError::invalid(wat + 1, format!("trajectory grouping {j} (expected 0 or 1)")).into()),
    };
    let _ = c.array::<2>()?;
    let max_bands = match transform {
        TransformSpec::None => 1,
        TransformSpec::Sgwt { scales, .. } => scales as usize + 1,
        TransformSpec::Lifting { levels, .. } => levels as usize + 1,
    };
    if bands == 0 || bands > max_bands {
        return Err(FormatError::invalid(wat, format!("{bands} bands (expected 1..={max_bands})")).into());
    }
    let mut weights = Vec::with_capacity(bands);
    for _ in 0..bands {
        let w = c.f32()?;
        if !(w.is_finite() && w > 0.0) {
            return Err(FormatError::invalid(wat, format!("band weight {w}")).into());
        }
        weights.push(w);
    }
    Ok(Header { vertices, frames, triangles, coder, quant_bits, levels, step, side_step, bbox_diagonal, transform, joint, weights, fps: None })
}

/// The cluster table: CLUS (16-byte records) or, with `predicted`, CLUP (each record followed
/// by u16 key + 1, 0 for a cluster that is not predicted).
fn clus(c: &mut Cursor, h: &Header, predicted: bool) -> Result<(Vec<ClusterRecord>, Vec<Option<u16>>), FormatError> {
    let at = c.offset();
    let len = CLUSTER_RECORD_LEN + if predicted { 2 } else { 0 };
    if !c.remaining().is_multiple_of(len) || c.remaining() == 0 {
        return Err(FormatError::invalid(at, format!("cluster table of {} bytes", c.remaining())));
    }
    let k = c.remaining() / len;
    if k as u64 > h.frames as u64 {
        return Err(FormatError::invalid(at, format!("{k} clusters for {} frames", h.frames)));
    }
    let bands = h.weights.len();
    let mut out = Vec::with_capacity(k);
    let mut keys = Vec::new();
    let mut next = 0u64;
    for _ in 0..k {
        let at = c.offset();
        let start = c.u32()?;
        let len = c.u32()?;
        let components = [c.u16()?, c.u16()?, c.u16()?];
        let planes = c.u8()?;
        // Format 2.6: the band groups in bits 0-4, log2 of the streams per group in bits 5-7
        // (0 before: a 2.5 reader refuses a split cluster by its group count).
        let byte = c.u8()?;
        let (groups, split) = (byte & 0x1f, 1u8 << (byte >> 5));
        if start as u64 != next || len == 0 {
            return Err(FormatError::invalid(at, format!("cluster starts at frame {start} with {len} frames (expected start {next})")));
        }
        // Each group's components are at most its rows (3m joint, m per axis) and N.
        let rows = if h.joint { [3 * len as u64, 0, 0] } else { [len as u64; 3] };
        if components.iter().zip(rows).any(|(&p, r)| p as u64 > r.min(h.vertices as u64)) {
            return Err(FormatError::invalid(at + 8, format!("components {components:?} exceed the groups' rows {rows:?} or N = {}", h.vertices)));
        }
        if planes > h.levels || groups == 0 || groups as usize > bands.max(1) {
            return Err(FormatError::invalid(at + 14, format!("planes {planes} (levels {}), groups {groups}", h.levels)));
        }
        // Streams split by signal: at most 8, each with a signal, and only of CSPECK coders.
        let signals: u32 = components.iter().map(|&p| u32::from(p)).sum();
        if split > 8 || (split > 1 && (u32::from(split) > signals || !h.coder.is_embedded())) {
            return Err(FormatError::invalid(at + 15, format!("{split} streams per band group for {signals} signals, coder {}", h.coder.name())));
        }
        if predicted {
            let k = out.len();
            keys.push(match c.u16()? {
                0 => None,
                key => {
                    let key = key - 1;
                    // A key is an earlier cluster that is not predicted itself (one hop at most).
                    let ok = (key as usize) < k && matches!(keys.get(key as usize), Some(None)) && h.coder.is_embedded();
                    if !ok {
                        return Err(FormatError::invalid(at + 16, format!("cluster {k} predicted from cluster {key}, which is not an earlier key cluster")));
                    }
                    Some(key)
                }
            });
            // A predicted cluster's prediction is applied per band at one threshold: its band
            // groups are not split.
            if split > 1 && keys.last().is_some_and(Option::is_some) {
                return Err(FormatError::invalid(at + 15, format!("cluster {k}: predicted and split into {split} streams per band group")));
            }
        }
        next += len as u64;
        out.push(ClusterRecord { start, len, components, planes, groups, split });
    }
    if next != h.frames as u64 {
        return Err(FormatError::invalid(at, format!("clusters cover {next} frames, header says {}", h.frames)));
    }
    Ok((out, keys))
}

fn side_blobs(c: &mut Cursor, k: usize) -> Result<Vec<Vec<u8>>, FormatError> {
    let mut out = Vec::with_capacity(k);
    for _ in 0..k {
        let len = c.u32()? as usize;
        out.push(c.take(len)?.to_vec());
    }
    Ok(out)
}

fn index(c: &mut Cursor, pre: &Preamble, h: &Header, cl: &[ClusterRecord]) -> Result<Vec<ChunkRecord>, FormatError> {
    let at = c.offset();
    let count = c.u32()? as usize;
    if count.checked_mul(CHUNK_RECORD_LEN) != Some(c.remaining()) {
        return Err(FormatError::invalid(at, format!("index of {count} chunks in {} bytes", c.remaining())));
    }
    let mut out = Vec::with_capacity(count);
    let mut next = pre.base_len;
    for i in 0..count {
        let at = c.offset();
        let offset = c.u64()?;
        let len = c.u32()?;
        let crc = c.u32()?;
        let cluster = c.u16()?;
        let group = c.u8()?;
        let level = c.u8()?;
        let span = c.u8()?;
        let _ = c.array::<3>()?;
        let kg_after = c.f32()?;
        let rec = cl.get(cluster as usize);
        let valid = offset == next
            && span >= 1
            && rec.is_some_and(|r| {
                (group as usize) < r.streams() && level >= h.levels - r.planes && level as u16 + span as u16 <= h.levels as u16
            });
        if !valid {
            return Err(FormatError::invalid(
                at,
                format!("chunk {i}: offset {offset} (expected {next}), cluster {cluster}, group {group}, levels {level}+{span}"),
            ));
        }
        next += len as u64;
        out.push(ChunkRecord { offset, len, crc, cluster, group, level, span, kg_after });
    }
    if next != pre.file_len {
        return Err(FormatError::invalid(at, format!("chunks end at {next}, file length is {}", pre.file_len)));
    }
    Ok(out)
}
