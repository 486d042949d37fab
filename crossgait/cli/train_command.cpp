// Training subcommands: train (the four stages, or one), export (PyTorch-readable weights).
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>

#include "crossgait/bundle/model_bundle.h"
#include "crossgait/cli/common.h"
#include "crossgait/config/methods.h"
#include "crossgait/train/trainer.h"

namespace crossgait::cli {

namespace {

std::string clock_text(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "--:--";
  const long s = std::lround(seconds);
  char text[32];
  if (s >= 3600) {
    std::snprintf(text, sizeof text, "%ld:%02ld:%02ld", s / 3600, s / 60 % 60, s % 60);
  } else {
    std::snprintf(text, sizeof text, "%02ld:%02ld", s / 60, s % 60);
  }
  return text;
}

// A status line per stage, rewritten in place on a terminal; elsewhere (logs, CI) one line per
// epoch and per encoding pass, so a log file stays short.
class TrainProgressBar {
 public:
  TrainProgressBar() : tty_(::isatty(STDERR_FILENO) != 0) {}

  void operator()(const train::TrainProgress& p) {
    const bool epoch_end = p.phase == "train" && p.step == p.steps;
    const bool encode_end = p.phase.rfind("encode", 0) == 0 && p.step == p.steps;
    if (!tty_ && !epoch_end && !encode_end) return;
    const auto now = std::chrono::steady_clock::now();
    if (tty_ && !epoch_end && now - last_ < std::chrono::milliseconds(100)) return;
    last_ = now;
    const int width = 20;
    const double fraction = p.steps > 0 ? static_cast<double>(p.step) / static_cast<double>(p.steps) : 0;
    const int filled = static_cast<int>(width * fraction);
    const std::string bar = std::string(static_cast<size_t>(filled), '#') + std::string(static_cast<size_t>(width - filled), '.');
    if (p.phase == "train") {
      std::fprintf(stderr, "%s%-9s epoch %d/%d [%s] step %lld/%lld  loss %.4f  %.1f samples/s  ETA %s%s",
                   tty_ ? "\r\033[K" : "", train::stage_name(p.stage), p.epoch + 1, p.epochs, bar.c_str(),
                   static_cast<long long>(p.step), static_cast<long long>(p.steps), p.loss, p.samples_per_s,
                   clock_text(p.eta_s).c_str(), tty_ && !epoch_end ? "" : "\n");
    } else if (p.phase != "validate") {
      std::fprintf(stderr, "%s%-9s %s [%s] %lld/%lld windows%s", tty_ ? "\r\033[K" : "",
                   train::stage_name(p.stage), p.phase.c_str(), bar.c_str(), static_cast<long long>(p.step),
                   static_cast<long long>(p.steps), tty_ && !encode_end ? "" : "\n");
    }
    std::fflush(stderr);
  }

 private:
  bool tty_;
  std::chrono::steady_clock::time_point last_{};
};

}  // namespace

void add_train_commands(CLI::App& app) {
  auto* train = app.add_subcommand(
      "train", "Train the model: MAE, causal CNN, fusion, regressor (resumes an interrupted run)");
  static ConfigChoice choice;
  static std::string data, out, stage, variant = std::string(kCrossGait);
  static int threads = 0;
  add_config_options(*train, choice);
  train->add_option("--data", data, "Dataset from `crossgait import` (HDF5)")->required()->check(CLI::ExistingFile);
  train->add_option("--out", out, "Run folder (checkpoints, metrics, model bundle)")->required();
  train->add_option("--stage", stage, "Only this stage")->check(CLI::IsMember({"mae", "ts", "fusion", "regressor"}));
  std::vector<std::string> variant_names;
  for (const auto& m : learned_methods()) variant_names.push_back(m.key);
  train->add_option("--variant", variant, std::string(kCrossGait) + ", or a Table I ablation/baseline")
      ->check(CLI::IsMember(variant_names));
  train->add_option("--threads", threads, "Intra-op threads (overrides train.threads)")->check(CLI::Range(1, 256));
  train->callback([] {
    train::TrainOptions options;
    options.config = resolve_config(choice);
    if (threads > 0) options.config.train.threads = threads;
    options.data = data;
    options.out = out;
    options.variant = variant;
    if (!stage.empty()) options.only_stage = train::parse_stage(stage);
    TrainProgressBar bar;
    options.on_progress = [&](const train::TrainProgress& p) { bar(p); };
    options.on_message = [](const std::string& m) { std::fprintf(stderr, "%s\n", m.c_str()); };
    const auto result = train::train(options);
    for (const auto& s : result.stages) {
      std::cout << train::stage_name(s.stage) << ": " << s.epochs_run << " epochs run";
      if (s.epochs_run > 0) {
        std::cout << ", final train loss " << s.final_train_loss << ", validation loss " << s.final_val_loss
                  << ", " << std::lround(s.seconds) << " s";
      }
      std::cout << "\n";
    }
    if (result.model) {
      std::cout << "model: " << result.model->string() << "\n";
    } else {
      std::cout << "model: not yet (train the remaining stages)\n";
    }
  });

  auto* exporter = app.add_subcommand("export", "Write a model bundle's weights as one PyTorch file");
  static std::string model, file;
  exporter->add_option("model", model, "Model bundle folder (RUN/model)")->required();
  exporter->add_option("--out", file, "Output .pth (torch.load reads it)")->required();
  exporter->callback([] {
    const auto bundle = bundle::load_model_bundle(model);
    bundle::export_model_bundle(bundle, file);
    std::cout << "wrote " << file << " and " << file << ".yaml\n";
  });
}

}  // namespace crossgait::cli
