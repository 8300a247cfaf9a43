#!/usr/bin/env bash
# The browser viewer tests (web/tests): builds the wasm decoder and the binaries, installs what is
# missing (the wasm32 target through rustup, Debian's chromium, playwright-core from the lock
# file), then runs headless Chromium against dms-server on loopback: viewer.test.mjs against
# `dms-server --web web/viewer`, and install.test.mjs against the server as `cargo install
# --path crates/dms-server --root DIR --locked` puts it into a fresh folder DIR (its built-in
# viewer, started with only --root and --listen), and three.test.mjs: the three.js loader
# (web/three) on its example page. The install builds in target/ (shared with the
# workspace's release build, so only dms-server is compiled again); DMS_INSTALL_TARGET_DIR
# chooses another build folder (empty: cargo's own temporary one, a cold build). Run by .ci/run.
# A missing prerequisite that cannot be installed here skips the test with a loud message (the
# wasm exports are still tested natively by `cargo test -p dms-wasm`); a failing test fails.
set -euo pipefail
cd "$(dirname "$0")/.."
skip() { echo "SKIPPED the viewer test: $*" >&2; exit 0; }
t0=$(date +%s)
if ! rustup target list --installed 2>/dev/null | grep -qx wasm32-unknown-unknown; then
  rustup target add wasm32-unknown-unknown || skip "the wasm32-unknown-unknown target cannot be installed"
fi
scripts/build-wasm.sh
cargo build --release -p dms-cli -p dms-server
# The install: offline when every crate is in cargo's cache (after the build above it is), else
# from the registry.
install_root=target/install-test
rm -rf "$install_root"
install_target=(--target-dir "${DMS_INSTALL_TARGET_DIR-target}")
[ -n "${DMS_INSTALL_TARGET_DIR-target}" ] || install_target=()
t1=$(date +%s)
cargo install --path crates/dms-server --root "$install_root" --locked --offline "${install_target[@]}" \
  || cargo install --path crates/dms-server --root "$install_root" --locked "${install_target[@]}"
echo "cargo install into $install_root: $(( $(date +%s) - t1 )) s; it holds: $(cd "$install_root" && find . -type f | sort | tr '\n' ' ')"
export DMS_INSTALLED_SERVER="$PWD/$install_root/bin/dms-server"
if ! [ -x /usr/bin/chromium ]; then
  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; } \
    || skip "Debian's chromium cannot be installed"
fi
command -v npm >/dev/null || skip "no npm"
(cd web/tests && npm ci --no-audit --no-fund --loglevel=error) || skip "npm ci failed (no registry?)"
(cd web/three && npm ci --no-audit --no-fund --loglevel=error) || skip "npm ci of web/three (three.js) failed (no registry?)"
echo "viewer test prerequisites ready in $(( $(date +%s) - t0 )) s"
cd web/tests && npm test
