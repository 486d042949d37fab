// crossgait bench runtime: the engine's latency, C++ against PyTorch eager and ONNX Runtime
// (bench/runtime_bench.h).
#include <filesystem>
#include <iostream>
#include <memory>

#include "crossgait/cli/common.h"
#include "bench/runtime_bench.h"

namespace crossgait::cli {

void add_bench_commands(CLI::App& app) {
  auto* bench = app.add_subcommand("bench", "Benchmarks");
  bench->require_subcommand(1);
  auto* runtime = bench->add_subcommand(
      "runtime",
      "Latency per control tick (cached vision, fresh frame each tick), vision encoder latency and memory, "
      "for each thread count and vision precision, beside the same pipeline in PyTorch eager and the encoder in "
      "ONNX Runtime");
  auto choice = std::make_shared<ConfigChoice>();
  auto options = std::make_shared<runtime::RuntimeBenchOptions>();
  auto measure_one = std::make_shared<bool>(false);
  auto no_python = std::make_shared<bool>(false);
  add_config_options(*runtime, *choice);
  runtime->add_option("--threads", options->threads, "Intra-op thread counts, comma-separated")
      ->delimiter(',')
      ->check(CLI::Range(1, 256))
      ->capture_default_str();
  runtime->add_option("--precision", options->precisions, "Vision precisions, comma-separated (fp32, bf16, int8)")
      ->delimiter(',')
      ->check(CLI::IsMember({"fp32", "bf16", "int8"}))
      ->capture_default_str();
  runtime->add_option("--ticks", options->ticks, "Ticks with cached vision per repetition")
      ->check(CLI::Range(10, 1000000))
      ->capture_default_str();
  runtime->add_option("--fresh-ticks", options->fresh_ticks, "Ticks with a fresh frame per repetition")
      ->check(CLI::Range(3, 1000000))
      ->capture_default_str();
  runtime->add_option("--repeats", options->repeats, "Repetitions (figures are their median)")
      ->check(CLI::Range(1, 1000))
      ->capture_default_str();
  runtime->add_option("--python", options->python_exe, "Python with PyTorch for the eager side")->capture_default_str();
  runtime->add_option("--script", options->script, "bench/runtime_bench.py (default: found beside the sources)");
  runtime->add_flag("--no-python", *no_python, "Leave out PyTorch eager");
  auto no_ort = std::make_shared<bool>(false);
  runtime->add_flag("--no-ort", *no_ort, "Leave out ONNX Runtime (bench/ort, installed by npm ci --prefix bench/ort)");
  runtime->add_option("--node", options->node_exe, "Node.js for the ONNX Runtime side")->capture_default_str();
  runtime->add_flag("--measure-one", *measure_one,
                    "Internal: measure the first thread count and precision in this process on --model and print key "
                    "value lines");
  auto model = std::make_shared<std::string>();
  runtime->add_option("--model", *model, "Internal, with --measure-one: the model bundle to load");
  runtime->callback([choice, options, measure_one, no_python, no_ort, model] {
    if (*measure_one) {
      if (model->empty()) throw std::invalid_argument("bench runtime --measure-one needs --model DIR");
      print_figures(runtime::measure_engine(*model, options->threads.at(0), options->precisions.at(0), options->ticks,
                                            options->fresh_ticks, options->repeats),
                    std::cout);
      return;
    }
    const auto config = resolve_config(*choice);
    options->python = !*no_python;
    options->ort = !*no_ort;
    options->preset_name = choice->config_file.empty() ? choice->preset : choice->config_file;
    std::error_code ec;
    const auto self = std::filesystem::read_symlink("/proc/self/exe", ec);
    if (ec) throw std::runtime_error("bench runtime: cannot find this program's path (/proc/self/exe)");
    runtime::run_runtime_bench(config, *options, self.string(), std::cout);
  });
}

}  // namespace crossgait::cli
