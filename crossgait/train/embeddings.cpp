#include "crossgait/train/embeddings.h"

#include <algorithm>

namespace crossgait::train {

uint64_t mix(uint64_t a, uint64_t b) {  // splitmix64 of a combination: independent streams
  uint64_t z = a * 0x9E3779B97F4A7C15ull + b + 0x632BE59BD9B4E019ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

torch::Tensor sample_noise(const std::vector<SampleRef>& refs, int64_t num_patches, uint64_t seed) {
  std::vector<torch::Tensor> rows;
  rows.reserve(refs.size());
  for (const auto& r : refs) {
    rows.push_back(models::masking_noise(1, num_patches, mix(mix(seed, static_cast<uint64_t>(r.cls)),
                                                             static_cast<uint64_t>(r.index))));
  }
  return torch::cat(rows, 0);
}

std::vector<std::vector<SampleRef>> in_order_batches(const std::vector<SampleRef>& refs, size_t b) {
  std::vector<std::vector<SampleRef>> batches;
  for (size_t at = 0; at < refs.size(); at += b) {
    batches.emplace_back(refs.begin() + static_cast<std::ptrdiff_t>(at),
                         refs.begin() + static_cast<std::ptrdiff_t>(std::min(refs.size(), at + b)));
  }
  return batches;
}

EncodedInputs encode_inputs(models::MaskedAutoencoderViT& vision, models::CausalCnnEncoder& ts,
                            bool images, bool series, const Config& config,
                            const TrainingData& data, const std::vector<SampleRef>& refs,
                            uint64_t seed, const torch::Device& device,
                            const std::function<void(int64_t, int64_t)>& on_progress,
                            const ImageEncoder& encode_images, const CachedTokens& cached_tokens) {
  torch::NoGradGuard no_grad;
  vision->eval();
  ts->eval();
  const double ratio = config.vision.mask_at_inference == "none" ? 0.0 : config.vision.mask_ratio;
  std::vector<torch::Tensor> z_ts, z_img, labels;
  auto batches = in_order_batches(refs, kEncodeBatch);
  BatchPrefetcher loader(data, batches, {images && !cached_tokens, series});
  int64_t done = 0;
  for (size_t i = 0; i < batches.size(); ++i) {
    Batch b = loader.next()->to(device);
    if (images && cached_tokens) {
      z_img.push_back(cached_tokens(i));
    } else if (images) {
      const auto noise = sample_noise(batches[i], config.vision.num_patches(), seed).to(device);
      z_img.push_back((encode_images ? encode_images(b.images, ratio, noise)
                                     : vision->encode(b.images, ratio, noise).tokens)
                          .cpu());
    }
    if (series) z_ts.push_back(ts->forward(b.series).cpu());
    labels.push_back(b.labels.cpu());
    done += static_cast<int64_t>(batches[i].size());
    if (on_progress) on_progress(done, static_cast<int64_t>(refs.size()));
  }
  EncodedInputs out;
  if (refs.empty()) return out;
  if (images) out.z_img = torch::cat(z_img, 0);
  if (series) out.z_ts = torch::cat(z_ts, 0);
  out.labels = torch::cat(labels, 0);
  return out;
}

torch::Tensor rows_of(const torch::Tensor& t, const torch::Tensor& index) {
  return t.defined() ? t.index_select(0, index) : t;
}

torch::Tensor fused_embeddings(bundle::ModelBundle& bundle, const TrainingData& data,
                               const std::vector<SampleRef>& refs, uint64_t seed,
                               const std::function<void(int64_t, int64_t)>& on_progress,
                               const ImageEncoder& encode_images, const CachedTokens& cached_tokens) {
  const torch::Device device = torch::kCPU;
  bundle.to(device);
  const bool images = bundle.fusion->uses_image(), series = bundle.fusion->uses_time_series();
  const auto in = encode_inputs(bundle.vision, bundle.ts, images, series, bundle.config, data, refs, seed,
                                device, on_progress, encode_images, cached_tokens);
  torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> out;
  const int64_t m = static_cast<int64_t>(refs.size());
  for (int64_t at = 0; at < m; at += kEncodeBatch) {
    const auto index = torch::arange(at, std::min(m, at + kEncodeBatch), torch::kInt64);
    out.push_back(bundle.fusion->forward(rows_of(in.z_ts, index), rows_of(in.z_img, index)));
  }
  return m ? torch::cat(out, 0) : torch::empty({0, bundle.fusion->output_dim()});
}

}  // namespace crossgait::train
