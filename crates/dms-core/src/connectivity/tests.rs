use super::*;
use crate::synth::{twisting_cylinder, waving_grid};
use dms_e2e::Rng;
use std::path::PathBuf;

fn canon(faces: &[[u32; 3]]) -> Vec<[u32; 3]> {
    let mut v: Vec<[u32; 3]> = faces.iter().map(|&f| crate::sequence::canonical(f)).collect();
    v.sort_unstable();
    v
}

/// Round trip through `encode` and through every mode; returns `encode`'s bytes.
fn roundtrip(n: usize, faces: &[[u32; 3]]) -> Vec<u8> {
    let want = canon(faces);
    for mode in MODE_SWEEP..=MODE_TRAVERSAL_LAST {
        if faces.is_empty() {
            break;
        }
        let bytes = encode_mode(n, faces, mode);
        let got = decode(&bytes, n, faces.len()).unwrap_or_else(|e| panic!("mode {mode}: {e}"));
        assert_eq!(canon(&got), want, "mode {mode}");
    }
    let bytes = encode(n, faces);
    let got = decode(&bytes, n, faces.len()).unwrap();
    assert_eq!(canon(&got), want);
    assert_eq!(encode(n, faces), bytes, "deterministic");
    bytes
}

fn permuted(n: usize, faces: &[[u32; 3]], seed: u64) -> Vec<[u32; 3]> {
    let mut perm: Vec<u32> = (0..n as u32).collect();
    Rng(seed).shuffle(&mut perm);
    faces.iter().map(|f| f.map(|v| perm[v as usize])).collect()
}

/// A closed UV sphere: two poles of degree `seg`, `rings` rings of `seg` vertices.
fn sphere(rings: u32, seg: u32) -> (usize, Vec<[u32; 3]>) {
    let (top, bottom) = (0, 1 + rings * seg);
    let at = |r: u32, s: u32| 1 + r * seg + s % seg;
    let mut f = Vec::new();
    for s in 0..seg {
        f.push([top, at(0, s), at(0, s + 1)]);
        f.push([bottom, at(rings - 1, s + 1), at(rings - 1, s)]);
        for r in 0..rings - 1 {
            f.push([at(r, s), at(r + 1, s), at(r + 1, s + 1)]);
            f.push([at(r, s), at(r + 1, s + 1), at(r, s + 1)]);
        }
    }
    (bottom as usize + 1, f)
}

/// Decoding must not panic; a success must be a valid list.
fn check_hostile(bytes: &[u8], n: usize, face_count: usize) {
    if let Ok(f) = decode(bytes, n, face_count) {
        assert_eq!(f.len(), face_count);
        assert!(f.iter().all(|t| t.iter().all(|&v| (v as usize) < n) && !degenerate(*t)));
    }
}

#[test]
fn grid_cylinder_sphere() {
    let g = waving_grid(23, 17, 1);
    roundtrip(g.vertex_count(), g.faces());
    let c = twisting_cylinder(12, 20, 1);
    roundtrip(c.vertex_count(), c.faces());
    let (n, s) = sphere(15, 24);
    let bytes = roundtrip(n, &s);
    // A well-numbered closed mesh costs well under 2 bits per triangle.
    assert!(bytes.len() * 8 < 2 * s.len(), "{} bytes for {} triangles", bytes.len(), s.len());
}

#[test]
fn random_numbering() {
    let (n, s) = sphere(20, 30);
    let bytes = roundtrip(n, &permuted(n, &s, 7));
    // Worst case: about log2(n) bits per new vertex, n ~ t / 2.
    assert!(bytes.len() * 8 < 8 * s.len(), "{} bytes", bytes.len());
    let g = waving_grid(30, 30, 1);
    roundtrip(g.vertex_count(), &permuted(g.vertex_count(), g.faces(), 3));
    // Shuffled triangle order and rotations change nothing.
    let mut f = g.faces().to_vec();
    let mut st = Rng(5);
    for i in (1..f.len()).rev() {
        f.swap(i, (st.next_u64() % (i as u64 + 1)) as usize);
        f[i].rotate_left((st.0 % 3) as usize);
    }
    roundtrip(g.vertex_count(), &f);
}

#[test]
fn components_isolated_and_tiny() {
    // Two grids with interleaved numbering, isolated vertices 0, 1000, 1001 and between.
    let g = waving_grid(10, 8, 1);
    let mut f: Vec<[u32; 3]> = g.faces().iter().map(|t| t.map(|v| 1 + 2 * v)).collect();
    f.extend(g.faces().iter().map(|t| t.map(|v| 2 + 2 * v)));
    let (n, s) = sphere(4, 6);
    f.extend(s.iter().map(|t| t.map(|v| 300 + v)));
    roundtrip(1002, &f);
    roundtrip(3, &[[0, 1, 2]]);
    roundtrip(10, &[[7, 3, 9]]);
    roundtrip(n, &[[2, 1, 0], [0, 1, 3]]);
    assert!(encode(5, &[]).is_empty());
    assert_eq!(decode(&[], 5, 0), Ok(vec![]));
    assert!(decode(&[0], 5, 0).is_err());
    assert!(decode(&[], 5, 1).is_err());
}

#[test]
fn non_manifold() {
    // Three and four triangles on edge 0-1, a flipped triangle, a bowtie vertex, and the
    // two orientations of one triangle.
    let mut f = vec![[0, 1, 2], [1, 0, 3], [1, 0, 4], [0, 1, 5], [2, 1, 6], [6, 1, 7]];
    f.extend([[7, 8, 9], [7, 10, 11], [7, 11, 12], [12, 11, 13], [13, 14, 15], [15, 14, 13]]);
    roundtrip(16, &f);
    // A closed mesh with a flipped triangle and a duplicated-edge fin.
    let (n, mut s) = sphere(6, 8);
    s[5].swap(0, 1);
    s.push([0, 1, n as u32 - 1]);
    roundtrip(n, &s);
    // Many triangles around one edge and one vertex.
    let mut f: Vec<[u32; 3]> = (2..60).map(|v| if v % 2 == 0 { [0, 1, v] } else { [1, 0, v] }).collect();
    f.extend((60..120).map(|v| [0, v, v + 1]));
    roundtrip(121, &f);
    // Exact duplicates (which `Sequence` removes) still round-trip as a multiset.
    let g = waving_grid(5, 5, 1);
    let mut f = g.faces().to_vec();
    f.extend_from_slice(&g.faces()[3..9]);
    roundtrip(g.vertex_count(), &f);
}

#[test]
fn hostile_bytes_never_panic() {
    let (n, s) = sphere(8, 10);
    let s = permuted(n, &s, 11);
    for mode in MODE_SWEEP..=MODE_TRAVERSAL_LAST {
        let bytes = encode_mode(n, &s, mode);
        for len in 0..bytes.len() {
            check_hostile(&bytes[..len], n, s.len());
        }
        assert!(decode(&bytes[..bytes.len() - 1], n, s.len()).is_err() || bytes.len() < 2);
        let mut st = Rng(99 + mode as u64);
        for _ in 0..200 {
            let mut b = bytes.clone();
            let i = (st.next_u64() as usize) % b.len();
            b[i] ^= 1 << (st.next_u64() % 8);
            check_hostile(&b, n, s.len());
            check_hostile(&b, n, s.len() / 2 + 1);
        }
    }
    let mut st = Rng(1);
    for len in 0..300 {
        let mut b: Vec<u8> = (0..len).map(|_| st.next_u64() as u8).collect();
        if let Some(m) = b.first_mut() {
            *m %= MODE_TRAVERSAL_LAST + 2;
        }
        for (n, fc) in [(1, 1), (3, 1), (50, 90), (1000, 30), (200, 2000)] {
            check_hostile(&b, n, fc);
        }
    }
    assert!(decode(&[9, 0, 0, 0, 0], 10, 3).is_err());
}

/// Longer random-stream run: `cargo test --release --features bench connectivity::tests::fuzz -- --ignored`
#[test]
#[ignore]
fn fuzz_decode() {
    let (n, s) = sphere(10, 12);
    let valid: Vec<Vec<u8>> = (MODE_SWEEP..=MODE_TRAVERSAL_LAST).map(|m| encode_mode(n, &s, m)).collect();
    let mut st = Rng(12345);
    for round in 0..200_000u64 {
        let len = (st.next_u64() % 200) as usize;
        let mut b: Vec<u8> = if round % 2 == 0 {
            (0..len).map(|_| st.next_u64() as u8).collect()
        } else {
            let mut b = valid[(round / 2 % valid.len() as u64) as usize].clone();
            for _ in 0..1 + st.next_u64() % 4 {
                let i = (st.next_u64() as usize) % b.len();
                b[i] = st.next_u64() as u8;
            }
            b
        };
        if let Some(m) = b.first_mut() {
            *m %= MODE_TRAVERSAL_LAST + 1;
        }
        let fc = [1, 7, s.len(), 3 * s.len()][(round % 4) as usize];
        check_hostile(&b, [n, 3, 1000][(round % 3) as usize], fc);
    }
}

// ---- real meshes ----

/// (name, archive member holding frame 1, bits/triangle ceiling)
const MESHES: [(&str, &str, f64); 4] = [
    ("cow", "pcow/1.obj", 2.2),
    ("horse-gallop", "horse-gallop/0001.obj", 4.3),
    ("samba", "samba/mesh_0000.obj", 4.9),
    ("jump", "pjump/1.obj", 1.45),
];

/// First-frame triangles of a real sequence, unpacked once into `target/data`.
fn load(name: &str, member: &str) -> Option<(usize, Vec<[u32; 3]>)> {
    let Some(root) = dms_e2e::data_root() else {
        eprintln!("skipping {name}: real data not found (set DMS_DATA or provide ../shared/data)");
        return None;
    };
    let archive = root.join(name).join(format!("{name}.obj.tar.xz"));
    if !archive.is_file() {
        eprintln!("skipping {name}: {} not found (set DMS_DATA)", archive.display());
        return None;
    }
    // A folder of its own: target/data/<name> holds whole sequences for the e2e tests.
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/data/first-frames");
    let file = dir.join(member);
    if !file.is_file() {
        std::fs::create_dir_all(&dir).ok()?;
        let ok = std::process::Command::new("tar")
            .arg("xJf")
            .arg(&archive)
            .arg("-C")
            .arg(&dir)
            .arg(member)
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            eprintln!("skipping {name}: could not unpack {member}");
            return None;
        }
    }
    let text = std::fs::read_to_string(&file).ok()?;
    let (mut n, mut faces) = (0, Vec::new());
    for line in text.lines() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => n += 1,
            Some("f") => {
                let idx: Vec<u32> =
                    it.map(|t| t.split('/').next().and_then(|s| s.parse::<u32>().ok()).expect("index") - 1).collect();
                for k in 1..idx.len() - 1 {
                    faces.push([idx[0], idx[k], idx[k + 1]]);
                }
            }
            _ => {}
        }
    }
    Some((n, faces))
}

fn xz_bytes(data: &[u8]) -> Option<usize> {
    use std::io::Write;
    use std::process::{Command, Stdio};
    let mut child = Command::new("xz").args(["-9e", "-c"]).stdin(Stdio::piped()).stdout(Stdio::piped()).spawn().ok()?;
    child.stdin.take()?.write_all(data).ok()?;
    Some(child.wait_with_output().ok()?.stdout.len())
}

fn time<T>(reps: u32, mut f: impl FnMut() -> T) -> (T, f64) {
    let t0 = std::time::Instant::now();
    let mut out = f();
    for _ in 1..reps {
        out = f();
    }
    (out, t0.elapsed().as_secs_f64() * 1e3 / reps as f64)
}

/// Prints bits per triangle against baselines:
/// `cargo test -p dms-core --release --features bench connectivity::tests::real_meshes -- --nocapture`
#[test]
fn real_meshes() {
    for (name, member, ceiling) in MESHES {
        let Some((n, faces)) = load(name, member) else { continue };
        let t = faces.len() as f64;
        let (bytes, enc_ms) = time(3, || encode(n, &faces));
        let (got, dec_ms) = time(10, || decode(&bytes, n, faces.len()));
        assert_eq!(canon(&got.unwrap()), canon(&faces), "{name}");
        let modes: Vec<String> = (MODE_SWEEP..=MODE_TRAVERSAL_LAST)
            .map(|m| format!("{:.2}", encode_mode(n, &faces, m).len() as f64 * 8.0 / t))
            .collect();
        let wide = n > 1 << 16;
        let raw: Vec<u8> = faces
            .iter()
            .flatten()
            .flat_map(|&v| if wide { v.to_le_bytes().to_vec() } else { (v as u16).to_le_bytes().to_vec() })
            .collect();
        let xz = xz_bytes(&raw).map_or("n/a".into(), |b| format!("{:.2}", b as f64 * 8.0 / t));
        let bpt = bytes.len() as f64 * 8.0 / t;
        let shuffled = encode(n, &permuted(n, &faces, 1)).len() as f64 * 8.0 / t;
        eprintln!(
            "{name:13} n={n:6} t={:6}: {:6} B = {bpt:.3} bits/tri (mode {}; modes {}) | {}-bit indices {} | xz -9e {xz} | random numbering {shuffled:.2} | encode {enc_ms:.1} ms, decode {dec_ms:.2} ms",
            faces.len(),
            bytes.len(),
            bytes[0],
            modes.join("/"),
            if wide { 32 } else { 16 },
            if wide { 96 } else { 48 },
        );
        assert!(bpt < ceiling, "{name}: {bpt:.3} bits/triangle, ceiling {ceiling}");
        // Every prefix of a real stream is rejected or decodes to something valid.
        if name == "cow" {
            for len in 0..bytes.len() {
                check_hostile(&bytes[..len], n, faces.len());
            }
            let mut st = Rng(17);
            for _ in 0..300 {
                let mut b = bytes.clone();
                let i = 1 + (st.next_u64() as usize) % (b.len() - 1);
                b[i] ^= 1 << (st.next_u64() % 8);
                check_hostile(&b, n, faces.len());
            }
        }
    }
}
