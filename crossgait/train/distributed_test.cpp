// Data-parallel training over c10d/Gloo on the loopback interface, against the one-process
// trainer as the truth: two ranks that split every global batch take the steps one process
// takes on it (every stage, the launcher's --nproc path); a rank killed mid-epoch stops the
// other with an error naming it and leaves the last complete epoch's checkpoint, which one
// process resumes to the weights of an uninterrupted run.
#include "crossgait/train/distributed.h"

#include <gtest/gtest.h>

#include <chrono>
#include <csignal>
#include <fstream>
#include <map>
#include <memory>
#include <thread>

#include "crossgait/bundle/model_bundle.h"
#include "crossgait/models/vit_mae.h"
#include "crossgait/testing/child_process.h"
#include "crossgait/testing/test_fixture.h"
#include "crossgait/testing/test_support.h"
#include "crossgait/train/checkpoint.h"
#include "crossgait/train/metrics_log.h"
#include "crossgait/train/trainer.h"

namespace crossgait::train {
namespace {

namespace fs = std::filesystem;

// The tiny config without dropout: with it, ranks draw other dropout masks than one process
// does (as under PyTorch's DDP), and the runs could not be compared step for step.
Config comparable_config() {
  Config c = testing::tiny_config();
  c.fusion.dropout = 0;
  c.train.distributed_timeout_s = 30;
  return c;
}

// What of a parameter training determines: all of it but the attention keys' bias, whose
// gradient is zero in exact arithmetic (softmax ignores a shift shared by all keys), so that Adam
// turns rounding noise into full-size steps there, differently in any two runs, without
// changing what the network computes.
torch::Tensor determined_part(const std::string& name, const torch::Tensor& p) {
  const auto ends_with = [&](const std::string& tail) {
    return name.size() >= tail.size() && name.compare(name.size() - tail.size(), tail.size(), tail) == 0;
  };
  if (ends_with("k_proj.bias")) return torch::zeros({0});
  if (ends_with("qkv.bias")) {
    const auto thirds = p.chunk(3);
    return torch::cat({thirds[0], thirds[2]});  // query and value
  }
  return p.reshape({-1});
}

// The largest |a - b| over two modules' parameters (their determined parts), relative to the
// largest |a|; `where` names the parameter it is in.
double relative_difference(torch::nn::Module& a, torch::nn::Module& b, std::string* where = nullptr) {
  const auto pa = a.named_parameters(), pb = b.named_parameters();
  EXPECT_EQ(pa.size(), pb.size());
  double diff = 0, scale = 0;
  for (const auto& p : pa) {
    const auto x = determined_part(p.key(), p.value()), y = determined_part(p.key(), pb[p.key()]);
    if (x.numel() == 0) continue;
    const double d = (x - y).abs().max().item<double>();
    if (d > diff && where) *where = p.key();
    diff = std::max(diff, d);
    scale = std::max(scale, x.abs().max().item<double>());
  }
  return diff / scale;
}

std::vector<double> train_losses(const fs::path& csv) {
  std::vector<double> losses;
  for (const auto& r : read_metrics(csv)) {
    if (r.split == "train") losses.push_back(r.loss);
  }
  return losses;
}

std::string train_command(const fs::path& config, const fs::path& data, const fs::path& out) {
  return testing::cli_path().string() + " train --config " + config.string() + " --data " + data.string() + " --out " +
         out.string();
}

// Sets torchrun's variables for rank `rank` of `world` (children inherit them).
void set_rank_environment(int rank, int world, int port) {
  ::setenv("RANK", std::to_string(rank).c_str(), 1);
  ::setenv("LOCAL_RANK", std::to_string(rank).c_str(), 1);
  ::setenv("WORLD_SIZE", std::to_string(world).c_str(), 1);
  ::setenv("MASTER_ADDR", "127.0.0.1", 1);
  ::setenv("MASTER_PORT", std::to_string(port).c_str(), 1);
}
void clear_rank_environment() {
  for (const char* v : {"RANK", "LOCAL_RANK", "WORLD_SIZE", "MASTER_ADDR", "MASTER_PORT"}) ::unsetenv(v);
}

TEST(RankEnvironment, ReadsTorchrunsVariablesAndNamesTheOneThatIsWrong) {
  clear_rank_environment();
  EXPECT_FALSE(rank_environment_from_env().has_value());
  set_rank_environment(1, 4, 29400);
  ::setenv("LOCAL_RANK", "0", 1);
  const auto e = rank_environment_from_env();
  ASSERT_TRUE(e.has_value());
  EXPECT_EQ(e->rank, 1);
  EXPECT_EQ(e->world_size, 4);
  EXPECT_EQ(e->local_rank, 0);
  EXPECT_EQ(e->master_addr, "127.0.0.1");
  EXPECT_EQ(e->master_port, 29400);
  ::setenv("RANK", "4", 1);
  try {
    rank_environment_from_env();
    ADD_FAILURE() << "RANK 4 of 4 accepted";
  } catch (const TrainingError& error) {
    EXPECT_NE(std::string(error.what()).find("RANK='4'"), std::string::npos) << error.what();
  }
  ::setenv("RANK", "1", 1);
  ::unsetenv("MASTER_PORT");
  EXPECT_THROW(rank_environment_from_env(), TrainingError);
  clear_rank_environment();
}

// Two ranks in this process (a thread each): every parameter's gradient becomes the mean of the
// two ranks' own gradients, computed here by plain backward on copies. The model has two
// buckets (the first capped at 1 MiB) and a layer only rank 0 uses, whose gradient on rank 1
// counts as zero.
TEST(GradientAverager, AveragesEveryParameterAcrossBucketsAndCountsAnUnusedOneAsZero) {
  struct Net : torch::nn::Module {
    Net() {
      a = register_module("a", torch::nn::Linear(512, 512));
      b = register_module("b", torch::nn::Linear(512, 600));
      extra = register_module("extra", torch::nn::Linear(600, 600));
    }
    torch::Tensor forward(const torch::Tensor& x, bool use_extra) {
      auto y = b->forward(torch::tanh(a->forward(x)));
      return use_extra ? extra->forward(y) : y;
    }
    torch::nn::Linear a{nullptr}, b{nullptr}, extra{nullptr};
  };
  const auto copy_of = [](Net& from) {
    auto to = std::make_shared<Net>();
    torch::NoGradGuard no_grad;
    for (auto& p : to->named_parameters()) p.value().copy_(from.named_parameters()[p.key()]);
    return to;
  };
  torch::manual_seed(3);
  Net original;
  const torch::Tensor inputs[2] = {torch::randn({4, 512}), torch::randn({6, 512})};
  const auto loss_of = [&](Net& net, int rank) { return net.forward(inputs[rank], rank == 0).pow(2).mean(); };
  std::map<std::string, torch::Tensor> expected;
  for (int rank = 0; rank < 2; ++rank) {
    auto net = copy_of(original);
    loss_of(*net, rank).backward();
    for (const auto& p : net->named_parameters()) {
      const auto g = p.value().grad().defined() ? p.value().grad() : torch::zeros_like(p.value());
      expected[p.key()] = expected.count(p.key()) ? (expected[p.key()] + g) / 2 : g;
    }
  }
  const int port = testing::free_loopback_port();
  std::shared_ptr<Net> nets[2] = {copy_of(original), copy_of(original)};
  int64_t bytes = 0;
  std::string errors[2];
  std::vector<std::thread> ranks;
  for (int rank = 0; rank < 2; ++rank) {
    ranks.emplace_back([&, rank] {
      try {
        DataParallel group(RankEnvironment{rank, 2, rank, "127.0.0.1", port}, std::chrono::seconds(30));
        DataParallel::GradientAverager averager(group, nets[rank]->parameters());
        averager.backward(loss_of(*nets[rank], rank));
        if (rank == 0) bytes = averager.bytes_per_step();
        group.barrier();
      } catch (const std::exception& e) {
        errors[rank] = e.what();
      }
    });
  }
  for (auto& t : ranks) t.join();
  ASSERT_EQ(errors[0], "");
  ASSERT_EQ(errors[1], "");
  int64_t parameters = 0;
  for (const auto& p : original.parameters()) parameters += p.numel();
  EXPECT_EQ(bytes, parameters * 4);
  for (int rank = 0; rank < 2; ++rank) {
    for (const auto& p : nets[rank]->named_parameters()) {
      ASSERT_TRUE(p.value().grad().defined()) << p.key();
      EXPECT_TENSOR_NEAR(p.value().grad(), expected[p.key()], 1e-6);
    }
  }
}

// (That it gives up at its timeout rather than waiting for ever shows as the test ending; no
// wall-clock bound is asserted, so a busy machine cannot fail it.)
TEST(DataParallel, ARankThatNeverComesIsNamedWhenTheTimeoutEnds) {
  const int port = testing::free_loopback_port();
  try {
    DataParallel group(RankEnvironment{0, 3, 0, "127.0.0.1", port}, std::chrono::seconds(2));
    ADD_FAILURE() << "joined without ranks 1 and 2";
  } catch (const TrainingError& e) {
    EXPECT_NE(std::string(e.what()).find("rank(s) 1, 2 never came"), std::string::npos) << e.what();
  }
}

class DataParallelRun : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new fs::path(testing::make_temp_dir("distributed"));
    testing::write_tiny_dataset(*dir_ / "data.h5");
    save_config(comparable_config(), *dir_ / "config.yaml");
  }
  static void TearDownTestSuite() { delete dir_; }
  static TrainOptions one_process(const fs::path& out, const Config& config) {
    TrainOptions o;
    o.config = config;
    o.data = *dir_ / "data.h5";
    o.out = out;
    return o;
  }
  static fs::path* dir_;
};
fs::path* DataParallelRun::dir_ = nullptr;

TEST_F(DataParallelRun, TwoRanksTakeTheStepsOfOneProcessInEveryStage) {
  const auto seconds_since = [](std::chrono::steady_clock::time_point t) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
  };
  auto start = std::chrono::steady_clock::now();
  const auto one = train(one_process(*dir_ / "one", comparable_config()));
  ASSERT_TRUE(one.model.has_value());
  const double one_s = seconds_since(start);
  start = std::chrono::steady_clock::now();
  const auto r = testing::run_command(train_command(*dir_ / "config.yaml", *dir_ / "data.h5", *dir_ / "two") + " --nproc 2");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  std::cout << "[ ddp      ] one process: " << one_s << " s; two ranks (--nproc 2): " << seconds_since(start) << " s\n";
  EXPECT_NE(r.output.find("data-parallel rank 0 of 2"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("model: "), std::string::npos) << r.output;

  // The logged losses, step by step: rank 0 logs the average of the ranks' shares.
  for (const char* stage : {"mae", "ts", "fusion", "regressor"}) {
    const auto a = train_losses(*dir_ / "one" / stage / "metrics.csv");
    const auto b = train_losses(*dir_ / "two" / stage / "metrics.csv");
    ASSERT_EQ(a.size(), b.size()) << stage;
    double worst = 0;
    for (size_t i = 0; i < a.size(); ++i) worst = std::max(worst, std::abs(a[i] - b[i]) / std::abs(a[i]));
    std::cout << "[ ddp      ] " << stage << ": " << a.size() << " steps, largest relative loss difference " << worst << "\n";
    EXPECT_LT(worst, 1e-4) << stage;  // measured: 1e-7 to 5e-6
  }
  // The weights every stage ends with.
  auto x = bundle::load_model_bundle(*one.model), y = bundle::load_model_bundle(*dir_ / "two" / "model");
  const std::pair<const char*, std::pair<torch::nn::Module*, torch::nn::Module*>> modules[] = {
      {"vision", {x.vision.ptr().get(), y.vision.ptr().get()}},
      {"ts", {x.ts.ptr().get(), y.ts.ptr().get()}},
      {"fusion", {x.fusion.get(), y.fusion.get()}},
      {"regressor", {x.regressor.ptr().get(), y.regressor.ptr().get()}}};
  for (const auto& [name, m] : modules) {
    std::string where;
    const double d = relative_difference(*m.first, *m.second, &where);
    std::cout << "[ ddp      ] " << name << " weights: largest difference " << d << " of the largest weight, in " << where
              << "\n";
    EXPECT_LT(d, 1e-5) << name;  // measured: 1e-7 to 6e-7
  }
}

// The paper's setting has five terrains: class-balanced fusion batches (batch / 5 windows of each
// class) must still split evenly over two ranks, and they do (rounded to 8 of each of 5 classes:
// 40 of the tiny config's 48). A batch size no rank count can share is refused before any stage
// runs, with sizes that work.
TEST_F(DataParallelRun, FiveClassesTrainOnTwoRanksAndAnUnsplittableBatchIsRefusedFirst) {
  testing::TinyDatasetOptions five;
  five.terrains = {"hard", "grass", "vegetation", "sand", "pebbles"};
  testing::write_tiny_dataset(*dir_ / "five.h5", five);
  auto r = testing::run_command(train_command(*dir_ / "config.yaml", *dir_ / "five.h5", *dir_ / "five") + " --nproc 2");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("stage fusion: batches of 8 windows of each of 5 classes (40 for train.fusion.batch_size 48)"),
            std::string::npos) << r.output;
  EXPECT_TRUE(fs::exists(*dir_ / "five" / "model" / "bundle.yaml")) << r.output;
  EXPECT_EQ(bundle::load_model_bundle(*dir_ / "five" / "model").classes, five.terrains);

  Config odd = comparable_config();
  odd.train.ts.batch_size = 15;
  save_config(odd, *dir_ / "odd.yaml");
  r = testing::run_command(train_command(*dir_ / "odd.yaml", *dir_ / "five.h5", *dir_ / "odd") + " --nproc 2");
  EXPECT_NE(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("train.ts.batch_size 15 does not split evenly over 2 ranks (WORLD_SIZE): set it to 14 or 16"),
            std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(*dir_ / "odd" / "mae" / "checkpoint.pt")) << "work was done before the refusal";
}

// Two ranks of `train --stage mae` started by hand, torchrun-style, on a 12-epoch MAE; one of
// them is killed with SIGKILL (no goodbye but the kernel's closing its sockets) once the first
// epoch's checkpoint is there. Returns the survivor's exit status and log.
std::pair<int, std::string> kill_one_of_two_ranks(const fs::path& dir, const fs::path& run, int victim, Config& config) {
  config = comparable_config();
  config.train.mae.epochs = 12;
  const auto config_file = dir / "long_mae.yaml";
  save_config(config, config_file);
  const int port = testing::free_loopback_port();
  std::vector<std::string> args = {testing::cli_path().string(), "train", "--config", config_file.string(), "--data",
                                   (dir / "data.h5").string(), "--out", run.string(), "--stage", "mae"};
  std::unique_ptr<testing::ChildProcess> ranks[2];
  for (int r = 0; r < 2; ++r) {
    set_rank_environment(r, 2, port);
    ranks[r] = std::make_unique<testing::ChildProcess>(args, run.string() + ".rank" + std::to_string(r) + ".log");
  }
  clear_rank_environment();
  auto& survivor = *ranks[1 - victim];
  const auto checkpoint = run / "mae" / "checkpoint.pt";
  EXPECT_TRUE(testing::wait_until(60, [&] { return fs::exists(checkpoint) || survivor.wait_for(0).has_value(); }))
      << survivor.log();
  EXPECT_FALSE(survivor.wait_for(0).has_value()) << "the run ended before the kill:\n" << survivor.log();
  ::kill(ranks[victim]->pid(), SIGKILL);
  const auto status = survivor.wait_for(config.train.distributed_timeout_s + 30);
  EXPECT_TRUE(status.has_value()) << "the other rank did not stop:\n" << survivor.log();
  const std::string log = survivor.log();
  const size_t error = log.find("rank " + std::to_string(1 - victim) + " of 2:");
  std::cout << "[ ddp      ] rank " << 1 - victim << ", after rank " << victim
            << " was killed: " << (error == std::string::npos ? log : log.substr(error)) << "\n";
  return {status.value_or(0), log};
}

TEST_F(DataParallelRun, ARankZeroKilledMidEpochIsNamedByTheOther) {
  Config config;
  const auto [status, log] = kill_one_of_two_ranks(*dir_, *dir_ / "killed0", 0, config);
  EXPECT_NE(status, 0) << log;
  EXPECT_NE(log.find("rank 0 is gone (it holds the rendezvous store at 127.0.0.1:"), std::string::npos) << log;
  EXPECT_NE(log.find("same command to resume"), std::string::npos) << log;
}

TEST_F(DataParallelRun, AKilledRankStopsTheOtherNamingItAndOneProcessResumesItsCheckpoint) {
  Config config;
  const auto run = *dir_ / "killed";
  const auto checkpoint = run / "mae" / "checkpoint.pt";
  const auto [status, log] = kill_one_of_two_ranks(*dir_, run, 1, config);
  EXPECT_NE(status, 0) << log;
  EXPECT_NE(log.find("rank 1 (last: mae epoch"), std::string::npos) << log;
  EXPECT_NE(log.find("stopped: it died or froze"), std::string::npos) << log;
  EXPECT_NE(log.find("same command to resume"), std::string::npos) << log;

  // The checkpoint of the last complete epoch is whole, and one process resumes it to the
  // weights an uninterrupted one-process run has.
  models::MaskedAutoencoderViT resumed_mae(config.vision), straight_mae(config.vision);
  const auto kept = load_stage_checkpoint(checkpoint, Stage::kMae, config, *resumed_mae, nullptr, nullptr);
  EXPECT_GE(kept.epoch, 1);
  EXPECT_LT(kept.epoch, config.train.mae.epochs) << "the run ended before the kill";
  std::vector<std::string> messages;
  auto resume = one_process(run, config);
  resume.only_stage = Stage::kMae;
  resume.on_message = [&](const std::string& m) { messages.push_back(m); };
  train(resume);
  bool said = false;
  for (const auto& m : messages) said |= m.find("resuming after epoch " + std::to_string(kept.epoch)) != std::string::npos;
  EXPECT_TRUE(said);
  auto straight = one_process(*dir_ / "straight", config);
  straight.only_stage = Stage::kMae;
  train(straight);
  load_stage_checkpoint(checkpoint, Stage::kMae, config, *resumed_mae, nullptr, nullptr);
  load_stage_checkpoint(*dir_ / "straight" / "mae" / "checkpoint.pt", Stage::kMae, config, *straight_mae, nullptr, nullptr);
  const double d = relative_difference(*resumed_mae, *straight_mae);
  std::cout << "[ ddp      ] resumed after epoch " << kept.epoch << " of a 2-rank run in one process: largest weight "
            << "difference to an uninterrupted one-process run " << d << "\n";
  EXPECT_LT(d, 1e-5);  // measured: 2e-7
}

}  // namespace
}  // namespace crossgait::train
