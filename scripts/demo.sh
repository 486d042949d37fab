#!/usr/bin/env bash
# The whole pipeline without a robot: set up and build, collect a small simulated dataset
# (MuJoCo quadruped, five terrains x the 20-gait grid), import and label it, train the `small`
# model and its Table I variants with shortened epochs, evaluate Table I (embeddings) and a short
# Table II (closed-loop scenarios, with a video), and write report.md with every table and plot.
# Everything lands in one folder, printed at the end. Re-running resumes where it stopped.
#
#   scripts/demo.sh [--quick|--ci] [--out DIR] [--trials N] [--first-seed N] [--table1-seeds N]
#     --quick: four terrains, shorter walks, fewer trials; --ci: the smallest run (CI checks it)
#     --trials, --first-seed: Table II's trials per method and scenario and their first seed
#     (scripts/full_run.sh: 10 trials on seeds 2000-2009)
#     --table1-seeds: Table I's SVC seeds (full size: 3; scripts/full_run.sh: 1)
set -euo pipefail
cd "$(dirname "$0")/.."
size=full
out=demo
trials_override=""
table1_seeds_override=""
first_seed=0
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) size=quick ;;
    --ci) size=ci ;;
    --out) out="$2"; shift ;;
    --trials) trials_override="$2"; shift ;;
    --first-seed) first_seed="$2"; shift ;;
    --table1-seeds) table1_seeds_override="$2"; shift ;;
    *) echo "usage: scripts/demo.sh [--quick|--ci] [--out DIR] [--trials N] [--first-seed N] [--table1-seeds N]" >&2
       exit 2 ;;
  esac
  shift
done
scripts/setup.sh
cli=build/bin/crossgait
mkdir -p "$out"
start=$(date +%s)
timings="$out/timings.txt"
# A resumed run appends: every start is marked, so the steps' seconds add up to the run's whole
# wall time however often it was interrupted.
echo "# started $(date -u +%Y-%m-%dT%H:%M:%SZ)" >> "$timings"
last_step=""
last_time=$start
record() { [ -z "$last_step" ] || echo "$last_step $(( $(date +%s) - last_time ))" >> "$timings"; }
step() { record; last_step="$1"; last_time=$(date +%s); echo; echo "== [$(( last_time - start )) s] $1: ${2:-}"; }
# Stopped by a signal (Ctrl-C, a closed terminal): the step's seconds so far count too.
trap '[ -z "$last_step" ] || echo "$last_step (interrupted) $(( $(date +%s) - last_time ))" >> "$timings"; exit 130' INT TERM HUP

$cli info

case "$size" in
  full)  terrains=(hard grass vegetation sand pebbles); seconds=6; boundary=20; epochs_mae=3; epochs_fusion=15
         epochs_regressor=40; seeds=3; scenarios=1,2,3,4; trials=2 ;;
  quick) terrains=(hard vegetation sand pebbles); seconds=5; boundary=10; epochs_mae=1; epochs_fusion=5
         epochs_regressor=20; seeds=2; scenarios=1,2,3,4; trials=1 ;;
  ci)    terrains=(hard vegetation sand); seconds=5; boundary=8; epochs_mae=1; epochs_fusion=5
         epochs_regressor=20; seeds=1; scenarios=2; trials=1 ;;
esac
[ -z "$trials_override" ] || trials=$trials_override
[ -z "$table1_seeds_override" ] || seeds=$table1_seeds_override

step "collect" "simulated data collection: ${terrains[*]} x 20 gaits, ${seconds} s each; boundary walks of ${boundary} s"
[ -f "$out/simdata/manifest.yaml" ] ||
  $cli sim collect --out "$out/simdata" --seconds "$seconds" --speeds 0.5 --terrains "${terrains[@]}" \
    --boundary-seconds "$boundary"

step "import" "import into a training dataset"
[ -f "$out/data.h5" ] || $cli import --manifest "$out/simdata/manifest.yaml" --out "$out/data.h5"
$cli dataset info "$out/data.h5" | tee "$out/dataset_info.txt"

step "label" "gait cost of every (terrain, gait) and each terrain's best gait (Fig. 3)"
$cli label "$out/data.h5" --out-dir "$out/labels"

step "config" "the small model's config, with the demo's shorter training"
$cli config show --preset small | /usr/bin/python3 -c '
import sys, yaml
c = yaml.safe_load(sys.stdin)
t = c["train"]
t["mae"].update(epochs='"$epochs_mae"', warmup_epochs=0, batch_size=32)
t["ts"].update(epochs=1, batch_size=64)
t["fusion"]["epochs"] = '"$epochs_fusion"'
t["regressor"]["epochs"] = '"$epochs_regressor"'
yaml.safe_dump(c, sys.stdout, sort_keys=False)' > "$out/demo_config.yaml"

step "train" "CROSS-GAiT (re-run this script to resume an interrupted run)"
$cli train --config "$out/demo_config.yaml" --data "$out/data.h5" --out "$out/run"
$cli plot "$out/run"

step "variants" "Table I's ablations and STERLING (they reuse the MAE and CNN stages)"
for v in no_vision no_proprio mlp sterling; do
  $cli train --config "$out/demo_config.yaml" --data "$out/data.h5" --out "$out/run" --variant "$v"
done

step "table1" "Table I: SVC on the embeddings of the test recordings, $seeds seed(s)"
$cli eval embeddings --model "$out/run/model" --data "$out/data.h5" --seeds "$seeds"

step "table2" "Table II: scenarios $scenarios, $trials trial(s) per method from seed $first_seed, video of CROSS-GAiT"
$cli eval scenarios --model "$out/run/model" --scenarios "$scenarios" --trials "$trials" --first-seed "$first_seed" --video

step "report" "report.md"
record
last_step=""
/usr/bin/python3 scripts/demo_report.py "$out" --timings "$timings"

echo
echo "== done in $(( $(date +%s) - start )) s. The report: $out/report.md"
echo "  labels/                  gait-cost heat maps (Fig. 3)"
echo "  run/plots/               training curves;  run/mae/reconstructions.png  MAE reconstructions"
echo "  run/model/               the trained model bundle (run/variants/*/model: the ablations)"
echo "  run/eval/embeddings/     Table I, confusion matrices"
echo "  run/eval/scenarios/      Table II, gait traces, trajectories, unseen terrains, videos/"
