# The synthetic scenes of `cowin generate` (KITTI layout): a small, fast model for smoke runs and
# overfitting checks on the CPU: x 0..40 m, y -20..20 m at 0.2 m -> 200 x 200, thin stages.
model:
  encoder: afn
  backbone: spcn
  num_classes: 1
  grid:
    x_range: [0.0, 40.0]
    y_range: [-20.0, 20.0]
    z_range: [-3.0, 1.0]
    cell_size: 0.2
  afn:
    height_bin: 0.5
    channels: 32
    ggit_tokens: 8
    ggit_dim: 64
    ggit_hidden: 128
  pillars:
    out_channels: 32
  spcn:
    embed_dim: 32
    depths: [1, 1, 2, 1]
    heads: [1, 2, 4, 8]
  resnet50:
    width: 16
  decoder:
    num_queries: 30
    hidden_dim: 128
    ffn_dim: 512
    layers: 3
    pixel_dim: 64
    pixel_layers: 2
    pixel_ffn_dim: 256
    mask_dim: 32
