//! Material files (`.mtl`) through encode and decode: their texture paths are stored relative
//! to the `.dms` file (`dms_core::io::mtl`), and what will not be found is said.

use crate::output::Progress;
use anyhow::{Context, Result};
use dms_core::attributes::Attributes;
use dms_core::io::mtl;
use std::path::Path;

/// The attributes to encode into the `.dms` file `out`: texture paths relative to its folder;
/// `None` where there is nothing to change. Warns of `mtllib` files that were not found and of
/// textures that do not exist.
pub fn for_encode(attrs: Option<&Attributes>, out: &Path, progress: &Progress) -> Result<Option<Attributes>> {
    let Some(a) = attrs else { return Ok(None) };
    for lib in &a.material_libraries {
        match &lib.text {
            None => progress.warn(format_args!(
                "mtllib {}: no UTF-8 material file of at most {} bytes by that name beside the OBJ file; only its name is kept",
                lib.name,
                dms_core::attributes::MAX_LIBRARY
            )),
            Some(text) => missing_textures(text, &lib.name, progress),
        }
    }
    if a.material_libraries.iter().all(|l| l.text.is_none()) {
        return Ok(None);
    }
    let dir = absolute_folder(out)?;
    Ok(Some(a.with_library_texts(|t| mtl::relativize(t, &dir))))
}

/// The attributes to write from the `.dms` file `input`: texture paths made absolute from its
/// folder (the OBJ writer makes them relative to its own); `None` where there is nothing to
/// change. Warns of textures that are not there.
pub fn for_decode(attrs: Option<&Attributes>, input: &Path, progress: &Progress) -> Result<Option<Attributes>> {
    let Some(a) = attrs.filter(|a| a.material_libraries.iter().any(|l| l.text.is_some())) else { return Ok(None) };
    let dir = absolute_folder(input)?;
    let a = a.with_library_texts(|t| mtl::absolutize(t, &dir));
    for lib in &a.material_libraries {
        if let Some(text) = &lib.text {
            missing_textures(text, &lib.name, progress);
        }
    }
    Ok(Some(a))
}

/// Warns of each texture `text` names (absolute paths) that is not a file.
fn missing_textures(text: &str, library: &str, progress: &Progress) {
    for p in mtl::texture_paths(text) {
        if Path::new(p).is_absolute() && !Path::new(p).is_file() {
            progress.warn(format_args!("{library} names texture {p}, which does not exist"));
        }
    }
}

/// The absolute folder of the file `path` (the folder must exist).
fn absolute_folder(path: &Path) -> Result<std::path::PathBuf> {
    mtl::absolute_folder(path).with_context(|| format!("finding the folder of {}", path.display()))
}
