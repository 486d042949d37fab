// CSV recordings (one file per sensor, each at its own rate) through the manifest and the importer:
// linear signals must come out of the resampled windows exactly; bad files name the file, line
// and column; implausible units are warned about.
#include "crossgait/data/csv_recording.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>

#include "crossgait/data/dataset.h"
#include "crossgait/data/importer.h"
#include "crossgait/data/manifest.h"
#include "crossgait/testing/test_support.h"

namespace crossgait::data {
namespace {

namespace fs = std::filesystem;

constexpr double kT0 = 50.0;  // s, the logs' first time stamp

// The known signals, functions of the time since kT0. Linear: interpolation reproduces them.
double acc_x(double t) { return 0.5 + 0.25 * t; }
double acc_z(double t) { return 9.81 - 0.01 * t; }
double gyro_y(double t) { return 0.2 - 0.003 * t; }
double motor(int m, double t) { return (m + 1) * 0.7 * t - 2.0 * m; }

// IMU at 100 Hz, four motor channels at 40 Hz, `seconds` long; `edit` may change the text.
void write_logs(const fs::path& dir, const std::string& stem, double seconds,
                const std::function<void(std::string& imu, std::string& motors)>& edit = nullptr) {
  std::string imu = "time,ax,ay,az,wx,wy,wz\n", motors = "t,curL,curR,velL,velR\n";
  char line[256];
  for (int k = 0; k <= seconds * 100; ++k) {
    const double t = k / 100.0;
    std::snprintf(line, sizeof line, "%.6f,%.9g,0,%.9g,0,%.9g,0.1\n", kT0 + t, acc_x(t), acc_z(t), gyro_y(t));
    imu += line;
  }
  for (int k = 0; k <= seconds * 40; ++k) {
    const double t = k / 40.0;
    std::snprintf(line, sizeof line, "%.6f,%.9g,%.9g,%.9g,%.9g\n", kT0 + t, motor(0, t), motor(1, t), motor(2, t),
                  motor(3, t));
    motors += line;
  }
  if (edit) edit(imu, motors);
  std::ofstream(dir / ("imu_" + stem + ".csv")) << imu;
  std::ofstream(dir / ("motors_" + stem + ".csv")) << motors;
}

const char* const kDefaults =
    "defaults:\n"
    "  imu: {time: time, acc: [ax, ay, az], gyro: [wx, wy, wz]}\n"
    "  proprio: {time: t, channels: [curL, curR, velL, velR]}\n";

std::string entry(const std::string& stem, const std::string& terrain, const std::string& split) {
  return "  - imu: {file: imu_" + stem + ".csv}\n    proprio: {file: motors_" + stem + ".csv}\n    terrain: " +
         terrain + "\n    gait: none\n    split: " + split + "\n";
}

Config import_config() {
  Config c;
  c.ts.sample_rate_hz = 25;
  c.ts.window = 100;
  return c;
}

std::string import_error(const fs::path& manifest) {
  try {
    import_dataset(load_manifest(manifest), manifest.parent_path() / "out.h5", {import_config(), nullptr});
  } catch (const RecordingError& e) {
    return e.what();
  }
  return "";
}

TEST(CsvRecording, TwoRatesResampleToTheExactLinearSignalsWithoutCameraOrGait) {
  const auto dir = testing::make_temp_dir("csv_import");
  write_logs(dir, "a", 10.0);
  write_logs(dir, "b", 10.0);
  std::ofstream(dir / "m.yaml") << kDefaults << "  window_every: 0.5\nrecordings:\n"
                                << entry("a", "gravel", "train") << entry("b", "asphalt", "test");
  const auto report = import_dataset(load_manifest(dir / "m.yaml"), dir / "out.h5", {import_config(), nullptr});
  ASSERT_EQ(report.recordings.size(), 2u);
  EXPECT_FALSE(report.recordings[0].camera);
  EXPECT_TRUE(report.labels.rows.empty());  // no recording has a gait
  // No gait, and no validation recording of either terrain: both said.
  ASSERT_EQ(report.warnings.size(), 2u);
  EXPECT_NE(report.warnings[0].find("no gait labels"), std::string::npos) << report.warnings[0];
  EXPECT_NE(report.warnings[1].find("no validation recording of"), std::string::npos) << report.warnings[1];
  EXPECT_NE(report.warnings[1].find("asphalt"), std::string::npos) << report.warnings[1];
  EXPECT_TRUE(report.recordings[0].warnings.empty()) << report.recordings[0].warnings[0];
  EXPECT_NE(report.recordings[0].summary().find("proprioception rows"), std::string::npos)
      << report.recordings[0].summary();
  // Both streams cover [0, 10] s: window ends at 3.96 s + 0.5 s k up to 10 s: 13 of them.
  EXPECT_EQ(report.recordings[0].windows, 13u) << report.recordings[0].summary();

  DatasetReader reader(dir / "out.h5");
  const auto& info = reader.info();
  EXPECT_EQ(info.channels, 10);
  EXPECT_EQ(info.channel_names, (std::vector<std::string>{"acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z",
                                                          "curL", "curR", "velL", "velR"}));
  EXPECT_FALSE(info.images);
  EXPECT_FALSE(info.labels.has_value());
  ASSERT_EQ(info.recordings.size(), 2u);
  EXPECT_FALSE(info.recordings[0].images);
  EXPECT_TRUE(std::isnan(info.recordings[0].gait.step_height));
  EXPECT_EQ(info.classes, (std::vector<std::string>{"gravel", "asphalt"}));

  std::vector<float> ts(10 * 100);
  for (int w : {0, 7, 12}) {
    reader.read(0, w, ts.data(), nullptr);
    const double end = 3.96 + 0.5 * w;  // s since kT0
    for (int k = 0; k < 100; k += 9) {
      const double t = end - (99 - k) / 25.0;
      EXPECT_NEAR(ts[0 * 100 + k], acc_x(t), 2e-5) << "window " << w << " sample " << k;
      EXPECT_NEAR(ts[2 * 100 + k], acc_z(t), 2e-5);
      EXPECT_NEAR(ts[4 * 100 + k], gyro_y(t), 2e-6);
      EXPECT_NEAR(ts[5 * 100 + k], 0.1, 1e-6);
      for (int m = 0; m < 4; ++m) EXPECT_NEAR(ts[(6 + m) * 100 + k], motor(m, t), 2e-5) << "motor " << m;
    }
  }
  // h5py, an independent reader, sees the same: no image datasets, the windows' values, no labels.
  std::ofstream(dir / "check.py")
      << "import sys, h5py, numpy as np\n"
         "f = h5py.File(sys.argv[1], 'r')\n"
         "assert f.attrs['format_version'] == 2\n"
         "assert 'image' not in f['gravel'] and 'labels' not in f, list(f['gravel'].keys())\n"
         "assert f['gravel']['time_series'].shape == (13, 10, 100)\n"
         "assert list(f['recordings']['images'][:]) == [0, 0]\n"
         "assert np.isnan(f['recordings']['gait'][:]).all()\n"
         "t = 3.96 + 0.5 * 12 - (99 - np.arange(100)) / 25.0\n"
         "assert np.allclose(f['gravel']['time_series'][12, 9], 4 * 0.7 * t - 6.0, atol=2e-5)\n"
         "assert np.allclose(f['gravel']['stamp'][:], 50.0 + 3.96 + 0.5 * np.arange(13))\n";
  testing::run_python(dir / "check.py", {(dir / "out.h5").string()});

  std::vector<uint8_t> image(224 * 224 * 3);
  try {
    reader.read(0, 0, nullptr, image.data());
    FAIL() << "read an image from a dataset without images";
  } catch (const DatasetError& e) {
    EXPECT_NE(std::string(e.what()).find("no camera images"), std::string::npos) << e.what();
  }
}

TEST(CsvRecording, BadFilesNameTheFileLineAndColumn) {
  const auto dir = testing::make_temp_dir("csv_errors");
  const auto expect_error = [&](const std::function<void(std::string&, std::string&)>& edit,
                                const std::vector<std::string>& parts) {
    write_logs(dir, "a", 6.0, edit);
    std::ofstream(dir / "m.yaml") << kDefaults << "recordings:\n" << entry("a", "gravel", "train");
    const auto error = import_error(dir / "m.yaml");
    ASSERT_FALSE(error.empty()) << "no error for " << parts[0];
    for (const auto& p : parts) EXPECT_NE(error.find(p), std::string::npos) << error;
  };
  const auto replace_line = [](std::string& text, int line, const std::string& with) {
    size_t at = 0;
    for (int l = 1; l < line; ++l) at = text.find('\n', at) + 1;
    text.replace(at, text.find('\n', at) - at, with);
  };
  // A column the manifest names is not in the header.
  expect_error([](std::string& imu, std::string&) { imu.replace(0, imu.find('\n'), "time,ax,ay,az,gx,wy,wz"); },
               {"imu_a.csv:1", "no column 'wx'", "time, ax, ay, az, gx, wy, wz"});
  // A cell that is not a number: line 6 (the header is line 1), column az.
  expect_error([&](std::string& imu, std::string&) { replace_line(imu, 6, "50.04,0.51,0,9.8O,0,0.2,0.1"); },
               {"imu_a.csv:6, column 'az'", "'9.8O' is not a number"});
  // A row with a field missing in the middle of the file.
  expect_error([&](std::string&, std::string& motors) { replace_line(motors, 30, "50.7,1,2,3"); },
               {"motors_a.csv:30", "4 fields where the header has 5"});
  // An empty time.
  expect_error([&](std::string&, std::string& motors) { replace_line(motors, 12, ",1,2,3,4"); },
               {"motors_a.csv:12, column 't'", "time is empty"});
  // A missing file is a manifest error naming the recording.
  std::ofstream(dir / "m2.yaml") << kDefaults << "recordings:\n" << entry("zz", "gravel", "train");
  try {
    load_manifest(dir / "m2.yaml");
    FAIL();
  } catch (const RecordingError& e) {
    EXPECT_NE(std::string(e.what()).find("imu_zz.csv"), std::string::npos) << e.what();
  }
}

TEST(CsvRecording, CutLastLinesRepeatedAndBackwardTimesAreCountedWithTheirLine) {
  const auto dir = testing::make_temp_dir("csv_counts");
  write_logs(dir, "a", 6.0, [](std::string& imu, std::string& motors) {
    imu += "56.01,0.5";  // the logger stopped mid-line: no newline, fields missing
    // Line 5 repeats line 4's time; line 9 goes back before line 8.
    size_t at = 0;
    std::vector<size_t> starts;
    for (int l = 1; l <= 9; ++l) starts.push_back(at), at = motors.find('\n', at) + 1;
    const auto time_of = [&](int l) { return motors.substr(starts[l - 1], motors.find(',', starts[l - 1]) - starts[l - 1]); };
    const std::string t4 = time_of(4), t7 = time_of(7);
    motors.replace(starts[8], time_of(9).size(), t7);  // line 9 (later first, offsets stay valid)
    motors.replace(starts[4], time_of(5).size(), t4);  // line 5
  });
  CsvRecording rec;
  rec.imu = {dir / "imu_a.csv", "time", {"ax", "ay", "az", "wx", "wy", "wz"}, ','};
  rec.proprio = {dir / "motors_a.csv", "t", {"curL", "curR", "velL", "velR"}, ','};
  uint64_t imu_rows = 0, motor_rows = 0;
  const auto reports = read_csv_recording(rec, {nullptr, [&](const ImuSample&) { ++imu_rows; },
                                                [&](const JointStateSample& s) {
                                                  EXPECT_EQ(s.names, rec.proprio.columns);
                                                  ++motor_rows;
                                                }});
  ASSERT_EQ(reports.size(), 2u);
  EXPECT_EQ(reports[0].truncated_last_line, 1u);
  EXPECT_EQ(reports[0].rows, 601u);
  EXPECT_EQ(imu_rows, 601u);
  EXPECT_EQ(reports[1].repeated_times, 1u);
  EXPECT_EQ(reports[1].first_repeated_line, 5u);
  EXPECT_EQ(reports[1].backward_times, 1u);
  EXPECT_EQ(reports[1].first_backward_line, 9u);
  EXPECT_EQ(motor_rows, 241u);
  EXPECT_NE(reports[1].summary().find("first at line 9"), std::string::npos) << reports[1].summary();
}

TEST(CsvRecording, ImplausibleUnitsAreWarnedAboutNamingTheColumns) {
  const auto dir = testing::make_temp_dir("csv_units");
  // The gyroscope in deg/s (a 60 deg/s turn), the accelerometer in g, the time in milliseconds.
  std::string imu = "ms,ax,ay,az,wx,wy,wz\n";
  char line[128];
  for (int k = 0; k < 400; ++k) {
    std::snprintf(line, sizeof line, "%d,0.01,0.02,1.0,0,0,%g\n", 10 * k, 60.0 * std::sin(k / 50.0));
    imu += line;
  }
  std::ofstream(dir / "imu.csv") << imu;
  std::ofstream(dir / "m.csv") << "t,c\n0,1\n1,2\n";
  CsvRecording rec;
  rec.imu = {dir / "imu.csv", "ms", {"ax", "ay", "az", "wx", "wy", "wz"}, ','};
  rec.proprio = {dir / "m.csv", "t", {"c"}, ','};
  const auto reports = read_csv_recording(rec, {});
  const auto& w = reports[0].warnings;
  ASSERT_EQ(w.size(), 3u);
  EXPECT_NE(w[0].find("ax, ay, az"), std::string::npos) << w[0];
  EXPECT_NE(w[0].find("in g?"), std::string::npos) << w[0];
  EXPECT_NE(w[1].find("wx, wy, wz"), std::string::npos) << w[1];
  EXPECT_NE(w[1].find("deg/s"), std::string::npos) << w[1];
  EXPECT_NE(w[2].find("column ms"), std::string::npos) << w[2];
  EXPECT_NE(w[2].find("seconds"), std::string::npos) << w[2];
}

TEST(CsvRecording, ManifestMistakesAndChannelSetsThatDisagreeAreClearErrors) {
  const auto dir = testing::make_temp_dir("csv_manifest");
  write_logs(dir, "a", 6.0);
  write_logs(dir, "b", 6.0, [](std::string&, std::string& motors) {
    motors.replace(0, motors.find('\n'), "t,curL,curR,velL,velX");
  });
  const auto manifest_error = [&](const std::string& text) {
    std::ofstream(dir / "m.yaml") << text;
    try {
      load_manifest(dir / "m.yaml");
    } catch (const RecordingError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(manifest_error("recordings:\n  - {file: imu_a.csv, imu: {file: imu_a.csv}, terrain: x, gait: none}\n")
                .find("either 'file'"),
            std::string::npos);
  EXPECT_NE(manifest_error("recordings:\n  - {imu: {file: imu_a.csv, acc: [a, b, c], gyro: [d, e, f]}, terrain: x, "
                           "gait: none}\n")
                .find("needs both 'imu' and 'proprio'"),
            std::string::npos);
  EXPECT_NE(manifest_error(std::string(kDefaults) + "recordings:\n  - {imu: {file: imu_a.csv}, proprio: {file: "
                           "motors_a.csv}, terrain: x}\n")
                .find("'none' for a recording without gait"),
            std::string::npos);
  EXPECT_NE(manifest_error("recordings:\n  - {imu: {file: imu_a.csv, acc: [a, b], gyro: [d, e, f]}, proprio: {file: "
                           "motors_a.csv, channels: [c]}, terrain: x, gait: none}\n")
                .find("three columns each"),
            std::string::npos);
  EXPECT_NE(manifest_error(std::string(kDefaults) + "recordings:\n  - {imu: {file: imu_a.csv}, proprio: {file: "
                           "motors_a.csv}, terrain: x, gait: none, gait_cost: true}\n")
                .find("needs a gait"),
            std::string::npos);

  // Keys given per recording override the defaults'; a tab delimiter, quoted or not.
  std::ofstream(dir / "m.yaml") << kDefaults << "recordings:\n  - {imu: {file: imu_a.csv, delimiter: ';'}, proprio: "
                                   "{file: motors_a.csv, delimiter: \"\\t\", channels: [velR]}, terrain: x, gait: none}\n"
                                   "  - {imu: {file: imu_a.csv, delimiter: \\t}, proprio: {file: motors_a.csv}, terrain: x, "
                                   "gait: none}\n";
  const auto parsed = load_manifest(dir / "m.yaml");
  ASSERT_TRUE(parsed.recordings[0].csv.has_value());
  EXPECT_EQ(parsed.recordings[0].csv->imu.delimiter, ';');
  EXPECT_EQ(parsed.recordings[0].csv->imu.time, "time");
  EXPECT_EQ(parsed.recordings[0].csv->proprio.delimiter, '\t');
  EXPECT_EQ(parsed.recordings[0].csv->proprio.columns, std::vector<std::string>{"velR"});
  EXPECT_EQ(parsed.recordings[1].csv->imu.delimiter, '\t');
  EXPECT_EQ(parsed.recordings[1].csv->proprio.columns.size(), 4u);
  EXPECT_FALSE(parsed.recordings[1].has_camera());
  EXPECT_FALSE(parsed.recordings[1].gait_cost);

  // The second recording's fourth motor column has another name: its channels differ.
  std::ofstream(dir / "two.yaml") << "defaults:\n  imu: {time: time, acc: [ax, ay, az], gyro: [wx, wy, wz]}\n"
                                     "recordings:\n"
                                     "  - {imu: {file: imu_a.csv}, proprio: {file: motors_a.csv, time: t, channels: "
                                     "[curL, curR, velL, velR]}, terrain: x, gait: none, split: train}\n"
                                     "  - {imu: {file: imu_b.csv}, proprio: {file: motors_b.csv, time: t, channels: "
                                     "[curL, curR, velL, velX]}, terrain: y, gait: none, split: train}\n";
  const auto error = import_error(dir / "two.yaml");
  EXPECT_NE(error.find("recording 1"), std::string::npos) << error;
  EXPECT_NE(error.find("velX"), std::string::npos) << error;
  EXPECT_NE(error.find("velR"), std::string::npos) << error;
  EXPECT_NE(error.find("one channel set"), std::string::npos) << error;
}

}  // namespace
}  // namespace crossgait::data
