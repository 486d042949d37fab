// Training on a small generated dataset: every stage learns, the run resumes bit-exactly after
// kill -9, the bundle it writes loads, and bad runs fail clearly without touching files.
#include "crossgait/train/trainer.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <fstream>
#include <limits>
#include <map>

#include "crossgait/data/dataset.h"
#include "crossgait/checkpoint/state_dict_io.h"
#include "crossgait/testing/test_support.h"
#include "crossgait/models/vit_mae.h"
#include "crossgait/testing/full_disk.h"
#include "crossgait/train/embeddings.h"
#include "crossgait/train/metrics_log.h"
#include "crossgait/testing/test_fixture.h"

namespace crossgait::train {
namespace {

namespace fs = std::filesystem;

using testing::kTinyTerrains;
using testing::tiny_config;

void write_dataset(const fs::path& file) { testing::write_tiny_dataset(file); }

// Mean training loss of the first and the last epoch in a stage's metrics.csv.
std::pair<double, double> first_and_last_epoch_loss(const fs::path& csv) {
  const auto rows = read_metrics(csv);
  int last_epoch = 0;
  for (const auto& r : rows) last_epoch = std::max(last_epoch, r.epoch);
  double first = 0, last = 0;
  int nf = 0, nl = 0;
  for (const auto& r : rows) {
    if (r.split != "train") continue;
    if (r.epoch == 0) first += r.loss, ++nf;
    if (r.epoch == last_epoch) last += r.loss, ++nl;
  }
  return {first / std::max(1, nf), last / std::max(1, nl)};
}

bool same_weights(const checkpoint::StateDict& a, const checkpoint::StateDict& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i) {
    if (a[i].first != b[i].first || !torch::equal(a[i].second, b[i].second)) {
      ADD_FAILURE() << "differs: " << a[i].first;
      return false;
    }
  }
  return true;
}

class TrainedRun : public ::testing::Test {
 protected:
  // The tiny config on the suite's dataset, written to `out`.
  static TrainOptions tiny_options(const fs::path& out) {
    TrainOptions options;
    options.config = tiny_config();
    options.data = *dir_ / "data.h5";
    options.out = out;
    return options;
  }

  static void SetUpTestSuite() {
    dir_ = new fs::path(testing::make_temp_dir("train"));
    write_dataset(*dir_ / "data.h5");
    result_ = new TrainResult(train(tiny_options(*dir_ / "run")));
  }
  static void TearDownTestSuite() {
    delete result_;
    delete dir_;
  }
  static fs::path* dir_;
  static TrainResult* result_;
};
fs::path* TrainedRun::dir_ = nullptr;
TrainResult* TrainedRun::result_ = nullptr;

TEST_F(TrainedRun, EveryStageLowersItsLoss) {
  ASSERT_EQ(result_->stages.size(), 4u);
  for (const char* stage : {"mae", "ts", "fusion", "regressor"}) {
    const auto [first, last] = first_and_last_epoch_loss(*dir_ / "run" / stage / "metrics.csv");
    EXPECT_LT(last, first) << stage;
    EXPECT_TRUE(fs::exists(*dir_ / "run" / stage / "checkpoint.pt")) << stage;
  }
  EXPECT_TRUE(fs::exists(*dir_ / "run" / "mae" / "reconstructions.png"));
  ASSERT_TRUE(result_->model.has_value());
  EXPECT_TRUE(fs::exists(*result_->model / "weights.pth"));
}

TEST_F(TrainedRun, FusedEmbeddingsSeparateTheTerrainsAndTheRegressorFitsTheLabels) {
  auto bundle = bundle::load_model_bundle(*dir_ / "run" / "model");
  EXPECT_EQ(bundle.classes, kTinyTerrains);
  EXPECT_NEAR(bundle.labels.at("rough").step_height, 0.21, 1e-12);
  TrainingData data(*dir_ / "data.h5", bundle.config);
  const auto& train_refs = data.split(data::Split::kTrain);
  const auto& test_refs = data.split(data::Split::kTest);
  const auto z_train = fused_embeddings(bundle, data, train_refs, 5);
  const auto z_test = fused_embeddings(bundle, data, test_refs, 5);
  // Nearest class centroid (from the training split) on the test recordings: chance is 1/3.
  std::vector<torch::Tensor> centroids;
  for (int c = 0; c < 3; ++c) {
    std::vector<int64_t> rows;
    for (size_t i = 0; i < train_refs.size(); ++i) if (train_refs[i].cls == c) rows.push_back(static_cast<int64_t>(i));
    centroids.push_back(z_train.index_select(0, torch::tensor(rows)).mean(0));
  }
  const auto distances = torch::cdist(z_test, torch::stack(centroids));
  const auto predicted = distances.argmin(1);
  int correct = 0;
  for (size_t i = 0; i < test_refs.size(); ++i) correct += predicted[static_cast<int64_t>(i)].item<int64_t>() == test_refs[i].cls;
  const double accuracy = static_cast<double>(correct) / static_cast<double>(test_refs.size());
  EXPECT_GT(accuracy, 0.8) << correct << " of " << test_refs.size();

  // The regressor against the labels: far better than predicting the mean label.
  torch::NoGradGuard no_grad;
  const auto predicted_gait = bundle.regressor->forward(z_test);
  const auto targets = data.gait_targets();
  std::vector<int64_t> classes;
  for (const auto& r : test_refs) classes.push_back(r.cls);
  const auto truth = targets.index_select(0, torch::tensor(classes));
  const double mse = torch::mse_loss(predicted_gait, truth).item<double>();
  const double baseline = torch::mse_loss(truth.mean(0, true).expand_as(truth), truth).item<double>();
  EXPECT_LT(mse, 0.2 * baseline) << "mse " << mse << ", predicting the mean " << baseline;
}

// The supervised stages hand on their epoch of lowest validation loss (train.<stage>.keep:
// best_val): the kept epoch is metrics.csv's lowest val row, and its weights are those of the same
// training stopped after that many epochs (the fusion's learning rate is constant, so the first k
// epochs of a longer run are that run).
TEST_F(TrainedRun, TheFusionStageKeepsItsEpochOfLowestValidationLoss) {
  const auto& fusion = result_->stages.at(2);
  ASSERT_EQ(fusion.stage, Stage::kFusion);
  const auto rows = read_metrics(*dir_ / "run" / "fusion" / "metrics.csv");
  int best_epoch = 0;
  double best = std::numeric_limits<double>::infinity();
  for (const auto& r : rows) {
    if (r.split == "val" && r.loss < best) best = r.loss, best_epoch = r.epoch + 1;
  }
  ASSERT_GT(best_epoch, 0);
  EXPECT_EQ(fusion.kept_epoch, best_epoch);
  EXPECT_TRUE(fs::exists(*dir_ / "run" / "fusion" / "best.pt"));

  // The same run stopped after the kept epoch, keeping its last: the same fusion weights (and so
  // the same regressor after it).
  const auto shorter = *dir_ / "fusion_stopped_at_best";
  fs::create_directories(shorter);
  for (const char* part : {"config.yaml", "mae", "ts"}) {
    fs::copy(*dir_ / "run" / part, shorter / part, fs::copy_options::recursive);
  }
  TrainOptions options = tiny_options(shorter);
  options.config.train.fusion.epochs = best_epoch;
  options.config.train.fusion.keep = "last";
  ASSERT_TRUE(train(options).model.has_value());
  const auto a = bundle::load_model_bundle(*dir_ / "run" / "model").state_dict();
  const auto b = bundle::load_model_bundle(shorter / "model").state_dict();
  EXPECT_TRUE(same_weights(a, b));
}

TEST_F(TrainedRun, ResumesAfterKillMinusNineToTheSameWeights) {
  const auto run = *dir_ / "killed";
  TrainOptions options = tiny_options(run);
  // A child process trains and is killed with SIGKILL (no destructors, no exit handlers) at
  // step 13: 9 MAE steps per epoch, so inside the second epoch.
  std::fflush(nullptr);
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    auto killed = options;
    killed.kill_after_steps = 13;
    try {
      train(killed);
    } catch (...) {
      // an error ends the child with an exit, which the parent reports as not killed
    }
    ::_exit(1);
  }
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL) << "child status " << status;
  ASSERT_TRUE(fs::exists(run / "mae" / "checkpoint.pt"));
  EXPECT_FALSE(fs::exists(run / "model"));
  const auto rows_before = read_metrics(run / "mae" / "metrics.csv");
  EXPECT_EQ(rows_before.size(), 13u + 1u);  // 9 + 1 val rows of epoch 0, then 4 steps of epoch 1
  std::string messages;
  options.on_message = [&](const std::string& m) { messages += m + "\n"; };
  ASSERT_TRUE(train(options).model.has_value());
  EXPECT_NE(messages.find("resuming after epoch 1 of 2"), std::string::npos) << messages;
  const auto rows_after = read_metrics(run / "mae" / "metrics.csv");
  EXPECT_EQ(rows_after.size(), 2u * (9 + 1));  // the interrupted epoch's rows were replaced
  const auto a = bundle::load_model_bundle(run / "model").state_dict();
  const auto b = bundle::load_model_bundle(*dir_ / "run" / "model").state_dict();
  EXPECT_TRUE(same_weights(a, b));
}

// Training while the disk fills up: training stops with an error naming the file it could not
// write (no crash, nothing half-written left), and re-running once there is room finishes the
// run with the same weights as the run that never saw a full disk.
TEST_F(TrainedRun, AFullDiskStopsTrainingCleanlyAndAReRunFinishes) {
  const auto run = *dir_ / "full_disk";
  TrainOptions options = tiny_options(run);
  std::fflush(nullptr);
  const std::string error = testing::with_full_disk(48 << 10, [&] { train(options); });
  EXPECT_NE(error.find(run.string()), std::string::npos) << error;
  EXPECT_EQ(error.find("signal"), std::string::npos) << error;
  for (const auto& e : fs::recursive_directory_iterator(run)) {
    EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << "left behind: " << e.path();
  }
  ASSERT_TRUE(train(options).model.has_value());
  const auto a = bundle::load_model_bundle(run / "model").state_dict();
  const auto b = bundle::load_model_bundle(*dir_ / "run" / "model").state_dict();
  EXPECT_TRUE(same_weights(a, b));
}

TEST_F(TrainedRun, AnArchitectureChangeOrACorruptCheckpointIsAClearErrorAndTouchesNothing) {
  const auto run = *dir_ / "run";
  const auto config_before = testing::read_text(run / "config.yaml");
  TrainOptions options;
  options.config = tiny_config();
  options.config.ts.out_dim = 24;
  options.data = *dir_ / "data.h5";
  options.out = run;
  try {
    train(options);
    ADD_FAILURE() << "no error";
  } catch (const TrainingError& e) {
    EXPECT_NE(std::string(e.what()).find("another architecture"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("out_dim"), std::string::npos) << e.what();
  }
  EXPECT_EQ(testing::read_text(run / "config.yaml"), config_before);

  // A truncated checkpoint in a copy of the run.
  const auto copy = *dir_ / "corrupt";
  fs::copy(run, copy, fs::copy_options::recursive | fs::copy_options::overwrite_existing);
  const auto ckpt = copy / "ts" / "checkpoint.pt";
  const auto bytes = testing::read_text(ckpt);
  std::ofstream(ckpt, std::ios::binary | std::ios::trunc).write(bytes.data(), static_cast<std::streamsize>(bytes.size() / 2));
  options.config = tiny_config();
  options.config.train.ts.epochs = 4;  // one more epoch: the checkpoint must be read
  options.out = copy;
  options.only_stage = Stage::kTimeSeries;
  try {
    train(options);
    ADD_FAILURE() << "no error";
  } catch (const TrainingError& e) {
    EXPECT_NE(std::string(e.what()).find(ckpt.string() + ": unreadable checkpoint"), std::string::npos) << e.what();
  }
  EXPECT_EQ(fs::file_size(ckpt), bytes.size() / 2);  // left as it was, for the user to look at
}

TEST_F(TrainedRun, EveryVariantTrainsIntoItsOwnFolderAndSharesTheEncoders) {
  const std::map<std::string, std::string> fusion_of = {
      {"no_vision", "ts_only"}, {"no_proprio", "image_only"}, {"mlp", "mlp"}, {"sterling", "sterling"}};
  for (const auto& [name, fusion] : fusion_of) {
    TrainOptions options;
    options.config = tiny_config();
    options.data = *dir_ / "data.h5";
    options.out = *dir_ / "run";
    options.variant = name;
    const auto result = train(options);
    ASSERT_EQ(result.stages.size(), 4u);
    EXPECT_EQ(result.stages[0].epochs_run, 0) << name;  // the MAE and CNN of the run are reused
    EXPECT_EQ(result.stages[1].epochs_run, 0) << name;
    EXPECT_EQ(result.stages[2].epochs_run, 6) << name;
    ASSERT_TRUE(result.model.has_value()) << name;
    EXPECT_EQ(*result.model, *dir_ / "run" / "variants" / name / "model");
    auto bundle = bundle::load_model_bundle(*result.model);
    EXPECT_EQ(bundle.config.fusion.variant, fusion);
    TrainingData data(*dir_ / "data.h5", bundle.config);
    const auto z = fused_embeddings(bundle, data, data.split(data::Split::kTest), 5);
    EXPECT_EQ(z.size(0), 48);
    EXPECT_EQ(z.size(1), name == "sterling" ? 128 : 16) << name;
    EXPECT_TRUE(torch::isfinite(z).all().item<bool>()) << name;
  }
  // The CROSS-GAiT bundle is untouched by its variants.
  EXPECT_EQ(bundle::load_model_bundle(*dir_ / "run" / "model").config.fusion.variant, "cross_attention");
}

TEST(Train, ADatasetOfAnotherFormatVersionIsRefused) {
  auto dir = testing::make_temp_dir("train_version");
  TrainOptions options;
  options.config = tiny_config();
  options.data = testing::write_dataset_of_version(dir, 7);
  options.out = dir / "run";
  try {
    train(options);
    ADD_FAILURE() << "no error";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("v7.h5: dataset format version 7"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(dir / "run"));
}

TEST(Train, TheMaeStartsFromInitMaeCheckpointWhenSet) {
  auto dir = testing::make_temp_dir("train_init");
  write_dataset(dir / "data.h5");
  auto config = tiny_config();
  // A public-style checkpoint: encoder weights only (MAE's pre-training release has no decoder).
  torch::manual_seed(123);
  models::MaskedAutoencoderViT source(config.vision);
  checkpoint::StateDict encoder_only;
  for (auto& [name, tensor] : checkpoint::module_state_dict(*source)) {
    if (name.rfind("decoder", 0) != 0 && name != "mask_token") encoder_only.emplace_back(name, tensor);
  }
  checkpoint::write_state_dict(dir / "mae_pretrain.pth", encoder_only);
  config.init.mae_checkpoint = (dir / "mae_pretrain.pth").string();
  for (auto* stage : {&config.train.mae, &config.train.ts, &config.train.fusion, &config.train.regressor}) stage->epochs = 0;
  TrainOptions options;
  options.config = config;
  options.data = dir / "data.h5";
  options.out = dir / "run";
  std::string messages;
  options.on_message = [&](const std::string& m) { messages += m + "\n"; };
  const auto result = train(options);
  ASSERT_TRUE(result.model.has_value());
  EXPECT_NE(messages.find("initialised " + std::to_string(encoder_only.size()) + " tensors"), std::string::npos) << messages;
  auto bundle = bundle::load_model_bundle(*result.model);
  const auto loaded = checkpoint::module_state_dict(*bundle.vision);
  for (const auto& [name, tensor] : encoder_only) {
    const auto it = std::find_if(loaded.begin(), loaded.end(), [&](const auto& p) { return p.first == name; });
    ASSERT_NE(it, loaded.end()) << name;
    EXPECT_TRUE(torch::equal(it->second, tensor)) << name;
  }
}

TEST(Train, StagesNeedTheirPredecessorsAndLabels) {
  auto dir = testing::make_temp_dir("train_order");
  write_dataset(dir / "data.h5");
  TrainOptions options;
  options.config = tiny_config();
  options.data = dir / "data.h5";
  options.out = dir / "run";
  options.only_stage = Stage::kFusion;
  try {
    train(options);
    ADD_FAILURE() << "no error";
  } catch (const TrainingError& e) {
    EXPECT_NE(std::string(e.what()).find("stage mae is not complete"), std::string::npos) << e.what();
  }
  options.config.train.device = "cuda";
  EXPECT_THROW(train(options), TrainingError);  // Debian's LibTorch has no CUDA
}

}  // namespace
}  // namespace crossgait::train
