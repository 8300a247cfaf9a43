//! USD input (`.usda`, `.usdc`, `.usdz`, read by the `openusd` crate): a `UsdGeomMesh` whose
//! `points` are time-sampled, one frame per time sample in time order (a mesh without samples
//! is one frame), at the stage's `timeCodesPerSecond`. Polygons become fans, as OBJ's do;
//! `primvars:st` (face-varying, optionally indexed, or per vertex) becomes the UVs, whose
//! origin is USD's, the image's bottom-left; the mesh's face `GeomSubset`s of family
//! `materialBind` become its materials and those without a family its groups, named after the
//! subsets. The mesh is the file's only `Mesh` prim, or the one `--mesh` names (a prim path, a
//! name, or an index among them); a choice that matches nothing, or a file with several
//! animated meshes and no choice, lists the meshes the file has.
//!
//! Frames are read up front: `openusd`'s stage is not shared across threads, and a USD
//! point cache is one prim's samples.
//!
//! Output ([`write_usda`]): one `Mesh` prim `/Sequence` (its triangles, `points` sampled at time
//! codes 0..F at the file's rate, `normals` recomputed at each, `primvars:st` face-varying and
//! indexed, or per vertex, a `materialBind` `GeomSubset` per material and one without a family
//! per group, named after it where the name is a valid prim name, else made one), written as
//! `.usda` text.

use anyhow::{bail, Context, Result};
use dms_core::attributes::{Attributes, Labels, TexCoords, UvOrigin, NONE};
use dms_core::{Sequence, MAX_VERTICES};
use openusd::{sdf, usd};
use std::path::Path;

/// Whether `path` names a USD file, by extension.
pub fn is_usd(path: &str) -> bool {
    let ext = Path::new(path).extension().map(|e| e.to_string_lossy().to_ascii_lowercase());
    matches!(ext.as_deref(), Some("usd" | "usda" | "usdc" | "usdz"))
}

/// The mesh sequence of a USD file, with its frame rate (module docs).
pub fn read(path: &str, mesh: Option<&str>) -> Result<Sequence> {
    let name = path;
    let stage = usd::Stage::open(path).map_err(|e| anyhow::anyhow!("{name}: not a USD file dms can read: {e:#}"))?;
    let mut meshes = Vec::new();
    stage.traverse(usd::PrimPredicate::DEFAULT, |p| meshes.push(p.clone())).with_context(|| format!("{name}: reading its prims"))?;
    meshes.retain(|p| stage.prim(p.clone()).type_name().ok().flatten().is_some_and(|t| t.as_str() == "Mesh"));
    let samples = |p: &sdf::Path| stage.prim(p.clone()).attribute("points").time_sample_times().map(|t| t.len()).unwrap_or(0);
    let list = || meshes.iter().enumerate().map(|(i, p)| format!("{i}: {p} ({} samples)", samples(p))).collect::<Vec<_>>().join(", ");
    let chosen = match mesh {
        Some(want) => meshes
            .iter()
            .enumerate()
            .find(|(i, p)| p.to_string() == want || p.to_string().rsplit('/').next() == Some(want) || want.parse() == Ok(*i))
            .map(|(_, p)| p.clone())
            .with_context(|| format!("{name}: no mesh {want:?}; the file has {}", list()))?,
        None => {
            let animated: Vec<&sdf::Path> = meshes.iter().filter(|p| samples(p) > 0).collect();
            match (meshes.len(), animated.len()) {
                (0, _) => bail!("{name}: no Mesh prim"),
                (1, _) => meshes[0].clone(),
                (_, 1) => animated[0].clone(),
                _ => bail!("{name}: {} meshes; choose one with --mesh: {}", meshes.len(), list()),
            }
        }
    };
    let prim = stage.prim(chosen.clone());
    let at = format!("{name}: {chosen}");
    let ints = |attr: &str| -> Result<Vec<i32>> {
        match prim.attribute(attr).get::<sdf::Value>().with_context(|| format!("{at}.{attr}"))? {
            Some(sdf::Value::IntVec(v)) => Ok(v),
            Some(other) => bail!("{at}.{attr}: expected int[], found {}", kind(&other)),
            None => bail!("{at}: no {attr}"),
        }
    };
    let counts = ints("faceVertexCounts")?;
    let indices = ints("faceVertexIndices")?;
    let points = prim.attribute("points");
    let mut times = points.time_sample_times().with_context(|| format!("{at}.points"))?;
    times.sort_by(f64::total_cmp);
    let frame = |t: Option<f64>| -> Result<Vec<[f32; 3]>> {
        let v: Option<Vec<[f32; 3]>> = points.get_at(t.map(usd::TimeCode::new)).with_context(|| format!("{at}.points at time {t:?}"))?;
        v.with_context(|| format!("{at}: no points"))
    };
    let first = frame(times.first().copied())?;
    let n = first.len();
    if n == 0 || n > MAX_VERTICES {
        bail!("{at}: {n} points");
    }
    // Fans over the polygons, with each corner's face-vertex number (for face-varying UVs).
    let mut faces = Vec::new();
    let mut corners = Vec::new();
    let mut polygon_of = Vec::new();
    let mut k = 0usize;
    for (f, &c) in counts.iter().enumerate() {
        let c = usize::try_from(c).ok().filter(|&c| c >= 3).with_context(|| format!("{at}: face {f} has {c} vertices"))?;
        let fv: Vec<usize> = (k..k + c).collect();
        let v = |i: usize| -> Result<u32> {
            let x = *indices.get(i).with_context(|| format!("{at}: faceVertexIndices ends before face {f}"))?;
            u32::try_from(x).ok().filter(|&x| (x as usize) < n).with_context(|| format!("{at}: face {f} uses point {x} of {n}"))
        };
        for j in 1..c - 1 {
            faces.push([v(fv[0])?, v(fv[j])?, v(fv[j + 1])?]);
            corners.push([fv[0], fv[j], fv[j + 1]]);
            polygon_of.push(f);
        }
        k += c;
    }
    if k != indices.len() {
        bail!("{at}: faceVertexCounts add up to {k}, faceVertexIndices has {}", indices.len());
    }
    let mut positions = first;
    for &t in times.iter().skip(1) {
        let p = frame(Some(t))?;
        if p.len() != n {
            bail!("{at}: {} points at time {t}, {n} at the first sample", p.len());
        }
        positions.extend(p);
    }
    let materials = face_subsets(&prim, &at, counts.len(), &polygon_of, Some(MATERIALS))?;
    let groups = face_subsets(&prim, &at, counts.len(), &polygon_of, None)?;
    let attributes = Attributes { uv: uvs(&prim, &at, n, k, &corners)?, uv_origin: UvOrigin::BottomLeft, materials, groups, ..Attributes::default() };
    let seq = Sequence::with_face_attributes(n, faces, positions, attributes).with_context(|| at.clone())?;
    let fps = Some(stage.time_codes_per_second()).filter(|f| dms_core::container::FPS_RANGE.contains(f));
    Ok(seq.with_frame_rate(fps))
}

/// `primvars:st` (or `primvars:uv`) as UVs of the fan triangles: face-varying values (by
/// face-vertex, through `:indices` when it has them) per corner; vertex or varying ones per
/// point; other interpolations are not UVs of the mesh's surface and are left out.
fn uvs(prim: &usd::Prim, at: &str, n: usize, face_vertices: usize, corners: &[[usize; 3]]) -> Result<Option<TexCoords>> {
    for name in ["primvars:st", "primvars:uv"] {
        let attr = prim.attribute(name);
        let Some(values) = attr.get::<Vec<[f32; 2]>>().with_context(|| format!("{at}.{name}"))? else { continue };
        let interpolation: Option<openusd::tf::Token> = attr.get_metadata("interpolation").ok().flatten();
        let indices: Option<Vec<i32>> = match prim.attribute(format!("{name}:indices").as_str()).get::<sdf::Value>().ok().flatten() {
            Some(sdf::Value::IntVec(v)) => Some(v),
            _ => None,
        };
        let id = |i: usize| -> Result<u32> {
            let j = match &indices {
                Some(ix) => usize::try_from(*ix.get(i).with_context(|| format!("{at}.{name}:indices is short"))?).unwrap_or(usize::MAX),
                None => i,
            };
            if j >= values.len() {
                bail!("{at}.{name}: entry {i} refers to value {j} of {}", values.len());
            }
            Ok(j as u32)
        };
        return Ok(match interpolation.as_ref().map(|t| t.as_str()) {
            Some("faceVarying") => {
                if indices.is_none() && values.len() != face_vertices {
                    bail!("{at}.{name}: {} face-varying values for {face_vertices} face vertices", values.len());
                }
                // Face-varying values repeat a value at every corner that shares it: one id per
                // distinct value (by its bits), as OBJ's `vt` would list them.
                let mut unique: Vec<[f32; 2]> = Vec::new();
                let mut seen = std::collections::HashMap::new();
                let mut id_of = |j: u32| *seen.entry(values[j as usize].map(f32::to_bits)).or_insert_with(|| {
                    unique.push(values[j as usize]);
                    unique.len() as u32 - 1
                });
                let corners = corners.iter().map(|c| Ok([id_of(id(c[0])?), id_of(id(c[1])?), id_of(id(c[2])?)])).collect::<Result<Vec<[u32; 3]>>>()?;
                Some(TexCoords::PerCorner { values: unique, corners })
            }
            Some("vertex" | "varying") | None => {
                let per_vertex = (0..n).map(|v| id(v).map(|j| values[j as usize])).collect::<Result<Vec<_>>>()?;
                Some(TexCoords::PerVertex(per_vertex))
            }
            _ => None,
        });
    }
    Ok(None)
}

/// The family of the face subsets that are the mesh's materials.
const MATERIALS: &str = "materialBind";

/// The mesh's face subsets of `family` (`None`: subsets without a family, which are OBJ's `g`
/// groups) as a label per fan triangle (`polygon_of`: each triangle's polygon): `None` without
/// any. A polygon in two subsets keeps the first.
fn face_subsets(prim: &usd::Prim, at: &str, polygons: usize, polygon_of: &[usize], family: Option<&str>) -> Result<Option<Labels>> {
    let token = |p: &usd::Prim, name: &str| -> Option<String> {
        match p.attribute(name).get::<sdf::Value>().ok().flatten() {
            Some(sdf::Value::Token(t)) => Some(t.as_str().to_string()),
            _ => None,
        }
    };
    let mut names = Vec::new();
    let mut of_polygon = vec![NONE; polygons];
    for child in prim.children().with_context(|| format!("{at}: its children"))? {
        let is_subset = child.type_name().ok().flatten().is_some_and(|t| t.as_str() == "GeomSubset");
        let family_name = token(&child, "familyName").filter(|f| !f.is_empty());
        if !is_subset || family_name.as_deref() != family || token(&child, "elementType").as_deref().is_some_and(|e| e != "face") {
            continue;
        }
        let label = names.len() as u32;
        names.push(child.path().name().unwrap_or("subset").to_string());
        if let Some(sdf::Value::IntVec(ix)) = child.attribute("indices").get::<sdf::Value>().ok().flatten() {
            for i in ix {
                let slot = usize::try_from(i).ok().and_then(|i| of_polygon.get_mut(i)).with_context(|| format!("{at}: subset {} names face {i} of {polygons}", child.path()))?;
                if *slot == NONE {
                    *slot = label;
                }
            }
        }
    }
    Ok((!names.is_empty()).then(|| Labels { names, faces: polygon_of.iter().map(|&p| of_polygon[p]).collect() }))
}

/// `name` as a USD prim name (letters, digits and `_`, not starting with a digit), distinct
/// from those in `taken`.
fn prim_name(name: &str, taken: &[String]) -> String {
    let mut s: String = name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '_' { c } else { '_' }).collect();
    if s.is_empty() || s.starts_with(|c: char| c.is_ascii_digit()) {
        s.insert(0, '_');
    }
    let base = s.clone();
    let mut k = 1;
    while taken.contains(&s) {
        s = format!("{base}_{k}");
        k += 1;
    }
    s
}

fn kind(v: &sdf::Value) -> String {
    format!("{v:?}").split('(').next().unwrap_or("another type").to_string()
}

/// Writes `seq` as a `.usda` file (module docs), atomically: the frames at time codes
/// 0..F, `timeCodesPerSecond` the file's rate (24 where none is recorded, USD's default).
pub fn write_usda(path: &Path, seq: &dyn dms_core::FrameSource, fps: Option<f64>) -> Result<()> {
    use openusd::gf;
    let stage = usd::Stage::builder().in_memory("dms").context("making a USD stage")?;
    let f = seq.frame_count();
    stage.set_time_codes_per_second(fps.unwrap_or(24.0))?;
    stage.set_start_time_code(0.0)?;
    stage.set_end_time_code(f.saturating_sub(1) as f64)?;
    let prim = stage.define_prim(sdf::path("/Sequence")?)?.set_type_name("Mesh")?;
    let faces = seq.faces();
    prim.create_attribute("faceVertexCounts", "int[]")?.set(sdf::Value::IntVec(vec![3; faces.len()]))?;
    prim.create_attribute("faceVertexIndices", "int[]")?.set(sdf::Value::IntVec(faces.iter().flatten().map(|&v| v as i32).collect()))?;
    let mut points = Some(prim.create_attribute("points", "point3f[]")?);
    // Normals recomputed from each decoded frame, one per vertex.
    let mut normals = Some(
        prim.create_attribute("normals", "normal3f[]")?.set_metadata("interpolation", sdf::Value::Token("vertex".into()))?,
    );
    for first in (0..f).step_by(64) {
        let frames = seq.read(first..(first + 64).min(f))?;
        for (k, frame) in frames.chunks_exact(seq.vertex_count().max(1)).enumerate() {
            let time = usd::TimeCode::new((first + k) as f64);
            let value = sdf::Value::Vec3fVec(frame.iter().map(|&p| gf::Vec3f::from(p)).collect());
            points = Some(points.take().context("points")?.set_at(value, time)?);
            let n = dms_core::io::normals::vertex_normals(frame, faces);
            let value = sdf::Value::Vec3fVec(n.into_iter().map(gf::Vec3f::from).collect());
            normals = Some(normals.take().context("normals")?.set_at(value, time)?);
        }
    }
    if let Some(a) = seq.attributes() {
        let uv = |v: [f32; 2]| gf::Vec2f::from(a.uv_origin.convert(v, UvOrigin::BottomLeft));
        let st = match &a.uv {
            Some(TexCoords::PerVertex(v)) => Some((v.iter().map(|&x| uv(x)).collect(), None, "vertex")),
            Some(TexCoords::PerCorner { values, corners }) => {
                // A corner without a UV takes value 0: USD has no gaps in a primvar.
                let ids = corners.iter().flatten().map(|&i| if i == dms_core::attributes::NONE { 0 } else { i as i32 }).collect();
                Some((values.iter().map(|&x| uv(x)).collect(), Some(ids), "faceVarying"))
            }
            None => None,
        };
        if let Some((values, ids, interpolation)) = st {
            prim.create_attribute("primvars:st", "texCoord2f[]")?
                .set(sdf::Value::Vec2fVec(values))?
                .set_metadata("interpolation", sdf::Value::Token(interpolation.into()))?;
            if let Some(ids) = ids {
                prim.create_attribute("primvars:st:indices", "int[]")?.set(sdf::Value::IntVec(ids))?;
            }
        }
    }
    // Materials, then groups, as face subsets: the prim names are shared, so a group named as
    // a material gets a suffix.
    let mut taken = Vec::new();
    let attrs = seq.attributes();
    for (labels, family) in [(attrs.and_then(|a| a.materials.as_ref()), Some(MATERIALS)), (attrs.and_then(|a| a.groups.as_ref()), None)] {
        let Some(m) = labels else { continue };
        for (k, name) in m.names.iter().enumerate() {
            let faces: Vec<i32> = (0..m.faces.len()).filter(|&t| m.faces[t] == k as u32).map(|t| t as i32).collect();
            let name = prim_name(name, &taken);
            let subset = stage.define_prim(sdf::path(format!("/Sequence/{name}"))?)?.set_type_name("GeomSubset")?;
            subset.create_attribute("elementType", "token")?.set(sdf::Value::Token("face".into()))?;
            if let Some(family) = family {
                subset.create_attribute("familyName", "token")?.set(sdf::Value::Token(family.into()))?;
            }
            subset.create_attribute("indices", "int[]")?.set(sdf::Value::IntVec(faces))?;
            taken.push(name);
        }
    }
    let text = stage.root_layer().export_to_string().context("writing USD text")?;
    crate::output::write_atomic(path, |out| {
        use std::io::Write;
        out.write_all(text.as_bytes()).with_context(|| format!("writing {}", path.display()))
    })
}
