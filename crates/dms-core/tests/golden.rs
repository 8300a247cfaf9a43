//! Format stability: files written by earlier builds must keep decoding (meshoptimizer's
//! versioned blobs). `tests/data/v2/` is only ever added to, never regenerated: a failure here
//! means a change broke compatibility with existing files. Version 1 (pre-release builds only;
//! its basis columns were not progressive) is refused with a clear error: `tests/data/v1/`.

use dms_core::{decode, encode, io, synth, EncoderConfig, Limits, SgwtConfig, Trajectories, Transform};
use std::path::PathBuf;

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/v2").join(name)
}

fn fixtures() -> Vec<(&'static str, EncoderConfig)> {
    vec![
        ("cylinder-lifting.dms", EncoderConfig::default().with_trajectories(Trajectories::PerAxis)),
        // Written by 2.0 (coder 2: adaptive contexts); the same configuration now writes coder 3.
        ("cylinder-joint.dms", EncoderConfig::default()),
        ("cylinder-siblings.dms", EncoderConfig::default()),
        ("cylinder-sgwt.dms", EncoderConfig::default().with_transform(Transform::Sgwt(SgwtConfig::default()))),
        ("cylinder-range.dms", EncoderConfig::default().with_coder(dms_core::Coder::Range).with_quant_bits(10)),
        // Written by 2.2: the staged lifting prediction (transform 3); earlier lifting files are 2.
        ("cylinder-staged.dms", EncoderConfig::default()),
        // Written by 2.2 before 2.3 added the frame rate: two clusters, a chunk per band.
        ("cylinder-2.2-bands.dms", EncoderConfig::default().with_clusters(dms_core::Clusters::Fixed(2)).with_min_cluster_len(4).with_band_chunks(true)),
        // Written by 2.4: clusters predicted from a key cluster (CLUP).
        ("cylinder-2.4-predicted.dms", EncoderConfig::default().with_clusters(dms_core::Clusters::Fixed(3)).with_min_cluster_len(4).with_prediction(true)),
        // Written by 2.5: UVs per corner, materials, a group and a library with its text (ATTR), of
        // `textured`; `.expected.obj` is its decoded frame 0 as `write_obj_sequence` wrote it.
        ("cylinder-2.5-attributes.dms", EncoderConfig::default()),
    ]
}

/// The fixtures' cylinder with attributes: UVs wrapping around it (the seam column has two),
/// two materials (the first faces have none) and a group, and a material library.
fn textured(seq: dms_core::Sequence) -> dms_core::Sequence {
    use dms_core::attributes::{Attributes, Labels, MaterialLibrary, TexCoords, NONE};
    let n = seq.vertex_count() as u32;
    let mut values: Vec<[f32; 2]> = (0..n).map(|v| [(v % 8) as f32 / 8.0, (v / 8) as f32 / 9.0]).collect();
    values.extend((0..10).map(|r| [1.0, r as f32 / 9.0]));
    let corners = seq
        .faces()
        .iter()
        .map(|f| {
            let wraps = f.iter().any(|&v| v % 8 == 7);
            f.map(|v| if wraps && v % 8 == 0 { n + v / 8 } else { v })
        })
        .collect();
    let t = seq.faces().len();
    let materials = Labels { names: vec!["skin".into(), "cloth".into()], faces: (0..t).map(|k| [NONE, 0, 1][k * 3 / t]).collect() };
    let groups = Labels { names: vec!["body".into()], faces: vec![0; t] };
    seq.with_attributes(Attributes {
        uv: Some(TexCoords::PerCorner { values, corners }),
        materials: Some(materials),
        groups: Some(groups),
        material_libraries: vec![MaterialLibrary { name: "cylinder.mtl".into(), text: Some("newmtl skin\nmap_Kd skin.png\nnewmtl cloth\n".into()) }],
        uv_origin: Default::default(),
    })
}

/// Writes fixtures that do not exist yet (never overwrites): `cargo test --release --test golden -- --ignored`.
#[test]
#[ignore]
fn add_missing_fixtures() {
    let seq = synth::twisting_cylinder(8, 10, 16);
    for (name, cfg) in fixtures() {
        let path = data(name);
        if path.exists() {
            continue;
        }
        let input = if name.contains("attributes") { textured(seq.clone()) } else { seq.clone() };
        let bytes = encode(&input, &cfg).unwrap();
        std::fs::write(&path, &bytes).unwrap();
        let dec = decode(&bytes, &Limits::default()).unwrap();
        io::write_pc2(&path.with_extension("expected.pc2"), &dec).unwrap();
        if dec.attributes().is_some() {
            let dir = path.with_extension("out");
            io::write_obj_sequence(&dir, &dec.with_positions(dec.frame(0).to_vec()).unwrap()).unwrap();
            std::fs::rename(dir.join("frame_00001.obj"), path.with_extension("expected.obj")).unwrap();
            std::fs::remove_dir_all(&dir).unwrap();
        }
    }
    io::write_obj_sequence(&data("cylinder-faces"), &synth::twisting_cylinder(8, 10, 1)).ok();
}

#[test]
fn v1_files_are_refused_by_version() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/v1");
    for name in ["cylinder-lifting.dms", "cylinder-sgwt.dms", "cylinder-range.dms"] {
        let bytes = std::fs::read(dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let err = decode(&bytes, &Limits::default()).unwrap_err();
        assert!(matches!(err, dms_core::Error::UnsupportedVersion { found: 1, max: 2 }), "{name}: {err}");
    }
}

#[test]
fn v2_fixtures_decode_to_their_recorded_output() {
    let faces = data("cylinder-faces/frame_00001.obj");
    for (name, _) in fixtures() {
        let bytes = std::fs::read(data(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let dec = decode(&bytes, &Limits::default()).unwrap_or_else(|e| panic!("{name}: {e}"));
        let want = io::read_pc2(&data(name).with_extension("expected.pc2"), &faces).unwrap();
        assert_eq!(dec.positions().len(), want.positions().len(), "{name}");
        // Tolerance, not bits: matrix products may use FMA on some CPUs.
        let worst = dec.positions().iter().zip(want.positions()).flat_map(|(a, b)| (0..3).map(move |k| (a[k] - b[k]).abs())).fold(0.0f32, f32::max);
        assert!(worst < 1e-5, "{name}: decoded output moved by {worst}");
        // Attributes are lossless: frame 0 as OBJ, but for its positions, is what was recorded.
        if dec.attributes().is_some() {
            let dir = std::env::temp_dir().join(format!("dms-golden-{}", std::process::id()));
            io::write_obj_sequence(&dir, &dec.with_positions(dec.frame(0).to_vec()).unwrap()).unwrap();
            // Positions and the normals computed from them are compared above, within tolerance.
            let not_v = |t: String| t.lines().filter(|l| !l.starts_with("v ") && !l.starts_with("vn ")).map(str::to_string).collect::<Vec<_>>();
            let got = not_v(std::fs::read_to_string(dir.join("frame_00001.obj")).unwrap());
            let want = not_v(std::fs::read_to_string(data(name).with_extension("expected.obj")).unwrap());
            std::fs::remove_dir_all(&dir).unwrap();
            assert!(got.len() > 200 && got == want, "{name}: attributes differ from the recorded OBJ");
        }
    }
}

/// Both adaptive CSPECK coders stay covered, 2.0's (coder 2) and 2.1's sibling contexts (3),
/// and both lifting predictions, from even neighbours (up to 2.1) and staged (2.2).
#[test]
fn fixtures_cover_every_coder_and_transform() {
    use dms_core::container::{self, TransformSpec};
    let header = |name: &str| {
        let bytes = std::fs::read(data(name)).unwrap();
        dms_core::container::parse_head(&bytes, &Limits::default()).unwrap().1.header
    };
    let got: Vec<u8> = fixtures().iter().map(|(name, _)| container::coder_id(header(name).coder)).collect();
    assert_eq!(got, [2, 2, 3, 2, 0, 3, 3, 3, 3]);
    let staged: Vec<Option<bool>> = fixtures()
        .iter()
        .map(|(name, _)| match header(name).transform {
            TransformSpec::Lifting { staged, .. } => Some(staged),
            _ => None,
        })
        .collect();
    assert_eq!(staged, [Some(false), Some(false), Some(false), None, Some(false), Some(true), Some(true), Some(true), Some(true)]);
    // Only the 2.4 file has predicted clusters (and says 2.4), only the 2.5 file attributes;
    // every other one is laid out as its version wrote it.
    for (name, _) in fixtures() {
        let bytes = std::fs::read(data(name)).unwrap();
        let (pre, base) = dms_core::container::parse_head(&bytes, &Limits::default()).unwrap();
        assert_eq!(base.attributes.is_empty(), !name.contains("2.5"), "{name}");
        let keys = base.keys;
        if name.contains("2.4") {
            assert_eq!((pre.minor, keys), (4, vec![None, Some(0), Some(0)]), "{name}");
        } else if name.contains("2.5") {
            assert_eq!((pre.minor, keys), (5, vec![]), "{name}");
        } else {
            assert!(pre.minor < 4 && keys.is_empty(), "{name}");
        }
    }
}

/// Written by 2.6 from the fuzz seeds (`dms_core::fuzzing::seed_files`'s
/// `two-streams`, whose streams rule starts at 0 coefficients, since the public encoder splits
/// only clusters of a million): a 5 x 5 grid of 20 frames, its two band groups each split by
/// signal into two CSPECK streams. `grid-faces/` holds its triangles for the PC2.
#[test]
fn split_streams_of_2_6_decode_to_their_recorded_output() {
    let name = "grid-2.6-split.dms";
    let bytes = std::fs::read(data(name)).unwrap();
    let (pre, base) = dms_core::container::parse_head(&bytes, &Limits::default()).unwrap();
    assert_eq!((pre.minor, base.clusters[0].groups, base.clusters[0].split), (6, 2, 2));
    let streams: std::collections::BTreeSet<u8> = base.chunks.iter().map(|c| c.group).collect();
    assert_eq!(streams.into_iter().collect::<Vec<_>>(), [0, 1, 2, 3]);
    let dec = decode(&bytes, &Limits::default()).unwrap();
    let want = io::read_pc2(&data("grid-2.6-split.expected.pc2"), &data("grid-faces/frame_00001.obj")).unwrap();
    let worst = dec.positions().iter().zip(want.positions()).flat_map(|(a, b)| (0..3).map(move |k| (a[k] - b[k]).abs())).fold(0.0f32, f32::max);
    assert!(dec.positions().len() == want.positions().len() && worst < 1e-5, "{name}: decoded output moved by {worst}");
}

#[test]
fn encoding_is_deterministic() {
    let seq = synth::twisting_cylinder(10, 12, 20);
    for (name, cfg) in fixtures() {
        assert_eq!(encode(&seq, &cfg).unwrap(), encode(&seq, &cfg).unwrap(), "{name}");
    }
}

/// 2.3's RATE section: written when the source has a rate, read back into the header and
/// `FileInfo`; absent in 2.2 files (whose other bytes are laid out the same); a rate outside
/// `FPS_RANGE` is a format error.
#[test]
fn frame_rate_is_recorded_from_2_3_on() {
    use dms_core::{container, source::Overridden, ProgressiveDecoder};
    let seq = synth::twisting_cylinder(8, 10, 16);
    let src = Overridden { frame_rate: Some(24.0), ..Overridden::of(&seq) };
    let bytes = dms_core::encode_source(&src, &EncoderConfig::default()).unwrap();
    let (pre, base) = container::parse_head(&bytes, &Limits::default()).unwrap();
    assert_eq!((pre.major, pre.minor, base.header.fps), (2, 3, Some(24.0)));
    let mut d = ProgressiveDecoder::new(Limits::default());
    d.feed(0, &bytes).unwrap();
    assert_eq!(d.info().unwrap().fps, Some(24.0));
    // Without a rate: no RATE section, 8 + 8 bytes smaller, same positions.
    let plain = encode(&seq, &EncoderConfig::default()).unwrap();
    assert_eq!(plain.len() + 16, bytes.len());
    let (a, b) = (decode(&plain, &Limits::default()).unwrap(), decode(&bytes, &Limits::default()).unwrap());
    assert_eq!(a.positions(), b.positions());
    assert_eq!((a.frame_rate(), b.frame_rate()), (None, Some(24.0)), "decode keeps the rate");
    for (name, _) in fixtures() {
        let old = std::fs::read(data(name)).unwrap();
        assert_eq!(container::parse_head(&old, &Limits::default()).unwrap().1.header.fps, None, "{name}");
    }
    // A rate out of range, written with valid checksums, is refused by name.
    let mut bad = base.clone();
    bad.header.fps = Some(0.0);
    let chunks: Vec<&[u8]> = base.chunks.iter().map(|c| &bytes[c.offset as usize..(c.offset + c.len as u64) as usize]).collect();
    let e = decode(&container::write(&bad, &chunks), &Limits::default()).unwrap_err().to_string();
    assert!(e.contains("frame rate 0"), "{e}");
}
