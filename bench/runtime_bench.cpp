#include "bench/runtime_bench.h"

#include <opencv2/core.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iomanip>
#include <iterator>
#include <map>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <vector>

#include <unistd.h>

#include "crossgait/data/synchroniser.h"
#include "crossgait/runtime/caching_allocator.h"
#include "crossgait/runtime/engine.h"
#include "crossgait/runtime/vision_inference.h"
#include "crossgait/source_dir.h"

namespace crossgait::runtime {

namespace fs = std::filesystem;

namespace {

// The targets (issue 18, docs/benchmarks.md), for the paper preset.
constexpr double kFreshFrameTargetHz = 100;      // int8 on two threads
constexpr double kPeakRssTargetMib = 400;        // int8
constexpr double kCachedTickP99TargetMs = 1.0;   // every row
constexpr double kSpeedupTarget = 1.5;           // over PyTorch eager and over ONNX Runtime

using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

// Nearest-rank percentile of a sample.
double percentile(std::vector<double> v, double q) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const auto rank = static_cast<size_t>(std::ceil(q / 100.0 * static_cast<double>(v.size())));
  return v[std::clamp<size_t>(rank, 1, v.size()) - 1];
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

double status_mib(const char* key) {  // VmRSS / VmHWM of this process
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind(key, 0) == 0) return std::atof(line.c_str() + std::strlen(key)) / 1024.0;
  }
  return std::nan("");
}

std::vector<std::string> joint_names() {
  std::vector<std::string> names;
  for (int j = 0; j < 12; ++j) names.push_back("joint" + std::to_string(j));
  return names;
}

// A robot's sensors: IMU 200 Hz, joint states 100 Hz (smooth signals), fed up to a time.
struct Sensors {
  double imu_t = 0, joints_t = 0;
  std::vector<std::string> names = joint_names();
  void feed(Engine& engine, double until) {
    for (; imu_t <= until; imu_t += 1.0 / 200) {
      const double t = imu_t;
      engine.on_imu({t, {0.3 * std::sin(5 * t), 0.1 * std::cos(t), 9.81 + std::sin(11 * t)},
                     {0.2 * std::cos(3 * t), 0.0, 0.05}});
    }
    for (; joints_t <= until; joints_t += 1.0 / 100) {
      data::JointStateSample s{joints_t, names, {}};
      for (int j = 0; j < 12; ++j) s.effort.push_back(5 * std::sin(2 * joints_t + j) + j);
      engine.on_joints(s);
    }
  }
};

RuntimeFigures median_of(const std::vector<RuntimeFigures>& runs) {
  auto m = [&](double RuntimeFigures::*field) {
    std::vector<double> v;
    for (const auto& r : runs) v.push_back(r.*field);
    return median(v);
  };
  RuntimeFigures f;
  for (auto field : {&RuntimeFigures::cached_p50, &RuntimeFigures::cached_p99, &RuntimeFigures::cached_max,
                     &RuntimeFigures::fresh_p50, &RuntimeFigures::fresh_p99, &RuntimeFigures::fresh_max,
                     &RuntimeFigures::vision_p50}) {
    f.*field = m(field);
  }
  return f;
}

const std::pair<const char*, double RuntimeFigures::*> kKeys[] = {
    {"cached_p50", &RuntimeFigures::cached_p50}, {"cached_p99", &RuntimeFigures::cached_p99},
    {"cached_max", &RuntimeFigures::cached_max}, {"fresh_p50", &RuntimeFigures::fresh_p50},
    {"fresh_p99", &RuntimeFigures::fresh_p99},   {"fresh_max", &RuntimeFigures::fresh_max},
    {"vision_p50", &RuntimeFigures::vision_p50}, {"rss_mib", &RuntimeFigures::rss_mib},
    {"peak_rss_mib", &RuntimeFigures::peak_rss_mib},
};
// The C++ side's alone (the PyTorch side prints none of them).
const std::pair<const char*, double RuntimeFigures::*> kFloorKeys[] = {
    {"floor_ms", &RuntimeFigures::floor_ms},
    {"gemm_peak_gops", &RuntimeFigures::gemm_peak_gops},
    {"weight_floor_ms", &RuntimeFigures::weight_floor_ms},
    {"read_gbs", &RuntimeFigures::read_gbs},
    {"stage_linear_ms", &RuntimeFigures::stage_linear_ms},
    {"stage_attention_ms", &RuntimeFigures::stage_attention_ms},
    {"stage_layer_norm_ms", &RuntimeFigures::stage_layer_norm_ms},
    {"stage_total_ms", &RuntimeFigures::stage_total_ms},
};

std::string quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

// Runs a command and parses its "key value" lines; nullopt (and why, in `error`) on failure.
std::optional<std::map<std::string, double>> run_key_values(const std::string& command, std::string& error) {
  FILE* pipe = popen(command.c_str(), "r");
  if (!pipe) {
    error = "cannot start: " + command;
    return std::nullopt;
  }
  std::string text;
  char buffer[4096];
  while (size_t n = std::fread(buffer, 1, sizeof buffer, pipe)) text.append(buffer, n);
  const int status = pclose(pipe);
  if (status != 0) {
    error = "exit status " + std::to_string(status) + " from: " + command;
    return std::nullopt;
  }
  std::map<std::string, double> values;
  std::istringstream in(text);
  std::string key;
  double value;
  while (in >> key >> value) values[key] = value;
  return values;
}

// False (and which, in `error`) if a key is missing from a command's values.
bool has_keys(const std::map<std::string, double>& values, const std::vector<std::string>& keys,
              const std::string& command, std::string& error) {
  for (const auto& key : keys) {
    if (!values.count(key)) {
      error = "no " + key + " in the output of: " + command;
      return false;
    }
  }
  return true;
}

std::optional<RuntimeFigures> run_side(const std::string& command, std::string& error) {
  auto values = run_key_values(command, error);
  std::vector<std::string> required;
  for (const auto& key : kKeys) required.push_back(key.first);
  if (!values || !has_keys(*values, required, command, error)) return std::nullopt;
  RuntimeFigures f;
  for (const auto& [name, field] : kKeys) f.*field = values->at(name);
  for (const auto& [name, field] : kFloorKeys) {
    if (values->count(name)) f.*field = values->at(name);
  }
  return f;
}

// ONNX Runtime's side of one row (bench/ort/run_ort.mjs): the encoder alone.
struct OrtFigures {
  double vision_p50 = 0, min_token_cosine = 0, max_abs_error = 0, peak_rss_mib = 0;
};

std::optional<OrtFigures> run_ort_side(const std::string& command, std::string& error) {
  auto values = run_key_values(command, error);
  if (!values || !has_keys(*values, {"vision_p50", "min_token_cosine", "max_abs_error", "peak_rss_mib"}, command, error)) {
    return std::nullopt;
  }
  return OrtFigures{values->at("vision_p50"), values->at("min_token_cosine"), values->at("max_abs_error"),
                    values->at("peak_rss_mib")};
}

// The installed onnxruntime-node's version, from its package.json; "" if none.
std::string ort_version(const fs::path& ort_dir) {
  std::ifstream in(ort_dir / "node_modules" / "onnxruntime-node" / "package.json");
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const auto key = text.find("\"version\"");
  if (key == std::string::npos) return "";
  const auto open = text.find('"', text.find(':', key) + 1), close = text.find('"', open + 1);
  return open == std::string::npos || close == std::string::npos ? "" : text.substr(open + 1, close - open - 1);
}

std::string load_average() {
  std::ifstream in("/proc/loadavg");
  double a = 0, b = 0, c = 0;
  in >> a >> b >> c;
  std::ostringstream s;
  s << std::fixed << std::setprecision(2) << a << " " << b << " " << c;
  return s.str();
}

}  // namespace

void write_bench_bundle(const Config& config, const fs::path& dir) {
  torch::manual_seed(0);
  auto bundle = bundle::ModelBundle::with_fresh_modules(config);
  bundle.classes = {"a", "b"};
  bundle.channel_names = data::channel_names(joint_names());
  bundle.mean.assign(static_cast<size_t>(config.ts.input_channels), 0.0f);
  bundle.mean[2] = 9.81f;
  bundle.std.assign(static_cast<size_t>(config.ts.input_channels), 2.0f);
  bundle.labels = {{"a", {0.03, 0.05}}, {"b", {0.21, 0.17}}};
  bundle::save_model_bundle(bundle, dir);
}

RuntimeFigures measure_engine(const fs::path& model_dir, int threads, const std::string& precision, int ticks,
                              int fresh_ticks, int repeats) {
  // As the node loads it: the vision encoder's weights read and packed one tensor at a time.
  auto bundle = bundle::load_model_bundle(model_dir, bundle::BundleParts::kRuntime);
  bundle.config.runtime.vision_precision = precision;
  bundle.config.runtime.threads = threads;
  bundle.config.runtime.camera_timeout_s = 1e6;  // the cached frame stays valid however long the run takes
  const Config c = bundle.config;
  Engine engine(std::move(bundle), {.vision_thread = false, .caching_allocator = true});
  if (!engine.bundle().fusion->uses_image()) throw std::invalid_argument("bench runtime: the fusion uses no image");

  // Camera frames as a robot's camera sends them (640 x 480 RGB), all different.
  std::vector<cv::Mat> frames(8);
  cv::RNG rng(1);
  for (auto& f : frames) {
    f.create(480, 640, CV_8UC3);
    rng.fill(f, cv::RNG::UNIFORM, 0, 256);
  }
  Sensors sensors;
  double t = c.ts.window / c.ts.sample_rate_hz + 0.5;
  size_t frame_index = 0;
  sensors.feed(engine, t);
  engine.on_camera({t, frames[frame_index++ % frames.size()]});
  engine.encode_pending_frame();
  const double period = 1.0 / c.runtime.control_rate_hz;
  auto cached_tick = [&] {
    t += period;
    sensors.feed(engine, t);
    const auto start = Clock::now();
    const auto out = engine.tick(t);
    const double ms = ms_since(start);
    if (out.health != Health::kNominal) throw std::runtime_error("bench runtime: a tick did not run the model");
    return ms;
  };
  auto fresh_tick = [&](double& vision_ms) {
    t += period;
    sensors.feed(engine, t);
    const auto start = Clock::now();
    engine.on_camera({t, frames[frame_index++ % frames.size()]});
    engine.encode_pending_frame();
    vision_ms = ms_since(start);
    const auto out = engine.tick(t);
    const double ms = ms_since(start);
    if (out.health != Health::kNominal || out.image_age_s != 0) {
      throw std::runtime_error("bench runtime: a fresh-frame tick did not use its frame");
    }
    return ms;
  };
  // Warm-up: LibTorch's first calls, oneDNN's kernels, the allocator's cache.
  double vision_ms = 0;
  for (int k = 0; k < 50; ++k) cached_tick();
  for (int k = 0; k < 3; ++k) fresh_tick(vision_ms);
  std::vector<RuntimeFigures> runs;
  for (int r = 0; r < repeats; ++r) {
    std::vector<double> cached, fresh, vision;
    const auto before = caching_cpu_allocator_stats();
    for (int k = 0; k < ticks; ++k) cached.push_back(cached_tick());
    const auto after = caching_cpu_allocator_stats();
    // Tensor storage per cached tick: asked of the allocator, and new from the system.
    std::fprintf(stderr, "storage per tick: %.1f allocations, %.2f from the system; %.1f MiB cached\n",
                 static_cast<double>(after.allocations - before.allocations) / ticks,
                 static_cast<double>(after.system_allocations - before.system_allocations) / ticks,
                 static_cast<double>(after.cached_bytes) / (1 << 20));
    for (int k = 0; k < fresh_ticks; ++k) {
      fresh.push_back(fresh_tick(vision_ms));
      vision.push_back(vision_ms);
    }
    RuntimeFigures f;
    f.cached_p50 = percentile(cached, 50);
    f.cached_p99 = percentile(cached, 99);
    f.cached_max = percentile(cached, 100);
    f.fresh_p50 = percentile(fresh, 50);
    f.fresh_p99 = percentile(fresh, 99);
    f.fresh_max = percentile(fresh, 100);
    f.vision_p50 = percentile(vision, 50);
    runs.push_back(f);
  }
  auto figures = median_of(runs);
  figures.rss_mib = status_mib("VmRSS:");
  figures.peak_rss_mib = status_mib("VmHWM:");
  // The encoder's profile, on frames of its own so that its clock reads stay out of the figures.
  EncoderStageTimes stages;
  engine.vision_encoder()->time_stages(&stages);
  for (int k = 0; k < fresh_ticks; ++k) fresh_tick(vision_ms);
  engine.vision_encoder()->time_stages(nullptr);
  const double timed = static_cast<double>(std::max<int64_t>(stages.frames, 1));
  figures.stage_linear_ms = stages.linear_ms / timed;
  figures.stage_attention_ms = stages.attention_ms / timed;
  figures.stage_layer_norm_ms = stages.layer_norm_ms / timed;
  figures.stage_total_ms = stages.total_ms / timed;
  figures.gemm_peak_gops = gemm_peak_gops(precision, threads);
  figures.floor_ms = encoder_matmul_gop(c.vision) / figures.gemm_peak_gops * 1e3;
  figures.read_gbs = memory_read_gbs(threads);
  figures.weight_floor_ms = encoder_weight_bytes(c.vision, precision) / (figures.read_gbs * 1e6);
  return figures;
}

void print_figures(const RuntimeFigures& figures, std::ostream& out) {
  for (const auto& [name, field] : kKeys) out << name << " " << figures.*field << "\n";
  if (figures.gemm_peak_gops > 0) {
    for (const auto& [name, field] : kFloorKeys) out << name << " " << figures.*field << "\n";
  }
}

namespace {

// The encoder's matmul weights: the patch embedding's, and one block's (qkv, proj, fc1, fc2).
struct EncoderWeights {
  double patch_embed = 0, per_block = 0;
};
EncoderWeights encoder_weights(const VisionConfig& v) {
  const double d = v.embed_dim;
  return {3.0 * v.patch_size * v.patch_size * d, d * d * (3 + 1 + 2 * v.mlp_ratio)};
}

}  // namespace

double encoder_weight_bytes(const VisionConfig& v, const std::string& precision) {
  const auto w = encoder_weights(v);
  return (w.patch_embed + v.depth * w.per_block) * (precision == "int8" ? 1 : precision == "bf16" ? 2 : 4);
}

double memory_read_gbs(int threads) {
  at::set_num_threads(threads);
  const auto buffer = torch::ones({int64_t{128} << 20});  // 512 MiB of floats, every page touched
  buffer.sum().item<float>();
  std::vector<double> ms;
  for (int i = 0; i < 7; ++i) {
    const auto start = Clock::now();
    buffer.sum().item<float>();
    ms.push_back(ms_since(start));
  }
  return static_cast<double>(buffer.numel()) * 4 / (median(ms) * 1e6);
}

namespace {

double kept_tokens(const VisionConfig& v) {
  return static_cast<double>(models::kept_count(v.num_patches(), v.mask_at_inference == "none" ? 0.0 : v.mask_ratio));
}

}  // namespace

double encoder_linear_gop(const VisionConfig& v) {
  const auto w = encoder_weights(v);
  const double kept = kept_tokens(v);
  return (2 * kept * w.patch_embed + v.depth * 2 * (kept + 1) * w.per_block) / 1e9;
}

double encoder_matmul_gop(const VisionConfig& v) {
  const double tokens = kept_tokens(v) + 1;
  const double attention = 2 * 2 * tokens * tokens * v.embed_dim;  // q k^T and a v
  return encoder_linear_gop(v) + v.depth * attention / 1e9;
}

double gemm_peak_gops(const std::string& precision, int threads) {
  at::set_num_threads(threads);
  const int64_t m = 1024, k = 768, n = 3072;
  torch::manual_seed(0);
  const PreparedLinear linear(torch::randn({n, k}) * 0.02, torch::zeros({n}), parse_vision_precision(precision));
  const auto x = torch::randn({m, k});
  for (int i = 0; i < 3; ++i) linear(x);
  std::vector<double> ms;
  for (int i = 0; i < 15; ++i) {
    const auto start = Clock::now();
    linear(x);
    ms.push_back(ms_since(start));
  }
  return 2.0 * m * k * n / (median(ms) * 1e6);
}

fs::path find_runtime_bench_script() {
  std::vector<fs::path> candidates;
  if (const char* dir = std::getenv("CROSSGAIT_SOURCE_DIR")) candidates.push_back(fs::path(dir) / "bench");
  candidates.push_back(fs::path(CROSSGAIT_SOURCE_TREE) / "bench");
  std::error_code ec;
  const auto exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) candidates.push_back(exe.parent_path().parent_path() / "share" / "crossgait");
  for (const auto& dir : candidates) {
    if (fs::exists(dir / "runtime_bench.py")) return dir / "runtime_bench.py";
  }
  return {};
}

bool run_runtime_bench(const Config& config, const RuntimeBenchOptions& o, const std::string& self_exe,
                       std::ostream& out) {
  const auto script = o.script.empty() ? find_runtime_bench_script() : o.script;
  if ((o.python || o.ort) && (script.empty() || !fs::exists(script))) {
    throw std::invalid_argument("bench runtime: bench/runtime_bench.py not found: pass --script PATH, set "
                                "CROSSGAIT_SOURCE_DIR to the source tree, or use --no-python --no-ort");
  }
  const auto is_ort_precision = [](const std::string& p) { return p == "fp32" || p == "int8"; };
  const bool ort = o.ort && std::any_of(o.precisions.begin(), o.precisions.end(), is_ort_precision);
  const fs::path ort_dir = o.ort_dir.empty() ? script.parent_path() / "ort" : o.ort_dir;
  const std::string version = ort ? ort_version(ort_dir) : "";
  if (ort && version.empty()) {
    throw std::invalid_argument("bench runtime: ONNX Runtime is not installed in " + ort_dir.string() +
                                ": run `npm ci --prefix " + ort_dir.string() +
                                "` (onnxruntime-node from its lock file, install scripts off), or pass --no-ort");
  }
  const auto dir = fs::temp_directory_path() / ("crossgait_bench_runtime_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  struct RemoveDir {
    fs::path dir;
    ~RemoveDir() {
      std::error_code ec;
      fs::remove_all(dir, ec);
    }
  } remove_dir{dir};
  const auto config_file = dir / "config.yaml";
  save_config(config, config_file);
  // The C++ side loads a bundle of fresh weights as the node would (its peak memory included).
  const auto model_dir = dir / "model";
  write_bench_bundle(config, model_dir);
  const auto common = " --ticks " + std::to_string(o.ticks) + " --fresh-ticks " + std::to_string(o.fresh_ticks) +
                      " --repeats " + std::to_string(o.repeats);
  out << "# crossgait bench runtime, preset " << o.preset_name << ": " << o.ticks << " cached-vision ticks and "
      << o.fresh_ticks << " fresh-frame ticks per repetition, median of " << o.repeats << " repetitions\n"
      << "# each configuration in its own process (C++, then PyTorch eager" << (ort ? ", then ONNX Runtime" : "")
      << "); load average at start " << load_average() << "\n";
  if (ort) {
    // The PyTorch side's encoder, its weights included, exported once for every row.
    out << "# ONNX Runtime " << version << " (onnxruntime-node, CPU): the encoder of the PyTorch side exported "
           "by bench/ort/export_encoder.py, int8 as ORT's dynamic quantisation; its time is the encoder and the "
           "K/V projection alone (no crop or normalisation)\n";
    std::string error;
    const auto export_dir = dir / "ort";
    if (!run_key_values(quote(o.python_exe) + " " + quote((ort_dir / "export_encoder.py").string()) + " --config " +
                            quote(config_file.string()) + " --out " + quote(export_dir.string()) + " 2>&1",
                        error)) {
      throw std::runtime_error("bench runtime: exporting the encoder to ONNX failed (it needs python3-torch and "
                               "python3-onnx): " + error);
    }
  }
  out << std::fixed;
  struct Row {
    int threads;
    std::string precision;
    std::optional<RuntimeFigures> cpp, py;
    std::optional<OrtFigures> ort;
    // ORT's fresh-frame tick: its encoder plus what the engine's tick adds to its own encoder.
    double ort_fresh_p50() const { return ort->vision_p50 + (cpp->fresh_p50 - cpp->vision_p50); }
  };
  std::vector<Row> rows;
  for (int threads : o.threads) {
    for (const auto& precision : o.precisions) {
      Row row{threads, precision, {}, {}, {}};
      const auto args = " --threads " + std::to_string(threads) + " --precision " + precision + common;
      std::string error;
      row.cpp = run_side(quote(self_exe) + " bench runtime --measure-one --model " + quote(model_dir.string()) + args,
                         error);
      if (!row.cpp) out << "# C++ " << threads << " thread(s) " << precision << ": failed: " << error << "\n";
      if (o.python) {
        row.py = run_side(quote(o.python_exe) + " " + quote(script.string()) + " --config " +
                              quote(config_file.string()) + args,
                          error);
        if (!row.py) out << "# PyTorch " << threads << " thread(s) " << precision << ": failed: " << error << "\n";
      }
      if (ort && is_ort_precision(precision)) {
        row.ort = run_ort_side("cd " + quote(ort_dir.string()) + " && " + quote(o.node_exe) + " run_ort.mjs " +
                                   quote((dir / "ort").string()) + " " + precision + " " + std::to_string(threads) +
                                   " " + std::to_string(o.fresh_ticks) + " " + std::to_string(o.repeats),
                               error);
        if (!row.ort) out << "# ONNX Runtime " << threads << " thread(s) " << precision << ": failed: " << error << "\n";
      }
      const std::string load = load_average();
      const bool with_ort = row.ort && row.cpp;
      auto line = [&](const char* what, double RuntimeFigures::*field, int digits, std::optional<double> ort_value = {}) {
        out << "  " << std::left << std::setw(28) << what << std::right;
        auto cell = [&](const std::optional<RuntimeFigures>& f) {
          if (f) {
            out << std::setw(12) << std::setprecision(digits) << (*f).*field;
          } else {
            out << std::setw(12) << "-";
          }
        };
        cell(row.cpp);
        cell(row.py);
        if (row.cpp && row.py) {
          out << std::setw(12) << std::setprecision(2) << (*row.py).*field / (*row.cpp).*field;
        } else {
          out << std::setw(12) << "-";
        }
        if (with_ort) {
          if (ort_value) {
            out << std::setw(12) << std::setprecision(digits) << *ort_value << std::setw(12) << std::setprecision(2)
                << *ort_value / (*row.cpp).*field;
          } else {
            out << std::setw(12) << "-" << std::setw(12) << "-";
          }
        }
        out << "\n";
      };
      out << "\n" << threads << " thread" << (threads == 1 ? "" : "s") << ", vision " << precision
          << "  (load average after: " << load << ")\n"
          << "  " << std::left << std::setw(28) << "" << std::right << std::setw(12) << "C++" << std::setw(12)
          << "PyTorch" << std::setw(12) << "PyTorch/C++";
      if (with_ort) out << std::setw(12) << "ORT" << std::setw(12) << "ORT/C++";
      out << "\n";
      line("tick, cached vision p50 ms", &RuntimeFigures::cached_p50, 3);
      line("                    p99 ms", &RuntimeFigures::cached_p99, 3);
      line("                    max ms", &RuntimeFigures::cached_max, 3);
      line("fresh frame each tick p50 ms", &RuntimeFigures::fresh_p50, 2,
           with_ort ? std::optional<double>(row.ort_fresh_p50()) : std::nullopt);
      line("                    p99 ms", &RuntimeFigures::fresh_p99, 2);
      line("                    max ms", &RuntimeFigures::fresh_max, 2);
      line("vision encoder p50 ms", &RuntimeFigures::vision_p50, 2,
           with_ort ? std::optional<double>(row.ort->vision_p50) : std::nullopt);
      line("RSS MiB", &RuntimeFigures::rss_mib, 0);
      line("peak RSS MiB", &RuntimeFigures::peak_rss_mib, 0,
           with_ort ? std::optional<double>(row.ort->peak_rss_mib) : std::nullopt);
      if (row.cpp) {
        out << "  " << std::left << std::setw(28) << "fresh frame rate Hz (1/p50)" << std::right << std::setw(12)
            << std::setprecision(1) << 1000.0 / row.cpp->fresh_p50;
        if (row.py) out << std::setw(12) << 1000.0 / row.py->fresh_p50;
        out << "\n";
      }
      if (row.cpp && row.cpp->gemm_peak_gops > 0) {
        // Neither bound can be beaten by any engine on this machine: the larger is the floor.
        const double floor = std::max(row.cpp->floor_ms, row.cpp->weight_floor_ms);
        out << "  compute floor: " << std::setprecision(2) << encoder_matmul_gop(config.vision)
            << " GOP of matmuls at the " << std::setprecision(0) << row.cpp->gemm_peak_gops
            << " GOP/s a large matmul reaches here = " << std::setprecision(2) << row.cpp->floor_ms << " ms\n"
            << "  weight floor: " << std::setprecision(0) << encoder_weight_bytes(config.vision, precision) / (1 << 20)
            << " MiB of weights read per frame at the " << std::setprecision(1) << row.cpp->read_gbs
            << " GB/s a 512 MiB read reaches here = " << std::setprecision(2) << row.cpp->weight_floor_ms << " ms\n"
            << "  the encoder takes " << row.cpp->vision_p50 / floor << "x the larger floor";
        if (row.ort) out << "; the most any engine can be faster than ONNX Runtime here: " << row.ort->vision_p50 / floor << "x";
        out << "\n";
        const auto& f = *row.cpp;
        const double linear_gops = encoder_linear_gop(config.vision) * 1e3 / f.stage_linear_ms;
        out << "  encoder stages per frame (mean ms): Linears " << std::setprecision(2) << f.stage_linear_ms << " ("
            << std::setprecision(0) << linear_gops << " GOP/s, " << std::setprecision(2)
            << f.gemm_peak_gops / linear_gops << "x the large matmul's time), attention " << std::setprecision(2)
            << f.stage_attention_ms << ", layer norms " << f.stage_layer_norm_ms << ", the rest "
            << f.stage_total_ms - f.stage_linear_ms - f.stage_attention_ms - f.stage_layer_norm_ms << " of "
            << f.stage_total_ms << "\n";
        if (row.ort) {
          // The floor with the rest of the encoder as measured: 50-row matmuls at a large one's rate.
          const double linear_floor_ms = encoder_linear_gop(config.vision) * 1e3 / f.gemm_peak_gops;
          const double rest_ms = std::max(0.0, f.vision_p50 - f.stage_linear_ms);
          const double at_floor_ms = linear_floor_ms + rest_ms;
          out << "  with its Linears at the large matmul's rate and the rest as measured the encoder would take "
              << at_floor_ms << " ms: ONNX Runtime over that " << row.ort->vision_p50 / at_floor_ms
              << "x; " << std::setprecision(1) << kSpeedupTarget << std::setprecision(2)
              << "x ONNX Runtime needs the Linears at "
              << (row.ort->vision_p50 / kSpeedupTarget - rest_ms) / linear_floor_ms << "x the large matmul's time\n";
        }
      }
      if (row.ort) {
        out << "  ONNX Runtime against PyTorch fp32 on the same input: lowest token cosine " << std::setprecision(6)
            << row.ort->min_token_cosine << ", largest |error| " << std::setprecision(2) << std::scientific
            << row.ort->max_abs_error << std::fixed << "\n";
      }
      out.flush();
      rows.push_back(row);
    }
  }

  // Targets (docs/benchmarks.md, for the paper preset).
  out << "\nTargets" << (o.preset_name == "paper" ? "" : " (set for the paper preset; shown for reference)") << ":\n";
  bool all = true;
  auto verdict = [&](bool met) {
    all = all && met;
    return met ? "met" : "NOT met";
  };
  for (const auto& r : rows) {
    if (r.cpp && r.threads == 2 && r.precision == "int8") {
      const double hz = 1000.0 / r.cpp->fresh_p50;
      out << "  fresh frame every tick >= " << std::setprecision(0) << kFreshFrameTargetHz
          << " Hz at int8 on 2 threads: " << std::setprecision(1) << hz << " Hz: " << verdict(hz >= kFreshFrameTargetHz)
          << "\n";
    }
    if (r.cpp && r.precision == "int8") {
      out << "  " << r.threads << " thread(s) int8 peak RSS <= " << std::setprecision(0) << kPeakRssTargetMib
          << " MiB: " << r.cpp->peak_rss_mib << " MiB: " << verdict(r.cpp->peak_rss_mib <= kPeakRssTargetMib) << "\n";
    }
  }
  for (const auto& r : rows) {
    if (!r.cpp) continue;
    out << "  " << r.threads << " thread(s) " << std::left << std::setw(5) << r.precision << std::right
        << " cached tick p99 <= " << std::setprecision(0) << kCachedTickP99TargetMs << " ms: " << std::setprecision(3)
        << r.cpp->cached_p99 << " ms " << verdict(r.cpp->cached_p99 <= kCachedTickP99TargetMs);
    if (r.py) {
      const double cached = r.py->cached_p50 / r.cpp->cached_p50, fresh = r.py->fresh_p50 / r.cpp->fresh_p50;
      out << "; >= " << std::setprecision(1) << kSpeedupTarget << "x PyTorch eager: cached " << std::setprecision(2)
          << cached << "x " << verdict(cached >= kSpeedupTarget) << ", fresh frame " << fresh << "x "
          << verdict(fresh >= kSpeedupTarget);
    }
    if (r.ort) {
      const double vision = r.ort->vision_p50 / r.cpp->vision_p50, fresh = r.ort_fresh_p50() / r.cpp->fresh_p50;
      out << "; >= " << std::setprecision(1) << kSpeedupTarget << "x ONNX Runtime: encoder " << std::setprecision(2)
          << vision << "x " << verdict(vision >= kSpeedupTarget) << ", fresh frame " << fresh << "x "
          << verdict(fresh >= kSpeedupTarget);
    }
    out << "\n";
  }
  out << "# load average at end " << load_average() << "\n";
  return all;
}

}  // namespace crossgait::runtime
