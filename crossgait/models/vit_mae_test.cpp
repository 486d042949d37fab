// The MAE against a PyTorch reference written after facebookresearch/mae (reference_modules.py).
#include "crossgait/models/vit_mae.h"

#include <gtest/gtest.h>

#include "crossgait/checkpoint/state_dict_io.h"
#include "crossgait/testing/test_support.h"


namespace crossgait::models {
namespace {

using testing::make_reference;

VisionConfig tiny_vision() {
  VisionConfig v;
  v.image_size = 32;
  v.crop = 32;
  v.patch_size = 8;
  v.embed_dim = 32;
  v.depth = 2;
  v.num_heads = 4;
  v.decoder_embed_dim = 16;
  v.decoder_depth = 1;
  v.decoder_num_heads = 2;
  v.mask_ratio = 0.75;
  v.norm_pix_loss = false;
  return v;
}

class VitMaeParity : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { ref_ = new testing::Reference(make_reference("vit")); }
  static void TearDownTestSuite() { delete ref_; }
  MaskedAutoencoderViT load(bool norm_pix) {
    auto config = tiny_vision();
    config.norm_pix_loss = norm_pix;
    MaskedAutoencoderViT mae(config);
    auto report = checkpoint::load_state_dict(*mae, ref_->model, ref_->file.string());
    EXPECT_TRUE(report.missing.empty());
    EXPECT_TRUE(report.unexpected.empty());
    return mae;
  }
  void expect_grads(MaskedAutoencoderViT& mae, const std::string& prefix) {
    int compared = 0;
    for (const auto& item : mae->named_parameters()) {
      if (!item.value().requires_grad()) continue;
      SCOPED_TRACE(item.key());
      ASSERT_TRUE(item.value().grad().defined());
      EXPECT_TENSOR_NEAR(item.value().grad(), ref_->at(prefix + item.key()), 1e-5);
      ++compared;
    }
    // cls, patch proj (2), 2 encoder blocks (12 each), norm (2), decoder embed (2), mask token,
    // 1 decoder block (12), decoder norm (2), decoder pred (2): every trainable tensor.
    EXPECT_EQ(compared, 1 + 2 + 24 + 2 + 2 + 1 + 12 + 2 + 2);
  }
  static testing::Reference* ref_;
};
testing::Reference* VitMaeParity::ref_ = nullptr;

TEST_F(VitMaeParity, EncoderDecoderLossAndGradientsMatchPyTorch) {
  auto mae = load(false);
  auto out = mae->encode(ref_->at("imgs"), 0.75, ref_->at("noise"));
  EXPECT_TENSOR_NEAR(out.tokens, ref_->at("latent"), 1e-5);
  EXPECT_TRUE(out.mask.equal(ref_->at("mask")));
  EXPECT_TRUE(out.ids_restore.equal(ref_->at("ids_restore")));
  auto pred = mae->decode(out.tokens, out.ids_restore);
  EXPECT_TENSOR_NEAR(pred, ref_->at("pred"), 1e-5);
  auto loss = mae->loss(ref_->at("imgs"), pred, out.mask);
  EXPECT_TENSOR_NEAR(loss, ref_->at("loss"), 1e-5);
  loss.backward();
  expect_grads(mae, "grad.");
}

TEST_F(VitMaeParity, NormPixLossAndGradientsMatchPyTorch) {
  auto mae = load(true);
  auto out = mae->forward(ref_->at("imgs"), ref_->at("noise"));
  EXPECT_TENSOR_NEAR(out.loss, ref_->at("loss_norm_pix"), 1e-5);
  out.loss.backward();
  expect_grads(mae, "grad_norm_pix.");
}

TEST_F(VitMaeParity, UnmaskedEncodingKeepsEveryPatchInOrder) {
  auto mae = load(false);
  torch::NoGradGuard no_grad;
  auto out = mae->encode(ref_->at("imgs"), 0.0, ref_->at("noise"));
  EXPECT_EQ(out.tokens.size(1), 1 + 16);
  EXPECT_TENSOR_NEAR(out.tokens, ref_->at("latent_unmasked"), 1e-5);
  EXPECT_EQ(out.mask.sum().item<float>(), 0.0f);
}

TEST_F(VitMaeParity, PatchifyAndPositionEmbeddingMatchMae) {
  EXPECT_TRUE(patchify(ref_->at("imgs"), 8).equal(ref_->at("patches")));
  EXPECT_TRUE(unpatchify(patchify(ref_->at("imgs"), 8), 8).equal(ref_->at("imgs")));
  EXPECT_TENSOR_NEAR(sincos_pos_embed_2d(64, 8, true), ref_->at("pos_embed_64_8"), 1e-6);
}

TEST(MaskedAutoencoder, WritesWeightsPythonLoadsStrictlyIntoTheReferenceMae) {
  torch::manual_seed(4);
  MaskedAutoencoderViT mae(tiny_vision());
  mae->eval();
  auto dir = testing::make_temp_dir("mae_out");
  auto file = dir / "ours.pth";
  checkpoint::write_state_dict(file, checkpoint::module_state_dict(*mae));
  auto imgs = torch::randn({2, 3, 32, 32});
  auto noise = torch::rand({2, 16});
  checkpoint::write_state_dict(file.string() + ".io", {{"imgs", imgs}, {"noise", noise}}, "io");
  testing::run_python(testing::source_dir() / "crossgait/models/reference_modules.py",
                      {"check-ours", file.string()});
  torch::NoGradGuard no_grad;
  auto out = mae->encode(imgs, 0.75, noise);
  EXPECT_TENSOR_NEAR(out.tokens, testing::read_npy_tensor(file.string() + ".latent.npy"), 1e-5);
  EXPECT_TENSOR_NEAR(mae->decode(out.tokens, out.ids_restore),
                     testing::read_npy_tensor(file.string() + ".pred.npy"), 1e-5);
}

TEST(RandomMasking, KeepsTheDefinedCountAndRestoresOrder) {
  const int64_t n = 3, length = 196, dim = 5;
  auto tokens = torch::arange(n * length, torch::kFloat).view({n, length, 1}).expand({n, length, dim});
  auto noise = masking_noise(n, length, 7);
  auto m = random_masking(tokens.contiguous(), 0.75, noise);
  ASSERT_EQ(m.kept.size(1), 49);  // int(196 * 0.25)
  EXPECT_TRUE((m.mask.sum(1) == 147).all().item<bool>());
  for (int64_t i = 0; i < n; ++i) {
    // Kept tokens are exactly the patches with mask 0, and they are the 49 smallest noises.
    auto kept_ids = m.ids_keep[i];
    EXPECT_TRUE((m.mask[i].index_select(0, kept_ids) == 0).all().item<bool>());
    auto threshold = std::get<0>(noise[i].sort()).index({48});
    EXPECT_TRUE((noise[i].index_select(0, kept_ids) <= threshold).all().item<bool>());
    EXPECT_TRUE(m.kept[i].select(1, 0).equal(tokens[i].select(1, 0).index_select(0, kept_ids)));
    // ids_restore inverts the shuffle: shuffle[restore[j]] == j.
    auto shuffle = torch::argsort(noise[i], /*dim=*/int64_t{0}, /*descending=*/false);
    EXPECT_TRUE(shuffle.index_select(0, m.ids_restore[i]).equal(torch::arange(length)));
  }
}

TEST(RandomMasking, IsDeterministicPerSeed) {
  EXPECT_TRUE(masking_noise(2, 196, 3).equal(masking_noise(2, 196, 3)));
  EXPECT_FALSE(masking_noise(2, 196, 3).equal(masking_noise(2, 196, 4)));
}

TEST(MaskedAutoencoder, PaperPresetGivesFiftyTokensOf768) {
  VisionConfig paper;  // the defaults are the paper's ViT-B/16
  paper.depth = 1;     // one block is enough to check the shapes quickly
  MaskedAutoencoderViT mae(paper);
  torch::NoGradGuard no_grad;
  auto images = torch::randn({1, 3, 224, 224});
  auto out = mae->encode(images, 0.75, masking_noise(1, 196, 0));
  EXPECT_EQ(out.tokens.sizes(), torch::IntArrayRef({1, 50, 768}));
  EXPECT_EQ(mae->encode(images, 0.0, masking_noise(1, 196, 0)).tokens.size(1), 197);
  EXPECT_EQ(mae->decode(out.tokens, out.ids_restore).sizes(), torch::IntArrayRef({1, 196, 768}));
}

// The runtime reads a bundle's encoder by this table: it must list the module's own encoder
// tensors (every one that the decoder and mask token are not), in their shapes.
TEST(MaskedAutoencoder, EncoderTensorShapesAreTheModulesEncoderTensors) {
  auto v = tiny_vision();
  v.mlp_ratio = 3.0;
  MaskedAutoencoderViT mae(v);
  std::vector<std::pair<std::string, std::vector<int64_t>>> module_encoder;
  for (const auto& [name, tensor] : checkpoint::module_state_dict(*mae)) {
    if (name.rfind("decoder", 0) == 0 || name == "mask_token") continue;
    module_encoder.emplace_back(name, tensor.sizes().vec());
  }
  auto table = encoder_tensor_shapes(v);
  std::sort(module_encoder.begin(), module_encoder.end());
  std::sort(table.begin(), table.end());
  EXPECT_EQ(table, module_encoder);
}

TEST(MaskedAutoencoder, RejectsImagesOfTheWrongSize) {
  MaskedAutoencoderViT mae(tiny_vision());
  EXPECT_THROW(mae->encode(torch::randn({1, 3, 48, 48}), 0.75, masking_noise(1, 16, 0)),
               c10::Error);
}

}  // namespace
}  // namespace crossgait::models
