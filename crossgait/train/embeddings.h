// Windows of a dataset through the frozen encoders (and the fusion): the inputs of the fusion
// and regressor stages, and the embeddings Z_comb that Table I evaluates.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <functional>
#include <vector>

#include "crossgait/bundle/model_bundle.h"
#include "crossgait/config/config.h"
#include "crossgait/models/causal_cnn.h"
#include "crossgait/models/vit_mae.h"
#include "crossgait/train/training_data.h"

namespace crossgait::train {

constexpr int kEncodeBatch = 32;  // windows per encoder call

// splitmix64 of a combination: independent random streams from one seed.
uint64_t mix(uint64_t a, uint64_t b);

// Per-sample masking noise [N, num_patches]: a window's mask depends on the seed and the window,
// not on the batch it is in.
torch::Tensor sample_noise(const std::vector<SampleRef>& refs, int64_t num_patches, uint64_t seed);

// refs in order, in batches of b (the last may be smaller).
std::vector<std::vector<SampleRef>> in_order_batches(const std::vector<SampleRef>& refs, size_t b);

// Images [N, 3, S, S] -> tokens [N, 1 + L_keep, d_e], as MaskedAutoencoderViTImpl::encode.
using ImageEncoder =
    std::function<torch::Tensor(const torch::Tensor& images, double mask_ratio, const torch::Tensor& noise)>;

// The tokens of batch i of in_order_batches(refs, kEncodeBatch), already computed (by a vision
// encoder that another model shares): given, the images are not even read.
using CachedTokens = std::function<torch::Tensor(size_t batch)>;

struct EncodedInputs {
  torch::Tensor z_ts;    // [N, d_m] (undefined if the fusion ignores it)
  torch::Tensor z_img;   // [N, tokens, d_e] (undefined if the fusion ignores it)
  torch::Tensor labels;  // [N]
};

// The encoders' outputs for `refs` (eval mode, no gradient; masking as
// config.vision.mask_at_inference with sample_noise(seed)), on the CPU. encode_images replaces
// the vision encoder when given.
EncodedInputs encode_inputs(models::MaskedAutoencoderViT& vision, models::CausalCnnEncoder& ts, bool images,
                            bool series, const Config& config, const TrainingData& data,
                            const std::vector<SampleRef>& refs, uint64_t seed, const torch::Device& device,
                            const std::function<void(int64_t, int64_t)>& on_progress,
                            const ImageEncoder& encode_images = nullptr, const CachedTokens& cached_tokens = nullptr);

// The rows `index` of t; an undefined tensor (a modality the fusion ignores) stays undefined.
torch::Tensor rows_of(const torch::Tensor& t, const torch::Tensor& index);

// The embeddings Z_comb of a bundle for windows of a dataset (eval mode; masking as
// config.vision.mask_at_inference, seeded), [N, fusion output dim]; used by evaluation and by
// the regressor stage. encode_images replaces the bundle's vision encoder (the evaluation of a
// runtime precision); empty: the encoder itself. cached_tokens replaces both (encode_inputs).
torch::Tensor fused_embeddings(bundle::ModelBundle& bundle, const TrainingData& data,
                               const std::vector<SampleRef>& refs, uint64_t seed,
                               const std::function<void(int64_t, int64_t)>& on_progress = nullptr,
                               const ImageEncoder& encode_images = nullptr,
                               const CachedTokens& cached_tokens = nullptr);

}  // namespace crossgait::train
