#!/usr/bin/env python3
"""How much of a cluster's spatial signals an earlier cluster already sent (issue 16, item 2).

    python3 scripts/spatial_modes.py SEQUENCE CLUSTER_LEN [REL]

SEQUENCE is a folder of OBJ frames or a .pc2 file (`dms decode builtin... -o x.pc2` makes one
from a built-in). Frames are cut into clusters of CLUSTER_LEN; each cluster's joint trajectories
X_k (3m x N, centred on the mean trajectory, no rotation) get a PCA, with p_k components for a
relative residual energy REL (default 1e-4). For every cluster after the first, against cluster
0 and the previous one, the best of:

- reuse: q, the components a PCA of what is left of X_k after projecting it onto the row space of
  the earlier cluster's signals S_r needs for the same residual (its own p_k without reuse);
- prediction: the energy of S_k - M S_r (M by least squares) relative to S_k's, and the mean over
  components of log2 of the ratio of their RMS (bits per coefficient a bit-plane coder saves).

Needs numpy.
"""
import glob
import re
import struct
import sys

import numpy as np


def obj_frames(folder):
    key = lambda p: [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p)]
    frames = []
    for f in sorted(glob.glob(folder + "/*.obj"), key=key):
        frames.append([list(map(float, l.split()[1:4])) for l in open(f) if l.startswith("v ")])
    return np.array(frames)  # F x N x 3


def pc2(path):
    b = open(path, "rb").read()
    n, _, _, f = struct.unpack("<iffi", b[16:32])
    return np.frombuffer(b[32:], dtype="<f4").reshape(f, n, 3).astype(np.float64)


def trajectories(x):  # m x N x 3 -> 3m x N, centred on the mean trajectory
    t = np.concatenate([x[:, :, a] for a in range(3)], axis=0)
    return t - t.mean(axis=1, keepdims=True)


def pca(t):
    w, v = np.linalg.eigh(t @ t.T)
    o = np.argsort(w)[::-1]
    return w[o].clip(0), v[:, o]


def count(w, total, rel, have=None):
    """Components of eigenvalues w leaving at most rel * total of `have` (default total)."""
    left = (total if have is None else have) - np.cumsum(w)
    return int(np.argmax(left <= rel * total)) + 1


def main():
    path, length = sys.argv[1], int(sys.argv[2])
    rel = float(sys.argv[3]) if len(sys.argv) > 3 else 1e-4
    x = pc2(path) if path.endswith(".pc2") else obj_frames(path)
    f = x.shape[0]
    ranges = [(s, min(s + length, f)) for s in range(0, f - length // 2, length)]
    ts = [trajectories(x[a:b]) for a, b in ranges]
    pcs = [pca(t) for t in ts]
    signals = []
    for t, (w, v) in zip(ts, pcs):
        p = count(w, (t * t).sum(), rel)
        signals.append(v[:, :p].T @ t)
    print(f"{path}: {x.shape[1]} vertices, {f} frames, {len(ranges)} clusters of {length}, REL {rel}")
    print("| cluster | own p | reuse: from, new q | prediction: from, residual energy, bits saved |")
    print("|---|---|---|---|")
    for k in range(1, len(ranges)):
        t, s = ts[k], signals[k]
        total = (t * t).sum()
        reuse, pred = None, None
        for r in sorted({0, k - 1}):
            q_r, _ = np.linalg.qr(signals[r].T)  # N x p_r, orthonormal
            left = t - (t @ q_r) @ q_r.T
            have = (left * left).sum()
            q = count(pca(left)[0], total, rel, have) if have > rel * total else 0
            if reuse is None or q < reuse[1]:
                reuse = (r, q)
            m = s @ np.linalg.pinv(signals[r])
            e0 = (s ** 2).sum(axis=1)
            e1 = ((s - m @ signals[r]) ** 2).sum(axis=1)
            bits = -0.5 * np.log2(np.maximum(e1, 1e-30) / e0).clip(-30, 0).mean()
            if pred is None or e1.sum() / e0.sum() < pred[1]:
                pred = (r, e1.sum() / e0.sum(), bits)
        print(f"| {k} | {s.shape[0]} | {reuse[0]}, {reuse[1]} | {pred[0]}, {pred[1]:.4f}, {pred[2]:.1f} |")


if __name__ == "__main__":
    main()
