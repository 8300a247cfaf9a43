//! The `dms` binary end to end: subcommands, outputs, and failures (exit code 2, a message that
//! names the problem, no output file left behind).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn dms(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dms")).args(args).output().expect("run dms")
}

/// A fresh folder, removed at the end of the test (also when it fails).
fn tmp(name: &str) -> dms_e2e::TempDir {
    dms_e2e::TempDir::new(&format!("cli-{name}"))
}

fn ok(o: &Output) -> String {
    assert!(o.status.success(), "failed: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn fails(o: &Output, needle: &str) {
    assert_eq!(o.status.code(), Some(2), "expected exit 2; stderr: {}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(needle), "stderr {err:?} should mention {needle:?}");
}

/// Writes `count` OBJ frames `f0.obj`, `f1.obj`, ... into the folder `dir`, frame k's text
/// `text(z)` with z = 0.1 k (a coordinate that moves).
fn write_obj_frames(dir: &Path, count: usize, text: impl Fn(f32) -> String) {
    for f in 0..count {
        std::fs::write(dir.join(format!("f{f}.obj")), text(f as f32 * 0.1)).unwrap();
    }
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn encode_info_decode_eval() {
    let d = tmp("main");
    let out = d.join("grid.dms");
    ok(&dms(&["encode", "builtin:grid", "-o", s(&out), "--quiet"]));
    assert!(out.is_file());
    let info = ok(&dms(&["info", s(&out)]));
    assert!(info.contains("1200 vertices x 100 frames"), "{info}");
    let json: serde_json::Value = serde_json::from_str(&ok(&dms(&["info", s(&out), "--json", "--chunks"]))).unwrap();
    assert_eq!(json["vertices"], 1200);
    assert!(json["chunks"].as_array().unwrap().len() > 3);

    // Full decode to OBJ frames and to PC2; both read back with the same positions.
    let frames = d.join("frames");
    ok(&dms(&["decode", s(&out), "-o", s(&frames), "--quiet"]));
    let pc2 = d.join("grid.pc2");
    ok(&dms(&["decode", s(&out), "-o", s(&pc2), "--quiet"]));
    let a = dms_core::io::read_input(s(&frames), None).unwrap();
    let b = dms_core::io::read_pc2(&pc2, &frames.join("frame_00001.obj")).unwrap();
    assert_eq!(a.frame_count(), 100);
    assert_eq!(a.positions(), b.positions());

    // Prefixes: by bytes and by planes; both coarser than the full decode.
    let full = dms_core::decode(&std::fs::read(&out).unwrap(), &dms_core::Limits::default()).unwrap();
    let orig = dms_core::synth::waving_grid(40, 30, 100);
    let kg_full = dms_core::metrics::distortion(&orig, full.positions()).kg;
    for flags in [["--bytes", "3000"], ["--planes", "4"]] {
        let p = d.join(format!("prefix{}.pc2", flags[1]));
        ok(&dms(&["decode", s(&out), "-o", s(&p), flags[0], flags[1], "--quiet"]));
        let c = dms_core::io::read_pc2(&p, &frames.join("frame_00001.obj")).unwrap();
        let kg = dms_core::metrics::distortion(&orig, c.positions()).kg;
        assert!(kg > kg_full, "{flags:?}: {kg} vs {kg_full}");
    }

    // Encode from the decoded OBJ directory (a real-file input path).
    let again = d.join("again.dms");
    ok(&dms(&["encode", s(&frames), "-o", s(&again), "--planes", "6", "--quiet"]));

    let table = ok(&dms(&["eval", "builtin:grid", "--planes", "2,6", "--range-bits", "8", "--json"]));
    let v: serde_json::Value = serde_json::from_str(&table).unwrap();
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 3);
    assert!(rows[0]["kg_percent"].as_f64().unwrap() > rows[1]["kg_percent"].as_f64().unwrap());
}

/// The names in folder `d`.
fn names(d: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

#[test]
fn encode_leaves_only_its_output_in_the_folder() {
    // The chunks wait in a scratch file next to the output while the encoder works.
    let d = tmp("scratch");
    let out = d.join("w.dms");
    ok(&dms(&["encode", "builtin:wander:100x300", "-o", s(&out), "--max-cluster-len", "100", "--quiet"]));
    assert_eq!(names(&d), ["w.dms"]);
    let mem = dms_core::encode_source(
        &dms_core::synth::Wander::new(100, 300, 1),
        &dms_core::EncoderConfig::default().with_max_cluster_len(100),
    );
    assert_eq!(std::fs::read(&out).unwrap().len(), mem.unwrap().len());
    // A failed encode leaves nothing either (the budget is below the base layer).
    fails(&dms(&["encode", "builtin:wander:100x300", "-o", s(&d.join("x.dms")), "--bytes", "10"]), "base layer");
    assert_eq!(names(&d), ["w.dms"]);
}

#[test]
fn failures_exit_2_with_a_clear_message_and_no_output() {
    let d = tmp("fail");
    let out = d.join("x.dms");
    fails(&dms(&["encode", "/nonexistent/frames", "-o", s(&out)]), "/nonexistent/frames");
    assert!(!out.exists());

    // A bad OBJ: the message names the file and the line.
    let objs = d.join("objs");
    std::fs::create_dir_all(&objs).unwrap();
    std::fs::write(objs.join("1.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    std::fs::write(objs.join("2.obj"), "v 0 0 0\nv 1 zero 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    fails(&dms(&["encode", s(&objs), "-o", s(&out)]), "2.obj:2");
    assert!(!out.exists());

    // A frame with a different vertex count is named.
    std::fs::write(objs.join("2.obj"), "v 0 0 0\nv 1 0 0\nf 1 2 2\n").unwrap();
    fails(&dms(&["encode", s(&objs), "-o", s(&out)]), "2.obj");

    // Settings out of range.
    fails(&dms(&["encode", "builtin:grid", "-o", s(&out), "--clusters", "x"]), "--clusters");
    fails(&dms(&["encode", "builtin:grid", "-o", s(&out), "--quant-bits", "40"]), "quant_bits");
    fails(&dms(&["encode", "builtin:grid", "-o", s(&out), "--bytes", "50"]), "budget");
    for kg in ["100", "150", "0", "nan"] {
        fails(&dms(&["encode", "builtin:grid", "-o", s(&out), "--kg", kg]), "below 100");
    }
    fails(&dms(&["encode", "builtin:grid", "-o", s(&out), "--bpfv", "inf"]), "finite rate");
    assert!(!out.exists());

    // A corrupt file: the decoder says so and writes nothing.
    ok(&dms(&["encode", "builtin:grid", "-o", s(&out), "--quiet"]));
    let mut bytes = std::fs::read(&out).unwrap();
    let n = bytes.len();
    bytes[n - 10] ^= 0xff;
    let bad = d.join("bad.dms");
    std::fs::write(&bad, &bytes).unwrap();
    let frames = d.join("frames");
    fails(&dms(&["decode", s(&bad), "-o", s(&frames)]), "checksum");
    assert!(!frames.exists());
    std::fs::write(&bad, &bytes[..n / 2]).unwrap();
    fails(&dms(&["decode", s(&bad), "-o", s(&frames)]), "truncated");
    fails(&dms(&["info", s(&objs.join("1.obj"))]), "bad magic");
}

/// Output paths are checked before any frame is read or decoded: a missing folder is refused
/// the same way by encode, decode and fetch, an unknown extension lists the known ones (no
/// folder named `out.obj` appears), a folder given as encode's file is refused.
#[test]
fn outputs_are_checked_before_the_work() {
    let d = tmp("outputs");
    let missing = d.join("nodir").join("x.dms");
    // A budget search of seconds would come first if the check came after the encode.
    let started = std::time::Instant::now();
    fails(&dms(&["encode", "builtin:wander:3030x2000", "-o", s(&missing), "--kg", "0.5"]), "does not exist");
    assert!(started.elapsed() < std::time::Duration::from_secs(5), "refused only after the work");
    assert!(!d.join("nodir").exists());
    fails(&dms(&["encode", "builtin:grid", "-o", s(&d)]), "is a folder");

    let file = d.join("grid.dms");
    ok(&dms(&["encode", "builtin:grid", "-o", s(&file), "--quiet"]));
    fails(&dms(&["decode", s(&file), "-o", s(&d.join("nodir").join("x.pc2"))]), "does not exist");
    fails(&dms(&["decode", s(&file), "-o", s(&d.join("nodir").join("frames"))]), "does not exist");
    for name in ["out.obj", "out.fbx", "out.usdc", "out.txt"] {
        let out = d.join(name);
        fails(&dms(&["decode", s(&file), "-o", s(&out)]), ".pc2, .mdd, .glb, .gltf, .usda, or a folder");
        assert!(!out.exists(), "{name} was created");
        // dms fetch refuses it before the first request (nothing listens on port 9).
        fails(&dms(&["fetch", "http://127.0.0.1:9/x.dms", "-o", s(&out)]), "does not write");
    }
    // Extensions are case-insensitive and an existing folder takes OBJ frames whatever its name.
    ok(&dms(&["decode", s(&file), "-o", s(&d.join("OUT.PC2")), "--quiet"]));
    let dotted = d.join("frames.v2");
    std::fs::create_dir_all(&dotted).unwrap();
    ok(&dms(&["decode", s(&file), "-o", s(&dotted), "--quiet"]));
    assert!(dotted.join("frame_00001.obj").is_file());
}

/// `dms info f --chunks | head -1`: a reader that closes the pipe early ends the report quietly
/// (exit 0), not with a panic.
#[cfg(unix)]
#[test]
fn closed_stdout_ends_quietly() {
    use std::io::Read;
    use std::process::Stdio;
    let d = tmp("pipe");
    let out = d.join("grid.dms");
    ok(&dms(&["encode", "builtin:grid", "-o", s(&out), "--quiet"]));
    let mut child = Command::new(env!("CARGO_BIN_EXE_dms"))
        .args(["info", s(&out), "--chunks"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // the reader goes away before the first line is written
    let mut err = String::new();
    child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    let status = child.wait().unwrap();
    assert!(status.success(), "exit {status:?}, stderr {err:?}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn gltf_out_and_in() {
    let dir = tmp("gltf");
    let dms_file = dir.join("c.dms");
    ok(&dms(&["encode", "builtin:cylinder", "-o", s(&dms_file), "-q"]));
    let glb = dir.join("c.glb");
    ok(&dms(&["decode", s(&dms_file), "-o", s(&glb)]));
    // The decoded frames as morph targets, read back as a morph-target animation at 30 fps.
    let again = dir.join("again.dms");
    let log = String::from_utf8_lossy(&dms(&["encode", s(&glb), "-o", s(&again)]).stderr).into_owned();
    assert!(log.contains("1200 vertices, 120 frames at 30 fps"), "{log}");
    assert!(again.is_file());
    // A choice the file does not have: exit 2, the list of what it has, no output.
    let out = dir.join("none.dms");
    fails(&dms(&["encode", s(&glb), "-o", s(&out), "--animation", "walk"]), "animation 0 \"dms\"");
    assert!(!out.exists());
    fails(&dms(&["encode", s(&glb), "-o", s(&out), "--mesh", "7"]), "mesh 0 \"dms\"");
    // glTF-only flags are refused for other inputs, naming the flag.
    fails(&dms(&["encode", "builtin:cylinder", "-o", s(&out), "--animation", "0"]), "--animation");
    assert!(!out.exists());
}

#[test]
fn mdd_out_and_in_with_faces() {
    let dir = tmp("mdd");
    let dms_file = dir.join("c.dms");
    ok(&dms(&["encode", "builtin:grid", "-o", s(&dms_file), "-q"]));
    let mdd = dir.join("c.mdd");
    ok(&dms(&["decode", s(&dms_file), "-o", s(&mdd)]));
    let faces = dir.join("faces");
    ok(&dms(&["decode", s(&dms_file), "-o", s(&faces), "--frames", "0"]));
    let face_obj = std::fs::read_dir(&faces).unwrap().map(|e| e.unwrap().path()).find(|p| p.extension().is_some_and(|e| e == "obj")).unwrap();
    let again = dir.join("again.dms");
    ok(&dms(&["encode", s(&mdd), "--faces", s(&face_obj), "-o", s(&again), "-q"]));
    let a = ok(&dms(&["info", s(&again), "--json"]));
    assert!(a.contains("\"frames\": 100"), "{a}");
    fails(&dms(&["encode", s(&mdd), "-o", s(&dir.join("x.dms"))]), "--faces");
    assert!(!dir.join("x.dms").exists());
}

#[test]
fn frame_rate_from_fps_to_info_and_outputs() {
    let dir = tmp("fps");
    let f = dir.join("c.dms");
    ok(&dms(&["encode", "builtin:grid", "-o", s(&f), "--fps", "24", "-q"]));
    assert!(ok(&dms(&["info", s(&f)])).contains("24 fps"));
    assert!(ok(&dms(&["info", s(&f), "--json"])).contains("\"fps\": 24.0"));
    let glb = dir.join("c.glb");
    ok(&dms(&["decode", s(&f), "-o", s(&glb)]));
    let log = String::from_utf8_lossy(&dms(&["encode", s(&glb), "-o", s(&dir.join("g.dms"))]).stderr).into_owned();
    assert!(log.contains("at 24 fps"), "{log}");
    assert!(ok(&dms(&["info", s(&dir.join("g.dms"))])).contains("24 fps"));
    let out = dir.join("x.dms");
    fails(&dms(&["encode", "builtin:grid", "-o", s(&out), "--fps", "0"]), "--fps 0");
    assert!(!out.exists());
}

#[test]
fn uvs_and_materials_from_obj_to_info_obj_and_glb() {
    let dir = tmp("attrs");
    let frames = dir.join("in");
    std::fs::create_dir_all(&frames).unwrap();
    write_obj_frames(&frames, 4, |z| {
        format!(
            "mtllib quad.mtl\nv 0 0 {z}\nv 1 0 0\nv 1 1 {z}\nv 0 1 0\nv 2 0 {z}\nvt 0 0\nvt 0.5 0\nvt 0.5 1\nvt 0 1\nvt 1 0\n\
             usemtl skin\nf 1/1 2/2 3/3 4/4\nusemtl cloth\nf 2/2 5/5 3/3\n"
        )
    });
    let file = dir.join("q.dms");
    ok(&dms(&["encode", s(&frames), "-o", s(&file), "-q"]));
    let info = ok(&dms(&["info", s(&file)]));
    assert!(info.contains("5 UVs per corner; materials \"skin\", \"cloth\"; mtllib quad.mtl"), "{info}");
    let json = ok(&dms(&["info", s(&file), "--json"]));
    assert!(json.contains("\"uv\": \"per corner\"") && json.contains("\"uv_count\": 5"), "{json}");
    let out = dir.join("out");
    ok(&dms(&["decode", s(&file), "-o", s(&out), "-q"]));
    let obj = std::fs::read_to_string(out.join("frame_00001.obj")).unwrap();
    assert!(obj.starts_with("mtllib quad.mtl\n") && obj.contains("vt 0.5 1\n") && obj.contains("usemtl cloth\n"), "{obj}");
    assert!(obj.lines().filter(|l| l.starts_with("f ")).all(|l| l.split(' ').skip(1).all(|c| c.contains('/'))), "{obj}");
    for ext in ["glb", "gltf"] {
        let gl = dir.join(format!("q.{ext}"));
        ok(&dms(&["decode", s(&file), "-o", s(&gl), "-q"]));
        let again = dir.join(format!("again-{ext}.dms"));
        ok(&dms(&["encode", s(&gl), "-o", s(&again), "-q"]));
        let info = ok(&dms(&["info", s(&again)]));
        assert!(info.contains("UVs per vertex (origin top-left); materials \"skin\", \"cloth\""), "{ext}: {info}");
    }
    assert!(std::fs::read_to_string(dir.join("q.gltf")).unwrap().contains("\"uri\": \"data:application/octet-stream;base64,"));
}

#[test]
fn truncated_files_and_binary_obj_say_what_is_there_and_what_to_do() {
    let dir = tmp("trunc");
    let file = dir.join("c.dms");
    ok(&dms(&["encode", "builtin:cylinder", "-o", s(&file), "-q"]));
    let bytes = std::fs::read(&file).unwrap();
    let half = dir.join("half.dms");
    std::fs::write(&half, &bytes[..bytes.len() / 2]).unwrap();
    let info = ok(&dms(&["info", s(&half)]));
    assert!(info.contains(&format!("TRUNCATED     {} of {} bytes", bytes.len() / 2, bytes.len())) && info.contains("--bytes"), "{info}");
    let json = ok(&dms(&["info", s(&half), "--json"]));
    assert!(json.contains("\"truncated\": true"), "{json}");
    let out = dir.join("out.pc2");
    fails(&dms(&["decode", s(&half), "-o", s(&out)]), &format!("is truncated: {} of {} bytes", bytes.len() / 2, bytes.len()));
    fails(&dms(&["decode", s(&half), "-o", s(&out)]), &format!("`--bytes {}` decodes what is there", bytes.len() / 2));
    assert!(!out.exists());
    ok(&dms(&["decode", s(&half), "-o", s(&out), "--bytes", &(bytes.len() / 2).to_string(), "-q"]));
    std::fs::remove_file(&out).unwrap();
    // Fewer bytes than the base layer: the base layer's size, not "1 more byte".
    fails(&dms(&["decode", s(&file), "-o", s(&out), "--bytes", "100"]), "takes its first");
    let stub = dir.join("stub.dms");
    std::fs::write(&stub, &bytes[..100]).unwrap();
    fails(&dms(&["info", s(&stub)]), "base layer needs the first");
    fails(&dms(&["decode", s(&stub), "-o", s(&out)]), "nothing can be decoded");
    assert!(!out.exists());
    // A binary file named .obj is not "an OBJ file with 0 vertices".
    let obj = dir.join("mesh.obj");
    std::fs::write(&obj, [b'v', b' ', 0, 1, 2, 3]).unwrap();
    fails(&dms(&["encode", s(&obj), "-o", s(&dir.join("m.dms"))]), "not an OBJ file: binary data");
    assert!(!dir.join("m.dms").exists());
}

#[test]
fn progress_in_plain_lines_off_a_terminal_none_when_quiet_and_json_for_scripts() {
    let dir = tmp("progress");
    let out = dir.join("w.dms");
    // Long enough (a few seconds) for the progress to be sampled several times.
    let o = dms(&["encode", "builtin:wander:2000x3000", "-o", s(&out), "--json"]);
    let result: serde_json::Value = serde_json::from_str(ok(&o).trim()).expect("one JSON object on stdout");
    assert_eq!(result["bytes"].as_u64(), Some(std::fs::metadata(&out).unwrap().len()));
    assert_eq!((result["frames"].as_u64(), result["vertices"].as_u64()), (Some(3000), Some(1980)), "wander rounds N to a whole tube");
    assert!(result["kg"].as_f64().unwrap() < 0.1 && result["seconds"].as_f64().unwrap() > 0.0, "{result}");
    // stderr is a pipe here: progress as plain lines, with what they count.
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("encoding: ") && err.contains("frame reads"), "{err}");
    assert!(!err.contains('\r') && !err.contains('\x1b'), "no terminal control off a terminal: {err:?}");
    let quiet = dms(&["encode", "builtin:cylinder", "-o", s(&out), "-q"]);
    assert!(quiet.status.success() && quiet.stderr.is_empty(), "{}", String::from_utf8_lossy(&quiet.stderr));
    let plot = dir.join("rd.svg");
    let o = dms(&["eval", "builtin:cylinder", "--planes", "2,4", "--bpfv", "1", "--kg", "1", "--range-bits", "none", "--plot", s(&plot)]);
    ok(&o);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(&format!("wrote the plot to {}", plot.display())) && err.contains("evaluating: "), "{err}");
    assert!(plot.is_file());
}

#[test]
fn planes_above_the_stream_are_named_not_silent() {
    let dir = tmp("planes");
    let file = dir.join("p.dms");
    let o = dms(&["encode", "builtin:cylinder", "--planes", "99", "-o", s(&file)]);
    ok(&o);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--planes 99: the stream has") && err.contains("levels, all of them kept"), "{err}");
    let o = dms(&["decode", s(&file), "--planes", "60", "-o", s(&dir.join("p.pc2"))]);
    ok(&o);
    assert!(String::from_utf8_lossy(&o.stderr).contains("--planes 60: the file has"), "{}", String::from_utf8_lossy(&o.stderr));
}

/// The fixtures of `scripts/usd_fixtures.py` (Pixar's usd-core): a 5 x 4 grid of quads, 12
/// time samples at 24 fps, face-varying UVs with a seam, two materialBind subsets, and a
/// second, static mesh.
/// OBJ frames whose `.mtl` (in a subfolder, texture path with options and a space) names a
/// texture: encoded into another folder and decoded into a third, the frames open in tobj with
/// their material and a texture path that leads to the same image; a window decode keeps them
/// too. A `.dms` moved away from its textures, or an input without its `.mtl`, is said.
#[test]
fn obj_output_opens_with_its_mtl_and_textures() {
    let dir = tmp("mtl");
    let input = dir.join("in");
    std::fs::create_dir_all(input.join("mats")).unwrap();
    std::fs::create_dir_all(input.join("tex")).unwrap();
    write_obj_frames(&input, 3, |z| {
        format!(
            "mtllib mats/quad.mtl\nv 0 0 {z}\nv 1 0 0\nv 1 1 {z}\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nusemtl skin\nf 1/1 2/2 3/3 4/4\n"
        )
    });
    std::fs::write(input.join("mats/quad.mtl"), "newmtl skin\nKd 1 1 1\nmap_Kd ../tex/skin a.png\nmap_Bump -bm 0.5 ../tex/skin a.png\n").unwrap();
    std::fs::write(input.join("tex/skin a.png"), b"not really a png").unwrap();
    std::fs::create_dir_all(dir.join("store")).unwrap();
    let file = dir.join("store/q.dms");
    ok(&dms(&["encode", s(&input), "-o", s(&file), "-q"]));
    let info = ok(&dms(&["info", s(&file)]));
    // The text stored: "newmtl skin\nKd 1 1 1\nmap_Kd ../in/tex/skin a.png\nmap_Bump -bm 0.5 ../in/tex/skin a.png\n".
    assert!(info.contains("mtllib mats/quad.mtl (87 bytes)"), "{info}");

    let open = |obj: &Path| {
        let (models, materials) = tobj::load_obj(obj, &tobj::LoadOptions { triangulate: true, ..Default::default() }).unwrap();
        (models, materials.unwrap())
    };
    let (want, _) = open(&input.join("f0.obj"));
    std::fs::create_dir_all(dir.join("out")).unwrap();
    for (out, extra) in [(dir.join("out/all"), None), (dir.join("out/window"), Some("1..2"))] {
        let mut args = vec!["decode", s(&file), "-o", s(&out), "-q"];
        args.extend(extra.iter().flat_map(|w| ["--frames", w]));
        let o = dms(&args);
        ok(&o);
        assert!(o.stderr.is_empty(), "{}", String::from_utf8_lossy(&o.stderr));
        let (models, materials) = open(&out.join("frame_00001.obj"));
        assert_eq!(materials.len(), 1, "{out:?}");
        assert_eq!(materials[0].name, "skin");
        let texture = materials[0].diffuse_texture.as_deref().unwrap();
        assert!(!Path::new(texture).is_absolute(), "{texture}");
        assert_eq!(std::fs::read(out.join(texture)).ok().as_deref(), Some(&b"not really a png"[..]), "{texture}");
        assert_eq!(models[0].mesh.material_id, Some(0));
        // tobj reads no texture options; the path after them is rebased as well.
        let mtl = std::fs::read_to_string(out.join("quad.mtl")).unwrap();
        assert!(mtl.contains("\nmap_Bump -bm 0.5 ../../in/tex/skin a.png\n"), "{mtl}");
        assert_eq!(models[0].mesh.texcoords.len(), want[0].mesh.texcoords.len());
        assert_eq!(models[0].mesh.normals.len(), models[0].mesh.positions.len(), "vn lines");
    }
    // A glTF output: the material's base colour texture is an image by URI, relative to the
    // .glb, that reads the same bytes.
    let glb = dir.join("out/q.glb");
    ok(&dms(&["decode", s(&file), "-o", s(&glb), "-q"]));
    let bytes = std::fs::read(&glb).unwrap();
    let len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    let doc: serde_json::Value = serde_json::from_slice(&bytes[20..20 + len]).unwrap();
    let m = &doc["materials"][0];
    assert_eq!((m["name"].as_str(), m["pbrMetallicRoughness"]["metallicFactor"].as_f64()), (Some("skin"), Some(0.0)), "{m}");
    let t = m["pbrMetallicRoughness"]["baseColorTexture"]["index"].as_u64().unwrap() as usize;
    let uri = doc["images"][doc["textures"][t]["source"].as_u64().unwrap() as usize]["uri"].as_str().unwrap();
    assert_eq!(uri, "../in/tex/skin%20a.png");
    assert_eq!(std::fs::read(dir.join("out").join(uri.replace("%20", " "))).unwrap(), b"not really a png");
    // The .dms moved away from its textures: the decode says which texture is missing.
    std::fs::create_dir_all(dir.join("moved/deeper")).unwrap();
    std::fs::copy(&file, dir.join("moved/deeper/q.dms")).unwrap();
    let o = dms(&["decode", s(&dir.join("moved/deeper/q.dms")), "-o", s(&dir.join("out/moved")), "-q"]);
    ok(&o);
    assert!(String::from_utf8_lossy(&o.stderr).contains("quad.mtl names texture") && String::from_utf8_lossy(&o.stderr).contains("skin a.png, which does not exist"));
    // An input without its .mtl: said at encode; the line is kept as written.
    std::fs::remove_file(input.join("mats/quad.mtl")).unwrap();
    let o = dms(&["encode", s(&input), "-o", s(&dir.join("bare.dms")), "-q"]);
    ok(&o);
    assert!(String::from_utf8_lossy(&o.stderr).contains("mtllib mats/quad.mtl: no UTF-8 material file"), "{}", String::from_utf8_lossy(&o.stderr));
    ok(&dms(&["decode", s(&dir.join("bare.dms")), "-o", s(&dir.join("out/bare")), "-q"]));
    assert!(std::fs::read_to_string(dir.join("out/bare/frame_00001.obj")).unwrap().starts_with("mtllib mats/quad.mtl\n"));
}

/// OBJ groups and materials through `.usda` and back: materials as `materialBind` subsets,
/// groups as subsets without a family, both on the same faces as before.
#[test]
fn groups_and_materials_through_usda() {
    let dir = tmp("usd-groups");
    let input = dir.join("in");
    std::fs::create_dir_all(&input).unwrap();
    write_obj_frames(&input, 3, |z| {
        format!(
            "v 0 0 {z}\nv 1 0 0\nv 1 1 {z}\nv 0 1 0\nv 2 0 {z}\nv 2 1 0\ng body\nusemtl skin\nf 1 2 3 4\ng arm\nf 2 5 6\nusemtl cloth\nf 2 6 3\n"
        )
    });
    let file = dir.join("a.dms");
    ok(&dms(&["encode", s(&input), "-o", s(&file), "-q"]));
    let usda = dir.join("a.usda");
    ok(&dms(&["decode", s(&file), "-o", s(&usda), "-q"]));
    let again = dir.join("b.dms");
    ok(&dms(&["encode", s(&usda), "-o", s(&again), "-q"]));
    let info = ok(&dms(&["info", s(&again)]));
    assert!(info.contains("materials \"skin\", \"cloth\"; groups \"body\", \"arm\""), "{info}");
    // Each triangle keeps its (material, group) pair: compare the decoded OBJ frames' blocks.
    let labels = |dms_file: &Path, out: &Path| {
        ok(&dms(&["decode", s(dms_file), "-o", s(out), "-q"]));
        let seq = dms_core::io::read_input(s(out), None).unwrap();
        let a = seq.attributes().unwrap().clone();
        let name = |l: &Option<dms_core::attributes::Labels>, t: usize| l.as_ref().map(|l| l.names[l.faces[t] as usize].clone());
        // A triangle from its smallest vertex on: the connectivity coder may rotate it.
        let turn = |f: [u32; 3]| {
            let m = (0..3).min_by_key(|&k| f[k]).unwrap();
            [f[m], f[(m + 1) % 3], f[(m + 2) % 3]]
        };
        let mut pairs: Vec<_> = (0..seq.faces().len()).map(|t| (turn(seq.faces()[t]), name(&a.materials, t), name(&a.groups, t))).collect();
        pairs.sort();
        pairs
    };
    assert_eq!(labels(&file, &dir.join("o1")), labels(&again, &dir.join("o2")));
}

fn usd_fixture(ext: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/usd").join(format!("wave.{ext}"))
}

#[test]
fn usd_in_every_encoding_and_usda_out() {
    let dir = tmp("usd");
    let mut objs = Vec::new();
    for ext in ["usda", "usdc", "usdz"] {
        let file = dir.join(format!("wave-{ext}.dms"));
        let o = dms(&["encode", s(&usd_fixture(ext)), "-o", s(&file)]);
        ok(&o);
        assert!(String::from_utf8_lossy(&o.stderr).contains("20 vertices, 12 frames at 24 fps, 24 triangles"), "{ext}: {}", String::from_utf8_lossy(&o.stderr));
        let info = ok(&dms(&["info", s(&file)]));
        assert!(info.contains("UVs per corner; materials \"Skin\", \"Cloth\""), "{info}");
        let out = dir.join(format!("obj-{ext}"));
        ok(&dms(&["decode", s(&file), "-o", s(&out), "-q"]));
        objs.push(std::fs::read_to_string(out.join("frame_00001.obj")).unwrap());
    }
    let not_v = |t: &str| t.lines().filter(|l| !l.starts_with("v ")).map(str::to_string).collect::<Vec<_>>();
    assert!(objs.iter().all(|o| not_v(o) == not_v(&objs[0])), "the three encodings give the same mesh and UVs");
    // Out as .usda and in again: the same frames, rate and UVs.
    let file = dir.join("wave-usda.dms");
    let usda = dir.join("back.usda");
    ok(&dms(&["decode", s(&file), "-o", s(&usda), "-q"]));
    let text = std::fs::read_to_string(&usda).unwrap();
    assert!(text.starts_with("#usda 1.0") && text.contains("timeCodesPerSecond = 24") && text.contains("interpolation = \"faceVarying\""), "{text:.400}");
    let again = dir.join("again.dms");
    let o = dms(&["encode", s(&usda), "-o", s(&again)]);
    ok(&o);
    assert!(String::from_utf8_lossy(&o.stderr).contains("20 vertices, 12 frames at 24 fps"), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(text.contains("def GeomSubset \"Skin\""), "{text:.400}");
    assert!(text.contains("normal3f[] normals") && text.contains("interpolation = \"vertex\""), "{text:.400}");
    let out = dir.join("obj-again");
    ok(&dms(&["decode", s(&again), "-o", s(&out), "-q"]));
    let vt = |t: &str| {
        let mut v: Vec<String> = t.lines().filter(|l| l.starts_with("vt ")).map(str::to_string).collect();
        v.sort();
        v
    };
    let back = std::fs::read_to_string(out.join("frame_00001.obj")).unwrap();
    assert_eq!(vt(&back), vt(&objs[0]), "UVs bit-exact through .usda");
    let faces_of = |t: &str, m: &str| t.split("usemtl ").filter(|b| b.starts_with(m)).map(|b| b.lines().filter(|l| l.starts_with("f ")).count()).sum::<usize>();
    assert_eq!((faces_of(&back, "Skin"), faces_of(&back, "Cloth")), (8, 8), "materials through .usda");
    // Choosing the mesh: by name, and an unknown one lists what the file has.
    let ground = dir.join("ground.dms");
    ok(&dms(&["encode", s(&usd_fixture("usda")), "--mesh", "Ground", "-o", s(&ground), "-q"]));
    assert!(ok(&dms(&["info", s(&ground)])).contains("3 vertices x 1 frames"));
    fails(&dms(&["encode", s(&usd_fixture("usdc")), "--mesh", "Sky", "-o", s(&dir.join("x.dms"))]), "0: /World/Wave (12 samples), 1: /World/Ground (0 samples)");
    fails(&dms(&["encode", s(&usd_fixture("usdc")), "--animation", "0", "-o", s(&dir.join("x.dms"))]), "--animation does not apply to a USD input");
    assert!(!dir.join("x.dms").exists());
}
