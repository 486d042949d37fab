#!/usr/bin/env python3
"""Checks that a demo folder's report is complete and non-trivial (CI runs it after
`scripts/demo.sh --ci`): the report and both tables exist and hold numbers, the plots are real
images with content, the video exists. Exit 1 listing every problem.

    scripts/check_demo_report.py DEMO_FOLDER
"""
import os
import re
import struct
import sys
import zlib


def png_pixels_vary(path):
    """Decodes an 8-bit RGB/RGBA/grey PNG (no filters beyond the standard five) and says whether
    its pixels take more than a handful of values: a blank plot does not."""
    data = open(path, "rb").read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        return False
    pos, idat, width, height, colour = 8, b"", 0, 0, 0
    while pos < len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        if kind == b"IHDR":
            width, height, depth, colour = struct.unpack(">IIBB", body[:10])
            if depth != 8:
                return True  # not worth decoding; the size check below still applies
        elif kind == b"IDAT":
            idat += body
        pos += 12 + length
    raw = zlib.decompress(idat)
    channels = {0: 1, 2: 3, 6: 4}.get(colour, 3)
    stride = width * channels
    values = set()
    prev = bytearray(stride)
    for y in range(height):
        row = bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        f = raw[y * (stride + 1)]
        for i in range(stride):
            a = row[i - channels] if i >= channels else 0
            b = prev[i]
            c = prev[i - channels] if i >= channels else 0
            if f == 1:
                row[i] = (row[i] + a) & 255
            elif f == 2:
                row[i] = (row[i] + b) & 255
            elif f == 3:
                row[i] = (row[i] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                row[i] = (row[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        prev = row
        if y % 7 == 0:
            values.update(bytes(row[::channels * 5]))
    return len(values) > 8


def main():
    d = sys.argv[1]
    problems = []

    def need(rel, min_bytes=1):
        p = os.path.join(d, rel)
        if not os.path.exists(p):
            problems.append(f"missing {rel}")
            return None
        if os.path.getsize(p) < min_bytes:
            problems.append(f"{rel} is only {os.path.getsize(p)} bytes")
            return None
        return p

    def numbers_in_table(rel, min_rows):
        p = need(rel)
        if not p:
            return
        rows = [l for l in open(p, encoding="utf-8") if l.startswith("|") and not l.startswith("|---")]
        with_numbers = [l for l in rows if re.search(r"\|\s*[0-9]+(\.[0-9]+)?", l)]
        if len(with_numbers) < min_rows:
            problems.append(f"{rel}: {len(with_numbers)} table rows with numbers, expected at least {min_rows}")

    report = need("report.md", 2000)
    numbers_in_table("run/eval/embeddings/table.md", 5)
    numbers_in_table("run/eval/scenarios/table.md", 7)
    need("run/eval/scenarios/unseen.md", 200)
    pngs = ["run/plots/training_curves.png", "run/mae/reconstructions.png"]
    sc = os.path.join(d, "run/eval/scenarios")
    pngs += [os.path.join("run/eval/scenarios", f) for f in sorted(os.listdir(sc))
             if f.startswith("gaits_scenario") and f.endswith(".png")] if os.path.isdir(sc) else []
    emb = os.path.join(d, "run/eval/embeddings")
    pngs += [os.path.join("run/eval/embeddings", f) for f in sorted(os.listdir(emb))
             if f.startswith("confusion") and f.endswith(".png")] if os.path.isdir(emb) else []
    if not any("gaits_scenario" in p for p in pngs):
        problems.append("no gaits_scenario*.png")
    if not any("confusion" in p for p in pngs):
        problems.append("no confusion matrix PNG")
    for rel in pngs:
        p = need(rel, 5000)
        if p and not png_pixels_vary(p):
            problems.append(f"{rel} looks blank")
    videos = os.path.join(sc, "videos")
    if not os.path.isdir(videos) or not any(os.path.getsize(os.path.join(videos, f)) > 50000 for f in os.listdir(videos)):
        problems.append("no video over 50 kB in run/eval/scenarios/videos/")
    if report:
        text = open(report, encoding="utf-8").read()
        for section in ("Table I", "Table II", "Unseen terrains", "ordering hold"):
            if section not in text:
                problems.append(f"report.md has no '{section}' section")
        if "holds" not in text and "does NOT hold" not in text:
            problems.append("report.md says nothing about the paper's ordering")
    if problems:
        print("demo report check FAILED:\n  " + "\n  ".join(problems))
        return 1
    print(f"demo report check passed: {d}/report.md, {len(pngs)} plots")
    return 0


if __name__ == "__main__":
    sys.exit(main())
