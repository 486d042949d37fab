// The paper's four closed-loop scenarios (section V-D) as courses with a start, a goal and a
// time limit, and the runner that walks one with a GaitSource and measures Table II's metrics.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "crossgait/gait/gait_parameters.h"
#include "crossgait/sim/gait_source.h"
#include "crossgait/sim/sim_config.h"
#include "crossgait/sim/terrain.h"

namespace crossgait::sim {

struct RobotState;
class Simulator;

struct Scenario {
  int id = 0;
  std::string name;
  std::string description;
  Course course;
  double start_x = 0, goal_x = 0;  // m, on y = 0
  double time_limit = 0;           // s
};

// Scenarios 1-4 of the paper: 1 concrete, mulch, pebbles, dense vegetation; 2 concrete and
// irregular rocks; 3 sand and pebbles; 4 concrete, mulch, gravel, tall vegetation.
const std::vector<Scenario>& scenarios();
// SimError listing the ids otherwise.
const Scenario& scenario(int id);

// The stuck rule of the scenario runner and of collect's boundary walks: how long the torso
// has gone without `distance` of forward progress.
class ProgressWatch {
 public:
  ProgressWatch(double start_x, double distance) : best_x_(start_x), distance_(distance) {}
  void update(double x, double time) {
    if (x > best_x_ + distance_) best_x_ = x, best_time_ = time;
  }
  double seconds_without_progress(double time) const { return time - best_time_; }

 private:
  double best_x_, distance_, best_time_ = 0;
};

struct RunOptions {
  SimConfig config;
  unsigned seed = 0;            // the world's stones, plants, look and the sensor noise
  double forward_speed = 0.5;   // m/s command
  bool camera = false;          // render the camera even if the source does not need it
  std::filesystem::path video;  // non-empty: write a chase-view video (OpenCV, .mp4) here
  int video_width = 640, video_height = 480;
  double stuck_seconds = 8;     // less than stuck_distance of progress in this long: stuck
  double stuck_distance = 0.3;  // m
};

struct TracePoint {
  double time = 0;               // s
  double x = 0, y = 0, z = 0;    // torso, m
  gait::GaitParameters gait;     // in effect
  std::string terrain;           // under the torso
};

struct RunMetrics {
  std::string scenario, source;
  bool success = false;
  std::string failure_reason;            // "", "fell", "stuck", "time limit"
  double cumulative_joint_effort = 0;    // N m s: integral of the sum of |joint torque|
  double rms_imu_energy_density = 0;     // sqrt(mean(ax^2 + ay^2 + (az - g)^2 + |w|^2)), IMU frame
  double time_to_goal = 0;               // s (the run's duration when it failed)
  double distance = 0;                   // m of progress along the course
  double sim_seconds = 0, wall_seconds = 0;
  std::vector<TracePoint> trace;         // at the gait rate
};

// Walks the scenario from start to goal, asking `source` at the gait rate. Deterministic for a
// seed. Renders only if the source needs the camera, options.camera is set or a video is asked.
RunMetrics run_scenario(const Scenario& scenario, GaitSource& source, const RunOptions& options);

// Top-down plot: terrain patches, the path coloured by step height, start, goal, end (PNG).
void plot_trajectory(const Scenario& scenario, const RunMetrics& metrics, const std::filesystem::path& png);

// The ground truth at this instant: the terrains under the torso, under the ground the camera
// looks at (0.6 m ahead) and under the rear feet (0.4 m behind).
GaitQuery terrain_query(const Simulator& sim);

// Heading hold toward y = 0 along +x: the turn-rate command for a state (rad/s).
double heading_command(const RobotState& state);

// One IMU sample's energy density, ax^2 + ay^2 + (az - g)^2 + |w|^2 (IMU frame, g = 9.81 m/s^2):
// Table II's vibration measure is the RMS of it (RunMetrics::rms_imu_energy_density), and the
// baselines' proprioceptive features use it too.
double imu_energy_density(const data::ImuSample& sample);

}  // namespace crossgait::sim
