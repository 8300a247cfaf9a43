#!/usr/bin/env bash
# What seeking costs: a 100-frame window from the middle of a 10 000-frame file, fetched from
# dms-server by `dms fetch --frames`, against the file's size, for cluster bounds of 256 (the
# default), 50 and 25 frames (a window then touches two to five clusters, and the key they are
# predicted from), and 50 frames without prediction.
#
#   scripts/seek.sh [VERTICESxFRAMES]     # default 3030x10000
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p dms-cli -p dms-server
size=${1:-3030x10000}
frames=${size#*x}
a=$(( frames / 2 - 50 )); b=$(( frames / 2 + 50 ))
dir=$(mktemp -d); trap 'kill $server 2>/dev/null; rm -rf "$dir"' EXIT
configs=("256" "50" "25" "50 --no-prediction")
name() { echo "l${1// /}" | tr -d '-'; }
# shellcheck disable=SC2086
for c in "${configs[@]}"; do target/release/dms encode "builtin:wander:$size" --max-cluster-len $c -q -o "$dir/$(name "$c").dms"; done
port=$(( 20000 + RANDOM % 20000 ))
target/release/dms-server --root "$dir" --listen "127.0.0.1:$port" 2>/dev/null & server=$!
for _ in $(seq 50); do curl -sf "http://127.0.0.1:$port/v1/sequences" >/dev/null 2>&1 && break; sleep 0.1; done
echo "| --max-cluster-len | clusters | file bytes | bpfv | base layer | window $a..$b fetched | fetched - base, / window share |"
echo "|---|---|---|---|---|---|---|"
for c in "${configs[@]}"; do
    f="$dir/$(name "$c").dms"
    info=$(target/release/dms info "$f")
    bytes=$(stat -c %s "$f")
    base=$(echo "$info" | sed -n 's/.*base layer *\([0-9]*\) bytes.*/\1/p')
    clusters=$(echo "$info" | sed -n 's/^ *clusters *\([0-9]*\).*/\1/p')
    bpfv=$(echo "$info" | sed -n 's/.*= \([0-9.]*\) bpfv.*/\1/p' | head -1)
    got=$(target/release/dms fetch "http://127.0.0.1:$port/v1/sequences/$(name "$c")" --frames "$a..$b" 2>&1 | sed -n 's/.* chunks, \([0-9]*\) of .*/\1/p')
    ratio=$(echo "($got - $base) / (($bytes - $base) * 100 / $frames)" | bc -l)
    printf '| %s | %s | %s | %s | %s | %s | %.2f |\n' "$c" "$clusters" "$bytes" "$bpfv" "$base" "$got" "$ratio"
done
