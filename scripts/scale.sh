#!/usr/bin/env bash
# How encode time, peak memory and rate grow with the number of frames (and vertices).
#
#   scripts/scale.sh            # time and peak RSS of the default encode (no budget)
#   SCALE_RD=1 scripts/scale.sh # also the rate at KG 0.3 % and 0.1 % (--kg: a budget search)
#   SCALE_LARGE=1 scripts/scale.sh  # also 1 000 000 vertices x 100 frames (minutes, GBs)
#   SCALE_FLAGS=--no-prediction scripts/scale.sh  # with extra `dms encode` flags
#
# Inputs: cow's 204 frames repeated 2, 8 and 49 times through list files (408, 1632, 9996
# frames; needs ../shared/data, unpacked to target/data), and the built-in non-repeating
# generator `builtin:wander:NxF` at 3030 vertices and 400, 1600, 10 000 frames. Every figure
# is one run of `/usr/bin/time -v dms encode ...` on this machine: compare only rows of one run.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p dms-cli
dms=target/release/dms
out=target/scale
mkdir -p "$out"
command -v /usr/bin/time >/dev/null || { echo "needs /usr/bin/time (apt-get install time)"; exit 1; }

inputs=()
if [ -d ../shared/data/cow ]; then
    [ -d target/data/pcow ] || { mkdir -p target/data && tar xJf ../shared/data/cow/cow.obj.tar.xz -C target/data; }
    for r in 2 8 49; do
        list="$out/cow-x$r.txt"
        : > "$list"
        for _ in $(seq "$r"); do ls target/data/pcow/*.obj | sort -V | sed 's|^target/data/|../data/|' >> "$list"; done
        inputs+=("$list")
    done
else
    echo "../shared/data absent: cow rows skipped"
fi
inputs+=(builtin:wander:3030x400 builtin:wander:3030x1600 builtin:wander:3030x10000)
[ -n "${SCALE_LARGE:-}" ] && inputs+=(builtin:wander:1000000x100)

# One encode: its wall time, peak RSS and what it wrote.
run() {
    local label=$1; shift
    local log="$out/time.log"
    /usr/bin/time -v -o "$log" "$dms" encode "$@" -o "$out/last.dms" > /dev/null 2> "$out/encode.log" || { cat "$out/encode.log" "$log"; exit 1; }
    local wall rss
    wall=$(awk -F': ' '/Elapsed \(wall clock\)/ {print $2}' "$log" | awk -F: '{ if (NF == 3) print $1*3600+$2*60+$3; else print $1*60+$2 }')
    rss=$(awk -F': ' '/Maximum resident set size/ {print int($2/1024)}' "$log")
    local info frames bytes bpfv kg
    info=$("$dms" info "$out/last.dms")
    frames=$(echo "$info" | sed -n 's/.* x \([0-9]*\) frames.*/\1/p' | head -1)
    bytes=$(stat -c %s "$out/last.dms")
    bpfv=$(echo "$info" | sed -n 's/.*= \([0-9.]*\) bpfv.*/\1/p' | head -1)
    kg=$(echo "$info" | sed -n 's/.*KG error *\([0-9.]*\) %.*/\1/p' | head -1)
    # The embedded stream's rate where its recorded KG first reaches 0.3 % and 0.1 %.
    local prefix
    prefix=$(python3 scripts/prefix_rate.py "$out/last.dms" 0.3 0.1 | sed 's/0\.[13]://g; s/ / \/ /')
    printf '| %s | %s | %.1f | %.2f | %s | %s | %s | %s | %s |\n' "$label" "$frames" "$wall" \
        "$(echo "$wall * 1000 / $frames" | bc -l)" "$rss" "$bytes" "$bpfv" "$kg" "$prefix"
}

echo "| input | frames | wall s | ms/frame | peak RSS MB | bytes | bpfv | KG % | prefix bpfv at KG 0.3 / 0.1 % |"
echo "|---|---|---|---|---|---|---|---|---|"
for i in "${inputs[@]}"; do
    # shellcheck disable=SC2086
    run "$i" "$i" -q ${SCALE_FLAGS:-}
    if [ -n "${SCALE_RD:-}" ]; then
        # shellcheck disable=SC2086
        for k in 0.3 0.1; do run "$i --kg $k" "$i" --kg "$k" -q ${SCALE_FLAGS:-}; done
    fi
done
