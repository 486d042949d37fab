// What the runtime soak (runtime_soak.cpp) and the node soak (node_soak.cpp) share: the random
// fault schedule, the simulated sensors it disturbs, the per-tick checks of the output and the
// samples of a process's memory, threads and file descriptors. The soaks differ only in how the
// samples reach the engine (called directly, or published over ROS to `crossgait node`).
#pragma once

#include <dirent.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <opencv2/core.hpp>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "crossgait/bundle/model_bundle.h"
#include "crossgait/config/config.h"
#include "crossgait/data/recording.h"
#include "crossgait/gait/gait_parameters.h"
#include "crossgait/runtime/engine.h"

namespace crossgait::soak {

enum class Fault {
  kNone,
  kCameraSilent,
  kCameraFrozen,
  kCameraGarbage,  // frames too small or empty
  kImuNonFinite,   // every IMU sample NaN or Inf
  kJointsMissing,  // joint states without one of the model's joints
  kJointsExtra,    // joint states with extra names (harmless)
  kImuBackwards,   // IMU stamps far behind the clock (dropped)
  kDuplicated,     // every sample sent twice with the same stamp (harmless)
  kRestartedClock, // every stamp and the tick clock restart near zero
  kCount
};

inline const char* fault_name(Fault f) {
  static const char* const names[] = {"none",          "camera_silent",  "camera_frozen", "camera_garbage",
                                      "imu_non_finite", "joints_missing", "joints_extra",  "imu_backwards",
                                      "duplicated",    "restarted_clock"};
  return names[static_cast<int>(f)];
}

// What the health must say once a fault has lasted past its timeout (kStarting: not checked).
inline runtime::Health expected_health(Fault f) {
  switch (f) {
    case Fault::kCameraSilent:
    case Fault::kCameraFrozen:
    case Fault::kCameraGarbage: return runtime::Health::kCameraLost;
    case Fault::kImuNonFinite:
    case Fault::kJointsMissing:
    case Fault::kImuBackwards: return runtime::Health::kProprioceptionLost;
    case Fault::kNone:
    case Fault::kJointsExtra:
    case Fault::kDuplicated: return runtime::Health::kNominal;
    default: return runtime::Health::kStarting;
  }
}

// Entries of a /proc folder (a process's task/ or fd/).
inline long count_entries(const std::string& folder) {
  long n = 0;
  if (DIR* d = ::opendir(folder.c_str())) {
    while (::readdir(d)) ++n;
    ::closedir(d);
  }
  return n - 2;  // . and ..
}

// Resident memory of a process ("self" or a pid), MiB.
inline double resident_mib(const std::string& pid = "self") {
  std::ifstream statm("/proc/" + pid + "/statm");
  long pages = 0, resident = 0;
  statm >> pages >> resident;
  return static_cast<double>(resident) * static_cast<double>(::sysconf(_SC_PAGESIZE)) / (1 << 20);
}

// An untrained bundle of the `small` preset: the faults, not the weights, are the point.
inline bundle::ModelBundle untrained_small_bundle() {
  auto b = bundle::ModelBundle::with_fresh_modules(load_preset("small"));
  b.classes = {"hard", "grass", "vegetation", "sand", "pebbles"};
  b.channel_names = {"acc/x", "acc/y", "acc/z", "gyro/x", "gyro/y", "gyro/z"};
  for (const char* leg : {"FL", "FR", "RL", "RR"}) {
    for (const char* joint : {"hip_abduction", "hip_flexion", "knee"}) {
      b.channel_names.push_back(std::string("effort/") + leg + "_" + joint);
    }
  }
  b.mean.assign(b.channel_names.size(), 0.f);
  b.std.assign(b.channel_names.size(), 1.f);
  for (const auto& c : b.classes) b.labels[c] = {0.12, 0.13};
  return b;
}

// The joint names of a bundle's effort channels.
inline std::vector<std::string> joint_names(const bundle::ModelBundle& model) {
  std::vector<std::string> joints;
  for (size_t c = 6; c < model.channel_names.size(); ++c) {
    const auto& n = model.channel_names[c];
    joints.push_back(n.rfind("effort/", 0) == 0 ? n.substr(7) : n);
  }
  return joints;
}

// Simulated sensors (IMU 250 Hz, joint states 125 Hz, camera 20 Hz) with faults injected at
// random: between stretches of 5-30 s of good data, half the time a fault of 1-10 s. The caller
// advances the clock a tick at a time and hands each due sample to the engine its own way.
class FaultySensors {
 public:
  FaultySensors(unsigned seed, std::vector<std::string> joints, int width, int height)
      : rng_(seed), joints_(std::move(joints)) {
    // A few distinct pictures, so that only the frozen-camera fault repeats one exactly.
    for (int k = 0; k < 8; ++k) {
      cv::Mat img(height, width, CV_8UC3);
      cv::randu(img, cv::Scalar::all(0), cv::Scalar::all(255));
      pictures_.push_back(img);
    }
  }

  double now() const { return t_; }
  Fault fault() const { return fault_; }
  double fault_start() const { return fault_start_; }
  double good_since() const { return good_since_; }

  // Starts the next fault (or stretch of good data) when the current one is over; a restarted
  // clock moves the time back near zero.
  void update_fault() {
    if (t_ < fault_end_) return;
    const bool was_bad = fault_ != Fault::kNone && expected_health(fault_) != runtime::Health::kNominal;
    if (fault_ != Fault::kNone || unit_(rng_) < 0.5) {
      fault_ = Fault::kNone;  // good data between faults
      fault_end_ = t_ + 5 + 25 * unit_(rng_);
    } else {
      fault_ = static_cast<Fault>(1 + rng_() % (static_cast<int>(Fault::kCount) - 1));
      fault_end_ = t_ + 1 + 9 * unit_(rng_);
    }
    fault_start_ = t_;
    if (was_bad || fault_ == Fault::kRestartedClock) good_since_ = t_;
    if (fault_ == Fault::kRestartedClock) {
      // The robot's clock starts again near zero: sensors and ticks alike.
      const double restart = 1.0 + unit_(rng_);
      fault_end_ = restart + (fault_end_ - t_);
      fault_start_ = good_since_ = restart;
      t_ = next_imu_ = next_joints_ = next_camera_ = restart;
    }
  }

  // The IMU samples due by now, each once or (duplicated fault) twice.
  template <class Send>
  void imu(Send&& send) {
    while (next_imu_ <= t_) {
      data::ImuSample s;
      s.stamp = next_imu_;
      s.linear_acceleration = {0.1 * std::sin(next_imu_), 0.05, 9.81 + 0.2 * unit_(rng_)};
      s.angular_velocity = {0.01 * unit_(rng_), 0.02 * std::cos(next_imu_), 0.0};
      if (fault_ == Fault::kImuNonFinite) {
        s.linear_acceleration[rng_() % 3] = unit_(rng_) < 0.5 ? NAN : INFINITY;
      }
      if (fault_ == Fault::kImuBackwards) s.stamp -= 0.5 + 0.4 * unit_(rng_);  // behind, not a clock jump
      send(s);
      if (fault_ == Fault::kDuplicated) send(s);
      next_imu_ += 1.0 / 250;
    }
  }

  // The joint states due by now.
  template <class Send>
  void joints(Send&& send) {
    while (next_joints_ <= t_) {
      data::JointStateSample s;
      s.stamp = next_joints_;
      s.names = joints_;
      for (size_t j = 0; j < joints_.size(); ++j) s.effort.push_back(5.0 * std::sin(next_joints_ + j) + unit_(rng_));
      if (fault_ == Fault::kJointsMissing) {
        const size_t drop = rng_() % s.names.size();
        s.names.erase(s.names.begin() + static_cast<long>(drop));
        s.effort.erase(s.effort.begin() + static_cast<long>(drop));
      }
      if (fault_ == Fault::kJointsExtra) {
        s.names.push_back("gripper");
        s.effort.push_back(1.0);
      }
      send(s);
      if (fault_ == Fault::kDuplicated) send(s);
      next_joints_ += 1.0 / 125;
    }
  }

  // The camera frames due by now (none while the camera is silent): garbage frames are empty,
  // 1 x 1, or of one channel.
  template <class Send>
  void camera(Send&& send) {
    while (next_camera_ <= t_) {
      if (fault_ != Fault::kCameraSilent) {
        data::CameraFrame f;
        f.stamp = next_camera_;
        if (fault_ == Fault::kCameraFrozen) {
          f.rgb = pictures_[0];
        } else if (fault_ == Fault::kCameraGarbage) {
          const int kind = static_cast<int>(rng_() % 3);
          f.rgb = kind == 0 ? cv::Mat() : kind == 1 ? cv::Mat(1, 1, CV_8UC3, cv::Scalar::all(7)) : cv::Mat(3, 2, CV_8UC1, cv::Scalar::all(9));
        } else {
          f.rgb = pictures_[static_cast<size_t>(1 + frame_index_++ % 7)];
        }
        send(f);
      }
      next_camera_ += 1.0 / 20;
    }
  }

  void advance(double dt) { t_ += dt; }
  // For a caller that keeps the clock itself (the node soak, on ROS time's nanosecond grid).
  void advance_to(double t) { t_ = t; }

 private:
  std::mt19937_64 rng_;
  std::uniform_real_distribution<double> unit_{0, 1};
  std::vector<std::string> joints_;
  std::vector<cv::Mat> pictures_;
  // Simulated time of the sensors and ticks.
  double t_ = 100.0, next_imu_ = t_, next_joints_ = t_, next_camera_ = t_;
  Fault fault_ = Fault::kNone;
  double fault_start_ = t_, fault_end_ = t_ + 30;  // start with 30 s of good data
  double good_since_ = t_;                          // when the data last became good
  int frame_index_ = 0;
};

// The soaks' command line: --ticks N, --seed S, --model DIR, --report-every N; the node soak
// also takes --minutes M (stop after M minutes of wall time, 0: no limit) and --cli PATH.
struct Options {
  uint64_t ticks = 1000000;
  unsigned seed = 1;
  std::string model;
  uint64_t report_every = 100000;
  double minutes = 0;
  std::string cli;
};

inline Options parse_options(int argc, char** argv, const char* program, bool node_options) {
  Options o;
  const std::string usage = std::string("usage: ") + program + " [--ticks N] [--seed S] [--model DIR] [--report-every N]" +
                            (node_options ? " [--minutes M] [--cli PATH]" : "");
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "%s: %s needs a value\n%s\n", program, a.c_str(), usage.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--ticks") o.ticks = std::stoull(value());
    else if (a == "--seed") o.seed = static_cast<unsigned>(std::stoul(value()));
    else if (a == "--model") o.model = value();
    else if (a == "--report-every") o.report_every = std::max<uint64_t>(1, std::stoull(value()));
    else if (node_options && a == "--minutes") o.minutes = std::stod(value());
    else if (node_options && a == "--cli") o.cli = value();
    else {
      std::fprintf(stderr, "%s: unknown argument '%s'\n%s\n", program, a.c_str(), usage.c_str());
      std::exit(2);
    }
  }
  return o;
}

// The checks of every tick's output, and their tallies.
struct TickChecks {
  TickChecks(const WindowConfig& w, const RuntimeConfig& r) : window(w), runtime(r) {}

  WindowConfig window;
  RuntimeConfig runtime;
  std::map<std::string, uint64_t> fault_ticks, health_misses, ticks_by_health;
  uint64_t non_finite = 0, out_of_bounds = 0, over_rate = 0, checked = 0;
  gait::GaitParameters previous{};
  bool has_previous = false;

  // Finite, inside the window's bounds, within its rate limit of the previous output; and the
  // health, once the fault's timeout (or the 4 s of history after good data returns) is well
  // past: a little slack for the vision thread, which runs as fast as it can.
  void check(const FaultySensors& sensors, const gait::GaitParameters& g, runtime::Health health) {
    const Fault fault = sensors.fault();
    const double t = sensors.now();
    ++ticks_by_health[runtime::health_name(health)];
    ++fault_ticks[fault_name(fault)];
    const WindowConfig& wc = window;
    if (!std::isfinite(g.step_height) || !std::isfinite(g.hip_splay)) ++non_finite;
    if (g.step_height < wc.step_height_min - 1e-9 || g.step_height > wc.step_height_max + 1e-9 ||
        g.hip_splay < wc.hip_splay_min - 1e-9 || g.hip_splay > wc.hip_splay_max + 1e-9) {
      ++out_of_bounds;
    }
    if (has_previous && (std::abs(g.step_height - previous.step_height) > wc.max_step_height_change + 1e-9 ||
                         std::abs(g.hip_splay - previous.hip_splay) > wc.max_hip_splay_change + 1e-9)) {
      ++over_rate;
    }
    previous = g;
    has_previous = true;
    const runtime::Health want = expected_health(fault);
    const double since = t - sensors.fault_start();
    bool due = false;
    if (want == runtime::Health::kCameraLost) due = since > runtime.camera_timeout_s + 0.5;
    if (want == runtime::Health::kProprioceptionLost) due = since > runtime.proprioception_timeout_s + 0.5;
    if (want == runtime::Health::kNominal) due = t - sensors.good_since() > 4.0 + runtime.camera_timeout_s + 1.0;
    if (due) {
      ++checked;
      if (health != want) ++health_misses[std::string(fault_name(fault)) + " -> " + runtime::health_name(health)];
    }
  }

  uint64_t misses() const {
    uint64_t n = 0;
    for (const auto& [k, v] : health_misses) n += v;
    return n;
  }
  bool outputs_ok() const { return non_finite == 0 && out_of_bounds == 0 && over_rate == 0 && misses() == 0; }

  void print() const {
    std::printf("ticks per fault:");
    for (const auto& [k, v] : fault_ticks) std::printf(" %s %llu", k.c_str(), static_cast<unsigned long long>(v));
    std::printf("\nticks per health:");
    for (const auto& [k, v] : ticks_by_health) std::printf(" %s %llu", k.c_str(), static_cast<unsigned long long>(v));
    std::printf("\nnon-finite outputs: %llu\noutside the window's bounds: %llu\nover the rate limit: %llu\n",
                static_cast<unsigned long long>(non_finite), static_cast<unsigned long long>(out_of_bounds),
                static_cast<unsigned long long>(over_rate));
    std::printf("health checked on %llu ticks, wrong on %llu", static_cast<unsigned long long>(checked),
                static_cast<unsigned long long>(misses()));
    for (const auto& [k, v] : health_misses) std::printf("; %s: %llu", k.c_str(), static_cast<unsigned long long>(v));
    std::printf("\n");
  }
};

// A process's resident memory, threads and file descriptors: recorded once after the warm-up,
// then the highest values sampled later.
struct ResourceWatch {
  explicit ResourceWatch(std::string process = "self") : pid(std::move(process)) {}

  std::string pid;
  double rss_after_warmup = 0, rss_max = 0;
  long threads_after_warmup = 0, fds_after_warmup = 0, threads_max = 0, fds_max = 0;

  void at_warmup() {
    rss_after_warmup = rss_max = resident_mib(pid);
    threads_after_warmup = threads_max = count_entries("/proc/" + pid + "/task");
    fds_after_warmup = fds_max = count_entries("/proc/" + pid + "/fd");
  }
  void sample() {
    rss_max = std::max(rss_max, resident_mib(pid));
    threads_max = std::max(threads_max, count_entries("/proc/" + pid + "/task"));
    fds_max = std::max(fds_max, count_entries("/proc/" + pid + "/fd"));
  }
  bool flat() const { return threads_max <= threads_after_warmup && fds_max <= fds_after_warmup; }
  void print(uint64_t warmup_tick) const {
    std::printf("after warm-up (tick %llu): RSS %.1f MiB, at most %.1f MiB later (growth %.1f MiB); threads %ld, at most %ld; "
                "file descriptors %ld, at most %ld\n",
                static_cast<unsigned long long>(warmup_tick), rss_after_warmup, rss_max, rss_max - rss_after_warmup,
                threads_after_warmup, threads_max, fds_after_warmup, fds_max);
  }
};

}  // namespace crossgait::soak
