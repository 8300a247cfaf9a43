#!/usr/bin/env bash
# Full-quality decode time, dms (default and the paper's SGWT mode) against Draco decoding the
# same frames one by one (scripts/draco_decode_time.py, DracoPy in a venv). Best of 5 each, run
# back to back so that both see the same machine. Usage: scripts/decode-speed.sh SEQ...
# (SEQ = cow, samba, jump: unpacked in target/data by the real-data tests).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p dms-cli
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
  for mode in lifting sgwt; do
    [ -f "$out/$s-$mode.dms" ] || ./target/release/dms encode "$dir" --transform $mode -q -o "$out/$s-$mode.dms"
    ms=$(best ./target/release/dms decode -q "$out/$s-$mode.dms" -o "$out/$s.pc2")
    echo "$s $mode: dms decode (file in, PC2 out) $ms ms"
  done
  "$py" scripts/draco_decode_time.py "$dir"
done
