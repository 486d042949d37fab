// The tick's networks equal the trained modules on the same inputs. The modules are the truth
// here (they are checked against PyTorch in models/); the fusion's reference runs with gradients
// on, so it takes the full self-attention path, not the single-token shortcut.
#include "crossgait/runtime/tick_network.h"

#include <gtest/gtest.h>

#include "crossgait/config/config.h"

namespace crossgait::runtime {
namespace {

TEST(TickNetwork, CausalCnnEqualsTheModuleAndDropsThePaddingOnlyTaps) {
  torch::manual_seed(4);
  const auto config = load_preset("paper").ts;  // 18 channels, 100 samples, 10 + 1 blocks, k = 3
  models::CausalCnnEncoder cnn(config);
  {
    // Magnitudes that differ from ||v||, so that a missing weight-norm fold would show.
    torch::NoGradGuard no_grad;
    for (auto& p : cnn->named_parameters()) {
      if (p.key().find("weight_g") != std::string::npos) p.value().uniform_(0.5, 1.5);
    }
  }
  cnn->eval();
  TickCausalCnn tick(cnn, config);
  // Dilations 1..32 keep their 3 taps (offsets 2d, d, 0 < 100); 64 keeps 2 (128 is past the
  // window's start); 128, 256, 512 and the last block's 1024 keep 1: per convolution position
  // 6 * 3 + 2 + 4 = 24, two convolutions per block.
  EXPECT_EQ(tick.taps_kept(), 48);
  for (int trial = 0; trial < 3; ++trial) {
    const auto x = torch::randn({config.input_channels, config.window}) * (1 + trial);
    torch::NoGradGuard no_grad;
    const auto expected = cnn->forward(x.unsqueeze(0))[0];
    const auto actual = tick.forward(x);
    ASSERT_EQ(actual.sizes(), expected.sizes());
    EXPECT_LT((actual - expected).abs().max().item<double>(), 1e-5 * (1 + expected.abs().max().item<double>()));
  }
}

TEST(TickNetwork, FusionAndRegressorEqualTheModules) {
  torch::manual_seed(5);
  auto config = load_preset("paper");
  const int dim = config.ts.out_dim, image_dim = 96, tokens = 50;
  models::CrossAttentionFusionImpl fusion(dim, image_dim, config.fusion);
  models::GaitRegressor regressor(dim, config.regressor);
  fusion.eval();
  regressor->eval();
  TickFusionRegressor tick(fusion, regressor, config.fusion, VisionPrecision::kFp32);
  for (int trial = 0; trial < 3; ++trial) {
    const auto z_ts = torch::randn({dim});
    const auto image = torch::randn({1, tokens, image_dim});
    const auto kv = fusion.image_kv(image);
    const auto expected = regressor->forward(fusion.forward_cached(z_ts.unsqueeze(0), kv)).detach()[0];
    torch::Tensor actual;
    {
      torch::NoGradGuard no_grad;
      const auto tick_kv = tick.image_kv(image);
      EXPECT_LT((tick_kv.keys - kv.keys).abs().max().item<double>(), 1e-5);
      EXPECT_LT((tick_kv.values - kv.values).abs().max().item<double>(), 1e-5);
      actual = tick.forward(z_ts, tick_kv);
    }
    ASSERT_EQ(actual.sizes(), expected.sizes());
    EXPECT_LT((actual - expected).abs().max().item<double>(), 1e-5) << actual << expected;
  }
}

}  // namespace
}  // namespace crossgait::runtime
