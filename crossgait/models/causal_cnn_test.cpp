// The causal CNN and its triplet loss against a PyTorch reference written after Franceschi et al.
#include "crossgait/models/causal_cnn.h"

#include <gtest/gtest.h>

#include "crossgait/checkpoint/state_dict_io.h"
#include "crossgait/testing/test_support.h"
#include "crossgait/models/triplet_loss.h"

namespace crossgait::models {
namespace {

TimeSeriesConfig tiny_ts() {
  TimeSeriesConfig c;
  c.input_channels = 6;
  c.window = 30;
  c.channels = 8;
  c.depth = 3;
  c.reduced_size = 12;
  c.out_dim = 10;
  return c;
}

std::vector<int64_t> to_vector(const torch::Tensor& t) {
  auto c = t.contiguous().to(torch::kLong);
  return {c.data_ptr<int64_t>(), c.data_ptr<int64_t>() + c.numel()};
}

TripletSample sample_from(const testing::Reference& ref) {
  TripletSample s;
  s.positive_length = ref.at("sample.positive_length").item<int64_t>();
  s.anchor_length = ref.at("sample.anchor_length").item<int64_t>();
  s.anchor_begin = to_vector(ref.at("sample.anchor_begin"));
  s.positive_begin = to_vector(ref.at("sample.positive_begin"));
  const auto& series = ref.at("sample.negative_series");
  const auto& begin = ref.at("sample.negative_begin");
  for (int64_t k = 0; k < series.size(0); ++k) {
    s.negative_series.push_back(to_vector(series[k]));
    s.negative_begin.push_back(to_vector(begin[k]));
  }
  return s;
}

class CausalCnnParity : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { ref_ = new testing::Reference(testing::make_reference("cnn")); }
  static void TearDownTestSuite() { delete ref_; }
  CausalCnnEncoder load() {
    CausalCnnEncoder encoder(tiny_ts());
    auto report = checkpoint::load_state_dict(*encoder, ref_->model, ref_->file.string());
    EXPECT_TRUE(report.missing.empty() && report.unexpected.empty());
    return encoder;
  }
  void expect_grads(CausalCnnEncoder& encoder, const std::string& prefix) {
    for (const auto& item : encoder->named_parameters()) {
      SCOPED_TRACE(item.key());
      EXPECT_TENSOR_NEAR(item.value().grad(), ref_->at(prefix + item.key()), 1e-5);
    }
  }
  static testing::Reference* ref_;
};
testing::Reference* CausalCnnParity::ref_ = nullptr;

TEST_F(CausalCnnParity, ForwardAndGradientsMatchPyTorch) {
  auto encoder = load();
  auto out = encoder->forward(ref_->at("x"));
  EXPECT_TENSOR_NEAR(out, ref_->at("out"), 1e-5);
  (out * ref_->at("out_weights")).sum().backward();
  expect_grads(encoder, "grad.");
}

TEST_F(CausalCnnParity, TripletLossAndGradientsMatchFranceschi) {
  auto encoder = load();
  auto loss = triplet_loss(encoder, ref_->at("x"), ref_->at("train"), sample_from(*ref_));
  EXPECT_TENSOR_NEAR(loss, ref_->at("triplet_loss"), 1e-5);
  loss.backward();
  expect_grads(encoder, "grad_triplet.");
}

TEST(CausalCnn, IsCausal) {
  torch::manual_seed(0);
  auto config = tiny_ts();
  CausalCnnEncoder encoder(config);
  torch::NoGradGuard no_grad;
  auto x = torch::randn({2, config.input_channels, config.window});
  auto before = encoder->features(x);
  for (int64_t t : {0, 7, 15, 28}) {
    auto changed = x.clone();
    changed.narrow(2, t + 1, config.window - t - 1).normal_();  // everything after t
    auto after = encoder->features(changed);
    SCOPED_TRACE(t);
    EXPECT_TRUE(after.narrow(2, 0, t + 1).equal(before.narrow(2, 0, t + 1)));
    EXPECT_FALSE(after.narrow(2, t + 1, config.window - t - 1)
                     .equal(before.narrow(2, t + 1, config.window - t - 1)));
  }
}

TEST(CausalCnn, PaperSizesGiveA160Latent) {
  TimeSeriesConfig paper;
  CausalCnnEncoder encoder(paper);
  torch::NoGradGuard no_grad;
  EXPECT_EQ(encoder->forward(torch::randn({2, 18, 100})).sizes(), torch::IntArrayRef({2, 160}));
}

TEST(TripletSampling, DrawsWindowsInsideTheSeries) {
  std::mt19937_64 rng(5);
  const int64_t length = 100, batch = 16, candidates = 7;
  for (int trial = 0; trial < 200; ++trial) {
    auto s = draw_triplet_sample(batch, candidates, length, 10, rng);
    ASSERT_GE(s.positive_length, 1);
    ASSERT_LE(s.positive_length, s.anchor_length);
    ASSERT_LE(s.anchor_length, length);
    ASSERT_EQ(s.negative_series.size(), 10u);
    for (int64_t j = 0; j < batch; ++j) {
      ASSERT_GE(s.anchor_begin[j], 0);
      ASSERT_LE(s.anchor_begin[j] + s.anchor_length, length);
      ASSERT_GE(s.positive_begin[j], s.anchor_begin[j]);  // positive inside its anchor
      ASSERT_LE(s.positive_begin[j] + s.positive_length, s.anchor_begin[j] + s.anchor_length);
      for (size_t k = 0; k < 10; ++k) {
        ASSERT_LT(s.negative_series[k][j], candidates);
        ASSERT_LE(s.negative_begin[k][j] + s.positive_length, length);
      }
    }
  }
}

}  // namespace
}  // namespace crossgait::models
