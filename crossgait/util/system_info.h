// What the user's machine gives LibTorch: BLAS library, oneDNN, threads, CPU features.
#pragma once

#include <string>
#include <vector>

namespace crossgait::util {

struct BlasInfo {
  std::string library;  // the libblas.so.3 actually loaded, resolved through the alternatives
  std::string vendor;   // "OpenBLAS", "reference BLAS" or "unknown"
  std::string detail;   // openblas_get_config() where OpenBLAS
  std::string threading;  // "OpenMP", "pthreads", "sequential" or ""
};

BlasInfo blas_info();

// CPU flags relevant to inference speed (avx2, avx512f, avx512_bf16, avx512_vnni, amx_*).
std::vector<std::string> cpu_features();

// The CPU model name from /proc/cpuinfo.
std::string cpu_model();

// The multi-line report `crossgait info` prints.
std::string system_report();

}  // namespace crossgait::util
