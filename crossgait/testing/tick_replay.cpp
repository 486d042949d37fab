#include "crossgait/testing/tick_replay.h"

#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "crossgait/bundle/model_bundle.h"
#include "crossgait/runtime/engine.h"
#include "crossgait/testing/test_bundle.h"

namespace crossgait::testing {

Drive make_drive(double t0, double seconds, double nan_imu_at, const std::vector<std::string>& joint_names) {
  Drive d;
  for (int i = 0; i < static_cast<int>(seconds * 200); ++i) {
    const double t = t0 + i / 200.0, u = i / 200.0;
    if (i % 10 == 0) d.frames.push_back({t, test_picture(i / 10)});
    data::ImuSample imu{t, {0.3 * std::sin(5 * u), 0.1 * u, 9.81 + std::sin(11 * u)}, {0.2 * std::cos(3 * u), 0.0, 0.05}};
    if (std::abs(t - nan_imu_at) < 1e-9) imu.angular_velocity[1] = std::nan("");
    d.imu.push_back(imu);
    if (i % 2 == 0) {
      data::JointStateSample s{t, joint_names, {}};
      for (int j = 0; j < static_cast<int>(joint_names.size()); ++j) s.effort.push_back(5 * std::sin(2 * u + j) + j);
      d.joints.push_back(s);
    }
  }
  return d;
}

std::vector<TickRow> read_tick_log(const std::filesystem::path& file) {
  std::ifstream in(file);
  std::string line;
  std::getline(in, line);  // header
  std::vector<TickRow> rows;
  while (std::getline(in, line)) {
    std::istringstream s(line);
    std::vector<std::string> f;
    for (std::string cell; std::getline(s, cell, ',');) f.push_back(cell);
    if (f.size() != 11) throw std::runtime_error(file.string() + ": bad line: " + line);
    rows.push_back({std::strtod(f[0].c_str(), nullptr), f[1], std::strtod(f[2].c_str(), nullptr),
                    std::strtod(f[3].c_str(), nullptr), std::strtod(f[4].c_str(), nullptr),
                    std::strtod(f[5].c_str(), nullptr), std::strtod(f[6].c_str(), nullptr),
                    std::stoull(f[7]), std::strtod(f[8].c_str(), nullptr), std::stoull(f[9]),
                    std::strtod(f[10].c_str(), nullptr)});
  }
  return rows;
}

namespace {

// The index in `stamps` of the first message the node received: the same for every tick, or
// the node lost messages in between (then the offline replay would not be exact).
template <class F>
std::optional<size_t> first_received(const std::vector<TickRow>& rows, const std::vector<double>& stamps, F field) {
  std::optional<size_t> first;
  for (const auto& r : rows) {
    const auto [count, last] = field(r);
    if (count == 0) continue;
    const auto at = std::find(stamps.begin(), stamps.end(), last);
    if (at == stamps.end()) return std::nullopt;
    const auto index = static_cast<size_t>(at - stamps.begin());
    if (index + 1 < count) return std::nullopt;
    const size_t k = index + 1 - count;
    if (first && *first != k) return std::nullopt;
    first = k;
  }
  return first;
}

}  // namespace

ReplayResult replay_offline(const std::vector<TickRow>& rows, const Drive& drive,
                            const std::vector<data::CameraFrame>& extra_frames, const std::filesystem::path& model,
                            const RuntimeConfig& runtime_config) {
  ReplayResult result;
  result.ticks = rows.size();
  std::vector<double> imu_stamps, joint_stamps;
  for (const auto& s : drive.imu) imu_stamps.push_back(s.stamp);
  for (const auto& s : drive.joints) joint_stamps.push_back(s.stamp);
  result.imu_first = first_received(rows, imu_stamps, [](const TickRow& r) { return std::pair{r.imu_messages, r.imu_last}; });
  result.joints_first =
      first_received(rows, joint_stamps, [](const TickRow& r) { return std::pair{r.joint_messages, r.joints_last}; });
  if (!result.imu_first || !result.joints_first) {
    result.failures.push_back("the node lost IMU or joint messages mid-stream");
    return result;
  }
  std::vector<data::CameraFrame> frames = drive.frames;
  frames.insert(frames.end(), extra_frames.begin(), extra_frames.end());

  auto bundle = bundle::load_model_bundle(model);
  bundle.config.runtime = runtime_config;
  const int threads = torch::get_num_threads();
  torch::set_num_threads(runtime_config.threads);  // the node's: the same reduction order
  runtime::Engine offline(std::move(bundle), {.vision_thread = false});
  size_t imu_fed = 0, joints_fed = 0;
  double last_frame = std::nan("");
  const auto fail = [&](const std::string& what) {
    if (result.failures.size() < 10) result.failures.push_back(what);
  };
  for (const auto& r : rows) {
    for (; imu_fed < r.imu_messages; ++imu_fed) offline.on_imu(drive.imu.at(*result.imu_first + imu_fed));
    for (; joints_fed < r.joint_messages; ++joints_fed) offline.on_joints(drive.joints.at(*result.joints_first + joints_fed));
    if (std::isfinite(r.image_age_s)) {
      const double frame_stamp = r.stamp - r.image_age_s;
      const auto f = std::min_element(frames.begin(), frames.end(), [&](const auto& a, const auto& b) {
        return std::abs(a.stamp - frame_stamp) < std::abs(b.stamp - frame_stamp);
      });
      if (std::abs(f->stamp - frame_stamp) >= 1e-6) {
        fail("tick " + std::to_string(r.stamp) + ": no frame at " + std::to_string(frame_stamp));
        continue;
      }
      result.on_extra_frames += f - frames.begin() >= static_cast<std::ptrdiff_t>(drive.frames.size());
      if (f->stamp != last_frame) {
        offline.on_camera(*f);
        offline.encode_pending_frame();
        last_frame = f->stamp;
      }
    }
    const auto out = offline.tick(r.stamp);
    double diff = std::max(std::abs(out.gait.step_height - r.step_height), std::abs(out.gait.hip_splay - r.hip_splay));
    if (out.health == runtime::Health::kNominal) {
      ++result.nominal;
      diff = std::max({diff, std::abs(out.proposal.step_height - r.proposal_step_height),
                       std::abs(out.proposal.hip_splay - r.proposal_hip_splay)});
    }
    const bool same_health = runtime::health_name(out.health) == r.health;
    if (same_health && diff <= 1e-6) {
      ++result.matched;
    } else {
      fail("tick " + std::to_string(r.stamp) + ": health " + runtime::health_name(out.health) + " offline, " + r.health +
           " online; |difference| " + std::to_string(diff));
    }
    result.max_difference = std::max(result.max_difference, diff);
  }
  torch::set_num_threads(threads);
  return result;
}

}  // namespace crossgait::testing
