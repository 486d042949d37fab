#!/usr/bin/env bash
# The whole pipeline without a robot: set up and build, collect a small simulated dataset
# (MuJoCo quadruped, five terrains x the 20-gait grid), import it, train the `small` model with
# shortened epochs, plot the training curves, and walk scenario 1 with the terrain oracle
# (video + trajectory). Everything lands in one folder, printed at the end.
#
#   scripts/demo.sh [--quick] [--out DIR]     (--quick: three terrains, shorter walks; minutes)
# Evaluation (Table I, Table II) joins when it lands.
set -euo pipefail
cd "$(dirname "$0")/.."
quick=0
out=demo
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) quick=1 ;;
    --out) out="$2"; shift ;;
    *) echo "usage: scripts/demo.sh [--quick] [--out DIR]" >&2; exit 2 ;;
  esac
  shift
done
scripts/setup.sh
cli=build/bin/crossgait
mkdir -p "$out"
start=$(date +%s)
step() { echo; echo "== [$(( $(date +%s) - start )) s] $*"; }

$cli info

if [ "$quick" = 1 ]; then
  terrains=(hard vegetation sand); seconds=5; epochs_mae=1; epochs_fusion=5; epochs_regressor=20
else
  terrains=(hard grass vegetation sand pebbles); seconds=6; epochs_mae=3; epochs_fusion=15; epochs_regressor=40
fi

step "simulated data collection: ${terrains[*]} x 20 gaits, ${seconds} s each"
$cli sim collect --out "$out/simdata" --seconds "$seconds" --speeds 0.5 --terrains "${terrains[@]}"

step "import into a training dataset"
$cli import --manifest "$out/simdata/manifest.yaml" --out "$out/data.h5"
$cli dataset info "$out/data.h5"

step "the small model's config, with the demo's shorter training"
$cli config show --preset small | /usr/bin/python3 -c '
import sys, yaml
c = yaml.safe_load(sys.stdin)
t = c["train"]
t["mae"].update(epochs='"$epochs_mae"', warmup_epochs=0, batch_size=32)
t["ts"].update(epochs=1, batch_size=64)
t["fusion"]["epochs"] = '"$epochs_fusion"'
t["regressor"]["epochs"] = '"$epochs_regressor"'
yaml.safe_dump(c, sys.stdout, sort_keys=False)' > "$out/demo_config.yaml"

step "training (re-run this script to resume an interrupted run)"
$cli train --config "$out/demo_config.yaml" --data "$out/data.h5" --out "$out/run"
$cli plot "$out/run"

step "scenario 1 (concrete, mulch, pebbles, dense vegetation) with the terrain oracle"
$cli sim run --scenario 1 --oracle --video "$out/scenario1.mp4" --plot "$out/scenario1.png"

step "done in $(( $(date +%s) - start )) s"
echo "results in $out/:"
echo "  simdata/labels/     gait-cost heat maps of the collected grid"
echo "  run/plots/          training curves;  run/mae/reconstructions.png  MAE reconstructions"
echo "  run/model/          the trained model bundle"
echo "  scenario1.mp4/.png  the oracle's walk through scenario 1"
