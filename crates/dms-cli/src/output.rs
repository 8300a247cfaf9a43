//! Writing results without leaving partial files behind.

use anyhow::{bail, Context, Result};
use std::path::Path;

/// What `-o` of `dms decode` and `dms fetch` names, decided from the path before any work.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SequenceOutput {
    /// A folder of OBJ frames (a path without an extension, or an existing folder).
    ObjFolder,
    Pc2,
    Mdd,
    Glb,
    Gltf,
    Usda,
}

/// The extensions `-o` knows, as the error lists them.
const KNOWN: &str = ".pc2, .mdd, .glb, .gltf, .usda, or a folder (a path without an extension) for OBJ frames";

impl SequenceOutput {
    /// The kind of output `path` names, checked with [`check_parent`]; an extension dms does
    /// not write is an error that lists the known ones (a folder named `out.obj` is not made).
    pub fn of(path: &Path) -> Result<SequenceOutput> {
        check_parent(path)?;
        if path.is_dir() {
            return Ok(SequenceOutput::ObjFolder);
        }
        let Some(ext) = path.extension() else { return Ok(SequenceOutput::ObjFolder) };
        Ok(match ext.to_string_lossy().to_ascii_lowercase().as_str() {
            "pc2" => SequenceOutput::Pc2,
            "mdd" => SequenceOutput::Mdd,
            "glb" => SequenceOutput::Glb,
            "gltf" => SequenceOutput::Gltf,
            "usda" => SequenceOutput::Usda,
            other => bail!("-o {}: dms does not write .{other} files; it writes {KNOWN}", path.display()),
        })
    }
}

/// Checks, before any work, that an output path can be written: its folder exists and the
/// path is not itself a folder (for a file output).
pub fn check_file_output(path: &Path) -> Result<()> {
    check_parent(path)?;
    if path.is_dir() {
        bail!("-o {}: is a folder; give a file name", path.display());
    }
    Ok(())
}

/// The folder `path` is in (`.` for a bare name).
fn folder_of(path: &Path) -> &Path {
    path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."))
}

/// The folder an output goes in must exist (dms does not create parents).
fn check_parent(path: &Path) -> Result<()> {
    let dir = folder_of(path);
    if !dir.is_dir() {
        bail!("-o {}: folder {} does not exist", path.display(), dir.display());
    }
    Ok(())
}

/// Writes `path` through a temporary file in the same folder: `write` fills it, and it is
/// renamed over `path` once written and on disk. On any error the temporary file is removed
/// and `path` is left as it was.
pub fn write_atomic<T>(path: &Path, write: impl FnOnce(&mut std::io::BufWriter<std::fs::File>) -> Result<T>) -> Result<T> {
    let dir = folder_of(path);
    let name = path.file_name().context("output path has no file name")?;
    let tmp = dir.join(format!(".{}.{}.tmp", name.to_string_lossy(), std::process::id()));
    let run = || -> Result<T> {
        let file = std::fs::File::create(&tmp).with_context(|| format!("writing {}", path.display()))?;
        let mut out = std::io::BufWriter::new(file);
        let value = write(&mut out)?;
        let finish = |out: std::io::BufWriter<std::fs::File>| -> std::io::Result<()> {
            out.into_inner().map_err(std::io::IntoInnerError::into_error)?.sync_all()?;
            std::fs::rename(&tmp, path)
        };
        finish(out).with_context(|| format!("writing {}", path.display()))?;
        Ok(value)
    };
    run().inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })
}

/// A scratch file in the folder of `output` (not in the temporary folder, which may be held in
/// memory), removed when dropped; for the encoder's chunks (`dms_core::encode_to`).
pub fn scratch_for(output: &Path) -> Result<std::fs::File> {
    tempfile::tempfile_in(folder_of(output)).with_context(|| format!("creating a scratch file in {}", folder_of(output).display()))
}

/// Runs `work` while `bar` follows `done` (a count `work` raises from its threads), every
/// 100 ms, then finishes the bar.
pub fn with_bar<T>(bar: &Bar, done: &std::sync::atomic::AtomicU64, work: impl FnOnce() -> T) -> T {
    use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
    let finished = AtomicBool::new(false);
    let out = std::thread::scope(|s| {
        s.spawn(|| {
            while !finished.load(Relaxed) {
                bar.set(done.load(Relaxed));
                std::thread::sleep(std::time::Duration::from_millis(100));
            }
        });
        let out = work();
        finished.store(true, Relaxed);
        out
    });
    bar.finish();
    out
}

/// A long job's progress on stderr: a bar with the elapsed time and an estimate of the time
/// left when stderr is a terminal (indicatif), a plain line at every tenth otherwise (logs,
/// CI), nothing with `--quiet`. The total may be raised as the job learns it (an encode under
/// a budget reads some frames more than once).
pub struct Bar {
    bar: Option<indicatif::ProgressBar>,
    plain: Option<Plain>,
}

struct Plain {
    label: String,
    unit: &'static str,
    start: std::time::Instant,
    total: std::sync::atomic::AtomicU64,
    /// The last tenth printed.
    tenth: std::sync::atomic::AtomicU64,
}

impl Bar {
    /// A bar for `total` units of work (`unit`: what they are, for the plain lines).
    pub fn new(progress: &Progress, label: &str, total: u64, unit: &'static str) -> Bar {
        use std::io::IsTerminal;
        if progress.quiet {
            return Bar { bar: None, plain: None };
        }
        if std::io::stderr().is_terminal() {
            let style = indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {percent:>3}% {elapsed_precise} (about {eta} left)")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> ");
            let bar = indicatif::ProgressBar::new(total.max(1)).with_style(style).with_message(label.to_string());
            return Bar { bar: Some(bar), plain: None };
        }
        let total = std::sync::atomic::AtomicU64::new(total.max(1));
        let plain = Plain { label: label.to_string(), unit, start: progress.start, total, tenth: Default::default() };
        Bar { bar: None, plain: Some(plain) }
    }

    /// `done` units of the total are done (a total below it is raised to it).
    pub fn set(&self, done: u64) {
        use std::sync::atomic::Ordering::Relaxed;
        if let Some(b) = &self.bar {
            if done > b.length().unwrap_or(0) {
                b.set_length(done);
            }
            b.set_position(done);
        }
        if let Some(p) = &self.plain {
            let total = p.total.fetch_max(done, Relaxed).max(done);
            let tenth = 10 * done / total;
            if tenth > p.tenth.fetch_max(tenth, Relaxed) && tenth < 10 {
                eprintln!("[{:>7.2}s] {}: {} % ({done} of {total} {})", p.start.elapsed().as_secs_f64(), p.label, 10 * tenth, p.unit);
            }
        }
    }

    /// Ends the bar (it disappears from a terminal; the caller's next line says what was done).
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// Progress messages on stderr (silenced by --quiet), with the time since start.
pub struct Progress {
    pub quiet: bool,
    pub start: std::time::Instant,
}

impl Progress {
    pub fn new(quiet: bool) -> Self {
        Progress { quiet, start: std::time::Instant::now() }
    }
    pub fn step(&self, msg: impl std::fmt::Display) {
        if !self.quiet {
            eprintln!("[{:>7.2}s] {msg}", self.start.elapsed().as_secs_f64());
        }
    }
    /// Something the user should know whatever `--quiet` says: what is not kept or not found.
    pub fn warn(&self, msg: impl std::fmt::Display) {
        eprintln!("warning: {msg}");
    }
}

/// `println!` for reports whose output is the job (`info`, `eval`): when stdout is closed early
/// (`dms info f | head`) the program ends quietly with success instead of panicking.
macro_rules! say {
    ($($arg:tt)*) => {
        if !$crate::output::line(format_args!($($arg)*)) {
            std::process::exit(0);
        }
    };
}

/// Writes one line to stdout; `false` once stdout is closed (a reader that went away). Any other
/// write error is reported, exit code 2.
pub fn line(args: std::fmt::Arguments) -> bool {
    use std::io::Write as _;
    match writeln!(std::io::stdout().lock(), "{args}") {
        Ok(()) => true,
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => false,
        Err(e) => {
            eprintln!("error: writing to stdout: {e}");
            std::process::exit(2);
        }
    }
}
