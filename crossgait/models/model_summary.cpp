#include "crossgait/models/model_summary.h"

#include <torch/torch.h>

#include <iomanip>
#include <sstream>

#include "crossgait/models/causal_cnn.h"
#include "crossgait/models/cross_attention_fusion.h"
#include "crossgait/models/mlp_fusion.h"
#include "crossgait/models/projection_head.h"
#include "crossgait/models/regressor.h"
#include "crossgait/models/vit_mae.h"

namespace crossgait::models {

namespace {
template <class Predicate>
ModuleSize count(const std::string& name, const std::string& shape, const torch::nn::Module& m,
                 Predicate include) {
  ModuleSize row{name, shape};
  for (const auto& item : m.named_parameters()) {
    const auto& p = item.value();
    if (!include(item.key())) continue;
    row.parameters += p.numel();
    if (p.requires_grad()) row.trainable += p.numel();
  }
  return row;
}
bool is_decoder(const std::string& key) {
  return key.rfind("decoder_", 0) == 0 || key == "mask_token";
}
}  // namespace

std::vector<ModuleSize> model_summary(const Config& c) {
  const auto& v = c.vision;
  const int d = c.ts.out_dim;
  MaskedAutoencoderViT mae(v);
  CausalCnnEncoder ts(c.ts);
  CrossAttentionFusion cross(d, v.embed_dim, c.fusion);
  MlpFusion mlp(d, v.embed_dim, c.fusion);
  ProjectionHead head(d, c.fusion);
  GaitRegressor regressor(d, c.regressor);
  auto all = [](const std::string&) { return true; };
  std::ostringstream vit, dec, cnn, att, ml, pro, reg;
  vit << "ViT " << v.embed_dim << "-d x " << v.depth << " blocks, " << v.num_heads << " heads, "
      << v.patch_size << " px patches on " << v.image_size << " px";
  dec << v.decoder_embed_dim << "-d x " << v.decoder_depth << " blocks, " << v.decoder_num_heads
      << " heads";
  cnn << c.ts.depth + 1 << " blocks of " << c.ts.channels << " ch, kernel " << c.ts.kernel_size
      << ", " << c.ts.input_channels << "x" << c.ts.window << " -> " << d;
  att << c.fusion.num_heads << " heads x " << c.fusion.head_dim << ", 1 cross + "
      << c.fusion.num_self_attention << " self blocks of " << d;
  ml << "concat(" << d << " + " << v.embed_dim << ") -> " << c.fusion.mlp_hidden << " -> " << d;
  pro << d << " -> " << c.fusion.projection_hidden << " -> " << c.fusion.projection_dim;
  reg << d;
  for (int h : c.regressor.hidden) reg << " -> " << h;
  reg << " -> 2";
  return {
      count("vision encoder (MAE ViT)", vit.str(), *mae, [](auto& k) { return !is_decoder(k); }),
      count("vision decoder (MAE, training only)", dec.str(), *mae, is_decoder),
      count("time-series encoder (causal CNN)", cnn.str(), *ts, all),
      count("cross-attention fusion", att.str(), *cross, all),
      count("MLP fusion (w MLP ablation)", ml.str(), *mlp, all),
      count("projection head (SupCon, training only)", pro.str(), *head, all),
      count("gait regressor", reg.str(), *regressor, all),
  };
}

std::string format_model_summary(const std::vector<ModuleSize>& rows) {
  std::ostringstream out;
  out << std::left << std::setw(42) << "module" << std::right << std::setw(14) << "parameters"
      << std::setw(14) << "trainable" << "  architecture\n";
  int64_t deployed = 0;
  for (const auto& r : rows) {
    out << std::left << std::setw(42) << r.name << std::right << std::setw(14) << r.parameters
        << std::setw(14) << r.trainable << "  " << r.shape << "\n";
    if (r.name.find("training only") == std::string::npos && r.name.find("ablation") == std::string::npos) {
      deployed += r.parameters;
    }
  }
  out << std::left << std::setw(42) << "deployed model (encoders + fusion + regressor)"
      << std::right << std::setw(14) << deployed << "\n";
  return out.str();
}

}  // namespace crossgait::models
