#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include <algorithm>
#include <iostream>

#include "crossgait/cli/common.h"
#include "crossgait/data/image_preprocess.h"
#include "crossgait/checkpoint/state_dict_io.h"
#include "crossgait/models/vit_mae.h"
#include "crossgait/util/npy.h"

namespace crossgait::cli {

namespace {

struct EncodeOptions {
  ConfigChoice config;
  std::string checkpoint, image, output;
  double mask_ratio = -1;  // < 0: the config's vision.mask_ratio
  uint64_t seed = 0;
  int threads = 2;
};

// Loads MAE weights: encoder keys are required, decoder keys optional (encoder-only files such
// as mae_pretrain_vit_base.pth).
void load_mae_weights(models::MaskedAutoencoderViT& mae, const std::string& file) {
  auto keys = checkpoint::read_checkpoint_keys(file);
  const bool wrapped = std::find(keys.begin(), keys.end(), "model") != keys.end();
  auto state = checkpoint::read_state_dict(file, wrapped ? "model" : "");
  checkpoint::LoadOptions options;
  options.allow_missing = true;
  auto report = checkpoint::load_state_dict(*mae, state, file, options);
  std::vector<std::string> missing_encoder;
  for (const auto& key : report.missing) {
    if (key.rfind("decoder_", 0) != 0 && key != "mask_token") missing_encoder.push_back(key);
  }
  if (!missing_encoder.empty()) {
    std::string list;
    for (size_t i = 0; i < std::min<size_t>(missing_encoder.size(), 10); ++i) {
      list += (i ? ", " : "") + missing_encoder[i];
    }
    throw checkpoint::CheckpointError(
        file + ": not an MAE checkpoint for this architecture: " +
        std::to_string(missing_encoder.size()) + " encoder tensors are missing (" + list +
        (missing_encoder.size() > 10 ? ", ..." : "") +
        "). Expected timm/MAE names such as 'patch_embed.proj.weight' and 'blocks.0.attn.qkv.weight'.");
  }
  spdlog::info("loaded {} tensors from {}{}", report.loaded.size(), file,
               report.missing.empty() ? "" : " (encoder only; decoder left at initialisation)");
  if (!report.unexpected.empty()) {
    spdlog::warn("{} tensors in {} are not part of the MAE and were ignored (first: {})",
                 report.unexpected.size(), file, report.unexpected.front());
  }
}

void run_encode(const EncodeOptions& o) {
  auto config = resolve_config(o.config);
  const double ratio = o.mask_ratio >= 0 ? o.mask_ratio : config.vision.mask_ratio;
  if (ratio >= 1.0) throw std::invalid_argument("--mask-ratio must be in [0, 1)");
  torch::set_num_threads(o.threads);
  torch::NoGradGuard no_grad;
  models::MaskedAutoencoderViT mae(config.vision);
  mae->eval();
  load_mae_weights(mae, o.checkpoint);

  auto rgb = data::load_rgb_image(o.image);
  auto input = data::preprocess_camera_frame(rgb, config.vision, o.image).unsqueeze(0);
  auto noise = models::masking_noise(1, config.vision.num_patches(), o.seed);
  auto tokens = mae->encode(input, ratio, noise).tokens.squeeze(0).contiguous();

  util::NpyArray array{"<f4", {tokens.size(0), tokens.size(1)}, {}};
  const auto* bytes = static_cast<const char*>(tokens.data_ptr());
  array.data.assign(bytes, bytes + tokens.numel() * sizeof(float));
  util::write_npy(o.output, array);
  std::cout << "wrote " << o.output << ": tokens [" << tokens.size(0) << ", " << tokens.size(1)
            << "] (cls + " << tokens.size(0) - 1 << " of " << config.vision.num_patches()
            << " patches visible, mask ratio " << ratio << ", seed " << o.seed << ")\n";
}

}  // namespace

void add_mae_command(CLI::App& app) {
  auto* mae = app.add_subcommand("mae", "The masked-autoencoder vision encoder");
  mae->require_subcommand(1);
  auto* encode = mae->add_subcommand(
      "encode", "Encode one image with MAE weights and write the tokens as a .npy file");
  auto o = std::make_shared<EncodeOptions>();
  add_config_options(*encode, o->config);
  encode->add_option("--checkpoint", o->checkpoint, "MAE weights (.pth, PyTorch zip archive)")
      ->required()
      ->check(CLI::ExistingFile);
  encode->add_option("--image", o->image, "Camera image (PNG or JPEG)")->required();
  encode->add_option("--output", o->output, "Output .npy: [1 + visible patches, d_e] float32")
      ->required();
  encode->add_option("--mask-ratio", o->mask_ratio,
                     "Fraction of patches masked (default: the config's, 0.75); 0 keeps all");
  encode->add_option("--seed", o->seed, "Seed of the random masking");
  encode->add_option("--threads", o->threads, "LibTorch intra-op threads")->check(CLI::Range(1, 256));
  encode->callback([o] { run_encode(*o); });
}

}  // namespace crossgait::cli
