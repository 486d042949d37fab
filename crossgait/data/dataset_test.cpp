// The dataset writer against a disk that fills up: the error names the dataset, the previous
// dataset stays whole and readable, no temporary is left, and the same import succeeds once
// there is room. (Writing and reading in general are tested through the importer.)
#include "crossgait/data/dataset.h"

#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "crossgait/testing/test_support.h"
#include "crossgait/testing/full_disk.h"

namespace crossgait::data {
namespace {

namespace fs = std::filesystem;

// `windows` windows of one class "hard" (18 channels x 100 samples and a 224 px image each).
void write_dataset(const fs::path& file, int windows) {
  const int channels = 18, window = 100;
  std::vector<std::string> names;
  for (int c = 0; c < channels; ++c) names.push_back("channel" + std::to_string(c));
  DatasetWriter writer(file, {"hard"}, names, window, 25.0, "manifest.yaml");
  std::vector<float> series(static_cast<size_t>(channels * window));
  std::vector<uint8_t> image(size_t{kDatasetImageSize} * kDatasetImageSize * 3);
  for (int w = 0; w < windows; ++w) {
    for (size_t k = 0; k < series.size(); ++k) series[k] = static_cast<float>(w + 0.001 * k);
    for (size_t k = 0; k < image.size(); ++k) image[k] = static_cast<uint8_t>((w * 7 + k) % 251);
    writer.append(0, series.data(), image.data(), {0.03, 0.09}, 0.1 * w, 0);
  }
  RecordingRow row;
  row.file = "run.bag";
  row.terrain = "hard";
  row.gait = {0.03, 0.09};
  row.windows = windows;
  writer.finish({row}, std::vector<float>(channels, 0.f), std::vector<float>(channels, 1.f), {});
}

TEST(Dataset, AFullDiskLeavesThePreviousDatasetAndNamesIt) {
  const auto dir = testing::make_temp_dir("dataset_full");
  const auto file = dir / "data.h5";
  write_dataset(file, 3);
  // About 150 kB per window: 40 windows need 6 MB, the disk takes 1 MB.
  const std::string error = testing::with_full_disk(1 << 20, [&] { write_dataset(file, 40); });
  EXPECT_NE(error.find(file.string()), std::string::npos) << error;
  EXPECT_EQ(error.find("signal"), std::string::npos) << error;
  {
    DatasetReader before(file);
    EXPECT_EQ(before.info().counts, std::vector<int64_t>{3});
  }
  for (const auto& e : fs::directory_iterator(dir)) {
    EXPECT_EQ(e.path().filename(), "data.h5") << "left behind: " << e.path();
  }
  write_dataset(file, 40);
  DatasetReader after(file);
  EXPECT_EQ(after.info().counts, std::vector<int64_t>{40});
  fs::remove_all(dir);
}

}  // namespace
}  // namespace crossgait::data
