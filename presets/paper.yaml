# The paper's model (CROSS-GAiT, appendix tables): ViT-B/16 MAE, causal CNN, 4-head cross-attention
# with 7 self-attention blocks. These are also the built-in defaults; listed here for reference.
vision:
  image_size: 224
  crop: 224
  patch_size: 16
  embed_dim: 768
  depth: 12
  num_heads: 12
  decoder_embed_dim: 512
  decoder_depth: 8
  decoder_num_heads: 16
  mask_ratio: 0.75
ts:
  channels: 40
  depth: 10
  kernel_size: 3
  dilation_base: 2
  reduced_size: 320
  out_dim: 160
fusion:
  num_heads: 4
  head_dim: 160
  num_self_attention: 7
  dropout: 0.1
  temperature: 0.05
regressor:
  hidden: [128, 64]
train:
  mae: {optimizer: adamw, lr: 2.5e-4, batch_size: 128, epochs: 400, weight_decay: 0.05, warmup_epochs: 40}
  ts: {optimizer: adam, lr: 1.0e-4, batch_size: 256, epochs: 10}
  fusion: {optimizer: adamw, lr: 5.0e-5, batch_size: 1024, epochs: 100, weight_decay: 0.01}
  regressor: {optimizer: adamw, lr: 1.0e-4, batch_size: 1024, epochs: 5, weight_decay: 0.01}
