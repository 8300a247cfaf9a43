#!/usr/bin/env bash
# Decode speed, dms against Draco, in one run so that both see the same machine. For each SEQ
# (cow, samba, jump: unpacked in target/data by the real-data tests), its default full-quality
# file and its 1.21 bpfv file (`dms encode`, kept in target/speed until dms is rebuilt), on one
# core and on two:
#   - in memory, whole and by stage (examples/decode_stages.rs: decode = feed + inverse +
#     synthesis, and CSPECK alone split into set partitioning, entropy and sibling contexts);
#   - `dms decode FILE -o X.pc2` (file in, PC2 written and fsynced, process start included);
# then Draco decoding the same frames one by one in memory (scripts/draco_decode_time.py,
# DracoPy in a venv; one thread). Best of 5 everywhere. Usage: scripts/decode-speed.sh SEQ...
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p dms-cli
cargo build --release -q --example decode_stages
py=${DRACO_PY:-target/draco-venv/bin/python}
[ -x "$py" ] || { python3 -m venv target/draco-venv && target/draco-venv/bin/pip install -q DracoPy numpy; }
out=target/speed; mkdir -p "$out"
best() {
  local b="" s e t
  for _ in 1 2 3 4 5; do
    s=$(date +%s%N); "$@" >/dev/null 2>&1; e=$(date +%s%N); t=$(( (e - s) / 1000000 ))
    if [ -z "$b" ] || [ "$t" -lt "$b" ]; then b=$t; fi
  done
  echo "$b"
}
for s in "$@"; do
  dir=$(ls -d target/data/$s/*/ | head -1)
  for q in full 1.21; do
    f=$out/$s-$q.dms
    # Encoded again whenever dms is newer than the file (a format change gives other files).
    if [ ! -f "$f" ] || [ ./target/release/dms -nt "$f" ]; then
      if [ $q = full ]; then ./target/release/dms encode "$dir" -q -o "$f"; else ./target/release/dms encode "$dir" --bpfv $q -q -o "$f"; fi
    fi
    for n in 1 2; do
      mem=$(taskset -c 0-$((n - 1)) ./target/release/examples/decode_stages "$f" | sed 's/^[^:]*: //')
      pc2=$(best taskset -c 0-$((n - 1)) ./target/release/dms decode -q "$f" -o "$out/$s.pc2")
      echo "$s $q ($(stat -c %s "$f") bytes), $n core(s): in memory $mem; dms decode to PC2 $pc2 ms"
    done
  done
  "$py" scripts/draco_decode_time.py "$dir"
done
