// Fusion variants, projection head and regressor against PyTorch (reference_modules.py).
#include <gtest/gtest.h>

#include "crossgait/models/cross_attention_fusion.h"
#include "crossgait/models/mlp_fusion.h"
#include "crossgait/models/projection_head.h"
#include "crossgait/models/regressor.h"
#include "crossgait/checkpoint/state_dict_io.h"
#include "crossgait/testing/test_support.h"

namespace crossgait::models {
namespace {

FusionConfig tiny_fusion() {
  FusionConfig c;
  c.num_heads = 4;
  c.head_dim = 5;
  c.ffn_dim = 24;
  c.num_self_attention = 2;
  c.mlp_hidden = 16;
  c.projection_hidden = 10;
  c.projection_dim = 6;
  return c;
}

TEST(FusionParity, EveryModuleAndInputGradientMatchesPyTorch) {
  auto ref = testing::make_reference("fusion");
  const int d = 12, de = 20;
  auto config = tiny_fusion();
  CrossAttentionFusion fusion(d, de, config);
  MlpFusion mlp(d, de, config);
  ProjectionHead head(d, config);
  RegressorConfig regressor_config;
  regressor_config.hidden = {9, 7};
  GaitRegressor regressor(d, regressor_config);
  std::vector<std::pair<std::string, torch::nn::Module*>> parts = {
      {"fusion", fusion.ptr().get()}, {"mlp", mlp.ptr().get()},
      {"head", head.ptr().get()}, {"regressor", regressor.ptr().get()}};
  for (auto& [name, module] : parts) {
    module->eval();  // dropout off, as in the reference
    checkpoint::LoadOptions options;
    options.prefix = name + ".";
    auto report = checkpoint::load_state_dict(*module, ref.model, ref.file.string(), options);
    EXPECT_TRUE(report.missing.empty()) << name;
  }
  auto z_ts = ref.at("z_ts").clone().requires_grad_(true);
  auto z_img = ref.at("z_img").clone().requires_grad_(true);
  std::map<std::string, torch::Tensor> outs = {{"fusion", fusion->forward(z_ts, z_img)},
                                               {"mlp", mlp->forward(z_ts, z_img)},
                                               {"head", head->forward(z_ts)},
                                               {"regressor", regressor->forward(z_ts)}};
  auto total = torch::zeros({});
  for (auto& [name, out] : outs) {
    SCOPED_TRACE(name);
    EXPECT_TENSOR_NEAR(out, ref.at("out." + name), 1e-5);
    total = total + (out * ref.at("weights." + name)).sum();
  }
  total.backward();
  EXPECT_TENSOR_NEAR(z_ts.grad(), ref.at("grad.z_ts"), 1e-5);
  EXPECT_TENSOR_NEAR(z_img.grad(), ref.at("grad.z_img"), 1e-5);
  for (auto& [name, module] : parts) {
    for (const auto& item : module->named_parameters()) {
      SCOPED_TRACE(name + "." + item.key());
      const auto& expected = ref.at("grad." + name + "." + item.key());
      if (item.key().find("k_proj.bias") != std::string::npos) {
        // A key bias adds the same q.b to every logit, which softmax ignores: its gradient is
        // exactly zero, so both sides hold rounding noise only.
        EXPECT_LT(item.value().grad().norm().item<double>(), 1e-5);
        EXPECT_LT(expected.norm().item<double>(), 1e-5);
        continue;
      }
      EXPECT_TENSOR_NEAR(item.value().grad(), expected, 1e-5);
    }
  }
}

TEST(CrossAttentionFusion, CachedImageKeysValuesGiveTheSameOutput) {
  torch::manual_seed(1);
  CrossAttentionFusion fusion(12, 20, tiny_fusion());
  fusion->eval();
  torch::NoGradGuard no_grad;
  auto z_img = torch::randn({1, 7, 20});
  auto kv = fusion->image_kv(z_img);
  for (int tick = 0; tick < 3; ++tick) {
    auto z_ts = torch::randn({1, 12});
    EXPECT_TRUE(fusion->forward_cached(z_ts, kv).equal(fusion->forward(z_ts, z_img)));
  }
}

TEST(CrossAttentionFusion, TheSingleTokenShortcutWithoutGradientsIsTheFullAttention) {
  torch::manual_seed(2);
  CrossAttentionFusion fusion(12, 20, tiny_fusion());
  fusion->eval();
  const auto z_ts = torch::randn({3, 12}), z_img = torch::randn({3, 7, 20});
  const auto full = fusion->forward(z_ts, z_img).detach();  // gradients on: the full attention
  torch::NoGradGuard no_grad;
  const auto shortcut = fusion->forward(z_ts, z_img);
  EXPECT_LT((full - shortcut).abs().max().item<double>(), 1e-6);
}

TEST(CrossAttentionFusion, PaperSizes) {
  Config paper;
  auto fusion = make_fusion(paper);
  fusion->eval();
  torch::NoGradGuard no_grad;
  EXPECT_EQ(fusion->forward(torch::randn({2, 160}), torch::randn({2, 50, 768})).sizes(),
            torch::IntArrayRef({2, 160}));
  paper.fusion.variant = "mlp";
  auto mlp = make_fusion(paper);
  EXPECT_EQ(mlp->forward(torch::randn({2, 160}), torch::randn({2, 50, 768})).sizes(),
            torch::IntArrayRef({2, 160}));
}

}  // namespace
}  // namespace crossgait::models
