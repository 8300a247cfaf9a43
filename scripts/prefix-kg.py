#!/usr/bin/env python3
"""The KG error a prefix of a .dms file shows, from its index (no decoding): for each FILE, its
size and the `kg_after` of the last chunk that ends within 2, 5, 10, 25, 50 and 100 % of the
file (`dms info --json --chunks`; `dms` from target/release, or DMS=path). Compares two layouts
of one sequence: `scripts/prefix-kg.py OLD.dms NEW.dms`."""
import json, os, subprocess, sys

FRACTIONS = [0.02, 0.05, 0.1, 0.25, 0.5, 1.0]
dms = os.environ.get("DMS", os.path.join(os.path.dirname(__file__), "..", "target", "release", "dms"))
if len(sys.argv) < 2:
    sys.exit("usage: scripts/prefix-kg.py FILE.dms...")
for path in sys.argv[1:]:
    info = json.loads(subprocess.check_output([dms, "info", "--json", "--chunks", path]))
    size, kgs = info["bytes"], []
    for f in FRACTIONS:
        ends = [c["kg_after"] for c in info["chunks"] if c["offset"] + c["length"] <= f * size]
        kgs.append(f"{int(f * 100)} %: {ends[-1]:.4g}" if ends else f"{int(f * 100)} %: -")
    print(f"{path}: {size} bytes; KG % at the last chunk within " + ", ".join(kgs))
