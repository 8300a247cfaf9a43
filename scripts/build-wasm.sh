#!/usr/bin/env bash
# Builds the browser decoder (crates/dms-wasm) into web/viewer/dms.wasm, the committed file that
# dms-server compiles in (crates/dms-server/src/viewer.rs) and serves at /. Run it after a change
# to dms-wasm or dms-core and commit web/viewer/dms.wasm with the change.
#   scripts/build-wasm.sh           build and copy into web/viewer/dms.wasm
#   scripts/build-wasm.sh --check   build and fail if web/viewer/dms.wasm differs (run by .ci/run)
# Needs the wasm32-unknown-unknown target (`rustup target add wasm32-unknown-unknown`, about 2 s
# and 20 MB here; `cargo install` of the server does not). The build is reproducible: paths are
# remapped, so the same toolchain and Cargo.lock give the same bytes on any machine and in any
# folder (checked: a cold build from `git archive HEAD` in /tmp gave the same bytes, 33 s). Another
# rustc version may give other bytes: then --check fails until the file is rebuilt and committed.
set -euo pipefail
cd "$(dirname "$0")/.."
check=
case "${1:-}" in
  --check) check=1 ;;
  "") ;;
  *) echo "usage: $0 [--check]" >&2; exit 2 ;;
esac
root=$(pwd)
cargo_home=${CARGO_HOME:-$HOME/.cargo}
# simd128 (128-bit SIMD, in every current browser: Chrome 91, Firefox 89, Safari 16.4): the
# synthesis' f32 products vectorize, frames() 1.4-1.9x faster in Chromium (docs/experiments.md,
# 2026-12-24).
RUSTFLAGS="--remap-path-prefix=$root=/dms --remap-path-prefix=$cargo_home=/cargo -C target-feature=+simd128" \
  cargo build --locked -p dms-wasm --target wasm32-unknown-unknown --profile wasm
built=${CARGO_TARGET_DIR:-target}/wasm32-unknown-unknown/wasm/dms_wasm.wasm
if [ -n "$check" ]; then
  if cmp -s "$built" web/viewer/dms.wasm; then
    echo "web/viewer/dms.wasm matches the source ($(wc -c < "$built") bytes, $(rustc -V))"
    exit 0
  fi
  echo "web/viewer/dms.wasm ($(wc -c < web/viewer/dms.wasm 2>/dev/null || echo missing) bytes) is not what the source builds" \
    "($(wc -c < "$built") bytes with $(rustc -V)): run scripts/build-wasm.sh and commit web/viewer/dms.wasm" >&2
  exit 1
fi
cp "$built" web/viewer/dms.wasm
echo "web/viewer/dms.wasm: $(wc -c < web/viewer/dms.wasm) bytes"
