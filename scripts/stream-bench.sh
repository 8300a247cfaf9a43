#!/usr/bin/env bash
# Streaming as a user sees it (issue 23): the viewer in headless Chromium against dms-server on
# loopback, full-quality cow, samba and jump (from ../shared/data, unpacked into target/data; or
# the .dms files given), over a link of 1, 5 and 50 Mbit/s (web/tests/link.mjs, a shaping proxy
# that every request shares) and unthrottled. For each: the first drawn frame and its goal, the
# first frames drawn at the index's KG <= 10 % and <= 1 %, full quality, the bytes on the wire
# (decoder asset included), the longest gap between drawn frames, the longest task on the page,
# the least share of what the link could carry that it carried, and the in-page whole-file
# decode.
# Medians of RUNS runs (default 3); web/tests/stream-bench.mjs does the work.
#
#   scripts/stream-bench.sh [FILE.dms...]        WEB=DIR scripts/stream-bench.sh  (another viewer)
#   RATES=0 scripts/stream-bench.sh              (only unthrottled: link rates in Mbit/s, 0 = none)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p dms-cli -p dms-server
[ -x /usr/bin/chromium ] || { echo "needs /usr/bin/chromium (apt-get install chromium)"; exit 1; }
[ -d web/tests/node_modules ] || (cd web/tests && npm ci --no-audit --no-fund --loglevel=error)
files=("$@")
if [ ${#files[@]} -eq 0 ]; then
  out=target/stream-bench; mkdir -p "$out"
  for s in cow samba jump; do
    [ -d ../shared/data/$s ] || { echo "../shared/data/$s absent: skipped"; continue; }
    [ -d target/data/$s ] || { mkdir -p target/data/$s && tar xJf ../shared/data/$s/$s.obj.tar.xz -C target/data/$s; }
    dir=$(ls -d target/data/$s/*/ | head -1)
    [ -f "$out/$s.dms" ] || ./target/release/dms encode "$dir" -q -o "$out/$s.dms"
    files+=("$PWD/$out/$s.dms")
  done
fi
[ ${#files[@]} -gt 0 ] || { echo "no files to stream"; exit 1; }
abs=(); for f in "${files[@]}"; do abs+=("$(realpath "$f")"); done
cd web/tests
exec node stream-bench.mjs --runs "${RUNS:-3}" ${RATES:+--rates "$RATES"} ${WEB:+--web "$(realpath "../../$WEB" 2>/dev/null || realpath "$WEB")"} "${abs[@]}"
