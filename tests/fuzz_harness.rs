//! The fuzz targets' bodies (`dms_core::fuzzing`, run coverage-guided by `cargo +nightly fuzz`)
//! on a fixed set of inputs, so that every CI run builds and exercises them: the inputs the
//! fuzzer kept as regressions (`fuzz/regressions/TARGET/`, each once a crash or a hang), then
//! pseudo-random ones. A panic anywhere fails the test.

use dms_core::fuzzing;
use dms_e2e::Rng;
use std::path::Path;

/// Every file in `fuzz/regressions/<target>/` through `harness`; how many there were.
fn regressions(target: &str, harness: fn(&[u8])) -> usize {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/regressions").join(target);
    let Ok(entries) = std::fs::read_dir(&dir) else { return 0 };
    let mut count = 0;
    for entry in entries.flatten() {
        let bytes = std::fs::read(entry.path()).unwrap();
        eprintln!("{target}: {}", entry.path().display());
        harness(&bytes);
        count += 1;
    }
    count
}

fn run(target: &str, harness: fn(&[u8]), rounds: usize, max_len: usize, seed: u64) {
    let kept = regressions(target, harness);
    let mut rng = Rng(seed);
    for _ in 0..rounds {
        harness(&rng.bytes(max_len));
    }
    eprintln!("{target}: {kept} regression inputs, {rounds} random ones");
}

#[test]
fn resealed_file() {
    // Every seed unmutated, then mutations of one to a few dozen fields.
    for pick in 0..fuzzing::seed_files().len() as u8 {
        fuzzing::resealed_file(&[pick]);
    }
    run("resealed_file", fuzzing::resealed_file, 1500, 97, 0x2545_f491_4f6c_dd1d);
}

#[test]
fn progressive() {
    run("progressive", fuzzing::progressive, 600, 90, 0x5851_f42d_4c95_7f2d);
}

#[test]
fn raw_file() {
    run("raw_file", fuzzing::raw_file, 1000, 700, 0x1234_5678_9abc_def0);
}

#[test]
fn connectivity() {
    run("connectivity", fuzzing::connectivity, 3000, 300, 0x9e37_79b9_7f4a_7c15);
}

#[test]
fn attributes() {
    run("attributes", fuzzing::attributes, 3000, 300, 0x2545_f491_4f6c_dd1d);
    // Random bytes rarely get past the header: also the seed payload with a few bytes damaged.
    let seeds = fuzzing::seed_inputs();
    let (_, _, seed) = seeds.iter().find(|(t, _, _)| *t == "attributes").expect("an attributes seed");
    fuzzing::attributes(seed);
    let mut rng = Rng(0x6a09_e667_f3bc_c908);
    for _ in 0..3000 {
        let mut b = seed.clone();
        for _ in 0..1 + rng.next_u64() % 4 {
            let i = (rng.next_u64() % b.len() as u64) as usize;
            b[i] ^= 1 << (rng.next_u64() % 8);
        }
        fuzzing::attributes(&b);
    }
}

#[test]
fn obj() {
    // Random bytes rarely look like OBJ: also random lines of OBJ tokens.
    run("obj", fuzzing::obj, 500, 300, 7);
    let mut rng = Rng(11);
    let tokens = ["v", "f", "vt", "vn", "#", "o", "1", "-1", "2/3", "1//2", "0.5", "nan", "1e39", "-0", "3/", "g"];
    for _ in 0..2000 {
        let mut text = String::new();
        for _ in 0..rng.next_u64() % 12 {
            for _ in 0..1 + rng.next_u64() % 5 {
                text.push_str(tokens[(rng.next_u64() % tokens.len() as u64) as usize]);
                text.push(' ');
            }
            text.push('\n');
        }
        fuzzing::obj(text.as_bytes());
    }
}

/// Writes the seed corpora (`fuzzing::seed_inputs`) to `fuzz/seeds/TARGET/`, replacing what is
/// there: run after a format change, `cargo test --release --test fuzz_harness -- --ignored
/// write_seeds`, then rebuild the corpora (README, "Fuzzing").
#[test]
#[ignore]
fn write_seeds() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/seeds");
    for target in ["raw_file", "resealed_file", "progressive", "connectivity", "attributes", "obj"] {
        let _ = std::fs::remove_dir_all(root.join(target));
        std::fs::create_dir_all(root.join(target)).unwrap();
    }
    for (target, name, bytes) in fuzzing::seed_inputs() {
        std::fs::write(root.join(target).join(name), bytes).unwrap();
    }
}

/// The committed seed files are still valid files of this format (else: `write_seeds`), and
/// every seed the harnesses build decodes.
#[test]
fn seeds_decode() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/seeds/raw_file");
    let mut files = 0;
    for entry in std::fs::read_dir(&dir).unwrap().flatten() {
        let bytes = std::fs::read(entry.path()).unwrap();
        let seq = dms_core::decode(&bytes, &fuzzing::limits());
        assert!(seq.is_ok(), "{}: {seq:?}; regenerate the seeds (write_seeds)", entry.path().display());
        files += 1;
    }
    let seeds = fuzzing::seed_files();
    assert_eq!(files, seeds.len(), "fuzz/seeds/raw_file is not the current seed set (write_seeds)");
    // The new fields of 2.4 (predicted clusters) are in the seeds the targets mutate.
    let predicted = seeds.iter().filter(|(_, f)| dms_core::container::parse_head(f, &fuzzing::limits()).unwrap().1.keys.iter().any(Option::is_some)).count();
    assert!(predicted >= 2, "{predicted} seeds with predicted clusters");
    // And those of 2.5 (the ATTR section).
    assert!(seeds.iter().any(|(_, f)| !dms_core::container::parse_head(f, &fuzzing::limits()).unwrap().1.attributes.is_empty()), "no seed with attributes");
    for (name, file) in &seeds {
        assert!(dms_core::decode(file, &fuzzing::limits()).is_ok(), "seed {name}");
        assert!(file.len() <= 4096, "seed {name}: {} bytes, above libFuzzer's default -max_len", file.len());
    }
}
