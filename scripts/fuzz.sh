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

# progressive's input is byte ranges into correct files, so the decoder's comparisons are not
# on its bytes: their tracing (libFuzzer's comparison hints) was 40 % of its time, and without
# it the target ran 4 115 inputs/s against 1 809, reaching the same coverage (2026-12-22).
flags=()
[ "$target" = progressive ] && flags=(--no-trace-compares)

start=$(date +%s)
cargo +nightly fuzz run -O -s none "${flags[@]}" "$target" "corpus/$target" "seeds/$target" -- \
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
    -ignore-filename-regex='(\.cargo/registry|/rustc/|fuzz_targets/|/target/|^target/)' > "$root/target/fuzz/$target.coverage.txt"
# Lines covered, of all of dms-core and of the files a decoder runs (container parsing, the
# progressive decoder and its model, CSPECK and side-info decoding, entropy decoding,
# connectivity, the inverse transforms, the byte-range store).
awk -v dec='^(container/read|progressive|decode|speck/decode|speck/mod|side|entropy|plain|connectivity/[a-z]+|lifting|transform|sparse|sgwt/(inverse|cheby|kernel|mod))[.]rs$' '
    NF > 10 && $8 ~ /^[0-9]+$/ {
        if ($1 == "TOTAL") { all = $8; allmiss = $9 }
        else if ($1 ~ dec) { d += $8; dmiss += $9 }
    }
    END { printf "lines covered: dms-core %.1f %% of %d, decoder files %.1f %% of %d\n",
          100 * (all - allmiss) / all, all, 100 * (d - dmiss) / d, d }' "$root/target/fuzz/$target.coverage.txt"
