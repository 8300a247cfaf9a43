//! Fuzz harnesses (rav1e's `src/fuzzing.rs` pattern): the bodies of the cargo-fuzz targets in
//! `fuzz/fuzz_targets/`, kept in the crate so that they build with it and so that
//! `tests/fuzz_harness.rs` runs them on every CI run (a fixed set of inputs; the coverage-guided
//! search is `cargo +nightly fuzz run TARGET`, see the README). Each harness takes arbitrary
//! bytes and must return without panicking, whatever they hold (`progressive` and
//! `connectivity` also check what comes out); the decoders' allocations are
//! bounded by [`Limits`], which the harnesses keep small so that a hostile size shows up as an
//! error, not as an out-of-memory abort.
//!
//! Behind the `fuzzing` feature: nothing here is part of the library's API.

use crate::config::{Clusters, Coder, EncoderConfig, Limits, Transform};
use crate::container::{self, BaseLayer, TransformSpec, PREAMBLE_LEN};
use crate::progressive::{decode, decode_prefix, ProgressiveDecoder, Want};
use crate::synth::twisting_cylinder;
use std::sync::OnceLock;

/// Limits for hostile input, far above the seeds (25 vertices, 20 frames) and far below the
/// defaults: what a hostile size gets past them costs milliseconds, not the fuzzer's time.
/// 2^13 positions keep every synthesis on one thread (`pca::synthesize` splits from 2^14):
/// with 2^16, thread starts and the synthesis of claimed sizes were 30 % of `raw_file`'s time.
pub fn limits() -> Limits {
    Limits { max_positions: 1 << 13, max_vertices: 1 << 12, max_triangles: 1 << 13, max_frames: 1 << 10, max_bytes: 1 << 20 }
}

/// Raw bytes as a `.dms` file: whole, as a prefix, and through the progressive decoder fed in
/// pieces (sizes from the last byte's low bits), with a partial apply and a reconstruction at
/// the end. With the last byte's high bit set, the preamble's and the base layer's checksums
/// are made valid first, so that the base layer's parser sees the bytes; [`resealed_file`]
/// reaches the chunks' decoders.
pub fn raw_file(data: &[u8]) {
    let limits = limits();
    let last = data.last().copied().unwrap_or(0);
    let mut file = data.to_vec();
    if last & 0x80 != 0 && file.len() >= PREAMBLE_LEN {
        let base_len = u64::from_le_bytes(file[8..16].try_into().unwrap_or_default());
        let end = usize::try_from(base_len).unwrap_or(usize::MAX).clamp(PREAMBLE_LEN, file.len());
        let base_crc = container::crc32(&file[PREAMBLE_LEN..end]);
        file[24..28].copy_from_slice(&base_crc.to_le_bytes());
        let pre_crc = container::crc32(&file[..28]);
        file[28..32].copy_from_slice(&pre_crc.to_le_bytes());
    }
    let _ = decode(&file, &limits);
    let _ = decode_prefix(&file, &limits);
    feed_in_pieces(&file, 1 + (last & 0x7f) as usize * 7, false);
}

/// A seed file picked by `data[0]`, its parsed base layer and chunks mutated by the rest of
/// `data`, then written again with valid checksums (`container::write`), so that the header
/// checks, the connectivity, side-info and CSPECK decoders and the transforms all see the
/// garbage. Then one of three, by `data[0] / 16 % 3`: decoded whole, decoded as a prefix, or
/// fed to the progressive decoder in pieces (in reverse order when `data[1]` is odd). One
/// decode an input, not all three: they share the parsing and model building that are most
/// of an input's time, and three times the inputs explore more mutations.
pub fn resealed_file(data: &[u8]) {
    let seeds = seeds();
    let Some((&pick, ops)) = data.split_first() else { return };
    let Some(seed) = seeds.get(pick as usize % seeds.len()) else { return };
    let limits = limits();
    let Ok((_, mut base)) = container::parse_head(seed, &limits) else { return };
    let mut chunks: Vec<Vec<u8>> = base
        .chunks
        .iter()
        .filter_map(|c| seed.get(c.offset as usize..(c.offset + c.len as u64) as usize).map(<[u8]>::to_vec))
        .collect();
    let reverse = ops.first().is_some_and(|b| b & 1 == 1);
    for op in ops.chunks(4) {
        mutate(&mut base, &mut chunks, op);
    }
    let refs: Vec<&[u8]> = chunks.iter().map(Vec::as_slice).collect();
    let file = container::write(&base, &refs);
    match pick / 16 % 3 {
        0 => drop(decode(&file, &limits)),
        1 => {
            let cut = ops.get(2).map_or(file.len(), |&b| file.len() * (b as usize + 1) / 256);
            drop(decode_prefix(file.get(..cut).unwrap_or(&file), &limits));
        }
        _ => feed_in_pieces(&file, 1 + ops.get(3).map_or(64, |&b| b as usize * 13), reverse),
    }
}

/// The progressive decoder fed a seed file (picked by `data[0]`) in byte ranges chosen by the
/// rest of `data`, three bytes a range: where it starts, how long it is and whether its bytes
/// are garbage (a flipped copy, only past the base layer: a bad base layer is fatal by design).
/// Then the whole file once more, correct. Whatever the ranges, their order, overlaps and
/// garbage, the result must be the sequential decode of the file, bit for bit: garbage fails a
/// chunk's checksum and is replaced by the bytes that come later. A player draws along: after
/// each range a frame as shown and one step of its cluster's refresh; once the file is whole,
/// refreshed to the end, the frame shown is the whole decode's.
pub fn progressive(data: &[u8]) {
    static REFERENCE: OnceLock<Vec<Option<Vec<[f32; 3]>>>> = OnceLock::new();
    let seeds = seeds();
    let reference =
        REFERENCE.get_or_init(|| seeds.iter().map(|f| decode(f, &limits()).ok().map(|s| s.positions().to_vec())).collect());
    let Some((&pick, ops)) = data.split_first() else { return };
    let k = pick as usize % seeds.len();
    let (Some(file), Some(Some(expected))) = (seeds.get(k), reference.get(k)) else { return };
    let Ok(pre) = container::parse_preamble(file, &limits()) else { return };
    let len = file.len();
    let mut d = ProgressiveDecoder::new(limits());
    // At most 64 ranges: libFuzzer grows inputs to its length limit, and past a few dozen
    // ranges each one costs a feed without reaching new code.
    for op in ops.chunks_exact(3).take(64) {
        let start = u16::from_le_bytes([op[0], op[1]]) as usize * len / 65536;
        let end = (start + 1 + (op[2] & 0x7f) as usize * (len / 128 + 1)).min(len);
        let garbage = op[2] & 0x80 != 0 && start as u64 >= pre.base_len;
        let bytes: Vec<u8> = file[start..end].iter().map(|&b| if garbage { b ^ 0x5a } else { b }).collect();
        assert!(d.feed(start as u64, &bytes).is_ok(), "a correct head was refused");
        let _ = d.next_wanted();
        if let Some(n) = d.info().map(|i| i.vertices) {
            let mut frame = vec![[0.0f32; 3]; n];
            let _ = d.frame_shown(op[0] as usize, &mut frame);
            let _ = d.refresh(op[0] as usize);
        }
    }
    assert!(d.feed(0, file).is_ok(), "the whole file was refused");
    assert!(d.is_complete(), "the whole file was fed but chunks are missing");
    let got = d.frames().map(<[[f32; 3]]>::to_vec);
    assert!(got.as_ref() == Some(expected), "range-fed decode differs from the sequential one");
    // A window of the complete file is the same frames of the whole decode.
    let (Some(info), Some(&a)) = (d.info(), ops.first()) else { return };
    let (f, n) = (info.frames, info.vertices);
    let start = a as usize % f;
    let end = (start + 1 + ops.get(1).map_or(0, |&b| b as usize % 8)).min(f);
    let mut steps = 0;
    while d.refresh(start).and_then(Result::ok).is_some_and(|r| r != crate::Refresh::Current) {
        steps += 1;
        assert!(steps <= 2 * n.max(64), "a refresh that does not end");
    }
    let mut frame = vec![[0.0f32; 3]; n];
    assert!(d.frame_shown(start, &mut frame).is_some_and(|r| r.is_ok()), "no frame shown");
    assert!(Some(&frame[..]) == expected.get(start * n..(start + 1) * n), "the frame shown, refreshed, differs from the whole decode");
    let window = d.window(start..end).and_then(Result::ok);
    assert!(window.as_deref() == expected.get(start * n..end * n), "a window differs from the whole decode");
}

/// The connectivity decoder on raw bytes, vertex and triangle counts from the first four.
pub fn connectivity(data: &[u8]) {
    if data.len() < 4 {
        return;
    }
    let n = u16::from_le_bytes([data[0], data[1]]) as usize;
    let faces = u16::from_le_bytes([data[2], data[3]]) as usize;
    if let Ok(tris) = crate::connectivity::decode(&data[4..], n, faces) {
        assert!(tris.len() <= faces && tris.iter().flatten().all(|&v| (v as usize) < n), "decoded triangles out of range");
    }
}

/// The ATTR decoder on raw bytes, for the triangles of [`attribute_seed`]'s mesh as the
/// connectivity decoder gives them; what decodes must code again to the same attributes.
pub fn attributes(data: &[u8]) {
    static MESH: OnceLock<(usize, Vec<[u32; 3]>)> = OnceLock::new();
    let (n, faces) = MESH.get_or_init(|| {
        let seq = attribute_seed();
        let conn = crate::connectivity::encode(seq.vertex_count(), seq.faces());
        let faces = crate::connectivity::decode(&conn, seq.vertex_count(), seq.faces().len()).unwrap_or_default();
        (seq.vertex_count(), faces)
    });
    if let Ok(a) = crate::attributes::decode(data, *n, faces, 0) {
        let again = crate::attributes::encode(faces, &a, faces);
        assert!(crate::attributes::decode(&again, *n, faces, 0).ok().as_ref() == Some(&a), "decoded attributes do not code again to themselves");
    }
}

/// [`crate::synth::textured_cylinder`] (4 rings of 6, 12 frames) with one corner without a
/// UV: the seed of the attribute paths (per-corner UVs with a seam and a gap, materials with
/// faces before the first, a group, a library by name and one with its text).
pub fn attribute_seed() -> crate::Sequence {
    use crate::attributes::{MaterialLibrary, TexCoords, NONE};
    let seq = crate::synth::textured_cylinder(4, 6, 12);
    let mut a = seq.attributes().cloned().unwrap_or_default();
    if let Some(TexCoords::PerCorner { corners, .. }) = &mut a.uv {
        corners[1][2] = NONE;
    }
    a.material_libraries.push(MaterialLibrary { name: "skin.mtl".into(), text: Some("newmtl skin\nmap_Kd skin.png\n".into()) });
    seq.with_attributes(a)
}

/// The OBJ parser on raw text (one file: the positions and triangles it defines, then the
/// sequence checks a one-frame input gets).
pub fn obj(data: &[u8]) {
    let _ = crate::io::obj::parse_one(data);
}

/// Feeds `file` to a [`ProgressiveDecoder`] in `piece`-byte ranges (last first if `reverse`),
/// asking what it wants between pieces, then applies what is partial and reconstructs.
fn feed_in_pieces(file: &[u8], piece: usize, reverse: bool) {
    let mut d = ProgressiveDecoder::new(limits());
    let mut starts: Vec<usize> = (0..file.len()).step_by(piece.max(1)).collect();
    if reverse {
        starts.reverse();
    }
    for s in starts {
        let end = (s + piece).min(file.len());
        if d.feed(s as u64, &file[s..end]).is_err() {
            return;
        }
        let _ = d.next_wanted();
        let _ = d.wanted(Want::Kg(1.0));
    }
    d.apply_partial();
    let _ = d.frames();
    let _ = d.sequence();
}

/// One mutation of the parsed file, from four bytes: what to touch (`op[0]`), where and how.
fn mutate(base: &mut BaseLayer, chunks: &mut [Vec<u8>], op: &[u8]) {
    let at = |i: usize| op.get(i).copied().unwrap_or(0);
    let (what, pos, val) = (at(0), u16::from_le_bytes([at(1), at(2)]) as usize, at(3));
    let flip = |v: &mut Vec<u8>| {
        if !v.is_empty() {
            let i = pos % v.len();
            v[i] ^= val | 1;
        }
    };
    let h = &mut base.header;
    match what % 16 {
        // Files with attributes: odd values damage those (seeds without keep their meaning).
        0 if val & 1 == 1 && !base.attributes.is_empty() => flip(&mut base.attributes),
        0 => flip(&mut base.connectivity),
        1 => {
            let k = pos % base.side.len().max(1);
            if let Some(s) = base.side.get_mut(k) {
                flip(s);
            }
        }
        2..=4 => {
            let k = val as usize % chunks.len().max(1);
            if let Some(c) = chunks.get_mut(k) {
                flip(c);
            }
        }
        5 => {
            let k = val as usize % chunks.len().max(1);
            if let Some(c) = chunks.get_mut(k) {
                c.truncate(pos % (c.len() + 1));
            }
        }
        6 => match val % 4 {
            0 => h.vertices = h.vertices.wrapping_add(pos as u32 % 5).wrapping_sub(2),
            1 => h.frames = h.frames.wrapping_add(pos as u32 % 5).wrapping_sub(2),
            2 => h.triangles = h.triangles.wrapping_add(pos as u32 % 5).wrapping_sub(2),
            _ => h.levels = pos as u8,
        },
        7 => match val % 4 {
            0 => h.step = f64::from_bits(h.step.to_bits() ^ (1u64 << (pos % 64))),
            1 => h.side_step = f64::from_bits(h.side_step.to_bits() ^ (1u64 << (pos % 64))),
            2 => h.quant_bits = pos as u8,
            _ => h.coder = Coder::ALL[pos % Coder::ALL.len()],
        },
        8 => {
            let i = pos % h.weights.len().max(1);
            if let Some(w) = h.weights.get_mut(i) {
                *w = f32::from_bits(w.to_bits() ^ (1u32 << (val % 32)));
            }
        }
        9 => {
            h.transform = match (h.transform, val % 3) {
                (TransformSpec::Lifting { levels, staged }, 0) => TransformSpec::Lifting { levels: levels ^ (pos as u8 % 8), staged },
                (TransformSpec::Lifting { levels, staged }, 1) => TransformSpec::Lifting { levels, staged: !staged },
                (TransformSpec::Sgwt { scales, order, dual_order, k, lambda_max }, _) => {
                    TransformSpec::Sgwt { scales: scales ^ (pos as u8 % 4), order, dual_order: dual_order ^ val as u16, k, lambda_max }
                }
                (t, _) => t,
            };
            h.joint ^= pos % 2 == 1;
        }
        10 | 11 => {
            let k = val as usize % base.clusters.len().max(1);
            if let Some(c) = base.clusters.get_mut(k) {
                match pos % 6 {
                    0 => c.start = c.start.wrapping_add(1 + (pos >> 3) as u32 % 3),
                    1 => c.len = c.len.wrapping_add((pos >> 3) as u32 % 5).wrapping_sub(2),
                    2 => c.components[(pos >> 3) % 3] ^= 1 + (pos >> 5) as u16,
                    3 => c.planes ^= 1 + (pos >> 3) as u8 % 31,
                    4 if pos & 8 == 0 => c.groups ^= 1 + (pos >> 4) as u8 % 3,
                    // Streams per band group: any power of two the byte holds (1 to 128).
                    4 => c.split = 1 << ((pos >> 4) % 8),
                    _ => c.components[0] = c.components[0].wrapping_add(pos as u16 >> 3),
                }
            }
        }
        12 | 13 => {
            let k = val as usize % base.chunks.len().max(1);
            if let Some(r) = base.chunks.get_mut(k) {
                match pos % 5 {
                    0 => r.cluster ^= 1 + (pos >> 3) as u16 % 3,
                    1 => r.group ^= 1 + (pos >> 3) as u8 % 3,
                    2 => r.level ^= 1 + (pos >> 3) as u8 % 31,
                    3 => r.span ^= 1 + (pos >> 3) as u8 % 7,
                    _ => r.kg_after = f32::from_bits(r.kg_after.to_bits() ^ (1 << ((pos >> 3) % 32))),
                }
            }
        }
        14 => {
            // Swap two chunks' bytes (the index keeps its records).
            let (a, b) = (pos % chunks.len().max(1), val as usize % chunks.len().max(1));
            if a != b && a < chunks.len() && b < chunks.len() {
                chunks.swap(a, b);
            }
        }
        _ => {
            let k = val as usize % chunks.len().max(1);
            if let Some(c) = chunks.get_mut(k) {
                let i = pos % (c.len() + 1);
                c.insert(i, val);
            }
        }
    }
}

/// The seed files, by name: small sequences (a 4 x 6 twisting cylinder of 12 frames, a 5 x 5
/// waving grid of 20) encoded with every coder (speck, speck-adaptive, range), transform (lifting
/// with 1 to 4 levels, SGWT, none) and chunk layout the encoder writes: one stream per cluster,
/// band chunks, two streams, several clusters (fixed K, `max_cluster_len`), budget-cut files
/// (bytes, KG, kept planes), per-axis and joint PCA, and a file with attributes (ATTR). At q = 10 (a few hundred bytes to 3 KB, 8
/// to 12 levels) so that a fuzz input costs a fraction of a millisecond. `resealed_file` and
/// `progressive` pick among them by their first byte; `raw_file`'s seed corpus is these files
/// as written by `tests/fuzz_harness.rs` (`write_seeds`, ignored) to `fuzz/seeds/raw_file/`.
pub fn seed_files() -> Vec<(&'static str, Vec<u8>)> {
    use crate::config::{Budget, Components, SgwtConfig, Trajectories};
    let cylinder = twisting_cylinder(4, 6, 12);
    let grid = crate::synth::waving_grid(5, 5, 20);
    let textured = attribute_seed();
    let base = EncoderConfig { quant_bits: 10, min_cluster_len: 4, ..Default::default() };
    let sgwt = Transform::Sgwt(SgwtConfig { scales: 2, k: 20.0, order: 12, dual_order: 24 });
    let (per_axis, joint) = (Some(Trajectories::PerAxis), Some(Trajectories::Joint));
    let seeds: [(&str, &crate::sequence::Sequence, EncoderConfig); 17] = [
        ("lifting-adaptive-joint", &cylinder, base.clone()),
        ("lifting-speck-peraxis-k2", &cylinder, EncoderConfig { coder: Coder::Speck, trajectories: per_axis, clusters: Clusters::Fixed(2), ..base.clone() }),
        ("lifting-range", &cylinder, EncoderConfig { coder: Coder::Range, ..base.clone() }),
        ("lifting1-adaptive-bands", &cylinder, EncoderConfig { transform: Transform::Lifting { levels: 1 }, band_chunks: true, ..base.clone() }),
        ("lifting-speck-bands-peraxis", &grid, EncoderConfig { coder: Coder::Speck, band_chunks: true, trajectories: per_axis, ..base.clone() }),
        ("none-speck", &cylinder, EncoderConfig { transform: Transform::None, coder: Coder::Speck, ..base.clone() }),
        ("none-range-peraxis", &grid, EncoderConfig { transform: Transform::None, coder: Coder::Range, trajectories: per_axis, ..base.clone() }),
        ("none-adaptive-p1", &cylinder, EncoderConfig { transform: Transform::None, components: Components::Fixed(1), ..base.clone() }),
        ("sgwt-adaptive-peraxis", &cylinder, EncoderConfig { transform: sgwt, ..base.clone() }),
        ("sgwt-range-joint", &grid, EncoderConfig { transform: sgwt, coder: Coder::Range, trajectories: joint, ..base.clone() }),
        ("sgwt-speck-bands", &cylinder, EncoderConfig { transform: sgwt, coder: Coder::Speck, band_chunks: true, ..base.clone() }),
        ("clusters-max5", &grid, EncoderConfig { max_cluster_len: 5, min_cluster_len: 3, prediction: true, ..base.clone() }),
        ("budget-bytes", &grid, EncoderConfig { budget: Some(Budget::Bytes(900)), ..base.clone() }),
        ("budget-kg-speck-k2", &cylinder, EncoderConfig { coder: Coder::Speck, budget: Some(Budget::Kg(1.0)), clusters: Clusters::Fixed(2), prediction: true, ..base.clone() }),
        ("planes4-speck", &grid, EncoderConfig { coder: Coder::Speck, planes: Some(4), ..base.clone() }),
        ("two-streams", &grid, base.clone()),
        ("attributes", &textured, base.clone()),
    ];
    seeds
        .into_iter()
        .map(|(name, seq, cfg)| {
            let file = if name == "two-streams" {
                crate::encode::encode_streams_from(seq, &cfg, crate::encode::Streams { from: 0, split: 2 })
            } else {
                crate::encode::encode(seq, &cfg)
            };
            (name, file.unwrap_or_else(|e| panic!("fuzz seed {name}: {e}")))
        })
        .collect()
}

/// The seed corpus of every target, as `(target, name, bytes)`: `raw_file` the [`seed_files`]
/// themselves; `resealed_file` and `progressive` each seed unmutated and whole (its pick byte,
/// then a few ranges); `connectivity` the seeds' two meshes coded; `attributes` the ATTR
/// payload of [`attribute_seed`]; `obj` small OBJ texts.
/// `tests/fuzz_harness.rs` (`write_seeds`, ignored) writes them to `fuzz/seeds/TARGET/`.
pub fn seed_inputs() -> Vec<(&'static str, String, Vec<u8>)> {
    let mut out = Vec::new();
    for (k, (name, file)) in seed_files().into_iter().enumerate() {
        let k = k as u8;
        // Whole, as a prefix (the whole file: no cut byte) and in pieces, last first.
        out.push(("resealed_file", format!("{k:02}-{name}"), vec![k]));
        out.push(("resealed_file", format!("{k:02}-{name}-prefix"), vec![k + 16]));
        out.push(("resealed_file", format!("{k:02}-{name}-reversed"), vec![k + 32, 1, 255, 0]));
        // In one range; then the second half, garbage, and the first half.
        out.push(("progressive", format!("{k:02}-{name}"), vec![k, 0, 0, 0x7f]));
        out.push(("progressive", format!("{k:02}-{name}-halves"), vec![k, 0, 0x80, 0x7f, 0, 0xc0, 0xc0, 0, 0, 0x40]));
        out.push(("raw_file", format!("{k:02}-{name}.dms"), file));
    }
    let meshes = [twisting_cylinder(4, 6, 12), crate::synth::waving_grid(5, 5, 20)];
    for (name, seq) in ["cylinder", "grid"].into_iter().zip(&meshes) {
        let (n, faces) = (seq.vertex_count(), seq.faces());
        let mut bytes = [n as u16, faces.len() as u16].map(u16::to_le_bytes).concat();
        bytes.extend(crate::connectivity::encode(n, faces));
        out.push(("connectivity", name.to_string(), bytes));
        let mut obj = String::from("# dms fuzz seed\no mesh\n");
        for p in &seq.positions()[..n] {
            obj.push_str(&format!("v {} {} {}\n", p[0], p[1], p[2]));
        }
        for f in faces {
            obj.push_str(&format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1));
        }
        out.push(("obj", format!("{name}.obj"), obj.into_bytes()));
    }
    let seq = attribute_seed();
    let conn = crate::connectivity::encode(seq.vertex_count(), seq.faces());
    let decoded = crate::connectivity::decode(&conn, seq.vertex_count(), seq.faces().len()).unwrap_or_default();
    if let Some(a) = seq.attributes() {
        out.push(("attributes", "grid".to_string(), crate::attributes::encode(seq.faces(), a, &decoded)));
    }
    let forms = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0.5\nvt 0 0\nvn 0 0 1\ng quad\nf 1/1/1 2/1/1 3/1/1 4/1/1\nf -4//1 -3//1 -1//1\nf 1/1 3/1 4/1\n";
    out.push(("obj", "forms.obj".to_string(), forms.as_bytes().to_vec()));
    out
}

/// [`seed_files`], built once.
fn seeds() -> &'static [Vec<u8>] {
    static SEEDS: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    SEEDS.get_or_init(|| seed_files().into_iter().map(|(_, f)| f).collect())
}
