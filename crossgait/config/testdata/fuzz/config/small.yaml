# A model of the same shape small enough to train on 2 CPU cores in minutes (demo and tests):
# a 112 px crop through a 6-block ViT of width 192 (49 patches, 12 visible at mask 0.75), a small
# MAE decoder, a shallower causal CNN and 2 self-attention blocks of width 64.
vision:
  image_size: 112
  crop: 224            # the same camera crop as the paper, resized to 112
  patch_size: 16
  embed_dim: 192
  depth: 6
  num_heads: 3
  decoder_embed_dim: 128
  decoder_depth: 2
  decoder_num_heads: 4
  mask_ratio: 0.75
ts:
  channels: 32
  depth: 6
  reduced_size: 128
  out_dim: 64
fusion:
  num_heads: 4
  head_dim: 16
  ffn_dim: 128
  num_self_attention: 2
  mlp_hidden: 128
  projection_hidden: 64
  projection_dim: 32
regressor:
  hidden: [64, 32]
train:
  mae: {batch_size: 32, epochs: 20, warmup_epochs: 2, lr: 1.0e-3}
  ts: {batch_size: 64, epochs: 5, lr: 1.0e-3}
  fusion: {batch_size: 128, epochs: 20, lr: 1.0e-3}
  regressor: {batch_size: 128, epochs: 20, lr: 1.0e-3}
