#!/usr/bin/env bash
# Installs every dependency of crossgait by Debian package name, makes OpenBLAS (OpenMP build)
# the BLAS that LibTorch uses, and builds into build/. Safe to run again: it only installs what
# is missing and rebuilds what changed.
#
#   scripts/setup.sh            # Release-with-debug-info build in build/
#   CROSSGAIT_WERROR=ON scripts/setup.sh   # warnings as errors (CI)
set -euo pipefail
cd "$(dirname "$0")/.."

PACKAGES=(
  build-essential cmake ninja-build pkg-config git
  libtorch-dev libopenblas0-openmp          # LibTorch on OpenBLAS, not the reference BLAS
  libdnnl-dev                               # oneDNN headers: the vision encoder's bf16/int8 matmuls
  ocl-icd-opencl-dev                        # libdnnl-dev's CMake config requires OpenCL (Debian builds oneDNN with its GPU runtime)
  python3-torch python3-numpy python3-yaml  # the PyTorch reference of the tests and benchmarks
  python3-onnx                              # bench runtime: the encoder exported for ONNX Runtime (bench/ort)
  libopencv-dev libyaml-cpp-dev libspdlog-dev libfmt-dev libcli11-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  clang-14 libfuzzer-14-dev                 # scripts/fuzz.sh: the parsers' libFuzzer targets
  libhdf5-dev python3-h5py                  # datasets (h5py: the tests' independent reader/writer)
  libsvm-dev python3-sklearn                # Table I's SVC (sklearn: the tests' reference)
  libcsv-dev                                # CSV recordings (per-sensor logs that are not bags)
  libgloo-dev                               # the Gloo headers LibTorch's c10d process group includes (data-parallel training)
  libzstd-dev liblz4-dev                    # MCAP chunk compression
  librosbag-dev libroscpp-dev libsensor-msgs-dev libstd-msgs-dev libgeometry-msgs-dev
  ros-core python3-rosbag python3-sensor-msgs  # ROS 1 bags (python3-rosbag: the tests' reader)
  libbz2-dev                                # the bag check decompresses bz2 chunks itself
  libtopic-tools-dev libdiagnostic-msgs-dev python3-diagnostic-msgs  # the ROS 1 node (crossgait node)
  cyclonedds-dev cyclonedds-tools           # the ROS 2 node (crossgait node --ros2): Cyclone DDS, its IDL compiler
  libfastrtps-dev                           # Fast DDS: the ROS 2 node test's independent participant
  libmujoco-dev libqhull-dev                # the simulator (MuJoCo 2.2.2; its CMake config needs qhull)
  libegl-dev libegl-mesa0 libgl1-mesa-dri libopengl-dev  # headless camera rendering (EGL, Mesa)
)
command -v node >/dev/null && command -v npm >/dev/null || PACKAGES+=(nodejs npm)  # MCAP test writer

as_root() { if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi; }

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "== installing: ${missing[*]}"
  as_root apt-get update -q
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

# Debian may leave the reference BLAS selected (about 50x slower): select OpenBLAS's OpenMP build.
arch=$(dpkg-architecture -qDEB_HOST_MULTIARCH 2>/dev/null || echo x86_64-linux-gnu)
for lib in libblas.so.3 liblapack.so.3; do
  target=/usr/lib/$arch/openblas-openmp/$lib
  if [ -e "$target" ]; then as_root update-alternatives --set "$lib-$arch" "$target" >/dev/null; fi
done

# The tests' independent MCAP writer (@mcap/core and friends from the npm registry, versions locked).
if [ ! -d crossgait/data/testdata/mcap_writer/node_modules ] || \
   [ crossgait/data/testdata/mcap_writer/package-lock.json -nt crossgait/data/testdata/mcap_writer/node_modules ]; then
  echo "== installing the MCAP test writer (npm ci)"
  npm ci --prefix crossgait/data/testdata/mcap_writer --no-audit --no-fund >/dev/null
fi

echo "== configuring and building (build/)"
cmake -S . -B build -G Ninja \
  -DCMAKE_BUILD_TYPE="${CMAKE_BUILD_TYPE:-RelWithDebInfo}" \
  -DCROSSGAIT_WERROR="${CROSSGAIT_WERROR:-OFF}" >/dev/null
# Each LibTorch translation unit needs about 1 GB of memory to compile: two jobs fit anywhere.
cmake --build build -j "${CROSSGAIT_JOBS:-2}"
echo "== built: build/bin/crossgait"
