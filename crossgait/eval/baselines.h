// The gait-switching baselines of Table II, as simulator gait sources:
//   - ProNav-like: proprioception only. A traversability cost from the last second of joint
//     effort and IMU vibration, relative to what the same gait costs on hard ground, picks one of
//     four predefined gaits.
//   - AMCO-like: the same proprioceptive cost plus two camera heuristics (how green and how
//     textured the ground ahead looks), combined by fixed rules.
// Both are stand-ins built from the papers' descriptions (Elnoor et al. 2024, ProNav and AMCO):
// the originals also use the robot's battery and odometry, which the simulator does not model.
// Their thresholds were set once on single-terrain walks of the training terrains, never on the
// four scenarios.
#pragma once

#include <array>
#include <deque>
#include <string>
#include <utility>

#include <opencv2/core.hpp>

#include "crossgait/sim/gait_source.h"
#include "crossgait/sim/sim_config.h"

namespace crossgait::eval {

// The gaits the baselines switch among (step height, hip splay in m). `normal` is the robot's
// built-in gait, also Table II's fixed-gait row.
struct PredefinedGaits {
  gait::GaitParameters efficient{0.03, 0.09};  // smooth rigid ground: low steps cost least
  gait::GaitParameters normal{0.12, 0.09};     // the built-in gait
  gait::GaitParameters stable{0.12, 0.20};     // unstable ground: a wide stance
  gait::GaitParameters high_step{0.21, 0.20};  // entrapment (vegetation): high, wide steps
  // The four in a fixed order (efficient, normal, stable, high_step).
  std::array<gait::GaitParameters, 4> all() const { return {efficient, normal, stable, high_step}; }
};

// Means over a sliding window of the proprioceptive stream: the summed |joint effort| (N m) per
// joint-state message and the IMU energy density sqrt(mean(|a - g|^2 + |w|^2)) as Table II
// measures it.
class ProprioceptiveWindow {
 public:
  explicit ProprioceptiveWindow(double window_s = 1.0) : window_s_(window_s) {}
  void reset();
  void on_imu(const data::ImuSample& sample);
  void on_joints(const data::JointStateSample& sample);
  // Both streams cover the whole window ending at `now`.
  bool ready(double now) const;
  double effort() const;     // N m
  double vibration() const;  // m/s^2 and rad/s mixed, as the metric
  // Drops samples older than the window before `now`.
  void trim(double now);

 private:
  double window_s_;
  std::deque<std::pair<double, double>> effort_, energy_;  // (stamp, value)
  double effort_sum_ = 0, energy_sum_ = 0;
  double first_imu_ = -1, first_joints_ = -1;
};

// Camera heuristics on the lower two thirds of a frame (the ground ahead): the fraction of
// excess-green pixels (2G - R - B > 40 of 255: plants) and the mean |Laplacian| of the grey image
// (texture: stones, rocks).
struct GroundAppearance {
  double greenness = 0;  // 0..1
  double texture = 0;    // grey levels
};
GroundAppearance ground_appearance(const cv::Mat& rgb);

// What each predefined gait costs on hard ground: the references the baselines divide by.
struct BaselineCalibration {
  std::array<double, 4> effort{};     // per PredefinedGaits::all() entry, N m
  std::array<double, 4> vibration{};
  double texture = 0;                 // of hard ground's camera frames
};
// Walks hard ground for `seconds` with each predefined gait (camera on for the built-in one) and
// averages the features over the last half of each walk.
BaselineCalibration calibrate_on_hard_ground(const sim::SimConfig& config, const PredefinedGaits& gaits,
                                             unsigned seed = 0, double seconds = 6);

// The switching thresholds (dimensionless: a feature over its hard-ground reference). Set from
// 8 s walks of each predefined gait on the five training terrains (seed 1) with the earlier trot
// (2.2 Hz, duty 0.6): the built-in gait cost about 1.01 on hard ground, 1.11 on pebbles, 1.17 on
// sand, 1.42 on grass and 1.74 in dense vegetation (where only the high step makes progress);
// hard ground's camera texture ranges from 0.3 to 1 times the reference with the look, sand and
// vegetation about 3, pebbles 9. The walking trot (2 Hz, duty 0.7) gives 1.00, 1.16, 1.10, 1.10
// and 0.97 (a robot stalled in the stems barely vibrates): these thresholds are still the
// earlier trot's and must be set again from such walks before Table II is reported.
struct SwitchingRules {
  double efficient_below = 1.08;  // cost under this: the efficient gait
  double stable_above = 1.3;      // cost over this: the stable gait
  double high_step_above = 1.6;   // cost over this: the high-step gait
  double dwell_s = 1.0;           // s, the least time between two switches
  double green_above = 0.35;      // AMCO-like: plants ahead -> high step before entering them
  double rough_above = 5.0;       // AMCO-like: texture over its hard-ground reference -> stable
};

class ProNavLikeGait : public sim::GaitSource {
 public:
  ProNavLikeGait(BaselineCalibration calibration, PredefinedGaits gaits = {}, SwitchingRules rules = {});
  std::string name() const override { return "ProNav-like"; }
  void reset() override;
  void on_imu(const data::ImuSample& sample) override { window_.on_imu(sample); }
  void on_joints(const data::JointStateSample& sample) override { window_.on_joints(sample); }
  gait::GaitParameters gait(const sim::GaitQuery& query) override;

 protected:
  // The proprioceptive cost of the gait in effect: max of effort and vibration over their
  // references; NaN before a full window.
  double cost(double now);
  // Switches to gait index `wanted` unless the last switch was less than dwell_s ago.
  gait::GaitParameters switch_to(int wanted, double now);

  BaselineCalibration calibration_;
  PredefinedGaits gaits_;
  SwitchingRules rules_;
  ProprioceptiveWindow window_;
  int current_ = 1;  // index into gaits_.all(): the built-in gait to start
  double last_switch_ = -1e9;
};

class AmcoLikeGait : public ProNavLikeGait {
 public:
  using ProNavLikeGait::ProNavLikeGait;
  std::string name() const override { return "AMCO-like"; }
  bool needs_camera() const override { return true; }
  void reset() override;
  void on_camera(const data::CameraFrame& frame) override;
  gait::GaitParameters gait(const sim::GaitQuery& query) override;

 private:
  GroundAppearance appearance_;
  bool has_frame_ = false;
};

}  // namespace crossgait::eval
