//! glTF in and out on the morph-target animals of `../shared/data/gltf-morph-animals`
//! (skipped, with a message, when the data is absent).

use dms_core::io::gltf::{write_glb, GltfFrames, GltfOptions};
use dms_core::attributes::TexCoords;
use dms_core::metrics::distortion;
use dms_core::{decode, encode_source, source, EncoderConfig, FrameSource, Limits};
use std::path::PathBuf;

fn animal(name: &str) -> Option<PathBuf> {
    let Some(root) = dms_e2e::data_root() else {
        eprintln!("skipping: real data not found (set DMS_DATA or provide ../shared/data)");
        return None;
    };
    let p = root.join("gltf-morph-animals").join(format!("{name}.glb"));
    if !p.is_file() {
        eprintln!("skipping: {} not found", p.display());
        return None;
    }
    Some(p)
}

#[test]
fn horse_through_the_codec_and_back_to_glb() {
    let Some(path) = animal("Horse") else { return };
    let src = GltfFrames::open(&path, &GltfOptions::default()).unwrap();
    // 16 keys 0.1 s apart; the primitive's 796 vertices (split at UV seams) kept as they are.
    assert_eq!((src.vertex_count(), src.frame_count(), src.faces().len(), src.frame_rate()), (796, 16, 984, Some(10.0)));
    let seq = source::to_sequence(&src).unwrap();
    // Frame k is the base plus the weights at key k: the weights are one-hot per key here, so
    // frame 0 is the base mesh itself (the node has no transform).
    let bytes = encode_source(&src, &EncoderConfig::default()).unwrap();
    let dec = decode(&bytes, &Limits::default()).unwrap();
    let kg = distortion(&seq, dec.positions()).kg;
    eprintln!("Horse: {} bytes, KG {kg:.5} %", bytes.len());
    assert!(kg < 0.05, "KG {kg} %");
    // Its TEXCOORD_0 and material come back bit-exact, per vertex (the decoded vertex order is
    // the primitive's; only the triangles are reordered).
    let (Some(TexCoords::PerVertex(uv)), Some(TexCoords::PerVertex(back))) =
        (src.attributes().and_then(|a| a.uv.as_ref()), dec.attributes().and_then(|a| a.uv.as_ref()))
    else {
        panic!("Horse has TEXCOORD_0, and the decoded file should too")
    };
    assert_eq!(uv.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>(), back.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>());
    assert_eq!(dec.attributes().unwrap().materials, src.attributes().unwrap().materials.as_ref().map(|m| {
        dms_core::attributes::Labels { names: m.names.clone(), faces: vec![0; dec.faces().len()] }
    }));
    let attr_bytes = dms_core::container::parse_head(&bytes, &Limits::default()).unwrap().1.attributes.len();
    eprintln!("Horse: ATTR {attr_bytes} bytes for {} UVs ({} raw)", uv.len(), uv.len() * 8);
    // Lossless: 6-digit decimals spread over the unit square (3 392 bytes on 2026-12-24).
    assert!(attr_bytes * 10 < uv.len() * 8 * 6, "{attr_bytes} bytes");

    // Resampled at 30 fps: 46 frames over 1.5 s, the keys among them.
    let at30 = GltfFrames::open(&path, &GltfOptions { fps: Some(30.0), ..Default::default() }).unwrap();
    assert_eq!(at30.frame_count(), 46);
    let (a, b) = (at30.read(3..4).unwrap(), src.read(1..2).unwrap());
    let diff = a.iter().zip(b.iter()).flat_map(|(p, q)| (0..3).map(move |c| (p[c] - q[c]).abs())).fold(0.0f32, f32::max);
    // Frame 3 at 30 fps is t = 0.1 s; key 1 is stored as the f32 nearest 0.1.
    assert!(diff <= 1e-4 * seq.bbox_diagonal() as f32, "{diff}");

    // Out as .glb: the gltf crate reads back base + target k = the decoded frame k.
    let out = std::env::temp_dir().join(format!("dms-gltf-real-{}.glb", std::process::id()));
    write_glb(&out, &dec, Some(10.0)).unwrap();
    let g = gltf::Gltf::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    std::fs::remove_file(&out).unwrap();
    let blob = g.blob.as_deref().unwrap();
    let prim = g.meshes().next().unwrap().primitives().next().unwrap();
    let r = prim.reader(|_| Some(blob));
    let base: Vec<[f32; 3]> = r.read_positions().unwrap().collect();
    assert_eq!(base, dec.frame(0));
    let uv_out: Vec<[f32; 2]> = r.read_tex_coords(0).unwrap().into_f32().collect();
    assert_eq!(&uv_out, back);
    let tol = 1e-6 * dec.bbox_diagonal() as f32;
    let mut worst = 0.0f32;
    for (k, (d, _, _)) in r.read_morph_targets().enumerate() {
        for ((b, d), want) in base.iter().zip(d.unwrap()).zip(dec.frame(k + 1)) {
            for c in 0..3 {
                worst = worst.max((b[c] + d[c] - want[c]).abs());
            }
        }
    }
    assert!(worst <= tol, "{worst} > {tol}");
}

/// The Draco-compressed animals (KHR_draco_mesh_compression): decoded, their morph targets on
/// the decoded points (edges keep their lengths to within the animation's stretch, which a
/// wrong point order would not), through the codec with their UVs, and back out as glb.
#[test]
fn draco_compressed_animals_through_the_codec_and_back_to_glb() {
    // (name, vertices, frames, triangles) as the files hold them: 24 fps keyframes.
    for (name, counts) in [("Flamingo", (715, 34, 542)), ("Parrot", (1045, 29, 626))] {
        let Some(path) = animal(name) else { return };
        let src = GltfFrames::open(&path, &GltfOptions::default()).unwrap();
        assert_eq!((src.vertex_count(), src.frame_count(), src.faces().len(), src.frame_rate()), (counts.0, counts.1, counts.2, Some(24.0)), "{name}");
        let seq = source::to_sequence(&src).unwrap();
        let edge = |f: usize, t: &[u32; 3], j: usize| {
            let (a, b) = (seq.frame(f)[t[j] as usize], seq.frame(f)[t[(j + 1) % 3] as usize]);
            (0..3).map(|c| (a[c] - b[c]).powi(2)).sum::<f32>().sqrt()
        };
        let mut ratios: Vec<f32> =
            seq.faces().iter().flat_map(|t| (0..3).map(move |j| (t, j))).map(|(t, j)| edge(counts.1 / 2, t, j) / edge(0, t, j).max(1e-12)).collect();
        ratios.sort_by(f32::total_cmp);
        let median = ratios[ratios.len() / 2];
        assert!((median - 1.0).abs() < 0.02, "{name}: median edge stretch {median}");
        let bytes = encode_source(&src, &EncoderConfig::default()).unwrap();
        let dec = decode(&bytes, &Limits::default()).unwrap();
        let kg = distortion(&seq, dec.positions()).kg;
        eprintln!("{name}: {} bytes, KG {kg:.5} %", bytes.len());
        assert!(kg < 0.05, "{name}: KG {kg} %");
        assert_eq!(dec.attributes().map(|a| &a.uv), src.attributes().map(|a| &a.uv), "{name}: UVs bit-exact");
        let out = std::env::temp_dir().join(format!("dms-gltf-real-{name}-{}.glb", std::process::id()));
        write_glb(&out, &dec, src.frame_rate()).unwrap();
        let back = GltfFrames::open(&out, &GltfOptions::default()).unwrap();
        std::fs::remove_file(&out).unwrap();
        assert_eq!((back.frame_count(), back.frame_rate()), (counts.1, Some(24.0)));
        assert_eq!(back.attributes().map(|a| &a.uv), src.attributes().map(|a| &a.uv), "{name}: UVs through glb");
        let again = source::to_sequence(&back).unwrap();
        let worst = again.positions().iter().zip(dec.positions()).flat_map(|(a, b)| (0..3).map(move |c| (a[c] - b[c]).abs())).fold(0.0f32, f32::max);
        assert!(worst <= 1e-5 * dec.bbox_diagonal() as f32, "{name}: glb positions moved by {worst}");
    }
}

/// The horse through the point caches: decoded, written as MDD and PC2 with its frame 0 as the
/// OBJ of faces, and read back. Positions are the decoded ones bit for bit (both caches hold
/// f32), MDD keeps the frame rate, and the faces file gives back the UVs (turned to OBJ's
/// bottom-left origin, bit for bit as the writer turned them) and the material of every
/// triangle.
#[test]
fn horse_through_mdd_and_pc2_with_an_obj_of_faces() {
    use dms_core::attributes::{UvOrigin, NONE};
    let Some(path) = animal("Horse") else { return };
    let src = GltfFrames::open(&path, &GltfOptions::default()).unwrap();
    let bytes = encode_source(&src, &EncoderConfig::default()).unwrap();
    let dec = decode(&bytes, &Limits::default()).unwrap();
    assert_eq!(dec.frame_rate(), Some(10.0));
    let dir = std::env::temp_dir().join(format!("dms-gltf-caches-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let faces_dir = dir.join("faces");
    dms_core::io::write_obj_sequence(&faces_dir, &dec.with_positions(dec.frame(0).to_vec()).unwrap()).unwrap();
    let faces = faces_dir.join("frame_00001.obj");
    let (mdd, pc2) = (dir.join("horse.mdd"), dir.join("horse.pc2"));
    dms_core::io::write_mdd(&mdd, &dec, dec.frame_rate()).unwrap();
    dms_core::io::write_pc2(&pc2, &dec).unwrap();
    let Some(TexCoords::PerVertex(uv)) = dec.attributes().and_then(|a| a.uv.as_ref()) else { panic!("the horse has UVs") };
    let turned: Vec<[u32; 2]> = uv.iter().map(|&v| UvOrigin::TopLeft.convert(v, UvOrigin::BottomLeft).map(f32::to_bits)).collect();
    let material = |s: &dms_core::Sequence, t: usize| s.attributes().and_then(|a| a.materials.as_ref()).map(|m| m.names[m.faces[t] as usize].clone());
    for (name, back) in [("mdd", dms_core::io::read_mdd(&mdd, &faces).unwrap()), ("pc2", dms_core::io::read_pc2(&pc2, &faces).unwrap())] {
        assert_eq!(back.faces(), dec.faces(), "{name}");
        let bits = |s: &dms_core::Sequence| s.positions().iter().map(|p| p.map(f32::to_bits)).collect::<Vec<_>>();
        assert_eq!(bits(&back), bits(&dec), "{name}: positions");
        assert_eq!(back.frame_rate(), if name == "mdd" { Some(10.0) } else { None }, "{name}");
        let Some(TexCoords::PerCorner { values, corners }) = back.attributes().and_then(|a| a.uv.as_ref()) else { panic!("{name}: UVs") };
        for (t, f) in dec.faces().iter().enumerate() {
            for j in 0..3 {
                assert_ne!(corners[t][j], NONE);
                assert_eq!(values[corners[t][j] as usize].map(f32::to_bits), turned[f[j] as usize], "{name}: triangle {t} corner {j}");
            }
            assert_eq!(material(&back, t), material(&dec, t), "{name}: triangle {t}");
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
