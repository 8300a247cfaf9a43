#!/usr/bin/env bash
# One fuzz campaign and its coverage: `scripts/fuzz.sh TARGET [SECONDS]` (default 1800) runs
# `cargo +nightly fuzz run -O -s none TARGET` on fuzz/corpus/TARGET (new inputs go there) and
# fuzz/seeds/TARGET on one core, logs libFuzzer's lines with the seconds since the start to
# target/fuzz/TARGET.log, then prints the inputs run by 600 s and by the end, and the line and
# region coverage of dms-core the corpus reaches (`cargo fuzz coverage` + `llvm-cov report`).
# Crashes are left by libFuzzer in fuzz/artifacts/TARGET/.
#
# Needs: `cargo install cargo-fuzz --locked`, a nightly toolchain with llvm-tools
# (`rustup component add --toolchain nightly llvm-tools-preview`).
set -euo pipefail
cd "$(dirname "$0")/.."
target=${1:?usage: scripts/fuzz.sh TARGET [SECONDS]}
seconds=${2:-1800}
root=$PWD
log=$root/target/fuzz/$target.log
mkdir -p "$root/target/fuzz" "fuzz/corpus/$target"
cd fuzz

start=$(date +%s)
cargo +nightly fuzz run -O -s none "$target" "corpus/$target" "seeds/$target" -- \
    -max_total_time="$seconds" -print_final_stats=1 2>&1 \
    | while IFS= read -r line; do printf '%6d %s\n' $(($(date +%s) - start)) "$line"; done > "$log" || true

# libFuzzer's status lines: "#COUNT  KIND  cov: E ft: F corp: N/SIZE ...", timed from its
# first line (the build before it is not fuzzing time).
at() {
    awk -v t="$1" '/INFO: Seed:/ && t0 == "" { t0 = $1 }
        t0 != "" && $1 - t0 <= t && $2 ~ /^#[0-9]+$/ { n = $2; line = $0 }
        END { print (n == "" ? "none" : line) }' "$log"
}
echo "== $target: $seconds s (log: $log)"
echo "by 600 s: $(at 600)"
echo "at the end: $(at 1000000000)"
grep -E "stat::number_of_executed_units|stat::peak_rss_mb" "$log" || true
if grep -qE "ERROR: libFuzzer|panicked" "$log"; then
    echo "CRASH: see $log and fuzz/artifacts/$target/"
fi

# Coverage of the corpus as it stands (its instrumented build is separate from the fuzzing one).
cargo +nightly fuzz coverage "$target" "corpus/$target" > "$root/target/fuzz/$target.coverage.log" 2>&1
sysroot=$(rustc +nightly --print sysroot)
llvm_cov=$(find "$sysroot" -name llvm-cov -type f | head -1)
bin=$(find target -path "*coverage*" -name "$target" -type f -perm -u+x | head -1)
"$llvm_cov" report "$bin" -instr-profile="coverage/$target/coverage.profdata" \
    -ignore-filename-regex='(\.cargo/registry|/rustc/|fuzz_targets/)' > "$root/target/fuzz/$target.coverage.txt"
echo "dms-core coverage (regions, functions, lines):"
grep -E "^TOTAL" "$root/target/fuzz/$target.coverage.txt"
