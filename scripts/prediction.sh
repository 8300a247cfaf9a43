#!/usr/bin/env bash
# Cross-cluster prediction against every cluster coded alone, side by side (one run: compare
# only rows of one run): `builtin:wander:3030x1024` at cluster bounds 256 and 64 frames, no
# budget and `--kg 0.3` / `--kg 0.1`; whole-file bytes, recorded KG, predicted clusters, wall
# time and peak RSS.
#
#   scripts/prediction.sh [INPUT]     # default builtin:wander:3030x1024
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p dms-cli
dms=target/release/dms
input=${1:-builtin:wander:3030x1024}
out=$(mktemp -d); trap 'rm -rf "$out"' EXIT
echo "| L | budget | prediction | bytes | KG % | predicted | wall s | peak RSS KB |"
echo "|---|---|---|---|---|---|---|---|"
for len in 256 64; do
    for budget in "" "--kg 0.3" "--kg 0.1"; do
        for opt in --no-prediction ""; do
            # shellcheck disable=SC2086
            t=$( { /usr/bin/time -f "%e %M" "$dms" encode "$input" --max-cluster-len $len $budget $opt -o "$out/m.dms" -q; } 2>&1 )
            info=$("$dms" info "$out/m.dms")
            bytes=$(stat -c %s "$out/m.dms")
            kg=$(echo "$info" | sed -n 's/^ *KG error *\([0-9.]*\).*/\1/p')
            predicted=$(echo "$info" | grep -c "predicted from" || true)
            echo "| $len | ${budget:-none} | $([ -n "$opt" ] && echo off || echo on) | $bytes | $kg | $predicted | ${t% *} | ${t#* } |"
        done
    done
done
