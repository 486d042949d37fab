#include "crossgait/runtime/engine.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "crossgait/data/image_crop.h"
#include "crossgait/data/image_preprocess.h"
#include "crossgait/runtime/caching_allocator.h"
#include "crossgait/util/check.h"

namespace crossgait::runtime {

namespace {

// The calling thread's OpenMP team size, which LibTorch's ops, OpenBLAS and oneDNN all follow.
// Not at::set_num_threads: that also resizes LibTorch's process-wide thread pool, which the tick
// and the vision thread would then resize back and forth.
void use_threads_on_this_thread(int threads) {
  at::get_num_threads();  // LibTorch's per-thread first-use initialisation, before we set ours
  omp_set_num_threads(threads);
}

// The calling thread's team size for a scope; the caller's comes back on leaving it, a throw too.
class ScopedTeamSize {
 public:
  explicit ScopedTeamSize(int threads) : caller_(omp_get_max_threads()) { use_threads_on_this_thread(threads); }
  ~ScopedTeamSize() { omp_set_num_threads(caller_); }
  ScopedTeamSize(const ScopedTeamSize&) = delete;
  ScopedTeamSize& operator=(const ScopedTeamSize&) = delete;

 private:
  int caller_;
};

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// The joint order of the model: its channel names are acc/gyro then "effort/<joint>".
std::vector<std::string> joint_names_of(const bundle::ModelBundle& bundle) {
  std::vector<std::string> joints;
  for (size_t c = 6; c < bundle.channel_names.size(); ++c) {
    const auto& name = bundle.channel_names[c];
    joints.push_back(name.rfind("effort/", 0) == 0 ? name.substr(7) : name);
  }
  return joints;
}

// A cheap fingerprint of a frame's pixels: a frozen camera repeats it exactly.
uint64_t frame_hash(const cv::Mat& rgb) {
  uint64_t h = 1469598103934665603ull ^ (static_cast<uint64_t>(rgb.rows) << 32) ^ static_cast<uint64_t>(rgb.cols);
  for (int y = 0; y < rgb.rows; y += 7) {
    const uint8_t* row = rgb.ptr<uint8_t>(y);
    const int bytes = rgb.cols * static_cast<int>(rgb.elemSize());
    for (int x = (y * 13) % 5; x < bytes; x += 5) h = (h ^ row[x]) * 1099511628211ull;
  }
  return h;
}

}  // namespace

const char* health_name(Health health) {
  switch (health) {
    case Health::kStarting: return "starting";
    case Health::kNominal: return "nominal";
    case Health::kCameraLost: return "camera_lost";
    case Health::kProprioceptionLost: return "proprioception_lost";
    case Health::kFault: return "fault";
  }
  return "?";
}

std::string Engine::missing_channels(const std::vector<std::string>& offered) const {
  const auto wanted = joint_names_of(bundle_);
  std::vector<std::string> missing;
  for (const auto& w : wanted) {
    if (std::find(offered.begin(), offered.end(), w) == offered.end()) missing.push_back(w);
  }
  if (missing.empty()) return "";
  const auto list = [](const std::vector<std::string>& names) {
    std::string out;
    for (const auto& n : names) out += (out.empty() ? "" : ", ") + n;
    return out;
  };
  return "the model reads the channels [" + list(wanted) + "] (besides the IMU), but the joint states offer [" +
         list(offered) + "]: " + std::to_string(missing.size()) + " missing (" + list(missing) +
         "); this model was trained on another robot's channels: use a bundle trained on this robot's logs";
}

uint64_t Engine::frame_seed(double stamp) {
  return static_cast<uint64_t>(std::llround(stamp * 1e9));
}

Engine::Engine(bundle::ModelBundle bundle, EngineOptions options)
    : bundle_(std::move(bundle)),
      runtime_(bundle_.config.runtime),
      proprioception_(joint_names_of(bundle_), bundle_.config.ts.sample_rate_hz, bundle_.config.ts.window,
                      /*max_gap_s=*/0.25, bundle_.config.runtime.clock_jump_s),
      window_(bundle_.config.window) {
  if (bundle_.labels.empty()) {
    throw std::invalid_argument(
        "model bundle: trained on recordings without gait parameters ('gait: none'), so it holds no trained gait "
        "regressor: it serves Table I and the encoders, not a robot; train on recordings with gaits to deploy");
  }
  bundle_.to(torch::kCPU);
  if (options.caching_allocator) install_caching_cpu_allocator();
  at::set_num_threads(runtime_.threads);  // process-wide (see engine.h)
  if (bundle_.fusion->uses_image()) {
    // Packed for a frame now (the first frame is then no slower than the others), on the vision
    // thread's team size; the encoder then keeps its packed weights alone. Throws, naming
    // runtime.vision_precision, when the precision cannot run here.
    const auto& v = bundle_.config.vision;
    const ScopedTeamSize team(runtime_.threads);
    const auto precision = parse_vision_precision(runtime_.vision_precision);
    const double mask_ratio = v.mask_at_inference == "none" ? 0.0 : v.mask_ratio;
    if (bundle_.vision) {
      vision_encoder_ = std::make_unique<VisionEncoder>(bundle_.vision, precision, mask_ratio);
    } else {
      // A BundleParts::kRuntime bundle: each tensor read from the file, packed and dropped.
      TORCH_CHECK(bundle_.vision_weights, "engine: the bundle has neither a vision module nor its weights");
      const auto& file = *bundle_.vision_weights;
      vision_encoder_ = std::make_unique<VisionEncoder>(
          v, [&file](const std::string& name) { return file.load("vision." + name); }, precision, mask_ratio);
    }
  }
  // The module, its fp32 weights and the MAE decoder the runtime never runs are released
  // (343 + 100 MiB at the paper preset), and the file closed.
  bundle_.vision = models::MaskedAutoencoderViT(nullptr);
  bundle_.vision_weights.reset();
  cross_ = dynamic_cast<models::CrossAttentionFusionImpl*>(bundle_.fusion.get());
  const auto& ts = bundle_.config.ts;
  {
    // Made on a team of one, as tick() runs them: a oneDNN primitive keeps the thread count it was
    // made with, and the CNN's would otherwise wake the encoder's threads on every tick (0.6
    // against 0.5 ms a cached tick at runtime.threads 2). The image K/V projection makes its
    // primitive on the vision thread, at its first frame.
    const ScopedTeamSize team(1);
    if (bundle_.fusion->uses_time_series()) tick_cnn_ = std::make_unique<TickCausalCnn>(bundle_.ts, ts);
    if (cross_) {
      tick_fusion_ = std::make_unique<TickFusionRegressor>(*cross_, bundle_.regressor, bundle_.config.fusion,
                                                           parse_vision_precision(runtime_.vision_precision));
    }
  }
  if (proprioception_.channels() != ts.input_channels) {
    throw std::invalid_argument("model bundle: " + std::to_string(proprioception_.channels()) +
                                " channels named, the config has ts.input_channels = " +
                                std::to_string(ts.input_channels));
  }
  raw_window_.resize(static_cast<size_t>(ts.input_channels * ts.window));
  series_ = torch::zeros({1, ts.input_channels, ts.window});
  mean_ = bundle_.mean;
  for (float s : bundle_.std) inv_std_.push_back(1.0f / s);
  // The packing's temporaries (each fp32 weight as read) passed through the allocator's cache.
  release_cached_cpu_memory();
  if (options.vision_thread && bundle_.fusion->uses_image()) {
    vision_thread_ = std::thread([this] { vision_loop(); });
  }
}

Engine::~Engine() {
  {
    std::lock_guard<std::mutex> lock(frame_mutex_);
    stop_ = true;
  }
  frame_ready_.notify_all();
  if (vision_thread_.joinable()) vision_thread_.join();
}

void Engine::on_camera(const data::CameraFrame& frame) {
  if (!bundle_.fusion->uses_image()) return;
  std::lock_guard<std::mutex> lock(frame_mutex_);
  {
    std::lock_guard<std::mutex> s(stats_mutex_);
    ++stats_.frames_received;
    if (frame.rgb.type() != CV_8UC3 || frame.rgb.rows < bundle_.config.vision.crop ||
        frame.rgb.cols < bundle_.config.vision.crop || !std::isfinite(frame.stamp)) {
      ++stats_.frames_rejected;
      return;
    }
    const uint64_t hash = frame_hash(frame.rgb);
    if (hash == last_frame_hash_) {
      ++stats_.frames_frozen;
      return;
    }
    last_frame_hash_ = hash;
    if (has_pending_) ++stats_.frames_superseded;
  }
  // Only the crop the encoder reads (reusing the buffer while the crop size stays the same).
  data::bottom_centre_crop(frame.rgb, bundle_.config.vision.crop, "camera").copyTo(pending_);
  pending_stamp_ = frame.stamp;
  has_pending_ = true;
  frame_ready_.notify_one();
}

void Engine::on_imu(const data::ImuSample& sample) { proprioception_.add_imu(sample); }

void Engine::on_joints(const data::JointStateSample& sample) { proprioception_.add_joints(sample); }

std::shared_ptr<const Engine::VisionResult> Engine::encode(const cv::Mat& rgb, double stamp) {
  c10::InferenceMode inference;
  use_threads_on_this_thread(runtime_.threads);
  const auto& v = bundle_.config.vision;
  const auto image = data::to_encoder_size(data::bottom_centre_crop(rgb, v.crop, "camera"), v.image_size);
  const double ratio = v.mask_at_inference == "none" ? 0.0 : v.mask_ratio;
  const auto noise = models::masking_noise(1, v.num_patches(), frame_seed(stamp));
  auto result = std::make_shared<VisionResult>();
  result->stamp = stamp;
  result->tokens = vision_encoder_->encode_rgb(image.data, static_cast<int64_t>(image.step), ratio, noise);
  if (tick_fusion_) result->image_kv = tick_fusion_->image_kv(result->tokens);
  return result;
}

bool Engine::encode_pending_frame() {
  cv::Mat rgb;
  double stamp;
  {
    std::lock_guard<std::mutex> lock(frame_mutex_);
    if (!has_pending_) return false;
    std::swap(rgb, pending_);
    std::swap(pending_, spare_);
    stamp = pending_stamp_;
    has_pending_ = false;
    ++encoding_;
  }
  // However the encoding ends, it is no longer in progress (wait_for_vision waits for that), and
  // its buffer is the camera's spare again.
  auto done = [this, &rgb] {
    {
      std::lock_guard<std::mutex> lock(frame_mutex_);
      --encoding_;
      if (spare_.empty()) std::swap(spare_, rgb);
    }
    frame_ready_.notify_all();
  };
  std::shared_ptr<const VisionResult> result;
  try {
    result = encode(rgb, stamp);
  } catch (...) {
    done();
    throw;
  }
  {
    std::lock_guard<std::mutex> lock(result_mutex_);
    result_ = std::move(result);
  }
  {
    std::lock_guard<std::mutex> s(stats_mutex_);
    ++stats_.frames_encoded;
  }
  done();
  return true;
}

void Engine::vision_loop() {
  while (true) {
    {
      std::unique_lock<std::mutex> lock(frame_mutex_);
      frame_ready_.wait(lock, [&] { return stop_ || has_pending_; });
      if (stop_) return;
    }
    try {
      encode_pending_frame();
    } catch (const data::ImageError&) {
      // Bad input that on_camera's checks let through: counted; the camera timeout takes over.
      std::lock_guard<std::mutex> s(stats_mutex_);
      ++stats_.frames_rejected;
    } catch (const std::exception& e) {
      // Anything else is a bug in the encoder (or memory exhausted): no fallback may hide it.
      util::invariant_broken("the vision encoder threw", e.what(), __FILE__, __LINE__);
    }
  }
}

void Engine::wait_for_vision() {
  std::unique_lock<std::mutex> lock(frame_mutex_);
  frame_ready_.wait(lock, [&] { return stop_ || (!has_pending_ && encoding_ == 0) || !vision_thread_.joinable(); });
}

gait::GaitParameters Engine::fallback(double dt) const {
  const gait::GaitParameters safe{runtime_.safe_step_height, runtime_.safe_hip_splay};
  const auto current = window_.current();
  if (!current) return safe;
  const double a = 1.0 - std::exp(-std::max(0.0, dt) / runtime_.fallback_time_constant_s);
  return {current->step_height + a * (safe.step_height - current->step_height),
          current->hip_splay + a * (safe.hip_splay - current->hip_splay)};
}

TickOutput Engine::tick(double now) {
  c10::InferenceMode inference;
  use_threads_on_this_thread(1);  // the tick's ops are too small to split
  TickOutput out;
  out.stamp = now;
  out.proposal = {kNaN, kNaN};
  const double dt = last_tick_ < 0 ? 1.0 / runtime_.control_rate_hz : std::clamp(now - last_tick_, 0.0, 1.0);
  last_tick_ = now;

  const bool wants_series = bundle_.fusion->uses_time_series();
  const bool wants_image = bundle_.fusion->uses_image();
  bool proprioception_ok = true;
  if (wants_series) {
    const double t_end = std::min({now, proprioception_.last_imu(), proprioception_.last_joints()});
    proprioception_ok = now - proprioception_.last_imu() <= runtime_.proprioception_timeout_s &&
                        now - proprioception_.last_joints() <= runtime_.proprioception_timeout_s &&
                        proprioception_.window_ending_at(t_end, raw_window_.data());
  }
  std::shared_ptr<const VisionResult> vision;
  {
    std::lock_guard<std::mutex> lock(result_mutex_);
    vision = result_;
  }
  out.image_age_s = vision ? now - vision->stamp : std::numeric_limits<double>::infinity();
  const bool camera_ok = !wants_image || (vision && out.image_age_s <= runtime_.camera_timeout_s &&
                                          out.image_age_s >= -runtime_.clock_jump_s);

  gait::GaitParameters proposal;
  if (proprioception_ok && camera_ok) {
    torch::Tensor z_ts;
    if (wants_series) {
      const auto& ts = bundle_.config.ts;
      float* x = series_.data_ptr<float>();
      for (int c = 0; c < ts.input_channels; ++c) {
        const float m = mean_[static_cast<size_t>(c)], inv = inv_std_[static_cast<size_t>(c)];
        for (int k = 0; k < ts.window; ++k) {
          const size_t at = static_cast<size_t>(c * ts.window + k);
          x[at] = (raw_window_[at] - m) * inv;
        }
      }
      z_ts = tick_cnn_->forward(series_[0]);
    }
    torch::Tensor g;
    if (tick_fusion_) {
      g = tick_fusion_->forward(z_ts, vision->image_kv);
    } else {  // the Table I variants: their modules as trained
      const auto z = bundle_.fusion->forward(z_ts.defined() ? z_ts.unsqueeze(0) : z_ts,
                                             vision ? vision->tokens : torch::Tensor());
      g = bundle_.regressor->forward(z);
    }
    const float* p = g.data_ptr<float>();
    out.proposal = {p[0], p[1]};
    if (std::isfinite(out.proposal.step_height) && std::isfinite(out.proposal.hip_splay)) {
      out.health = Health::kNominal;
      proposal = out.proposal;
      ever_nominal_ = true;
    } else {
      out.health = Health::kFault;
      proposal = fallback(dt);
    }
  } else {
    out.health = !ever_nominal_ ? Health::kStarting
                 : !proprioception_ok ? Health::kProprioceptionLost
                                      : Health::kCameraLost;
    proposal = fallback(dt);
  }
  out.gait = window_.update(proposal);
  {
    std::lock_guard<std::mutex> s(stats_mutex_);
    ++stats_.ticks;
    if (out.health == Health::kNominal) ++stats_.ticks_nominal;
  }
  return out;
}

EngineStats Engine::stats() const {
  std::lock_guard<std::mutex> s(stats_mutex_);
  EngineStats copy = stats_;
  copy.proprioception = proprioception_.counters();
  return copy;
}

}  // namespace crossgait::runtime
