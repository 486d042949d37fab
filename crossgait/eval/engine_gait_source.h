// The learned model as a simulator gait source: the simulator drives the same runtime Engine
// the robot runs (no second inference path). Frames are encoded synchronously as they arrive,
// so a simulated run is deterministic whatever the machine's speed.
#pragma once

#include <filesystem>
#include <map>
#include <memory>
#include <string>

#include "crossgait/sim/gait_source.h"

namespace crossgait::runtime {
class Engine;
enum class Health;
}  // namespace crossgait::eval

namespace crossgait::eval {

class EngineGaitSource : public sim::GaitSource {
 public:
  // Loads the model bundle (bundle::load_model_bundle); BundleError naming the folder if bad.
  // threads > 0: the vision encoder's intra-op threads instead of the bundle's runtime.threads
  // (processes sharing a machine's cores each take their share).
  explicit EngineGaitSource(const std::filesystem::path& model_dir, int threads = 0);
  ~EngineGaitSource() override;

  std::string name() const override { return name_; }
  bool needs_camera() const override { return needs_camera_; }
  // The bundle's crop (vision.crop): the engine reads only that square of a frame.
  int camera_crop() const override;
  void reset() override;
  void on_camera(const data::CameraFrame& frame) override;
  void on_imu(const data::ImuSample& sample) override;
  void on_joints(const data::JointStateSample& sample) override;
  // One engine tick at the query's stamp; the terrains in the query are not used.
  gait::GaitParameters gait(const sim::GaitQuery& query) override;

  // The engine's health at the last tick, and how many ticks were nominal.
  runtime::Health last_health() const { return last_health_; }
  uint64_t nominal_ticks() const { return nominal_ticks_; }
  // The training labels of the bundle: each seen terrain's gait.
  std::map<std::string, gait::GaitParameters> labels() const;

 private:
  std::filesystem::path model_dir_;
  int threads_ = 0;
  std::string name_;
  bool needs_camera_ = true;
  std::unique_ptr<runtime::Engine> engine_;
  runtime::Health last_health_;
  uint64_t nominal_ticks_ = 0;
};

}  // namespace crossgait::eval
