//! Draco-compressed primitives (`KHR_draco_mesh_compression`): the extension's buffer view is
//! a Draco bitstream holding the primitive's indices and the attributes it names (POSITION,
//! TEXCOORD_0 by Draco attribute id), decoded by the `draco-core` crate. Morph targets stay
//! plain accessors on the same vertices: the extension requires that the decoded points keep
//! the order the targets use.

use super::accessor::Buffers;
use super::bad;
use crate::error::InputError;

/// The extension's name.
pub(crate) const EXTENSION: &str = "KHR_draco_mesh_compression";

/// The accessors whose data a Draco bitstream holds (the attributes and indices of the
/// primitives with the extension): they have no buffer view of their own.
pub(crate) fn accessors(root: &gltf::json::Root) -> Vec<usize> {
    let mut out = Vec::new();
    for prim in root.meshes.iter().flat_map(|m| &m.primitives) {
        if prim.extensions.as_ref().is_some_and(|e| e.others.contains_key(EXTENSION)) {
            out.extend(prim.attributes.values().map(|a| a.value()));
            out.extend(prim.indices.map(|i| i.value()));
        }
    }
    out
}

/// A primitive's geometry as Draco decoded it.
pub(crate) struct Decoded {
    pub positions: Vec<[f32; 3]>,
    pub uv: Option<Vec<[f32; 2]>>,
    pub faces: Vec<[u32; 3]>,
}

/// The primitive's Draco geometry, or `None` for a primitive without the extension.
pub(crate) fn decode(doc: &gltf::Document, prim: &gltf::Primitive, buffers: &Buffers, where_: &str) -> Result<Option<Decoded>, InputError> {
    let Some(ext) = prim.extension_value(EXTENSION) else { return Ok(None) };
    let what = format!("{where_} {EXTENSION}");
    let view = ext
        .get("bufferView")
        .and_then(|v| v.as_u64())
        .and_then(|i| doc.views().nth(i as usize))
        .ok_or_else(|| bad(format!("{what}: no valid bufferView")))?;
    let id = |name: &str| ext.get("attributes").and_then(|a| a.get(name)).and_then(|v| v.as_u64()).map(|v| v as u32);
    let bytes = buffers.view(&view, &what)?;
    let mut mesh = draco_core::mesh::Mesh::new();
    draco_core::mesh_decoder::MeshDecoder::new()
        .decode(&mut draco_core::decoder_buffer::DecoderBuffer::new(bytes), &mut mesh)
        .map_err(|e| bad(format!("{what}: the Draco data does not decode: {e:?}")))?;
    let n = mesh.num_points();
    let attribute = |name: &str, components: usize| -> Result<Option<Vec<f32>>, InputError> {
        let Some(id) = id(name) else { return Ok(None) };
        let a = mesh.attribute_by_unique_id(id).ok_or_else(|| bad(format!("{what}: {name} is Draco attribute {id}, which the data does not hold")))?;
        Ok(Some(a.read_f32s(n, components)))
    };
    let positions = attribute("POSITION", 3)?.ok_or_else(|| bad(format!("{what}: no POSITION attribute")))?;
    let positions: Vec<[f32; 3]> = positions.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let uv = attribute("TEXCOORD_0", 2)?.map(|v| v.chunks_exact(2).map(|c| [c[0], c[1]]).collect());
    let faces = mesh.faces().iter().map(|f| f.map(|p| p.0)).collect();
    Ok(Some(Decoded { positions, uv, faces }))
}
