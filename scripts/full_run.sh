#!/usr/bin/env bash
# The full closed-loop run: the demo's pipeline at its full size (five terrains x the 20-gait
# grid in 6 s walks plus the boundary walks; the small model with the demo's epochs; Table I on
# one SVC seed, not the demo's three: the run is for Table II, and a seed of Table I is ten rows,
# 879 s in the measured run) with Table II at 10 trials per method and scenario on seeds
# 2000-2009, which no setting was tuned on
# (seeds 0-1, 100-109 and 1000-1099 were looked at while the simulator and the data were fixed;
# docs/evaluation.md, "The full run": 84 min here). Re-running resumes where it stopped.
#
#   scripts/full_run.sh [--out DIR]      (default: full)
set -euo pipefail
cd "$(dirname "$0")/.."
out=full
if [ $# -gt 0 ]; then
  [ "$1" = "--out" ] && [ $# -eq 2 ] || { echo "usage: scripts/full_run.sh [--out DIR]" >&2; exit 2; }
  out="$2"
fi
exec scripts/demo.sh --out "$out" --trials 10 --first-seed 2000 --table1-seeds 1
