// Recordings in, dataset out: round trips through real bags, h5py on both layouts, bad input.
#include "crossgait/data/importer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <functional>
#include <limits>

#include "crossgait/data/dataset.h"
#include "crossgait/data/ros1_bag_writer.h"
#include "crossgait/testing/test_support.h"

namespace crossgait::data {
namespace {

constexpr double kStart = 1000.0;  // s, first stamp of every test bag

// The camera pattern of frame `f`: a known colour per pixel, different every frame.
cv::Mat pattern(int f) {
  cv::Mat rgb(240, 320, CV_8UC3);
  for (int y = 0; y < rgb.rows; ++y) {
    for (int x = 0; x < rgb.cols; ++x) {
      rgb.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uint8_t>(x + f), static_cast<uint8_t>(y * 3),
                                          static_cast<uint8_t>(7 * f));
    }
  }
  return rgb;
}

// A recording: IMU at 200 Hz (acc x a ramp, acc z gravity + a sine of `amplitude`), 12 joint
// efforts at 100 Hz (ramps), camera at 20 Hz.
// `gait_at(t)`, when given, is published on /gait_parameters at 10 Hz (t from the start).
void write_bag(const std::filesystem::path& file, double seconds, double amplitude = 1.0,
               int nan_imu = 0,
               const std::function<std::pair<double, double>(double)>& gait_at = nullptr) {
  Ros1BagWriter bag(file, BagCompression::kLz4);
  if (gait_at) {
    for (int k = 0; k <= seconds * 10; ++k) {
      const auto [height, splay] = gait_at(k / 10.0);
      bag.write_gait("/gait_parameters", kStart + k / 10.0, height, splay);
    }
  }
  for (int k = 0; k <= seconds * 200; ++k) {
    const double t = kStart + k / 200.0;
    ImuSample s{t, {t - kStart, 0.0, 9.81 + amplitude * std::sin(2 * M_PI * (t - kStart))},
                {0.0, 0.0, 0.5}};
    if (k < nan_imu) s.linear_acceleration[1] = std::numeric_limits<double>::quiet_NaN();
    bag.write_imu("/imu", s);
  }
  for (int k = 0; k <= seconds * 100; ++k) {
    const double t = kStart + k / 100.0;
    JointStateSample j{t, {}, {}};
    for (int i = 0; i < 12; ++i) {
      j.names.push_back("joint" + std::to_string(i));
      j.effort.push_back(i + (t - kStart));
    }
    bag.write_joints("/joint_states", j);
  }
  for (int f = 0; f <= seconds * 20; ++f) bag.write_camera("/camera/image_raw", {kStart + f / 20.0, pattern(f)});
  bag.close();
}

std::filesystem::path write_manifest(const std::filesystem::path& dir, const std::string& body) {
  auto file = dir / "manifest.yaml";
  std::ofstream(file) << "recordings:\n" << body;
  return file;
}

class ImportRoundTrip : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::filesystem::path(testing::make_temp_dir("import"));
    // Two terrains x two gaits; on "rough" the wide splay shakes less.
    write_bag(*dir_ / "smooth_a.bag", 6.0, 0.5);
    write_bag(*dir_ / "smooth_b.bag", 6.0, 2.0);
    write_bag(*dir_ / "rough_a.bag", 6.0, 3.0);
    write_bag(*dir_ / "rough_b.bag", 6.0, 1.0);
    auto manifest = write_manifest(
        *dir_,
        "  - {file: smooth_a.bag, terrain: smooth, gait: {step_height: 0.03, hip_splay: 0.05}, split: train}\n"
        "  - {file: smooth_b.bag, terrain: smooth, gait: {step_height: 0.12, hip_splay: 0.05}, split: test}\n"
        "  - {file: rough_a.bag, terrain: rough, gait: {step_height: 0.03, hip_splay: 0.05}, split: train}\n"
        "  - {file: rough_b.bag, terrain: rough, gait: {step_height: 0.03, hip_splay: 0.17}, split: val}\n");
    ImportOptions options{load_preset("paper"), nullptr};
    report_ = new ImportReport(import_dataset(load_manifest(manifest), *dir_ / "data.h5", options));
  }
  static void TearDownTestSuite() {
    delete report_;
    delete dir_;
  }
  static std::filesystem::path* dir_;
  static ImportReport* report_;
};
std::filesystem::path* ImportRoundTrip::dir_ = nullptr;
ImportReport* ImportRoundTrip::report_ = nullptr;

TEST_F(ImportRoundTrip, EveryFrameWithFourSecondsOfHistoryBecomesAWindow) {
  // Frames at 0, 0.05, ... 6 s; a window needs 99 / 25 = 3.96 s before it: frames 80..120.
  ASSERT_EQ(report_->recordings.size(), 4u);
  for (const auto& r : report_->recordings) {
    EXPECT_EQ(r.frames, 121u) << r.file;
    EXPECT_EQ(r.windows, 41u) << r.file;
    EXPECT_EQ(r.frames_without_window, 80u) << r.file;
  }
  DatasetReader reader(*dir_ / "data.h5");
  EXPECT_EQ(reader.info().classes, (std::vector<std::string>{"smooth", "rough"}));
  EXPECT_EQ(reader.info().counts, (std::vector<int64_t>{82, 82}));
  EXPECT_EQ(reader.info().channel_names[6], "effort/joint0");
}

TEST_F(ImportRoundTrip, ImagesAreBitExactCropsAndSeriesTheResampledSignals) {
  DatasetReader reader(*dir_ / "data.h5");
  std::vector<float> ts(18 * 100);
  std::vector<uint8_t> image(224 * 224 * 3);
  for (int64_t i : {int64_t{0}, int64_t{17}, int64_t{40}}) {
    reader.read(0, i, ts.data(), image.data());
    const int frame = 80 + static_cast<int>(i);  // first recording of class 0, in order
    cv::Mat expected = pattern(frame)(cv::Rect(48, 16, 224, 224)).clone();  // bottom centre
    ASSERT_EQ(std::memcmp(expected.data, image.data(), image.size()), 0) << "window " << i;
    const double end = frame / 20.0;
    for (int k = 0; k < 100; ++k) {
      const double t = end - (99 - k) / 25.0;
      ASSERT_NEAR(ts[k], t, 1e-4);                       // acc x ramp: interpolation is exact
      ASSERT_NEAR(ts[2 * 100 + k], 9.81 + 0.5 * std::sin(2 * M_PI * t), 2e-3);  // sine, resampled
      ASSERT_NEAR(ts[5 * 100 + k], 0.5, 1e-6);
      ASSERT_NEAR(ts[(6 + 11) * 100 + k], 11 + t, 1e-3);
    }
    EXPECT_EQ(reader.recording_of(0, i), 0);
  }
}

TEST_F(ImportRoundTrip, NormalisationComesFromTheTrainingSplitAndLabelsFromTheCost) {
  DatasetReader reader(*dir_ / "data.h5");
  const auto& info = reader.info();
  ASSERT_EQ(info.mean.size(), 18u);
  EXPECT_NEAR(info.mean[5], 0.5, 1e-5);  // gyro z is 0.5 everywhere
  EXPECT_NEAR(info.std[2], std::sqrt((0.25 + 9.0) / 2 / 2), 0.05);  // acc z, train recordings
  ASSERT_TRUE(info.labels.has_value());
  EXPECT_DOUBLE_EQ(info.labels->best.at("smooth").step_height, 0.03);  // the calmer recording
  EXPECT_DOUBLE_EQ(info.labels->best.at("rough").hip_splay, 0.17);
  EXPECT_EQ(info.recordings[3].split, Split::kVal);
}

TEST_F(ImportRoundTrip, H5pyReadsOurLayout) {
  auto script = *dir_ / "check.py";
  std::ofstream(script)
      << "import sys, h5py, numpy as np\n"
         "f = h5py.File(sys.argv[1], 'r')\n"
         "assert f.attrs['format'] == 'crossgait-dataset' and f.attrs['format_version'] == 2\n"
         "assert list(f.attrs['class_names']) == ['smooth', 'rough'], f.attrs['class_names']\n"
         "for c in ['smooth', 'rough']:\n"
         "    ts, im = f[c]['time_series'], f[c]['image']\n"
         "    assert ts.dtype == np.float32 and ts.shape == (82, 18, 100), (ts.dtype, ts.shape)\n"
         "    assert im.dtype == np.uint8 and im.shape == (82, 224, 224, 3), (im.dtype, im.shape)\n"
         "    assert f[c]['gait'].shape == (82, 2)\n"
         "assert abs(f['smooth']['time_series'][0, 0, 99] - 4.0) < 1e-4\n"
         "assert f['smooth']['image'][0, 0, 0, 2] == (7 * 80) % 256\n"
         "assert 'labels' in f and f['labels']['cost'].shape == (4,)\n"
         "assert list(f['recordings']['images'][:]) == [1, 1, 1, 1], f['recordings']['images'][:]\n";
  testing::run_python(script, {(*dir_ / "data.h5").string()});
}

std::string import_error(const std::filesystem::path& dir, const std::string& manifest_body) {
  try {
    import_dataset(load_manifest(write_manifest(dir, manifest_body)), dir / "out.h5",
                   {load_preset("paper"), nullptr});
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

TEST(Import, BadRecordingsGiveClearErrorsAndLeaveNoFile) {
  auto dir = testing::make_temp_dir("bad_import");
  std::ofstream(dir / "empty.bag");  // zero length
  auto e = import_error(dir, "  - {file: empty.bag, terrain: sand, gait: {step_height: 0.1, hip_splay: 0.1}}\n");
  EXPECT_NE(e.find("empty.bag"), std::string::npos) << e;
  write_bag(dir / "short.bag", 2.0);  // shorter than one 4 s window
  e = import_error(dir, "  - {file: short.bag, terrain: sand, gait: {step_height: 0.1, hip_splay: 0.1}}\n");
  EXPECT_NE(e.find("short.bag): gave no window"), std::string::npos) << e;
  e = import_error(dir, "  - {file: short.bag, terrain: sand, gait: {step_height: 0.1, hip_splay: 0.1},"
                        " topics: {imu: /vn100/imu}}\n");
  EXPECT_NE(e.find("/vn100/imu"), std::string::npos) << e;
  EXPECT_FALSE(std::filesystem::exists(dir / "out.h5"));
}

TEST(Import, NaNImuSamplesAreDroppedAndCounted) {
  auto dir = testing::make_temp_dir("nan_import");
  write_bag(dir / "nan.bag", 5.0, 1.0, /*nan_imu=*/30);
  auto report = import_dataset(
      load_manifest(write_manifest(dir, "  - {file: nan.bag, terrain: sand, gait: {step_height: 0.1, hip_splay: 0.1}}\n")),
      dir / "out.h5", {load_preset("paper"), nullptr});
  EXPECT_EQ(report.recordings[0].sync.imu_non_finite, 30u);
  EXPECT_GT(report.windows, 0u);
}

TEST(Import, GaitFromATopicWhenTheManifestGivesNoValues) {
  auto dir = testing::make_temp_dir("gait_topic");
  write_bag(dir / "steady.bag", 5.0, 1.0, 0, [](double) { return std::pair{0.21, 0.13}; });
  // The controller switched gait after 2 s: the whole file is not one trial, but [2.5, 5] is.
  write_bag(dir / "switch.bag", 6.5, 1.0, 0,
            [](double t) { return t < 2.0 ? std::pair{0.03, 0.05} : std::pair{0.30, 0.20}; });
  auto manifest = write_manifest(dir,
                                 "  - {file: steady.bag, terrain: grass, topics: {gait: /gait_parameters}}\n"
                                 "  - {file: switch.bag, terrain: sand, topics: {gait: /gait_parameters},"
                                 " time_range: [2.5, 6.5]}\n");
  auto report = import_dataset(load_manifest(manifest), dir / "out.h5", {load_preset("paper"), nullptr});
  EXPECT_GT(report.windows, 0u);
  DatasetReader reader(dir / "out.h5");
  ASSERT_EQ(reader.info().recordings.size(), 2u);
  // Stored as float32.
  EXPECT_NEAR(reader.info().recordings[0].gait.step_height, 0.21, 1e-6);
  EXPECT_NEAR(reader.info().recordings[0].gait.hip_splay, 0.13, 1e-6);
  EXPECT_NEAR(reader.info().recordings[1].gait.step_height, 0.30, 1e-6);
  EXPECT_NEAR(reader.info().recordings[1].gait.hip_splay, 0.20, 1e-6);

  auto e = import_error(dir, "  - {file: switch.bag, terrain: sand, topics: {gait: /gait_parameters}}\n");
  EXPECT_NE(e.find("switch.bag): the gait on '/gait_parameters' changes within the recording "
                   "(step height 0.0300..0.3000 m"),
            std::string::npos)
      << e;
  EXPECT_NE(e.find("time_range"), std::string::npos) << e;
  // A topic the bag does not hold is named, with the topics it does hold.
  e = import_error(dir, "  - {file: steady.bag, terrain: sand, topics: {gait: /gait}}\n");
  EXPECT_NE(e.find("'/gait'"), std::string::npos) << e;
  EXPECT_NE(e.find("/gait_parameters"), std::string::npos) << e;
  // Fixed values win over a default gait topic, so bags without one still import.
  write_bag(dir / "plain.bag", 5.0);
  std::ofstream(dir / "defaults.yaml")
      << "defaults: {topics: {gait: /gait_parameters}}\n"
         "recordings:\n"
         "  - {file: steady.bag, terrain: grass}\n"
         "  - {file: plain.bag, terrain: sand, gait: {step_height: 0.12, hip_splay: 0.09}}\n";
  report = import_dataset(load_manifest(dir / "defaults.yaml"), dir / "out2.h5", {load_preset("paper"), nullptr});
  EXPECT_EQ(report.recordings.size(), 2u);
}

TEST(Import, CommandLineImportInfoAndLabel) {
  auto dir = testing::make_temp_dir("cli_import");
  write_bag(dir / "a.bag", 5.0, 0.5);
  write_bag(dir / "b.bag", 5.0, 2.0);
  auto manifest = write_manifest(dir, "  - {file: a.bag, terrain: grass, gait: {step_height: 0.03, hip_splay: 0.05}}\n"
                                      "  - {file: b.bag, terrain: grass, gait: {step_height: 0.21, hip_splay: 0.05}}\n");
  const auto cli = testing::cli_path().string();
  auto r = testing::run_command(cli + " import --manifest " + manifest.string() + " --out " +
                                (dir / "d.h5").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("windows/s"), std::string::npos) << r.output;
  r = testing::run_command(cli + " dataset info " + (dir / "d.h5").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("grass"), std::string::npos);
  EXPECT_NE(r.output.find("effort/joint11"), std::string::npos) << r.output;
  r = testing::run_command(cli + " label " + (dir / "d.h5").string() + " --gamma 2");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("grass"), std::string::npos);
  EXPECT_TRUE(std::filesystem::exists(dir / "d.h5.labels" / "cost_grass.png"));
  EXPECT_TRUE(std::filesystem::exists(dir / "d.h5.labels" / "labels.csv"));
  DatasetReader reader(dir / "d.h5");
  EXPECT_DOUBLE_EQ(reader.info().labels->weights.gamma, 2.0);
}

}  // namespace
}  // namespace crossgait::data
