#!/usr/bin/env bash
# Training throughput: one optimiser step of each training stage in C++ (crossgait_bench_train)
# and in PyTorch eager (bench/train_bench.py) on this machine, in the same run, side by side
# with their ratio (samples/s: images/s for the MAE, windows/s for the others).
#   bench/run_train_bench.sh [build-dir] [--stage NAME] [--preset NAME] [--threads N]
# The two sides alternate, one (stage, preset) at a time, so that a change in the machine's load
# hits both alike.
set -euo pipefail
cd "$(dirname "$0")/.."
build=build
if [[ $# -gt 0 && $1 != --* ]]; then
  build=$1
  shift
fi
stages=(mae ts fusion regressor)
presets=(paper small)
threads=()
while [[ $# -gt 0 ]]; do
  case $1 in
    --stage) stages=("$2") ;;
    --preset) presets=("$2") ;;
    --threads) threads=(--threads "$2") ;;
    *) echo "usage: $0 [build-dir] [--stage NAME] [--preset NAME] [--threads N]" >&2; exit 2 ;;
  esac
  shift 2
done
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
for stage in "${stages[@]}"; do
  for preset in "${presets[@]}"; do
    args=(--stage "$stage" --preset "$preset" "${threads[@]}")
    "$build/bin/crossgait_bench_train" "${args[@]}" | grep -v '^#' >>"$out/cpp.tsv"
    /usr/bin/python3 bench/train_bench.py "$build/bin/crossgait" "${args[@]}" | grep -v '^#' >>"$out/python.tsv"
  done
done
/usr/bin/python3 - "$out/cpp.tsv" "$out/python.tsv" <<'PY'
import sys


def read(path):
    rows = {}
    for line in open(path):
        stage, preset, threads, batch, ms, rate = line.split()
        rows[(stage, preset, threads)] = (int(batch), float(ms), float(rate))
    return rows


cpp, py = read(sys.argv[1]), read(sys.argv[2])
print(f"{'stage':10s} {'preset':6s} {'thr':>3s} {'batch':>5s} {'C++ ms':>10s} {'PyTorch ms':>10s} "
      f"{'C++ samples/s':>13s} {'PyTorch samples/s':>17s} {'C++/PyTorch':>11s}")
for key, (batch, ms, rate) in cpp.items():
    if key not in py:
        continue
    pbatch, pms, prate = py[key]
    if pbatch != batch:
        sys.exit(f"batch differs for {key}: C++ {batch}, PyTorch {pbatch}")
    stage, preset, threads = key
    print(f"{stage:10s} {preset:6s} {threads:>3s} {batch:5d} {ms:10.3f} {pms:10.3f} "
          f"{rate:13.2f} {prate:17.2f} {rate / prate:11.2f}")
PY
