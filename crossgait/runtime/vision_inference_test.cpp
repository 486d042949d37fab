// The vision encoder at inference: its fp32 forward is the MAE encoder's, and bf16 / int8 stay
// close to fp32 on the same images (cosine similarity of every token).
#include "crossgait/runtime/vision_inference.h"

#include <gtest/gtest.h>

#include <iostream>

#include "crossgait/config/config.h"

namespace crossgait::runtime {
namespace {

// The small preset's encoder (ViT width 192, 6 blocks, 112 px: 49 patches), fresh MAE weights.
models::MaskedAutoencoderViT small_encoder() {
  torch::manual_seed(3);
  auto model = models::MaskedAutoencoderViT(load_preset("small").vision);
  model->eval();
  return model;
}

// Images with structure (smooth gradients and blobs) plus noise, ImageNet-normalised range.
torch::Tensor images(int64_t n, int64_t size) {
  auto grid = torch::linspace(-1, 1, size);
  auto y = grid.view({1, 1, size, 1}), x = grid.view({1, 1, 1, size});
  auto phase = torch::arange(n * 3, torch::kFloat).view({n, 3, 1, 1});
  return (torch::sin(3 * x + phase) * torch::cos(2 * y - phase) * 1.5 + 0.3 * torch::randn({n, 3, size, size}));
}

// Per-token cosine similarity [N, T].
torch::Tensor token_cosine(const torch::Tensor& a, const torch::Tensor& b) {
  return torch::cosine_similarity(a, b, /*dim=*/-1);
}

TEST(VisionInference, Fp32IsTheMaeEncoder) {
  auto model = small_encoder();
  const auto& v = model->config();
  VisionEncoder encoder(model, VisionPrecision::kFp32);
  const auto x = images(2, v.image_size);
  torch::NoGradGuard no_grad;
  for (double ratio : {0.0, v.mask_ratio}) {
    const auto noise = models::masking_noise(2, v.num_patches(), 11);
    const auto expected = model->encode(x, ratio, noise).tokens;
    const auto actual = encoder.encode(x, ratio, noise);
    ASSERT_EQ(actual.sizes(), expected.sizes());
    EXPECT_LT((actual - expected).abs().max().item<double>(), 1e-5) << ratio;
  }
}

// bf16 keeps 8 significant bits (relative rounding 2^-9 = 0.2 % per value); through 6 residual
// blocks the tokens' relative error stays at a few percent, and a relative error e gives a
// cosine of about 1 - e^2 / 2: 0.999 leaves room for e = 4 %. int8 weights per channel
// (1/254 of each row's range) and activations per call (1/255 of the tensor's range) are
// coarser: e up to 10 %, cosine 0.995. Measured values are printed (README, Runtime benchmark).
void expect_close_to_fp32(VisionPrecision precision, double min_mean_cosine, double min_cosine) {
  if (const auto why = vision_precision_unavailable(precision); !why.empty()) GTEST_SKIP() << why;
  auto model = small_encoder();
  const auto& v = model->config();
  VisionEncoder reference(model, VisionPrecision::kFp32), fast(model, precision);
  const auto x = images(4, v.image_size);
  const auto noise = models::masking_noise(4, v.num_patches(), 5);
  const auto expected = reference.encode(x, v.mask_ratio, noise);
  const auto actual = fast.encode(x, v.mask_ratio, noise);
  ASSERT_EQ(actual.scalar_type(), torch::kFloat);
  ASSERT_EQ(actual.sizes(), expected.sizes());
  ASSERT_TRUE(torch::isfinite(actual).all().item<bool>());
  const auto cosine = token_cosine(actual, expected);
  // The pooled embedding (mean over tokens) as the fusion sees the image overall.
  const double pooled = torch::cosine_similarity(actual.mean(1), expected.mean(1), -1).min().item<double>();
  std::cout << "[ " << vision_precision_name(precision) << " vs fp32 ] token cosine mean "
            << cosine.mean().item<double>() << ", min " << cosine.min().item<double>() << ", pooled min " << pooled
            << ", relative error " << ((actual - expected).norm() / expected.norm()).item<double>() << "\n";
  EXPECT_GT(cosine.mean().item<double>(), min_mean_cosine);
  EXPECT_GT(cosine.min().item<double>(), min_cosine);
  EXPECT_GT(pooled, min_mean_cosine);
  // And it is not fp32 in disguise.
  EXPECT_GT((actual - expected).abs().max().item<double>(), 1e-6);
}

TEST(VisionInference, Bf16TokensAreCloseToFp32) { expect_close_to_fp32(VisionPrecision::kBf16, 0.999, 0.995); }

TEST(VisionInference, Int8TokensAreCloseToFp32) { expect_close_to_fp32(VisionPrecision::kInt8, 0.995, 0.98); }

TEST(VisionInference, NamesParse) {
  for (auto p : {VisionPrecision::kFp32, VisionPrecision::kBf16, VisionPrecision::kInt8}) {
    EXPECT_EQ(parse_vision_precision(vision_precision_name(p)), p);
  }
  EXPECT_TRUE(vision_precision_unavailable(VisionPrecision::kFp32).empty());
  try {
    parse_vision_precision("fp8");
    ADD_FAILURE();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("runtime.vision_precision"), std::string::npos);
  }
}

}  // namespace
}  // namespace crossgait::runtime
