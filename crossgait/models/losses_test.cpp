// SupCon and VICReg against PyTorch versions of Khosla et al.'s and Bardes et al.'s code.
#include <gtest/gtest.h>

#include "crossgait/models/supcon_loss.h"
#include "crossgait/testing/test_support.h"
#include "crossgait/models/vicreg_loss.h"

namespace crossgait::models {
namespace {

class LossParity : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { ref_ = new testing::Reference(testing::make_reference("losses")); }
  static void TearDownTestSuite() { delete ref_; }
  static testing::Reference* ref_;
};
testing::Reference* LossParity::ref_ = nullptr;

TEST_F(LossParity, SupConLossAndGradientMatch) {
  auto features = ref_->at("supcon.features").clone().requires_grad_(true);
  auto loss = supcon_loss(features, ref_->at("supcon.labels"), 0.05, 0.07);
  EXPECT_TENSOR_NEAR(loss, ref_->at("supcon.loss"), 1e-5);
  loss.backward();
  EXPECT_TENSOR_NEAR(features.grad(), ref_->at("supcon.grad"), 1e-5);
}

TEST_F(LossParity, VicregLossAndGradientsMatch) {
  auto x = ref_->at("vicreg.x").clone().requires_grad_(true);
  auto y = ref_->at("vicreg.y").clone().requires_grad_(true);
  auto loss = vicreg_loss(x, y);
  EXPECT_TENSOR_NEAR(loss, ref_->at("vicreg.loss"), 1e-5);
  loss.backward();
  EXPECT_TENSOR_NEAR(x.grad(), ref_->at("vicreg.grad_x"), 1e-5);
  EXPECT_TENSOR_NEAR(y.grad(), ref_->at("vicreg.grad_y"), 1e-5);
}

TEST(SupConLoss, HandDerivedTwoPairs) {
  // Two classes, each a pair of identical unit vectors, the classes orthogonal: for every
  // anchor the positive has logit 1/tau, the negatives 0, so the loss is
  // -(tau/base) * log(e^{1/tau} / (e^{1/tau} + 2)).
  auto features = torch::tensor({{1.f, 0.f}, {2.f, 0.f}, {0.f, 1.f}, {0.f, 3.f}});
  auto labels = torch::tensor({0, 0, 1, 1}, torch::kLong);
  const double tau = 0.5, base = 0.07;
  const double expected = -(tau / base) * std::log(std::exp(1 / tau) / (std::exp(1 / tau) + 2));
  EXPECT_NEAR(supcon_loss(features, labels, tau, base).item<double>(), expected, 1e-5);
}

TEST(SupConLoss, BatchWithoutPositivesIsZero) {
  auto features = torch::randn({3, 4}, torch::requires_grad());
  auto loss = supcon_loss(features, torch::tensor({0, 1, 2}, torch::kLong), 0.05, 0.07);
  EXPECT_EQ(loss.item<double>(), 0.0);
  loss.backward();  // still differentiable
}

}  // namespace
}  // namespace crossgait::models
