//! Compresses the built-in viewer's wasm decoder once, at build time: brotli at its best
//! setting (quality 11, window 2^22; 1.4 s here, too long for the server's start) and gzip
//! (level 9). The viewer's other files are rewritten at startup (their hashed names,
//! `src/viewer.rs`) and compressed then; they are small.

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
    let mut gz = flate2::write::GzEncoder::new(Vec::with_capacity(wasm.len() / 2), flate2::Compression::best());
    gz.write_all(&wasm).expect("compressing into memory");
    let gz = gz.finish().expect("compressing into memory");
    let dir = std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR");
    std::fs::write(Path::new(&dir).join("dms.wasm.br"), out).expect("writing OUT_DIR/dms.wasm.br");
    std::fs::write(Path::new(&dir).join("dms.wasm.gz"), gz).expect("writing OUT_DIR/dms.wasm.gz");
}
