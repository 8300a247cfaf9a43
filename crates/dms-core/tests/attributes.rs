//! UVs, materials, groups and material libraries through the whole pipeline: OBJ frames (and a
//! point cache with OBJ faces) -> encode -> decode (whole and base layer only) -> OBJ frames ->
//! read again. Triangles come back in the connectivity decoder's order, so attributes are
//! compared triangle by triangle, through a canonical rotation.

use dms_core::attributes::{Attributes, TexCoords, NONE};
use dms_core::container;
use dms_core::io::{open_input, read_obj_sequence, write_obj_sequence, write_pc2};
use dms_core::{EncoderConfig, Limits, ProgressiveDecoder};
use std::path::{Path, PathBuf};

/// A 6 x 4 grid of quads over 3 frames, with a UV seam down the middle (the right half's
/// corners use their own `vt`), two materials, two groups, faces before the first `usemtl`,
/// one face without UVs, and a degenerate and a duplicate face that validation removes.
fn write_frames(dir: &Path) -> Vec<PathBuf> {
    let (w, h) = (7u32, 5u32);
    let mut faces = String::new();
    faces.push_str("g left\n");
    for y in 0..h - 1 {
        for x in 0..w - 1 {
            if x == 3 && y == 0 {
                faces.push_str("g right\nusemtl red\n");
            }
            if x == 0 && y == 2 {
                faces.push_str("usemtl blue\n");
            }
            let v = |dx: u32, dy: u32| (y + dy) * w + x + dx + 1;
            let t = |dx: u32, dy: u32| if x >= 3 { w * h + (y + dy) * 4 + (x + dx - 3) + 1 } else { v(dx, dy) };
            let c = |dx, dy| format!("{}/{}", v(dx, dy), t(dx, dy));
            if x == 5 && y == 3 {
                faces.push_str(&format!("f {} {} {} {}\n", v(0, 0), v(1, 0), v(1, 1), v(0, 1)));
            } else {
                faces.push_str(&format!("f {} {} {} {}\n", c(0, 0), c(1, 0), c(1, 1), c(0, 1)));
            }
        }
    }
    faces.push_str("f 1/1 1/1 2/2\nf 1/1 2/2 9/9\n");
    let mut uv = String::new();
    for i in 0..w * h {
        uv.push_str(&format!("vt {} {}\n", (i % w) as f32 / 6.0, (i / w) as f32 * 0.25));
    }
    for i in 0..4 * h {
        uv.push_str(&format!("vt {} {}\n", 0.55 + (i % 4) as f32 * 0.15, (i / 4) as f32 * 0.2));
    }
    (0..3)
        .map(|f| {
            let mut text = String::from("# test\nmtllib grid.mtl\n");
            for i in 0..w * h {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                text.push_str(&format!("v {x} {y} {}\n", (x * 0.7 + f as f32 * 0.3).sin()));
            }
            text.push_str(&uv);
            text.push_str(&faces);
            let p = dir.join(format!("frame_{f}.obj"));
            std::fs::write(&p, text).unwrap();
            p
        })
        .collect()
}

type Keyed = Vec<([u32; 3], Vec<Option<[u32; 2]>>, String, String)>;

/// Each triangle with its corners' UV bits and its labels, from its smallest vertex on, sorted.
fn keyed(faces: &[[u32; 3]], a: &Attributes) -> Keyed {
    let mut out: Keyed = faces
        .iter()
        .enumerate()
        .map(|(t, f)| {
            let m = (0..3).min_by_key(|&k| f[k]).unwrap();
            let uv = |j: usize| match &a.uv {
                Some(TexCoords::PerVertex(v)) => Some(v[f[j] as usize].map(f32::to_bits)),
                Some(TexCoords::PerCorner { values, corners }) => match corners[t][j] {
                    NONE => None,
                    i => Some(values[i as usize].map(f32::to_bits)),
                },
                None => None,
            };
            let label = |l: &Option<dms_core::attributes::Labels>| {
                l.as_ref().map_or("?".to_string(), |l| match l.faces[t] {
                    NONE => "-".into(),
                    i => l.names[i as usize].clone(),
                })
            };
            let rot = [f[m], f[(m + 1) % 3], f[(m + 2) % 3]];
            (rot, (0..3).map(|k| uv((m + k) % 3)).collect(), label(&a.materials), label(&a.groups))
        })
        .collect();
    out.sort();
    out
}

fn decoder(file: &[u8]) -> ProgressiveDecoder {
    let mut d = ProgressiveDecoder::new(Limits::default());
    d.feed(0, file).unwrap();
    d
}

#[test]
fn obj_attributes_survive_encode_decode_and_write() {
    let dir = tempdir("obj");
    let paths = write_frames(&dir);
    let seq = read_obj_sequence(&paths).unwrap();
    assert_eq!((seq.cleanup().degenerate_faces, seq.cleanup().duplicate_faces), (1, 1));
    let a = seq.attributes().expect("attributes read");
    assert_eq!(a.material_libraries.iter().map(|l| l.name.as_str()).collect::<Vec<_>>(), ["grid.mtl"]);
    let want = keyed(seq.faces(), a);
    assert!(want.iter().any(|k| k.2 == "-") && want.iter().any(|k| k.1.contains(&None)));

    // The lazy reader gives the same attributes.
    let list = dir.join("frames.txt");
    std::fs::write(&list, paths.iter().map(|p| format!("{}\n", p.display())).collect::<String>()).unwrap();
    let lazy = open_input(list.to_str().unwrap(), None).unwrap();
    assert_eq!(lazy.attributes(), Some(a));

    let file = dms_core::encode_source(lazy.as_ref(), &EncoderConfig::default()).unwrap();
    let (pre, base) = container::parse_head(&file, &Limits::default()).unwrap();
    assert_eq!(pre.minor, 5, "attributes need 2.5, nothing of 2.6");
    assert!(!base.attributes.is_empty());

    // Whole file, and the base layer alone: the same attributes on the decoded triangles.
    for bytes in [&file[..], &file[..pre.base_len as usize]] {
        let d = decoder(bytes);
        assert_eq!(keyed(d.faces().unwrap(), d.attributes().unwrap()), want);
    }
    let mut d = decoder(&file);
    let out = dir.join("out");
    write_obj_sequence(&out, &dms_core::Reconstruction::new(&mut d).unwrap()).unwrap();
    let text = std::fs::read_to_string(out.join("frame_00001.obj")).unwrap();
    assert!(text.starts_with("mtllib grid.mtl\n") && text.contains("\nusemtl red\n") && text.contains("\ng right\n"));
    let back = read_obj_sequence(&dms_core::io::obj_files_in_dir(&out).unwrap()).unwrap();
    assert_eq!(keyed(back.faces(), back.attributes().unwrap()), want);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_point_cache_takes_the_attributes_of_its_faces_file() {
    let dir = tempdir("pc2");
    let paths = write_frames(&dir);
    let seq = read_obj_sequence(&paths).unwrap();
    let pc2 = dir.join("grid.pc2");
    write_pc2(&pc2, &seq).unwrap();
    let src = open_input(pc2.to_str().unwrap(), Some(&paths[0])).unwrap();
    assert_eq!(src.attributes(), seq.attributes());
    let file = dms_core::encode_source(src.as_ref(), &EncoderConfig::default()).unwrap();
    let d = decoder(&file);
    assert_eq!(keyed(d.faces().unwrap(), d.attributes().unwrap()), keyed(seq.faces(), seq.attributes().unwrap()));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_file_without_attributes_does_not_change() {
    let seq = dms_core::synth::twisting_cylinder(12, 8, 10);
    let plain = dms_core::encode(&seq, &EncoderConfig::default()).unwrap();
    let (pre, base) = container::parse_head(&plain, &Limits::default()).unwrap();
    assert!(base.attributes.is_empty());
    assert_eq!(pre.minor, 3, "a file without attributes or prediction is a 2.3 file");
    assert_eq!(decoder(&plain).attributes(), None);
    // Per-vertex UVs: only the base layer grows, by the ATTR section; the chunks are the same.
    // As exporters write them: decimal text.
    let text = |x: f32| format!("{x:.4}").parse::<f32>().unwrap();
    let uv: Vec<[f32; 2]> = (0..seq.vertex_count()).map(|i| [text((i % 12) as f32 / 12.0), text((i / 12) as f32 / 8.0)]).collect();
    let with = seq.clone().with_attributes(Attributes { uv: Some(TexCoords::PerVertex(uv)), ..Attributes::default() });
    let file = dms_core::encode(&with, &EncoderConfig::default()).unwrap();
    let (pre2, base2) = container::parse_head(&file, &Limits::default()).unwrap();
    assert_eq!(file.len() - plain.len(), 8 + base2.attributes.len());
    assert_eq!(&file[pre2.base_len as usize..], &plain[pre.base_len as usize..]);
    // 96 UVs of 8 bytes raw.
    assert!(base2.attributes.len() < 96 * 8 / 2, "{} bytes", base2.attributes.len());
    assert_eq!(decoder(&file).attributes(), with.attributes());
}

#[test]
fn bad_texture_coordinates_name_the_line() {
    let dir = tempdir("bad");
    let cases = [
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/2 3/1\n", 5, "texture coordinate 2 used, but the file has 1"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/-2 2/1 3/1\n", 5, "texture coordinate index -2"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 nan\nf 1/1 2/1 3/1\n", 4, "texture coordinate 1 is not finite"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt\nf 1 2 3\n", 4, "needs a coordinate"),
    ];
    for (text, line, msg) in cases {
        let p = dir.join("a.obj");
        std::fs::write(&p, text).unwrap();
        let e = read_obj_sequence(&[p]).unwrap_err();
        assert_eq!(e.location.line, Some(line), "{e}");
        assert!(e.to_string().contains(msg), "{e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn tempdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dms-attributes-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}
