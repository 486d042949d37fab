// The MuJoCo simulation of one course: the world (terrain patches, plants, lights) built as MJCF,
// the robot driven by the trot controller, the terrain forces beyond MuJoCo's contacts, and the
// sensor stream (IMU, joint states, camera frames rendered headless) a real robot would publish.
//
// Immutable pieces (the compiled model, the height fields) and per-run state live together here
// because each run builds its own world (a seed draws the stones, plants, look and lighting).
#pragma once

#include <opencv2/core.hpp>

#include <array>
#include <memory>
#include <string>

#include "crossgait/data/recording.h"
#include "crossgait/sim/gait_controller.h"
#include "crossgait/sim/sim_config.h"
#include "crossgait/sim/terrain.h"

namespace crossgait::sim {

struct RobotState {
  double time = 0;                        // s
  std::array<double, 3> position{};       // torso centre, world, m
  std::array<double, 3> roll_pitch_yaw{};  // rad
  std::array<double, 3> velocity{};       // world, m/s
  std::array<std::array<double, 3>, kLegs> feet{};  // foot centres, world
  double ground_height = 0;               // m, under the torso centre
  std::string terrain;                    // the terrain under the torso centre
};

struct SimulatorOptions {
  SimConfig config;
  unsigned seed = 0;          // stones, plants, looks, lighting and sensor noise
  bool camera = true;         // render the front camera (off: no GL at all, much faster)
  double start_x = 0, start_y = 0;  // m
  int lighting = -1;          // a Lighting value; -1: drawn from the seed
  // The camera draws height fields as tiles at distance-dependent detail
  // (SimConfig::ground_detail_distances); false: the full grids, as the physics sees them (slower).
  bool ground_tiles = true;
  // > 0: the front camera draws only the bottom-centre square of this side of its frame (px), the
  // part a source that crops the frame reads, and sends that square as the frame. Its pixels are
  // the whole frame's, up to float rounding (docs/simulator.md); 0: the whole frame.
  int camera_crop = 0;
};

class Simulator {
 public:
  // Builds and compiles the world; SimError if the course is empty, a terrain is unknown or the
  // camera crop is larger than the frame; std::runtime_error with MuJoCo's message if it does not
  // compile or headless GL fails.
  Simulator(const Course& course, const SimulatorOptions& options);
  ~Simulator();
  Simulator(const Simulator&) = delete;
  Simulator& operator=(const Simulator&) = delete;

  // The gait and velocity command, used from the next step on.
  void set_command(const GaitCommand& command);
  const GaitCommand& command() const;

  // One physics step. Samples due at this step (IMU, joint states, camera if enabled) go to the
  // sink's callbacks, stamped with the simulation time.
  void step(const data::RecordingVisitor& sink);

  double time() const;
  RobotState state() const;
  // Torso too low above the ground or tilted beyond the limits.
  bool fallen() const;
  Lighting lighting() const;
  // The total applied joint torques of the last step (Nm).
  std::array<double, kJoints> joint_torques() const;

  double ground_height(double x, double y) const;  // m
  const std::string& terrain_at(double x) const;

  // A third-person view following the robot (for videos), RGB. Needs the camera enabled.
  cv::Mat render_chase(int width, int height);
  // The robot's front camera now, RGB (also what step() sends at the camera rate): the whole
  // frame, or its bottom-centre square with SimulatorOptions::camera_crop.
  cv::Mat render_front();

  const std::string& mjcf() const;
  const RobotGeometry& geometry() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace crossgait::sim
