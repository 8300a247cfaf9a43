#!/usr/bin/env python3
"""Draco baseline for the decode-speed comparison: encode every frame of an OBJ sequence with
Draco (DracoPy, default settings: 14-bit positions, speed 7), then time decoding the frames one
by one, as a per-frame Draco cache would be played. Not a dms dependency; run it in a venv:
    python3 -m venv /tmp/dvenv && /tmp/dvenv/bin/pip install DracoPy numpy
    /tmp/dvenv/bin/python scripts/draco_decode_time.py target/data/samba/samba
"""
import glob, os, re, sys, time
import numpy as np
import DracoPy

def read_obj(path):
    v, f = [], []
    with open(path) as fh:
        for line in fh:
            if line.startswith("v "):
                v.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f "):
                idx = [int(t.split("/")[0]) - 1 for t in line.split()[1:]]
                for k in range(1, len(idx) - 1):
                    f.append([idx[0], idx[k], idx[k + 1]])
    return np.array(v, dtype=np.float32), np.array(f, dtype=np.uint32)

def main():
    d = sys.argv[1]
    files = sorted(glob.glob(os.path.join(d, "*.obj")), key=lambda p: [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p)])
    blobs, nv = [], 0
    for p in files:
        v, f = read_obj(p)
        nv = len(v)
        blobs.append(DracoPy.encode(v, faces=f))
    size = sum(len(b) for b in blobs)
    best = float("inf")
    for _ in range(5):
        t = time.perf_counter()
        for b in blobs:
            DracoPy.decode(b)
        best = min(best, time.perf_counter() - t)
    print(f"{d}: {len(files)} frames x {nv} vertices, Draco {size} bytes; decode all frames {best:.3f} s "
          f"= {best / len(files) * 1e3:.2f} ms/frame = {best / len(files) / nv * 1e6:.3f} us per vertex-frame (best of 5)")

main()
