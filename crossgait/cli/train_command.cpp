// Training subcommands: train (the four stages, or one), export (PyTorch-readable weights).
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iostream>
#include <map>
#include <stdexcept>
#include <thread>

#include "crossgait/bundle/model_bundle.h"
#include "crossgait/cli/common.h"
#include "crossgait/config/methods.h"
#include "crossgait/runtime/caching_allocator.h"
#include "crossgait/train/trainer.h"
#include "crossgait/util/heap_reuse.h"
#include "crossgait/util/loopback_port.h"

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

// This process's command line (argv as the kernel has it).
std::vector<std::string> own_command_line() {
  std::ifstream in("/proc/self/cmdline", std::ios::binary);
  std::vector<std::string> args;
  std::string arg;
  while (std::getline(in, arg, '\0')) args.push_back(arg);
  return args;
}

std::vector<pid_t> g_ranks;  // for the signal handler
void forward_signal(int signal) {
  for (pid_t pid : g_ranks) ::kill(pid, signal);
}

// --nproc N: N ranks of this same command on this machine, started as torchrun starts them.
// When one fails, the others stop by themselves (their collectives fail, naming it); those still
// running `grace_s` later are terminated. Returns when all have ended; throws if one failed.
void run_local_ranks(int nproc, double grace_s) {
  std::vector<std::string> args = own_command_line();
  for (size_t i = 0; i < args.size(); ++i) {
    if (args[i] == "--nproc" && i + 1 < args.size()) {
      args.erase(args.begin() + static_cast<std::ptrdiff_t>(i), args.begin() + static_cast<std::ptrdiff_t>(i) + 2);
      break;
    }
    if (args[i].rfind("--nproc=", 0) == 0) {
      args.erase(args.begin() + static_cast<std::ptrdiff_t>(i));
      break;
    }
  }
  const char* port_text = std::getenv("MASTER_PORT");
  std::string port = port_text && *port_text ? port_text : "";
  if (port.empty()) {
    try {
      port = std::to_string(util::free_loopback_port());
    } catch (const std::runtime_error& e) {
      throw std::runtime_error(std::string("--nproc: ") + e.what() + ": set MASTER_PORT to a free port");
    }
  }
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  std::fprintf(stderr, "--nproc %d: ranks 0-%d on 127.0.0.1:%s\n", nproc, nproc - 1, port.c_str());
  std::fflush(stderr);
  std::map<pid_t, int> rank_of;
  for (int r = 0; r < nproc; ++r) {
    const pid_t pid = ::fork();
    if (pid < 0) throw std::runtime_error(std::string("--nproc: fork failed: ") + std::strerror(errno));
    if (pid == 0) {
      ::setenv("RANK", std::to_string(r).c_str(), 1);
      ::setenv("LOCAL_RANK", std::to_string(r).c_str(), 1);
      ::setenv("WORLD_SIZE", std::to_string(nproc).c_str(), 1);
      ::setenv("LOCAL_WORLD_SIZE", std::to_string(nproc).c_str(), 1);
      ::setenv("MASTER_ADDR", "127.0.0.1", 1);
      ::setenv("MASTER_PORT", port.c_str(), 1);
      ::execv("/proc/self/exe", argv.data());
      std::fprintf(stderr, "--nproc: cannot start rank %d: %s\n", r, std::strerror(errno));
      ::_exit(127);
    }
    rank_of[pid] = r;
    g_ranks.push_back(pid);
  }
  std::signal(SIGINT, forward_signal);
  std::signal(SIGTERM, forward_signal);
  int first_failed = -1, first_status = 0;
  auto deadline = std::chrono::steady_clock::time_point::max();
  size_t running = rank_of.size();
  bool terminated = false;
  while (running > 0) {
    int status = 0;
    const pid_t pid = ::waitpid(-1, &status, WNOHANG);
    if (pid > 0 && rank_of.count(pid)) {
      --running;
      const bool ok = WIFEXITED(status) && WEXITSTATUS(status) == 0;
      if (!ok && first_failed < 0) {
        first_failed = rank_of[pid];
        first_status = status;
        deadline = std::chrono::steady_clock::now() + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                                          std::chrono::duration<double>(grace_s));
      }
      continue;
    }
    if (!terminated && std::chrono::steady_clock::now() > deadline) {
      std::fprintf(stderr, "--nproc: %zu rank(s) still running %.0f s after rank %d failed: terminating them\n", running,
                   grace_s, first_failed);
      forward_signal(SIGKILL);
      terminated = true;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  std::signal(SIGINT, SIG_DFL);
  std::signal(SIGTERM, SIG_DFL);
  g_ranks.clear();
  if (first_failed >= 0) {
    const std::string how = WIFEXITED(first_status) ? "exited with status " + std::to_string(WEXITSTATUS(first_status))
                                                    : std::string("was killed by signal ") + std::to_string(WTERMSIG(first_status));
    throw std::runtime_error("--nproc " + std::to_string(nproc) + ": rank " + std::to_string(first_failed) + " " + how +
                             " first (its error is above)");
  }
}

}  // namespace

void add_train_commands(CLI::App& app) {
  auto* train = app.add_subcommand(
      "train", "Train the model: MAE, causal CNN, fusion, regressor (resumes an interrupted run)");
  static ConfigChoice choice;
  static std::string data, out, stage, variant = std::string(kCrossGait);
  static int threads = 0, nproc = 0;
  add_config_options(*train, choice);
  train->add_option("--data", data, "Dataset from `crossgait import` (HDF5)")->required()->check(CLI::ExistingFile);
  train->add_option("--out", out, "Run folder (checkpoints, metrics, model bundle)")->required();
  train->add_option("--stage", stage, "Only this stage")->check(CLI::IsMember({"mae", "ts", "fusion", "regressor"}));
  std::vector<std::string> variant_names;
  for (const auto& m : learned_methods()) variant_names.push_back(m.key);
  train->add_option("--variant", variant, std::string(kCrossGait) + ", or a Table I ablation/baseline")
      ->check(CLI::IsMember(variant_names));
  train->add_option("--threads", threads, "Intra-op threads (overrides train.threads)")->check(CLI::Range(1, 256));
  train->add_option("--nproc", nproc,
                    "Start N data-parallel ranks on this machine (as torchrun --nproc-per-node N; ranks started "
                    "by torchrun or by hand come from RANK, WORLD_SIZE, MASTER_ADDR, MASTER_PORT)")
      ->check(CLI::Range(1, 64));
  train->callback([] {
    train::TrainOptions options;
    options.config = resolve_config(choice);
    if (threads > 0) options.config.train.threads = threads;
    if (nproc > 0) {
      if (std::getenv("WORLD_SIZE")) throw std::runtime_error("--nproc with WORLD_SIZE set: this process is a rank already");
      run_local_ranks(nproc, options.config.train.distributed_timeout_s + 30);
      return;
    }
    // Memory reused from step to step: by default each large activation is mapped and
    // zero-filled anew (util/heap_reuse.h; the caching allocator serves the sizes that repeat).
    util::keep_freed_memory_in_the_heap();
    runtime::install_caching_cpu_allocator();
    options.ranks = train::rank_environment_from_env();
    const bool reports = !options.ranks || options.ranks->rank == 0;
    options.data = data;
    options.out = out;
    options.variant = variant;
    if (!stage.empty()) options.only_stage = train::parse_stage(stage);
    TrainProgressBar bar;
    options.on_progress = [&](const train::TrainProgress& p) { bar(p); };
    options.on_message = [](const std::string& m) { std::fprintf(stderr, "%s\n", m.c_str()); };
    const auto result = train::train(options);
    if (!reports) return;  // rank 0 prints the results
    for (const auto& s : result.stages) {
      std::cout << train::stage_name(s.stage) << ": " << s.epochs_run << " epochs run";
      if (s.epochs_run > 0) {
        std::cout << ", final train loss " << s.final_train_loss << ", validation loss ";
        if (std::isfinite(s.final_val_loss)) {
          std::cout << s.final_val_loss;
        } else {
          std::cout << "none (no validation recordings)";
        }
        std::cout << ", keeps epoch " << s.kept_epoch << ", " << std::lround(s.seconds) << " s";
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
