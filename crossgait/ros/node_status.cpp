#include "crossgait/ros/node_status.h"

#include <sstream>
#include <stdexcept>

#include "crossgait/util/atomic_file.h"

namespace crossgait::rosnode {

using runtime::Health;

DiagnosticLevel diagnostic_level(Health health) {
  switch (health) {
    case Health::kNominal: return DiagnosticLevel::kOk;
    case Health::kStarting:
    case Health::kCameraLost:
    case Health::kProprioceptionLost: return DiagnosticLevel::kWarn;
    case Health::kFault: return DiagnosticLevel::kError;
  }
  return DiagnosticLevel::kError;
}

const char* health_sentence(Health health) {
  switch (health) {
    case Health::kNominal: return "nominal: the model's gait";
    case Health::kStarting: return "starting: safe gait until 4 s of IMU/joint history and a first camera frame";
    case Health::kCameraLost: return "camera lost: no new camera frame within runtime.camera_timeout_s; decaying to the safe gait";
    case Health::kProprioceptionLost: return "proprioception lost: IMU or joint states stale or gappy; decaying to the safe gait";
    case Health::kFault: return "fault: the model gave a non-finite output; decaying to the safe gait";
  }
  return "?";
}

namespace {

std::string number(double x) {
  std::ostringstream s;
  s.precision(6);
  s << x;
  return s.str();
}

}  // namespace

std::vector<std::pair<std::string, std::string>> diagnostic_values(const runtime::EngineStats& stats,
                                                                   const NodeCounters& c,
                                                                   const runtime::TickOutput* last,
                                                                   double control_rate_hz) {
  const auto& p = stats.proprioception;
  return {
      {"health", last ? runtime::health_name(last->health) : "none"},
      {"ticks", std::to_string(stats.ticks)},
      {"ticks_nominal", std::to_string(stats.ticks_nominal)},
      {"control_rate_hz", number(control_rate_hz)},
      {"frames_received", std::to_string(stats.frames_received)},
      {"frames_encoded", std::to_string(stats.frames_encoded)},
      {"frames_superseded", std::to_string(stats.frames_superseded)},
      {"frames_frozen", std::to_string(stats.frames_frozen)},
      {"frames_rejected", std::to_string(stats.frames_rejected)},
      {"frames_unusable", std::to_string(c.frames_unusable)},
      {"camera_raw_images", std::to_string(c.raw_images)},
      {"camera_compressed_images", std::to_string(c.compressed_images)},
      {"image_age_s", last ? number(last->image_age_s) : "inf"},
      {"imu_accepted", std::to_string(p.imu_accepted)},
      {"joints_accepted", std::to_string(p.joints_accepted)},
      {"dropped_samples", std::to_string(p.non_finite + p.backwards + p.missing_joints + c.joints_malformed)},
      {"dropped_non_finite", std::to_string(p.non_finite)},
      {"dropped_backwards", std::to_string(p.backwards)},
      {"dropped_missing_joints", std::to_string(p.missing_joints + c.joints_malformed)},
      {"clock_jumps", std::to_string(p.clock_jumps)},
      {"step_height_m", last ? number(last->gait.step_height) : "nan"},
      {"hip_splay_m", last ? number(last->gait.hip_splay) : "nan"},
  };
}

TickLog::TickLog(std::filesystem::path file) : file_(std::move(file)) {
  if (file_.empty()) return;
  partial_ = file_;
  partial_ += ".partial";
  log_ = std::fopen(partial_.c_str(), "w");
  if (!log_) throw std::runtime_error(partial_.string() + ": cannot write the tick log (does its folder exist?)");
  std::setvbuf(log_, nullptr, _IOLBF, 0);  // whole lines, so a crash leaves a readable file
  std::fprintf(log_,
               "stamp,health,step_height,hip_splay,proposal_step_height,proposal_hip_splay,image_age_s,"
               "imu_messages,imu_last_stamp,joint_messages,joints_last_stamp\n");
}

TickLog::~TickLog() { close(); }

void TickLog::write(const runtime::TickOutput& out, const NodeCounters& c, double imu_last, double joints_last) {
  if (!log_) return;
  std::fprintf(log_, "%.17g,%s,%.17g,%.17g,%.17g,%.17g,%.17g,%llu,%.17g,%llu,%.17g\n", out.stamp,
               runtime::health_name(out.health), out.gait.step_height, out.gait.hip_splay, out.proposal.step_height,
               out.proposal.hip_splay, out.image_age_s, static_cast<unsigned long long>(c.imu_messages), imu_last,
               static_cast<unsigned long long>(c.joint_messages), joints_last);
}

std::string TickLog::close() {
  if (!log_) return "";
  const bool ok = std::fflush(log_) == 0;
  std::fclose(log_);
  log_ = nullptr;
  if (!ok) return "tick log: could not complete " + file_.string() + " (the rows so far are in " + partial_.string() + ")";
  try {
    util::commit_file(partial_, file_);
  } catch (const util::FileWriteError& e) {
    return std::string("tick log: ") + e.what();
  }
  return "";
}

}  // namespace crossgait::rosnode
