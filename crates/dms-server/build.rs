//! Compresses the built-in viewer's wasm decoder with brotli at its best setting (quality 11,
//! window 2^22) once, at build time: 1.4 s here, too long for the server's start. The viewer's
//! other files are rewritten at startup (their hashed names, `src/viewer.rs`) and compressed
//! then; they are small.

use std::io::Write;
use std::path::Path;

fn main() {
    let src = Path::new("../../web/viewer/dms.wasm");
    println!("cargo:rerun-if-changed={}", src.display());
    let wasm = std::fs::read(src).unwrap_or_else(|e| panic!("{}: {e} (build it with scripts/build-wasm.sh)", src.display()));
    let mut out = Vec::with_capacity(wasm.len() / 2);
    {
        let mut w = brotli::CompressorWriter::new(&mut out, 1 << 16, 11, 22);
        w.write_all(&wasm).expect("compressing into memory");
    }
    let dir = std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR");
    std::fs::write(Path::new(&dir).join("dms.wasm.br"), out).expect("writing OUT_DIR/dms.wasm.br");
}
