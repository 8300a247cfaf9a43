//! Where sequences live: the [`Store`] trait (tower-http ServeDir's `Backend` idea) with a
//! directory backend, and an `object_store` backend behind the `object-store` feature.
//!
//! A store hands out [`Object`]s: one stored version, opened once per request. Every byte of a
//! response is read through that one object, so a file replaced while it is being served (the
//! dms CLI writes a temporary file and renames it over the old one) never yields a response that
//! mixes two versions: the directory backend reads from the open file handle (the old inode
//! stays readable until closed), the object-store backend sends `If-Match` with the object's
//! ETag on every read. [`Object::version`] is a cheap stand-in for the version (inode and times,
//! or the store's ETag) that keys the manifest cache; the HTTP ETag itself is derived from the
//! content (see `manifest.rs`).
//!
//! Not covered: a file rewritten in place (same inode) while it is read. Replace files by rename.
//!
//! The directory backend keeps handles between requests, revalidated on every request (see
//! `Handles`): the same guarantee, two system calls fewer per request.

use crate::error::ServeError;
use bytes::Bytes;
use futures_util::stream::{self, Stream, StreamExt};
use std::future::Future;
use std::io;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::sync::Arc;

#[path = "store/beneath.rs"]
mod beneath;
#[cfg(feature = "object-store")]
#[path = "store/object.rs"]
mod object;
#[cfg(feature = "object-store")]
pub use object::ObjectStoreBackend;

pub type BoxFuture<'a, T> = Pin<Box<dyn Future<Output = T> + Send + 'a>>;
pub type ByteStream = Pin<Box<dyn Stream<Item = io::Result<Bytes>> + Send>>;

/// Largest read a streamed body holds in memory at once (per response).
pub const BLOCK: u64 = 64 * 1024;
/// Largest sidecar (`ID.json`) read.
const MAX_SIDECAR: u64 = 64 * 1024;
/// Most ids listed.
const MAX_LIST: usize = 100_000;

/// Identifies one stored version without reading its content.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Version {
    /// Device, inode, length, mtime and ctime (nanoseconds) of the open handle.
    File([u64; 5]),
    /// Object-store ETag or version id, and length.
    Object(String, u64),
}

/// A sequence store. Ids passed in are already validated by [`valid_id`].
pub trait Store: Send + Sync + 'static {
    /// For logs: "directory /srv/dms", "s3://bucket/prefix".
    fn describe(&self) -> String;
    /// Ids of the sequences present (file stems of `*.dms` that are valid ids), sorted.
    fn list(&self) -> BoxFuture<'_, Result<Vec<String>, ServeError>>;
    /// Opens the current version of sequence `id`.
    ///
    /// # Errors
    /// `NotFound` if absent (or not a regular file, or a symlink leading outside the root).
    fn open<'a>(&'a self, id: &'a str) -> BoxFuture<'a, Result<Arc<dyn Object>, ServeError>>;
    /// The optional sidecar `ID.json` (at most 64 KiB), e.g. `{"fps": 30}`.
    fn sidecar<'a>(&'a self, id: &'a str) -> BoxFuture<'a, Result<Option<Bytes>, ServeError>>;
}

/// One opened version of a sequence.
pub trait Object: Send + Sync + 'static {
    fn len(&self) -> u64;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    fn version(&self) -> &Version;
    /// Reads exactly `range` (callers keep it small: the preamble, the base layer, one block).
    fn read(&self, range: Range<u64>) -> BoxFuture<'static, io::Result<Bytes>>;
    /// Streams `range` in pieces of at most [`BLOCK`] bytes, read lazily as the body is polled
    /// (so a slow client holds one block, not the file).
    fn stream(&self, range: Range<u64>) -> ByteStream;
}

/// A sequence id is a file stem: 1 to 128 of `A-Z a-z 0-9 . _ -`, not starting with `.`. No
/// separators, so it can name nothing outside the root's top level (no `..`, no `/`, no `\`).
pub fn valid_id(id: &str) -> bool {
    !id.is_empty()
        && id.len() <= 128
        && !id.starts_with('.')
        && id.bytes().all(|b| b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'-'))
}

/// `.dms` files in one directory (not recursive). The root is canonicalized and opened at start;
/// a request opens `ID.dms` beneath that descriptor (`openat2` with `RESOLVE_BENEATH`), so a
/// symlink is followed only while it resolves inside the root, with no window between check and
/// open.
pub struct DirStore {
    root: PathBuf,
    /// The root directory, opened once: every open resolves beneath it.
    root_fd: std::fs::File,
    handles: Arc<Handles>,
}

/// Open handles kept between requests (nginx's `open_file_cache`, revalidated on every request):
/// a request `lstat`s `ROOT/ID.dms` and reuses the handle only if the path still names the same
/// inode with the same size, mtime and ctime, i.e. the same version (a rename-over is a new
/// inode, an in-place write a new mtime). That saves an `open` and a `close` per request. A
/// sweeper thread drops, every [`SWEEP`], the handles whose path no longer matches, so a deleted
/// or replaced file's old inode is released within that time.
#[derive(Default)]
struct Handles {
    map: std::sync::Mutex<std::collections::HashMap<String, (Version, Arc<std::fs::File>)>>,
}

/// Most handles kept.
const MAX_HANDLES: usize = 256;
/// How often stale handles are dropped.
const SWEEP: std::time::Duration = std::time::Duration::from_secs(2);

impl Handles {
    fn get(&self, id: &str, v: &Version) -> Option<Arc<std::fs::File>> {
        let m = self.map.lock().ok()?;
        m.get(id).filter(|e| e.0 == *v).map(|e| Arc::clone(&e.1))
    }

    fn put(&self, id: &str, v: Version, f: Arc<std::fs::File>) {
        let Ok(mut m) = self.map.lock() else { return };
        if m.len() >= MAX_HANDLES && !m.contains_key(id) {
            if let Some(k) = m.keys().next().cloned() {
                m.remove(&k);
            }
        }
        m.insert(id.to_owned(), (v, f));
    }

    fn len(&self) -> usize {
        self.map.lock().map_or(0, |m| m.len())
    }

    /// Drops the handles whose path no longer names their version.
    fn sweep(&self, root: &Path) {
        let ids: Vec<(String, Version)> = match self.map.lock() {
            Ok(m) => m.iter().map(|(k, e)| (k.clone(), e.0.clone())).collect(),
            Err(_) => return,
        };
        for (id, v) in ids {
            let now = std::fs::symlink_metadata(root.join(format!("{id}.dms")))
                .ok()
                .filter(|m| m.file_type().is_file())
                .map(|m| file_version(&m));
            if now.as_ref() != Some(&v) {
                if let Ok(mut m) = self.map.lock() {
                    if m.get(&id).is_some_and(|e| e.0 == v) {
                        m.remove(&id);
                    }
                }
            }
        }
    }
}

impl DirStore {
    /// # Errors
    /// The root does not exist or is not a directory.
    pub fn new(root: impl AsRef<Path>) -> io::Result<Self> {
        let root = std::fs::canonicalize(root.as_ref())?;
        if !root.is_dir() {
            return Err(io::Error::new(io::ErrorKind::InvalidInput, format!("{} is not a directory", root.display())));
        }
        let handles = Arc::new(Handles::default());
        let weak = Arc::downgrade(&handles);
        let sweep_root = root.clone();
        std::thread::Builder::new().name("dms-handle-sweeper".into()).spawn(move || loop {
            std::thread::sleep(SWEEP);
            // Ends with the store.
            let Some(h) = weak.upgrade() else { return };
            h.sweep(&sweep_root);
        })?;
        let root_fd = std::fs::File::open(&root)?;
        Ok(DirStore { root, root_fd, handles })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Open handles kept between requests (for tests and metrics).
    pub fn kept_handles(&self) -> usize {
        self.handles.len()
    }

    /// Opens `ROOT/NAME` read-only, without blocking on a FIFO, as a regular file, resolving
    /// it beneath the root descriptor so that nothing swapped in meanwhile leads outside (see
    /// `store/beneath.rs`).
    fn open_file(&self, name: &str) -> Result<(std::fs::File, std::fs::Metadata), ServeError> {
        let file = beneath::open(&self.root_fd, &self.root, name).map_err(|e| match e.kind() {
            io::ErrorKind::NotFound | io::ErrorKind::PermissionDenied => ServeError::NotFound(name.into()),
            // ELOOP (too many links), ENOTDIR (a file used as a directory): nothing to serve.
            _ if matches!(e.raw_os_error(), Some(libc::ELOOP | libc::ENOTDIR)) => ServeError::NotFound(name.into()),
            _ => ServeError::Io(e),
        })?;
        let meta = file.metadata()?;
        if !meta.is_file() {
            return Err(ServeError::NotFound(name.into()));
        }
        Ok((file, meta))
    }
}

#[cfg(unix)]
fn file_version(m: &std::fs::Metadata) -> Version {
    use std::os::unix::fs::MetadataExt;
    let ns = |s: i64, n: i64| (s as u64).wrapping_mul(1_000_000_000).wrapping_add(n as u64);
    Version::File([m.dev(), m.ino(), m.len(), ns(m.mtime(), m.mtime_nsec()), ns(m.ctime(), m.ctime_nsec())])
}

#[cfg(not(unix))]
fn file_version(m: &std::fs::Metadata) -> Version {
    let t = m.modified().ok().and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok()).map_or(0, |d| d.as_nanos() as u64);
    Version::File([0, 0, m.len(), t, 0])
}

async fn blocking<T: Send + 'static>(f: impl FnOnce() -> Result<T, ServeError> + Send + 'static) -> Result<T, ServeError> {
    tokio::task::spawn_blocking(f).await.map_err(|e| ServeError::Io(io::Error::other(e)))?
}

impl Store for Arc<DirStore> {
    fn describe(&self) -> String {
        format!("directory {}", self.root.display())
    }

    fn list(&self) -> BoxFuture<'_, Result<Vec<String>, ServeError>> {
        let root = self.root.clone();
        Box::pin(blocking(move || {
            let mut ids = Vec::new();
            for entry in std::fs::read_dir(&root)? {
                let entry = entry?;
                let name = entry.file_name();
                let Some(stem) = name.to_str().and_then(|n| n.strip_suffix(".dms")) else { continue };
                if valid_id(stem) {
                    ids.push(stem.to_owned());
                    if ids.len() >= MAX_LIST {
                        break;
                    }
                }
            }
            ids.sort();
            Ok(ids)
        }))
    }

    fn open<'a>(&'a self, id: &'a str) -> BoxFuture<'a, Result<Arc<dyn Object>, ServeError>> {
        // lstat(2), and open(2) + fstat(2) when the kept handle is stale, run on the async
        // worker, as in nginx's event loop: they use the dentry and inode caches, not file
        // data. Data reads never wait for a disk there (`read`).
        let name = format!("{id}.dms");
        let path = self.root.join(&name);
        let kept = std::fs::symlink_metadata(&path).ok().filter(|m| m.file_type().is_file()).map(|m| (file_version(&m), m.len()));
        if let Some((v, len)) = &kept {
            if let Some(file) = self.handles.get(id, v) {
                let obj: Arc<dyn Object> = Arc::new(FileObject { file, len: *len, version: v.clone() });
                return Box::pin(std::future::ready(Ok(obj)));
            }
        }
        let r = self.open_file(&name).map(|(file, meta)| {
            let version = file_version(&meta);
            let file = Arc::new(file);
            // Keep it only if it is what the path names (not a file reached through a symlink).
            if kept.as_ref().is_some_and(|(v, _)| *v == version) {
                self.handles.put(id, version.clone(), Arc::clone(&file));
            }
            let obj: Arc<dyn Object> = Arc::new(FileObject { file, len: meta.len(), version });
            obj
        });
        Box::pin(std::future::ready(r.map_err(|e| match e {
            ServeError::NotFound(_) => ServeError::NotFound(id.to_owned()),
            e => e,
        })))
    }

    fn sidecar<'a>(&'a self, id: &'a str) -> BoxFuture<'a, Result<Option<Bytes>, ServeError>> {
        let this = Arc::clone(self);
        let name = format!("{id}.json");
        Box::pin(blocking(move || {
            let (file, meta) = match this.open_file(&name) {
                Ok(x) => x,
                Err(ServeError::NotFound(_)) => return Ok(None),
                Err(e) => return Err(e),
            };
            if meta.len() > MAX_SIDECAR {
                tracing::warn!(name, "sidecar larger than 64 KiB ignored");
                return Ok(None);
            }
            Ok(Some(read_at(&file, 0..meta.len())?))
        }))
    }
}

/// An open file: reads are `pread`s on the shared handle, on the blocking pool.
struct FileObject {
    file: Arc<std::fs::File>,
    len: u64,
    version: Version,
}

impl Object for FileObject {
    fn len(&self) -> u64 {
        self.len
    }

    fn version(&self) -> &Version {
        &self.version
    }

    fn read(&self, range: Range<u64>) -> BoxFuture<'static, io::Result<Bytes>> {
        read_file(Arc::clone(&self.file), range)
    }

    fn stream(&self, range: Range<u64>) -> ByteStream {
        let file = Arc::clone(&self.file);
        blocks(range, move |r| read_file(Arc::clone(&file), r))
    }
}

/// Reads `range` of `file`: inline if the page cache holds it (Linux `preadv2` with
/// `RWF_NOWAIT`, which fails instead of waiting for the disk), else on the blocking pool.
fn read_file(file: Arc<std::fs::File>, range: Range<u64>) -> BoxFuture<'static, io::Result<Bytes>> {
    #[cfg(target_os = "linux")]
    if range.end - range.start <= BLOCK {
        if let Some(r) = read_cached(&file, range.clone()) {
            return Box::pin(std::future::ready(r));
        }
    }
    Box::pin(async move { tokio::task::spawn_blocking(move || read_at(&file, range)).await.map_err(io::Error::other)? })
}

/// `Some` with the bytes (or a real error) if they could be read without blocking; `None` if
/// they are not all cached or the file system does not support `RWF_NOWAIT`.
#[cfg(target_os = "linux")]
fn read_cached(file: &std::fs::File, range: Range<u64>) -> Option<io::Result<Bytes>> {
    use rustix::io::{Errno, ReadWriteFlags};
    use std::sync::atomic::{AtomicBool, Ordering};
    static UNSUPPORTED: AtomicBool = AtomicBool::new(false);
    if UNSUPPORTED.load(Ordering::Relaxed) {
        return None;
    }
    let n = usize::try_from(range.end - range.start).ok()?;
    let mut buf = vec![0u8; n];
    let mut done = 0usize;
    while done < n {
        let at = range.start + done as u64;
        let slice = buf.get_mut(done..)?;
        match rustix::io::preadv2(file, &mut [io::IoSliceMut::new(slice)], at, ReadWriteFlags::NOWAIT) {
            Ok(0) => return Some(Err(io::ErrorKind::UnexpectedEof.into())),
            Ok(k) => done += k,
            Err(Errno::INTR) => {}
            Err(Errno::AGAIN) => return None,
            Err(Errno::OPNOTSUPP | Errno::NOSYS | Errno::INVAL) => {
                UNSUPPORTED.store(true, Ordering::Relaxed);
                return None;
            }
            Err(e) => return Some(Err(e.into())),
        }
    }
    Some(Ok(Bytes::from(buf)))
}

/// Reads exactly `range`; a file shorter than that (truncated in place) is an error.
fn read_at(file: &std::fs::File, range: Range<u64>) -> io::Result<Bytes> {
    let n = usize::try_from(range.end.saturating_sub(range.start)).map_err(io::Error::other)?;
    let mut buf = vec![0u8; n];
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileExt;
        file.read_exact_at(&mut buf, range.start)?;
    }
    #[cfg(windows)]
    {
        use std::os::windows::fs::FileExt;
        let mut done = 0;
        while done < n {
            let k = file.seek_read(&mut buf[done..], range.start + done as u64)?;
            if k == 0 {
                return Err(io::ErrorKind::UnexpectedEof.into());
            }
            done += k;
        }
    }
    Ok(Bytes::from(buf))
}

/// `range` in blocks of at most [`BLOCK`] bytes, each fetched by `read` when the stream is polled.
pub(crate) fn blocks<F, Fut>(range: Range<u64>, read: F) -> ByteStream
where
    F: Fn(Range<u64>) -> Fut + Send + 'static,
    Fut: Future<Output = io::Result<Bytes>> + Send + 'static,
{
    let s = stream::unfold((range.start, false), move |(pos, failed)| {
        let end = range.end;
        let fut = (pos < end && !failed).then(|| read(pos..end.min(pos + BLOCK)));
        async move {
            let fut = fut?;
            match fut.await {
                Ok(b) => {
                    let next = pos + b.len() as u64;
                    Some((Ok(b), (next, false)))
                }
                Err(e) => Some((Err(e), (pos, true))),
            }
        }
    });
    s.boxed()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids() {
        for ok in ["cylinder", "a", "cow-204.v2", "A_b-C.d", &"x".repeat(128)] {
            assert!(valid_id(ok), "{ok:?}");
        }
        for bad in ["", ".", "..", ".hidden", "../etc/passwd", "a/b", "a\\b", "%2e%2e", "a b", "a\0", "é", &"x".repeat(129)] {
            assert!(!valid_id(bad), "{bad:?}");
        }
    }
}
