//! Opening `ROOT/NAME` so that no path swapped in meanwhile can lead outside the root.
//!
//! The old check-then-open (canonicalize a symlink's target, check it is inside the root, open
//! it again) had a window: a directory on the path could be exchanged for a symlink to outside
//! between the check and the open (issue 21: `renameat2(RENAME_EXCHANGE)` in a loop served the
//! outside file in 368 of 36 716 requests). Here the kernel resolves and opens in one step:
//!
//! 1. `openat2(root_fd, NAME, RESOLVE_BENEATH | RESOLVE_NO_MAGICLINKS)` (Linux 5.6+): every
//!    component, symlinks included, must resolve beneath the root descriptor, or the call fails
//!    with `EXDEV`. An absolute symlink is refused by `RESOLVE_BENEATH` even when it names a file
//!    inside the root, so a top-level `NAME` that is an absolute link into the root is read with
//!    `readlinkat` and its root-relative remainder opened the same way.
//! 2. Where `openat2` is missing (`ENOSYS`, or `EPERM` from a seccomp filter that does not know
//!    it), the name is opened from the root descriptor with `O_NOFOLLOW`; a symlink is then
//!    opened following it, and the descriptor's real path (`/proc/self/fd/N`, which names the
//!    file actually opened, not a path that could change) must lie inside the root. No
//!    `/proc`: symlinks are refused.

use std::fs::File;
use std::io;
use std::path::Path;

/// How many times a resolution that raced with a rename (`EAGAIN`) is retried.
const RETRIES: usize = 8;

/// Opens `name` (one path component, validated by the caller) beneath `root`, whose canonical
/// path is `root_path`, read-only and non-blocking (a FIFO does not hang the open).
///
/// # Errors
/// `NotFound` if absent or if resolving it leaves the root (logged), otherwise the OS error.
#[cfg(target_os = "linux")]
pub(super) fn open(root: &File, root_path: &Path, name: &str) -> io::Result<File> {
    use rustix::io::Errno;
    use std::sync::atomic::{AtomicBool, Ordering};
    static NO_OPENAT2: AtomicBool = AtomicBool::new(false);
    if !NO_OPENAT2.load(Ordering::Relaxed) {
        match openat2(root, name) {
            Err(Errno::NOSYS | Errno::PERM) => {
                tracing::warn!("openat2(2) unavailable: opening with O_NOFOLLOW and checking /proc/self/fd");
                NO_OPENAT2.store(true, Ordering::Relaxed);
            }
            Err(Errno::XDEV) => return absolute_link(root, root_path, name),
            r => return r.map_err(Into::into),
        }
    }
    fallback(root, root_path, name)
}

#[cfg(target_os = "linux")]
fn flags() -> rustix::fs::OFlags {
    use rustix::fs::OFlags;
    OFlags::RDONLY | OFlags::NONBLOCK | OFlags::CLOEXEC | OFlags::NOCTTY
}

/// `openat2` beneath `root`, retried while it reports a concurrent rename (`EAGAIN`).
#[cfg(target_os = "linux")]
fn openat2(root: &File, path: &str) -> Result<File, rustix::io::Errno> {
    use rustix::fs::{Mode, ResolveFlags};
    let resolve = ResolveFlags::BENEATH | ResolveFlags::NO_MAGICLINKS;
    let mut tries = 0;
    loop {
        match rustix::fs::openat2(root, path, flags(), Mode::empty(), resolve) {
            Err(rustix::io::Errno::AGAIN) if tries < RETRIES => tries += 1,
            Err(rustix::io::Errno::AGAIN) => return Err(rustix::io::Errno::NOENT),
            r => return r.map(File::from),
        }
    }
}

/// `name` escaped the root under `RESOLVE_BENEATH`. Allowed only if `name` itself is an absolute
/// symlink naming a path inside the root; its remainder is then opened beneath the root again
/// (so nothing further along may escape either).
#[cfg(target_os = "linux")]
fn absolute_link(root: &File, root_path: &Path, name: &str) -> io::Result<File> {
    let refused = || {
        tracing::warn!(root = %root_path.display(), name, "path leads outside the root");
        io::Error::from(io::ErrorKind::NotFound)
    };
    let target = match rustix::fs::readlinkat(root, name, Vec::new()) {
        Ok(t) => std::path::PathBuf::from(<std::ffi::OsString as std::os::unix::ffi::OsStringExt>::from_vec(t.into_bytes())),
        Err(_) => return Err(refused()),
    };
    let Some(rest) = target.strip_prefix(root_path).ok().and_then(Path::to_str).filter(|r| !r.is_empty()) else {
        return Err(refused());
    };
    match openat2(root, rest) {
        Err(rustix::io::Errno::XDEV) => Err(refused()),
        r => r.map_err(Into::into),
    }
}

/// Without `openat2`: `O_NOFOLLOW` from the root descriptor; a symlink is opened following it
/// and accepted only if the opened descriptor's real path is inside the root.
#[cfg(target_os = "linux")]
fn fallback(root: &File, root_path: &Path, name: &str) -> io::Result<File> {
    use rustix::fs::{openat, Mode, OFlags};
    match openat(root, name, flags() | OFlags::NOFOLLOW, Mode::empty()) {
        Ok(fd) => Ok(File::from(fd)),
        Err(rustix::io::Errno::LOOP) => {
            let f = File::from(openat(root, name, flags(), Mode::empty())?);
            let fd = std::os::fd::AsRawFd::as_raw_fd(&f);
            match std::fs::read_link(format!("/proc/self/fd/{fd}")) {
                Ok(real) if real.starts_with(root_path) => Ok(f),
                Ok(real) => {
                    tracing::warn!(root = %root_path.display(), name, target = %real.display(), "symlink leads outside the root");
                    Err(io::ErrorKind::NotFound.into())
                }
                Err(e) => {
                    tracing::warn!(name, error = %e, "cannot check a symlink's target without /proc: refused");
                    Err(io::ErrorKind::NotFound.into())
                }
            }
        }
        Err(e) => Err(e.into()),
    }
}

/// Elsewhere: `O_NOFOLLOW` on the last component, and symlinks are refused (no race-free way to
/// follow them without `openat2` or `/proc`).
#[cfg(all(unix, not(target_os = "linux")))]
pub(super) fn open(_root: &File, root_path: &Path, name: &str) -> io::Result<File> {
    use std::os::unix::fs::OpenOptionsExt;
    let r = std::fs::OpenOptions::new().read(true).custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK).open(root_path.join(name));
    match r {
        Err(e) if e.raw_os_error() == Some(libc::ELOOP) => Err(io::ErrorKind::NotFound.into()),
        r => r,
    }
}

#[cfg(not(unix))]
pub(super) fn open(_root: &File, root_path: &Path, name: &str) -> io::Result<File> {
    let path = root_path.join(name);
    if std::fs::symlink_metadata(&path)?.file_type().is_symlink() {
        return Err(io::ErrorKind::NotFound.into());
    }
    File::open(path)
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;

    /// Both paths (openat2 and the fallback) accept in-root links and refuse escaping ones.
    #[test]
    fn both_resolvers_keep_to_the_root() {
        let d = tempfile::tempdir().unwrap();
        let root_path = d.path().join("root");
        std::fs::create_dir_all(root_path.join("sub")).unwrap();
        std::fs::write(root_path.join("sub/x"), b"in").unwrap();
        std::fs::write(d.path().join("secret"), b"out").unwrap();
        let link = |target: &Path, name: &str| std::os::unix::fs::symlink(target, root_path.join(name)).unwrap();
        link(Path::new("sub/x"), "rel");
        link(&root_path.join("sub/x"), "abs");
        link(Path::new("../secret"), "up");
        link(&d.path().join("secret"), "outabs");
        let root_path = std::fs::canonicalize(&root_path).unwrap();
        let root = File::open(&root_path).unwrap();
        for (name, ok) in [("rel", true), ("abs", true), ("up", false), ("outabs", false), ("sub/x", true), ("missing", false)] {
            let read = |f: io::Result<File>| f.ok().map(|mut f| {
                let mut s = String::new();
                io::Read::read_to_string(&mut f, &mut s).unwrap();
                s
            });
            let a = read(open(&root, &root_path, name));
            let b = read(fallback(&root, &root_path, name));
            assert_eq!(a.as_deref(), ok.then_some("in"), "openat2 {name}");
            assert_eq!(b.as_deref(), ok.then_some("in"), "fallback {name}");
        }
    }

    /// The swap race of issue 21 against both resolvers: `link -> sub/x` while `sub` is
    /// exchanged with a symlink to an outside directory. Bounded: 1.5 s or 20 000 opens each.
    #[test]
    fn both_resolvers_survive_the_swap_race() {
        use rustix::fs::{renameat_with, RenameFlags, CWD};
        use std::sync::atomic::{AtomicBool, Ordering};
        let d = tempfile::tempdir().unwrap();
        let (root_path, outside) = (d.path().join("root"), d.path().join("outside"));
        std::fs::create_dir_all(root_path.join("sub")).unwrap();
        std::fs::create_dir(&outside).unwrap();
        std::fs::write(root_path.join("sub/x"), b"in").unwrap();
        std::fs::write(outside.join("x"), b"out").unwrap();
        std::os::unix::fs::symlink("sub/x", root_path.join("link")).unwrap();
        std::os::unix::fs::symlink(&outside, root_path.join("swap")).unwrap();
        let root_path = std::fs::canonicalize(&root_path).unwrap();
        let root = File::open(&root_path).unwrap();
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let swapper = {
            let (stop, a, b) = (std::sync::Arc::clone(&stop), root_path.join("sub"), root_path.join("swap"));
            std::thread::spawn(move || {
                let t0 = std::time::Instant::now();
                while !stop.load(Ordering::Relaxed) && t0.elapsed() < std::time::Duration::from_secs(5) {
                    renameat_with(CWD, &a, CWD, &b, RenameFlags::EXCHANGE).unwrap();
                }
            })
        };
        for (which, f) in [("openat2", open as fn(&File, &Path, &str) -> io::Result<File>), ("fallback", fallback)] {
            let (mut inside, mut refused) = (0, 0);
            let t0 = std::time::Instant::now();
            for _ in 0..20_000 {
                if t0.elapsed() > std::time::Duration::from_millis(1500) {
                    break;
                }
                match f(&root, &root_path, "link") {
                    Ok(mut file) => {
                        let mut s = String::new();
                        io::Read::read_to_string(&mut file, &mut s).unwrap();
                        assert_eq!(s, "in", "{which} opened the file outside the root");
                        inside += 1;
                    }
                    Err(_) => refused += 1,
                }
            }
            assert!(inside > 0 && refused > 0, "{which}: both states seen ({inside} inside, {refused} refused)");
        }
        stop.store(true, Ordering::Relaxed);
        swapper.join().unwrap();
    }
}
