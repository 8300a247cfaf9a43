use super::*;
use crate::io::test_support::TempDir;
use base64::Engine as _;
use serde_json::{json, Value};

/// Little-endian f32 bytes.
fn f32s(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// A document under construction: its binary buffer and JSON arrays.
struct Doc {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Doc {
    fn new() -> Doc {
        Doc { bin: Vec::new(), views: Vec::new(), accessors: Vec::new() }
    }
    /// An accessor of `values` (f32) of type `ty`; its index.
    fn floats(&mut self, values: &[f32], ty: &str) -> usize {
        let width = match ty {
            "SCALAR" => 1,
            "VEC3" => 3,
            "VEC4" => 4,
            "MAT4" => 16,
            _ => unreachable!(),
        };
        let a = self.raw(&f32s(values), 5126, values.len() / width, ty);
        if width == 1 {
            let lo = values.iter().copied().fold(f32::MAX, f32::min);
            let hi = values.iter().copied().fold(f32::MIN, f32::max);
            self.accessors[a]["min"] = json!([lo]);
            self.accessors[a]["max"] = json!([hi]);
        }
        if width == 3 {
            let (mut lo, mut hi) = ([f32::MAX; 3], [f32::MIN; 3]);
            for p in values.chunks(3) {
                for c in 0..3 {
                    lo[c] = lo[c].min(p[c]);
                    hi[c] = hi[c].max(p[c]);
                }
            }
            self.accessors[a]["min"] = json!(lo);
            self.accessors[a]["max"] = json!(hi);
        }
        a
    }
    fn raw(&mut self, bytes: &[u8], component: u32, count: usize, ty: &str) -> usize {
        while self.bin.len() % 4 != 0 {
            self.bin.push(0);
        }
        self.views.push(json!({"buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len()}));
        self.bin.extend_from_slice(bytes);
        self.accessors.push(json!({"bufferView": self.views.len() - 1, "componentType": component, "count": count, "type": ty}));
        self.accessors.len() - 1
    }
    /// The whole document; `rest` holds meshes, nodes, animations, skins.
    fn json(&self, mut rest: Value, buffer_uri: Option<String>) -> Value {
        let mut buffer = json!({"byteLength": self.bin.len()});
        if let Some(uri) = buffer_uri {
            buffer["uri"] = json!(uri);
        }
        rest["asset"] = json!({"version": "2.0"});
        rest["buffers"] = json!([buffer]);
        rest["bufferViews"] = json!(self.views);
        rest["accessors"] = json!(self.accessors);
        rest
    }
    fn glb(&self, rest: Value) -> Vec<u8> {
        glb_bytes(&serde_json::to_vec(&self.json(rest, None)).unwrap(), &self.bin)
    }
    fn gltf_embedded(&self, rest: Value) -> Vec<u8> {
        let uri = format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(&self.bin));
        serde_json::to_vec(&self.json(rest, Some(uri))).unwrap()
    }
}

fn glb_bytes(json: &[u8], bin: &[u8]) -> Vec<u8> {
    let mut j = json.to_vec();
    while j.len() % 4 != 0 {
        j.push(b' ');
    }
    let mut b = bin.to_vec();
    while b.len() % 4 != 0 {
        b.push(0);
    }
    let mut out = Vec::new();
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&((12 + 8 + j.len() + 8 + b.len()) as u32).to_le_bytes());
    out.extend_from_slice(&(j.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&j);
    out.extend_from_slice(&(b.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&b);
    out
}

/// A quad (4 vertices, 2 triangles) with two morph targets (target 0 lifts vertex 2 by 1 in z,
/// target 1 moves every vertex by 2 in x), a node translated by (0, 10, 0), and an animation
/// "wave" of the weights at t = 0, 0.5, 1: (0, 0), (1, 0), (1, 1), linear.
fn morph_doc() -> (Doc, Value) {
    let mut d = Doc::new();
    let pos = d.floats(&[0., 0., 0., 1., 0., 0., 1., 1., 0., 0., 1., 0.], "VEC3");
    let idx = d.raw(&[0u16, 1, 2, 0, 2, 3].iter().flat_map(|i| i.to_le_bytes()).collect::<Vec<_>>(), 5123, 6, "SCALAR");
    let t0 = d.floats(&[0., 0., 0., 0., 0., 0., 0., 0., 1., 0., 0., 0.], "VEC3");
    let t1 = d.floats(&[2., 0., 0., 2., 0., 0., 2., 0., 0., 2., 0., 0.], "VEC3");
    let times = d.floats(&[0.0, 0.5, 1.0], "SCALAR");
    let weights = d.floats(&[0., 0., 1., 0., 1., 1.], "SCALAR");
    let rest = json!({
        "meshes": [{"name": "quad", "primitives": [{"attributes": {"POSITION": pos}, "indices": idx,
            "targets": [{"POSITION": t0}, {"POSITION": t1}]}]}],
        "nodes": [{"mesh": 0, "translation": [0.0, 10.0, 0.0]}],
        "scenes": [{"nodes": [0]}],
        "animations": [{"name": "wave", "samplers": [{"input": times, "output": weights, "interpolation": "LINEAR"}],
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]}],
    });
    (d, rest)
}

fn write(t: &TempDir, name: &str, bytes: &[u8]) -> PathBuf {
    let p = t.path().join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn frames(src: &GltfFrames) -> Vec<[f32; 3]> {
    src.read(0..src.frame_count()).unwrap().into_owned()
}

#[test]
fn morph_targets_at_the_keyframes_and_resampled() {
    let t = TempDir::new("gltf-morph");
    let (d, rest) = morph_doc();
    let glb = write(&t, "quad.glb", &d.glb(rest.clone()));
    let src = GltfFrames::open(&glb, &GltfOptions::default()).unwrap();
    assert_eq!((src.vertex_count(), src.frame_count(), src.frame_rate()), (4, 3, Some(2.0)));
    assert_eq!(src.faces(), &[[0, 1, 2], [0, 2, 3]]);
    assert_eq!(src.description(), "mesh 0 \"quad\" primitive 0, animation 0 \"wave\"");
    let p = frames(&src);
    // Frame 0: the rest pose, placed by the node's translation.
    assert_eq!(&p[..4], &[[0., 10., 0.], [1., 10., 0.], [1., 11., 0.], [0., 11., 0.]]);
    // Frame 1 (t = 0.5): target 0 at weight 1.
    assert_eq!(p[6], [1., 11., 1.]);
    assert_eq!(p[4], [0., 10., 0.]);
    // Frame 2: both.
    assert_eq!(p[8], [2., 10., 0.]);
    assert_eq!(p[10], [3., 11., 1.]);

    // At 4 fps: 5 frames, t = 0.25 halfway between keys 0 and 1.
    let opts = GltfOptions { fps: Some(4.0), ..Default::default() };
    let src = GltfFrames::open(&glb, &opts).unwrap();
    assert_eq!((src.frame_count(), src.frame_rate()), (5, Some(4.0)));
    assert_eq!(src.times(), &[0.0, 0.25, 0.5, 0.75, 1.0]);
    let p = frames(&src);
    assert_eq!(p[4 + 2], [1., 11., 0.5]);
    assert_eq!(p[3 * 4 + 1], [2., 10., 0.]);

    // The same document as a .gltf with its buffer in a data: URI reads the same.
    let gltf = write(&t, "quad.gltf", &d.gltf_embedded(rest));
    let again = GltfFrames::open(&gltf, &opts).unwrap();
    assert_eq!(frames(&again), p);
    // And through the generic entry points.
    let seq = crate::io::read_input(gltf.to_str().unwrap(), None).unwrap();
    assert_eq!(seq.frame_count(), 3);
}

#[test]
fn external_buffer_files_are_read_beside_the_gltf() {
    let t = TempDir::new("gltf-external");
    let (d, rest) = morph_doc();
    write(&t, "quad data.bin", &d.bin);
    let doc = d.json(rest, Some("quad%20data.bin".into()));
    let p = write(&t, "quad.gltf", &serde_json::to_vec(&doc).unwrap());
    assert_eq!(GltfFrames::open(&p, &GltfOptions::default()).unwrap().frame_count(), 3);
    std::fs::remove_file(t.path().join("quad data.bin")).unwrap();
    let e = GltfFrames::open(&p, &GltfOptions::default()).err().unwrap();
    assert!(e.to_string().contains("buffer 0: cannot read"), "{e}");
    assert_eq!(e.location.file.as_deref(), Some(p.as_path()));
}

/// Two joints: node 1 (root, rotated about z by the animation from 0 to 90 degrees over one
/// second) and its child node 2 at (1, 0, 0). Vertex 0 follows joint 0, vertex 1 joint 1,
/// vertex 2 half of each. Inverse bind matrices undo the rest pose.
fn skin_doc() -> (Doc, Value) {
    let mut d = Doc::new();
    let pos = d.floats(&[1., 0., 0., 2., 0., 0., 1., 1., 0.], "VEC3");
    let joints = d.raw(&[0u8, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0], 5121, 3, "VEC4");
    let weights = d.floats(&[1., 0., 0., 0., 1., 0., 0., 0., 0.5, 0.5, 0., 0.], "VEC4");
    #[rustfmt::skip]
    let ibm = d.floats(&[
        1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.,
        1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., -1., 0., 0., 1.,
    ], "MAT4");
    let times = d.floats(&[0.0, 1.0], "SCALAR");
    let s = std::f32::consts::FRAC_1_SQRT_2;
    let rot = d.floats(&[0., 0., 0., 1., 0., 0., s, s], "VEC4");
    let rest = json!({
        "meshes": [{"primitives": [{"attributes": {"POSITION": pos, "JOINTS_0": joints, "WEIGHTS_0": weights}}]}],
        "skins": [{"joints": [1, 2], "inverseBindMatrices": ibm}],
        "nodes": [{"mesh": 0, "skin": 0, "translation": [100.0, 0.0, 0.0]}, {"children": [2]}, {"translation": [1.0, 0.0, 0.0]}],
        "scenes": [{"nodes": [0, 1]}],
        "animations": [{"samplers": [{"input": times, "output": rot}],
            "channels": [{"sampler": 0, "target": {"node": 1, "path": "rotation"}}]}],
    });
    (d, rest)
}

#[test]
fn skinned_mesh_follows_its_joints() {
    let t = TempDir::new("gltf-skin");
    let (d, rest) = skin_doc();
    let p = write(&t, "skin.glb", &d.glb(rest));
    let src = GltfFrames::open(&p, &GltfOptions { fps: Some(2.0), ..Default::default() }).unwrap();
    assert_eq!(src.frame_count(), 3);
    let f = frames(&src);
    let near = |a: [f32; 3], b: [f32; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6);
    // Rest: the mesh node's own translation is ignored for a skinned mesh.
    assert!(near(f[0], [1., 0., 0.]) && near(f[1], [2., 0., 0.]) && near(f[2], [1., 1., 0.]), "{:?}", &f[..3]);
    // t = 1: a quarter turn about the root; vertex 1 rides on the child, also turned.
    assert!(near(f[6], [0., 1., 0.]) && near(f[7], [0., 2., 0.]), "{:?}", &f[6..9]);
    // t = 0.5: 45 degrees, slerped.
    let h = std::f32::consts::FRAC_1_SQRT_2;
    assert!(near(f[3], [h, h, 0.]), "{:?}", f[3]);
    // Vertex 2 blends joints whose transforms agree here: rotated (1, 1, 0).
    assert!(near(f[8], [-1., 1., 0.]), "{:?}", f[8]);
}

#[test]
fn choices_that_match_nothing_list_what_the_file_has() {
    let t = TempDir::new("gltf-choose");
    let (d, mut rest) = morph_doc();
    let quad = rest["meshes"][0].clone();
    let mut other = quad.clone();
    other["name"] = json!("other");
    rest["meshes"] = json!([quad, other]);
    let p = write(&t, "two.glb", &d.glb(rest));
    let e = GltfFrames::open(&p, &GltfOptions::default()).err().unwrap().to_string();
    assert!(e.contains("2 meshs") || e.contains("2 mesh"), "{e}");
    assert!(e.contains("--mesh") && e.contains("\"quad\"") && e.contains("\"other\"") && e.contains("4 vertices, 2 morph targets"), "{e}");
    assert!(e.contains("two.glb"), "{e}");
    let e = GltfFrames::open(&p, &GltfOptions { mesh: Some("nope".into()), ..Default::default() }).err().unwrap().to_string();
    assert!(e.contains("--mesh \"nope\"") && e.contains("\"other\""), "{e}");
    let by_name = GltfFrames::open(&p, &GltfOptions { mesh: Some("other".into()), ..Default::default() }).unwrap();
    assert!(by_name.description().starts_with("mesh 1 \"other\""), "{}", by_name.description());
    let by_index = GltfFrames::open(&p, &GltfOptions { mesh: Some("0".into()), ..Default::default() }).unwrap();
    assert!(by_index.description().starts_with("mesh 0 \"quad\""));
    let e = GltfFrames::open(&p, &GltfOptions { mesh: Some("0".into()), animation: Some("run".into()), ..Default::default() })
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("--animation \"run\"") && e.contains("animation 0 \"wave\" (1 channels, 1.000 s)"), "{e}");
    let e = GltfFrames::open(&p, &GltfOptions { mesh: Some("0".into()), primitive: Some(3), ..Default::default() })
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("no primitive 3") && e.contains("primitive 0: 4 vertices"), "{e}");
    let e = GltfFrames::open(&p, &GltfOptions { mesh: Some("0".into()), fps: Some(0.0), ..Default::default() })
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("--fps 0"), "{e}");
    let e = GltfFrames::open(&p, &GltfOptions { mesh: Some("0".into()), fps: Some(1e12), ..Default::default() })
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("more than 1048576 frames"), "{e}");
}

#[test]
fn no_animation_is_the_rest_pose_and_uneven_keys_resample_at_30_fps() {
    let t = TempDir::new("gltf-rest");
    let (d, mut rest) = morph_doc();
    let anim = rest.as_object_mut().unwrap().remove("animations").unwrap();
    let p = write(&t, "still.glb", &d.glb(rest.clone()));
    let src = GltfFrames::open(&p, &GltfOptions::default()).unwrap();
    assert_eq!((src.frame_count(), src.frame_rate()), (1, None));

    // Keys at 0, 0.1, 1: not evenly spaced.
    let mut d2 = d;
    let times = d2.floats(&[0.0, 0.1, 1.0], "SCALAR");
    let mut anim = anim;
    anim[0]["samplers"][0]["input"] = json!(times);
    rest["animations"] = anim;
    let p = write(&t, "uneven.glb", &d2.glb(rest));
    let src = GltfFrames::open(&p, &GltfOptions::default()).unwrap();
    assert_eq!((src.frame_count(), src.frame_rate()), (31, Some(30.0)));
}

#[test]
fn not_gltf_bad_draco_data_and_unknown_extensions_are_named() {
    let t = TempDir::new("gltf-bad");
    let p = write(&t, "x.glb", b"solid cube\n");
    let e = GltfFrames::open(&p, &GltfOptions::default()).err().unwrap().to_string();
    assert!(e.contains("x.glb") && e.contains("not a"), "{e}");
    // Draco required but no primitive uses it: read as usual.
    let (d, mut rest) = morph_doc();
    rest["extensionsUsed"] = json!(["KHR_draco_mesh_compression"]);
    rest["extensionsRequired"] = json!(["KHR_draco_mesh_compression"]);
    let p = write(&t, "draco-unused.glb", &d.glb(rest.clone()));
    assert!(GltfFrames::open(&p, &GltfOptions::default()).is_ok());
    // A primitive whose Draco bitstream is not one (buffer view 0 holds floats).
    rest["meshes"][0]["primitives"][0]["extensions"] = json!({"KHR_draco_mesh_compression": {"bufferView": 0, "attributes": {"POSITION": 0}}});
    let p = write(&t, "draco.glb", &d.glb(rest.clone()));
    let e = GltfFrames::open(&p, &GltfOptions::default()).err().unwrap().to_string();
    assert!(e.contains("KHR_draco_mesh_compression") && e.contains("does not decode"), "{e}");
    // Another required extension dms does not know: refused by name.
    rest["extensionsRequired"] = json!(["KHR_draco_mesh_compression", "EXT_unknown"]);
    let p = write(&t, "other.glb", &d.glb(rest));
    let e = GltfFrames::open(&p, &GltfOptions::default()).err().unwrap().to_string();
    assert!(e.contains("extensionsRequired[1]") && !e.contains("extensionsRequired[0]"), "{e}");
}

/// Hostile bytes: every byte of a small GLB changed in three ways, and every prefix, must give
/// a sequence or an error (no panic, no runaway allocation).
#[test]
fn damaged_files_never_panic() {
    for (d, rest) in [morph_doc(), skin_doc()] {
        damage(&d, rest);
    }
}

fn damage(d: &Doc, rest: Value) {
    let t = TempDir::new("gltf-fuzz");
    let good = d.glb(rest);
    let p = t.path().join("f.glb");
    let mut outcomes = [0usize; 2];
    let mut try_bytes = |bytes: &[u8]| {
        std::fs::write(&p, bytes).unwrap();
        for fps in [None, Some(7.0)] {
            match GltfFrames::open(&p, &GltfOptions { fps, ..Default::default() }) {
                Ok(src) => {
                    let _ = src.read(0..src.frame_count());
                    outcomes[0] += 1;
                }
                Err(_) => outcomes[1] += 1,
            }
        }
    };
    for i in 0..good.len() {
        for x in [0x01u8, 0x80, 0xff] {
            let mut b = good.clone();
            b[i] ^= x;
            try_bytes(&b);
        }
    }
    for cut in (0..good.len()).step_by(7) {
        try_bytes(&good[..cut]);
    }
    // Numbers in the JSON changed to extremes (counts, offsets, indices).
    let jl = u32::from_le_bytes(good[12..16].try_into().unwrap()) as usize;
    let text = std::str::from_utf8(&good[20..20 + jl]).unwrap();
    for big in ["4294967295", "18446744073709551615", "-1", "0", "1e308"] {
        for (k, _) in text.match_indices(|c: char| c.is_ascii_digit()) {
            let mut s = text.to_string();
            s.replace_range(k..k + 1, big);
            try_bytes(&glb_bytes(s.as_bytes(), &d.bin));
        }
    }
    assert!(outcomes[0] > 0 && outcomes[1] > 0, "{outcomes:?}");
}

#[test]
fn glb_output_reads_back_through_the_gltf_crate() {
    let t = TempDir::new("gltf-write");
    let seq = crate::synth::twisting_cylinder(10, 7, 12);
    let p = t.path().join("out").join("cyl.glb");
    write_glb(&p, &seq, Some(24.0)).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    let g = gltf::Gltf::from_slice(&bytes).unwrap();
    let blob = g.blob.as_deref().unwrap();
    let prim = g.meshes().next().unwrap().primitives().next().unwrap();
    let reader = prim.reader(|_| Some(blob));
    let base: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
    let idx: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
    assert_eq!(idx.chunks(3).map(|c| [c[0], c[1], c[2]]).collect::<Vec<_>>(), seq.faces());
    assert_eq!(base, seq.frame(0));
    let diag = seq.bbox_diagonal() as f32;
    for (k, (d, _, _)) in reader.read_morph_targets().enumerate() {
        for ((b, d), want) in base.iter().zip(d.unwrap()).zip(seq.frame(k + 1)) {
            for c in 0..3 {
                assert!((b[c] + d[c] - want[c]).abs() <= 1e-6 * diag, "frame {} vertex", k + 1);
            }
        }
    }
    let anim = g.animations().next().unwrap();
    let ch = anim.channels().next().unwrap();
    let times: Vec<f32> = ch.reader(|_| Some(blob)).read_inputs().unwrap().collect();
    assert_eq!(times.len(), 12);
    assert!((times[11] - 11.0 / 24.0).abs() < 1e-6);
    // And through dms's own reader: the frames at the keys, at 24 fps.
    let src = GltfFrames::open(&p, &GltfOptions::default()).unwrap();
    assert_eq!((src.frame_count(), src.frame_rate()), (12, Some(24.0)));
    for (a, b) in frames(&src).iter().zip(seq.positions()) {
        assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-6 * diag));
    }
    // One frame: no targets, no animation.
    let one = seq.with_positions(seq.frame(0).to_vec()).unwrap();
    write_glb(&p, &one, None).unwrap();
    let src = GltfFrames::open(&p, &GltfOptions::default()).unwrap();
    assert_eq!((src.frame_count(), frames(&src)), (1, seq.frame(0).to_vec()));
    assert_eq!(std::fs::read_dir(p.parent().unwrap()).unwrap().count(), 1, "no temporary left");
}

#[test]
fn sparse_weights_above_the_dense_limit_read_back() {
    // F (F - 1) > 2^22 needs F > 2048; with 3 vertices that is small.
    let t = TempDir::new("gltf-sparse");
    let f = 2100;
    let positions: Vec<[f32; 3]> = (0..f).flat_map(|k| [[k as f32, 0., 0.], [0., 1., 0.], [0., 0., 1.]]).collect();
    let seq = Sequence::new(3, vec![[0, 1, 2]], positions).unwrap();
    let p = t.path().join("long.glb");
    write_glb(&p, &seq, Some(30.0)).unwrap();
    let src = GltfFrames::open(&p, &GltfOptions::default()).unwrap();
    assert_eq!(src.frame_count(), f);
    let got = src.read(2000..2001).unwrap();
    assert_eq!(got[0], [2000., 0., 0.]);
}

#[test]
fn glb_output_keeps_uvs_and_materials_and_has_normals() {
    use crate::attributes::{TexCoords, NONE};
    let t = TempDir::new("gltf-attrs");
    // UVs that wrap around a cylinder (on a binary grid, so that turning v over for glTF,
    // 1 - v, is exact both ways), two materials and faces without one.
    let seq = crate::synth::textured_cylinder(5, 8, 5);
    let n = seq.vertex_count() as u32;
    let p = t.path().join("uv.glb");
    write_glb(&p, &seq, Some(30.0)).unwrap();

    let bytes = std::fs::read(&p).unwrap();
    let g = gltf::Gltf::from_slice(&bytes).unwrap();
    let blob = g.blob.as_deref().unwrap();
    let prims: Vec<_> = g.meshes().next().unwrap().primitives().collect();
    assert_eq!(prims.iter().map(|p| p.material().name()).collect::<Vec<_>>(), [None, Some("skin"), Some("cloth")]);
    let reader = prims[0].reader(|_| Some(blob));
    let normals: Vec<[f32; 3]> = reader.read_normals().unwrap().collect();
    // One vertex per (vertex, UV) pair the corners use.
    let Some(TexCoords::PerCorner { corners, .. }) = &seq.attributes().unwrap().uv else { unreachable!() };
    let pairs: std::collections::HashSet<(u32, u32)> = seq.faces().iter().zip(corners).flat_map(|(f, c)| (0..3).map(|j| (f[j], c[j]))).collect();
    let used: std::collections::HashSet<u32> = seq.faces().iter().flatten().copied().collect();
    assert!(pairs.len() > used.len());
    assert_eq!(normals.len(), n as usize + pairs.len() - used.len(), "seam vertices are copied");
    assert!(normals.iter().all(|v| ((v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) - 1.0).abs() < 1e-5));
    assert!(reader.read_morph_targets().all(|(p, nrm, _)| p.is_some() && nrm.is_some()));

    // dms reads the primitives as one mesh: every triangle has its corners' positions, UVs and
    // material as written.
    let src = GltfFrames::open(&p, &GltfOptions::default()).unwrap();
    let back = crate::source::to_sequence(&src).unwrap();
    let key = |s: &Sequence| {
        let a = s.attributes().unwrap();
        let m = a.materials.as_ref().unwrap();
        let mut out: Vec<_> = s
            .faces()
            .iter()
            .enumerate()
            .map(|(t, f)| {
                let uv = |j: usize| {
                    let uv = match a.uv.as_ref().unwrap() {
                        TexCoords::PerVertex(v) => v[f[j] as usize],
                        TexCoords::PerCorner { values, corners } => values[corners[t][j] as usize],
                    };
                    a.uv_origin.convert(uv, crate::attributes::UvOrigin::BottomLeft)
                };
                let corners: Vec<_> = (0..3).map(|j| (s.frame(0)[f[j] as usize].map(f32::to_bits), uv(j).map(f32::to_bits))).collect();
                let label = m.faces[t];
                (corners, if label == NONE { "-".to_string() } else { m.names[label as usize].clone() })
            })
            .collect();
        out.sort();
        out
    };
    assert_eq!(key(&back), key(&seq));
    assert_eq!(back.attributes().unwrap().uv_origin, crate::attributes::UvOrigin::TopLeft);
    assert_eq!(back.frame_count(), 5);
}
