#!/usr/bin/env bash
# The main job, as far as it exists today: set up, build, show what LibTorch runs on and the
# size of every network in both presets. (The full demo, from simulated data collection to a
# report, comes with the simulator, training and evaluation.)
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
build/bin/crossgait info
for preset in paper small; do
  echo
  build/bin/crossgait model summary --preset "$preset"
done
