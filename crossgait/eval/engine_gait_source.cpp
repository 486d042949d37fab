#include "crossgait/eval/engine_gait_source.h"

#include "crossgait/runtime/engine.h"

namespace crossgait::eval {

using runtime::Engine;
using runtime::EngineOptions;
using runtime::Health;

EngineGaitSource::EngineGaitSource(const std::filesystem::path& model_dir, int threads)
    : model_dir_(model_dir), threads_(threads), last_health_(Health::kStarting) {
  reset();
}

EngineGaitSource::~EngineGaitSource() = default;

void EngineGaitSource::reset() {
  auto bundle = bundle::load_model_bundle(model_dir_, bundle::BundleParts::kRuntime);
  if (threads_ > 0) bundle.config.runtime.threads = threads_;
  engine_ = std::make_unique<Engine>(std::move(bundle), EngineOptions{.vision_thread = false});
  const auto& config = engine_->bundle().config;
  name_ = "cross-gait (" + config.fusion.variant + ")";
  needs_camera_ = engine_->bundle().fusion->uses_image();
  last_health_ = Health::kStarting;
  nominal_ticks_ = 0;
}

int EngineGaitSource::camera_crop() const { return needs_camera_ ? engine_->bundle().config.vision.crop : 0; }

void EngineGaitSource::on_camera(const data::CameraFrame& frame) {
  engine_->on_camera(frame);
  engine_->encode_pending_frame();
}

void EngineGaitSource::on_imu(const data::ImuSample& sample) { engine_->on_imu(sample); }

void EngineGaitSource::on_joints(const data::JointStateSample& sample) { engine_->on_joints(sample); }

gait::GaitParameters EngineGaitSource::gait(const sim::GaitQuery& query) {
  const auto out = engine_->tick(query.stamp);
  last_health_ = out.health;
  if (out.health == Health::kNominal) ++nominal_ticks_;
  return out.gait;
}

std::map<std::string, gait::GaitParameters> EngineGaitSource::labels() const { return engine_->bundle().labels; }

}  // namespace crossgait::eval
