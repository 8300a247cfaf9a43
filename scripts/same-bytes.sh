#!/usr/bin/env bash
# Checks that a change left the encoder's output alone: encodes every shared sequence
# (../shared/data: the OBJ archives and the glTF animals) at the default
# settings and at --bpfv 1.21 with two builds of `dms`, and compares the files byte for byte.
#
# Usage: scripts/same-bytes.sh OLD_DMS [NEW_DMS]
#   OLD_DMS  a `dms` binary built before the change (e.g. from a worktree of the old commit)
#   NEW_DMS  default target/release/dms (built here if missing)
# The OLD files are kept in target/same-bytes/<sha256 of OLD_DMS>/ and reused on the next run.
# Prints one line per file and exits 1 if any differ.
set -euo pipefail
cd "$(dirname "$0")/.."
old=${1:?usage: scripts/same-bytes.sh OLD_DMS [NEW_DMS]}
new=${2:-target/release/dms}
[ -x "$new" ] || cargo build --release -q -p dms-cli
data=${DMS_DATA:-../shared/data}
[ -d "$data" ] || { echo "no shared data at $data (set DMS_DATA)"; exit 2; }

# Inputs: the OBJ archives unpacked as the real-data tests unpack them (target/data/NAME).
inputs=()
for archive in "$data"/*/*.obj.tar.xz; do
    name=$(basename "$archive" .obj.tar.xz)
    out=target/data/$name
    if [ ! -e "$out/.unpacked" ]; then
        rm -rf "$out.tmp" && mkdir -p "$out.tmp" && tar xJf "$archive" -C "$out.tmp"
        touch "$out.tmp/.unpacked" && rm -rf "$out" && mv "$out.tmp" "$out"
    fi
    dir=$(dirname "$(find "$out" -name '*.obj' | sort | head -1)")
    inputs+=("$name=$dir")
done
# Folders of OBJ frames as they are shared, and the glTF files (dms reads no MD2).
for dir in "$data"/*/OBJ; do
    [ -d "$dir" ] && inputs+=("$(basename "$(dirname "$dir")")=$dir")
done
for f in "$data"/*/*.glb; do
    [ -e "$f" ] && inputs+=("$(basename "${f%.*}")=$f")
done

# An encode that fails (e.g. a budget below the file's base layer) leaves its message in
# NAME.err instead, and the message is compared like a file.
encode_one() { # BIN INPUT OUT [FLAGS...]
    local bin=$1 input=$2 out=$3
    shift 3
    [ -e "$out" ] || [ -e "${out%.dms}.err" ] && return 0
    "$bin" encode "$input" -o "$out" -q "$@" 2> "${out%.dms}.err" && rm "${out%.dms}.err" || true
}
encode_all() { # BIN DIR
    mkdir -p "$2"
    for entry in "${inputs[@]}"; do
        name=${entry%%=*} input=${entry#*=}
        encode_one "$1" "$input" "$2/$name-default.dms"
        encode_one "$1" "$input" "$2/$name-bpfv1.21.dms" --bpfv 1.21
    done
}

old_dir=target/same-bytes/$(sha256sum "$old" | cut -c1-16)
new_dir=target/same-bytes/new
rm -rf "$new_dir"
encode_all "$old" "$old_dir"
encode_all "$new" "$new_dir"

status=0
for f in "$old_dir"/*.dms "$old_dir"/*.err; do
    [ -e "$f" ] || continue
    g=$new_dir/$(basename "$f")
    if [ ! -e "$g" ]; then
        echo "MISSING   $(basename "$f") (the new build wrote no such file)"
        status=1
    elif cmp -s "$f" "$g"; then
        echo "same      $(basename "$f") ($(stat -c %s "$f") bytes)"
    else
        echo "DIFFERENT $(basename "$f") ($(stat -c %s "$f") -> $(stat -c %s "$g") bytes)"
        status=1
    fi
done
exit $status
