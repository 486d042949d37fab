// The model bundle on fresh weights: what is saved loads back, the export is read by PyTorch,
// and a folder that is not a bundle is a BundleError naming it and the fix.
#include "crossgait/bundle/model_bundle.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>

#include "crossgait/testing/test_support.h"
#include "crossgait/testing/full_disk.h"

namespace crossgait::bundle {
namespace {

namespace fs = std::filesystem;

// Two terrains and 18 channels on a model small enough to build in milliseconds.
ModelBundle small_bundle() {
  const Config config = parse_config(
      "vision: {image_size: 16, patch_size: 8, embed_dim: 16, depth: 1, num_heads: 2, decoder_embed_dim: 16, "
      "decoder_depth: 1, decoder_num_heads: 2}\n"
      "ts: {channels: 4, depth: 1, reduced_size: 8, out_dim: 8}\n"
      "fusion: {num_heads: 2, head_dim: 4, ffn_dim: 16, num_self_attention: 1, mlp_hidden: 16}\n"
      "regressor: {hidden: [8]}\n",
      "model bundle test");
  auto b = ModelBundle::with_fresh_modules(config);
  b.classes = {"grass", "sand"};
  for (int i = 0; i < config.ts.input_channels; ++i) b.channel_names.push_back("ch" + std::to_string(i));
  b.mean.assign(b.channel_names.size(), 0.5f);
  b.std.assign(b.channel_names.size(), 2.0f);
  b.labels = {{"grass", {0.21, 0.09}}, {"sand", {0.12, 0.20}}};
  return b;
}

std::string error_of(const fs::path& dir) {
  try {
    load_model_bundle(dir);
  } catch (const BundleError& e) {
    return e.what();
  }
  return "no error";
}

TEST(ModelBundle, LoadsBackWhatWasSaved) {
  const auto dir = testing::make_temp_dir("model_bundle") / "model";
  const auto saved = small_bundle();
  save_model_bundle(saved, dir);
  const auto loaded = load_model_bundle(dir);
  EXPECT_EQ(loaded.classes, saved.classes);
  EXPECT_EQ(loaded.channel_names, saved.channel_names);
  EXPECT_EQ(loaded.mean, saved.mean);
  EXPECT_EQ(loaded.std, saved.std);
  EXPECT_DOUBLE_EQ(loaded.labels.at("sand").hip_splay, 0.20);
  EXPECT_EQ(to_yaml(loaded.config), to_yaml(saved.config));
  const auto a = saved.state_dict(), b = loaded.state_dict();
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].first, b[i].first);
    EXPECT_TRUE(torch::equal(a[i].second, b[i].second)) << a[i].first;
  }
}

// The runtime's load: no vision module, the other modules as a full load gives them, and the
// vision encoder's tensors read from the file one at a time, equal to the saved ones.
TEST(ModelBundle, TheRuntimeLoadLeavesTheVisionWeightsInTheFileUntilAsked) {
  const auto dir = testing::make_temp_dir("model_bundle_runtime") / "model";
  const auto saved = small_bundle();
  save_model_bundle(saved, dir);
  const auto runtime = load_model_bundle(dir, BundleParts::kRuntime);
  EXPECT_FALSE(runtime.vision);
  ASSERT_TRUE(runtime.vision_weights);
  EXPECT_EQ(runtime.classes, saved.classes);
  const auto saved_weights = saved.state_dict(), runtime_weights = runtime.state_dict();
  size_t compared = 0;
  for (const auto& [name, tensor] : saved_weights) {
    if (name.rfind("vision.", 0) == 0) {
      ASSERT_TRUE(runtime.vision_weights->find(name)) << name;
      EXPECT_TRUE(torch::equal(runtime.vision_weights->load(name), tensor)) << name;
    } else {
      const auto it = std::find_if(runtime_weights.begin(), runtime_weights.end(),
                                   [&](const auto& entry) { return entry.first == name; });
      ASSERT_NE(it, runtime_weights.end()) << name;
      EXPECT_TRUE(torch::equal(it->second, tensor)) << name;
    }
    ++compared;
  }
  EXPECT_EQ(compared, saved_weights.size());
  // The file holds every module's weights; the runtime's modules hold all but the vision ones.
  EXPECT_EQ(runtime.vision_weights->entries().size(), saved_weights.size());
  const auto vision_count = std::count_if(saved_weights.begin(), saved_weights.end(),
                                          [](const auto& entry) { return entry.first.rfind("vision.", 0) == 0; });
  EXPECT_EQ(runtime_weights.size() + static_cast<size_t>(vision_count), saved_weights.size());
}

// A runtime load of weights made for another vision encoder fails at load, as a full load does,
// naming the file, the tensor and both shapes.
TEST(ModelBundle, TheRuntimeLoadRefusesVisionWeightsOfAnotherShape) {
  const auto dir = testing::make_temp_dir("model_bundle_runtime_shape") / "model";
  save_model_bundle(small_bundle(), dir);
  auto text = testing::read_text(dir / "config.yaml");
  const std::string width = "embed_dim: 16";
  ASSERT_NE(text.find(width), std::string::npos) << text;
  text.replace(text.find(width), width.size(), "embed_dim: 24");
  std::ofstream(dir / "config.yaml") << text;
  for (const auto parts : {BundleParts::kAll, BundleParts::kRuntime}) {
    std::string message = "no error";
    try {
      load_model_bundle(dir, parts);
    } catch (const checkpoint::CheckpointError& e) {
      message = e.what();
    }
    EXPECT_NE(message.find((dir / "weights.pth").string()), std::string::npos) << message;
    EXPECT_NE(message.find("'vision."), std::string::npos) << message;
    EXPECT_NE(message.find("in the file but"), std::string::npos) << message;
  }
}

// A bundle written while the disk fills up: an error naming the bundle, the previous bundle
// loads as before, nothing half-written is left beside it.
TEST(ModelBundle, AFullDiskLeavesThePreviousBundle) {
  const auto parent = testing::make_temp_dir("model_bundle_full");
  const auto dir = parent / "model";
  auto first = small_bundle();
  save_model_bundle(first, dir);
  auto second = small_bundle();
  second.classes = {"mulch", "rocks"};
  const std::string error = testing::with_full_disk(4 << 10, [&] { save_model_bundle(second, dir); });
  EXPECT_NE(error.find(dir.string() + ": cannot write the model bundle"), std::string::npos) << error;
  EXPECT_EQ(load_model_bundle(dir).classes, first.classes);
  EXPECT_EQ(std::distance(fs::directory_iterator(parent), fs::directory_iterator()), 1);
  save_model_bundle(second, dir);
  EXPECT_EQ(load_model_bundle(dir).classes, second.classes);
  fs::remove_all(parent);
}

TEST(ModelBundle, ExportWritesWeightsPyTorchReads) {
  const auto dir = testing::make_temp_dir("model_bundle_export");
  const auto bundle = small_bundle();
  const auto file = dir / "exported.pth";
  export_model_bundle(bundle, file);
  const auto expected = bundle.regressor->named_parameters()["layers.0.weight"];
  const auto script = dir / "check_export.py";
  std::ofstream(script) << "import sys, torch\n"
                           "d = torch.load(sys.argv[1], map_location='cpu')['model']\n"
                           "assert 'vision.patch_embed.proj.weight' in d and 'fusion.cross.norm1.weight' in d, list(d)[:8]\n"
                           "assert d['normalisation.mean'].shape == (18,)\n"
                           "print(repr(float(d['regressor.layers.0.weight'][3, 5])))\n";
  const auto out = testing::run_python(script, {file.string()});
  EXPECT_NEAR(std::stod(out), expected[3][5].item<double>(), 1e-7) << out;
  EXPECT_TRUE(fs::exists(file.string() + ".yaml"));
}

TEST(ModelBundle, AFolderThatIsNotABundleIsABundleErrorNamingItAndTheFix) {
  const auto dir = testing::make_temp_dir("model_bundle_errors");
  const auto none = error_of(dir / "absent");
  EXPECT_NE(none.find((dir / "absent").string() + ": no model bundle here"), std::string::npos) << none;
  EXPECT_NE(none.find("crossgait train"), std::string::npos) << none;

  save_model_bundle(small_bundle(), dir / "model");
  fs::rename(dir / "model" / "weights.pth", dir / "weights.pth");
  const auto incomplete = error_of(dir / "model");
  EXPECT_NE(incomplete.find("missing weights.pth"), std::string::npos) << incomplete;
  fs::rename(dir / "weights.pth", dir / "model" / "weights.pth");

  auto text = testing::read_text(dir / "model" / "bundle.yaml");
  const std::string version = "format_version: " + std::to_string(kModelBundleFormatVersion);
  ASSERT_NE(text.find(version), std::string::npos) << text;
  text.replace(text.find(version), version.size(), "format_version: 99");
  std::ofstream(dir / "model" / "bundle.yaml") << text;
  const auto newer = error_of(dir / "model");
  EXPECT_NE(newer.find("model bundle format version 99"), std::string::npos) << newer;
  EXPECT_NE(newer.find("retrain the model"), std::string::npos) << newer;
}

}  // namespace
}  // namespace crossgait::bundle
