#!/usr/bin/env python3
"""The rate (bits per frame and vertex) of the shortest prefix of a .dms file whose recorded KG
error (the index's kg_after, docs/format.md section 2.5) is at most each target.

    scripts/prefix_rate.py FILE.dms 0.3 0.1    ->  "0.3:1.2345 0.1:2.3456" (bpfv, "-" if never)
"""
import struct
import sys


def index(data):
    base_len = struct.unpack_from("<Q", data, 8)[0]
    at = 32
    n = f = None
    while at < base_len:
        tag, length = data[at:at + 4], struct.unpack_from("<I", data, at + 4)[0]
        body = at + 8
        if tag == b"HEAD":
            n, f = struct.unpack_from("<II", data, body)
        elif tag == b"INDX":
            count = struct.unpack_from("<I", data, body)[0]
            recs = [struct.unpack_from("<QIIHBBB3xf", data, body + 4 + 28 * i) for i in range(count)]
            return n, f, base_len, recs
        at = body + length
    raise SystemExit("no INDX section")


def main():
    data = open(sys.argv[1], "rb").read()
    n, f, base_len, recs = index(data)
    out = []
    for target in map(float, sys.argv[2:]):
        end = next((off + ln for (off, ln, _crc, _c, _g, _l, _s, kg) in recs if kg <= target), None)
        out.append(f"{target}:{8 * end / (n * f):.4f}" if end is not None else f"{target}:-")
    print(" ".join(out))


if __name__ == "__main__":
    main()
