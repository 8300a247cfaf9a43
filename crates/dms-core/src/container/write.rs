//! Serializes a base layer and its chunks (docs/format.md, "Layout").

use super::*;

fn section(out: &mut Vec<u8>, tag: [u8; 4], payload: &[u8]) {
    out.extend_from_slice(&tag);
    out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    out.extend_from_slice(payload);
}

fn head(h: &Header) -> Vec<u8> {
    let mut b = Vec::with_capacity(64);
    b.extend_from_slice(&h.vertices.to_le_bytes());
    b.extend_from_slice(&h.frames.to_le_bytes());
    b.extend_from_slice(&h.triangles.to_le_bytes());
    let transform = match h.transform {
        TransformSpec::None => 0u8,
        TransformSpec::Sgwt { .. } => 1,
        TransformSpec::Lifting { staged: false, .. } => 2,
        TransformSpec::Lifting { staged: true, .. } => 3,
    };
    b.extend_from_slice(&[transform, coder_id(h.coder), h.quant_bits, h.levels]);
    b.extend_from_slice(&h.step.to_le_bytes());
    b.extend_from_slice(&h.side_step.to_le_bytes());
    b.extend_from_slice(&h.bbox_diagonal.to_le_bytes());
    if let TransformSpec::Sgwt { scales, order, dual_order, k, lambda_max } = h.transform {
        b.extend_from_slice(&[scales, 0]);
        b.extend_from_slice(&order.to_le_bytes());
        b.extend_from_slice(&dual_order.to_le_bytes());
        b.extend_from_slice(&[0, 0]);
        b.extend_from_slice(&k.to_le_bytes());
        b.extend_from_slice(&lambda_max.to_le_bytes());
    }
    if let TransformSpec::Lifting { levels, .. } = h.transform {
        b.extend_from_slice(&[levels, 0, 0, 0, 0, 0, 0, 0]);
    }
    b.extend_from_slice(&[h.weights.len() as u8, h.joint as u8, 0, 0]);
    for w in &h.weights {
        b.extend_from_slice(&w.to_le_bytes());
    }
    b
}

/// The whole file. Chunk offsets, lengths and checksums are computed here from `chunks`
/// (which must be in the order of `base.chunks`); the other record fields are kept.
pub fn write(base: &BaseLayer, chunks: &[&[u8]]) -> Vec<u8> {
    let sizes: Vec<(u32, u32)> = chunks.iter().map(|c| (c.len() as u32, crc32(c))).collect();
    let mut out = write_base(base, &sizes);
    for c in chunks {
        out.extend_from_slice(c);
    }
    out
}

/// The file up to its first chunk (preamble and base layer): what [`write()`] puts before the
/// chunks, for chunks of these (length, CRC-32) in the order of `base.chunks`. A writer that
/// streams the chunks from elsewhere appends them after it.
pub fn write_base(base: &BaseLayer, chunks: &[(u32, u32)]) -> Vec<u8> {
    debug_assert_eq!(base.chunks.len(), chunks.len());
    let mut body = Vec::new();
    section(&mut body, TAG_HEAD, &head(&base.header));
    if let Some(fps) = base.header.fps {
        section(&mut body, TAG_RATE, &fps.to_le_bytes());
    }
    section(&mut body, TAG_CONN, &base.connectivity);
    if !base.attributes.is_empty() {
        section(&mut body, TAG_ATTR, &base.attributes);
    }
    // A file with a predicted cluster has CLUP instead of CLUS (2.3 readers then refuse it).
    let predicted = base.keys.iter().any(Option::is_some);
    let mut clus = Vec::with_capacity(base.clusters.len() * CLUSTER_RECORD_LEN);
    for (k, c) in base.clusters.iter().enumerate() {
        clus.extend_from_slice(&c.start.to_le_bytes());
        clus.extend_from_slice(&c.len.to_le_bytes());
        for p in c.components {
            clus.extend_from_slice(&p.to_le_bytes());
        }
        // Format 2.6: log2 of the streams per band group in the group byte's bits 5-7.
        let log_split = c.split.max(1).ilog2() as u8;
        clus.extend_from_slice(&[c.planes, c.groups | log_split << 5]);
        if predicted {
            let key = base.keys.get(k).copied().flatten().map_or(0, |key| key + 1);
            clus.extend_from_slice(&key.to_le_bytes());
        }
    }
    section(&mut body, if predicted { TAG_CLUP } else { TAG_CLUS }, &clus);
    let mut side = Vec::new();
    for s in &base.side {
        side.extend_from_slice(&(s.len() as u32).to_le_bytes());
        side.extend_from_slice(s);
    }
    section(&mut body, TAG_SIDE, &side);
    let index_len = 4 + chunks.len() * CHUNK_RECORD_LEN;
    let base_len = (PREAMBLE_LEN + body.len() + 8 + index_len) as u64;
    let mut indx = Vec::with_capacity(index_len);
    indx.extend_from_slice(&(chunks.len() as u32).to_le_bytes());
    let mut offset = base_len;
    for (r, &(len, crc)) in base.chunks.iter().zip(chunks) {
        indx.extend_from_slice(&offset.to_le_bytes());
        indx.extend_from_slice(&len.to_le_bytes());
        indx.extend_from_slice(&crc.to_le_bytes());
        indx.extend_from_slice(&r.cluster.to_le_bytes());
        indx.extend_from_slice(&[r.group, r.level, r.span, 0, 0, 0]);
        indx.extend_from_slice(&r.kg_after.to_le_bytes());
        offset += len as u64;
    }
    section(&mut body, TAG_INDX, &indx);
    let file_len = offset;
    let mut out = Vec::with_capacity(base_len as usize);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&MAJOR.to_le_bytes());
    // The lowest version that has what the file uses: without split streams, attributes or a
    // predicted cluster it is exactly a 2.3 file, and says so.
    let minor = if base.clusters.iter().any(|c| c.split > 1) {
        MINOR
    } else if !base.attributes.is_empty() {
        5
    } else if predicted {
        4
    } else {
        3
    };
    out.extend_from_slice(&minor.to_le_bytes());
    out.extend_from_slice(&base_len.to_le_bytes());
    out.extend_from_slice(&file_len.to_le_bytes());
    out.extend_from_slice(&crc32(&body).to_le_bytes());
    let pre_crc = crc32(&out);
    out.extend_from_slice(&pre_crc.to_le_bytes());
    out.extend_from_slice(&body);
    out
}
