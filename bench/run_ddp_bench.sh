#!/usr/bin/env bash
# Data-parallel training throughput: the same training (a dataset, a config) as one process and
# as N data-parallel ranks on this machine (crossgait train --nproc N), run alternately so that a
# change in the machine's load hits both alike. Per stage: the median samples/s over the steps of
# metrics.csv (the first step of each run left out), the stage's wall time, and the bytes of
# gradients each rank all-reduces per step (the trainer prints them).
#
#   bench/run_ddp_bench.sh DATA.h5 CONFIG.yaml [--build DIR] [--ranks N] [--threads T] [--repeats R]
#
# One process runs with T x N intra-op threads (default T = 1, N = 2: both cores of this
# machine), each rank with T, so that both sides use the same cores. The demo's dataset and
# config (build/demo/data.h5, build/demo/demo_config.yaml) train in about a minute a side.
set -euo pipefail
cd "$(dirname "$0")/.."
usage="usage: $0 DATA.h5 CONFIG.yaml [--build DIR] [--ranks N] [--threads T] [--repeats R]"
[[ $# -ge 2 ]] || { echo "$usage" >&2; exit 2; }
data=$1 config=$2
shift 2
build=build ranks=2 threads=1 repeats=2
while [[ $# -gt 0 ]]; do
  case $1 in
    --build) build=$2 ;;
    --ranks) ranks=$2 ;;
    --threads) threads=$2 ;;
    --repeats) repeats=$2 ;;
    *) echo "$usage" >&2; exit 2 ;;
  esac
  shift 2
done
[[ -f $data ]] || { echo "$0: no dataset $data (crossgait import writes one; the demo leaves build/demo/data.h5)" >&2; exit 2; }
[[ -f $config ]] || { echo "$0: no config $config" >&2; exit 2; }
cli=$build/bin/crossgait
[[ -x $cli ]] || { echo "$0: no $cli: build first (scripts/setup.sh)" >&2; exit 2; }
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
echo "# $(date -u +%FT%TZ) $(git rev-parse --short HEAD 2>/dev/null || echo unknown) load $(cut -d' ' -f1-3 /proc/loadavg)" >&2
for ((r = 0; r < repeats; r++)); do
  for side in one ranks; do
    run=$out/$side.$r
    if [[ $side == one ]]; then
      args=(--threads $((threads * ranks)))
    else
      args=(--threads "$threads" --nproc "$ranks")
    fi
    echo "== repeat $((r + 1))/$repeats: $side (${args[*]})" >&2
    "$cli" train --config "$config" --data "$data" --out "$run" "${args[@]}" >"$run.out" 2>"$run.err" ||
      { cat "$run.err" >&2; exit 1; }
  done
done
/usr/bin/python3 - "$out" "$repeats" "$ranks" "$threads" <<'PY'
import csv, re, statistics, sys
out, repeats, ranks, threads = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
stages = ["mae", "ts", "fusion", "regressor"]

def speeds(run, stage):
    rows = [r for r in csv.DictReader(open(f"{run}/{stage}/metrics.csv")) if r["split"] == "train"]
    return [float(r["samples_per_s"]) for r in rows[1:]]

def seconds(err, stage):
    m = re.search(rf"stage {stage}: \d+ epochs in (\d+) s", open(err).read())
    return int(m.group(1)) if m else float("nan")

def mib(err, stage):
    m = re.search(rf"stage {stage}: \d+ ranks, ([0-9.]+) MiB of gradients", open(err).read())
    return float(m.group(1)) if m else float("nan")

print(f"| stage | 1 process x {threads * ranks} threads: samples/s | {ranks} ranks x {threads} thread(s): samples/s "
      f"| ratio | stage s (1 / {ranks}) | gradients all-reduced per step and rank, MiB |")
print("|---|---|---|---|---|---|")
for stage in stages:
    one = statistics.median([statistics.median(speeds(f"{out}/one.{r}", stage)) for r in range(repeats)])
    many = statistics.median([statistics.median(speeds(f"{out}/ranks.{r}", stage)) for r in range(repeats)])
    s1 = statistics.median([seconds(f"{out}/one.{r}.err", stage) for r in range(repeats)])
    s2 = statistics.median([seconds(f"{out}/ranks.{r}.err", stage) for r in range(repeats)])
    print(f"| {stage} | {one:.1f} | {many:.1f} | {many / one:.2f} | {s1:.0f} / {s2:.0f} | {mib(f'{out}/ranks.0.err', stage):.2f} |")
PY
