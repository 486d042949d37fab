// The dataset as training reads it: splits by recording, batches normalised as the formulas say
// (checked against the raw windows read straight from the file and normalised by hand), the
// mirrored image, the labels, and the prefetcher that must hand out exactly what load() does.
#include "crossgait/train/training_data.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <set>
#include <vector>

#include "crossgait/data/dataset.h"
#include "crossgait/data/image_preprocess.h"
#include "crossgait/testing/test_fixture.h"
#include "crossgait/testing/test_support.h"

namespace crossgait::train {
namespace {

namespace fs = std::filesystem;
using testing::kTinyRecordingsPerTerrain;
using testing::kTinyWindowsPerRecording;

class TrainingDataTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = testing::make_temp_dir("training_data");
    file_ = dir_ / "data.h5";
    testing::write_tiny_dataset(file_);
  }
  fs::path dir_, file_;
};

TEST_F(TrainingDataTest, TheSplitsFollowTheRecordingsAndCoverEveryWindowOnce) {
  TrainingData data(file_, testing::tiny_config());
  ASSERT_EQ(data.num_classes(), 3);
  std::set<std::pair<int, int64_t>> seen;
  const int per_class = kTinyRecordingsPerTerrain * kTinyWindowsPerRecording;
  // The fixture puts 3 recordings per terrain in train, 1 in val, 1 in test.
  const int expected[3] = {3, 1, 1};
  for (auto split : {data::Split::kTrain, data::Split::kVal, data::Split::kTest}) {
    const auto& refs = data.split(split);
    EXPECT_EQ(refs.size(), static_cast<size_t>(3 * expected[static_cast<int>(split)] * kTinyWindowsPerRecording));
    std::set<int> recordings;
    for (const auto& r : refs) {
      EXPECT_TRUE(seen.insert({r.cls, r.index}).second) << "window in two splits";
      recordings.insert(data.recording_of(r));
    }
    EXPECT_EQ(recordings.size(), static_cast<size_t>(3 * expected[static_cast<int>(split)]));
  }
  EXPECT_EQ(seen.size(), static_cast<size_t>(3 * per_class));
}

TEST_F(TrainingDataTest, ABatchIsTheRawWindowsNormalisedByTheFormulas) {
  const auto config = testing::tiny_config();
  TrainingData data(file_, config);
  data::DatasetReader raw(file_);
  const auto& info = raw.info();
  // Class 0 is striped across x, so a mirror that was not done would show.
  const std::vector<SampleRef> refs = {{0, 3, false}, {2, 40, false}, {1, 77, false}, {0, 50, true}};
  const auto batch = data.load(refs, {true, true});
  ASSERT_EQ(batch.series.sizes(), (std::vector<int64_t>{4, info.channels, info.window}));
  const int size = config.vision.image_size;  // 32: 224 / 7, INTER_AREA averages 7 x 7 blocks
  ASSERT_EQ(224 % size, 0);
  const int block = 224 / size;
  ASSERT_EQ(batch.images.sizes(), (std::vector<int64_t>{4, 3, size, size}));
  std::vector<float> ts(static_cast<size_t>(info.channels * info.window));
  std::vector<uint8_t> image(224 * 224 * 3);
  for (size_t i = 0; i < refs.size(); ++i) {
    raw.read(refs[i].cls, refs[i].index, ts.data(), image.data());
    EXPECT_EQ(batch.labels[static_cast<int64_t>(i)].item<int64_t>(), refs[i].cls);
    auto series = batch.series[static_cast<int64_t>(i)];
    for (int ch = 0; ch < info.channels; ++ch) {
      for (int k = 0; k < info.window; k += 9) {
        const float expected = (ts[static_cast<size_t>(ch * info.window + k)] - data.mean()[static_cast<size_t>(ch)]) /
                               data.std()[static_cast<size_t>(ch)];
        EXPECT_NEAR(series[ch][k].item<float>(), expected, 1e-5f * (1 + std::abs(expected)));
      }
    }
    // A few output pixels: the mean of their 7 x 7 block (mirrored for a flipped ref) / 255,
    // minus ImageNet's mean, over its standard deviation.
    auto img = batch.images[static_cast<int64_t>(i)];
    for (int y : {0, 13, size - 1}) {
      for (int x : {0, 5, size - 1}) {
        for (int c = 0; c < 3; ++c) {
          double sum = 0;
          for (int dy = 0; dy < block; ++dy) {
            for (int dx = 0; dx < block; ++dx) {
              const int px = refs[i].flip ? 223 - (x * block + dx) : x * block + dx;
              sum += image[static_cast<size_t>(((y * block + dy) * 224 + px) * 3 + c)];
            }
          }
          const double expected = (sum / (block * block) / 255.0 - data::kImageNetMean[c]) / data::kImageNetStd[c];
          // INTER_AREA rounds the block mean to a byte: half a level of 255, over the std.
          EXPECT_NEAR(img[c][y][x].item<float>(), expected, 0.5 / 255.0 / data::kImageNetStd[c] + 1e-5)
              << "ref " << i << " pixel (" << y << ", " << x << ") channel " << c;
        }
      }
    }
  }
}

TEST(TrainingData, TheAuthorsLayoutIsSplitInBlocksAndNormalisedOnItsTrainingBlock) {
  // The authors' files carry no recordings and no statistics: each class's first 70 % of
  // windows train, the next 15 % validate, the rest test, and the normalisation is the training
  // block's. numpy writes the file and computes the expected statistics.
  auto dir = testing::make_temp_dir("training_data_authors");
  auto script = dir / "write.py";
  std::ofstream(script) << "import sys, h5py, numpy as np\n"
                           "rng = np.random.default_rng(3)\n"
                           "train = []\n"
                           "with h5py.File(sys.argv[1], 'w') as f:\n"
                           "    for name, n in [('grass', 20), ('asphalt', 10)]:\n"
                           "        ts = (rng.normal(size=(n, 18, 100)) * np.arange(1, 19)[None, :, None]\n"
                           "              + np.arange(18)[None, :, None]).astype(np.float32)\n"
                           "        g = f.create_group(name)\n"
                           "        g['time_series'] = ts\n"
                           "        g['image'] = rng.integers(0, 256, (n, 224, 224, 3), dtype=np.uint8)\n"
                           "        train.append(ts[[i for i in range(n) if i / n < 0.7]].astype(np.float64))\n"
                           "x = np.concatenate(train)\n"
                           "np.savetxt(sys.argv[1] + '.stats', np.stack([x.mean(axis=(0, 2)), x.std(axis=(0, 2))], 1))\n";
  const auto file = dir / "authors.h5";
  testing::run_python(script, {file.string()});
  TrainingData data(file, testing::tiny_config());
  // Classes sorted by name: asphalt (10 windows) then grass (20).
  EXPECT_EQ(data.split(data::Split::kTrain).size(), 7u + 14u);
  EXPECT_EQ(data.split(data::Split::kVal).size(), 2u + 3u);
  EXPECT_EQ(data.split(data::Split::kTest).size(), 1u + 3u);
  for (const auto& r : data.split(data::Split::kTest)) EXPECT_GE(r.index, r.cls == 0 ? 9 : 17);
  std::ifstream stats(file.string() + ".stats");
  for (int ch = 0; ch < 18; ++ch) {
    double mean = 0, std = 0;
    ASSERT_TRUE(stats >> mean >> std);
    EXPECT_NEAR(data.mean()[static_cast<size_t>(ch)], mean, 1e-4 * (1 + std::abs(mean))) << "channel " << ch;
    EXPECT_NEAR(data.std()[static_cast<size_t>(ch)], std, 1e-4 * std) << "channel " << ch;
  }
}

TEST_F(TrainingDataTest, TheGaitTargetsAreTheLabelTablesBestGaits) {
  TrainingData data(file_, testing::tiny_config());
  const auto targets = data.gait_targets();
  ASSERT_EQ(targets.sizes(), (std::vector<int64_t>{3, 2}));
  for (int c = 0; c < 3; ++c) {
    EXPECT_NEAR(targets[c][0].item<float>(), testing::kTinyBestGait[c].step_height, 1e-6);
    EXPECT_NEAR(targets[c][1].item<float>(), testing::kTinyBestGait[c].hip_splay, 1e-6);
  }
}

TEST_F(TrainingDataTest, ThePrefetcherHandsOutWhatLoadReadsInOrder) {
  TrainingData data(file_, testing::tiny_config());
  const auto& train = data.split(data::Split::kTrain);
  std::vector<std::vector<SampleRef>> batches;
  for (size_t at = 0; at + 8 <= 40; at += 8) batches.emplace_back(train.begin() + at, train.begin() + at + 8);
  BatchPrefetcher prefetcher(data, batches, {false, true}, 2);
  for (const auto& refs : batches) {
    auto got = prefetcher.next();
    ASSERT_TRUE(got.has_value());
    const auto want = data.load(refs, {false, true});
    EXPECT_TRUE(torch::equal(got->series, want.series));
    EXPECT_TRUE(torch::equal(got->labels, want.labels));
    EXPECT_FALSE(got->images.defined());
  }
  EXPECT_FALSE(prefetcher.next().has_value());
}

TEST_F(TrainingDataTest, AWorkerErrorReachesTheCallerAndAnEarlyStopIsClean) {
  TrainingData data(file_, testing::tiny_config());
  const auto& train = data.split(data::Split::kTrain);
  std::vector<std::vector<SampleRef>> batches = {{train[0]}, {{0, 1'000'000, false}}};
  {
    BatchPrefetcher prefetcher(data, batches, {false, true});
    EXPECT_TRUE(prefetcher.next().has_value());
    EXPECT_ANY_THROW(prefetcher.next());  // a window past the end of its class
  }
  {
    // Destroyed with batches still queued: the worker stops, nothing hangs.
    std::vector<std::vector<SampleRef>> many(50, std::vector<SampleRef>(4, train[0]));
    BatchPrefetcher prefetcher(data, many, {true, true}, 3);
    EXPECT_TRUE(prefetcher.next().has_value());
  }
}

}  // namespace
}  // namespace crossgait::train
