# A tiny BEVHeight for tests and node benchmarks ONLY: the golden-small structure at 160×256
# input, 30 height bins, a 64×64 BEV grid (1.6 m cells) and two head tasks, run with random
# weights (model.random_weights: true). Fast on a CPU; its boxes mean nothing.
input:
  height: 160
  width: 256
  source_height: 1080
  source_width: 1920
  mean: [123.675, 116.28, 103.53]
  std: [58.395, 57.12, 57.375]
  bgr: true            # official to_rgb=True on an RGB array: channel 0 = blue
  downsample_factor: 16
img_backbone:
  depth: 18
  in_channels: 3
  base_channels: 8
  num_stages: 4
  strides: [1, 2, 2, 2]
  dilations: [1, 1, 1, 1]
  out_indices: [0, 1, 2, 3]
  maxpool: true
img_neck:
  in_channels: [8, 16, 32, 64]
  upsample_strides: [0.25, 0.5, 1.0, 2.0]
  out_channels: [16, 16, 16, 16]
  bn_eps: 0.001
height_net:
  in_channels: 64
  mid_channels: 64
  context_channels: 16
  mlp_input_dim: 27
  num_blocks: 3
  aspp_dilations: [1, 6, 12, 18]
  dcn_groups: 4
  dcn_offset_groups: 1
bins:                  # d_bound [-2, 0, 90], alpha 1.5 (CVPR repo)
  min_m: -2.0
  max_m: 0.0
  count: 30
  alpha: 1.5
grid:
  x: [0.0, 102.4, 1.6]
  y: [-51.2, 51.2, 1.6]
  z: [-5.0, 3.0, 8.0]
bev_backbone:
  depth: 18
  in_channels: 16
  base_channels: 16
  num_stages: 3
  strides: [1, 2, 2]
  dilations: [1, 1, 1]
  out_indices: [0, 1, 2]
  maxpool: false       # BEVHeightHead deletes trunk.maxpool
bev_neck:
  in_channels: [16, 16, 32, 64]
  upsample_strides: [1.0, 2.0, 4.0, 8.0]
  out_channels: [16, 16, 16, 16]
  bn_eps: 0.001
head:
  in_channels: 64
  share_conv_channels: 64
  head_conv: 16
  final_kernel: 3
  heatmap_num_conv: 2
  common_heads:
    reg: {channels: 2, num_conv: 2}
    height: {channels: 1, num_conv: 2}
    dim: {channels: 3, num_conv: 2}
    rot: {channels: 2, num_conv: 2}
    vel: {channels: 2, num_conv: 2}
  tasks:
    - class_names: [car]
    - class_names: [pedestrian, cyclist]
decode:
  max_num: 500
  score_threshold: 0.1
  post_center_range: [0.0, -61.2, -10.0, 122.4, 61.2, 10.0]
  out_size_factor: 4
  voxel_size: [0.4, 0.4]
  pc_range: [0.0, -51.2]
  min_radius: [4.0, 0.85]   # squared distances, m²
  post_max_size: 12
