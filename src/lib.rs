//! Support for the workspace's tests and benches (dms-core's and dms-cli's tests take it as a
//! dev-dependency; it depends on nothing): finding and unpacking the real sequences of
//! `../shared/data` (which a fresh machine may not have; callers skip with a message then),
//! a deterministic pseudo-random generator ([`Rng`]) and self-removing temporary folders
//! ([`TempDir`]).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};

/// xorshift64 (Marsaglia 2003; shifts 13, 7, 17): reproducible test inputs without a
/// dependency. The seed must not be 0 (the sequence would stay at 0).
#[derive(Debug, Clone)]
pub struct Rng(pub u64);

impl Rng {
    /// The next state.
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }

    /// Uniform in [0, 1) (the top 53 bits).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// In [0, n) (0 when n is 0).
    pub fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n.max(1)
    }

    /// Laplacian with scale b (density exp(-|x|/b) / 2b).
    pub fn laplace(&mut self, b: f64) -> f64 {
        let m = -b * (1.0 - self.unit()).ln();
        if self.next_u64() & 1 == 0 {
            m
        } else {
            -m
        }
    }

    /// Up to `max` bytes (the length uniform in 0..=max).
    pub fn bytes(&mut self, max: usize) -> Vec<u8> {
        let len = (self.next_u64() % (max as u64 + 1)) as usize;
        (0..len).map(|_| self.next_u64() as u8).collect()
    }

    /// Shuffles `v` (Fisher-Yates).
    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            v.swap(i, (self.next_u64() % (i as u64 + 1)) as usize);
        }
    }
}

/// A fresh folder under the system temp dir, removed on drop. Unique per process and call, so
/// parallel tests (and parallel test runs) never share one.
#[derive(Debug)]
pub struct TempDir(PathBuf);

impl TempDir {
    /// `dms-test-TAG-PID-N` in the system temp dir, empty.
    pub fn new(tag: &str) -> TempDir {
        static NEXT: AtomicUsize = AtomicUsize::new(0);
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let p = std::env::temp_dir().join(format!("dms-test-{tag}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).expect("create temp dir");
        TempDir(p)
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.0
    }

}

/// The folder's path, so that a `&TempDir` serves as a `&Path` (`dir.join(..)`, `&dir`).
impl std::ops::Deref for TempDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for TempDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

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
