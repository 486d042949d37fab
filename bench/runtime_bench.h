// `crossgait bench runtime`: the engine's latency per control tick, C++ against the same
// pipeline in PyTorch eager (bench/runtime_bench.py, run by /usr/bin/python3 in the same run)
// and its vision encoder against ONNX Runtime (bench/ort), for each thread count and vision
// precision. See docs/benchmarks.md.
#pragma once

#include <filesystem>
#include <iosfwd>
#include <string>
#include <vector>

#include "crossgait/config/config.h"

namespace crossgait::runtime {

struct RuntimeBenchOptions {
  std::string preset_name = "paper";  // for the report and the targets (they are the paper's)
  std::vector<int> threads = {1, 2};
  std::vector<std::string> precisions = {"fp32", "bf16", "int8"};
  int ticks = 500;        // ticks with cached vision, per repetition
  int fresh_ticks = 40;   // ticks with a fresh frame each, per repetition
  int repeats = 3;        // repetitions; every figure is the median over them
  bool python = true;     // also run the PyTorch eager pipeline
  std::string python_exe = "/usr/bin/python3";
  std::filesystem::path script;  // bench/runtime_bench.py
  // ONNX Runtime (bench/ort: onnxruntime-node from npm, installed by `npm ci --prefix bench/ort`)
  // on the PyTorch side's encoder exported to ONNX, at fp32 and int8.
  bool ort = true;
  std::string node_exe = "node";
  std::filesystem::path ort_dir;  // default: bench/ort beside the script
};

// One side's figures for one (threads, precision), in milliseconds and MiB; each the median
// over the repetitions of that repetition's percentile.
struct RuntimeFigures {
  double cached_p50 = 0, cached_p99 = 0, cached_max = 0;  // tick with cached vision
  double fresh_p50 = 0, fresh_p99 = 0, fresh_max = 0;     // frame in, encode, tick
  double vision_p50 = 0;                                  // frame in and encode only
  double rss_mib = 0, peak_rss_mib = 0;                   // the measuring process's
  // C++ only: the encoder's compute floor, its matmul operations at the rate a large matmul of
  // the same precision reaches on the same threads (gemm_peak_gops).
  double floor_ms = 0, gemm_peak_gops = 0;
  // C++ only: the weights' floor, the encoder's weights (which do not fit in the cache) read
  // once per frame at the rate a 512 MiB read reaches on the same threads (read_gbs).
  double weight_floor_ms = 0, read_gbs = 0;
  // C++ only: the encoder's stages per frame (VisionEncoder::time_stages), over frames timed apart
  // from the figures above; stage_total_ms is the forward from the patches, the rest is glue.
  double stage_linear_ms = 0, stage_attention_ms = 0, stage_layer_norm_ms = 0, stage_total_ms = 0;
};

// The vision encoder's matmul operations per frame (multiply and add counted apart): the patch
// embedding, every block's four Linears and its two attention products, on 1 + kept tokens.
double encoder_matmul_gop(const VisionConfig& vision);
// Of those, the Linears' alone (the patch embedding and every block's four).
double encoder_linear_gop(const VisionConfig& vision);
// The rate (GOP/s) a large matmul (1024 x 768 x 3072, the MLP's shape at 1024 tokens) reaches
// through the encoder's own oneDNN path at a precision and thread count: the practical peak.
double gemm_peak_gops(const std::string& precision, int threads);
// The encoder's matmul weights in bytes at a precision (fp32 4, bf16 2, int8 1 per weight).
double encoder_weight_bytes(const VisionConfig& vision, const std::string& precision);
// GB/s of a sum over a 512 MiB buffer on `threads`: the memory's read bandwidth here.
double memory_read_gbs(int threads);

// A model bundle of fresh weights (seed 0) for `config`, as the benchmark's engine loads it.
void write_bench_bundle(const Config& config, const std::filesystem::path& dir);
// Measures the engine in this process on the bundle in `model_dir`, loaded as the node loads it
// (the vision encoder run on the calling thread right before the tick, so that a fresh frame's
// whole cost is in the tick).
RuntimeFigures measure_engine(const std::filesystem::path& model_dir, int threads, const std::string& precision,
                              int ticks, int fresh_ticks, int repeats);
// "key value" lines, as bench/runtime_bench.py prints them.
void print_figures(const RuntimeFigures& figures, std::ostream& out);

// The whole benchmark: each (threads, precision) measured in a child process of its own
// (`self_exe bench runtime --measure-one`, so that memory is per configuration), then the PyTorch
// side in another, alternating; prints the report. Returns false if a target was missed.
bool run_runtime_bench(const Config& config, const RuntimeBenchOptions& options, const std::string& self_exe,
                       std::ostream& out);

// Where bench/runtime_bench.py is: $CROSSGAIT_SOURCE_DIR/bench, the source tree this binary was
// built from, or <prefix>/share/crossgait beside an installed binary; empty if none has it.
std::filesystem::path find_runtime_bench_script();

}  // namespace crossgait::runtime
