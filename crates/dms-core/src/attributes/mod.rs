//! Face attributes carried beside the connectivity: texture coordinates, face labels (OBJ's
//! `usemtl` materials and `g` groups) and OBJ's `mtllib` lines with their files' text, coded
//! losslessly in the base layer's ATTR section (format 2.5, `docs/format.md`).
//!
//! # Alignment
//! An [`Attributes`] belongs to a triangle list: `faces[t]` has labels `materials.faces[t]` and
//! UV corners `corners[t]` (corner `j` of triangle `t` is `faces[t][j]`). The encoder is given
//! the input's validated triangles; the decoder returns attributes aligned with the triangles
//! the connectivity decoder returns, which come in another order and may be rotated
//! (`connectivity` module docs). So every triangle keeps its own UVs and labels, corner by
//! corner, and an OBJ written from the decoded file maps its texture as the input did.
//!
//!
//! The ATTR payload's coding is `code.rs`.

use crate::error::FormatError;
use std::collections::HashMap;

mod code;
pub(crate) use code::{decode, encode};

/// "No UV" for a corner, "no label" for a face (faces before the first `usemtl` or `g`).
pub const NONE: u32 = u32::MAX;

/// Texture coordinates, face labels and material libraries of a mesh (module docs).
///
/// ```
/// use dms_core::attributes::{Attributes, Labels, TexCoords};
/// let faces = [[0, 1, 2], [0, 2, 3]];
/// let a = Attributes {
///     uv: Some(TexCoords::PerVertex(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])),
///     materials: Some(Labels { names: vec!["skin".into()], faces: vec![0, 0] }),
///     ..Attributes::default()
/// };
/// assert!(a.check(4, &faces).is_ok());
/// ```
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Attributes {
    /// Texture coordinates, where the mesh has them.
    pub uv: Option<TexCoords>,
    /// Where UV (0, 0) is on the image: OBJ's and USD's bottom-left, or glTF's top-left. Kept
    /// as the input has it, so that a file goes back to its own format bit for bit; writers
    /// of the other convention convert (v to 1 - v).
    pub uv_origin: UvOrigin,
    /// OBJ `usemtl` (glTF: the primitive's material).
    pub materials: Option<Labels>,
    /// OBJ `g`.
    pub groups: Option<Labels>,
    /// OBJ `mtllib` lines, in the order written, with the `.mtl` files' text where the reader
    /// found them.
    pub material_libraries: Vec<MaterialLibrary>,
}

/// An OBJ `mtllib` line and the material file it names.
///
/// ```
/// use dms_core::attributes::MaterialLibrary;
/// let lib = MaterialLibrary::named("grid.mtl");
/// assert_eq!((lib.name.as_str(), lib.text), ("grid.mtl", None));
/// ```
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MaterialLibrary {
    /// As written after `mtllib`.
    pub name: String,
    /// The file's text, where the reader found it (a UTF-8 file of at most [`MAX_LIBRARY`]
    /// bytes). Its texture paths are absolute in memory where the file system gave them
    /// ([`crate::io::mtl`]) and relative to the `.dms` file inside one, as glTF's URIs are
    /// relative to their `.gltf`: a decoded OBJ finds its textures as the input did.
    pub text: Option<String>,
}

impl MaterialLibrary {
    /// A library known by name only.
    pub fn named(name: impl Into<String>) -> MaterialLibrary {
        MaterialLibrary { name: name.into(), text: None }
    }
}

/// Where UV (0, 0) is on the texture image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum UvOrigin {
    /// OBJ, USD, Blender, three.js's default (`flipY`).
    #[default]
    BottomLeft,
    /// glTF.
    TopLeft,
}

impl UvOrigin {
    /// `uv` with its origin moved from `self` to `to` (v to 1 - v when they differ).
    ///
    /// ```
    /// use dms_core::attributes::UvOrigin;
    /// assert_eq!(UvOrigin::TopLeft.convert([0.25, 0.25], UvOrigin::BottomLeft), [0.25, 0.75]);
    /// assert_eq!(UvOrigin::TopLeft.convert([0.25, 0.25], UvOrigin::TopLeft), [0.25, 0.25]);
    /// ```
    pub fn convert(self, uv: [f32; 2], to: UvOrigin) -> [f32; 2] {
        if self == to { uv } else { [uv[0], 1.0 - uv[1]] }
    }
}

/// Texture coordinates, as the input has them.
#[derive(Debug, Clone, PartialEq)]
pub enum TexCoords {
    /// One UV per vertex (glTF's `TEXCOORD_0`: vertices are split at seams).
    PerVertex(Vec<[f32; 2]>),
    /// A list of UVs and, per triangle corner, an index into it or [`NONE`] (OBJ's `vt` lines
    /// and `f v/vt` corners).
    PerCorner {
        /// The UVs the corners refer to.
        values: Vec<[f32; 2]>,
        /// Per triangle, the index into `values` of each corner's UV, or [`NONE`].
        corners: Vec<[u32; 3]>,
    },
}

/// One name per face, from a list of names.
#[derive(Debug, Clone, PartialEq)]
pub struct Labels {
    /// The names (materials or groups) that `faces` refers to.
    pub names: Vec<String>,
    /// Per triangle, an index into `names`, or [`NONE`].
    pub faces: Vec<u32>,
}

/// A mesh's vertices with one UV each ([`Attributes::uv_vertices`]).
#[derive(Debug, Clone, PartialEq)]
pub struct UvVertices {
    /// The sequence vertex of each vertex here: the first N are `0..N`, the copies follow.
    pub source: Vec<u32>,
    /// The UV of each vertex here.
    pub uv: Vec<[f32; 2]>,
    /// The triangles on these vertices, in the order of the triangles given.
    pub faces: Vec<[u32; 3]>,
}

/// Longest name or library kept (bytes); the reader refuses longer ones.
pub const MAX_NAME: usize = u16::MAX as usize;

/// Longest `.mtl` text kept (bytes): material files are a few hundred bytes, and the text goes
/// in the base layer, which every client fetches first.
pub const MAX_LIBRARY: usize = 1 << 20;

impl Attributes {
    /// True if there is nothing to store (then a file has no ATTR section).
    pub fn is_empty(&self) -> bool {
        self.uv.is_none() && self.materials.is_none() && self.groups.is_none() && self.material_libraries.is_empty()
    }

    /// Checks that the attributes fit `n` vertices and `faces`: lengths, indices, names.
    ///
    /// # Errors
    /// What does not fit, in words.
    pub fn check(&self, n: usize, faces: &[[u32; 3]]) -> Result<(), String> {
        match &self.uv {
            Some(TexCoords::PerVertex(v)) if v.len() != n => return Err(format!("{} UVs for {n} vertices", v.len())),
            Some(TexCoords::PerCorner { values, corners }) => {
                if corners.len() != faces.len() {
                    return Err(format!("UV corners for {} triangles, the mesh has {}", corners.len(), faces.len()));
                }
                if let Some((t, c)) = corners.iter().enumerate().find_map(|(t, c)| {
                    c.iter().find(|&&i| i != NONE && i as usize >= values.len()).map(|&i| (t, i))
                }) {
                    return Err(format!("triangle {t} uses UV {c} of {}", values.len()));
                }
            }
            _ => {}
        }
        if let Some(TexCoords::PerVertex(values) | TexCoords::PerCorner { values, .. }) = &self.uv {
            if let Some(i) = values.iter().position(|v| !v.iter().all(|x| x.is_finite())) {
                return Err(format!("UV {i} is not finite"));
            }
        }
        for (what, l) in [("material", &self.materials), ("group", &self.groups)] {
            let Some(l) = l else { continue };
            if l.faces.len() != faces.len() {
                return Err(format!("{what}s for {} triangles, the mesh has {}", l.faces.len(), faces.len()));
            }
            if let Some(t) = l.faces.iter().position(|&i| i != NONE && i as usize >= l.names.len()) {
                return Err(format!("triangle {t} has {what} {} of {}", l.faces[t], l.names.len()));
            }
        }
        let libraries = self.material_libraries.iter().map(|l| &l.name);
        let names = self.materials.iter().chain(&self.groups).flat_map(|l| &l.names).chain(libraries);
        if let Some(s) = names.into_iter().find(|s| s.len() > MAX_NAME || s.contains('\n')) {
            return Err(format!("name of {} bytes (at most {MAX_NAME}, one line)", s.len()));
        }
        if let Some(l) = self.material_libraries.iter().find(|l| l.text.as_ref().is_some_and(|t| t.len() > MAX_LIBRARY)) {
            return Err(format!("material library {} is over {MAX_LIBRARY} bytes", l.name));
        }
        Ok(())
    }

    /// These attributes with every material library's text replaced by `f(text)`: how
    /// [`crate::io::mtl`]'s path rebasing is applied.
    ///
    /// ```
    /// use dms_core::attributes::{Attributes, MaterialLibrary};
    /// let a = Attributes {
    ///     material_libraries: vec![MaterialLibrary { name: "m.mtl".into(), text: Some("newmtl a\n".into()) }],
    ///     ..Attributes::default()
    /// };
    /// let b = a.with_library_texts(|t| t.to_uppercase());
    /// assert_eq!(b.material_libraries[0].text.as_deref(), Some("NEWMTL A\n"));
    /// ```
    pub fn with_library_texts(&self, mut f: impl FnMut(&str) -> String) -> Attributes {
        let mut a = self.clone();
        for l in &mut a.material_libraries {
            l.text = l.text.as_deref().map(&mut f);
        }
        a
    }

    /// The attributes of the triangles `kept` (indices into the triangle list these belong to,
    /// in order): what validation's cleanup leaves ([`crate::Sequence::new`]).
    pub fn retain(&self, kept: &[usize]) -> Attributes {
        let pick = |v: &[u32]| kept.iter().map(|&t| v.get(t).copied().unwrap_or(NONE)).collect();
        let labels = |l: &Option<Labels>| l.as_ref().map(|l| Labels { names: l.names.clone(), faces: pick(&l.faces) });
        Attributes {
            uv_origin: self.uv_origin,
            uv: self.uv.as_ref().map(|uv| match uv {
                TexCoords::PerVertex(v) => TexCoords::PerVertex(v.clone()),
                TexCoords::PerCorner { values, corners } => TexCoords::PerCorner {
                    values: values.clone(),
                    corners: kept.iter().map(|&t| corners.get(t).copied().unwrap_or([NONE; 3])).collect(),
                },
            }),
            materials: labels(&self.materials),
            groups: labels(&self.groups),
            material_libraries: self.material_libraries.clone(),
        }
    }

    /// The UVs one per vertex, for consumers that have no other kind (glTF, WebGL): per-vertex
    /// UVs as they are; per-corner UVs by splitting each vertex that has several, vertex `v`
    /// keeping index `v` with the first UV a corner gives it (in `faces` order) and the copies
    /// numbered from N on. `None` without UVs. A corner without a UV gets (0, 0).
    ///
    /// ```
    /// use dms_core::attributes::{Attributes, TexCoords};
    /// // Two triangles on an edge (1, 2) whose right one has its own UV at vertex 2.
    /// let faces = [[0, 1, 2], [1, 3, 2]];
    /// let uv = TexCoords::PerCorner { values: vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [0.5, 1.0]], corners: vec![[0, 1, 2], [1, 3, 4]] };
    /// let a = Attributes { uv: Some(uv), ..Attributes::default() };
    /// let v = a.uv_vertices(4, &faces).unwrap();
    /// assert_eq!(v.source, [0, 1, 2, 3, 2]);
    /// assert_eq!(v.faces, [[0, 1, 2], [1, 3, 4]]);
    /// assert_eq!(v.uv[4], [0.5, 1.0]);
    /// ```
    pub fn uv_vertices(&self, n: usize, faces: &[[u32; 3]]) -> Option<UvVertices> {
        let identity = || (0..n as u32).collect();
        match self.uv.as_ref()? {
            TexCoords::PerVertex(uv) => Some(UvVertices { source: identity(), uv: uv.clone(), faces: faces.to_vec() }),
            TexCoords::PerCorner { values, corners } => {
                let mut first = vec![NONE; n];
                let mut copies = HashMap::new();
                let mut source: Vec<u32> = identity();
                let uv_of = |id: u32| values.get(id as usize).copied().unwrap_or([0.0; 2]);
                let mut uv: Vec<[f32; 2]> = vec![[0.0; 2]; n];
                let faces = faces
                    .iter()
                    .zip(corners)
                    .map(|(f, c)| {
                        std::array::from_fn(|j| {
                            let (v, id) = (f[j], c[j]);
                            let Some(slot) = first.get_mut(v as usize) else { return v };
                            if *slot == NONE || *slot == id {
                                *slot = id;
                                uv[v as usize] = uv_of(id);
                                return v;
                            }
                            *copies.entry((v, id)).or_insert_with(|| {
                                source.push(v);
                                uv.push(uv_of(id));
                                source.len() as u32 - 1
                            })
                        })
                    })
                    .collect();
                Some(UvVertices { source, uv, faces })
            }
        }
    }

    /// The UV values (per vertex, or the list corners index).
    fn values(&self) -> &[[f32; 2]] {
        match &self.uv {
            Some(TexCoords::PerVertex(v) | TexCoords::PerCorner { values: v, .. }) => v,
            None => &[],
        }
    }
}

/// The attributes a file's base layer holds, aligned with its decoded triangles (for tools
/// that inspect a file; decoders have [`crate::ProgressiveDecoder::attributes`]).
///
/// # Errors
/// The connectivity's or the ATTR section's [`FormatError`].
///
/// ```
/// use dms_core::{attributes, container, synth, EncoderConfig, Limits};
/// let file = dms_core::encode(&synth::twisting_cylinder(8, 6, 4), &EncoderConfig::default()).unwrap();
/// let (_, base) = container::parse_head(&file, &Limits::default()).unwrap();
/// assert_eq!(attributes::of_base(&base).unwrap(), None);
/// ```
pub fn of_base(base: &crate::container::BaseLayer) -> Result<Option<Attributes>, FormatError> {
    if base.attributes.is_empty() {
        return Ok(None);
    }
    let h = &base.header;
    let faces = crate::connectivity::decode(&base.connectivity, h.vertices as usize, h.triangles as usize)?;
    decode(&base.attributes, h.vertices as usize, &faces, crate::container::PREAMBLE_LEN as u64).map(Some)
}

impl std::fmt::Display for Attributes {
    /// One line: `796 UVs per vertex; materials "a", "b"; groups "g"; mtllib grid.mtl (412 bytes)`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut parts = Vec::new();
        let origin = if self.uv_origin == UvOrigin::TopLeft { " (origin top-left)" } else { "" };
        match &self.uv {
            Some(TexCoords::PerVertex(v)) => parts.push(format!("{} UVs per vertex{origin}", v.len())),
            Some(TexCoords::PerCorner { values, .. }) => parts.push(format!("{} UVs per corner{origin}", values.len())),
            None => {}
        }
        let list = |names: &[String]| {
            let shown: Vec<String> = names.iter().take(4).map(|n| format!("{n:?}")).collect();
            let more = if names.len() > 4 { format!(" and {} more", names.len() - 4) } else { String::new() };
            format!("{}{more}", shown.join(", "))
        };
        for (what, l) in [("materials", &self.materials), ("groups", &self.groups)] {
            if let Some(l) = l {
                parts.push(format!("{what} {}", list(&l.names)));
            }
        }
        for lib in &self.material_libraries {
            let stored = lib.text.as_ref().map_or(" (name only)".to_string(), |t| format!(" ({} bytes)", t.len()));
            parts.push(format!("mtllib {}{stored}", lib.name));
        }
        write!(f, "{}", if parts.is_empty() { "none".to_string() } else { parts.join("; ") })
    }
}

