//! Reading and writing mesh sequences: per-frame OBJ files and PC2 point caches.
//!
//! # Inputs
//! [`read_input`] takes what a user types and resolves it, in this order:
//! - an existing directory: its `*.obj` files ([`obj_files_in_dir`]), one frame each;
//! - an existing file ending in `.pc2`: a point cache ([`read_pc2`]); it carries no faces, so
//!   the connectivity comes from the OBJ file given as `faces` (required, and only allowed, here);
//! - an existing file ending in `.mdd`: a big-endian point cache with frame times
//!   ([`read_mdd`]), faces from `faces` as for PC2;
//! - an existing file ending in `.gltf` or `.glb`: one mesh primitive animated by morph targets
//!   or a skin ([`gltf::GltfFrames`]; which mesh, primitive and animation, and the sampling
//!   rate, from [`InputOptions`]);
//! - an existing file ending in `.txt` or `.lst`: a list of OBJ paths, one per line, relative to
//!   the list file's directory; blank lines and lines starting with `#` are skipped;
//! - an existing file ending in `.obj`: a one-frame sequence;
//! - otherwise, a pattern with `*` or `?` in its file-name part ([`expand_glob`]).
//!
//! A directory, list or pattern that yields no file is an [`InputErrorKind::NoFrames`] error
//! located at the directory, list or pattern.
//!
//! # Frame order
//! Frames are files in *natural* order of their names: runs of digits compare as numbers, so
//! `2.obj` comes before `10.obj` and `frame_0009.obj` before `frame_0010.obj`; names that
//! compare equal that way (`1.obj`, `01.obj`) are ordered bytewise. Names starting with `.`
//! are skipped (editor and macOS `._` droppings would not parse as frames).
//!
//! # Sequences from OBJ frames
//! Frame 0 defines the connectivity and N; every other frame must have N vertices and the same
//! triangles, in the same order (see [`obj`] for the parsing rules). Errors name the file, the
//! frame (from 0) and, when there is one, the line.
//!
//! # Writers
//! [`write_obj_sequence`] and [`write_pc2`] never leave a half-written result under the target
//! name: see [`write_obj_sequence`] for the directory rules.

mod atomic;
pub mod gltf;
pub mod mdd;
pub mod mtl;
pub mod normals;
pub mod obj;
pub mod pc2;
#[cfg(test)]
mod test_support;

use std::cmp::Ordering;
use std::path::{Path, PathBuf};

use crate::error::{InputError, InputErrorKind};
use crate::sequence::Sequence;
use crate::source::FrameSource;

pub use obj::{read_obj_sequence, write_obj_sequence};
pub use mdd::{read_mdd, write_mdd};
pub use pc2::{read_pc2, write_pc2};

/// Bytes of positions a writer reads from its source at once ([`for_each_block`]).
const WRITE_BYTES: usize = 16 << 20;

/// Calls `f` with every block of `src`'s frames in order (the first frame's index, the
/// frames), at least one frame per block: a writer's memory is one block, not the sequence.
fn for_each_block(src: &dyn FrameSource, f: impl FnMut(usize, &[[f32; 3]]) -> std::io::Result<()>) -> std::io::Result<()> {
    for_each_block_of(src, WRITE_BYTES, f)
}

/// [`for_each_block`] with blocks of about `bytes` (`source::for_each_block`, in io errors).
fn for_each_block_of(src: &dyn FrameSource, bytes: usize, f: impl FnMut(usize, &[[f32; 3]]) -> std::io::Result<()>) -> std::io::Result<()> {
    let per = (bytes / (12 * src.vertex_count().max(1))).max(1);
    crate::source::for_each_block(src, per, f)
}

/// Reads a mesh sequence from a directory, glob pattern, `.pc2` file, `.txt`/`.lst` list of OBJ
/// files, or single `.obj` file (resolution rules in the module docs).
///
/// # Errors
/// [`InputError`] naming the file (and frame and line where they apply) at fault.
pub fn read_input(input: &str, faces: Option<&Path>) -> Result<Sequence, InputError> {
    let path = Path::new(input);
    match classify_with(input, faces)? {
        InputKind::Dir => read_obj_sequence(&obj_files_in_dir(path)?),
        InputKind::Pc2 => match faces {
            Some(faces) => read_pc2(path, faces),
            None => Err(needs_faces(path)),
        },
        InputKind::Mdd => match faces {
            Some(faces) => read_mdd(path, faces),
            None => Err(needs_faces(path)),
        },
        InputKind::List => read_obj_sequence(&read_list_file(path)?),
        InputKind::Obj => read_obj_sequence(&[path.to_path_buf()]),
        InputKind::Glob => read_obj_sequence(&expand_glob(input)?),
        InputKind::Gltf => crate::source::to_sequence(&gltf::GltfFrames::open(path, &Default::default())?),
    }
}

/// How to read an input beyond its path: the faces of a point cache, the choices of a glTF file.
///
/// ```
/// use dms_core::io::InputOptions;
/// let o = InputOptions { faces: Some("mesh.obj".into()), ..Default::default() };
/// assert!(o.gltf.mesh.is_none());
/// ```
#[derive(Debug, Clone, Default, PartialEq)]
pub struct InputOptions {
    /// The OBJ file with the connectivity of a `.pc2` input (`--faces`).
    pub faces: Option<PathBuf>,
    /// Mesh, primitive, animation and sampling rate of a `.gltf`/`.glb` input.
    pub gltf: gltf::GltfOptions,
}

impl InputOptions {
    /// The flags that only a glTF input uses and that are set (for the error when the input is not glTF).
    fn gltf_flags(&self) -> Vec<&'static str> {
        let g = &self.gltf;
        [(g.mesh.is_some(), "--mesh"), (g.primitive.is_some(), "--primitive"), (g.animation.is_some(), "--animation")]
            .into_iter()
            .filter_map(|(set, flag)| set.then_some(flag))
            .collect()
    }
}

/// [`open_input`] with every option: a glTF input's choices, which other inputs refuse.
///
/// # Errors
/// As [`open_input`]; a glTF-only choice given for another kind of input is a `Parse` error
/// naming the flag.
///
/// ```
/// use dms_core::io::{open_input_with, InputOptions};
/// let opts = InputOptions { gltf: dms_core::io::gltf::GltfOptions { mesh: Some("0".into()), ..Default::default() }, ..Default::default() };
/// let dir = std::env::temp_dir().join(format!("dms-doc-open-with-{}", std::process::id()));
/// dms_core::io::write_obj_sequence(&dir, &dms_core::synth::twisting_cylinder(8, 6, 2)).unwrap();
/// let e = open_input_with(dir.to_str().unwrap(), &opts).err().unwrap();
/// assert!(e.to_string().contains("--mesh"));
/// # std::fs::remove_dir_all(&dir).unwrap();
/// ```
pub fn open_input_with(input: &str, opts: &InputOptions) -> Result<Box<dyn FrameSource>, InputError> {
    let kind = classify_with(input, opts.faces.as_deref())?;
    let flags = opts.gltf_flags();
    if kind != InputKind::Gltf && !flags.is_empty() {
        return Err(parse_error(format!("{} only apply to a .gltf or .glb input", flags.join(", "))).in_file(Path::new(input)));
    }
    if kind == InputKind::Gltf {
        return Ok(Box::new(gltf::GltfFrames::open(Path::new(input), &opts.gltf)?));
    }
    open_input(input, opts.faces.as_deref())
}

/// Opens the same inputs as [`read_input`] for reading frames on demand, so that an encoder
/// holds one cluster of frames at a time: OBJ folders, lists and patterns parse a file per
/// frame when it is read ([`obj::ObjFrames`]), a PC2 cache seeks to it ([`pc2::Pc2Frames`]);
/// a single OBJ file is read whole.
///
/// # Errors
/// As [`read_input`] for what can be checked up front (paths, frame 0, the PC2 header and
/// faces); errors of later frames come from [`FrameSource::read`], naming file and frame.
pub fn open_input(input: &str, faces: Option<&Path>) -> Result<Box<dyn FrameSource>, InputError> {
    let path = Path::new(input);
    Ok(match classify_with(input, faces)? {
        InputKind::Dir => Box::new(obj::ObjFrames::open(obj_files_in_dir(path)?)?),
        InputKind::Pc2 => match faces {
            Some(faces) => Box::new(pc2::Pc2Frames::open(path, faces)?),
            None => return Err(needs_faces(path)),
        },
        InputKind::Mdd => match faces {
            Some(faces) => Box::new(mdd::open_mdd(path, faces)?),
            None => return Err(needs_faces(path)),
        },
        InputKind::List => Box::new(obj::ObjFrames::open(read_list_file(path)?)?),
        InputKind::Obj => Box::new(read_obj_sequence(&[path.to_path_buf()])?),
        InputKind::Glob => Box::new(obj::ObjFrames::open(expand_glob(input)?)?),
        InputKind::Gltf => Box::new(gltf::GltfFrames::open(path, &Default::default())?),
    })
}

/// A point cache without the OBJ file of its faces.
fn needs_faces(cache: &Path) -> InputError {
    parse_error("a point cache has no faces: give an OBJ file with them (--faces mesh.obj)").in_file(cache)
}

#[derive(Debug, PartialEq, Eq)]
enum InputKind {
    Dir,
    Pc2,
    Mdd,
    List,
    Obj,
    Glob,
    Gltf,
}

/// [`classify`], and a faces file only where it is used.
fn classify_with(input: &str, faces: Option<&Path>) -> Result<InputKind, InputError> {
    let kind = classify(input)?;
    if faces.is_some() && !matches!(kind, InputKind::Pc2 | InputKind::Mdd) {
        return Err(parse_error(
            "an OBJ file for the faces is only used with a .pc2 or .mdd input (the others carry their own)",
        )
        .in_file(Path::new(input)));
    }
    Ok(kind)
}

/// Existing paths win over patterns, so a file literally named `a?.obj` is still readable.
fn classify(input: &str) -> Result<InputKind, InputError> {
    let path = Path::new(input);
    if path.is_dir() {
        return Ok(InputKind::Dir);
    }
    if path.is_file() {
        return if has_extension(path, &["pc2"]) {
            Ok(InputKind::Pc2)
        } else if has_extension(path, &["mdd"]) {
            Ok(InputKind::Mdd)
        } else if has_extension(path, &["txt", "lst"]) {
            Ok(InputKind::List)
        } else if has_extension(path, &["obj"]) {
            Ok(InputKind::Obj)
        } else if has_extension(path, &["gltf", "glb"]) {
            Ok(InputKind::Gltf)
        } else {
            Err(parse_error(
                "unsupported input: expected a directory of OBJ files, a glob pattern, a .pc2 or .mdd file, \
                 a .txt/.lst list of OBJ files, an .obj file, or a .gltf/.glb file",
            )
            .in_file(path))
        };
    }
    if has_wildcards(input) {
        return Ok(InputKind::Glob);
    }
    Err(InputError::new(InputErrorKind::Io(std::io::Error::new(
        std::io::ErrorKind::NotFound,
        "no such file or directory",
    )))
    .in_file(path))
}

/// The `*.obj` files (extension in any case) directly in `dir`, in natural order.
///
/// # Errors
/// `Io` if the directory cannot be read; `NoFrames` if it holds no OBJ file.
pub fn obj_files_in_dir(dir: &Path) -> Result<Vec<PathBuf>, InputError> {
    let mut files = list_dir(dir, |name| {
        !name.starts_with('.') && Path::new(name).extension().is_some_and(|e| e.eq_ignore_ascii_case("obj"))
    })?;
    if files.is_empty() {
        return Err(InputError::new(InputErrorKind::NoFrames).in_file(dir));
    }
    sort_natural(&mut files);
    Ok(files)
}

/// The files matching `pattern`, in natural order. `*` matches any run of characters and `?`
/// one character, in the file-name part only (`frames/frame_*.obj`); the directory part is
/// taken literally. As in a shell, a leading `.` must be matched explicitly.
///
/// # Errors
/// `Parse` for wildcards in the directory part, `Io` if the directory cannot be read,
/// `NoFrames` (located at the pattern) if nothing matches.
pub fn expand_glob(pattern: &str) -> Result<Vec<PathBuf>, InputError> {
    let p = Path::new(pattern);
    let Some(name_pattern) = p.file_name().and_then(|n| n.to_str()) else {
        return Err(parse_error("the pattern has no file-name part").in_file(p));
    };
    let parent = p.parent().unwrap_or(Path::new(""));
    if has_wildcards(&parent.to_string_lossy()) {
        return Err(parse_error("wildcards are allowed only in the file-name part of a pattern").in_file(p));
    }
    let pat: Vec<char> = name_pattern.chars().collect();
    let dir = if parent.as_os_str().is_empty() { Path::new(".") } else { parent };
    let mut files = list_dir(dir, |name| {
        (!name.starts_with('.') || name_pattern.starts_with('.'))
            && wildcard_match(&pat, &name.chars().collect::<Vec<_>>())
    })?;
    if files.is_empty() {
        return Err(InputError::new(InputErrorKind::NoFrames).in_file(p));
    }
    // Keep the paths as the user spelled them (`frame_1.obj`, not `./frame_1.obj`).
    if parent.as_os_str().is_empty() {
        for f in &mut files {
            if let Some(name) = f.file_name() {
                *f = PathBuf::from(name);
            }
        }
    }
    sort_natural(&mut files);
    Ok(files)
}

/// The OBJ paths listed in a `.txt`/`.lst` file, relative to its directory.
fn read_list_file(list: &Path) -> Result<Vec<PathBuf>, InputError> {
    let text = std::fs::read_to_string(list).map_err(|e| io_error(e, list))?;
    let base = list.parent().unwrap_or(Path::new(""));
    let files: Vec<PathBuf> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(|l| base.join(l))
        .collect();
    if files.is_empty() {
        return Err(InputError::new(InputErrorKind::NoFrames).in_file(list));
    }
    Ok(files)
}

/// Regular files (or links to them) in `dir` whose names pass `keep`, unsorted.
fn list_dir(dir: &Path, keep: impl Fn(&str) -> bool) -> Result<Vec<PathBuf>, InputError> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| io_error(e, dir))? {
        let entry = entry.map_err(|e| io_error(e, dir))?;
        let name = entry.file_name();
        let path = entry.path();
        if keep(&name.to_string_lossy()) && path.is_file() {
            out.push(path);
        }
    }
    Ok(out)
}

fn sort_natural(files: &mut [PathBuf]) {
    let name = |p: &PathBuf| p.file_name().map(|n| n.as_encoded_bytes().to_vec()).unwrap_or_default();
    files.sort_by_cached_key(|p| (NaturalKey(name(p)), p.clone()));
}

/// A file name ordered naturally (see the module docs).
#[derive(PartialEq, Eq)]
struct NaturalKey(Vec<u8>);

impl Ord for NaturalKey {
    fn cmp(&self, other: &Self) -> Ordering {
        natural_cmp(&self.0, &other.0)
    }
}
impl PartialOrd for NaturalKey {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// Compares digit runs by value (any length: no integer overflow) and other bytes bytewise.
fn natural_cmp(a: &[u8], b: &[u8]) -> Ordering {
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        if a[i].is_ascii_digit() && b[j].is_ascii_digit() {
            let (si, sj) = (i, j);
            while i < a.len() && a[i].is_ascii_digit() {
                i += 1;
            }
            while j < b.len() && b[j].is_ascii_digit() {
                j += 1;
            }
            let (x, y) = (trim_zeros(&a[si..i]), trim_zeros(&b[sj..j]));
            let o = x.len().cmp(&y.len()).then_with(|| x.cmp(y));
            if o != Ordering::Equal {
                return o;
            }
        } else {
            let o = a[i].cmp(&b[j]);
            if o != Ordering::Equal {
                return o;
            }
            i += 1;
            j += 1;
        }
    }
    (a.len() - i).cmp(&(b.len() - j))
}

fn trim_zeros(digits: &[u8]) -> &[u8] {
    let k = digits.iter().take_while(|&&d| d == b'0').count();
    &digits[k..]
}

/// `*` and `?` matching with single-star backtracking (linear in practice, never exponential).
fn wildcard_match(pat: &[char], name: &[char]) -> bool {
    let (mut p, mut n) = (0, 0);
    let mut star: Option<(usize, usize)> = None;
    while n < name.len() {
        if p < pat.len() && (pat[p] == '?' || pat[p] == name[n]) {
            p += 1;
            n += 1;
        } else if p < pat.len() && pat[p] == '*' {
            star = Some((p, n));
            p += 1;
        } else if let Some((sp, sn)) = star {
            p = sp + 1;
            n = sn + 1;
            star = Some((sp, sn + 1));
        } else {
            return false;
        }
    }
    pat[p..].iter().all(|&c| c == '*')
}

fn has_wildcards(s: &str) -> bool {
    s.contains(['*', '?'])
}

fn has_extension(path: &Path, exts: &[&str]) -> bool {
    path.extension().is_some_and(|e| exts.iter().any(|x| e.eq_ignore_ascii_case(x)))
}

fn parse_error(msg: impl Into<String>) -> InputError {
    InputError::new(InputErrorKind::Parse(msg.into()))
}

fn io_error(e: std::io::Error, path: &Path) -> InputError {
    InputError::new(InputErrorKind::Io(e)).in_file(path)
}

#[cfg(test)]
mod tests {
    use super::test_support::{sample_sequence, TempDir};
    use super::*;

    fn names(files: &[PathBuf]) -> Vec<String> {
        files.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect()
    }

    #[test]
    fn natural_order() {
        let mut v: Vec<PathBuf> = ["10.obj", "2.obj", "1.obj", "01.obj", "a9b.obj", "a10a.obj", "a10.obj", "frame_0100.obj", "frame_0009.obj"]
            .iter()
            .map(PathBuf::from)
            .collect();
        sort_natural(&mut v);
        assert_eq!(
            names(&v),
            ["01.obj", "1.obj", "2.obj", "10.obj", "a9b.obj", "a10.obj", "a10a.obj", "frame_0009.obj", "frame_0100.obj"]
        );
        // Digit runs longer than any integer type still compare by value.
        assert_eq!(natural_cmp(b"99999999999999999999999", b"100000000000000000000000"), Ordering::Less);
    }

    #[test]
    fn wildcards() {
        let m = |p: &str, n: &str| wildcard_match(&p.chars().collect::<Vec<_>>(), &n.chars().collect::<Vec<_>>());
        assert!(m("frame_*.obj", "frame_0001.obj"));
        assert!(m("frame_*.obj", "frame_.obj"));
        assert!(!m("frame_*.obj", "frame_1.obj.bak"));
        assert!(m("?.obj", "7.obj"));
        assert!(!m("?.obj", "17.obj"));
        assert!(m("*a*b*", "xxaybzb"));
        assert!(m("é?.obj", "éx.obj"));
        assert!(m("**", ""));
    }

    #[test]
    fn dir_listing_and_glob() {
        let t = TempDir::new("listing");
        for n in ["10.obj", "2.obj", "1.OBJ", "notes.txt", ".hidden.obj", "x_3.obj"] {
            std::fs::write(t.path().join(n), "v 0 0 0\n").unwrap();
        }
        std::fs::create_dir(t.path().join("sub.obj")).unwrap();
        assert_eq!(names(&obj_files_in_dir(t.path()).unwrap()), ["1.OBJ", "2.obj", "10.obj", "x_3.obj"]);
        let pat = t.path().join("?*.obj");
        assert_eq!(names(&expand_glob(pat.to_str().unwrap()).unwrap()), ["2.obj", "10.obj", "x_3.obj"]);
        let pat = t.path().join("x_?.obj");
        assert_eq!(names(&expand_glob(pat.to_str().unwrap()).unwrap()), ["x_3.obj"]);
        let pat = t.path().join(".h*");
        assert_eq!(names(&expand_glob(pat.to_str().unwrap()).unwrap()), [".hidden.obj"]);

        let none = t.path().join("y_*.obj");
        let e = expand_glob(none.to_str().unwrap()).unwrap_err();
        assert!(matches!(e.kind, InputErrorKind::NoFrames));
        assert_eq!(e.location.file.as_deref(), Some(none.as_path()));
        let bad = t.path().join("*").join("a.obj");
        assert!(matches!(expand_glob(bad.to_str().unwrap()).unwrap_err().kind, InputErrorKind::Parse(_)));

        let empty = TempDir::new("listing-empty");
        let e = obj_files_in_dir(empty.path()).unwrap_err();
        assert!(matches!(e.kind, InputErrorKind::NoFrames));
        assert_eq!(e.location.file.as_deref(), Some(empty.path()));
    }

    #[test]
    fn read_input_resolves_every_kind() {
        let t = TempDir::new("read-input");
        let seq = sample_sequence(3);
        let frames = t.path().join("frames");
        write_obj_sequence(&frames, &seq).unwrap();
        let s = |p: &Path| p.to_str().unwrap().to_owned();

        assert_eq!(read_input(&s(&frames), None).unwrap(), seq);
        assert_eq!(read_input(&s(&frames.join("frame_*.obj")), None).unwrap(), seq);

        // A list file with paths relative to itself, comments and blank lines.
        let list = t.path().join("frames.lst");
        std::fs::write(&list, "# frames\nframes/frame_00001.obj\n\n  frames/frame_00003.obj \r\n").unwrap();
        let got = read_input(&s(&list), None).unwrap();
        assert_eq!(got.frame_count(), 2);
        assert_eq!(got.frame(1), seq.frame(2));

        let one = read_input(&s(&frames.join("frame_00002.obj")), None).unwrap();
        assert_eq!(one.frame(0), seq.frame(1));

        let pc2 = t.path().join("seq.pc2");
        write_pc2(&pc2, &seq).unwrap();
        let faces = frames.join("frame_00001.obj");
        assert_eq!(read_input(&s(&pc2), Some(&faces)).unwrap(), seq);
        assert!(matches!(read_input(&s(&pc2), None).unwrap_err().kind, InputErrorKind::Parse(_)));
        assert!(matches!(read_input(&s(&frames), Some(&faces)).unwrap_err().kind, InputErrorKind::Parse(_)));
    }

    #[test]
    fn open_input_reads_frames_on_demand_as_read_input_reads_them() {
        use crate::source::to_sequence;
        let t = TempDir::new("open-input");
        let seq = sample_sequence(7);
        let frames = t.path().join("frames");
        write_obj_sequence(&frames, &seq).unwrap();
        let pc2 = t.path().join("seq.pc2");
        write_pc2(&pc2, &seq).unwrap();
        let faces = frames.join("frame_00001.obj");
        let s = |p: &Path| p.to_str().unwrap().to_owned();
        let n = seq.vertex_count();
        for (input, faces) in [(s(&frames), None), (s(&frames.join("*.obj")), None), (s(&pc2), Some(faces.as_path()))] {
            let src = open_input(&input, faces).unwrap();
            assert_eq!(to_sequence(&*src).unwrap(), seq, "{input}");
            assert_eq!(&src.read(2..5).unwrap()[..], &seq.positions()[2 * n..5 * n], "{input}");
            assert!(src.read(6..8).is_err());
        }
        // A damaged frame is found when it is read, named by file and frame.
        std::fs::write(frames.join("frame_00005.obj"), "v 0 0 0\n").unwrap();
        let src = open_input(&s(&frames), None).unwrap();
        assert!(src.read(0..4).is_ok());
        let e = src.read(3..6).unwrap_err();
        assert_eq!(e.location.frame, Some(4));
        assert!(e.to_string().contains("frame_00005.obj"), "{e}");
        // A NaN in a point cache, at its frame and vertex.
        let mut bytes = std::fs::read(&pc2).unwrap();
        let at = 32 + (5 * n + 2) * 12 + 4;
        bytes[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        std::fs::write(&pc2, &bytes).unwrap();
        let src = open_input(&s(&pc2), Some(&faces)).unwrap();
        let e = src.read(0..7).unwrap_err();
        assert_eq!(e.location.frame, Some(5));
        assert!(matches!(e.kind, InputErrorKind::NonFinite { vertex: 2 }));
    }

    #[test]
    fn read_input_reports_nothing_found() {
        let t = TempDir::new("read-input-missing");
        let missing = t.path().join("nope");
        let e = read_input(missing.to_str().unwrap(), None).unwrap_err();
        assert!(matches!(e.kind, InputErrorKind::Io(ref io) if io.kind() == std::io::ErrorKind::NotFound));
        assert_eq!(e.location.file.as_deref(), Some(missing.as_path()));
        assert!(e.to_string().contains("nope"));

        let pat = t.path().join("*.obj");
        let e = read_input(pat.to_str().unwrap(), None).unwrap_err();
        assert!(matches!(e.kind, InputErrorKind::NoFrames));

        let list = t.path().join("empty.txt");
        std::fs::write(&list, "# nothing\n\n").unwrap();
        let e = read_input(list.to_str().unwrap(), None).unwrap_err();
        assert!(matches!(e.kind, InputErrorKind::NoFrames));
        assert_eq!(e.location.file.as_deref(), Some(list.as_path()));

        let other = t.path().join("mesh.ply");
        std::fs::write(&other, "ply\n").unwrap();
        assert!(matches!(read_input(other.to_str().unwrap(), None).unwrap_err().kind, InputErrorKind::Parse(_)));
    }

    /// A decoded file streamed to the writers block by block (blocks across cluster boundaries,
    /// and of one frame) gives the same frames and the same files as the whole decode.
    #[test]
    fn writers_stream_a_decoders_frames() {
        use crate::{encode, synth, EncoderConfig, Limits, ProgressiveDecoder, Reconstruction};
        let seq = synth::Wander::new(60, 130, 3).sequence();
        let file = encode(&seq, &EncoderConfig { max_cluster_len: 50, ..Default::default() }).unwrap();
        let whole = crate::decode(&file, &Limits::default()).unwrap();
        let mut d = ProgressiveDecoder::of_file(&file, &Limits::default()).unwrap();
        let src = Reconstruction::new(&mut d).unwrap();
        let n = src.vertex_count();
        for frames in [1, 7, 50, 130] {
            let mut got = Vec::new();
            for_each_block_of(&src, frames * 12 * n, |first, block| {
                assert_eq!(first * n, got.len());
                got.extend_from_slice(block);
                Ok(())
            })
            .unwrap();
            assert_eq!(got, whole.positions(), "blocks of {frames} frames");
        }
        let t = TempDir::new("stream-writers");
        let (a, b) = (t.path().join("whole.pc2"), t.path().join("streamed.pc2"));
        write_pc2(&a, &whole).unwrap();
        write_pc2(&b, &src).unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        let (a, b) = (t.path().join("whole"), t.path().join("streamed"));
        write_obj_sequence(&a, &whole).unwrap();
        write_obj_sequence(&b, &src).unwrap();
        assert_eq!(std::fs::read(a.join("frame_00077.obj")).unwrap(), std::fs::read(b.join("frame_00077.obj")).unwrap());
    }
}
