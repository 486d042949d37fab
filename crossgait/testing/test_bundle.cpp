#include "crossgait/testing/test_bundle.h"

#include "crossgait/bundle/model_bundle.h"
#include "crossgait/data/synchroniser.h"

namespace crossgait::testing {

std::filesystem::path save_untrained_simulator_bundle(const std::filesystem::path& dir,
                                                      const std::vector<std::string>& joint_names,
                                                      const std::map<std::string, gait::GaitParameters>& labels) {
  const char* config_text = R"(
vision: {image_size: 32, patch_size: 8, embed_dim: 32, depth: 2, num_heads: 2,
         decoder_embed_dim: 32, decoder_depth: 1, decoder_num_heads: 2}
ts: {channels: 8, depth: 2, reduced_size: 16, out_dim: 16}
fusion: {num_heads: 2, head_dim: 8, ffn_dim: 32, num_self_attention: 1, mlp_hidden: 32,
         projection_hidden: 16, projection_dim: 8}
regressor: {hidden: [16]}
)";
  auto bundle = bundle::ModelBundle::with_fresh_modules(parse_config(config_text, "untrained simulator bundle"));
  for (const auto& [terrain, gait] : labels) bundle.classes.push_back(terrain);
  bundle.channel_names = data::channel_names(joint_names);
  bundle.mean.assign(bundle.channel_names.size(), 0.0f);
  bundle.std.assign(bundle.channel_names.size(), 10.0f);
  bundle.labels = labels;
  bundle::save_model_bundle(bundle, dir / "model");
  return dir / "model";
}

const char* const kTinyEngineConfig = R"(
vision: {image_size: 32, crop: 64, patch_size: 8, embed_dim: 32, depth: 2, num_heads: 2,
         decoder_embed_dim: 32, decoder_depth: 1, decoder_num_heads: 2}
ts: {channels: 8, depth: 2, reduced_size: 16, out_dim: 16}
fusion: {num_heads: 2, head_dim: 8, ffn_dim: 32, num_self_attention: 1, mlp_hidden: 32,
         projection_hidden: 16, projection_dim: 8}
regressor: {hidden: [16]}
runtime: {camera_timeout_s: 0.5, proprioception_timeout_s: 0.2, safe_step_height: 0.12,
          safe_hip_splay: 0.13, fallback_time_constant_s: 0.5}
)";

std::filesystem::path save_tiny_engine_bundle(const std::filesystem::path& dir,
                                              const std::vector<std::string>& joint_names) {
  auto b = bundle::ModelBundle::with_fresh_modules(parse_config(kTinyEngineConfig, "tiny engine bundle"));
  b.classes = {"a", "b"};
  b.channel_names = data::channel_names(joint_names);
  b.mean.assign(b.channel_names.size(), 0.0f);
  b.mean[2] = 9.81f;  // gravity on the IMU's z axis
  b.std.assign(b.channel_names.size(), 2.0f);
  b.labels = {{"a", {0.03, 0.05}}, {"b", {0.21, 0.17}}};
  torch::NoGradGuard no_grad;
  auto params = b.regressor->named_parameters();
  for (auto& p : params) {
    if (p.key().find("weight") != std::string::npos) p.value().mul_(0.05);
  }
  params[params.size() - 1].value().copy_(torch::tensor({0.22f, 0.18f}));
  bundle::save_model_bundle(b, dir / "model");
  return dir / "model";
}

cv::Mat test_picture(int k) {
  cv::Mat rgb(80, 96, CV_8UC3);
  for (int y = 0; y < rgb.rows; ++y) {
    for (int x = 0; x < rgb.cols; ++x) {
      rgb.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uint8_t>(x * 2 + k * 5), static_cast<uint8_t>(y * 3 + k),
                                          static_cast<uint8_t>((x + y + 7 * k) % 256));
    }
  }
  return rgb;
}

}  // namespace crossgait::testing
