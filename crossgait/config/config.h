// The configuration tree: plain structs with defaults (the paper's numbers) and units.
//
// Every struct lists its fields once, in `visit`, with a description and the valid range; YAML
// loading, saving and validation are all driven by that list (crossgait/config/config.cpp).
#pragma once

#include <filesystem>
#include <stdexcept>
#include <string>
#include <vector>

#include "crossgait/config/methods.h"

namespace crossgait {

// Bad configuration input: the message names the file and the key.
class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Valid range of a numeric field (inclusive).
struct Range {
  double min;
  double max;
};

// Vision encoder: MAE with a ViT backbone (He et al. 2022).
struct VisionConfig {
  int image_size = 224;           // px, encoder input side
  int crop = 224;                 // px, bottom-centre square of the camera frame, resized to image_size
  int patch_size = 16;            // px
  int embed_dim = 768;            // d_e
  int depth = 12;                 // encoder blocks
  int num_heads = 12;             // encoder heads
  double mlp_ratio = 4.0;         // hidden width / embed_dim in each block
  int decoder_embed_dim = 512;    // MAE decoder width
  int decoder_depth = 8;          // MAE decoder blocks
  int decoder_num_heads = 16;     // MAE decoder heads
  double mask_ratio = 0.75;       // fraction of patches masked (training and "paper" inference)
  std::string mask_at_inference = "paper";  // "paper": mask mask_ratio (seeded); "none": all patches
  bool norm_pix_loss = true;      // normalise each target patch by its mean/std (MAE pre-training)
  double layer_norm_eps = 1e-6;   // as in MAE (timm default is 1e-5)

  template <class V>
  void visit(V& v) {
    v("image_size", image_size, "encoder input side, px", Range{16, 1024});
    v("crop", crop, "bottom-centre crop of the camera frame, px", Range{16, 4096});
    v("patch_size", patch_size, "ViT patch side, px", Range{1, 64});
    v("embed_dim", embed_dim, "d_e, encoder width", Range{8, 4096});
    v("depth", depth, "encoder blocks", Range{1, 64});
    v("num_heads", num_heads, "encoder attention heads", Range{1, 64});
    v("mlp_ratio", mlp_ratio, "block MLP width / embed_dim", Range{0.25, 16});
    v("decoder_embed_dim", decoder_embed_dim, "MAE decoder width", Range{8, 4096});
    v("decoder_depth", decoder_depth, "MAE decoder blocks", Range{1, 64});
    v("decoder_num_heads", decoder_num_heads, "MAE decoder heads", Range{1, 64});
    v("mask_ratio", mask_ratio, "fraction of patches masked", Range{0, 0.99});
    v("mask_at_inference", mask_at_inference, "masking when encoding for fusion",
      std::vector<std::string>{"paper", "none"});
    v("norm_pix_loss", norm_pix_loss, "normalise target patches in the MAE loss");
    v("layer_norm_eps", layer_norm_eps, "LayerNorm epsilon", Range{1e-12, 1e-2});
  }
  int num_patches() const { return (image_size / patch_size) * (image_size / patch_size); }
};

// Time-series encoder: dilated causal CNN (Franceschi et al. 2019).
struct TimeSeriesConfig {
  int input_channels = 18;      // 6 IMU + 12 joint efforts
  int window = 100;             // samples per window (4 s at 25 Hz)
  double sample_rate_hz = 25;   // Hz
  int channels = 40;            // channels of the causal blocks
  int depth = 10;               // dilated blocks before the last one
  int kernel_size = 3;
  int dilation_base = 2;        // dilation of block i is dilation_base^i
  int reduced_size = 320;       // channels of the last block, max-pooled over time
  int out_dim = 160;            // d_m, Z_ts width
  double leaky_relu_slope = 0.01;
  int triplet_negatives = 10;   // K negatives per anchor in the triplet loss

  template <class V>
  void visit(V& v) {
    v("input_channels", input_channels, "channels per sample", Range{1, 1024});
    v("window", window, "samples per window", Range{2, 100000});
    v("sample_rate_hz", sample_rate_hz, "resampling rate, Hz", Range{0.1, 10000});
    v("channels", channels, "causal block channels", Range{1, 4096});
    v("depth", depth, "dilated blocks before the last", Range{1, 32});
    v("kernel_size", kernel_size, "convolution kernel", Range{1, 31});
    v("dilation_base", dilation_base, "dilation growth per block", Range{1, 8});
    v("reduced_size", reduced_size, "last block channels", Range{1, 4096});
    v("out_dim", out_dim, "d_m, output width", Range{1, 4096});
    v("leaky_relu_slope", leaky_relu_slope, "LeakyReLU negative slope", Range{0, 1});
    v("triplet_negatives", triplet_negatives, "K negatives per anchor", Range{1, 1000});
  }
};

// Fusion of Z_ts (query) with Z_img (keys/values), and the SupCon projection head.
struct FusionConfig {
  // "cross_attention" (CROSS-GAiT), or a Table I ablation/baseline: "mlp" (concat-MLP fusion),
  // "ts_only" (w/o vision), "image_only" (w/o proprioception), "sterling" (VICReg, STERLING);
  // the methods that train each are in methods.h.
  std::string variant = "cross_attention";
  int num_heads = 4;            // n_h
  int head_dim = 160;           // d_k = d_v, per head
  int ffn_dim = 640;            // feed-forward hidden width
  int num_self_attention = 7;   // N_sa chained self-attention blocks
  double dropout = 0.1;
  double layer_norm_eps = 1e-5;
  int mlp_hidden = 512;         // hidden width of the concat-MLP fusion
  int projection_hidden = 160;  // SupCon projection head hidden width
  int projection_dim = 128;     // SupCon projection output width
  double temperature = 0.05;    // SupCon tau
  double base_temperature = 0.07;  // SupCon loss scale tau / base_tau (Khosla et al.)

  template <class V>
  void visit(V& v) {
    v("variant", variant, "fusion architecture", fusion_kinds());
    v("num_heads", num_heads, "n_h, attention heads", Range{1, 64});
    v("head_dim", head_dim, "d_k = d_v per head", Range{1, 4096});
    v("ffn_dim", ffn_dim, "feed-forward hidden width", Range{1, 16384});
    v("num_self_attention", num_self_attention, "N_sa self-attention blocks", Range{0, 64});
    v("dropout", dropout, "dropout probability", Range{0, 0.9});
    v("layer_norm_eps", layer_norm_eps, "LayerNorm epsilon", Range{1e-12, 1e-2});
    v("mlp_hidden", mlp_hidden, "concat-MLP hidden width", Range{1, 16384});
    v("projection_hidden", projection_hidden, "projection head hidden width", Range{1, 16384});
    v("projection_dim", projection_dim, "projection head output width", Range{1, 4096});
    v("temperature", temperature, "SupCon temperature tau", Range{1e-4, 10});
    v("base_temperature", base_temperature, "SupCon base temperature", Range{1e-4, 10});
  }
};

// MLP regressor from Z_comb to (step height, hip splay).
struct RegressorConfig {
  std::vector<int> hidden = {128, 64};  // hidden widths, ReLU between

  template <class V>
  void visit(V& v) {
    v("hidden", hidden, "hidden layer widths", Range{1, 16384});
  }
};

// Dynamic window applied to the regressor's output (paper appendix), metres.
struct WindowConfig {
  double step_height_min = 0.03;   // m
  double step_height_max = 0.30;   // m
  double hip_splay_min = 0.05;     // m
  double hip_splay_max = 0.20;     // m
  double max_step_height_change = 0.01;  // m per iteration
  double max_hip_splay_change = 0.01;    // m per iteration
  double start_step_height = -1;   // m; < 0: start from the first prediction
  double start_hip_splay = -1;     // m; < 0: start from the first prediction

  template <class V>
  void visit(V& v) {
    v("step_height_min", step_height_min, "m", Range{0, 2});
    v("step_height_max", step_height_max, "m", Range{0, 2});
    v("hip_splay_min", hip_splay_min, "m", Range{0, 2});
    v("hip_splay_max", hip_splay_max, "m", Range{0, 2});
    v("max_step_height_change", max_step_height_change, "m per iteration", Range{1e-6, 2});
    v("max_hip_splay_change", max_hip_splay_change, "m per iteration", Range{1e-6, 2});
    v("start_step_height", start_step_height, "m, negative: first prediction", Range{-1, 2});
    v("start_hip_splay", start_hip_splay, "m, negative: first prediction", Range{-1, 2});
  }
};

// Gait cost, paper eq. (6): exp(alpha w + beta a_z + gamma J), each term normalised.
// The weights are not the paper's (it gives none): the paper's aim is gaits that "minimize energy
// consumption and increase stability", two goals of equal rank. Angular velocity and vertical
// acceleration both measure the body's motion (correlated 0.86 over the simulator's grid), so
// they share one unit of weight and effort has the other (docs/design-decisions.md).
struct CostConfig {
  double alpha = 0.5;  // angular velocity weight
  double beta = 0.5;   // vertical acceleration weight
  double gamma = 1.0;  // joint effort weight

  template <class V>
  void visit(V& v) {
    v("alpha", alpha, "angular-velocity weight", Range{0, 100});
    v("beta", beta, "vertical-acceleration weight", Range{0, 100});
    v("gamma", gamma, "joint-effort weight", Range{0, 100});
  }
};

// One training stage's optimisation settings (paper appendix table).
struct StageConfig {
  std::string optimizer = "adamw";  // "adam" or "adamw"
  double lr = 1e-4;
  int batch_size = 256;
  int epochs = 10;
  double weight_decay = 0.0;
  int warmup_epochs = 0;            // linear warm-up, then cosine decay (MAE); 0: constant lr
  // Which epoch's weights the stage hands on: "last", or "best_val", the epoch with the lowest
  // loss on the validation recordings (no stage trains on them), "last" without any.
  std::string keep = "last";

  template <class V>
  void visit(V& v) {
    v("optimizer", optimizer, "optimiser", std::vector<std::string>{"adam", "adamw"});
    v("lr", lr, "learning rate", Range{0, 10});
    v("batch_size", batch_size, "samples per step", Range{1, 1 << 20});
    v("epochs", epochs, "passes over the training split", Range{0, 100000});
    v("weight_decay", weight_decay, "decoupled weight decay", Range{0, 10});
    v("warmup_epochs", warmup_epochs, "linear warm-up epochs", Range{0, 100000});
    v("keep", keep, "the epoch handed on: last, or best_val (lowest validation loss)",
      std::vector<std::string>{"last", "best_val"});
  }
};

// The real-time engine on the robot (runtime/engine.h).
struct RuntimeConfig {
  double control_rate_hz = 60;      // Hz, gait parameters out (the paper: 60 Hz)
  double camera_timeout_s = 0.5;    // s without a new camera frame: the camera counts as lost
  double proprioception_timeout_s = 0.2;  // s without IMU or joint samples: proprioception lost
  double safe_step_height = 0.12;   // m, the gait to fall back to while a sensor is lost
  double safe_hip_splay = 0.13;     // m
  double fallback_time_constant_s = 1.0;  // s, how fast the output decays to the safe gait
  double clock_jump_s = 1.0;        // s; a stamp this far behind the last one restarts the buffers
  // Arithmetic of the vision encoder and the image keys/values at inference: fp32, bf16 (AVX-512
  // BF16) or int8 (per-call quantised inputs), all through oneDNN; the tick stays fp32.
  std::string vision_precision = "fp32";
  int threads = 2;                  // intra-op threads of the vision encoder (the tick uses one)

  template <class V>
  void visit(V& v) {
    v("control_rate_hz", control_rate_hz, "control ticks per second, Hz", Range{1, 10000});
    v("camera_timeout_s", camera_timeout_s, "camera lost after this silence, s", Range{0.01, 3600});
    v("proprioception_timeout_s", proprioception_timeout_s, "IMU/joints lost after this silence, s",
      Range{0.001, 3600});
    v("safe_step_height", safe_step_height, "fallback step height, m", Range{0, 2});
    v("safe_hip_splay", safe_hip_splay, "fallback hip splay, m", Range{0, 2});
    v("fallback_time_constant_s", fallback_time_constant_s, "decay to the fallback gait, s",
      Range{0.001, 3600});
    v("clock_jump_s", clock_jump_s, "backwards stamp jump that restarts the buffers, s",
      Range{0.001, 3600});
    v("vision_precision", vision_precision, "vision encoder arithmetic at inference",
      std::vector<std::string>{"fp32", "bf16", "int8"});
    v("threads", threads, "intra-op threads of the vision encoder", Range{1, 256});
  }
};

// The ROS 1 node (crossgait node): its topics. Inputs as the recordings' manifest names them.
struct RosConfig {
  std::string node_name = "crossgait";
  std::string camera_topic = "/camera/image_raw";  // sensor_msgs/Image or sensor_msgs/CompressedImage
  std::string imu_topic = "/imu";                  // sensor_msgs/Imu
  std::string joint_states_topic = "/joint_states";  // sensor_msgs/JointState
  std::string gait_topic = "/gait_parameters";     // out: geometry_msgs/Vector3Stamped, x step, y splay (m)
  std::string health_topic = "/crossgait/health";  // out: std_msgs/String, the engine's health
  std::string diagnostics_topic = "/diagnostics";  // out: diagnostic_msgs/DiagnosticArray
  double diagnostics_rate_hz = 1;                  // Hz

  template <class V>
  void visit(V& v) {
    v("node_name", node_name, "ROS node name");
    v("camera_topic", camera_topic, "camera topic (Image or CompressedImage)");
    v("imu_topic", imu_topic, "IMU topic (sensor_msgs/Imu)");
    v("joint_states_topic", joint_states_topic, "joint states topic (sensor_msgs/JointState)");
    v("gait_topic", gait_topic, "gait parameters out (geometry_msgs/Vector3Stamped)");
    v("health_topic", health_topic, "health out (std_msgs/String)");
    v("diagnostics_topic", diagnostics_topic, "diagnostics out (diagnostic_msgs/DiagnosticArray)");
    v("diagnostics_rate_hz", diagnostics_rate_hz, "diagnostics messages per second, Hz",
      Range{0.01, 1000});
  }
};

// Where training starts from.
struct InitConfig {
  std::string mae_checkpoint;  // a public MAE checkpoint (e.g. mae_pretrain_vit_base.pth); "": scratch

  template <class V>
  void visit(V& v) {
    v("mae_checkpoint", mae_checkpoint, "MAE weights to fine-tune from (path, empty: from scratch)");
  }
};

struct TrainConfig {
  StageConfig mae{"adamw", 2.5e-4, 128, 400, 0.05, 40};
  StageConfig ts{"adam", 1e-4, 256, 10, 0.0, 0};
  // The supervised stages keep their best epoch on the validation recordings: trained on terrain
  // labels, they fit the training recordings long after they stop improving on others.
  StageConfig fusion{"adamw", 5e-5, 1024, 100, 0.01, 0, "best_val"};
  StageConfig regressor{"adamw", 1e-4, 1024, 5, 0.01, 0, "best_val"};
  int seed = 0;
  // Weight of a supervised contrastive term (terrain labels, fusion.temperature) on Z_ts beside
  // the CNN's triplet loss; 0: the paper's label-free CNN.
  double ts_terrain_weight = 0;
  std::string device = "cpu";  // "cpu" or "cuda"
  int threads = 2;             // intra-op threads
  double distributed_timeout_s = 300;  // data-parallel ranks: the longest wait for the others

  template <class V>
  void visit(V& v) {
    v("mae", mae);
    v("ts", ts);
    v("fusion", fusion);
    v("regressor", regressor);
    v("seed", seed, "random seed", Range{0, 2147483647});
    v("ts_terrain_weight", ts_terrain_weight,
      "weight of a supervised contrastive term on the CNN's output (terrain labels) beside its triplet loss; 0: none",
      Range{0, 100});
    v("device", device, "compute device", std::vector<std::string>{"cpu", "cuda"});
    v("threads", threads, "intra-op threads", Range{1, 256});
    v("distributed_timeout_s", distributed_timeout_s,
      "data-parallel training: seconds a rank waits for the others before it stops, naming the rank that stopped",
      Range{1, 86400});
  }
};

struct Config {
  VisionConfig vision;
  TimeSeriesConfig ts;
  FusionConfig fusion;
  RegressorConfig regressor;
  WindowConfig window;
  CostConfig cost;
  TrainConfig train;
  InitConfig init;
  RuntimeConfig runtime;
  RosConfig ros;

  template <class V>
  void visit(V& v) {
    v("vision", vision);
    v("ts", ts);
    v("fusion", fusion);
    v("regressor", regressor);
    v("window", window);
    v("cost", cost);
    v("train", train);
    v("init", init);
    v("runtime", runtime);
    v("ros", ros);
  }
};

// Names of the presets shipped with the project ("paper", "small").
std::vector<std::string> preset_names();

// The preset's YAML text, or ConfigError listing the presets.
const std::string& preset_yaml(const std::string& name);

// A preset's config: the defaults overlaid with presets/<name>.yaml.
Config load_preset(const std::string& name);

// Defaults overlaid with a YAML file; unknown keys and out-of-range values are errors.
Config load_config(const std::filesystem::path& file);

// Defaults overlaid with YAML text; `source` names it in messages.
Config parse_config(const std::string& yaml_text, const std::string& source);

// The whole config as YAML (every field, with units as comments where known).
std::string to_yaml(const Config& config);

// Writes to_yaml(config) atomically (temporary file, then rename).
void save_config(const Config& config, const std::filesystem::path& file);

// Cross-field checks (patch divides image, heads divide width, min <= max); throws ConfigError.
void validate(const Config& config, const std::string& source);

}  // namespace crossgait
