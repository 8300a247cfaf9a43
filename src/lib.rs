//! Support for the end-to-end tests and benches: finding and unpacking the real sequences of
//! `../shared/data` (which a fresh machine may not have; callers skip with a message then).

use std::path::{Path, PathBuf};
use std::process::Command;

/// The shared data folder, if present: `$DMS_DATA`, else `../shared/data` beside the repo.
pub fn data_root() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("DMS_DATA") {
        let p = PathBuf::from(p);
        return p.is_dir().then_some(p);
    }
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    p.is_dir().then_some(p)
}

/// The folder of per-frame OBJ files of a real sequence (`cow`, `samba`, ...), unpacked once
/// into `target/data/<name>`. `None`, with a message on stderr, when the data is absent.
pub fn real_sequence_dir(name: &str) -> Option<PathBuf> {
    let Some(root) = data_root() else {
        eprintln!("skipping: real data not found (set DMS_DATA or provide ../shared/data)");
        return None;
    };
    let archive = root.join(name).join(format!("{name}.obj.tar.xz"));
    if !archive.is_file() {
        eprintln!("skipping: {} not found", archive.display());
        return None;
    }
    let out = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/data").join(name);
    let done = out.join(".unpacked");
    // Tests run in parallel (threads, and processes under nextest): one unpacks at a time per
    // process, each into its own temporary folder, and the first complete folder wins.
    static UNPACK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _guard = UNPACK.lock().unwrap_or_else(|e| e.into_inner());
    if !done.exists() {
        let tmp = out.with_extension(format!("tmp{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&tmp);
        std::fs::create_dir_all(&tmp).ok()?;
        let ok = Command::new("tar").arg("xJf").arg(&archive).arg("-C").arg(&tmp).status().ok()?.success();
        if !ok {
            eprintln!("skipping: could not unpack {}", archive.display());
            return None;
        }
        std::fs::write(tmp.join(".unpacked"), b"").ok()?;
        if !done.exists() {
            let _ = std::fs::remove_dir_all(&out);
            // Another process may finish in between: its folder is as good as ours.
            if std::fs::rename(&tmp, &out).is_err() && !done.exists() {
                return None;
            }
        }
        let _ = std::fs::remove_dir_all(&tmp);
    }
    // The archives hold one folder of OBJ files (e.g. pcow/); return the folder that has them.
    find_obj_dir(&out)
}

fn find_obj_dir(dir: &Path) -> Option<PathBuf> {
    let mut has_obj = false;
    let mut subdirs = Vec::new();
    for e in std::fs::read_dir(dir).ok()?.flatten() {
        let p = e.path();
        if p.is_dir() {
            subdirs.push(p);
        } else if p.extension().is_some_and(|x| x == "obj") {
            has_obj = true;
        }
    }
    if has_obj {
        return Some(dir.to_path_buf());
    }
    subdirs.sort();
    subdirs.iter().find_map(|d| find_obj_dir(d))
}
