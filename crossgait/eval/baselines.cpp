#include "crossgait/eval/baselines.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <opencv2/imgproc.hpp>

#include "crossgait/sim/scenario.h"
#include "crossgait/sim/simulator.h"
#include "crossgait/sim/terrain.h"

namespace crossgait::eval {

void ProprioceptiveWindow::reset() {
  effort_.clear();
  energy_.clear();
  effort_sum_ = energy_sum_ = 0;
  first_imu_ = first_joints_ = -1;
}

void ProprioceptiveWindow::on_imu(const data::ImuSample& s) {
  const double e = sim::imu_energy_density(s);
  if (!std::isfinite(e)) return;
  if (first_imu_ < 0) first_imu_ = s.stamp;
  energy_.emplace_back(s.stamp, e);
  energy_sum_ += e;
  trim(s.stamp);
}

void ProprioceptiveWindow::on_joints(const data::JointStateSample& s) {
  double sum = 0;
  for (double e : s.effort) sum += std::abs(e);
  if (!std::isfinite(sum) || s.effort.empty()) return;
  if (first_joints_ < 0) first_joints_ = s.stamp;
  effort_.emplace_back(s.stamp, sum);
  effort_sum_ += sum;
  trim(s.stamp);
}

void ProprioceptiveWindow::trim(double now) {
  auto drop = [&](std::deque<std::pair<double, double>>& q, double& sum) {
    while (!q.empty() && q.front().first < now - window_s_) {
      sum -= q.front().second;
      q.pop_front();
    }
    if (q.empty()) sum = 0;  // no drift from the running sum
  };
  drop(effort_, effort_sum_);
  drop(energy_, energy_sum_);
}

bool ProprioceptiveWindow::ready(double now) const {
  return first_imu_ >= 0 && first_joints_ >= 0 && now - std::max(first_imu_, first_joints_) >= window_s_ &&
         !effort_.empty() && !energy_.empty();
}

double ProprioceptiveWindow::effort() const {
  return effort_.empty() ? std::numeric_limits<double>::quiet_NaN() : effort_sum_ / static_cast<double>(effort_.size());
}

double ProprioceptiveWindow::vibration() const {
  return energy_.empty() ? std::numeric_limits<double>::quiet_NaN()
                         : std::sqrt(std::max(0.0, energy_sum_ / static_cast<double>(energy_.size())));
}

GroundAppearance ground_appearance(const cv::Mat& rgb) {
  GroundAppearance g;
  if (rgb.empty() || rgb.type() != CV_8UC3) return g;
  const cv::Mat ground = rgb(cv::Rect(0, rgb.rows / 3, rgb.cols, rgb.rows - rgb.rows / 3));
  long green = 0;
  for (int y = 0; y < ground.rows; ++y) {
    const auto* p = ground.ptr<cv::Vec3b>(y);
    for (int x = 0; x < ground.cols; ++x) {
      if (2 * p[x][1] - p[x][0] - p[x][2] > 40) ++green;
    }
  }
  g.greenness = static_cast<double>(green) / static_cast<double>(ground.total());
  cv::Mat grey, laplacian;
  cv::cvtColor(ground, grey, cv::COLOR_RGB2GRAY);
  cv::Laplacian(grey, laplacian, CV_32F);
  g.texture = cv::mean(cv::abs(laplacian))[0];
  return g;
}

BaselineCalibration calibrate_on_hard_ground(const sim::SimConfig& config, const PredefinedGaits& gaits,
                                             unsigned seed, double seconds) {
  BaselineCalibration c;
  const auto all = gaits.all();
  for (size_t i = 0; i < all.size(); ++i) {
    const bool camera = i == 1;
    sim::SimulatorOptions so;
    so.config = config;
    so.seed = seed;
    so.camera = camera;
    sim::Simulator sim(sim::single_terrain_course("hard", -2, 0.5 * seconds + 6), so);
    double effort = 0, energy = 0, texture = 0;
    long n_effort = 0, n_energy = 0, n_frames = 0;
    const double from = seconds / 2;  // after the start-up transient
    data::RecordingVisitor sink;
    sink.on_imu = [&](const data::ImuSample& s) {
      if (s.stamp < from) return;
      energy += sim::imu_energy_density(s);
      ++n_energy;
    };
    sink.on_joints = [&](const data::JointStateSample& s) {
      if (s.stamp < from) return;
      for (double e : s.effort) effort += std::abs(e);
      ++n_effort;
    };
    sink.on_camera = [&](data::CameraFrame&& f) {
      if (f.stamp < from) return;
      texture += ground_appearance(f.rgb).texture;
      ++n_frames;
    };
    sim.set_command({all[i].step_height, all[i].hip_splay, 0.5, 0});
    while (sim.time() < seconds) {
      sim.set_command({all[i].step_height, all[i].hip_splay, 0.5, sim::heading_command(sim.state())});
      sim.step(sink);
    }
    c.effort[i] = n_effort ? effort / static_cast<double>(n_effort) : 1;
    c.vibration[i] = n_energy ? std::sqrt(energy / static_cast<double>(n_energy)) : 1;
    if (camera) c.texture = n_frames ? texture / static_cast<double>(n_frames) : 1;
  }
  return c;
}

ProNavLikeGait::ProNavLikeGait(BaselineCalibration calibration, PredefinedGaits gaits, SwitchingRules rules)
    : calibration_(calibration), gaits_(gaits), rules_(rules) {}

void ProNavLikeGait::reset() {
  window_.reset();
  current_ = 1;
  last_switch_ = -1e9;
}

double ProNavLikeGait::cost(double now) {
  window_.trim(now);
  if (!window_.ready(now)) return std::numeric_limits<double>::quiet_NaN();
  const auto i = static_cast<size_t>(current_);
  return std::max(window_.effort() / calibration_.effort[i], window_.vibration() / calibration_.vibration[i]);
}

gait::GaitParameters ProNavLikeGait::switch_to(int wanted, double now) {
  if (wanted != current_ && now - last_switch_ >= rules_.dwell_s) {
    current_ = wanted;
    last_switch_ = now;
    // The new gait's window starts empty: its cost is judged against its own reference.
    window_.reset();
  }
  return gaits_.all()[static_cast<size_t>(current_)];
}

// Cost bands -> gait index (0 efficient, 1 normal, 2 stable, 3 high step).
static int proprioceptive_choice(double cost, const SwitchingRules& r) {
  if (cost > r.high_step_above) return 3;
  if (cost > r.stable_above) return 2;
  if (cost < r.efficient_below) return 0;
  return 1;
}

gait::GaitParameters ProNavLikeGait::gait(const sim::GaitQuery& query) {
  const double c = cost(query.stamp);
  if (!std::isfinite(c)) return gaits_.all()[static_cast<size_t>(current_)];
  return switch_to(proprioceptive_choice(c, rules_), query.stamp);
}

void AmcoLikeGait::reset() {
  ProNavLikeGait::reset();
  has_frame_ = false;
  appearance_ = {};
}

void AmcoLikeGait::on_camera(const data::CameraFrame& frame) {
  appearance_ = ground_appearance(frame.rgb);
  has_frame_ = true;
}

gait::GaitParameters AmcoLikeGait::gait(const sim::GaitQuery& query) {
  const double c = cost(query.stamp);
  int wanted = std::isfinite(c) ? proprioceptive_choice(c, rules_) : current_;
  if (has_frame_) {
    const double rough = appearance_.texture / std::max(calibration_.texture, 1e-6);
    if (appearance_.greenness > rules_.green_above) {
      wanted = 3;  // plants ahead: lift the feet before entering them
    } else if (rough > rules_.rough_above) {
      wanted = std::max(wanted, 2);
    } else if (wanted == 0 && rough > 0.5 * (1 + rules_.rough_above)) {
      wanted = 1;  // looks uneven: no efficient low steps even if it feels smooth
    }
  }
  return switch_to(wanted, query.stamp);
}

}  // namespace crossgait::eval
