// The real-time gait-adaptation engine (what runs on the robot): feed it camera frames, IMU
// samples and joint states as they arrive; call tick() at the control rate.
//
// The vision encoder runs once per new camera frame, on its own thread (a slow frame never
// delays a tick), and publishes the image tokens' cross-attention keys/values; each tick runs
// the causal CNN on the last 4 s, the fusion on the cached keys/values, the regressor and the
// dynamic window.
//
// Fault policy (docs/runtime.md): the output is always finite and inside the dynamic
// window's bounds, and never moves more than its rate limit per tick.
//   - camera lost (no new frame for runtime.camera_timeout_s; a frozen camera repeating the
//     same picture counts as no new frame) or proprioception lost (IMU or joints silent for
//     runtime.proprioception_timeout_s, or not enough clean history for a window): the model is
//     not run; the output decays from its last value toward the safe gait
//     (runtime.safe_step_height / safe_hip_splay) with runtime.fallback_time_constant_s;
//   - NaN/Inf samples and stamps going backwards are dropped and counted; a stamp far behind
//     the last one (runtime.clock_jump_s: a restarted clock) restarts the history;
//   - the model's output not finite: treated like a lost sensor for that tick (health kFault).
// Health returns to kNominal on the first tick at which the data is good again.
//
// Speed (docs/benchmarks.md): the vision encoder runs in runtime.vision_precision
// (vision_inference.h) with runtime.threads intra-op threads; the tick runs single-threaded
// (tick_network.h: its ops are too small to split, and two threads made its p99 twice as long).
// Both are set per calling thread (its OpenMP team size); runtime.threads is also LibTorch's
// process-wide default, set at construction. Tensor storage in the tick comes from the
// caching CPU allocator (caching_allocator.h, installed process-wide by the engine unless
// EngineOptions says otherwise), so after warm-up a tick calls malloc only for LibTorch's small
// per-op objects (tensor headers), not for tensor data.
#pragma once

#include <torch/torch.h>

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <thread>

#include "crossgait/bundle/model_bundle.h"
#include "crossgait/data/recording.h"
#include "crossgait/gait/dynamic_window.h"
#include "crossgait/models/cross_attention_fusion.h"
#include "crossgait/runtime/proprioception_buffer.h"
#include "crossgait/runtime/tick_network.h"
#include "crossgait/runtime/vision_inference.h"

namespace crossgait::runtime {

enum class Health {
  kStarting,            // not yet 4 s of history or a first frame: fallback gait
  kNominal,             // the model's output
  kCameraLost,          // fallback: no new camera frame within the timeout
  kProprioceptionLost,  // fallback: IMU or joint states stale, or no clean window
  kFault,               // fallback: the model gave a non-finite output
};
const char* health_name(Health health);

struct TickOutput {
  double stamp = 0;
  gait::GaitParameters gait;      // after the dynamic window: what the controller applies
  gait::GaitParameters proposal;  // the regressor's output (NaN when the model did not run)
  Health health = Health::kStarting;
  double image_age_s = 0;         // age of the frame behind the cached tokens (inf if none)
};

struct EngineStats {
  uint64_t frames_received = 0, frames_encoded = 0;
  uint64_t frames_superseded = 0;  // replaced by a newer frame before the encoder got to them
  uint64_t frames_frozen = 0;      // the same picture as the previous frame
  uint64_t frames_rejected = 0;    // unusable (too small, wrong type)
  uint64_t ticks = 0, ticks_nominal = 0;
  BufferCounters proprioception;
};

struct EngineOptions {
  bool vision_thread = true;  // false: frames are encoded by encode_pending_frame() (tests, offline)
  bool caching_allocator = true;  // install the caching CPU allocator (process-wide, permanent)
};

class Engine {
 public:
  // std::invalid_argument for a bundle that cannot drive a robot (no gait regressor: trained on
  // recordings without gait parameters) or whose channels disagree with its config.
  explicit Engine(bundle::ModelBundle bundle, EngineOptions options = {});
  ~Engine();
  Engine(const Engine&) = delete;
  Engine& operator=(const Engine&) = delete;

  void on_camera(const data::CameraFrame& frame);
  void on_imu(const data::ImuSample& sample);
  void on_joints(const data::JointStateSample& sample);

  // One control tick at time `now` (s, the sensors' clock).
  TickOutput tick(double now);

  // Encodes the newest pending frame on the calling thread (vision_thread = false); returns
  // whether there was one.
  bool encode_pending_frame();
  // Waits until the vision thread has encoded every frame received so far (tests).
  void wait_for_vision();

  EngineStats stats() const;
  // Empty when joint states with these names carry every proprioceptive channel the model
  // reads; else a message naming the model's channels and the offered ones (a bundle trained on
  // a wheeled robot's motor currents, fed a legged robot's joint efforts).
  std::string missing_channels(const std::vector<std::string>& offered) const;
  // The bundle's config, labels and modules; its `vision` is released once the encoder is packed.
  const bundle::ModelBundle& bundle() const { return bundle_; }
  // The packed vision encoder; null for a model without an image.
  const VisionEncoder* vision_encoder() const { return vision_encoder_.get(); }

  // The masking seed of a frame (mask_at_inference: paper): a function of its stamp, so the
  // same frame gives the same tokens online and offline.
  static uint64_t frame_seed(double stamp);

 private:
  struct VisionResult {
    double stamp = 0;
    torch::Tensor tokens;       // [1, tokens, d_e]
    models::KeyValue image_kv;  // cross-attention fusions only
  };
  void vision_loop();
  std::shared_ptr<const VisionResult> encode(const cv::Mat& rgb, double stamp);
  gait::GaitParameters fallback(double dt) const;

  bundle::ModelBundle bundle_;
  RuntimeConfig runtime_;
  models::CrossAttentionFusionImpl* cross_ = nullptr;  // the fusion when it is cross-attention
  std::unique_ptr<VisionEncoder> vision_encoder_;     // the encoder in runtime.vision_precision
  std::unique_ptr<TickCausalCnn> tick_cnn_;           // every variant that reads proprioception
  std::unique_ptr<TickFusionRegressor> tick_fusion_;  // cross-attention fusion + regressor
  ProprioceptionBuffer proprioception_;
  gait::DynamicWindow window_;
  std::vector<float> raw_window_;
  torch::Tensor series_;  // [1, C, T] normalised, reused every tick
  std::vector<float> mean_, inv_std_;

  // Camera frames: the newest one's crop waits in `pending_` for the encoder (older ones are
  // superseded). The encoder takes that buffer and hands it back as `spare_` for the crop after
  // next, so a frame is copied once, and a buffer is never written while it is being encoded.
  mutable std::mutex frame_mutex_;
  std::condition_variable frame_ready_;
  cv::Mat pending_;
  cv::Mat spare_;
  double pending_stamp_ = 0;
  bool has_pending_ = false;
  uint64_t last_frame_hash_ = 0;
  bool stop_ = false;
  uint64_t encoding_ = 0;  // frames taken by the encoder and not yet published

  mutable std::mutex result_mutex_;
  std::shared_ptr<const VisionResult> result_;

  mutable std::mutex stats_mutex_;
  EngineStats stats_;
  double last_tick_ = -1;
  bool ever_nominal_ = false;
  std::thread vision_thread_;
};

}  // namespace crossgait::runtime
