#include "crossgait/util/system_info.h"

#include <dlfcn.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <thread>

#include "crossgait/version.h"

namespace crossgait::util {

BlasInfo blas_info() {
  BlasInfo info;
  std::ifstream maps("/proc/self/maps");
  std::string line;
  while (std::getline(maps, line)) {
    auto pos = line.find('/');
    if (pos == std::string::npos) continue;
    auto path = line.substr(pos);
    auto name = std::filesystem::path(path).filename().string();
    if (name.rfind("libblas.so", 0) == 0 || name.rfind("libopenblas", 0) == 0) {
      std::error_code ec;
      auto real = std::filesystem::canonical(path, ec);
      info.library = ec ? path : real.string();
      break;
    }
  }
  using ConfigFn = char* (*)();
  using ParallelFn = int (*)();
  auto get_config = reinterpret_cast<ConfigFn>(::dlsym(RTLD_DEFAULT, "openblas_get_config"));
  auto get_parallel = reinterpret_cast<ParallelFn>(::dlsym(RTLD_DEFAULT, "openblas_get_parallel"));
  if (get_config != nullptr) {
    info.vendor = "OpenBLAS";
    info.detail = get_config();
    if (get_parallel != nullptr) {
      const int p = get_parallel();
      info.threading = p == 2 ? "OpenMP" : p == 1 ? "pthreads" : "sequential";
    }
  } else if (info.library.find("/blas/") != std::string::npos) {
    info.vendor = "reference BLAS";
  } else {
    info.vendor = "unknown";
  }
  return info;
}

std::vector<std::string> cpu_features() {
  static const std::set<std::string> wanted = {"avx2", "fma", "avx512f", "avx512bw", "avx512vl",
                                               "avx512_bf16", "avx512_vnni", "avx512_fp16",
                                               "amx_bf16", "amx_int8", "amx_tile"};
  std::ifstream cpuinfo("/proc/cpuinfo");
  std::string line;
  std::vector<std::string> found;
  while (std::getline(cpuinfo, line)) {
    if (line.rfind("flags", 0) != 0) continue;
    std::istringstream words(line.substr(line.find(':') + 1));
    std::string flag;
    while (words >> flag) {
      if (wanted.count(flag)) found.push_back(flag);
    }
    break;
  }
  return found;
}

std::string cpu_model() {
  std::ifstream cpuinfo("/proc/cpuinfo");
  std::string line;
  while (std::getline(cpuinfo, line)) {
    if (line.rfind("model name", 0) == 0) return line.substr(line.find(':') + 2);
  }
  return "unknown";
}

std::string system_report() {
  std::ostringstream out;
  out << "crossgait " << CROSSGAIT_VERSION << "\n";
  out << "LibTorch " << TORCH_VERSION << "\n";
  const auto blas = blas_info();
  out << "BLAS: " << blas.vendor;
  if (!blas.threading.empty()) out << " (" << blas.threading << ")";
  out << "\n  library: " << (blas.library.empty() ? "not loaded" : blas.library) << "\n";
  if (!blas.detail.empty()) out << "  config: " << blas.detail << "\n";
  if (blas.vendor == "reference BLAS") {
    out << "  WARNING: the reference BLAS is about 50x slower. Install libopenblas0-openmp\n"
           "  (apt-get install libopenblas0-openmp) to make OpenBLAS the libblas.so.3 alternative.\n";
  }
  out << "oneDNN (MKL-DNN): " << (at::hasMKLDNN() ? "available" : "not available") << "\n";
  out << "threads: intra-op " << at::get_num_threads() << ", inter-op "
      << at::get_num_interop_threads() << ", hardware " << std::thread::hardware_concurrency()
      << "\n";
  out << "CPU: " << cpu_model() << "\n  features:";
  for (const auto& f : cpu_features()) out << " " << f;
  out << "\n";
  // LibTorch's own build summary (BLAS_INFO, oneDNN version, CPU capability).
  std::istringstream config(torch::show_config());
  std::string line;
  while (std::getline(config, line)) {
    auto trimmed = line.substr(line.find_first_not_of(" -") == std::string::npos
                                   ? line.size()
                                   : line.find_first_not_of(" -"));
    if (trimmed.rfind("CPU capability", 0) == 0 || trimmed.rfind("Intel(R) MKL-DNN", 0) == 0 ||
        trimmed.rfind("Intel(R) oneDNN", 0) == 0 || trimmed.rfind("OpenMP", 0) == 0) {
      out << "LibTorch build: " << trimmed << "\n";
    }
  }
  return out.str();
}

}  // namespace crossgait::util
