# `bevheight_synth_tiny_640` at twice its input resolution: 704×1280 (a 44×80 feature map instead
# of 22×40), for the 1280×720 images of `bevheight synth --width 1280 --height 720` (resized ×1.0,
# the top 16 rows cropped). Every weight has the same shape as in the 640 and 320 presets, so it
# fine-tunes from their weights (models/README.md).
input:
  height: 704
  width: 1280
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
bins:                  # 32 bins over 0–4 m, denser near the road (alpha 1.5, CVPR repo)
  min_m: 0.0
  max_m: 4.0
  count: 32
  alpha: 1.5
grid:
  x: [0.0, 76.8, 1.2]  # 64 cells: (hi − lo) / step exact in f64 (76.8 / 0.8 is 95.999…),
  y: [-38.4, 38.4, 1.2] # and divisible by the BEV trunk's stride 8
  z: [-1.0, 7.0, 8.0]  # one cell holding every bin height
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
  share_conv_channels: 32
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
    - class_names: [car, truck, bus]
    - class_names: [pedestrian, bicycle]
decode:
  max_num: 500
  score_threshold: 0.1
  post_center_range: [0.0, -48.4, -10.0, 86.8, 48.4, 10.0]
  out_size_factor: 4
  voxel_size: [0.3, 0.3]
  pc_range: [0.0, -38.4]
  min_radius: [4.0, 0.175]   # squared distances, m²
  post_max_size: 83
