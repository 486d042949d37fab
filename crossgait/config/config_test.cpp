#include "crossgait/config/config.h"

#include <gtest/gtest.h>

#include <fstream>

#include "crossgait/testing/test_support.h"

namespace crossgait {
namespace {

std::string error_of(const std::string& yaml, const std::string& source = "my.yaml") {
  try {
    parse_config(yaml, source);
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

TEST(Config, PaperPresetHasThePapersNumbers) {
  auto c = load_preset("paper");
  EXPECT_EQ(c.vision.embed_dim, 768);
  EXPECT_EQ(c.vision.depth, 12);
  EXPECT_EQ(c.vision.num_patches(), 196);
  EXPECT_DOUBLE_EQ(c.vision.mask_ratio, 0.75);
  EXPECT_EQ(c.ts.out_dim, 160);
  EXPECT_EQ(c.ts.kernel_size, 3);
  EXPECT_EQ(c.ts.dilation_base, 2);
  EXPECT_EQ(c.fusion.num_heads, 4);
  EXPECT_EQ(c.fusion.head_dim, 160);
  EXPECT_EQ(c.fusion.num_self_attention, 7);
  EXPECT_DOUBLE_EQ(c.fusion.temperature, 0.05);
  EXPECT_EQ(c.regressor.hidden, (std::vector<int>{128, 64}));
  EXPECT_DOUBLE_EQ(c.window.step_height_max, 0.30);
  EXPECT_DOUBLE_EQ(c.window.hip_splay_max, 0.20);
  EXPECT_DOUBLE_EQ(c.train.mae.lr, 2.5e-4);
  EXPECT_EQ(c.train.mae.batch_size, 128);
  EXPECT_EQ(c.train.mae.epochs, 400);
  EXPECT_DOUBLE_EQ(c.train.mae.weight_decay, 0.05);
  EXPECT_EQ(c.train.ts.optimizer, "adam");
  EXPECT_EQ(c.train.fusion.batch_size, 1024);
  EXPECT_DOUBLE_EQ(c.train.fusion.lr, 5e-5);
  EXPECT_EQ(c.train.regressor.epochs, 5);
}

TEST(Config, SmallPresetIsTheSameCodeSmaller) {
  auto c = load_preset("small");
  EXPECT_LT(c.vision.embed_dim, 768);
  EXPECT_EQ(c.vision.crop, 224);
  EXPECT_EQ(c.train.mae.optimizer, "adamw");  // unset keys keep the defaults
  EXPECT_DOUBLE_EQ(c.train.mae.weight_decay, 0.05);
}

TEST(Config, SavesAndLoadsBackUnchanged) {
  auto c = load_preset("small");
  c.window.start_step_height = 0.12;
  auto dir = testing::make_temp_dir("config");
  save_config(c, dir / "c.yaml");
  EXPECT_EQ(to_yaml(load_config(dir / "c.yaml")), to_yaml(c));
}

TEST(Config, MisspelledKeyNamesTheKeyTheFileAndTheFix) {
  auto message = error_of("vision:\n  embed_dimm: 384\n");
  EXPECT_NE(message.find("my.yaml:2"), std::string::npos) << message;
  EXPECT_NE(message.find("unknown key 'vision.embed_dimm'"), std::string::npos) << message;
  EXPECT_NE(message.find("did you mean 'vision.embed_dim'"), std::string::npos) << message;
  EXPECT_NE(error_of("visoin:\n  depth: 3\n").find("did you mean 'vision'"), std::string::npos);
}

TEST(Config, OutOfRangeAndWrongTypeAreErrors) {
  auto message = error_of("vision:\n  mask_ratio: 1.5\n");
  EXPECT_NE(message.find("'vision.mask_ratio' = 1.5 is out of range [0, 0.99]"), std::string::npos)
      << message;
  EXPECT_NE(error_of("ts:\n  depth: ten\n").find("'ts.depth'"), std::string::npos);
  EXPECT_NE(error_of("fusion:\n  variant: transformer\n").find("is not one of: cross_attention, mlp, ts_only, image_only, sterling"),
            std::string::npos);
  EXPECT_NE(error_of("regressor:\n  hidden: 5\n").find("must be a list"), std::string::npos);
  EXPECT_NE(error_of("train: 3\n").find("must be a map"), std::string::npos);
  EXPECT_NE(error_of("vision: [1, 2\n").find("invalid YAML"), std::string::npos);
}

TEST(Config, CrossFieldChecks) {
  EXPECT_NE(error_of("vision:\n  image_size: 100\n").find("multiple of vision.patch_size"),
            std::string::npos);
  EXPECT_NE(error_of("window:\n  step_height_min: 0.5\n").find("must not exceed"),
            std::string::npos);
  EXPECT_NE(error_of("vision:\n  num_heads: 7\n").find("divisible"), std::string::npos);
}

TEST(Config, UnknownPresetAndMissingFile) {
  try {
    load_preset("huge");
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("available: paper, small"), std::string::npos);
  }
  EXPECT_THROW(load_config("/nonexistent/c.yaml"), ConfigError);
}

}  // namespace
}  // namespace crossgait
