#!/usr/bin/env bash
# Runs the README's shell blocks (```sh) as written, in order, and fails on the first that fails.
#
# - A block that names `cargo`, `scripts/` or `web/` runs from the repository root; any other runs
#   in one scratch folder shared by all of them (the README says the same to its reader), with
#   the binaries its install block installs first on PATH.
# - The install block's `cargo install` goes to the scratch folder (CARGO_INSTALL_ROOT) and
#   reuses this tree's target/ (CARGO_TARGET_DIR), so it costs a relink, not a build.
# - Each block runs as `bash -euo pipefail` in a session of its own; whatever it started in the
#   background (servers) is stopped when it ends.
# - `<!-- test-readme: skip: REASON -->` just before a block skips it, `<!-- test-readme: skip
#   line N: REASON -->` skips its line N; the reasons are printed. The Rust block is a doctest of
#   dms-core, the Python block a test of scripts/test-python.sh, the HTML page a test of
#   scripts/test-viewer.sh.
# Usage: scripts/test-readme.sh   (needs curl; node and npm for the three.js block)
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d "${TMPDIR:-/tmp}/dms-readme.XXXXXX")
trap 'rm -rf "$work"' EXIT
for port in 8080 8081; do
    if curl -s -o /dev/null "127.0.0.1:$port"; then
        echo "test-readme: something already listens on 127.0.0.1:$port, which the README's servers use"
        exit 1
    fi
done

# The blocks, as numbered shell files, listed in blocks.tsv with the README line they start at,
# where they run and why they are skipped (if they are).
python3 - "$repo/README.md" "$work" <<'EOF'
import re, sys
readme, work = sys.argv[1], sys.argv[2]
lines = open(readme).read().split("\n")
n, i, marker = 0, 0, None
while i < len(lines):
    m = re.match(r"<!-- test-readme: skip(?: line (\d+))?: (.*) -->$", lines[i])
    if m:
        marker = m
    elif "test-readme:" in lines[i]:
        sys.exit(f"README.md line {i + 1}: not a test-readme marker (skip: REASON, or skip line N: REASON)")
    elif lines[i].startswith("```"):
        lang, start, body = lines[i][3:].strip(), i + 1, []
        i += 1
        while not lines[i].startswith("```"):
            body.append(lines[i])
            i += 1
        if lang == "sh":
            n += 1
            skip = ""
            if marker and marker.group(1) is None:
                skip, body = marker.group(2), []
            elif marker:
                k = int(marker.group(1))
                skip = f"line {k}: {marker.group(2)}"
                body = body[:k - 1] + body[k:]
            text = "\n".join(body)
            where = "repo" if re.search(r"\bcargo\b|(^|[\s(])(scripts|web)/", text, re.M) else "work"
            with open(f"{work}/block{n:02}.sh", "w") as f:
                f.write(f"{text}\n")
            with open(f"{work}/blocks.tsv", "a") as f:
                f.write(f"{work}/block{n:02}.sh\t{start + 1}\t{where}\t{skip}\n")
        marker = None
    elif lines[i].strip():
        marker = None
    i += 1
EOF

# Offline: the lock file pins every crate, and the tests built them all already.
export CARGO_INSTALL_ROOT=$work/cargo CARGO_TARGET_DIR=$repo/target CARGO_NET_OFFLINE=true
export PATH=$work/cargo/bin:$PATH
mkdir -p "$work/user"
count=0
while IFS=$'\t' read -r block line where skip <&3; do
    if [ -n "$skip" ]; then echo "== README line $line: skipped $skip"; fi
    grep -q . "$block" || continue
    echo "== README line $line (from $([ "$where" = repo ] && echo the repository || echo a user folder))"
    dir=$repo
    [ "$where" = work ] && dir=$work/user
    (cd "$dir" && exec setsid timeout 900 bash -euo pipefail -x "$block") &
    pid=$!
    rc=0
    wait $pid || rc=$?
    kill -TERM -- -$pid 2>/dev/null || true
    sleep 0.5
    if [ $rc -ne 0 ]; then
        echo "test-readme: the block at README.md line $line failed (exit $rc)"
        exit 1
    fi
    count=$((count + 1))
done 3< "$work/blocks.tsv"
echo "test-readme: $count blocks of README.md ran as written"
