//! Where a candidate's chunks wait until the file is written. Chunks are in level-major order
//! (level 0 of every cluster, then level 1, ...), so no byte of a file can be written before
//! its last cluster is built: without somewhere else to put them, the chunks of every cluster
//! built so far are in memory, which grows with the frame count (8 MB at cow x 49, 9 996
//! frames). Given a scratch file ([`super::encode_to`]), each cluster's chunks go there as its
//! worker finishes it, and only their places stay in memory.

use crate::error::Error;
use std::borrow::Cow;
use std::io::{Read, Seek, SeekFrom, Write};
use std::sync::Mutex;

/// One chunk's bytes: held, or `len` bytes at `at` in the scratch file.
pub(super) enum Chunk {
    Held(Vec<u8>),
    Spilled { at: u64, len: usize },
}

impl Chunk {
    pub fn len(&self) -> usize {
        match self {
            Chunk::Held(b) => b.len(),
            Chunk::Spilled { len, .. } => *len,
        }
    }

    /// Keeps the first `len` bytes (a chunk cut by the budget: CSPECK is embedded).
    pub fn truncate(&mut self, new: usize) {
        match self {
            Chunk::Held(b) => b.truncate(new),
            Chunk::Spilled { len, .. } => *len = new.min(*len),
        }
    }
}

/// The chunks' store: memory, or an append-only scratch file (the caller's). Candidates are
/// built one after another, so the chunks of one that is dropped are the file's last bytes
/// until the next is built: [`Store::rewind`] gives them back. Without it the budget search of
/// `builtin:wander:3030x1600 --kg 0.3` left 4.9 MB in the scratch file for a 70 KB output.
pub(super) struct Store<'a> {
    scratch: Option<Mutex<Scratch<'a>>>,
}

struct Scratch<'a> {
    file: &'a std::fs::File,
    end: u64,
}

impl<'a> Store<'a> {
    pub fn new(file: Option<&'a std::fs::File>) -> Store<'a> {
        Store { scratch: file.map(|file| Mutex::new(Scratch { file, end: 0 })) }
    }

    /// Where the next chunk goes: a mark for [`Store::rewind`].
    pub fn mark(&self) -> u64 {
        self.scratch.as_ref().map_or(0, |s| s.lock().unwrap_or_else(|e| e.into_inner()).end)
    }

    /// Drops every chunk kept since `mark`, and their space in the scratch file: the caller
    /// holds none of them any more.
    pub fn rewind(&self, mark: u64) {
        if let Some(s) = &self.scratch {
            let mut s = s.lock().unwrap_or_else(|e| e.into_inner());
            if mark < s.end {
                s.end = mark;
                // Only disk space is at stake: a failure leaves the bytes to be overwritten.
                let _ = s.file.set_len(mark);
            }
        }
    }

    /// Takes a chunk's bytes: into the scratch file if there is one.
    pub fn keep(&self, bytes: Vec<u8>) -> Result<Chunk, Error> {
        let Some(s) = &self.scratch else { return Ok(Chunk::Held(bytes)) };
        let mut s = s.lock().unwrap_or_else(|e| e.into_inner());
        let at = s.end;
        s.file.seek(SeekFrom::Start(at)).and_then(|_| s.file.write_all(&bytes)).map_err(Error::Output)?;
        s.end += bytes.len() as u64;
        Ok(Chunk::Spilled { at, len: bytes.len() })
    }

    /// A chunk's bytes (read back from the scratch file if it is there).
    pub fn bytes<'c>(&self, c: &'c Chunk) -> Result<Cow<'c, [u8]>, Error> {
        match c {
            Chunk::Held(b) => Ok(Cow::Borrowed(b)),
            Chunk::Spilled { at, len } => {
                let s = self.scratch.as_ref().expect("a spilled chunk has a scratch file");
                let mut s = s.lock().unwrap_or_else(|e| e.into_inner());
                let mut out = vec![0; *len];
                s.file.seek(SeekFrom::Start(*at)).and_then(|_| s.file.read_exact(&mut out)).map_err(Error::Output)?;
                Ok(Cow::Owned(out))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spilled_chunks_read_back_as_kept_and_cut() {
        let dir = std::env::temp_dir().join(format!("dms-chunks-{}", std::process::id()));
        let file = std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(true).open(&dir).unwrap();
        for store in [Store::new(None), Store::new(Some(&file))] {
            let mut a = store.keep(vec![1, 2, 3, 4]).unwrap();
            let b = store.keep(vec![9; 1000]).unwrap();
            a.truncate(2);
            assert_eq!(&*store.bytes(&a).unwrap(), &[1, 2]);
            assert_eq!(a.len(), 2);
            assert_eq!(&*store.bytes(&b).unwrap(), &[9; 1000][..]);
            // A rewound chunk's space is reused; the chunks before the mark are intact.
            let mark = store.mark();
            drop(store.keep(vec![7; 500]).unwrap());
            store.rewind(mark);
            let c = store.keep(vec![5; 3]).unwrap();
            assert_eq!(store.mark(), if matches!(c, Chunk::Spilled { .. }) { 1007 } else { 0 });
            assert_eq!((&*store.bytes(&a).unwrap(), &*store.bytes(&c).unwrap()), (&[1, 2][..], &[5, 5, 5][..]));
        }
        assert_eq!(file.metadata().unwrap().len(), 1007);
        std::fs::remove_file(dir).unwrap();
    }
}
