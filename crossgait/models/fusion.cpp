#include "crossgait/models/fusion.h"

#include "crossgait/models/cross_attention_fusion.h"
#include "crossgait/models/mlp_fusion.h"
#include "crossgait/models/sterling_fusion.h"

namespace crossgait::models {

std::shared_ptr<FusionModule> make_fusion(const Config& config) {
  const auto& variant = config.fusion.variant;
  const int dim = config.ts.out_dim, image_dim = config.vision.embed_dim;
  if (variant == "mlp") return std::make_shared<MlpFusionImpl>(dim, image_dim, config.fusion);
  if (variant == "ts_only") {
    return std::make_shared<MlpFusionImpl>(dim, image_dim, config.fusion, FusionInputs::kTimeSeriesOnly);
  }
  if (variant == "image_only") {
    return std::make_shared<MlpFusionImpl>(dim, image_dim, config.fusion, FusionInputs::kImageOnly);
  }
  if (variant == "sterling") return std::make_shared<SterlingFusionImpl>(dim, image_dim, config.fusion);
  return std::make_shared<CrossAttentionFusionImpl>(config.ts.out_dim, config.vision.embed_dim,
                                                    config.fusion);
}

}  // namespace crossgait::models
