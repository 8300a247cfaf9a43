//! A sequence as a binary glTF: frame 0 is the mesh, every later frame a morph target (its
//! displacement from frame 0), played by a weights animation with one key per frame.
//!
//! With the sequence's attributes: UVs as `TEXCOORD_0`, one primitive per material (sharing
//! the vertex accessors and targets), each with a material of that name (its colour and
//! diffuse texture from a `.mtl` material of that name, where the attributes hold one). glTF has UVs per
//! vertex only: per-corner UVs (OBJ) split the vertices where a vertex has several, the first
//! N vertices staying the sequence's own in order and the copies coming after them. Normals
//! (`NORMAL`, and per target the change of normal) are computed from each frame's positions:
//! area-weighted face normals summed at the vertices.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::io::{self, Write};
use std::path::Path;

use gltf::json;
use json::validation::{Checked::Valid, USize64};

use crate::io::mtl;
use crate::io::normals::vertex_normals;
use crate::attributes::{Attributes, UvOrigin, NONE};
use crate::sequence::Sequence;

/// Up to this many weight values (frames x targets) the weights track is dense; above, it is
/// a sparse accessor of one value per key (a dense one grows with the square of F).
const DENSE_WEIGHTS: usize = 1 << 22;

/// Writes `seq` as a `.glb` file, atomically (a complete file appears or nothing changes):
/// one mesh whose rest pose is frame 0, F - 1 morph targets (frame k minus frame 0) and, for
/// F > 1, an animation of the mesh's weights with frame k at time k / `fps` (30 fps when
/// `None`), linear between keys. Vertex order and triangles are the sequence's (module docs for
/// per-corner UVs). Positions come back as frame 0 + 1.0 x (frame k - frame 0) in f32, within
/// a few units in the last place of frame k.
///
/// # Errors
/// I/O errors naming the path; `InvalidInput` for a file over the 4 GiB a GLB can hold or a
/// non-positive `fps`.
///
/// ```
/// use dms_core::{io::gltf::write_glb, synth};
/// let seq = synth::twisting_cylinder(8, 6, 4);
/// let path = std::env::temp_dir().join(format!("dms-doc-write-{}.glb", std::process::id()));
/// write_glb(&path, &seq, Some(25.0)).unwrap();
/// let glb = gltf::Gltf::from_slice(&std::fs::read(&path).unwrap()).unwrap();
/// assert_eq!(glb.meshes().next().unwrap().primitives().next().unwrap().morph_targets().len(), 3);
/// # std::fs::remove_file(&path).unwrap();
/// ```
pub fn write_glb(path: &Path, seq: &Sequence, fps: Option<f64>) -> io::Result<()> {
    let (root, bin) = document(seq, fps, path)?;
    let mut text = json::serialize::to_vec(&root).map_err(io::Error::other)?;
    while !text.len().is_multiple_of(4) {
        text.push(b' ');
    }
    let length = 12 + 8 + text.len() + 8 + bin.len();
    let length = u32::try_from(length)
        .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, format!("{length} bytes: more than a GLB file can hold (4 GiB)")))?;
    let glb = gltf::binary::Glb {
        header: gltf::binary::Header { magic: *b"glTF", version: 2, length },
        json: Cow::Owned(text),
        bin: Some(Cow::Owned(bin)),
    };
    super::super::atomic::write_file(path, |w| {
        let bytes = glb.to_vec().map_err(io::Error::other)?;
        w.write_all(&bytes)
    })
}

/// [`write_glb`]'s document as a `.gltf` text file: the same JSON, its buffer embedded as a
/// base64 `data:` URI (one file, a third larger than the `.glb`), written atomically.
///
/// # Errors
/// As [`write_glb`].
///
/// ```
/// use dms_core::{io::gltf::{write_gltf, GltfFrames}, synth, FrameSource};
/// let seq = synth::twisting_cylinder(8, 6, 4);
/// let path = std::env::temp_dir().join(format!("dms-doc-write-{}.gltf", std::process::id()));
/// write_gltf(&path, &seq, Some(25.0)).unwrap();
/// let back = GltfFrames::open(&path, &Default::default()).unwrap();
/// assert_eq!((back.frame_count(), back.frame_rate()), (4, Some(25.0)));
/// # std::fs::remove_file(&path).unwrap();
/// ```
pub fn write_gltf(path: &Path, seq: &Sequence, fps: Option<f64>) -> io::Result<()> {
    use base64::Engine as _;
    let (mut root, bin) = document(seq, fps, path)?;
    if let Some(b) = root.buffers.first_mut() {
        b.uri = Some(format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(&bin)));
    }
    let text = json::serialize::to_vec_pretty(&root).map_err(io::Error::other)?;
    super::super::atomic::write_file(path, |w| w.write_all(&text))
}

/// The glTF document of `seq` (module docs) and its binary buffer (buffer 0, without a URI), to
/// be written at `path` (where texture URIs start from).
fn document(seq: &Sequence, fps: Option<f64>, path: &Path) -> io::Result<(json::Root, Vec<u8>)> {
    let fps = fps.unwrap_or(super::DEFAULT_FPS);
    if !(fps.is_finite() && fps > 0.0) {
        return Err(io::Error::new(io::ErrorKind::InvalidInput, format!("frame rate {fps}: expected > 0")));
    }
    let f = seq.frame_count();
    let mut bin: Vec<u8> = Vec::new();
    let mut root = json::Root::default();
    root.asset.generator = Some(format!("dms {}", env!("CARGO_PKG_VERSION")));
    let buffer = json::Index::new(0);

    let view = |root: &mut json::Root, bin: &mut Vec<u8>, bytes: &[u8], target: Option<json::buffer::Target>| {
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        let offset = bin.len();
        bin.extend_from_slice(bytes);
        root.push(json::buffer::View {
            buffer,
            byte_length: USize64::from(bytes.len()),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: None,
            extensions: None,
            extras: Default::default(),
            name: None,
            target: target.map(Valid),
        })
    };
    use json::accessor::{ComponentType as C, Type as T};

    let split = Split::of(seq);
    let gather = |frame: &[[f32; 3]]| -> Vec<[f32; 3]> { split.source.iter().map(|&v| frame[v as usize]).collect() };
    let frame0 = gather(seq.frame(0));
    let normals0 = vertex_normals(&frame0, &split.faces);
    let nv = split.source.len();
    let v = view(&mut root, &mut bin, &f32_bytes(frame0.iter().flatten()), Some(json::buffer::Target::ArrayBuffer));
    let positions = root.push(with_bounds(accessor_template(Some(v), nv, C::F32, T::Vec3), bounds(&frame0)));
    let v = view(&mut root, &mut bin, &f32_bytes(normals0.iter().flatten()), Some(json::buffer::Target::ArrayBuffer));
    let normals = root.push(accessor_template(Some(v), nv, C::F32, T::Vec3));
    let mut attributes = BTreeMap::from([
        (Valid(json::mesh::Semantic::Positions), positions),
        (Valid(json::mesh::Semantic::Normals), normals),
    ]);
    if let Some(uv) = &split.uv {
        let v = view(&mut root, &mut bin, &f32_bytes(uv.iter().flatten()), Some(json::buffer::Target::ArrayBuffer));
        attributes.insert(Valid(json::mesh::Semantic::TexCoords(0)), root.push(accessor_template(Some(v), nv, C::F32, T::Vec2)));
    }

    let mut targets = Vec::with_capacity(f.saturating_sub(1));
    for k in 1..f {
        let frame = gather(seq.frame(k));
        let d: Vec<[f32; 3]> = frame.iter().zip(&frame0).map(|(p, q)| [p[0] - q[0], p[1] - q[1], p[2] - q[2]]).collect();
        let v = view(&mut root, &mut bin, &f32_bytes(d.iter().flatten()), Some(json::buffer::Target::ArrayBuffer));
        let a = root.push(with_bounds(accessor_template(Some(v), nv, C::F32, T::Vec3), bounds(&d)));
        let dn: Vec<[f32; 3]> =
            vertex_normals(&frame, &split.faces).iter().zip(&normals0).map(|(p, q)| [p[0] - q[0], p[1] - q[1], p[2] - q[2]]).collect();
        let v = view(&mut root, &mut bin, &f32_bytes(dn.iter().flatten()), Some(json::buffer::Target::ArrayBuffer));
        let n = root.push(accessor_template(Some(v), nv, C::F32, T::Vec3));
        targets.push(json::mesh::MorphTarget { positions: Some(a), normals: Some(n), tangents: None });
    }
    // One primitive per material (faces without one, or a file without materials: one more).
    let mut primitives = Vec::new();
    let mut textures = Textures::new(seq.attributes(), path);
    for (label, faces) in split.by_material(seq.attributes()) {
        let indices: Vec<u8> = faces.iter().flatten().flat_map(|i| i.to_le_bytes()).collect();
        let v = view(&mut root, &mut bin, &indices, Some(json::buffer::Target::ElementArrayBuffer));
        let indices = root.push(accessor_template(Some(v), 3 * faces.len(), C::U32, T::Scalar));
        let material = label.map(|name| {
            let m = textures.material(&mut root, name);
            root.push(m)
        });
        primitives.push(json::mesh::Primitive {
            attributes: attributes.clone(),
            extensions: None,
            extras: Default::default(),
            indices: Some(indices),
            material,
            mode: Valid(json::mesh::Mode::Triangles),
            targets: (!targets.is_empty()).then(|| targets.clone()),
        });
    }
    let mesh = root.push(json::Mesh {
        extensions: None,
        extras: Default::default(),
        name: Some("dms".into()),
        primitives,
        weights: (f > 1).then(|| vec![0.0; f - 1]),
    });
    let node = root.push(json::Node { mesh: Some(mesh), name: Some("dms".into()), ..Default::default() });
    let scene = root.push(json::Scene { extensions: None, extras: Default::default(), name: None, nodes: vec![node] });
    root.scene = Some(scene);

    if f > 1 {
        let times: Vec<f32> = (0..f).map(|k| (k as f64 / fps) as f32).collect();
        let v = view(&mut root, &mut bin, &f32_bytes(times.iter()), None);
        let input = root.push(json::Accessor {
            min: Some(json::Value::from(vec![0.0f32])),
            max: Some(json::Value::from(vec![times[f - 1]])),
            ..accessor_template(Some(v), f, C::F32, T::Scalar)
        });
        // Key k: weight 1 on target k - 1 (key 0: all zero).
        let count = f * (f - 1);
        let output = if count <= DENSE_WEIGHTS {
            let mut w = vec![0.0f32; count];
            for k in 1..f {
                w[k * (f - 1) + k - 1] = 1.0;
            }
            let v = view(&mut root, &mut bin, &f32_bytes(w.iter()), None);
            root.push(accessor_template(Some(v), count, C::F32, T::Scalar))
        } else {
            let idx: Vec<u8> = (1..f).flat_map(|k| ((k * (f - 1) + k - 1) as u32).to_le_bytes()).collect();
            let iv = view(&mut root, &mut bin, &idx, None);
            let vv = view(&mut root, &mut bin, &f32_bytes(std::iter::repeat_n(&1.0f32, f - 1)), None);
            root.push(json::Accessor {
                sparse: Some(json::accessor::sparse::Sparse {
                    count: USize64::from(f - 1),
                    indices: json::accessor::sparse::Indices {
                        buffer_view: iv,
                        byte_offset: USize64(0),
                        component_type: Valid(json::accessor::IndexComponentType(C::U32)),
                        extensions: None,
                        extras: Default::default(),
                    },
                    values: json::accessor::sparse::Values {
                        buffer_view: vv,
                        byte_offset: USize64(0),
                        extensions: None,
                        extras: Default::default(),
                    },
                    extensions: None,
                    extras: Default::default(),
                }),
                ..accessor_template(None, count, C::F32, T::Scalar)
            })
        };
        let sampler = json::animation::Sampler {
            extensions: None,
            extras: Default::default(),
            input,
            interpolation: Valid(json::animation::Interpolation::Linear),
            output,
        };
        let channel = json::animation::Channel {
            sampler: json::Index::new(0),
            target: json::animation::Target {
                extensions: None,
                extras: Default::default(),
                node,
                path: Valid(json::animation::Property::MorphTargetWeights),
            },
            extensions: None,
            extras: Default::default(),
        };
        root.push(json::Animation {
            extensions: None,
            extras: Default::default(),
            channels: vec![channel],
            name: Some("dms".into()),
            samplers: vec![sampler],
        });
    }
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    root.push(json::Buffer { byte_length: USize64::from(bin.len()), extensions: None, extras: Default::default(), name: None, uri: None });
    Ok((root, bin))
}

/// The glTF vertices of a sequence: each one's sequence vertex, its UV, and the triangles on
/// them (module docs).
struct Split {
    source: Vec<u32>,
    uv: Option<Vec<[f32; 2]>>,
    faces: Vec<[u32; 3]>,
}

impl Split {
    fn of(seq: &Sequence) -> Split {
        let faces = seq.faces();
        let attrs = seq.attributes();
        match attrs.and_then(|a| a.uv_vertices(seq.vertex_count(), faces)) {
            Some(v) => {
                // glTF's UV origin is the image's top-left: OBJ's UVs are turned over.
                let origin = attrs.map_or(UvOrigin::TopLeft, |a| a.uv_origin);
                let uv = v.uv.iter().map(|&uv| origin.convert(uv, UvOrigin::TopLeft)).collect();
                Split { source: v.source, uv: Some(uv), faces: v.faces }
            }
            None => Split { source: (0..seq.vertex_count() as u32).collect(), uv: None, faces: faces.to_vec() },
        }
    }

    /// The triangles grouped by material name, in the order of first use (`None`: no material).
    fn by_material<'a>(&self, attrs: Option<&'a Attributes>) -> Vec<(Option<&'a str>, Vec<[u32; 3]>)> {
        let Some(m) = attrs.and_then(|a| a.materials.as_ref()) else { return vec![(None, self.faces.clone())] };
        let mut groups: Vec<(u32, Vec<[u32; 3]>)> = Vec::new();
        for (t, f) in self.faces.iter().enumerate() {
            let l = m.faces.get(t).copied().unwrap_or(NONE);
            match groups.iter_mut().find(|(g, _)| *g == l) {
                Some((_, fs)) => fs.push(*f),
                None => groups.push((l, vec![*f])),
            }
        }
        groups.into_iter().map(|(l, fs)| (m.names.get(l as usize).map(String::as_str), fs)).collect()
    }
}

/// The glTF materials of a sequence's material names: named, not metallic (OBJ's materials
/// are not, and glTF's default is fully metallic), with the `Kd` colour and `map_Kd` texture of
/// the `.mtl` material of that name where the attributes hold one (an image by URI, relative
/// to the file written, each image and texture once).
struct Textures {
    mtl: Vec<mtl::Material>,
    /// The written file's absolute folder, where image URIs start.
    dir: Option<std::path::PathBuf>,
    /// Texture index of each URI pushed.
    pushed: Vec<(String, json::Index<json::Texture>)>,
}

impl Textures {
    fn new(attrs: Option<&Attributes>, path: &Path) -> Textures {
        let mtl = attrs.iter().flat_map(|a| &a.material_libraries).filter_map(|l| l.text.as_deref()).flat_map(mtl::materials).collect();
        Textures { mtl, dir: mtl::absolute_folder(path).ok(), pushed: Vec::new() }
    }

    fn material(&mut self, root: &mut json::Root, name: &str) -> json::Material {
        let mut pbr = json::material::PbrMetallicRoughness { metallic_factor: json::material::StrengthFactor(0.0), ..Default::default() };
        if let Some(m) = self.mtl.iter().find(|m| m.name == name) {
            if let Some([r, g, b]) = m.diffuse {
                pbr.base_color_factor = json::material::PbrBaseColorFactor([r.clamp(0.0, 1.0), g.clamp(0.0, 1.0), b.clamp(0.0, 1.0), 1.0]);
            }
            if let Some(uri) = m.diffuse_texture.as_deref().map(|p| self.uri(p)) {
                let index = match self.pushed.iter().find(|(u, _)| *u == uri) {
                    Some(&(_, i)) => i,
                    None => {
                        let source = root.push(json::Image { buffer_view: None, mime_type: None, name: None, uri: Some(uri.clone()), extensions: None, extras: Default::default() });
                        let t = root.push(json::Texture { name: None, sampler: None, source, extensions: None, extras: Default::default() });
                        self.pushed.push((uri, t));
                        t
                    }
                };
                pbr.base_color_texture = Some(json::texture::Info { index, tex_coord: 0, extensions: None, extras: Default::default() });
            }
        }
        json::Material { name: Some(name.to_string()), pbr_metallic_roughness: pbr, ..Default::default() }
    }

    /// A texture path as a URI: an absolute path made relative to the written file's folder,
    /// `/` between folders, and every byte but RFC 3986's unreserved ones and `/`
    /// percent-encoded.
    fn uri(&self, path: &str) -> String {
        let text = self.dir.as_deref().and_then(|dir| mtl::relative_to(path, dir)).unwrap_or_else(|| path.to_string());
        let mut out = String::new();
        for b in text.bytes() {
            match b {
                b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'.' | b'_' | b'~' | b'/' => out.push(b as char),
                b => out.push_str(&format!("%{b:02X}")),
            }
        }
        out
    }
}

fn accessor_template(
    view: Option<json::Index<json::buffer::View>>,
    count: usize,
    component: json::accessor::ComponentType,
    ty: json::accessor::Type,
) -> json::Accessor {
    json::Accessor {
        buffer_view: view,
        byte_offset: view.map(|_| USize64(0)),
        count: USize64::from(count),
        component_type: Valid(json::accessor::GenericComponentType(component)),
        extensions: None,
        extras: Default::default(),
        type_: Valid(ty),
        min: None,
        max: None,
        name: None,
        normalized: false,
        sparse: None,
    }
}

fn with_bounds(a: json::Accessor, (lo, hi): ([f32; 3], [f32; 3])) -> json::Accessor {
    json::Accessor { min: Some(json::Value::from(lo.to_vec())), max: Some(json::Value::from(hi.to_vec())), ..a }
}

fn f32_bytes<'a>(values: impl Iterator<Item = &'a f32>) -> Vec<u8> {
    values.flat_map(|v| v.to_le_bytes()).collect()
}

fn bounds(points: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
    let mut b = crate::sequence::Bounds::default();
    b.add(points);
    b.corners()
}
