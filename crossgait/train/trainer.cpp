#include "crossgait/train/trainer.h"

#include <ATen/CPUGeneratorImpl.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <map>
#include <numeric>
#include <random>
#include <sstream>

#include "crossgait/models/projection_head.h"
#include "crossgait/models/sterling_fusion.h"
#include "crossgait/models/supcon_loss.h"
#include "crossgait/models/triplet_loss.h"
#include "crossgait/models/vicreg_loss.h"
#include "crossgait/train/checkpoint.h"
#include "crossgait/train/embeddings.h"
#include "crossgait/train/mae_figure.h"
#include "crossgait/train/metrics_log.h"
#include "crossgait/train/optimiser.h"
#include "crossgait/util/atomic_file.h"

namespace crossgait::train {

namespace fs = std::filesystem;
namespace nn = torch::nn;

const char* stage_name(Stage stage) {
  switch (stage) {
    case Stage::kMae: return "mae";
    case Stage::kTimeSeries: return "ts";
    case Stage::kFusion: return "fusion";
    case Stage::kRegressor: return "regressor";
  }
  return "?";
}

std::optional<Stage> parse_stage(const std::string& name) {
  for (Stage s : {Stage::kMae, Stage::kTimeSeries, Stage::kFusion, Stage::kRegressor}) {
    if (name == stage_name(s)) return s;
  }
  return std::nullopt;
}

const Method& find_variant(const std::string& name) {
  std::string list;
  for (const auto& m : learned_methods()) {
    if (m.key == name) return m;
    list += (list.empty() ? "" : ", ") + m.key;
  }
  throw TrainingError("unknown variant '" + name + "' (known: " + list + ")");
}

fs::path stage_dir(const fs::path& run, Stage stage, const std::string& variant) {
  if (stage == Stage::kMae || stage == Stage::kTimeSeries || variant == kCrossGait) {
    return run / stage_name(stage);
  }
  return run / "variants" / variant / stage_name(stage);
}

fs::path model_dir(const fs::path& run, const std::string& variant) {
  return variant == kCrossGait ? run / "model" : run / "variants" / variant / "model";
}

namespace {

constexpr size_t kMaxValidationSamples = 512;

// `ranks`: a split smaller than one batch makes one batch of a multiple of the ranks (each takes
// an equal share); batch_size itself is a multiple of them (checked before training).
std::vector<std::vector<SampleRef>> shuffled_batches(std::vector<SampleRef> refs, int batch_size,
                                                     std::mt19937_64& rng, bool flips, int ranks = 1) {
  std::shuffle(refs.begin(), refs.end(), rng);
  if (flips) {
    for (auto& r : refs) r.flip = (rng() & 1) != 0;
  }
  const size_t b = static_cast<size_t>(batch_size);
  std::vector<std::vector<SampleRef>> batches;
  if (refs.size() <= b) {
    refs.resize(refs.size() / static_cast<size_t>(ranks) * static_cast<size_t>(ranks));
    batches.push_back(refs);
    return batches;
  }
  for (size_t at = 0; at + b <= refs.size(); at += b) {  // drop the incomplete last batch
    batches.emplace_back(refs.begin() + static_cast<std::ptrdiff_t>(at),
                         refs.begin() + static_cast<std::ptrdiff_t>(at + b));
  }
  return batches;
}

std::vector<SampleRef> validation_refs(const TrainingData& data) {
  auto refs = data.split(data::Split::kVal);
  if (refs.size() > kMaxValidationSamples) {  // an even spread, deterministic
    std::vector<SampleRef> spread;
    for (size_t k = 0; k < kMaxValidationSamples; ++k) spread.push_back(refs[k * refs.size() / kMaxValidationSamples]);
    refs = spread;
  }
  return refs;
}

// Anchors [begin, end) of a triplet sample drawn for a whole batch (their negatives still index
// the whole batch).
models::TripletSample anchors_of(const models::TripletSample& sample, int64_t begin, int64_t end) {
  models::TripletSample part;
  part.positive_length = sample.positive_length;
  part.anchor_length = sample.anchor_length;
  const auto cut = [&](const std::vector<int64_t>& v) {
    return std::vector<int64_t>(v.begin() + begin, v.begin() + end);
  };
  part.anchor_begin = cut(sample.anchor_begin);
  part.positive_begin = cut(sample.positive_begin);
  for (const auto& k : sample.negative_series) part.negative_series.push_back(cut(k));
  for (const auto& k : sample.negative_begin) part.negative_begin.push_back(cut(k));
  return part;
}

// The module a fusion-stage checkpoint holds: the fusion and, for SupCon, its projection head.
struct FusionStageModelImpl : nn::Module {
  FusionStageModelImpl(std::shared_ptr<models::FusionModule> f, const Config& config) : fusion(std::move(f)) {
    register_module("fusion", fusion);
    if (config.fusion.variant != "sterling") {
      head = register_module("head", models::ProjectionHead(fusion->output_dim(), config.fusion));
    }
  }
  std::shared_ptr<models::FusionModule> fusion;
  models::ProjectionHead head{nullptr};
};

class Trainer {
 public:
  explicit Trainer(const TrainOptions& options)
      : options_(options), config_(with_dataset_channels(options.config, options.data)),
        device_(training_device(options.config)), data_(options.data, config_) {
    config_.fusion.variant = find_variant(options.variant).fusion;
  }

  TrainResult run() {
    torch::set_num_threads(config_.train.threads);
    if (options_.ranks && options_.ranks->world_size > 1) {
      if (device_.is_cuda()) {
        throw TrainingError("train.device is cuda, but data-parallel training on CUDA needs NCCL, which this LibTorch "
                            "(Debian's, CPU only) lacks: train on cpu, or build against a CUDA LibTorch");
      }
      group_ = std::make_unique<DataParallel>(
          *options_.ranks, std::chrono::seconds(static_cast<int64_t>(std::ceil(config_.train.distributed_timeout_s))));
      message("data-parallel rank " + std::to_string(group_->rank()) + " of " + std::to_string(group_->world_size()) +
              " (Gloo): every global batch is split " + std::to_string(group_->world_size()) + " ways");
    }
    if (config_.ts.input_channels != options_.config.ts.input_channels) {
      message("ts.input_channels: " + std::to_string(config_.ts.input_channels) + ", the dataset's channels (the " +
              std::to_string(options_.config.ts.input_channels) +
              " of the config are the paper's 6 IMU + 12 joint efforts; the encoder reads what the data holds, "
              "as it will at run time)");
    }
    check_modalities();
    check_batches_split_over_ranks();
    // Fail before hours of training, not at the last stage.
    if (!skipped(Stage::kRegressor) && (!options_.only_stage || *options_.only_stage == Stage::kRegressor)) {
      data_.gait_labels();
    }
    check_run_folder();
    if (group_) group_->barrier();
    TrainResult result;
    const Stage order[] = {Stage::kMae, Stage::kTimeSeries, Stage::kFusion, Stage::kRegressor};
    for (Stage s : order) {
      if (options_.only_stage && *options_.only_stage != s) continue;
      if (skipped(s)) {
        message("stage " + std::string(stage_name(s)) + ": skipped (" + skip_reason(s) + ")");
        continue;
      }
      result.stages.push_back(run_stage(s));
    }
    if (all_complete()) {
      const auto dir = model_dir(options_.out, options_.variant);
      if (writes()) {
        auto model = assemble_bundle();
        bundle::save_model_bundle(model, dir);
        message("model bundle: " + dir.string());
      }
      result.model = dir;
    }
    if (group_) group_->barrier();  // rank 0 holds the store: it leaves last
    return result;
  }

 private:
  void message(const std::string& text) const {
    if (options_.on_message && writes()) options_.on_message(text);
  }
  void progress(const TrainProgress& p) const {
    if (options_.on_progress && writes()) options_.on_progress(p);
  }
  // Rank 0, or the only process: the one that writes the run folder and reports.
  bool writes() const { return !group_ || group_->rank() == 0; }
  int world() const { return group_ ? group_->world_size() : 1; }

  // This rank's share of a global batch: the rank's contiguous 1/world of it.
  template <class T>
  std::vector<T> share_of(const std::vector<T>& batch, Stage s) const {
    if (!group_) return batch;
    const size_t n = batch.size(), w = static_cast<size_t>(world());
    if (n % w != 0) {
      throw TrainingError("train." + std::string(stage_name(s)) + ": a batch of " + std::to_string(n) +
                          " windows does not split evenly over " + std::to_string(w) +
                          " ranks: make train." + stage_name(s) + ".batch_size a multiple of WORLD_SIZE");
    }
    const size_t b = n / w, r = static_cast<size_t>(group_->rank());
    return std::vector<T>(batch.begin() + static_cast<std::ptrdiff_t>(r * b),
                          batch.begin() + static_cast<std::ptrdiff_t>((r + 1) * b));
  }
  // This rank's share of each global batch of an epoch (the prefetcher's list).
  std::vector<std::vector<SampleRef>> shares_of(const std::vector<std::vector<SampleRef>>& batches, Stage s) const {
    std::vector<std::vector<SampleRef>> shares;
    for (const auto& b : batches) shares.push_back(share_of(b, s));
    return shares;
  }
  // Rows [rank * n, (rank + 1) * n) of a tensor holding a global batch of world * n.
  torch::Tensor rows_of_rank(const torch::Tensor& t) const {
    if (!group_) return t;
    const int64_t n = t.size(0) / world();
    return t.narrow(0, group_->rank() * n, n);
  }
  // loss.backward(), the gradients averaged over the ranks.
  static void backward(const torch::Tensor& loss, DataParallel::GradientAverager* averager) {
    if (averager) {
      averager->backward(loss);
    } else {
      loss.backward();
    }
  }
  std::unique_ptr<DataParallel::GradientAverager> averager_for(nn::Module& model, Stage s) {
    if (!group_) return nullptr;
    auto averager = std::make_unique<DataParallel::GradientAverager>(*group_, model.parameters());
    char text[160];
    std::snprintf(text, sizeof text, "stage %s: %d ranks, %.2f MiB of gradients all-reduced per step", stage_name(s),
                  world(), static_cast<double>(averager->bytes_per_step()) / (1 << 20));
    message(text);
    return averager;
  }
  // Every rank's rows of a batch-coupled quantity (SupCon's, VICReg's), this rank's own rows kept
  // in the graph: the loss over the whole batch, of which backward reaches this rank's share.
  torch::Tensor whole_batch(const torch::Tensor& mine) {
    if (!group_) return mine;
    const auto all = group_->all_gather_rows(mine);
    const int64_t n = mine.size(0), r = group_->rank();
    return torch::cat({all.narrow(0, 0, r * n), mine, all.narrow(0, (r + 1) * n, all.size(0) - (r + 1) * n)}, 0);
  }

  // The channel count is the dataset's (the time-series encoder's input width follows the data).
  static Config with_dataset_channels(Config config, const fs::path& data) {
    try {
      config.ts.input_channels = data::DatasetReader(data).info().channels;
    } catch (const data::DatasetError&) {
      // TrainingData reports the file's problem
    }
    return config;
  }

  // Data-parallel: every rank takes an equal share of each batch, so batch sizes must divide by
  // the ranks (the fusion's class-balanced batches round themselves; see fusion_stage). Refused
  // before any stage runs.
  void check_batches_split_over_ranks() const {
    if (world() <= 1) return;
    for (Stage s : {Stage::kMae, Stage::kTimeSeries, Stage::kRegressor}) {
      const int b = hyper(s).batch_size;
      if (skipped(s) || b % world() == 0) continue;
      const int down = b / world() * world(), up = down + world();
      throw TrainingError("train." + std::string(stage_name(s)) + ".batch_size " + std::to_string(b) +
                          " does not split evenly over " + std::to_string(world()) + " ranks (WORLD_SIZE): set it to " +
                          (down > 0 ? std::to_string(down) + " or " : std::string()) + std::to_string(up) +
                          ", or train on a number of ranks that divides it");
    }
  }

  // A dataset with recordings that have no camera trains only the variants that read no image
  // (then the MAE has nothing to learn); one whose recordings carry no gait trains no regressor.
  void check_modalities() {
    const auto without_images = data_.recordings_without_images();
    const bool images = models::make_fusion(config_)->uses_image();
    if (!without_images.empty() && images) {
      std::string list;
      for (size_t i = 0; i < without_images.size() && i < 5; ++i) list += (i ? ", " : "") + without_images[i];
      if (without_images.size() > 5) list += ", ... (" + std::to_string(without_images.size()) + " in all)";
      throw TrainingError(options_.data.string() + ": variant " + options_.variant + " reads camera images, but " +
                          std::to_string(without_images.size()) + " recording(s) have none: " + list +
                          ": train `--variant no_vision` (time series only), or import without those recordings");
    }
    skip_mae_ = !without_images.empty();
    skip_regressor_ = data_.recordings_without_gait();
  }

  bool skipped(Stage s) const {
    return (s == Stage::kMae && skip_mae_) || (s == Stage::kRegressor && skip_regressor_);
  }
  std::string skip_reason(Stage s) const {
    if (s == Stage::kMae) {
      return "the dataset has recordings without camera images; variant " + options_.variant +
             " reads none, and its bundle's vision encoder stays untrained";
    }
    return "no recording has a gait ('gait: none'): no gait labels to regress; the bundle serves Table I and "
           "the encoders, and the runtime refuses it";
  }

  const StageConfig& hyper(Stage s) const {
    switch (s) {
      case Stage::kMae: return config_.train.mae;
      case Stage::kTimeSeries: return config_.train.ts;
      case Stage::kFusion: return config_.train.fusion;
      case Stage::kRegressor: return config_.train.regressor;
    }
    return config_.train.mae;
  }

  fs::path checkpoint_of(Stage s) const { return stage_dir(options_.out, s, options_.variant) / "checkpoint.pt"; }

  // The run folder's config.yaml: created on the first call; later calls must keep the
  // architecture (else an error and nothing is touched).
  void check_run_folder() {
    fs::create_directories(options_.out);
    const fs::path file = options_.out / "config.yaml";
    if (fs::exists(file)) {
      const Config stored = load_config(file);
      const std::string difference = first_difference(architecture_yaml(stored), architecture_yaml(config_));
      if (!difference.empty()) {
        throw TrainingError(options_.out.string() + " was trained with another architecture (" +
                            difference + "): use a new --out, or --config " + file.string());
      }
    }
    if (!writes()) return;
    Config to_store = config_;
    to_store.fusion.variant = FusionConfig{}.variant;  // variants are chosen with --variant
    save_config(to_store, file);
  }

  bool complete(Stage s) const {
    if (skipped(s)) return true;
    const auto file = checkpoint_of(s);
    if (!fs::exists(file)) return false;
    return completed_epochs(s) >= hyper(s).epochs;
  }

  // Read from the checkpoint once per stage (a paper-size MAE checkpoint is over a gigabyte);
  // loop() updates it with every checkpoint it writes.
  int completed_epochs(Stage s) const {
    if (const auto known = epochs_done_.find(s); known != epochs_done_.end()) return known->second;
    const auto file = checkpoint_of(s);
    int epochs = 0;
    if (fs::exists(file)) {
      torch::serialize::InputArchive archive;
      try {
        archive.load_from(file.string());
        c10::IValue v;
        if (archive.try_read("epoch", v) && v.isInt()) epochs = static_cast<int>(v.toInt());
      } catch (const c10::Error&) {
        return 0;  // unreadable: not cached, loop() reports it when it loads the file
      }
    }
    epochs_done_[s] = epochs;
    return epochs;
  }

  bool all_complete() const {
    for (Stage s : {Stage::kMae, Stage::kTimeSeries, Stage::kFusion, Stage::kRegressor}) {
      if (!complete(s)) return false;
    }
    return true;
  }

  // The finished weights of an earlier stage, frozen.
  void load_frozen(Stage s, nn::Module& model) const {
    const auto file = checkpoint_of(s);
    if (!fs::exists(file) || completed_epochs(s) < hyper(s).epochs) {
      throw TrainingError("stage " + std::string(stage_name(s)) + " is not complete (" +
                          std::to_string(completed_epochs(s)) + " of " + std::to_string(hyper(s).epochs) +
                          " epochs in " + file.string() + "): run `crossgait train` without --stage, or with --stage " +
                          stage_name(s));
    }
    const auto meta = load_stage_checkpoint(file, s, config_, model, nullptr, nullptr);
    if (hyper(s).keep == "best_val" && meta.best_epoch > 0) load_best_weights(best_weights_file(file), model);
    model.to(device_);
    model.eval();
    for (auto& p : model.parameters()) p.set_requires_grad(false);
  }

  bundle::ModelBundle assemble_bundle() const {
    bundle::ModelBundle b = bundle::ModelBundle::with_fresh_modules(config_);
    if (!skipped(Stage::kMae)) load_frozen(Stage::kMae, *b.vision);
    load_frozen(Stage::kTimeSeries, *b.ts);
    FusionStageModelImpl fusion_model(b.fusion, config_);
    load_frozen(Stage::kFusion, fusion_model);
    if (!skipped(Stage::kRegressor)) load_frozen(Stage::kRegressor, *b.regressor);
    b.classes = data_.info().classes;
    b.channel_names = data_.info().channel_names;
    b.mean = data_.mean();
    b.std = data_.std();
    if (!skipped(Stage::kRegressor)) b.labels = data_.gait_labels();  // empty: no regressor
    b.to(torch::kCPU);
    return b;
  }

  // --- the shared epoch loop ----------------------------------------------------------------

  struct StageSpec {
    Stage stage;
    nn::Module* model;
    torch::optim::Optimizer* optimizer;
    int64_t steps_per_epoch;
    // One epoch: calls step(loss, samples) after each optimiser step; begin_step() before.
    std::function<void(std::mt19937_64&, const std::function<void()>&,
                       const std::function<void(double, int64_t)>&)> train_epoch;
    std::function<double()> validate;           // NaN without validation data
    std::function<void(int)> after_epoch;       // optional
    std::function<void()> on_fresh_start;       // optional: before the first epoch of a new stage
  };

  StageResult loop(StageSpec& spec) {
    const Stage s = spec.stage;
    const StageConfig& hp = hyper(s);
    const auto dir = stage_dir(options_.out, s, options_.variant);
    fs::create_directories(dir);
    const auto file = dir / "checkpoint.pt";
    std::mt19937_64 rng(mix(static_cast<uint64_t>(config_.train.seed), static_cast<uint64_t>(s) + 1));
    torch::manual_seed(mix(static_cast<uint64_t>(config_.train.seed), static_cast<uint64_t>(s) + 11));
    StageCheckpoint meta;
    meta.config_yaml = to_yaml(config_);
    if (fs::exists(file)) {
      const auto stored = load_stage_checkpoint(file, s, config_, *spec.model, spec.optimizer, &rng);
      meta.epoch = stored.epoch;
      meta.step = stored.step;
      meta.best_epoch = stored.best_epoch;
      meta.best_val = stored.best_val;
      if (meta.epoch > 0 && meta.epoch < hp.epochs) {
        message("stage " + std::string(stage_name(s)) + ": resuming after epoch " + std::to_string(meta.epoch) +
                " of " + std::to_string(hp.epochs));
      }
    } else if (spec.on_fresh_start) {
      spec.on_fresh_start();
    }
    if (group_) {  // every rank starts from rank 0's weights, as DDP does
      auto tensors = spec.model->parameters();
      for (const auto& b : spec.model->buffers()) tensors.push_back(b);
      group_->broadcast(tensors);
    }
    StageResult result{s, 0, std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::quiet_NaN(), 0};
    if (meta.epoch >= hp.epochs) {
      if (writes() && !fs::exists(file)) save_stage_checkpoint(file, s, meta, *spec.model, *spec.optimizer, rng);  // 0 epochs
      if (group_) group_->barrier();
      epochs_done_[s] = meta.epoch;
      message("stage " + std::string(stage_name(s)) + ": complete (" + std::to_string(meta.epoch) + " epochs" +
              (hp.keep == "best_val" && meta.best_epoch > 0 ? ", keeps epoch " + std::to_string(meta.best_epoch) : "") + ")");
      return result;
    }
    std::optional<MetricsLog> log;  // rank 0's
    if (writes()) log.emplace(dir / "metrics.csv", meta.epoch - 1);
    const double clock_offset = !log || log->kept().empty() ? 0.0 : log->kept().back().seconds;  // resumed
    const auto start = std::chrono::steady_clock::now();
    const auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(); };
    const int64_t steps_total_left = (hp.epochs - meta.epoch) * spec.steps_per_epoch;
    int64_t steps_done_here = 0;
    for (int epoch = meta.epoch; epoch < hp.epochs; ++epoch) {
      spec.model->train();
      double loss_sum = 0;
      int64_t step_in_epoch = 0;
      auto last = std::chrono::steady_clock::now();
      double lr = hp.lr;
      const auto begin_step = [&] {
        lr = learning_rate(hp, meta.step, spec.steps_per_epoch);
        for (auto& g : spec.optimizer->param_groups()) g.options().set_lr(lr);
      };
      // `loss`: this rank's (averaged over the ranks here); `samples`: the global batch's.
      const auto end_step = [&](double loss, int64_t samples) {
        if (group_) {
          loss = group_->average(loss);
          group_->set_activity(std::string(stage_name(s)) + " epoch " + std::to_string(epoch + 1) + " step " +
                               std::to_string(step_in_epoch + 1));
        }
        const auto now = std::chrono::steady_clock::now();
        const double dt = std::max(1e-9, std::chrono::duration<double>(now - last).count());
        last = now;
        ++meta.step;
        ++step_in_epoch;
        ++steps_done_here;
        loss_sum += loss;
        if (log) log->append({epoch, meta.step, "train", loss, lr, static_cast<double>(samples) / dt, clock_offset + elapsed()});
        const double per_step = elapsed() / static_cast<double>(steps_done_here);
        progress({s, "train", epoch, hp.epochs, step_in_epoch, spec.steps_per_epoch, loss,
                  static_cast<double>(samples) / dt, per_step * static_cast<double>(steps_total_left - steps_done_here)});
        if (!std::isfinite(loss)) {
          throw TrainingError("stage " + std::string(stage_name(s)) + ": the loss became " + std::to_string(loss) +
                              " at step " + std::to_string(meta.step) + ": lower " + "train." + stage_name(s) +
                              ".lr (now " + std::to_string(hp.lr) + ")");
        }
        if (++steps_this_call_ == options_.kill_after_steps) std::raise(SIGKILL);
      };
      spec.train_epoch(rng, begin_step, end_step);
      spec.model->eval();
      progress({s, "validate", epoch, hp.epochs, 0, 0, 0, 0, 0});
      // Every rank validates on the whole validation set (the same value on each).
      const double val = spec.validate ? spec.validate() : std::numeric_limits<double>::quiet_NaN();
      if (log) log->append({epoch, meta.step, "val", val, lr, 0, clock_offset + elapsed()});
      if (spec.after_epoch && writes()) spec.after_epoch(epoch);
      if (hp.keep == "best_val" && std::isfinite(val) && (meta.best_epoch == 0 || val < meta.best_val)) {
        meta.best_epoch = epoch + 1;
        meta.best_val = val;
        if (writes()) save_best_weights(best_weights_file(file), *spec.model);  // before the checkpoint that names it
      }
      meta.epoch = epoch + 1;
      if (writes()) save_stage_checkpoint(file, s, meta, *spec.model, *spec.optimizer, rng);
      if (group_) group_->barrier();  // the others read it only once it is complete
      epochs_done_[s] = meta.epoch;
      result.epochs_run++;
      result.final_train_loss = loss_sum / static_cast<double>(std::max<int64_t>(1, step_in_epoch));
      result.final_val_loss = val;
    }
    result.seconds = elapsed();
    result.kept_epoch = meta.epoch;
    std::string kept = "keeps the last epoch";
    if (hp.keep == "best_val") {
      if (meta.best_epoch > 0) {
        result.kept_epoch = meta.best_epoch;
        char text[160];
        std::snprintf(text, sizeof text, "keeps epoch %d of %d (validation loss %.4g, the lowest; train.%s.keep: best_val)",
                      meta.best_epoch, meta.epoch, meta.best_val, stage_name(s));
        kept = text;
      } else {
        kept += " (train." + std::string(stage_name(s)) +
                ".keep is best_val, but the dataset has no validation recordings to choose by: give some recordings "
                "'split: val' in the manifest, or leave split unset so that import assigns them)";
      }
    }
    message("stage " + std::string(stage_name(s)) + ": " + std::to_string(result.epochs_run) + " epochs in " +
            std::to_string(static_cast<int>(result.seconds)) + " s, train loss " +
            std::to_string(result.final_train_loss) + ", validation loss " +
            (std::isfinite(result.final_val_loss) ? std::to_string(result.final_val_loss)
                                                  : std::string("none (no validation recordings)")) +
            "; " + kept);
    return result;
  }

  StageResult run_stage(Stage s) {
    // Initial weights come from the global generator: seed it per stage, so they depend on the
    // seed alone, not on what the process did before.
    torch::manual_seed(mix(static_cast<uint64_t>(config_.train.seed), static_cast<uint64_t>(s) + 21));
    switch (s) {
      case Stage::kMae: return mae_stage();
      case Stage::kTimeSeries: return ts_stage();
      case Stage::kFusion: return fusion_stage();
      case Stage::kRegressor: return regressor_stage();
    }
    throw TrainingError("unknown stage");
  }

  // --- stage 1: MAE -------------------------------------------------------------------------

  StageResult mae_stage() {
    const StageConfig& hp = config_.train.mae;
    models::MaskedAutoencoderViT mae(config_.vision);
    mae->to(device_);
    auto optimizer = make_optimizer(*mae, hp, /*mae_betas=*/true);
    const auto& train_refs = data_.split(data::Split::kTrain);
    const auto val_refs = validation_refs(data_);
    const int64_t L = config_.vision.num_patches();
    const uint64_t seed = static_cast<uint64_t>(config_.train.seed);
    StageSpec spec{Stage::kMae, mae.ptr().get(), optimizer.get(),
                   static_cast<int64_t>(train_refs.size() <= static_cast<size_t>(hp.batch_size)
                                            ? 1 : train_refs.size() / static_cast<size_t>(hp.batch_size)),
                   {}, {}, {}, {}};
    spec.on_fresh_start = [&] {
      if (config_.init.mae_checkpoint.empty()) return;
      const fs::path file = config_.init.mae_checkpoint;
      checkpoint::LoadOptions options;
      options.allow_missing = true;  // the public pre-training checkpoints hold no decoder
      const auto report = checkpoint::load_state_dict(*mae, checkpoint::read_state_dict(file), file.string(), options);
      message("mae: initialised " + std::to_string(report.loaded.size()) + " tensors from " + file.string() +
              (report.missing.empty() ? "" : " (" + std::to_string(report.missing.size()) + " not in the file, e.g. the decoder, start fresh)"));
    };
    const auto averager = averager_for(*mae, Stage::kMae);
    spec.train_epoch = [&](std::mt19937_64& rng, const std::function<void()>& begin,
                           const std::function<void(double, int64_t)>& end) {
      const auto batches = shuffled_batches(train_refs, hp.batch_size, rng, /*flips=*/true, world());
      BatchPrefetcher loader(data_, shares_of(batches, Stage::kMae), {true, false});
      for (const auto& global : batches) {
        Batch b = loader.next()->to(device_);
        begin();
        // The whole batch's masking noise, drawn as one process draws it; this rank's rows of it.
        const auto noise = rows_of_rank(torch::rand({static_cast<int64_t>(global.size()), L})).to(device_);
        auto out = mae->forward(b.images, noise);
        optimizer->zero_grad();
        backward(out.loss, averager.get());
        optimizer->step();
        end(out.loss.item<double>(), static_cast<int64_t>(global.size()));
      }
    };
    spec.validate = [&]() -> double {
      if (val_refs.empty()) return std::numeric_limits<double>::quiet_NaN();
      torch::NoGradGuard no_grad;
      double sum = 0;
      int64_t n = 0;
      auto batches = in_order_batches(val_refs, static_cast<size_t>(hp.batch_size));
      BatchPrefetcher loader(data_, batches, {true, false});
      for (size_t i = 0; i < batches.size(); ++i) {
        Batch b = loader.next()->to(device_);
        const auto noise = sample_noise(batches[i], L, mix(seed, 77)).to(device_);
        sum += mae->forward(b.images, noise).loss.item<double>() * static_cast<double>(b.images.size(0));
        n += b.images.size(0);
      }
      return sum / static_cast<double>(n);
    };
    spec.after_epoch = [&](int) {
      const auto& refs = val_refs.empty() ? train_refs : val_refs;
      std::vector<SampleRef> shown;
      for (size_t k = 0; k < 4 && k < refs.size(); ++k) shown.push_back(refs[k * refs.size() / std::min<size_t>(4, refs.size())]);
      torch::NoGradGuard no_grad;
      Batch b = data_.load(shown, {true, false}).to(device_);
      const auto noise = sample_noise(shown, L, mix(seed, 78)).to(device_);
      auto out = mae->forward(b.images, noise);
      save_mae_reconstructions(b.images.cpu(), out.pred.cpu(), out.mask.cpu(), config_.vision,
                               stage_dir(options_.out, Stage::kMae, options_.variant) / "reconstructions.png");
    };
    return loop(spec);
  }

  // --- stage 2: causal CNN with the triplet loss --------------------------------------------

  StageResult ts_stage() {
    const StageConfig& hp = config_.train.ts;
    models::CausalCnnEncoder encoder(config_.ts);
    encoder->to(device_);
    auto optimizer = make_optimizer(*encoder, hp, false);
    const auto& train_refs = data_.split(data::Split::kTrain);
    const auto val_refs = validation_refs(data_);
    const int64_t T = config_.ts.window;
    StageSpec spec{Stage::kTimeSeries, encoder.ptr().get(), optimizer.get(),
                   static_cast<int64_t>(train_refs.size() <= static_cast<size_t>(hp.batch_size)
                                            ? 1 : train_refs.size() / static_cast<size_t>(hp.batch_size)),
                   {}, {}, {}, {}};
    const auto averager = averager_for(*encoder, Stage::kTimeSeries);
    spec.train_epoch = [&](std::mt19937_64& rng, const std::function<void()>& begin,
                           const std::function<void(double, int64_t)>& end) {
      const auto batches = shuffled_batches(train_refs, hp.batch_size, rng, false, world());
      BatchPrefetcher loader(data_, shares_of(batches, Stage::kTimeSeries), {false, true});
      while (auto batch = loader.next()) {
        Batch b = batch->to(device_);
        begin();
        // Negatives come from the other windows of the whole batch (a random draw of the train
        // split): every rank has the batch's series (small), and computes its own anchors' terms.
        const auto series = group_ ? group_->all_gather_rows(b.series) : b.series;
        const int64_t n = series.size(0), mine = b.series.size(0), first = (group_ ? group_->rank() : 0) * mine;
        const auto sample = models::draw_triplet_sample(n, n, T, config_.ts.triplet_negatives, rng);
        auto loss = models::triplet_loss(encoder, b.series, series, group_ ? anchors_of(sample, first, first + mine) : sample);
        double logged = loss.item<double>();
        if (config_.train.ts_terrain_weight > 0) {
          const auto labels = group_ ? group_->all_gather_rows(b.labels.to(torch::kFloat)).to(torch::kInt64) : b.labels;
          const auto terrain = config_.train.ts_terrain_weight *
                               models::supcon_loss(whole_batch(encoder->forward(b.series)), labels.to(device_),
                                                   config_.fusion.temperature, config_.fusion.base_temperature);
          logged += terrain.item<double>();
          // The whole batch's term on every rank, reaching its own rows: scaled as the fusion's.
          loss = loss + (group_ ? terrain * world() : terrain);
        }
        optimizer->zero_grad();
        backward(loss, averager.get());
        optimizer->step();
        end(logged, n);
      }
    };
    spec.validate = [&]() -> double {
      if (val_refs.size() < 2) return std::numeric_limits<double>::quiet_NaN();
      torch::NoGradGuard no_grad;
      std::mt19937_64 fixed(mix(static_cast<uint64_t>(config_.train.seed), 99));
      double sum = 0;
      int64_t n = 0;
      auto batches = in_order_batches(val_refs, static_cast<size_t>(hp.batch_size));
      BatchPrefetcher loader(data_, batches, {false, true});
      while (auto batch = loader.next()) {
        Batch b = batch->to(device_);
        const int64_t m = b.series.size(0);
        if (m < 2) continue;
        const auto sample = models::draw_triplet_sample(m, m, T, config_.ts.triplet_negatives, fixed);
        sum += models::triplet_loss(encoder, b.series, b.series, sample).item<double>() * static_cast<double>(m);
        n += m;
      }
      return n ? sum / static_cast<double>(n) : std::numeric_limits<double>::quiet_NaN();
    };
    return loop(spec);
  }

  // --- stage 3: fusion with SupCon (or VICReg for STERLING) ----------------------------------

  EncodedInputs encode(Stage for_stage, const std::vector<SampleRef>& refs, const char* split,
                       bool images, bool series) {
    models::MaskedAutoencoderViT vision(config_.vision);
    models::CausalCnnEncoder ts(config_.ts);
    if (images) load_frozen(Stage::kMae, *vision);
    if (series) load_frozen(Stage::kTimeSeries, *ts);
    vision->to(device_);
    ts->to(device_);
    return encode_inputs(vision, ts, images, series, config_, data_, refs,
                         mix(static_cast<uint64_t>(config_.train.seed), 1234), device_,
                         [&](int64_t done, int64_t total) {
                           progress({for_stage, std::string("encode ") + split, 0, hyper(for_stage).epochs, done,
                                     total, 0, 0, 0});
                         });
  }

  StageResult fusion_stage() {
    const StageConfig& hp = config_.train.fusion;
    auto fusion = models::make_fusion(config_);
    FusionStageModelImpl model(fusion, config_);
    model.to(device_);
    auto optimizer = make_optimizer(model, hp, false);
    if (complete(Stage::kFusion)) return loop_without_work(Stage::kFusion, model, *optimizer);
    const bool images = fusion->uses_image(), series = fusion->uses_time_series();
    const auto train_set = encode(Stage::kFusion, data_.split(data::Split::kTrain), "train", images, series);
    const auto val_set = encode(Stage::kFusion, validation_refs(data_), "val", images, series);
    const int64_t n = train_set.labels.size(0);
    const int classes = data_.num_classes();
    const int64_t batch = std::min<int64_t>(hp.batch_size, n);
    StageSpec spec{Stage::kFusion, &model, optimizer.get(), std::max<int64_t>(1, n / batch), {}, {}, {}, {}};
    // Class-balanced batches: each class contributes batch / classes windows, cycling through a
    // shuffled list of its windows.
    std::vector<std::vector<int64_t>> by_class(static_cast<size_t>(classes));
    auto labels = train_set.labels.accessor<int64_t, 1>();
    for (int64_t i = 0; i < n; ++i) by_class[static_cast<size_t>(labels[i])].push_back(i);
    std::vector<size_t> cursor(static_cast<size_t>(classes), 0);
    std::vector<int> present;
    for (int c = 0; c < classes; ++c) {
      if (!by_class[static_cast<size_t>(c)].empty()) present.push_back(c);
    }
    // `y`: the labels of the whole batch; z_ts, z_img: its rows, or with `shared` this rank's rows
    // of it (the others' come from them).
    const auto loss_of = [&](const torch::Tensor& z_ts, const torch::Tensor& z_img, const torch::Tensor& y, bool shared) {
      const auto whole = [&](const torch::Tensor& mine) { return shared ? whole_batch(mine) : mine; };
      if (config_.fusion.variant == "sterling") {
        auto* sterling = dynamic_cast<models::SterlingFusionImpl*>(fusion.get());
        auto [v, p] = sterling->codes(z_ts, z_img);
        return models::vicreg_loss(whole(v), whole(p));
      }
      return models::supcon_loss(whole(model.head->forward(fusion->forward(z_ts, z_img))), y,
                                 config_.fusion.temperature, config_.fusion.base_temperature);
    };
    const auto averager = averager_for(model, Stage::kFusion);
    // Windows of each class per batch: batch / classes, rounded down to a multiple that splits
    // the batch evenly over the ranks (with 5 classes on 2 ranks, 24 of each: 120 windows).
    const int64_t present_n = std::max<int64_t>(1, static_cast<int64_t>(present.size()));
    const int64_t multiple = world() / std::gcd(present_n, static_cast<int64_t>(world()));
    int64_t per_class = std::max<int64_t>(2, batch / present_n) / multiple * multiple;
    while (per_class < 2) per_class += multiple;
    if (per_class * present_n != batch && group_) {
      message("stage fusion: batches of " + std::to_string(per_class) + " windows of each of " +
              std::to_string(present_n) + " classes (" + std::to_string(per_class * present_n) + " for train.fusion.batch_size " +
              std::to_string(hp.batch_size) + "), so that each of the " + std::to_string(world()) + " ranks takes an equal share");
    }
    spec.train_epoch = [&](std::mt19937_64& rng, const std::function<void()>& begin,
                           const std::function<void(double, int64_t)>& end) {
      for (auto& list : by_class) std::shuffle(list.begin(), list.end(), rng);
      std::fill(cursor.begin(), cursor.end(), 0);
      for (int64_t step = 0; step < spec.steps_per_epoch; ++step) {
        std::vector<int64_t> chosen;
        for (int c : present) {
          auto& list = by_class[static_cast<size_t>(c)];
          for (int64_t k = 0; k < per_class; ++k) {
            auto& at = cursor[static_cast<size_t>(c)];
            if (at == list.size()) {
              std::shuffle(list.begin(), list.end(), rng);
              at = 0;
            }
            chosen.push_back(list[at++]);
          }
        }
        const auto index = torch::tensor(chosen, torch::kInt64);
        const auto mine = torch::tensor(share_of(chosen, Stage::kFusion), torch::kInt64);
        begin();
        auto loss = loss_of(on_device(rows_of(train_set.z_ts, mine)), on_device(rows_of(train_set.z_img, mine)),
                            train_set.labels.index_select(0, index).to(device_), group_ != nullptr);
        optimizer->zero_grad();
        // The loss is the whole batch's on every rank, each reaching its own rows: the sum of
        // the ranks' gradients is the batch's, and the averager divides by the world size.
        backward(group_ ? loss * world() : loss, averager.get());
        optimizer->step();
        end(loss.item<double>(), static_cast<int64_t>(chosen.size()));
      }
    };
    spec.validate = [&]() -> double {
      if (!val_set.labels.defined() || val_set.labels.size(0) < 2) return std::numeric_limits<double>::quiet_NaN();
      torch::NoGradGuard no_grad;
      const int64_t m = val_set.labels.size(0);
      double sum = 0;
      int64_t count = 0;
      for (int64_t at = 0; at < m; at += batch) {
        const auto index = torch::arange(at, std::min(m, at + batch), torch::kInt64);
        if (index.size(0) < 2) continue;
        sum += loss_of(on_device(rows_of(val_set.z_ts, index)), on_device(rows_of(val_set.z_img, index)),
                       val_set.labels.index_select(0, index).to(device_), false).item<double>() * static_cast<double>(index.size(0));
        count += index.size(0);
      }
      return count ? sum / static_cast<double>(count) : std::numeric_limits<double>::quiet_NaN();
    };
    return loop(spec);
  }

  // A stage already complete: skip encoding its inputs.
  StageResult loop_without_work(Stage s, nn::Module& model, torch::optim::Optimizer& optimizer) {
    StageSpec spec{s, &model, &optimizer, 1, {}, {}, {}, {}};
    return loop(spec);
  }

  // --- stage 4: the regressor on frozen fused embeddings --------------------------------------

  StageResult regressor_stage() {
    const StageConfig& hp = config_.train.regressor;
    auto fusion = models::make_fusion(config_);
    models::GaitRegressor regressor(fusion->output_dim(), config_.regressor);
    regressor->to(device_);
    auto optimizer = make_optimizer(*regressor, hp, false);
    if (complete(Stage::kRegressor)) return loop_without_work(Stage::kRegressor, *regressor, *optimizer);
    const auto targets_by_class = data_.gait_targets();
    FusionStageModelImpl fusion_model(fusion, config_);
    load_frozen(Stage::kFusion, fusion_model);
    const bool images = fusion->uses_image(), series = fusion->uses_time_series();
    const auto fuse = [&](const EncodedInputs& in) {
      torch::NoGradGuard no_grad;
      std::vector<torch::Tensor> out;
      const int64_t m = in.labels.defined() ? in.labels.size(0) : 0;
      for (int64_t at = 0; at < m; at += kEncodeBatch) {
        const auto index = torch::arange(at, std::min(m, at + kEncodeBatch), torch::kInt64);
        out.push_back(fusion->forward(on_device(rows_of(in.z_ts, index)), on_device(rows_of(in.z_img, index))).cpu());
      }
      return m ? torch::cat(out, 0) : torch::Tensor();
    };
    const auto train_in = encode(Stage::kRegressor, data_.split(data::Split::kTrain), "train", images, series);
    const auto val_in = encode(Stage::kRegressor, validation_refs(data_), "val", images, series);
    const auto z_train = fuse(train_in), z_val = fuse(val_in);
    const auto y_train = targets_by_class.index_select(0, train_in.labels);
    const auto y_val = val_in.labels.defined() ? targets_by_class.index_select(0, val_in.labels) : torch::Tensor();
    const int64_t n = z_train.size(0);
    const int64_t batch = std::min<int64_t>(hp.batch_size, n) / world() * world();  // an equal share per rank
    StageSpec spec{Stage::kRegressor, regressor.ptr().get(), optimizer.get(), std::max<int64_t>(1, n / batch), {}, {}, {}, {}};
    const auto averager = averager_for(*regressor, Stage::kRegressor);
    spec.train_epoch = [&](std::mt19937_64& rng, const std::function<void()>& begin,
                           const std::function<void(double, int64_t)>& end) {
      std::vector<int64_t> order(static_cast<size_t>(n));
      std::iota(order.begin(), order.end(), 0);
      std::shuffle(order.begin(), order.end(), rng);
      for (int64_t step = 0; step < spec.steps_per_epoch; ++step) {
        const auto index = torch::tensor(
            share_of(std::vector<int64_t>(order.begin() + step * batch, order.begin() + (step + 1) * batch), Stage::kRegressor),
            torch::kInt64);
        begin();
        auto loss = torch::mse_loss(regressor->forward(z_train.index_select(0, index).to(device_)),
                                    y_train.index_select(0, index).to(device_));
        optimizer->zero_grad();
        backward(loss, averager.get());
        optimizer->step();
        end(loss.item<double>(), batch);
      }
    };
    spec.validate = [&]() -> double {
      if (!z_val.defined()) return std::numeric_limits<double>::quiet_NaN();
      torch::NoGradGuard no_grad;
      return torch::mse_loss(regressor->forward(z_val.to(device_)), y_val.to(device_)).item<double>();
    };
    return loop(spec);
  }

  // Undefined tensors (a modality the variant ignores) stay undefined.
  torch::Tensor on_device(const torch::Tensor& t) const { return t.defined() ? t.to(device_) : t; }

  const TrainOptions& options_;
  mutable std::map<Stage, int> epochs_done_;  // completed epochs per stage (see completed_epochs)
  Config config_;
  torch::Device device_;
  TrainingData data_;
  bool skip_mae_ = false, skip_regressor_ = false;  // check_modalities()
  int64_t steps_this_call_ = 0;  // optimiser steps over every stage, for kill_after_steps
  std::unique_ptr<DataParallel> group_;  // the data-parallel group, with more than one rank
};

}  // namespace

TrainResult train(const TrainOptions& options) { return Trainer(options).run(); }

}  // namespace crossgait::train
