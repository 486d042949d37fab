#!/usr/bin/env bash
# Times every module at batch 1 in C++ (Google Benchmark) and in PyTorch eager on this machine,
# in the same run, and prints the medians side by side with their ratio.
#   bench/run_modules_bench.sh [build-dir]
set -euo pipefail
cd "$(dirname "$0")/.."
build=${1:-build}
out=$(mktemp -d)
"$build/bin/crossgait_bench_modules" --benchmark_format=csv >"$out/cpp.csv" 2>/dev/null
/usr/bin/python3 bench/modules_bench.py "$build/bin/crossgait" >"$out/python.tsv"
/usr/bin/python3 - "$out/cpp.csv" "$out/python.tsv" <<'PY'
import csv, sys
cpp = {}
for row in csv.DictReader(l for l in open(sys.argv[1]) if not l.startswith("Run") ):
    name = row["name"]
    if not name.endswith("_median"):
        continue
    # BM_VisionEncoder/masked/preset:0/threads:1/repeats:5_median
    parts = name.split("/")
    module = parts[0][3:] + ("/" + parts[1] if not parts[1].startswith("preset") else "")
    args = {p.split(":")[0]: p.split(":")[1] for p in parts if ":" in p}
    if "preset" not in args:
        continue
    preset = "paper" if args["preset"] == "0" else "small"
    cpp[(module, preset, args["threads"])] = float(row["real_time"])
print(f"{'module':28s} {'preset':6s} {'thr':>3s} {'C++ ms':>9s} {'PyTorch ms':>11s} {'PyTorch/C++':>11s}")
for line in open(sys.argv[2]):
    module, preset, threads, py = line.split()
    c = cpp.get((module.split("/franceschi")[0], preset, threads))
    if c is None:
        continue
    print(f"{module:28s} {preset:6s} {threads:>3s} {c:9.3f} {float(py):11.3f} {float(py) / c:11.2f}")
PY
rm -rf "$out"
