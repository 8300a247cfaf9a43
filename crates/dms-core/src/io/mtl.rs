//! The texture paths of OBJ material files (`.mtl`), and where they point from.
//!
//! A `.mtl` file names its textures by paths relative to itself (`map_Kd tex/skin.png`). A
//! decoded OBJ is written somewhere else than its input, so the paths are rebased on the way:
//! - the OBJ reader loads each `mtllib` file and makes its relative texture paths absolute
//!   ([`absolutize`]);
//! - `dms encode` makes them relative to the `.dms` file ([`relativize`]), as glTF's URIs are
//!   relative to their `.gltf`: moving the `.dms` with its textures keeps them found;
//! - `dms decode` makes them absolute again from the `.dms` file's folder, and the OBJ writer
//!   writes the `.mtl` beside the frames with paths relative to them.
//!
//! A texture statement is a `map_*` statement (`map_Kd`, `map_Bump`, `map_Pr`, ...) or `bump`,
//! `disp`, `decal`, `refl` or `norm`; its path is what follows the options of the MTL
//! specification (`-o u v w`, `-clamp on`, ...) to the end of the line, spaces included.
//! Every other line is kept as written.

use std::path::Path;

/// The texture paths `text` names, in order.
///
/// ```
/// let text = "newmtl skin\nKd 1 1 1\nmap_Kd -s 2 2 1 -clamp on tex/skin a.png\nbump n.png\n";
/// assert_eq!(dms_core::io::mtl::texture_paths(text), ["tex/skin a.png", "n.png"]);
/// ```
pub fn texture_paths(text: &str) -> Vec<&str> {
    text.lines().filter_map(|line| path_span(line).map(|r| &line[r])).collect()
}

/// `text` with each texture path `p` replaced by `f(p)`, or kept where `f` gives `None`.
///
/// ```
/// let text = "map_Kd a.png\r\nNs 10\r\n";
/// let out = dms_core::io::mtl::map_texture_paths(text, |p| Some(format!("tex/{p}")));
/// assert_eq!(out, "map_Kd tex/a.png\r\nNs 10\r\n");
/// ```
pub fn map_texture_paths(text: &str, mut f: impl FnMut(&str) -> Option<String>) -> String {
    let mut out = String::with_capacity(text.len());
    for line in text.split_inclusive('\n') {
        let body = line.trim_end_matches(['\n', '\r']);
        match path_span(body).and_then(|r| Some((r.clone(), f(&body[r])?))) {
            Some((r, new)) => {
                out.push_str(&line[..r.start]);
                out.push_str(&new);
                out.push_str(&line[r.end..]);
            }
            None => out.push_str(line),
        }
    }
    out
}

/// `text` with its relative texture paths joined onto `dir` (absolute paths kept).
///
/// ```
/// # #[cfg(unix)] {
/// let out = dms_core::io::mtl::absolutize("map_Kd ../tex/a.png\n", std::path::Path::new("/assets/cow"));
/// assert_eq!(out, "map_Kd /assets/tex/a.png\n");
/// # }
/// ```
pub fn absolutize(text: &str, dir: &Path) -> String {
    map_texture_paths(text, |p| {
        let p = Path::new(p);
        if p.is_absolute() { None } else { normalize(&dir.join(p)).to_str().map(str::to_string) }
    })
}

/// `path` without `.` and with each `..` taking away the folder before it (lexically: the
/// folders joined here come from `canonicalize`, which has resolved their links).
fn normalize(path: &Path) -> std::path::PathBuf {
    use std::path::Component;
    let mut out = std::path::PathBuf::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir if matches!(out.components().next_back(), Some(Component::Normal(_))) => {
                out.pop();
            }
            c => out.push(c),
        }
    }
    out
}

/// `text` with its absolute texture paths made relative to `dir` (an absolute folder; relative
/// paths kept). Where no relative path exists (another drive), the path stays absolute.
///
/// ```
/// # #[cfg(unix)] {
/// let out = dms_core::io::mtl::relativize("map_Kd /assets/cow/tex/a.png\n", std::path::Path::new("/assets/out"));
/// assert_eq!(out, "map_Kd ../cow/tex/a.png\n");
/// # }
/// ```
pub fn relativize(text: &str, dir: &Path) -> String {
    map_texture_paths(text, |p| relative_to(p, dir))
}

/// The absolute `path` relative to the absolute folder `dir`, folders joined by `/` (as OBJ
/// exporters and URIs write them on every system); `None` for a relative `path` or where no
/// relative path exists.
pub(crate) fn relative_to(path: &str, dir: &Path) -> Option<String> {
    let p = Path::new(path);
    if !p.is_absolute() {
        return None;
    }
    let rel = pathdiff::diff_paths(p, dir)?;
    let parts: Option<Vec<&str>> = rel.components().map(|c| c.as_os_str().to_str()).collect();
    Some(parts?.join("/"))
}

/// One material of a `.mtl` text, as far as a glTF writer uses it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Material {
    /// After `newmtl`.
    pub name: String,
    /// `Kd r g b`: the diffuse colour.
    pub diffuse: Option<[f32; 3]>,
    /// `map_Kd`'s path, as written.
    pub diffuse_texture: Option<String>,
}

/// The materials `text` defines, in order.
///
/// ```
/// let text = "newmtl skin\nKd 0.8 0.6 0.5\nmap_Kd -bm 1 skin.png\nnewmtl cloth\n";
/// let m = dms_core::io::mtl::materials(text);
/// assert_eq!((m[0].name.as_str(), m[0].diffuse, m[0].diffuse_texture.as_deref()), ("skin", Some([0.8, 0.6, 0.5]), Some("skin.png")));
/// assert_eq!((m[1].name.as_str(), m[1].diffuse), ("cloth", None));
/// ```
pub fn materials(text: &str) -> Vec<Material> {
    let mut out: Vec<Material> = Vec::new();
    for line in text.lines() {
        let line = line.trim();
        let (keyword, rest) = line.split_once(char::is_whitespace).unwrap_or((line, ""));
        match (keyword.to_ascii_lowercase().as_str(), out.last_mut()) {
            ("newmtl", _) => out.push(Material { name: rest.trim().to_string(), ..Material::default() }),
            ("kd", Some(m)) => {
                let v: Vec<f32> = rest.split_whitespace().filter_map(|x| x.parse().ok()).collect();
                m.diffuse = (v.len() >= 3 && v.iter().all(|x| x.is_finite())).then(|| [v[0], v[1], v[2]]);
            }
            ("map_kd", Some(m)) => m.diffuse_texture = path_span(line).map(|r| line[r].to_string()),
            _ => {}
        }
    }
    out
}

/// The absolute folder of a file at `path` (which need not exist; its folder must): where the
/// texture paths of a file written there start.
///
/// # Errors
/// The folder does not exist or cannot be resolved.
///
/// ```
/// let dir = dms_core::io::mtl::absolute_folder(std::path::Path::new("out.glb")).unwrap();
/// assert_eq!(dir, std::env::current_dir().unwrap().canonicalize().unwrap());
/// ```
pub fn absolute_folder(path: &Path) -> std::io::Result<std::path::PathBuf> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::canonicalize(dir).map_err(|e| super::atomic::with_path(e, dir))
}

/// Reads the material file `name` (an `mtllib` argument) relative to the OBJ file's folder
/// `obj_dir`, its texture paths made absolute; `None` if it is not a UTF-8 file of at most
/// [`crate::attributes::MAX_LIBRARY`] bytes.
pub(crate) fn load(obj_dir: &Path, name: &str) -> Option<String> {
    let path = std::fs::canonicalize(obj_dir.join(name)).ok()?;
    let meta = std::fs::metadata(&path).ok()?;
    if !meta.is_file() || meta.len() > crate::attributes::MAX_LIBRARY as u64 {
        return None;
    }
    let text = String::from_utf8(std::fs::read(&path).ok()?).ok()?;
    Some(absolutize(&text, path.parent()?))
}

/// Options of MTL texture statements and how many arguments each takes (`-o`, `-s` and `-t`
/// take one to three numbers).
const OPTIONS: [(&str, usize); 13] = [
    ("-blendu", 1),
    ("-blendv", 1),
    ("-bm", 1),
    ("-boost", 1),
    ("-cc", 1),
    ("-clamp", 1),
    ("-imfchan", 1),
    ("-texres", 1),
    ("-type", 1),
    ("-mm", 2),
    ("-o", 3),
    ("-s", 3),
    ("-t", 3),
];

/// The byte range of the texture path in `line` (without its line ending), if it is a texture
/// statement with a path.
fn path_span(line: &str) -> Option<std::ops::Range<usize>> {
    let words = words(line);
    let (_, keyword) = words.first()?;
    let k = keyword.to_ascii_lowercase();
    if !(k.starts_with("map_") || matches!(k.as_str(), "bump" | "disp" | "decal" | "refl" | "norm")) {
        return None;
    }
    let mut i = 1;
    while let Some(&(_, w)) = words.get(i) {
        let Some(&(_, args)) = OPTIONS.iter().find(|(o, _)| o.eq_ignore_ascii_case(w)) else { break };
        i += 1;
        if matches!(w.to_ascii_lowercase().as_str(), "-o" | "-s" | "-t") {
            // Up to three numbers; fewer when the path follows sooner.
            let mut k = 0;
            while k < args && words.get(i).is_some_and(|(_, w)| w.parse::<f64>().is_ok()) && i + 1 < words.len() {
                i += 1;
                k += 1;
            }
        } else {
            i += args;
        }
    }
    let &(start, _) = words.get(i)?;
    Some(start..line.trim_end().len())
}

/// The words of `line` with their byte offsets.
fn words(line: &str) -> Vec<(usize, &str)> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, c) in line.char_indices() {
        match (c.is_whitespace(), start) {
            (true, Some(s)) => {
                out.push((s, &line[s..i]));
                start = None;
            }
            (false, None) => start = Some(i),
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push((s, &line[s..]));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_are_skipped_and_other_lines_kept() {
        let text = "# map_Kd not.png\nnewmtl a\nmap_Kd -o 0.5 0.5 -bm 0.3 -clamp on  my tex.png  \nmap_d -s 2 alpha.png\n\
                    refl -type sphere env.png\nmap_Ks\nKd 1 0 0\n";
        assert_eq!(texture_paths(text), ["my tex.png", "alpha.png", "env.png"]);
        let out = map_texture_paths(text, |p| Some(p.to_uppercase()));
        assert_eq!(out, text.replace("my tex.png", "MY TEX.PNG").replace("alpha.png", "ALPHA.PNG").replace("env.png", "ENV.PNG"));
    }

    #[test]
    fn a_number_as_the_file_name_is_the_path() {
        // `-s 2 3.png`: 3.png does not parse as a number, so it is the path; `-o 1 2` followed
        // by nothing else leaves the last number as the path.
        assert_eq!(texture_paths("map_Kd -s 2 3.png\nmap_Kd -o 1 2\n"), ["3.png", "2"]);
    }

    #[cfg(unix)]
    #[test]
    fn absolute_and_back() {
        let text = "map_Kd tex/a.png\nmap_Bump /elsewhere/n.png\n";
        let abs = absolutize(text, Path::new("/data/cow"));
        assert_eq!(abs, "map_Kd /data/cow/tex/a.png\nmap_Bump /elsewhere/n.png\n");
        assert_eq!(relativize(&abs, Path::new("/data/cow")), "map_Kd tex/a.png\nmap_Bump ../../elsewhere/n.png\n");
        assert_eq!(relativize(&abs, Path::new("/data/out/frames")), "map_Kd ../../cow/tex/a.png\nmap_Bump ../../../elsewhere/n.png\n");
    }

    #[test]
    fn load_reads_beside_the_obj_and_refuses_what_is_not_a_material_text() {
        let dir = std::env::temp_dir().join(format!("dms-mtl-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("lib")).unwrap();
        std::fs::write(dir.join("lib/m.mtl"), "newmtl a\nmap_Kd a.png\n").unwrap();
        std::fs::write(dir.join("bin.mtl"), [0xff, 0xfe, 0]).unwrap();
        let text = load(&dir, "lib/m.mtl").unwrap();
        let expected = std::fs::canonicalize(dir.join("lib")).unwrap().join("a.png");
        assert_eq!(texture_paths(&text), [expected.to_str().unwrap()]);
        assert_eq!(load(&dir, "bin.mtl"), None);
        assert_eq!(load(&dir, "missing.mtl"), None);
        assert_eq!(load(&dir, "lib"), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
