#!/usr/bin/env bash
# Installs what is missing, builds, and runs every test (GoogleTest through CTest; the parity
# tests run the PyTorch reference with /usr/bin/python3).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cd build
ctest --output-on-failure -j "${CROSSGAIT_TEST_JOBS:-2}" "$@"
