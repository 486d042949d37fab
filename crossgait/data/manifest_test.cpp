#include "crossgait/data/manifest.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "crossgait/testing/test_support.h"

namespace crossgait::data {
namespace {

std::string error_of(const std::filesystem::path& file) {
  try {
    load_manifest(file);
  } catch (const RecordingError& e) {
    return e.what();
  }
  return "";
}

TEST(Manifest, ParsesRecordingsRelativeToItsFolder) {
  auto dir = testing::make_temp_dir("manifest");
  std::ofstream(dir / "a.bag") << "x";
  std::ofstream(dir / "b.bag") << "x";
  std::ofstream(dir / "m.yaml") << "defaults:\n  topics: {imu: /vn100/imu}\n"
                                   "recordings:\n"
                                   "  - {file: a.bag, terrain: sand, gait: {step_height: 0.12, hip_splay: 0.17}}\n"
                                   "  - file: b.bag\n    terrain: grass\n"
                                   "    gait: {step_height: 0.03, hip_splay: 0.05}\n"
                                   "    time_range: [2, 30]\n    split: test\n    gait_cost: false\n"
                                   "    topics: {camera: /front/image}\n";
  auto m = load_manifest(dir / "m.yaml");
  ASSERT_EQ(m.recordings.size(), 2u);
  EXPECT_EQ(m.recordings[0].file, dir / "a.bag");
  EXPECT_EQ(m.recordings[0].topics.imu, "/vn100/imu");
  EXPECT_EQ(m.recordings[0].topics.camera, "/camera/image_raw");
  EXPECT_DOUBLE_EQ(m.recordings[0].gait.hip_splay, 0.17);
  EXPECT_EQ(m.recordings[1].topics.camera, "/front/image");
  EXPECT_EQ(m.recordings[1].topics.imu, "/vn100/imu");
  EXPECT_DOUBLE_EQ(m.recordings[1].time_range->second, 30);
  EXPECT_EQ(*m.recordings[1].split, Split::kTest);
  EXPECT_TRUE(m.recordings[0].gait_cost);  // the default
  EXPECT_FALSE(m.recordings[1].gait_cost);
  EXPECT_EQ(m.terrains(), (std::vector<std::string>{"sand", "grass"}));
  EXPECT_FALSE(m.recordings[0].gait_from_topic());
}

// The shards of one collection as one manifest: each keeps its own folder and defaults, the
// order is the order given, errors name the shard that listed the recording, and a manifest
// given twice is refused.
TEST(Manifest, MergesSeveralKeepingEachOnesFolderAndDefaults) {
  auto dir = testing::make_temp_dir("manifest_merge");
  std::filesystem::create_directories(dir / "one");
  std::filesystem::create_directories(dir / "two");
  std::ofstream(dir / "one" / "a.bag") << "x";
  std::ofstream(dir / "two" / "a.bag") << "x";
  std::ofstream(dir / "one" / "m.yaml") << "defaults: {topics: {imu: /imu_one}}\n"
                                           "recordings:\n  - {file: a.bag, terrain: sand, gait: {step_height: 0.12, hip_splay: 0.17}}\n";
  std::ofstream(dir / "two" / "m.yaml") << "recordings:\n"
                                           "  - {file: a.bag, terrain: grass, gait: {step_height: 0.03, hip_splay: 0.05}}\n"
                                           "  - {file: ../one/a.bag, terrain: sand, gait: {step_height: 0.12, hip_splay: 0.17}, time_range: [1, 2]}\n";
  const auto one = load_manifest(dir / "one" / "m.yaml"), two = load_manifest(dir / "two" / "m.yaml");
  const auto m = merge_manifests({two, one});
  ASSERT_EQ(m.recordings.size(), 3u);
  EXPECT_EQ(m.recordings[0].file, dir / "two" / "a.bag");
  EXPECT_EQ(m.recordings[0].topics.imu, "/imu");
  EXPECT_EQ(m.recordings[2].file, dir / "one" / "a.bag");
  EXPECT_EQ(m.recordings[2].topics.imu, "/imu_one");
  EXPECT_EQ(m.terrains(), (std::vector<std::string>{"grass", "sand"}));
  EXPECT_EQ(m.recordings[2].where(), (dir / "one" / "m.yaml").string() + ": recording 0 (" + (dir / "one" / "a.bag").string() + ")");
  EXPECT_EQ(m.source.string(), (dir / "two" / "m.yaml").string() + " + " + (dir / "one" / "m.yaml").string());
  EXPECT_NE(m.text.find("# --- " + (dir / "one" / "m.yaml").string() + " ---\ndefaults: {topics: {imu: /imu_one}}"),
            std::string::npos);
  // The same file with another time range is another recording; the same manifest twice is not.
  try {
    merge_manifests({one, two, one});
    FAIL() << "a manifest given twice was merged";
  } catch (const RecordingError& e) {
    EXPECT_NE(std::string(e.what()).find("also listed in " + (dir / "one" / "m.yaml").string()), std::string::npos) << e.what();
  }
}

TEST(Manifest, GaitFromATopicInTheDefaultsOrPerRecording) {
  auto dir = testing::make_temp_dir("manifest");
  std::ofstream(dir / "a.bag") << "x";
  std::ofstream(dir / "m.yaml") << "defaults: {topics: {gait: /gait_parameters}}\n"
                                   "recordings:\n"
                                   "  - {file: a.bag, terrain: sand}\n"
                                   "  - {file: a.bag, terrain: sand, topics: {gait: /ctrl/gait}}\n"
                                   "  - {file: a.bag, terrain: sand, gait: {step_height: 0.1, hip_splay: 0.1}}\n";
  auto m = load_manifest(dir / "m.yaml");
  ASSERT_EQ(m.recordings.size(), 3u);
  EXPECT_EQ(m.recordings[0].topics.gait, "/gait_parameters");
  EXPECT_EQ(m.recordings[1].topics.gait, "/ctrl/gait");
  EXPECT_TRUE(m.recordings[1].gait_from_topic());
  EXPECT_FALSE(m.recordings[2].gait_from_topic());  // fixed values win
}

TEST(Manifest, ErrorsNameTheRecordingAndTheField) {
  auto dir = testing::make_temp_dir("manifest");
  std::ofstream(dir / "a.bag") << "x";
  std::ofstream(dir / "missing.yaml")
      << "recordings:\n  - {file: nope.bag, terrain: sand, gait: {step_height: 0.1, hip_splay: 0.1}}\n";
  auto e = error_of(dir / "missing.yaml");
  EXPECT_NE(e.find("recording 0 (nope.bag): file does not exist"), std::string::npos) << e;
  std::ofstream(dir / "typo.yaml")
      << "recordings:\n  - {file: a.bag, terain: sand, gait: {step_height: 0.1, hip_splay: 0.1}}\n";
  e = error_of(dir / "typo.yaml");
  EXPECT_NE(e.find("unknown key 'terain'"), std::string::npos) << e;
  EXPECT_NE(e.find("typo.yaml:2"), std::string::npos) << e;
  std::ofstream(dir / "gait.yaml") << "recordings:\n  - {file: a.bag, terrain: sand, gait: {step_height: 0.1}}\n";
  EXPECT_NE(error_of(dir / "gait.yaml").find("needs step_height and hip_splay"), std::string::npos);
  std::ofstream(dir / "nogait.yaml") << "recordings:\n  - {file: a.bag, terrain: sand}\n";
  e = error_of(dir / "nogait.yaml");
  EXPECT_NE(e.find("recording 0 (a.bag): missing 'gait'"), std::string::npos) << e;
  EXPECT_NE(e.find("topics: {gait: /topic}"), std::string::npos) << e;
  std::ofstream(dir / "empty.yaml") << "recordings: []\n";
  EXPECT_NE(error_of(dir / "empty.yaml").find("non-empty list"), std::string::npos);
}

TEST(Manifest, SplitsByRecordingWithEveryTerrainInEverySplit) {
  auto dir = testing::make_temp_dir("manifest");
  std::ofstream m(dir / "m.yaml");
  m << "recordings:\n";
  for (int i = 0; i < 20; ++i) {
    std::ofstream(dir / ("r" + std::to_string(i) + ".bag")) << "x";
    m << "  - {file: r" << i << ".bag, terrain: " << (i % 2 ? "sand" : "grass")
      << ", gait: {step_height: 0.1, hip_splay: 0.1}" << (i == 0 ? ", split: val" : "") << "}\n";
  }
  m.close();
  auto manifest = load_manifest(dir / "m.yaml");
  auto splits = assign_splits(manifest, 3);
  EXPECT_EQ(splits, assign_splits(manifest, 3));  // deterministic
  EXPECT_EQ(splits[0], Split::kVal);              // explicit splits are kept
  for (const char* terrain : {"grass", "sand"}) {
    int counts[3] = {0, 0, 0};
    for (size_t i = 0; i < splits.size(); ++i) {
      if (manifest.recordings[i].terrain == terrain) ++counts[static_cast<int>(splits[i])];
    }
    EXPECT_GE(counts[0], 6) << terrain;
    EXPECT_GE(counts[1], 1) << terrain;
    EXPECT_GE(counts[2], 1) << terrain;
  }
}

}  // namespace
}  // namespace crossgait::data
