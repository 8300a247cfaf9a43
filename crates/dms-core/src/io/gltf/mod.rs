//! glTF 2.0 (`.gltf` with its buffers, `.glb`): morph-target and skinned animations in
//! ([`GltfFrames`]), decoded sequences out ([`write_glb`]).
//!
//! # Reading
//! One primitive of one mesh, animated by one animation, becomes a sequence with that
//! primitive's vertices in the primitive's order (vertices split at UV seams stay split, so the
//! decoded frames map back onto the original primitive) and its triangles. A frame at time t is
//! what a glTF viewer draws at t: the node transforms of the scene at t (translation, rotation,
//! scale channels; `STEP`, `LINEAR` with slerp for rotations, `CUBICSPLINE`), the morph weights
//! at t applied to the targets' position displacements, then, for a skinned mesh, linear blend
//! skinning with the joints' world transforms and inverse bind matrices (the mesh node's own
//! transform is ignored, as the specification says); an unskinned mesh is placed by its node's
//! world transform.
//!
//! Which frames: without a rate, one frame at every keyframe time of the animation when the
//! keyframes are evenly spaced (the frame rate is then their spacing), else frames resampled at
//! 30 fps; with [`GltfOptions::fps`], frames at `start + k / fps` up to the animation's end.
//! A file without animations gives its rest pose as one frame.
//!
//! Selection ([`GltfOptions`]): `mesh` and `animation` by name or index; without them the file
//! must have one of each (or no animation). A choice that matches nothing, or a file with more
//! than one and no choice, is an error that lists what the file has.
//!
//! # Untrusted input
//! The document is parsed and validated by the `gltf` crate (every index in range, enums
//! known); accessors are read here, not with the crate's readers, because those trust the
//! counts (`count - 1` and `offset + stride * count` unchecked): every accessor's extent is
//! checked against its buffer view and buffer, every sparse index against the count, every
//! joint index against the skin, and the frame count against [`MAX_FRAMES`] before anything is
//! allocated for frames. Frames are evaluated when they are read, so memory holds the
//! primitive, its targets and the animation's keyframes, not F frames.
//!
//! Draco-compressed primitives (`KHR_draco_mesh_compression`) are decoded (`draco.rs`). Not
//! read: other required extensions (refused by the `gltf` crate's validation).

mod accessor;
mod anim;
mod draco;
mod write;

use std::borrow::Cow;
use std::ops::Range;
use std::path::{Path, PathBuf};

use crate::attributes::{Attributes, Labels, TexCoords, UvOrigin};
use crate::error::{InputError, InputErrorKind};
use crate::sequence::{Cleanup, Sequence};
use crate::source::FrameSource;

use accessor::{read_accessor, Buffers};
use anim::{Animation, Scene};

pub use write::{write_glb, write_gltf};

/// The most frames a glTF animation may be sampled into (about 9 hours at 30 fps).
///
/// ```
/// assert_eq!(dms_core::io::gltf::MAX_FRAMES, 1_048_576);
/// ```
pub const MAX_FRAMES: usize = 1 << 20;

/// The rate at which an animation whose keyframes are not evenly spaced is resampled, and at
/// which [`write_glb`] times frames when the sequence has no rate.
///
/// ```
/// assert_eq!(dms_core::io::gltf::DEFAULT_FPS, 30.0);
/// ```
pub const DEFAULT_FPS: f64 = 30.0;

/// What to read from a glTF file: see the module docs.
///
/// ```
/// use dms_core::io::gltf::GltfOptions;
/// // The mesh named "Horse", its primitive 0, animation 2, resampled at 30 fps.
/// let o = GltfOptions { mesh: Some("Horse".into()), primitive: Some(0), animation: Some("2".into()), fps: Some(30.0) };
/// assert_ne!(o, GltfOptions::default());
/// ```
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GltfOptions {
    /// The mesh, by name or index (`--mesh`); `None`: the file's only mesh.
    pub mesh: Option<String>,
    /// The primitive of the mesh, by index (`--primitive`); `None`: the mesh's only primitive.
    pub primitive: Option<usize>,
    /// The animation, by name or index (`--animation`); `None`: the file's only animation.
    pub animation: Option<String>,
    /// Resample at this rate (frames per second) instead of taking the keyframes.
    pub fps: Option<f64>,
}

/// A glTF animation of one primitive, evaluated frame by frame when read ([`FrameSource`]).
///
/// ```
/// use dms_core::{io::gltf::{GltfFrames, GltfOptions}, synth, FrameSource};
/// let seq = synth::twisting_cylinder(8, 6, 10);
/// let dir = std::env::temp_dir().join(format!("dms-doc-gltf-{}", std::process::id()));
/// let path = dir.join("cylinder.glb");
/// dms_core::io::gltf::write_glb(&path, &seq, Some(24.0)).unwrap();
/// let src = GltfFrames::open(&path, &GltfOptions::default()).unwrap();
/// assert_eq!((src.vertex_count(), src.frame_count(), src.frame_rate()), (48, 10, Some(24.0)));
/// assert_eq!(src.faces(), seq.faces());
/// assert_eq!(src.description(), "mesh 0 \"dms\" primitive 0, animation 0 \"dms\"");
/// assert_eq!(src.times()[1], (1.0f64 / 24.0) as f32 as f64);
/// # std::fs::remove_dir_all(&dir).unwrap();
/// ```
pub struct GltfFrames {
    path: PathBuf,
    faces: Vec<[u32; 3]>,
    cleanup: Cleanup,
    /// `TEXCOORD_0` and the primitive's material name.
    attributes: Option<Attributes>,
    base: Vec<[f32; 3]>,
    targets: Vec<Vec<[f32; 3]>>,
    skin: Option<anim::Skin>,
    scene: Scene,
    animation: Option<Animation>,
    mesh_node: Option<usize>,
    times: Vec<f64>,
    fps: Option<f64>,
    /// What was chosen, for messages: `mesh 0 "Horse", primitive 0, animation 0 "gallop"`.
    description: String,
}

impl GltfFrames {
    /// Opens `path` (`.gltf` or `.glb`) and prepares the chosen mesh and animation.
    ///
    /// # Errors
    /// [`InputError`] naming the file: not glTF, invalid, a buffer missing or short, an
    /// accessor out of its buffer, no such mesh, primitive or animation (with the list of what
    /// the file has), a primitive that is not triangles, Draco data that does not decode, a
    /// required extension other than Draco, a bad keyframe
    /// track (named by animation and channel), or more than [`MAX_FRAMES`] frames.
    pub fn open(path: &Path, opts: &GltfOptions) -> Result<GltfFrames, InputError> {
        Self::open_inner(path, opts).map_err(|e| if e.location.file.is_none() { e.in_file(path) } else { e })
    }

    fn open_inner(path: &Path, opts: &GltfOptions) -> Result<GltfFrames, InputError> {
        let bytes = std::fs::read(path).map_err(|e| InputError::new(InputErrorKind::Io(e)).in_file(path))?;
        let (document, blob) = parse(&bytes)?;
        let doc = &document;
        let buffers = Buffers::load(doc, blob.as_deref(), path.parent().unwrap_or(Path::new("")))?;

        let mesh = choose(doc.meshes(), "mesh", opts.mesh.as_deref(), |m| m.name(), |m| describe_mesh(m))?;
        let prims: Vec<_> = mesh.primitives().collect();
        // Primitives on the same vertices (one per material, as exporters and `write_glb`
        // write them) are one mesh: their triangles are read together.
        let shared = |p: &gltf::Primitive| {
            let acc = |s: gltf::Semantic| p.get(&s).map(|a| a.index());
            let targets: Vec<_> = p.morph_targets().map(|t| t.positions().map(|a| a.index())).collect();
            (acc(gltf::Semantic::Positions), acc(gltf::Semantic::TexCoords(0)), targets, p.mode())
        };
        let chosen: Vec<&gltf::Primitive> = match opts.primitive {
            Some(k) => vec![prims.get(k).ok_or_else(|| {
                bad(format!("mesh {} has no primitive {k}; it has {}", mesh_label(&mesh), list_primitives(&prims)))
            })?],
            None if prims.iter().all(|p| shared(p) == shared(&prims[0])) => prims.iter().collect(),
            None => {
                return Err(bad(format!(
                    "mesh {} has {} primitives on different vertices; choose one with --primitive: {}",
                    mesh_label(&mesh),
                    prims.len(),
                    list_primitives(&prims)
                )))
            }
        };
        let prim = chosen[0];
        let where_ = match chosen.len() {
            1 => format!("mesh {} primitive {}", mesh_label(&mesh), prim.index()),
            k => format!("mesh {} primitives 0-{}", mesh_label(&mesh), k - 1),
        };
        if prim.mode() != gltf::mesh::Mode::Triangles {
            return Err(bad(format!("{where_} draws {:?}, not triangles", prim.mode())));
        }
        let mut draco = draco::decode(doc, prim, &buffers, &where_)?;
        if draco.is_some() && chosen.len() > 1 {
            return Err(bad(format!("{where_}: Draco-compressed primitives are read one at a time; choose one with --primitive")));
        }
        let base = match &mut draco {
            Some(d) => std::mem::take(&mut d.positions),
            None => {
                let pos = prim.get(&gltf::Semantic::Positions).ok_or_else(|| bad(format!("{where_} has no POSITION")))?;
                vec3s(&read_accessor(&pos, &buffers, &format!("{where_} POSITION"))?, &where_)?
            }
        };
        let n = base.len();
        let mut faces: Vec<[u32; 3]> = Vec::new();
        let mut face_counts = Vec::with_capacity(chosen.len());
        for p in &chosen {
            let at = faces.len();
            match (&mut draco, p.indices()) {
                (Some(d), _) => faces.append(&mut d.faces),
                (None, indices) => match indices {
                Some(acc) => {
                    let (_, idx) = read_accessor(&acc, &buffers, &format!("{where_} indices"))?;
                    if idx.len() % 3 != 0 {
                        return Err(bad(format!("{where_}: {} indices is not a whole number of triangles", idx.len())));
                    }
                    faces.extend(idx.chunks_exact(3).map(|t| [t[0] as u32, t[1] as u32, t[2] as u32]));
                }
                None if n % 3 == 0 => faces.extend((0..n as u32 / 3).map(|t| [3 * t, 3 * t + 1, 3 * t + 2])),
                None => return Err(bad(format!("{where_}: no indices and {n} vertices, not a whole number of triangles"))),
                },
            }
            face_counts.push(faces.len() - at);
        }
        let draco_uv = draco.and_then(|d| d.uv);
        let attributes = primitive_attributes(&chosen, &face_counts, &buffers, &where_, n, draco_uv)?;
        let seq = Sequence::with_face_attributes(n, faces, base.clone(), attributes)?;
        let (faces, cleanup, attributes) = (seq.faces().to_vec(), seq.cleanup(), seq.attributes().cloned());

        let mut targets = Vec::new();
        for (t, target) in prim.morph_targets().enumerate() {
            targets.push(match target.positions() {
                Some(acc) => {
                    let what = format!("{where_} morph target {t} POSITION");
                    let d = vec3s(&read_accessor(&acc, &buffers, &what)?, &what)?;
                    if d.len() != n {
                        return Err(bad(format!("{what}: {} displacements for {n} vertices", d.len())));
                    }
                    d
                }
                None => Vec::new(),
            });
        }

        let scene = Scene::load(doc, &buffers)?;
        let mesh_node = doc.nodes().find(|node| node.mesh().is_some_and(|m| m.index() == mesh.index()));
        let skin = match mesh_node.as_ref().and_then(|node| node.skin()) {
            Some(skin) => Some(anim::Skin::load(&skin, prim, &buffers, n, &where_)?),
            None => None,
        };
        let default_weights: Vec<f64> = mesh_node
            .as_ref()
            .and_then(|node| node.weights())
            .or_else(|| mesh.weights())
            .map(|w| w.iter().map(|&x| x as f64).collect())
            .unwrap_or_default();
        let scene = scene.with_weights(mesh_node.as_ref().map(|n| n.index()), default_weights, targets.len());

        let animation = if doc.animations().len() == 0 && opts.animation.is_none() {
            None
        } else {
            let a = choose(doc.animations(), "animation", opts.animation.as_deref(), |a| a.name(), |a| describe_animation(a))?;
            Some(Animation::load(&a, &buffers, targets.len())?)
        };
        let (times, fps) = match &animation {
            None => (vec![0.0], opts.fps),
            Some(a) => frame_times(&a.keys(), opts.fps)?,
        };
        if times.len().saturating_mul(n) > crate::config::Limits::default().max_positions as usize {
            return Err(bad(format!("{} frames of {n} vertices is more than dms holds", times.len())));
        }
        let description = format!(
            "{where_}{}",
            match (&animation, doc.animations().len()) {
                (Some(a), _) => format!(", animation {}", a.label),
                (None, _) => ", no animation (rest pose)".to_string(),
            }
        );
        Ok(GltfFrames {
            path: path.to_path_buf(),
            faces,
            cleanup,
            attributes,
            base,
            targets,
            skin,
            scene,
            animation,
            mesh_node: mesh_node.map(|n| n.index()),
            times,
            fps,
            description,
        })
    }

    /// What was read: mesh, primitive and animation, by index and name.
    pub fn description(&self) -> &str {
        &self.description
    }

    /// The time (seconds, the animation's clock) of every frame.
    pub fn times(&self) -> &[f64] {
        &self.times
    }

    /// The positions at time `t` (appended to `out`).
    fn evaluate(&self, t: f64, out: &mut Vec<[f32; 3]>) {
        let pose = self.scene.pose(self.animation.as_ref(), t);
        let weights = pose.weights();
        let start = out.len();
        out.extend_from_slice(&self.base);
        let frame = &mut out[start..];
        for (w, target) in weights.iter().zip(&self.targets) {
            if *w != 0.0 && !target.is_empty() {
                for (p, d) in frame.iter_mut().zip(target) {
                    for c in 0..3 {
                        p[c] = (p[c] as f64 + w * d[c] as f64) as f32;
                    }
                }
            }
        }
        match (&self.skin, self.mesh_node) {
            (Some(skin), _) => skin.apply(&pose, frame),
            (None, Some(node)) => anim::transform_points(&pose.world(node), frame),
            (None, None) => {}
        }
    }
}

impl FrameSource for GltfFrames {
    fn vertex_count(&self) -> usize {
        self.base.len()
    }
    fn frame_count(&self) -> usize {
        self.times.len()
    }
    fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }
    fn read(&self, frames: Range<usize>) -> Result<Cow<'_, [[f32; 3]]>, InputError> {
        crate::source::check_range(&frames, self.times.len()).map_err(|e| e.in_file(&self.path))?;
        let n = self.base.len();
        let mut out = Vec::with_capacity(frames.len() * n);
        for f in frames {
            let start = out.len();
            self.evaluate(self.times[f], &mut out);
            if let Some(v) = out[start..].iter().position(|p| !p.iter().all(|c| c.is_finite())) {
                return Err(InputError::new(InputErrorKind::NonFinite { vertex: v }).in_file(&self.path).at_frame(f));
            }
        }
        Ok(Cow::Owned(out))
    }
    fn cleanup(&self) -> Cleanup {
        self.cleanup
    }
    fn attributes(&self) -> Option<&Attributes> {
        self.attributes.as_ref()
    }
    fn frame_rate(&self) -> Option<f64> {
        self.fps
    }
}

/// The document, validated (with the accessors Draco holds and the Draco extension excused),
/// with the GLB's binary chunk.
fn parse(bytes: &[u8]) -> Result<(gltf::Document, Option<Vec<u8>>), InputError> {
    let raw = gltf::Gltf::from_slice_without_validation(bytes).map_err(|e| {
        bad(match e {
            gltf::Error::Binary(e) => format!("not a valid GLB file: {e:?}"),
            gltf::Error::Deserialize(e) => format!("not a glTF file: {e}"),
            e => format!("not a valid glTF file: {e}"),
        })
    })?;
    let root = raw.document.into_json();
    // gltf-json 1.4's validation indexes the accessors by a primitive's POSITION unchecked
    // (mesh.rs, primitive_validate_hook), and does not check animation channels' targets (whose
    // accessors in gltf then unwrap): check those here.
    for (a, anim) in root.animations.iter().enumerate() {
        for (c, ch) in anim.channels.iter().enumerate() {
            let valid_path = matches!(ch.target.path, gltf::json::validation::Checked::Valid(_));
            if ch.target.node.value() >= root.nodes.len() || !valid_path {
                return Err(bad(format!("invalid glTF: animations[{a}].channels[{c}].target: no such node, or an unknown path")));
            }
        }
    }
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            if let Some(a) = prim.attributes.get(&gltf::json::validation::Checked::Valid(gltf::Semantic::Positions)) {
                if a.value() >= root.accessors.len() {
                    return Err(bad(format!("invalid glTF: meshes[{m}].primitives[{p}] POSITION is accessor {}, the file has {}", a.value(), root.accessors.len())));
                }
            }
        }
    }
    // The gltf crate's validation, but for what Draco accounts for: the extension itself, which
    // it does not know, and the accessors whose data is in a primitive's Draco bitstream.
    let draco_data = draco::accessors(&root);
    let mut errors = Vec::new();
    gltf::json::validation::Validate::validate(&root, &root, gltf::json::Path::new, &mut |path, error| {
        let path = path().as_str().to_string();
        let drawn_by_draco = draco_data.iter().any(|k| path == format!("accessors[{k}].bufferView"))
            && matches!(error, gltf::json::validation::Error::Missing);
        let draco_required = root
            .extensions_required
            .iter()
            .enumerate()
            .any(|(i, x)| x == draco::EXTENSION && path.starts_with(&format!("extensionsRequired[{i}]")));
        if !(drawn_by_draco || draco_required) {
            errors.push(format!("{path}: {error}"));
        }
    });
    if !errors.is_empty() {
        return Err(bad(format!("invalid glTF: {}", errors.iter().take(5).cloned().collect::<Vec<_>>().join("; "))));
    }
    Ok((gltf::Document::from_json_without_validation(root), raw.blob))
}


/// The frame times and rate for keyframe times `keys` (sorted, deduplicated).
fn frame_times(keys: &[f64], fps: Option<f64>) -> Result<(Vec<f64>, Option<f64>), InputError> {
    let (first, last) = match (keys.first(), keys.last()) {
        (Some(&a), Some(&b)) => (a, b),
        _ => return Ok((vec![0.0], fps)),
    };
    let resample = |rate: f64| -> Result<(Vec<f64>, Option<f64>), InputError> {
        let count = ((last - first) * rate + 1e-6).floor() + 1.0;
        if !(count.is_finite() && count <= MAX_FRAMES as f64) {
            return Err(bad(format!(
                "the animation runs {:.3} s: at {rate} fps that is more than {MAX_FRAMES} frames",
                last - first
            )));
        }
        Ok(((0..count as usize).map(|k| first + k as f64 / rate).collect(), Some(rate)))
    };
    if let Some(rate) = fps {
        if !(rate.is_finite() && rate > 0.0) {
            return Err(bad(format!("--fps {rate}: expected a positive number of frames per second")));
        }
        return resample(rate);
    }
    if keys.len() == 1 {
        return Ok((keys.to_vec(), None));
    }
    let mean = (last - first) / (keys.len() - 1) as f64;
    let even = keys.windows(2).all(|w| ((w[1] - w[0]) - mean).abs() <= 1e-3 * mean);
    if !even {
        return resample(DEFAULT_FPS);
    }
    if keys.len() > MAX_FRAMES {
        return Err(bad(format!("{} keyframes, more than {MAX_FRAMES}", keys.len())));
    }
    // Keyframes stored as f32 seconds: 1 / 0.0416666679 is 23.99999..., say 24.
    let rate = 1.0 / mean;
    let rate = if (rate - rate.round()).abs() < 1e-3 { rate.round() } else { rate };
    Ok((keys.to_vec(), Some(rate)))
}

/// The item `choice` names (an index, or else a name), or the only one; errors list them all.
fn choose<'a, T>(
    items: impl ExactSizeIterator<Item = T>,
    kind: &str,
    choice: Option<&str>,
    name: impl Fn(&T) -> Option<&'a str>,
    describe: impl Fn(&T) -> String,
) -> Result<T, InputError> {
    let items: Vec<T> = items.collect();
    let list = || {
        if items.is_empty() {
            format!("the file has no {kind}")
        } else {
            format!("the file has: {}", items.iter().map(&describe).collect::<Vec<_>>().join("; "))
        }
    };
    let flag = format!("--{kind}");
    let found = match choice {
        Some(c) => {
            let by_index = c.parse::<usize>().ok().filter(|&k| k < items.len());
            let k = by_index.or_else(|| items.iter().position(|it| name(it) == Some(c)));
            match k {
                Some(k) => k,
                None => return Err(bad(format!("{flag} {c:?}: no {kind} of that name or index; {}", list()))),
            }
        }
        None if items.len() == 1 => 0,
        None if items.is_empty() => return Err(bad(list())),
        None => return Err(bad(format!("{} {kind}s: choose one with {flag} NAME or INDEX; {}", items.len(), list()))),
    };
    Ok(items.into_iter().nth(found).expect("index checked above"))
}

fn mesh_label(m: &gltf::Mesh) -> String {
    label(m.index(), m.name())
}

fn label(index: usize, name: Option<&str>) -> String {
    match name {
        Some(n) => format!("{index} {n:?}"),
        None => index.to_string(),
    }
}

fn describe_mesh(m: &gltf::Mesh) -> String {
    let prims: Vec<_> = m.primitives().collect();
    format!("mesh {} ({})", mesh_label(m), list_primitives(&prims))
}

fn list_primitives(prims: &[gltf::Primitive]) -> String {
    prims
        .iter()
        .map(|p| {
            let v = p.get(&gltf::Semantic::Positions).map_or(0, |a| a.count());
            format!("primitive {}: {v} vertices, {} morph targets", p.index(), p.morph_targets().len())
        })
        .collect::<Vec<_>>()
        .join(", ")
}

fn describe_animation(a: &gltf::Animation) -> String {
    let end = a
        .samplers()
        .filter_map(|s| s.input().max())
        .filter_map(|m| m.as_array().and_then(|v| v.first()).and_then(|v| v.as_f64()))
        .fold(0.0f64, f64::max);
    format!("animation {} ({} channels, {end:.3} s)", label(a.index(), a.name()), a.channels().count())
}

/// Flat triples as points.
/// The primitives' `TEXCOORD_0` (per vertex, shared by them) and their materials' names (or
/// `material N`), as attributes of their triangles (`faces[k]` of primitive k, in order;
/// before validation).
fn primitive_attributes(
    prims: &[&gltf::Primitive],
    faces: &[usize],
    buffers: &Buffers,
    where_: &str,
    n: usize,
    draco_uv: Option<Vec<[f32; 2]>>,
) -> Result<Attributes, InputError> {
    let uv = match prims.first().and_then(|p| p.get(&gltf::Semantic::TexCoords(0))) {
        _ if draco_uv.is_some() => draco_uv.map(TexCoords::PerVertex),
        Some(acc) => {
            let what = format!("{where_} TEXCOORD_0");
            let (dims, v) = read_accessor(&acc, buffers, &what)?;
            if dims != 2 || v.len() != 2 * n {
                return Err(bad(format!("{what}: {} values of {dims} components for {n} vertices", v.len() / dims.max(1))));
            }
            let uv: Vec<[f32; 2]> = v.chunks_exact(2).map(|c| [c[0] as f32, c[1] as f32]).collect();
            if let Some(i) = uv.iter().position(|c| !c.iter().all(|x| x.is_finite())) {
                return Err(bad(format!("{what}: element {i} is not finite")));
            }
            Some(TexCoords::PerVertex(uv))
        }
        None => None,
    };
    let materials = prims.iter().any(|p| p.material().index().is_some()).then(|| {
        let mut l = Labels { names: Vec::new(), faces: Vec::new() };
        for (p, &count) in prims.iter().zip(faces) {
            let m = p.material();
            let label = m.index().map_or(crate::attributes::NONE, |i| {
                let name = m.name().map_or_else(|| format!("material {i}"), str::to_string);
                match l.names.iter().position(|x| *x == name) {
                    Some(k) => k as u32,
                    None => {
                        l.names.push(name);
                        l.names.len() as u32 - 1
                    }
                }
            });
            l.faces.extend(std::iter::repeat_n(label, count));
        }
        l
    });
    Ok(Attributes { uv, materials, uv_origin: UvOrigin::TopLeft, ..Attributes::default() })
}

fn vec3s((dims, v): &(usize, Vec<f64>), what: &str) -> Result<Vec<[f32; 3]>, InputError> {
    if *dims != 3 {
        return Err(bad(format!("{what}: {dims} components per element, expected 3")));
    }
    Ok(v.chunks_exact(3).map(|c| [c[0] as f32, c[1] as f32, c[2] as f32]).collect())
}

fn bad(msg: String) -> InputError {
    InputError::new(InputErrorKind::Parse(msg))
}

#[cfg(test)]
mod tests;
