// The runtime engine's soak: drives it for many ticks (simulated sensor time, as fast as it runs)
// with faults injected at random, and checks on every tick what the robot relies on:
//   - the gait is finite, inside the dynamic window's bounds and within its rate limit;
//   - the health names the fault once its timeout has passed (camera silent, frozen or sending
//     garbage: camera_lost; IMU NaN/Inf bursts, joint states missing a joint, IMU stamps going
//     backwards: proprioception_lost), and is nominal again once the data is good;
//   - resident memory, threads and file descriptors stay flat after the warm-up.
//
//   crossgait_soak_runtime [--ticks N] [--seed S] [--model DIR] [--report-every N]
//
// Without --model it soaks an untrained bundle of the `small` preset (the faults, not the
// weights, are the point). Prints a progress line per --report-every ticks on stderr and the
// summary on stdout; exit status 1 if any check failed.
#include <dirent.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "crossgait/bundle/model_bundle.h"
#include "crossgait/config/config.h"
#include "crossgait/runtime/engine.h"

namespace {

using namespace crossgait;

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
const char* fault_name(Fault f) {
  static const char* const names[] = {"none",          "camera_silent",  "camera_frozen", "camera_garbage",
                                      "imu_non_finite", "joints_missing", "joints_extra",  "imu_backwards",
                                      "duplicated",    "restarted_clock"};
  return names[static_cast<int>(f)];
}

// What the health must say once a fault has lasted past its timeout (kStarting: not checked).
runtime::Health expected_health(Fault f) {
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

long count_entries(const char* folder) {
  long n = 0;
  if (DIR* d = ::opendir(folder)) {
    while (::readdir(d)) ++n;
    ::closedir(d);
  }
  return n - 2;  // . and ..
}

double resident_mib() {
  std::ifstream statm("/proc/self/statm");
  long pages = 0, resident = 0;
  statm >> pages >> resident;
  return static_cast<double>(resident) * static_cast<double>(::sysconf(_SC_PAGESIZE)) / (1 << 20);
}

struct Options {
  uint64_t ticks = 1000000;
  unsigned seed = 1;
  std::string model;
  uint64_t report_every = 100000;
};

Options parse(int argc, char** argv) {
  Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "crossgait_soak_runtime: %s needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--ticks") o.ticks = std::stoull(value());
    else if (a == "--seed") o.seed = static_cast<unsigned>(std::stoul(value()));
    else if (a == "--model") o.model = value();
    else if (a == "--report-every") o.report_every = std::max<uint64_t>(1, std::stoull(value()));
    else {
      std::fprintf(stderr, "usage: crossgait_soak_runtime [--ticks N] [--seed S] [--model DIR] [--report-every N]\n");
      std::exit(2);
    }
  }
  return o;
}

bundle::ModelBundle untrained_small_bundle() {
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

}  // namespace

int main(int argc, char** argv) {
  const Options o = parse(argc, argv);
  bundle::ModelBundle model = o.model.empty() ? untrained_small_bundle() : bundle::load_model_bundle(o.model);
  const RuntimeConfig rc = model.config.runtime;
  const WindowConfig wc = model.config.window;
  std::vector<std::string> joints;
  for (size_t c = 6; c < model.channel_names.size(); ++c) {
    const auto& n = model.channel_names[c];
    joints.push_back(n.rfind("effort/", 0) == 0 ? n.substr(7) : n);
  }
  runtime::Engine engine(std::move(model));

  std::mt19937_64 rng(o.seed);
  std::uniform_real_distribution<double> unit(0, 1);
  const double dt = 1.0 / rc.control_rate_hz;
  const double imu_dt = 1.0 / 250, joints_dt = 1.0 / 125, camera_dt = 1.0 / 20;
  // A few distinct pictures, so that only the frozen-camera fault repeats one exactly.
  std::vector<cv::Mat> pictures;
  for (int k = 0; k < 8; ++k) {
    cv::Mat img(480, 640, CV_8UC3);
    cv::randu(img, cv::Scalar::all(0), cv::Scalar::all(255));
    pictures.push_back(img);
  }

  // Simulated time of the sensors; `offset` moves when the clock restarts.
  double t = 100.0, next_imu = t, next_joints = t, next_camera = t;
  Fault fault = Fault::kNone;
  double fault_start = t, fault_end = t + 30;  // start with 30 s of good data
  double good_since = t;                        // when the data last became good
  std::map<std::string, uint64_t> fault_ticks, health_misses, ticks_by_health;
  uint64_t non_finite = 0, out_of_bounds = 0, over_rate = 0, checked = 0;
  gait::GaitParameters previous{};
  bool has_previous = false;
  int frame_index = 0;
  double rss_after_warmup = 0, rss_max = 0;
  long threads_after_warmup = 0, fds_after_warmup = 0, threads_max = 0, fds_max = 0;
  const auto wall_start = std::chrono::steady_clock::now();
  const uint64_t warmup = std::min<uint64_t>(o.ticks / 10, 20000);

  for (uint64_t tick = 0; tick < o.ticks; ++tick) {
    if (t >= fault_end) {
      const bool was_bad = fault != Fault::kNone && expected_health(fault) != runtime::Health::kNominal;
      if (fault != Fault::kNone || unit(rng) < 0.5) {
        fault = Fault::kNone;  // good data between faults
        fault_end = t + 5 + 25 * unit(rng);
      } else {
        fault = static_cast<Fault>(1 + rng() % (static_cast<int>(Fault::kCount) - 1));
        fault_end = t + 1 + 9 * unit(rng);
      }
      fault_start = t;
      if (was_bad || fault == Fault::kRestartedClock) good_since = t;
      if (fault == Fault::kRestartedClock) {
        // The robot's clock starts again near zero: sensors and ticks alike.
        const double restart = 1.0 + unit(rng);
        fault_end = restart + (fault_end - t);
        fault_start = good_since = restart;
        t = next_imu = next_joints = next_camera = restart;
      }
    }
    // The sensors up to this tick.
    while (next_imu <= t) {
      data::ImuSample s;
      s.stamp = next_imu;
      s.linear_acceleration = {0.1 * std::sin(next_imu), 0.05, 9.81 + 0.2 * unit(rng)};
      s.angular_velocity = {0.01 * unit(rng), 0.02 * std::cos(next_imu), 0.0};
      if (fault == Fault::kImuNonFinite) {
        s.linear_acceleration[rng() % 3] = unit(rng) < 0.5 ? NAN : INFINITY;
      }
      if (fault == Fault::kImuBackwards) s.stamp -= 0.5 + 0.4 * unit(rng);  // behind, not a clock jump
      engine.on_imu(s);
      if (fault == Fault::kDuplicated) engine.on_imu(s);
      next_imu += imu_dt;
    }
    while (next_joints <= t) {
      data::JointStateSample s;
      s.stamp = next_joints;
      s.names = joints;
      for (size_t j = 0; j < joints.size(); ++j) s.effort.push_back(5.0 * std::sin(next_joints + j) + unit(rng));
      if (fault == Fault::kJointsMissing) {
        const size_t drop = rng() % s.names.size();
        s.names.erase(s.names.begin() + static_cast<long>(drop));
        s.effort.erase(s.effort.begin() + static_cast<long>(drop));
      }
      if (fault == Fault::kJointsExtra) {
        s.names.push_back("gripper");
        s.effort.push_back(1.0);
      }
      engine.on_joints(s);
      if (fault == Fault::kDuplicated) engine.on_joints(s);
      next_joints += joints_dt;
    }
    while (next_camera <= t) {
      if (fault != Fault::kCameraSilent) {
        data::CameraFrame f;
        f.stamp = next_camera;
        if (fault == Fault::kCameraFrozen) {
          f.rgb = pictures[0];
        } else if (fault == Fault::kCameraGarbage) {
          const int kind = static_cast<int>(rng() % 3);
          f.rgb = kind == 0 ? cv::Mat() : kind == 1 ? cv::Mat(1, 1, CV_8UC3, cv::Scalar::all(7)) : cv::Mat(3, 2, CV_8UC1);
        } else {
          f.rgb = pictures[static_cast<size_t>(1 + frame_index++ % 7)];
        }
        engine.on_camera(f);
        // Sensor time runs here many times faster than on the robot; waiting for the encoder
        // keeps its latency (milliseconds, against a 50 ms frame period on the robot) from
        // turning into seconds of sensor time.
        engine.wait_for_vision();
      }
      next_camera += camera_dt;
    }

    const auto out = engine.tick(t);
    const auto& g = out.gait;
    ++ticks_by_health[runtime::health_name(out.health)];
    ++fault_ticks[fault_name(fault)];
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
    // The health, once the fault's timeout (or the 4 s of history after good data returns) is
    // well past: a little slack for the vision thread, which runs as fast as it can.
    const runtime::Health want = expected_health(fault);
    const double since = t - fault_start;
    bool check = false;
    if (want == runtime::Health::kCameraLost) check = since > rc.camera_timeout_s + 0.5;
    if (want == runtime::Health::kProprioceptionLost) check = since > rc.proprioception_timeout_s + 0.5;
    if (want == runtime::Health::kNominal) check = t - good_since > 4.0 + rc.camera_timeout_s + 1.0;
    if (check) {
      ++checked;
      if (out.health != want) ++health_misses[std::string(fault_name(fault)) + " -> " + runtime::health_name(out.health)];
    }

    if (tick == warmup) {
      rss_after_warmup = resident_mib();
      threads_after_warmup = count_entries("/proc/self/task");
      fds_after_warmup = count_entries("/proc/self/fd");
    }
    if (tick > warmup && tick % 1000 == 0) {
      rss_max = std::max(rss_max, resident_mib());
      threads_max = std::max(threads_max, count_entries("/proc/self/task"));
      fds_max = std::max(fds_max, count_entries("/proc/self/fd"));
    }
    if ((tick + 1) % o.report_every == 0) {
      const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
      std::fprintf(stderr, "tick %llu: %.0f s wall, RSS %.1f MiB, non-finite %llu, out of bounds %llu, over rate %llu\n",
                   static_cast<unsigned long long>(tick + 1), wall, resident_mib(),
                   static_cast<unsigned long long>(non_finite), static_cast<unsigned long long>(out_of_bounds),
                   static_cast<unsigned long long>(over_rate));
    }
    t += dt;
  }
  engine.wait_for_vision();
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  uint64_t misses = 0;
  for (const auto& [k, v] : health_misses) misses += v;
  const auto stats = engine.stats();

  std::printf("soak: %llu ticks (%.0f s of sensor time) in %.0f s wall, seed %u\n",
              static_cast<unsigned long long>(o.ticks), static_cast<double>(o.ticks) * dt, wall, o.seed);
  std::printf("ticks per fault:");
  for (const auto& [k, v] : fault_ticks) std::printf(" %s %llu", k.c_str(), static_cast<unsigned long long>(v));
  std::printf("\nticks per health:");
  for (const auto& [k, v] : ticks_by_health) std::printf(" %s %llu", k.c_str(), static_cast<unsigned long long>(v));
  std::printf("\nnon-finite outputs: %llu\noutside the window's bounds: %llu\nover the rate limit: %llu\n",
              static_cast<unsigned long long>(non_finite), static_cast<unsigned long long>(out_of_bounds),
              static_cast<unsigned long long>(over_rate));
  std::printf("health checked on %llu ticks, wrong on %llu", static_cast<unsigned long long>(checked),
              static_cast<unsigned long long>(misses));
  for (const auto& [k, v] : health_misses) std::printf("; %s: %llu", k.c_str(), static_cast<unsigned long long>(v));
  std::printf("\nframes: %llu received, %llu encoded, %llu superseded, %llu frozen, %llu rejected\n",
              static_cast<unsigned long long>(stats.frames_received), static_cast<unsigned long long>(stats.frames_encoded),
              static_cast<unsigned long long>(stats.frames_superseded), static_cast<unsigned long long>(stats.frames_frozen),
              static_cast<unsigned long long>(stats.frames_rejected));
  const auto& p = stats.proprioception;
  std::printf("samples dropped: %llu non-finite, %llu backwards, %llu clock jumps, %llu missing joints\n",
              static_cast<unsigned long long>(p.non_finite), static_cast<unsigned long long>(p.backwards),
              static_cast<unsigned long long>(p.clock_jumps), static_cast<unsigned long long>(p.missing_joints));
  std::printf("after warm-up (tick %llu): RSS %.1f MiB, at most %.1f MiB later (growth %.1f MiB); threads %ld, at most %ld; "
              "file descriptors %ld, at most %ld\n",
              static_cast<unsigned long long>(warmup), rss_after_warmup, rss_max, rss_max - rss_after_warmup,
              threads_after_warmup, threads_max, fds_after_warmup, fds_max);
  const bool ok = non_finite == 0 && out_of_bounds == 0 && over_rate == 0 && misses == 0 &&
                  threads_max <= threads_after_warmup && fds_max <= fds_after_warmup;
  std::printf("%s\n", ok ? "PASS" : "FAIL");
  return ok ? 0 : 1;
}
