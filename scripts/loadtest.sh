#!/usr/bin/env bash
# Load test: chunk-sized byte-range requests against dms-server and, in the same run, nginx
# serving the same file, at equal concurrency. Loopback only; bounded in time.
#
#   scripts/loadtest.sh [THREADS] [CONNECTIONS] [DURATION] [ROUNDS]   (default: 2 32 10s 3)
#
# The servers are measured in alternating rounds (dms-server, nginx, dms-server, ...) and the
# medians reported, so that other load on a shared machine hits both alike.
# Needs wrk and nginx (Debian: apt-get install -y wrk nginx), curl and jq. Both servers get the
# same worker count (nproc: tokio worker threads = nginx worker_processes) and keep-alive without
# a request cap. wrk cycles through the byte ranges of every chunk in the manifest (one range per
# request), each thread starting at a different chunk.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/range-bench-lib.sh
THREADS=${1:-2}
CONNS=${2:-32}
DURATION=${3:-10s}
ROUNDS=${4:-3}
DMS_PORT=${DMS_PORT:-18080}
NGINX_PORT=${NGINX_PORT:-18081}
WORKERS=$(nproc)

for tool in wrk nginx curl jq; do
    command -v "$tool" >/dev/null || { echo "loadtest: $tool not found (apt-get install -y wrk nginx curl jq)" >&2; exit 1; }
done

cargo build --release -q -p dms-cli -p dms-server
WORK=$(mktemp -d /tmp/dms-loadtest.XXXXXX)
chmod 755 "$WORK"
DMS_PID=""
cleanup() {
    [ -n "$DMS_PID" ] && kill -TERM "$DMS_PID" 2>/dev/null || true
    [ -f "$WORK/nginx.pid" ] && kill -QUIT "$(cat "$WORK/nginx.pid")" 2>/dev/null || true
    sleep 0.5
    rm -rf "$WORK"
}
trap cleanup EXIT

target/release/dms encode builtin:cylinder -o "$WORK/cylinder.dms" --quiet
SIZE=$(stat -c %s "$WORK/cylinder.dms")

RUST_LOG=warn target/release/dms-server --root "$WORK" --listen "127.0.0.1:$DMS_PORT" &
DMS_PID=$!

nginx_conf "$WORK" "$WORK" "$NGINX_PORT" "$WORKERS"
nginx -c "$WORK/nginx.conf" -p "$WORK"

for _ in $(seq 50); do
    curl -sf "http://127.0.0.1:$DMS_PORT/healthz" >/dev/null && curl -sf -o /dev/null "http://127.0.0.1:$NGINX_PORT/cylinder.dms" && break
    sleep 0.1
done

DMS_PATH=/v1/sequences/cylinder/stream
NGINX_PATH=/cylinder.dms
curl -sf "http://127.0.0.1:$DMS_PORT/v1/sequences/cylinder" > "$WORK/manifest.json"
NCHUNKS=$(jq '.chunks | length' "$WORK/manifest.json")
MEAN=$(jq '[.chunks[].length] | add / length | floor' "$WORK/manifest.json")
ranges_lua "$WORK/manifest.json" > "$WORK/ranges.lua"

# Both servers must answer the same bytes for the same chunk range.
R=$(jq -r '.chunks[3] | "bytes=\(.offset)-\(.offset + .length - 1)"' "$WORK/manifest.json")
a=$(curl -sf -H "Range: $R" -w '%{http_code}' -o "$WORK/a.bin" "http://127.0.0.1:$DMS_PORT$DMS_PATH")
b=$(curl -sf -H "Range: $R" -w '%{http_code}' -o "$WORK/b.bin" "http://127.0.0.1:$NGINX_PORT$NGINX_PATH")
[ "$a" = 206 ] && [ "$b" = 206 ] && cmp -s "$WORK/a.bin" "$WORK/b.bin" || { echo "loadtest: servers disagree on $R ($a, $b)" >&2; exit 1; }

echo "file: builtin cylinder, $SIZE bytes, $NCHUNKS chunks of $MEAN bytes on average; $WORKERS workers each"
echo "wrk -t$THREADS -c$CONNS -d$DURATION --latency -s ranges.lua URL -- PATH (one chunk range per request)"
run() { # name url path round
    timeout 120 wrk -t"$THREADS" -c"$CONNS" -d"$DURATION" --latency -s "$WORK/ranges.lua" "$2" -- "$3" > "$WORK/$1.$4.txt"
    local rps p99 errs
    rps=$(awk '/^Requests\/sec:/ {print $2}' "$WORK/$1.$4.txt")
    p99=$(awk '$1 == "99%" {v = $2; if (v ~ /us$/) { sub(/us$/, "", v); v /= 1000 } else if (v ~ /ms$/) { sub(/ms$/, "", v) } else if (v ~ /s$/) { sub(/s$/, "", v); v *= 1000 }; print v}' "$WORK/$1.$4.txt")
    errs=$(awk '/Non-2xx|Socket errors/' "$WORK/$1.$4.txt")
    printf '  round %s  %-11s %10.0f req/s   p99 %7.2f ms   %s\n' "$4" "$1" "$rps" "$p99" "$errs"
    echo "$rps $p99" >> "$WORK/$1.all"
}
median() { sort -n | awk '{ v[NR] = $1 } END { print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2 }'; }
# Warm-up (page cache, connections, manifest cache).
timeout 10 wrk -t"$THREADS" -c"$CONNS" -d2s -s "$WORK/ranges.lua" "http://127.0.0.1:$DMS_PORT" -- "$DMS_PATH" >/dev/null
timeout 10 wrk -t"$THREADS" -c"$CONNS" -d2s -s "$WORK/ranges.lua" "http://127.0.0.1:$NGINX_PORT" -- "$NGINX_PATH" >/dev/null
for r in $(seq "$ROUNDS"); do
    run dms-server "http://127.0.0.1:$DMS_PORT" "$DMS_PATH" "$r"
    run nginx "http://127.0.0.1:$NGINX_PORT" "$NGINX_PATH" "$r"
done
echo "median of $ROUNDS rounds:"
for s in dms-server nginx; do
    rps=$(awk '{print $1}' "$WORK/$s.all" | median)
    p99=$(awk '{print $2}' "$WORK/$s.all" | median)
    printf '  %-11s %10.0f req/s   p99 %7.2f ms\n' "$s" "$rps" "$p99"
    echo "$rps" > "$WORK/$s.rps"
done
awk -v d="$(cat "$WORK/dms-server.rps")" -v n="$(cat "$WORK/nginx.rps")" 'BEGIN { printf "dms-server / nginx throughput (medians): %.1f %%\n", 100 * d / n }'
if [ -n "${LOADTEST_KEEP:-}" ]; then cp "$WORK"/*.txt "$LOADTEST_KEEP"/; fi
