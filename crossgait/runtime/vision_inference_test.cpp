// The vision encoder at inference: its fp32 forward is the MAE encoder's, and bf16 / int8 stay
// close to fp32 on the same images (cosine similarity of every token); the encoder's own
// kernels (int8 quantisation, LayerNorm, self-attention) against LibTorch's.
#include "crossgait/runtime/vision_inference.h"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <limits>
#include <memory>

#include "crossgait/config/config.h"
#include "crossgait/data/image_preprocess.h"
#include "crossgait/runtime/vision_kernels.h"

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

// The runtime's path from a camera crop (uint8, rows with a stride) equals preprocessing the
// whole image and encoding it, masked and unmasked.
TEST(VisionInference, EncodingTheRgbCropEqualsEncodingThePreprocessedImage) {
  auto model = small_encoder();
  const auto& v = model->config();
  VisionEncoder encoder(model, VisionPrecision::kFp32);
  cv::Mat frame(v.image_size + 9, v.image_size + 21, CV_8UC3);
  cv::randu(frame, cv::Scalar::all(0), cv::Scalar::all(256));
  const cv::Mat crop = data::bottom_centre_crop(frame, v.image_size, "test");
  ASSERT_FALSE(crop.isContinuous());  // the stride is exercised
  const auto image = data::to_encoder_input(crop, v.image_size).unsqueeze(0);
  for (double ratio : {0.0, v.mask_ratio}) {
    const auto noise = models::masking_noise(1, v.num_patches(), 17);
    const auto expected = encoder.encode(image, ratio, noise);
    const auto actual = encoder.encode_rgb(crop.data, static_cast<int64_t>(crop.step), ratio, noise);
    ASSERT_EQ(actual.sizes(), expected.sizes()) << ratio;
    EXPECT_LT((actual - expected).abs().max().item<double>(), 1e-5) << ratio;
  }
}

// The engine's encoder, packed for a frame and its plain weights dropped, gives the same tokens
// as before at every precision, and the model it was built from can go. Another token count
// (unmasked: 50 tokens, not 13) runs on the same packed weights: oneDNN's layout for them does
// not depend on the count here.
TEST(VisionInference, PackedForFramesTheEncoderKeepsItsTokensWithoutThePlainWeights) {
  for (auto precision : {VisionPrecision::kFp32, VisionPrecision::kBf16, VisionPrecision::kInt8}) {
    if (!vision_precision_unavailable(precision).empty()) continue;
    SCOPED_TRACE(vision_precision_name(precision));
    auto model = small_encoder();
    const auto& v = model->config();
    cv::Mat crop(v.image_size, v.image_size, CV_8UC3);
    cv::randu(crop, cv::Scalar::all(0), cv::Scalar::all(256));
    const auto noise = models::masking_noise(1, v.num_patches(), 23);
    const VisionEncoder plain(model, precision);
    const auto before = plain.encode_rgb(crop.data, static_cast<int64_t>(crop.step), v.mask_ratio, noise);
    const auto unmasked = plain.encode_rgb(crop.data, static_cast<int64_t>(crop.step), 0.0, noise);
    auto encoder = std::make_unique<VisionEncoder>(model, precision, v.mask_ratio);
    model = models::MaskedAutoencoderViT(nullptr);  // the module and its weights are gone
    const auto after = encoder->encode_rgb(crop.data, static_cast<int64_t>(crop.step), v.mask_ratio, noise);
    EXPECT_TRUE(torch::equal(before, after));
    EXPECT_TRUE(torch::equal(unmasked, encoder->encode_rgb(crop.data, static_cast<int64_t>(crop.step), 0.0, noise)));
  }
}

// bf16 keeps 8 significant bits (relative rounding 2^-9 = 0.2 % per value); through 6 residual
// blocks the tokens' relative error stays at a few percent, and a relative error e gives a
// cosine of about 1 - e^2 / 2: 0.999 leaves room for e = 4 %. int8 weights per channel
// (1/254 of each row's range) and activations per call (1/255 of the tensor's range) are
// coarser: e up to 10 %, cosine 0.995. Measured values are printed (docs/benchmarks.md).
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

// The int8 Linear's weights quantised as torch quantises them: s = max |w| / 127 per row and
// round(w / s) half to even. Rows whose largest weight is 127 have s = 1 exactly, so halves stay
// halves (2.5 -> 2, 3.5 -> 4, -0.5 -> -0), and an input whose largest value is 127 is its own
// quantisation: the output is then an exact sum of integer products.
TEST(VisionInference, Int8LinearQuantisesItsWeightsAsTorchDoes) {
  if (const auto why = vision_precision_unavailable(VisionPrecision::kInt8); !why.empty()) GTEST_SKIP() << why;
  const int64_t n = 6, k = 16;
  torch::manual_seed(3);
  auto weight = torch::randint(-40, 40, {n, k}).to(torch::kFloat) / 2;  // halves and integers
  weight.select(1, 0).fill_(127);
  weight[5] = torch::randn({k});  // a row of another scale: s = max |w| / 127 not 1
  const auto bias = torch::arange(n).to(torch::kFloat);
  auto x = torch::randint(-20, 20, {3, k}).to(torch::kFloat);
  x[0][1] = 127;
  const PreparedLinear linear(weight, bias, VisionPrecision::kInt8);
  const auto scales = std::get<0>(weight.abs().max(1)).clamp_min(1e-12) / 127.0;
  const auto q = (weight / scales.view({n, 1})).round().clamp(-127, 127);
  const auto expected = torch::mm(x.to(torch::kDouble), q.to(torch::kDouble).t()) * scales.to(torch::kDouble) +
                        bias.to(torch::kDouble);
  const auto actual = linear(x).to(torch::kDouble);
  EXPECT_TRUE(torch::equal(actual.narrow(1, 0, 5), expected.narrow(1, 0, 5)))
      << actual.narrow(1, 0, 5) << expected.narrow(1, 0, 5);
  EXPECT_TRUE(torch::allclose(actual, expected, 1e-5, 1e-5)) << actual << expected;
}

// Sizes that split over both threads with a tail past the vector width, and one that does not split.
TEST(VisionKernels, EqualsTorchsRoundHalfEvenAndSaturates) {
  at::set_num_threads(2);
  for (int64_t n : {int64_t{100003}, int64_t{37}}) {
    torch::manual_seed(static_cast<uint64_t>(n));
    auto x = (torch::randn({n}) * 30).clamp(-100, 100);
    x[n / 3] = -127.0f;  // the largest magnitude, in the middle: the scale is exactly 1
    const float largest = max_abs(x.data_ptr<float>(), static_cast<size_t>(n));
    EXPECT_EQ(largest, 127.0f) << n;
    // Exact halves go to the even neighbour, as torch.round does.
    x[1] = 2.5f;
    x[2] = -3.5f;
    x[n - 1] = 0.5f;
    const float inverse = 127.0f / largest;
    std::vector<int8_t> q(static_cast<size_t>(n));
    quantize_int8(x.data_ptr<float>(), static_cast<size_t>(n), inverse, q.data());
    const auto expected = (x * inverse).round().clamp(-127, 127).to(torch::kChar);
    const auto actual = torch::from_blob(q.data(), {n}, torch::kChar);
    EXPECT_TRUE(torch::equal(actual, expected)) << n << ": " << (actual != expected).sum().item<int64_t>()
                                                << " values differ";
    EXPECT_EQ(q[1], 2);
    EXPECT_EQ(q[2], -4);
    EXPECT_EQ(q[static_cast<size_t>(n - 1)], 0);
    // Values past the scale saturate at +-127, not wrap.
    quantize_int8(x.data_ptr<float>(), static_cast<size_t>(n), 10 * inverse, q.data());
    EXPECT_EQ(q[static_cast<size_t>(n / 3)], -127);
  }
  EXPECT_EQ(max_abs(nullptr, 0), 0.0f);
}

TEST(VisionKernels, ANanAnywhereMakesTheMaximumNan) {
  at::set_num_threads(2);
  const int64_t n = 70001;
  for (int64_t at : {int64_t{5}, n / 2, n - 1}) {
    auto x = torch::randn({n});
    x[at] = std::numeric_limits<float>::quiet_NaN();
    EXPECT_TRUE(std::isnan(max_abs(x.data_ptr<float>(), static_cast<size_t>(n)))) << at;
  }
}

// LayerNorm as LibTorch's (the vector path at d = 768, the scalar one at d = 20), and the
// largest |y| it returns is the output's.
TEST(VisionKernels, LayerNormEqualsTorchsAndReturnsItsLargestMagnitude) {
  at::set_num_threads(2);
  for (int64_t d : {int64_t{768}, int64_t{20}}) {
    torch::manual_seed(static_cast<uint64_t>(d));
    const int64_t rows = 50;
    const auto x = torch::randn({rows, d}) * 4 + 3;
    const auto gamma = torch::randn({d}), beta = torch::randn({d});
    auto y = torch::empty({rows, d});
    const float largest = layer_norm(x.data_ptr<float>(), rows, static_cast<size_t>(d), gamma.data_ptr<float>(),
                                     beta.data_ptr<float>(), 1e-6f, y.data_ptr<float>());
    const auto expected = at::layer_norm(x, {d}, gamma, beta, 1e-6);
    EXPECT_LT((y - expected).abs().max().item<double>(), 1e-5) << d;
    EXPECT_EQ(largest, y.abs().max().item<float>()) << d;
    for (int64_t row : {int64_t{0}, rows - 1}) {  // a NaN stays whichever row's maximum comes after it
      auto with_nan = x.clone();
      with_nan[row][d / 2] = std::numeric_limits<float>::quiet_NaN();
      EXPECT_TRUE(std::isnan(layer_norm(with_nan.data_ptr<float>(), rows, static_cast<size_t>(d),
                                        gamma.data_ptr<float>(), beta.data_ptr<float>(), 1e-6f, y.data_ptr<float>())))
          << d << ", NaN in row " << row;
    }
  }
}

// The fused self-attention against LibTorch's softmax(q k^T / sqrt(d)) v: the vector path (head
// width 64; 50 tokens, a frame's, and 197, a whole image's, past a 64-token block; head width 48,
// a narrower last tile), the scalar one (head width 8), over two images. Its largest |out| is the
// output's, and a NaN in q or in v reaches the output and that maximum.
TEST(VisionKernels, SelfAttentionEqualsTorchsAndReturnsItsLargestMagnitude) {
  at::set_num_threads(2);
  struct Shape {
    int64_t images, tokens, heads, head_dim;
  };
  for (const auto& shape : {Shape{2, 50, 12, 64}, Shape{1, 197, 3, 64}, Shape{1, 50, 2, 48}, Shape{2, 13, 3, 8}}) {
    const auto [n, t, h, d] = shape;
    torch::manual_seed(static_cast<uint64_t>(t * d));
    const auto qkv = torch::randn({n * t, 3 * h * d}) * 2;
    auto out = torch::empty({n * t, h * d});
    const float largest = self_attention(qkv.data_ptr<float>(), static_cast<size_t>(n), static_cast<size_t>(t),
                                         static_cast<size_t>(h), static_cast<size_t>(d), out.data_ptr<float>());
    // [N, T, 3, H, d] -> q, k, v [N, H, T, d]
    const auto parts = qkv.view({n, t, 3, h, d}).permute({2, 0, 3, 1, 4});
    const auto scores = torch::matmul(parts[0], parts[1].transpose(-2, -1)) / std::sqrt(static_cast<double>(d));
    const auto expected = torch::matmul(torch::softmax(scores, -1), parts[2]).permute({0, 2, 1, 3}).reshape({n * t, h * d});
    EXPECT_LT((out - expected).abs().max().item<double>(), 2e-5) << t << " tokens, head width " << d;
    EXPECT_EQ(largest, out.abs().max().item<float>()) << t << " tokens, head width " << d;
    for (int64_t at : {int64_t{0}, 3 * h * d - 1}) {  // the first q value, the last v value
      auto with_nan = qkv.clone();
      with_nan[n * t - 1][at] = std::numeric_limits<float>::quiet_NaN();
      const float m = self_attention(with_nan.data_ptr<float>(), static_cast<size_t>(n), static_cast<size_t>(t),
                                     static_cast<size_t>(h), static_cast<size_t>(d), out.data_ptr<float>());
      EXPECT_TRUE(std::isnan(m)) << t << " tokens, head width " << d << ", NaN at " << at;
      EXPECT_TRUE(torch::isnan(out).any().item<bool>()) << t << " tokens, head width " << d << ", NaN at " << at;
    }
  }
}

// NaN in, NaN out at int8 as at fp32 (the engine's tick rejects a non-finite result), not finite
// garbage from a NaN scale.
TEST(VisionInference, Int8PassesANanOnLikeFp32) {
  auto model = small_encoder();
  const auto& v = model->config();
  auto x = images(1, v.image_size);
  x[0][1][7][9] = std::numeric_limits<float>::quiet_NaN();
  const auto noise = models::masking_noise(1, v.num_patches(), 5);
  for (auto precision : {VisionPrecision::kFp32, VisionPrecision::kInt8}) {
    const auto tokens = VisionEncoder(model, precision).encode(x, 0.0, noise);
    EXPECT_TRUE(torch::isnan(tokens).any().item<bool>()) << vision_precision_name(precision);
  }
}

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
