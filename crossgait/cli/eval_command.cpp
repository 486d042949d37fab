// Evaluation subcommands, the `eval` group: `eval embeddings` (Table I). Each subcommand has its
// own options struct and add_*_command function below; add_eval_commands lists them.
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <iostream>
#include <memory>
#include <vector>

#include "crossgait/cli/common.h"
#include "crossgait/eval/embedding_eval.h"
#include "crossgait/util/heap_reuse.h"

namespace crossgait::cli {

namespace {

// ---- eval embeddings: Table I -----------------------------------------------------------------

struct EmbeddingsOptions {
  std::vector<std::string> models;
  std::string data, out;
  bool write_embeddings = false;
  int seeds = 3;
  int64_t max_windows = 0;
  int threads = 0;
  std::string masking = "both";
  std::string vision_precision = "fp32";
  bool own_image_passes = false;
};

void run_embeddings(const EmbeddingsOptions& o) {
  // The shared passes keep their tokens, so glibc's mmap threshold never grows past them and
  // every large activation after them is mapped and zero-filled anew (util/heap_reuse.h).
  util::keep_freed_memory_in_the_heap();
  eval::EmbeddingEvalOptions options;
  options.data = o.data;
  options.seeds = o.seeds;
  options.max_windows = o.max_windows;
  options.threads = o.threads;
  options.vision_precision = o.vision_precision;
  options.share_image_passes = !o.own_image_passes;
  options.masked = o.masking != "none";
  options.unmasked = o.masking != "paper";
  const bool tty = ::isatty(STDERR_FILENO) != 0;
  auto last = std::chrono::steady_clock::now();
  // On a terminal one line rewritten in place while embedding; in a log only the fit lines.
  options.on_progress = [&](const eval::EmbeddingEvalProgress& p) {
    if (!tty) return;
    const auto now = std::chrono::steady_clock::now();
    if (p.done < p.total && now - last < std::chrono::milliseconds(100)) return;
    last = now;
    if (p.split == "svc") {
      std::fprintf(stderr, "\r\033[K%s %s seed %llu: fitting the SVC (cross-validating C)", p.method.c_str(),
                   p.masked ? "masked" : "unmasked", static_cast<unsigned long long>(p.seed));
      std::fflush(stderr);
      return;
    }
    std::fprintf(stderr, "\r\033[K%s %s seed %llu: embedding %s windows %lld/%lld", p.method.c_str(),
                 p.masked ? "masked" : "unmasked", static_cast<unsigned long long>(p.seed), p.split.c_str(),
                 static_cast<long long>(p.done), static_cast<long long>(p.total));
    std::fflush(stderr);
  };
  options.on_message = [&](const std::string& m) {
    std::fprintf(stderr, "%s%s\n", tty ? "\r\033[K" : "", m.c_str());
    std::fflush(stderr);
  };
  std::vector<std::filesystem::path> models;
  for (const auto& m : o.models) models.push_back(eval::resolve_model_dir(m));
  const std::filesystem::path out =
      o.out.empty() ? models.front().parent_path() / "eval" / "embeddings" : std::filesystem::path(o.out);
  if (o.write_embeddings) options.embeddings_out = out / "embeddings";
  const auto result = eval::evaluate_embeddings_over_trainings(options, models);
  const auto files = eval::write_embedding_report(result, out);
  std::cout << "\n" << eval::format_report(result) << "\nwrote:\n";
  for (const auto& f : files) std::cout << "  " << f.string() << "\n";
}

void add_embeddings_command(CLI::App& eval) {
  auto* cmd = eval.add_subcommand(
      "embeddings", "Table I: classify the terrain from each trained model's fused embeddings with an SVC");
  auto o = std::make_shared<EmbeddingsOptions>();
  cmd->add_option("--model", o->models,
                  "The CROSS-GAiT bundle RUN/model (its run's variants are found beside it); give it once per "
                  "training (runs trained alike with other train.seed values) for Table I over trainings")
      ->required();
  cmd->add_option("--data", o->data, "Dataset (HDF5): the SVC fits the training split, scores the test split")
      ->required();
  cmd->add_option("--seeds", o->seeds, "Repetitions (masking and CV folds), reported as mean ± std")
      ->check(CLI::Range(1, 1000));
  cmd->add_option("--out", o->out, "Output folder (default RUN/eval/embeddings)");
  cmd->add_option("--max-windows", o->max_windows, "At most this many windows per split (quick look; 0: all)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--masking", o->masking, "paper (mask at inference), none, or both")
      ->check(CLI::IsMember({"paper", "none", "both"}));
  cmd->add_option("--vision-precision", o->vision_precision,
                  "Vision encoder arithmetic: fp32 (as trained), or the runtime's bf16 / int8 (their accuracy cost)")
      ->check(CLI::IsMember({"fp32", "bf16", "int8"}));
  cmd->add_option("--threads", o->threads, "LibTorch intra-op threads (default: the model's train.threads)")
      ->check(CLI::Range(1, 256));
  cmd->add_flag("--write-embeddings", o->write_embeddings,
                "Also write every window's embedding (each method and masking) as OUT/embeddings/<method>_<masking>.csv: "
                "recording, terrain, split, end_time_s, z0.. (pandas.read_csv reads it)");
  cmd->add_flag("--own-image-passes", o->own_image_passes,
                "Each variant encodes the images itself instead of sharing the MAE's passes (the same results, "
                "slower: for timing the sharing)");
  cmd->callback([o] { run_embeddings(*o); });
}

}  // namespace

void add_eval_commands(CLI::App& app) {
  auto* eval = app.add_subcommand("eval", "Evaluate trained models: Table I (embeddings), Table II (scenarios)");
  eval->require_subcommand(1);
  add_embeddings_command(*eval);
  add_eval_scenarios_command(*eval);
}

}  // namespace crossgait::cli
