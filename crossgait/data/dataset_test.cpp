// The dataset reader on files h5py wrote (the authors' layout, other format versions, junk),
// and the writer against a disk that fills up: the error names the dataset, the previous
// dataset stays whole and readable, no temporary is left, and the same import succeeds once
// there is room. (Our own layout's round trip is tested through the importer.)
#include "crossgait/data/dataset.h"

#include <gtest/gtest.h>

#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include "crossgait/testing/test_support.h"
#include "crossgait/testing/full_disk.h"
#include "crossgait/util/npy.h"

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

TEST(DatasetReader, LoadsTheAuthorsLayoutWrittenByH5py) {
  auto dir = testing::make_temp_dir("authors");
  auto script = dir / "write.py";
  std::ofstream(script) << "import sys, h5py, numpy as np\n"
                           "rng = np.random.default_rng(0)\n"
                           "with h5py.File(sys.argv[1], 'w') as f:\n"
                           "    for name, n in [('grass', 3), ('asphalt', 5)]:\n"
                           "        g = f.create_group(name)\n"
                           "        g['time_series'] = np.arange(n * 18 * 100, dtype=np.float32).reshape(n, 18, 100)\n"
                           "        g['image'] = rng.integers(0, 256, (n, 224, 224, 3), dtype=np.uint8)\n"
                           "    np.save(sys.argv[1] + '.img.npy', f['grass']['image'][2])\n";
  auto file = dir / "authors.h5";
  testing::run_python(script, {file.string()});
  DatasetReader reader(file);
  EXPECT_EQ(reader.info().format_version, 0);
  EXPECT_EQ(reader.info().classes, (std::vector<std::string>{"asphalt", "grass"}));
  EXPECT_EQ(reader.info().counts, (std::vector<int64_t>{5, 3}));
  std::vector<float> ts(1800);
  std::vector<uint8_t> image(224 * 224 * 3);
  reader.read(1, 2, ts.data(), image.data());
  EXPECT_EQ(ts[0], 2 * 1800.0f);
  EXPECT_EQ(ts[1799], 3 * 1800.0f - 1);
  auto expected = util::read_npy(file.string() + ".img.npy");
  EXPECT_EQ(std::memcmp(expected.data.data(), image.data(), image.size()), 0);
  EXPECT_EQ(reader.recording_of(1, 2), -1);
}

TEST(DatasetReader, RefusesOtherVersionsAndNonHdf5) {
  auto dir = testing::make_temp_dir("versions");
  const auto v99 = testing::write_dataset_of_version(dir, 99);
  try {
    DatasetReader reader(v99);
    FAIL();
  } catch (const DatasetError& e) {
    EXPECT_NE(std::string(e.what()).find("v99.h5: dataset format version 99"), std::string::npos);
  }
  std::ofstream(dir / "junk.h5") << "junk";
  EXPECT_THROW(DatasetReader(dir / "junk.h5"), DatasetError);
}

}  // namespace
}  // namespace crossgait::data
