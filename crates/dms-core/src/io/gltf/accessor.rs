//! Buffers and accessors, every extent checked (see the module docs of `io::gltf`).

use std::path::Path;

use base64::Engine as _;
use gltf::accessor::{DataType, Dimensions};

use super::bad;
use crate::error::InputError;

/// The document's buffers, resolved: the GLB's BIN chunk, `data:` URIs, files beside the glTF.
pub(crate) struct Buffers(Vec<Vec<u8>>);

impl Buffers {
    pub(crate) fn load(doc: &gltf::Document, blob: Option<&[u8]>, dir: &Path) -> Result<Buffers, InputError> {
        let mut out = Vec::with_capacity(doc.buffers().len());
        for b in doc.buffers() {
            let data = match b.source() {
                gltf::buffer::Source::Bin => {
                    blob.ok_or_else(|| bad(format!("buffer {} refers to a GLB binary chunk the file does not have", b.index())))?.to_vec()
                }
                gltf::buffer::Source::Uri(uri) if uri.starts_with("data:") => {
                    let (_, payload) = uri
                        .split_once(";base64,")
                        .ok_or_else(|| bad(format!("buffer {}: a data: URI that is not base64", b.index())))?;
                    base64::engine::general_purpose::STANDARD
                        .decode(payload)
                        .map_err(|e| bad(format!("buffer {}: bad base64 in its data: URI ({e})", b.index())))?
                }
                gltf::buffer::Source::Uri(uri) => {
                    let file = dir.join(percent_decoded(uri));
                    std::fs::read(&file).map_err(|e| bad(format!("buffer {}: cannot read {} ({e})", b.index(), file.display())))?
                }
            };
            if data.len() < b.length() {
                return Err(bad(format!("buffer {}: {} bytes, the file says {}", b.index(), data.len(), b.length())));
            }
            out.push(data);
        }
        Ok(Buffers(out))
    }

    /// The bytes of a buffer view, checked against its buffer.
    pub(crate) fn view<'a>(&'a self, view: &gltf::buffer::View, what: &str) -> Result<&'a [u8], InputError> {
        let buffer = self.0.get(view.buffer().index()).map(Vec::as_slice).unwrap_or_default();
        view.offset()
            .checked_add(view.length())
            .and_then(|end| buffer.get(view.offset()..end))
            .ok_or_else(|| bad(format!("{what}: buffer view {} runs past its buffer", view.index())))
    }
}

/// The most values an accessor without a buffer view (zeros with sparse substitutions) may
/// have: 2^25 (256 MB as f64). dms's own GLB output has F (F - 1) of them, F up to 5 792.
const MAX_VIEWLESS: usize = 1 << 25;

/// `%20` and friends in relative URIs.
fn percent_decoded(uri: &str) -> String {
    let bytes = uri.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        let hex = bytes.get(i + 1..i + 3).and_then(|h| std::str::from_utf8(h).ok()).and_then(|h| u8::from_str_radix(h, 16).ok());
        match (bytes[i], hex) {
            (b'%', Some(v)) => {
                out.push(v);
                i += 3;
            }
            (c, _) => {
                out.push(c);
                i += 1;
            }
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// An accessor's elements as flat f64 values (normalized integers mapped as the
/// specification says), with the element width; sparse substitutions applied.
pub(crate) fn read_accessor(acc: &gltf::Accessor, buffers: &Buffers, what: &str) -> Result<(usize, Vec<f64>), InputError> {
    let dims = match acc.dimensions() {
        Dimensions::Mat2 | Dimensions::Mat3 => return Err(bad(format!("{what}: a MAT2/MAT3 accessor, not supported"))),
        d => d.multiplicity(),
    };
    let ty = acc.data_type();
    let count = acc.count();
    if count == 0 {
        return Err(bad(format!("{what}: accessor {} has no elements", acc.index())));
    }
    let elem = dims * ty.size();
    let mut out = Vec::new();
    match acc.view() {
        Some(view) => {
            let data = buffers.view(&view, what)?;
            let stride = view.stride().unwrap_or(elem);
            let need = stride.checked_mul(count - 1).and_then(|x| x.checked_add(elem)).and_then(|x| x.checked_add(acc.offset()));
            let body = need.and_then(|end| data.get(acc.offset()..end)).filter(|_| stride >= elem).ok_or_else(|| {
                bad(format!(
                    "{what}: accessor {} ({count} elements of {elem} bytes, stride {stride}, offset {}) does not fit buffer view {} ({} bytes)",
                    acc.index(),
                    acc.offset(),
                    view.index(),
                    data.len()
                ))
            })?;
            out.try_reserve_exact(count * dims).map_err(|_| bad(format!("{what}: cannot hold {count} elements")))?;
            for k in 0..count {
                let at = k * stride;
                decode_into(&body[at..at + elem], ty, acc.normalized(), &mut out);
            }
        }
        None => {
            // All zeros unless sparse; the count is then bounded by nothing in the file.
            if acc.sparse().is_none() || count.saturating_mul(dims) > MAX_VIEWLESS {
                return Err(bad(format!("{what}: accessor {} has no buffer view", acc.index())));
            }
            out = vec![0.0; count * dims];
        }
    }
    if let Some(sparse) = acc.sparse() {
        let k = sparse.count();
        if k == 0 || k > count {
            return Err(bad(format!("{what}: {k} sparse elements for an accessor of {count}")));
        }
        let iv = sparse.indices();
        let isize = match iv.index_type() {
            gltf::accessor::sparse::IndexType::U8 => 1,
            gltf::accessor::sparse::IndexType::U16 => 2,
            gltf::accessor::sparse::IndexType::U32 => 4,
        };
        let idata = buffers.view(&iv.view(), what)?;
        let idx = iv.offset().checked_add(k * isize).and_then(|end| idata.get(iv.offset()..end));
        let vv = sparse.values();
        let vdata = buffers.view(&vv.view(), what)?;
        let vals = vv.offset().checked_add(k * elem).and_then(|end| vdata.get(vv.offset()..end));
        let (Some(idx), Some(vals)) = (idx, vals) else {
            return Err(bad(format!("{what}: sparse indices or values of accessor {} run past their views", acc.index())));
        };
        let mut v = Vec::with_capacity(dims);
        for j in 0..k {
            let i = match isize {
                1 => idx[j] as usize,
                2 => u16::from_le_bytes([idx[2 * j], idx[2 * j + 1]]) as usize,
                _ => u32::from_le_bytes([idx[4 * j], idx[4 * j + 1], idx[4 * j + 2], idx[4 * j + 3]]) as usize,
            };
            if i >= count {
                return Err(bad(format!("{what}: sparse index {i} of accessor {} is past its {count} elements", acc.index())));
            }
            v.clear();
            decode_into(&vals[j * elem..(j + 1) * elem], ty, acc.normalized(), &mut v);
            out[i * dims..(i + 1) * dims].copy_from_slice(&v);
        }
    }
    Ok((dims, out))
}

/// One element's components, little-endian.
fn decode_into(b: &[u8], ty: DataType, normalized: bool, out: &mut Vec<f64>) {
    match ty {
        DataType::F32 => out.extend(b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64)),
        DataType::U32 => out.extend(b.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64)),
        DataType::U16 => out.extend(b.chunks_exact(2).map(|c| {
            let v = u16::from_le_bytes([c[0], c[1]]) as f64;
            if normalized { v / 65535.0 } else { v }
        })),
        DataType::I16 => out.extend(b.chunks_exact(2).map(|c| {
            let v = i16::from_le_bytes([c[0], c[1]]) as f64;
            if normalized { (v / 32767.0).max(-1.0) } else { v }
        })),
        DataType::U8 => out.extend(b.iter().map(|&c| if normalized { c as f64 / 255.0 } else { c as f64 })),
        DataType::I8 => out.extend(b.iter().map(|&c| {
            let v = c as i8 as f64;
            if normalized { (v / 127.0).max(-1.0) } else { v }
        })),
    }
}
