# A tiny Co-Win on a 6.4 m x 6.4 m ROI (a 32 x 32 BEV map, about 120k parameters), for tests and
# smoke runs; every stage is on, as in the full model.
model:
  grid:
    x_range: [0.0, 6.4]
    y_range: [-3.2, 3.2]
    z_range: [-2.0, 2.0]
    cell_size: 0.2
  afn:
    height_bin: 0.5
    channels: 8
    voxel_channels: 4
    plane_channels: 4
    ggit_tokens: 2
    ggit_dim: 8
    ggit_hidden: 16
    ggit_cluster_grid: 4
    ggit_density_peaks: 2
  pillars:
    out_channels: 8
  spcn:
    embed_dim: 8
    depths: [1, 1, 1, 1]
    heads: [1, 1, 2, 2]
    window: 4
    min_window: 2
  resnet50:
    width: 4
  decoder:
    num_queries: 4
    hidden_dim: 16
    heads: 2
    ffn_dim: 32
    layers: 3
    pixel_dim: 8
    pixel_heads: 2
    pixel_points: 2
    pixel_layers: 1
    pixel_ffn_dim: 16
    mask_dim: 8
augment:
  gt_sampling:
    # a small database: the default casts 200 streamed scenes at every start of a run
    database_frames: 8
