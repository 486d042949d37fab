#include "crossgait/train/checkpoint.h"

#include <ATen/CPUGeneratorImpl.h>
#include <unistd.h>

#include <mutex>
#include <sstream>

#include "crossgait/train/training_data.h"
#include "crossgait/util/atomic_file.h"

namespace crossgait::train {

namespace fs = std::filesystem;
namespace nn = torch::nn;

std::string architecture_yaml(Config c) {
  c.train = TrainConfig{};
  c.init = InitConfig{};
  c.window = WindowConfig{};
  c.cost = CostConfig{};
  c.runtime = RuntimeConfig{};
  c.fusion.variant = FusionConfig{}.variant;  // variants share a run folder
  return to_yaml(c);
}

std::string first_difference(const std::string& a, const std::string& b) {
  std::istringstream x(a), y(b);
  std::string lx, ly;
  while (true) {
    const bool gx = static_cast<bool>(std::getline(x, lx)), gy = static_cast<bool>(std::getline(y, ly));
    if (!gx && !gy) return "";
    if (lx != ly || gx != gy) return "'" + lx + "' became '" + ly + "'";
  }
}

void save_stage_checkpoint(const fs::path& file, Stage stage, const StageCheckpoint& meta, nn::Module& model,
                     torch::optim::Optimizer& optimizer, const std::mt19937_64& rng) {
  torch::serialize::OutputArchive archive;
  archive.write("format", c10::IValue(std::string("crossgait-checkpoint")));
  archive.write("format_version", c10::IValue(int64_t{kCheckpointFormatVersion}));
  archive.write("stage", c10::IValue(std::string(stage_name(stage))));
  archive.write("epoch", c10::IValue(int64_t{meta.epoch}));
  archive.write("step", c10::IValue(meta.step));
  archive.write("config", c10::IValue(meta.config_yaml));
  archive.write("best_epoch", c10::IValue(int64_t{meta.best_epoch}));
  archive.write("best_val", c10::IValue(meta.best_val));
  std::ostringstream rng_text;
  rng_text << rng;
  archive.write("sampling_rng", c10::IValue(rng_text.str()));
  {
    auto generator = at::detail::getDefaultCPUGenerator();
    std::lock_guard<std::mutex> lock(generator.mutex());
    archive.write("torch_rng", generator.get_state());
  }
  torch::serialize::OutputArchive model_archive, optimizer_archive;
  model.save(model_archive);
  optimizer.save(optimizer_archive);
  archive.write("model", model_archive);
  archive.write("optimizer", optimizer_archive);
  const fs::path tmp = file.string() + ".tmp-" + std::to_string(::getpid());
  try {
    archive.save_to(tmp.string());
    util::commit_file(tmp, file);  // synced, then renamed: a crash leaves the previous epoch's checkpoint
  } catch (const std::exception& e) {
    std::error_code ignored;
    fs::remove(tmp, ignored);
    throw TrainingError(file.string() + ": cannot write the checkpoint (" + e.what() +
                        "); the previous one is kept, and re-running resumes from it once there is room");
  }
}

fs::path best_weights_file(const fs::path& checkpoint) { return checkpoint.parent_path() / "best.pt"; }

void save_best_weights(const fs::path& file, nn::Module& model) {
  torch::serialize::OutputArchive archive, model_archive;
  archive.write("format", c10::IValue(std::string("crossgait-best-weights")));
  archive.write("format_version", c10::IValue(int64_t{kCheckpointFormatVersion}));
  model.save(model_archive);
  archive.write("model", model_archive);
  const fs::path tmp = file.string() + ".tmp-" + std::to_string(::getpid());
  try {
    archive.save_to(tmp.string());
    util::commit_file(tmp, file);
  } catch (const std::exception& e) {
    std::error_code ignored;
    fs::remove(tmp, ignored);
    throw TrainingError(file.string() + ": cannot write the best epoch's weights (" + e.what() +
                        "); re-running resumes from the last checkpoint once there is room");
  }
}

void load_best_weights(const fs::path& file, nn::Module& model) {
  const std::string fix = ": delete it and its checkpoint.pt to retrain the stage, or use another --out";
  try {
    torch::serialize::InputArchive archive, model_archive;
    archive.load_from(file.string());
    c10::IValue format;
    if (!archive.try_read("format", format) || !format.isString() || format.toStringRef() != "crossgait-best-weights") {
      throw TrainingError(file.string() + ": not the best epoch's weights of a crossgait stage" + fix);
    }
    archive.read("model", model_archive);
    model.load(model_archive);
  } catch (const c10::Error& e) {
    throw TrainingError(file.string() + ": unreadable best-epoch weights (" +
                        std::string(e.what_without_backtrace()).substr(0, 200) + ")" + fix);
  }
}

namespace {

std::string read_string(torch::serialize::InputArchive& archive, const char* key, const fs::path& file) {
  c10::IValue v;
  if (!archive.try_read(key, v) || !v.isString()) {
    throw TrainingError(file.string() + ": not a crossgait checkpoint (no '" + key + "')");
  }
  return v.toStringRef();
}

int64_t read_int(torch::serialize::InputArchive& archive, const char* key, const fs::path& file) {
  c10::IValue v;
  if (!archive.try_read(key, v) || !v.isInt()) {
    throw TrainingError(file.string() + ": not a crossgait checkpoint (no '" + key + "')");
  }
  return v.toInt();
}

}  // namespace

StageCheckpoint load_stage_checkpoint(const fs::path& file, Stage stage, const Config& config, nn::Module& model,
                           torch::optim::Optimizer* optimizer, std::mt19937_64* rng) {
  torch::serialize::InputArchive archive;
  const std::string fix = ": delete it to retrain stage " + std::string(stage_name(stage)) +
                          " from scratch, or use another --out";
  try {
    archive.load_from(file.string());
  } catch (const c10::Error& e) {
    throw TrainingError(file.string() + ": unreadable checkpoint (truncated or corrupt: " +
                        std::string(e.what_without_backtrace()).substr(0, 200) + ")" + fix);
  }
  StageCheckpoint meta;
  if (read_string(archive, "format", file) != "crossgait-checkpoint") {
    throw TrainingError(file.string() + ": not a crossgait checkpoint" + fix);
  }
  const int64_t version = read_int(archive, "format_version", file);
  if (version != kCheckpointFormatVersion) {
    throw TrainingError(file.string() + ": checkpoint format version " + std::to_string(version) +
                        ", this crossgait reads " + std::to_string(kCheckpointFormatVersion) + fix);
  }
  const std::string stored_stage = read_string(archive, "stage", file);
  if (stored_stage != stage_name(stage)) {
    throw TrainingError(file.string() + ": a checkpoint of stage '" + stored_stage + "', not '" +
                        stage_name(stage) + "'" + fix);
  }
  meta.epoch = static_cast<int>(read_int(archive, "epoch", file));
  meta.step = read_int(archive, "step", file);
  meta.config_yaml = read_string(archive, "config", file);
  c10::IValue best;  // absent in checkpoints written before stages kept their best epoch
  if (archive.try_read("best_epoch", best) && best.isInt()) meta.best_epoch = static_cast<int>(best.toInt());
  if (archive.try_read("best_val", best) && best.isDouble()) meta.best_val = best.toDouble();
  const std::string difference =
      first_difference(architecture_yaml(parse_config(meta.config_yaml, file.string())),
                       architecture_yaml(config));
  if (!difference.empty()) {
    throw TrainingError(file.string() + ": the config changes the architecture this checkpoint was "
                        "trained with (" + difference + "): use a new --out, or the run's config.yaml");
  }
  try {
    torch::serialize::InputArchive model_archive;
    archive.read("model", model_archive);
    model.load(model_archive);
    if (optimizer) {
      torch::serialize::InputArchive optimizer_archive;
      archive.read("optimizer", optimizer_archive);
      optimizer->load(optimizer_archive);
    }
    if (rng) {
      std::istringstream text(read_string(archive, "sampling_rng", file));
      text >> *rng;
      torch::Tensor state;
      archive.read("torch_rng", state);
      auto generator = at::detail::getDefaultCPUGenerator();
      std::lock_guard<std::mutex> lock(generator.mutex());
      generator.set_state(state);
    }
  } catch (const c10::Error& e) {
    throw TrainingError(file.string() + ": checkpoint does not fit the model (" +
                        std::string(e.what_without_backtrace()).substr(0, 300) + ")" + fix);
  }
  return meta;
}

}  // namespace crossgait::train
