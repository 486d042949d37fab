#!/usr/bin/env bash
# Fuzzes the parsers of untrusted bytes (recordings: ROS 1 bags and MCAP; image decoders; the
# manifest; CSV logs; the config; checkpoints: the pickle machine and torch.save archives) with libFuzzer
# under AddressSanitizer and UndefinedBehaviorSanitizer.
#
#   scripts/fuzz.sh [--runs N | --seconds S] [TARGET ...]
#   (targets: recording image_decode manifest csv config pickle torch_archive)
#
# Builds the targets with clang in build-fuzz/ (only the parser sources; LibTorch for the
# checkpoint targets), then runs each from its seed corpus in the repository
# (crossgait/*/testdata/fuzz/TARGET/) for N executions (default 20000, what CI runs) or S
# seconds. New inputs go to build-fuzz/corpus/TARGET (kept between runs, never into the
# repository); a crash stops with status 1 and leaves the input in build-fuzz/crashes/. Prints
# each target's executions, coverage and speed.
set -euo pipefail
cd "$(dirname "$0")/.."

runs=20000
seconds=""
targets=()
while [ $# -gt 0 ]; do
  case "$1" in
    --runs) runs="$2"; shift 2 ;;
    --seconds) seconds="$2"; shift 2 ;;
    -h|--help) sed -n '2,15p' "$0"; exit 0 ;;
    *) targets+=("$1"); shift ;;
  esac
done
[ ${#targets[@]} -gt 0 ] || targets=(recording image_decode manifest csv config pickle torch_archive)

for tool in clang-14 clang++-14; do
  command -v "$tool" >/dev/null || { echo "fuzz.sh: $tool not found: run scripts/setup.sh (it installs clang-14 and libfuzzer-14-dev)" >&2; exit 1; }
done
cmake -S . -B build-fuzz -G Ninja -DCROSSGAIT_FUZZ=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_C_COMPILER=clang-14 -DCMAKE_CXX_COMPILER=clang++-14 >/dev/null
cmake --build build-fuzz -j "${CROSSGAIT_JOBS:-2}" --target $(printf 'fuzz_%s ' "${targets[@]}")

seed_dir() {
  case "$1" in
    config) echo crossgait/config/testdata/fuzz/config ;;
    pickle|torch_archive) echo "crossgait/checkpoint/testdata/fuzz/$1" ;;
    *) echo "crossgait/data/testdata/fuzz/$1" ;;
  esac
}

# Leaks are not what these targets look for (rosbag keeps plugin state for the process).
export ASAN_OPTIONS="detect_leaks=0:abort_on_error=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
mkdir -p build-fuzz/crashes
status=0
for t in "${targets[@]}"; do
  corpus="build-fuzz/corpus/$t"
  mkdir -p "$corpus"
  limit=(-runs="$runs" -seed=1)  # a fixed seed: the same executions on every machine
  [ -n "$seconds" ] && limit=(-max_total_time="$seconds")
  log="build-fuzz/fuzz_$t.log"
  if [ -n "$seconds" ]; then echo "== fuzz_$t ($seconds s)"; else echo "== fuzz_$t ($runs runs)"; fi
  if ! "build-fuzz/fuzz_$t" "${limit[@]}" -max_len=65536 -timeout=10 -rss_limit_mb=2048 \
       -artifact_prefix="build-fuzz/crashes/$t-" -print_final_stats=1 \
       "$corpus" "$(seed_dir "$t")" >"$log" 2>&1; then
    echo "fuzz_$t FAILED: see $log and build-fuzz/crashes/" >&2
    grep -E "ERROR|runtime error|SUMMARY|Test unit written" "$log" | head -20 >&2 || true
    status=1
    continue
  fi
  # libFuzzer's last status line: executions, coverage (edges) and features.
  grep -E "^#[0-9]+" "$log" | tail -1
  grep -E "stat::number_of_executed_units|stat::average_exec_per_sec|stat::peak_rss_mb" "$log" | tr '\n' ' '
  echo
done
exit $status
