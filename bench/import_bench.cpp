// Import throughput on a generated 10-minute recording (ROS 1 bag, lz4): camera 20 Hz at
// 320x240 (a moving gradient, so the bag stays a few hundred MB), IMU 200 Hz, 12 joint efforts 100 Hz. Reports windows/s and MB/s of `import_dataset`
// (median of 3 runs) against the reference of only reading the bag's messages (decode, no
// resampling, cropping or HDF5), measured in the same run.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <vector>

#include "crossgait/config/config.h"
#include "crossgait/data/importer.h"
#include "crossgait/data/ros1_bag_writer.h"

using namespace crossgait;

namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

void write_recording(const std::filesystem::path& file, double minutes) {
  data::Ros1BagWriter bag(file, data::BagCompression::kLz4);
  const double seconds = minutes * 60;
  cv::Mat frame(240, 320, CV_8UC3);
  for (int k = 0; k <= seconds * 200; ++k) {
    const double t = k / 200.0;
    bag.write_imu("/imu", {t, {0.1 * std::sin(t), 0.0, 9.81 + std::sin(7 * t)}, {0.0, 0.0, 0.3}});
  }
  for (int k = 0; k <= seconds * 100; ++k) {
    data::JointStateSample j{k / 100.0, {}, {}};
    for (int i = 0; i < 12; ++i) {
      j.names.push_back("j" + std::to_string(i));
      j.effort.push_back(std::sin(k * 0.01 + i));
    }
    bag.write_joints("/joint_states", j);
  }
  for (int f = 0; f <= seconds * 20; ++f) {
    for (int y = 0; y < frame.rows; ++y) {
      for (int x = 0; x < frame.cols; ++x) {
        frame.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uint8_t>(x + f), static_cast<uint8_t>(y),
                                              static_cast<uint8_t>(f));
      }
    }
    bag.write_camera("/camera/image_raw", {f / 20.0, frame});
  }
  bag.close();
}

}  // namespace

int main(int argc, char** argv) {
  const double minutes = argc > 1 ? std::atof(argv[1]) : 10.0;
  auto dir = std::filesystem::temp_directory_path() / "crossgait_import_bench";
  std::filesystem::create_directories(dir);
  auto bag = dir / "recording.bag";
  std::printf("generating a %.1f-minute recording ...\n", minutes);
  write_recording(bag, minutes);
  const double megabytes = std::filesystem::file_size(bag) / 1e6;
  std::ofstream(dir / "manifest.yaml")
      << "recordings:\n  - {file: recording.bag, terrain: grass, gait: {step_height: 0.1, hip_splay: 0.1}}\n";
  auto manifest = data::load_manifest(dir / "manifest.yaml");
  data::ImportOptions options{load_preset("paper"), nullptr};

  std::vector<double> read_times, import_times;
  uint64_t windows = 0, messages = 0;
  for (int run = 0; run < 3; ++run) {
    auto t0 = std::chrono::steady_clock::now();
    messages = 0;
    data::open_recording(bag)->read({}, {[&](data::CameraFrame&&) { ++messages; },
                                         [&](const data::ImuSample&) { ++messages; },
                                         [&](const data::JointStateSample&) { ++messages; }});
    read_times.push_back(seconds_since(t0));
    t0 = std::chrono::steady_clock::now();
    windows = data::import_dataset(manifest, dir / "data.h5", options).windows;
    import_times.push_back(seconds_since(t0));
  }
  const double read_s = median(read_times), import_s = median(import_times);
  std::printf("recording: %.1f MB, %llu messages; dataset: %llu windows\n", megabytes,
              static_cast<unsigned long long>(messages), static_cast<unsigned long long>(windows));
  std::printf("%-34s %9s %12s %9s\n", "", "median s", "windows/s", "MB/s");
  std::printf("%-34s %9.2f %12s %9.1f\n", "read messages only (reference)", read_s, "-", megabytes / read_s);
  std::printf("%-34s %9.2f %12.0f %9.1f\n", "import (2 passes, crop, HDF5)", import_s, windows / import_s,
              megabytes / import_s);
  std::printf("import / read-only time: %.2f\n", import_s / read_s);
  std::filesystem::remove_all(dir);
  return 0;
}
