#!/usr/bin/env bash
# The Python bindings (crates/dms-py): builds the abi3 wheel with maturin into a venv under
# target/, installs it with numpy and pytest, runs crates/dms-py/tests. Run by .ci/run.
# Without python3 or a reachable package index the test is skipped with a loud message; a
# failing test fails.
set -euo pipefail
cd "$(dirname "$0")/.."
skip() { echo "SKIPPED the Python tests: $*" >&2; exit 0; }
t0=$(date +%s)
command -v python3 >/dev/null || skip "no python3"
venv=target/ci-py-venv
[ -x "$venv/bin/python" ] || python3 -m venv "$venv" || skip "python3 -m venv failed"
"$venv/bin/pip" install -q 'maturin>=1.5,<2' numpy pytest || skip "pip could not install maturin, numpy, pytest"
rm -rf target/wheels
(cd crates/dms-py && "../../$venv/bin/maturin" build --release --strip -q -o ../../target/wheels)
"$venv/bin/pip" install -q --force-reinstall --no-deps target/wheels/dms-*.whl
echo "Python wheel built and installed in $(( $(date +%s) - t0 )) s"
# From outside the source tree, so that the installed wheel is what is tested.
cd target && "../$venv/bin/python" -m pytest -q ../crates/dms-py/tests
