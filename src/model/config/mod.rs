//! Model hyper-parameters: every width, depth, bin count and grid of the BEVHeight network.
//!
//! One [`ModelConfig`] describes a whole network. It is loaded either from our YAML presets
//! (`config/models/*.yaml`, [`ModelConfig::from_yaml`]) or from the official BEVHeight config
//! dict (`backbone_conf`, `head_conf`, `ida_aug_conf`, `img_conf`, as saved in the golden's
//! `bevheight_meta.json` → `config`, [`ModelConfig::from_official`]). Defaults follow the
//! official code (ADLab-AutoDrive/BEVHeight, mmdet ResNet, mmdet3d SECONDFPN / CenterHead).

use serde::{Deserialize, Serialize};

mod official;
mod presets;
mod validate;

pub use presets::PRESETS;

/// Error raised when a configuration is malformed or inconsistent.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The YAML text does not parse into a [`ModelConfig`].
    #[error("model config YAML: {0}")]
    Yaml(#[from] serde_yaml::Error),
    /// The official config dict lacks or mistypes a field.
    #[error("official config: {0}")]
    Official(String),
    /// The fields parse but contradict each other.
    #[error("inconsistent model config: {0}")]
    Inconsistent(String),
}

/// The complete BEVHeight network configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Which member of the family (BEVHeight, BEVDepth, BEVHeight++); default BEVHeight.
    #[serde(default)]
    pub model_type: ModelType,
    /// Network input size and normalisation.
    pub input: InputConfig,
    /// Image backbone (mmdet ResNet).
    pub img_backbone: ResNetConfig,
    /// Image neck (SECONDFPN), giving the stride-`downsample_factor` image features.
    pub img_neck: SecondFpnConfig,
    /// Height network (reduce conv, camera-aware MLP/SE, BasicBlocks, ASPP, DCN).
    pub height_net: HeightNetConfig,
    /// Height bins (the official `d_bound` plus the discretisation exponent).
    pub bins: HeightBinsConfig,
    /// BEV voxel grid (`x_bound`, `y_bound`, `z_bound`).
    pub grid: BevGridConfig,
    /// BEV trunk (mmdet ResNet without maxpool).
    pub bev_backbone: ResNetConfig,
    /// BEV neck (SECONDFPN over `[raw BEV, trunk outputs…]`).
    pub bev_neck: SecondFpnConfig,
    /// CenterPoint head.
    pub head: CenterHeadConfig,
    /// Box decoding (CenterPointBBoxCoder + circle NMS test config).
    pub decode: DecodeConfig,
    /// Depth bins (`d_bound` of BEVDepth / BEVHeight++); required by those model types.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_bins: Option<DepthBinsConfig>,
    /// DHFusion (BEVHeight++ only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fusion: Option<super::dh_fusion::DhFusionConfig>,
}

/// The three model types of the official BEVHeight++ code (`model_type` 1, 0, 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelType {
    /// Height bins, height lift (official `model_type = 1`).
    #[default]
    Bevheight,
    /// Depth bins, depth lift (official `model_type = 0`); `bins` is unused.
    Bevdepth,
    /// Both: one net emitting `[depth | height | context]`, the height distribution appended to
    /// the context, two lifts and pools, DHFusion (official `model_type = 2`).
    BevheightPlus,
}

/// Depth bins `d_i = min + step·i` while `d_i < max` (`torch.arange(min, max, step)`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthBinsConfig {
    /// First depth, metres.
    pub min_m: f64,
    /// Upper bound (excluded), metres.
    pub max_m: f64,
    /// Spacing, metres.
    pub step_m: f64,
}

impl DepthBinsConfig {
    /// The bins as a geometry [`crate::geometry::BinSpec`].
    pub fn spec(&self) -> crate::geometry::BinSpec {
        crate::geometry::BinSpec::Depth {
            min: self.min_m,
            max: self.max_m,
            step: self.step_m,
        }
    }
}

/// Network input: size fed to the network, source image size and normalisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputConfig {
    /// Network input height in pixels (`final_dim[0]`).
    pub height: usize,
    /// Network input width in pixels (`final_dim[1]`).
    pub width: usize,
    /// Source camera image height in pixels (`ida_aug_conf.H`).
    pub source_height: usize,
    /// Source camera image width in pixels (`ida_aug_conf.W`).
    pub source_width: usize,
    /// Per-channel mean, in the official `img_mean` order (applied to network channel i).
    pub mean: [f32; 3],
    /// Per-channel standard deviation (`img_std`).
    pub std: [f32; 3],
    /// True when the network sees B, G, R channel order (the official `to_rgb=True` on an RGB
    /// array quirk): channel 0 = (B − mean[0]) / std[0].
    pub bgr: bool,
    /// Image-feature stride relative to the network input (`downsample_factor`).
    pub downsample_factor: usize,
}

/// Residual block kind of a ResNet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BlockKind {
    /// Two 3×3 convs, expansion 1 (ResNet-18/34).
    Basic,
    /// 1×1, 3×3 (strided, "pytorch" style), 1×1 convs, expansion 4 (ResNet-50/101/152).
    Bottleneck,
}

/// mmdet `ResNet` (style "pytorch", no deep stem, no avg-down).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResNetConfig {
    /// Depth: 18, 34, 50, 101 or 152 (selects block kind and blocks per stage).
    pub depth: usize,
    /// Input channels.
    pub in_channels: usize,
    /// Stem width; `None` = `base_channels` (mmdet default).
    #[serde(default)]
    pub stem_channels: Option<usize>,
    /// Planes of stage 0; stage i has `base_channels · 2^i` planes.
    pub base_channels: usize,
    /// Number of stages used (1..=4).
    pub num_stages: usize,
    /// Stride of each stage.
    pub strides: Vec<usize>,
    /// Dilation of each stage.
    pub dilations: Vec<usize>,
    /// Stages whose outputs are returned.
    pub out_indices: Vec<usize>,
    /// Whether the 3×3/2 max-pool follows the stem (the BEV trunk deletes it).
    pub maxpool: bool,
}

impl ResNetConfig {
    /// Block kind and blocks per stage for the configured depth, or `None` for an unknown depth.
    pub fn arch(&self) -> Option<(BlockKind, [usize; 4])> {
        match self.depth {
            18 => Some((BlockKind::Basic, [2, 2, 2, 2])),
            34 => Some((BlockKind::Basic, [3, 4, 6, 3])),
            50 => Some((BlockKind::Bottleneck, [3, 4, 6, 3])),
            101 => Some((BlockKind::Bottleneck, [3, 4, 23, 3])),
            152 => Some((BlockKind::Bottleneck, [3, 8, 36, 3])),
            _ => None,
        }
    }

    /// Stem output channels.
    pub fn stem_width(&self) -> usize {
        self.stem_channels.unwrap_or(self.base_channels)
    }

    /// Output channels of every stage (`planes · expansion`).
    ///
    /// # Panics
    /// If the depth is unknown (rejected by [`ModelConfig::validate`]).
    pub fn stage_channels(&self) -> Vec<usize> {
        let (kind, _) = self.arch().expect("invariant: depth validated");
        let expansion = match kind {
            BlockKind::Basic => 1,
            BlockKind::Bottleneck => 4,
        };
        (0..self.num_stages)
            .map(|i| self.base_channels * (1 << i) * expansion)
            .collect()
    }

    /// Spatial stride of stage `i`'s output relative to the input: 2 (stem conv) · 2 (max-pool,
    /// if any) · the product of the stage strides up to `i`.
    pub fn output_stride(&self, i: usize) -> usize {
        let pool = if self.maxpool { 2 } else { 1 };
        2 * pool * self.strides.iter().take(i + 1).product::<usize>()
    }

    /// The largest [`output_stride`](Self::output_stride) over `out_indices` (1 if none).
    pub fn max_output_stride(&self) -> usize {
        self.out_indices
            .iter()
            .map(|&i| self.output_stride(i))
            .max()
            .unwrap_or(1)
    }

    /// The mmdet defaults for a given depth: 3 input channels, base 64, 4 stages, maxpool.
    pub fn mmdet(depth: usize) -> Self {
        Self {
            depth,
            in_channels: 3,
            stem_channels: None,
            base_channels: 64,
            num_stages: 4,
            strides: vec![1, 2, 2, 2],
            dilations: vec![1, 1, 1, 1],
            out_indices: vec![0, 1, 2, 3],
            maxpool: true,
        }
    }
}

/// mmdet3d `SECONDFPN`: one up/down-sampling block per input level, concatenated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SecondFpnConfig {
    /// Channels of each input level.
    pub in_channels: Vec<usize>,
    /// Up-sampling stride per level: ≥ 1 → transposed conv (k = s = stride), < 1 → conv
    /// (k = s = round(1/stride)).
    pub upsample_strides: Vec<f64>,
    /// Output channels per level.
    pub out_channels: Vec<usize>,
    /// BatchNorm epsilon (mmdet3d default 1e-3).
    #[serde(default = "default_fpn_eps")]
    pub bn_eps: f64,
}

fn default_fpn_eps() -> f64 {
    1e-3
}

impl SecondFpnConfig {
    /// Sum of the output channels (the concatenated width).
    pub fn total_out(&self) -> usize {
        self.out_channels.iter().sum()
    }
}

/// BEVHeight `HeightNet`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeightNetConfig {
    /// Input channels (image-neck output width).
    pub in_channels: usize,
    /// Internal width of the reduce conv, MLPs, SE gates, blocks, ASPP and DCN.
    pub mid_channels: usize,
    /// Context channels (`output_channels`), which are also the BEV channels.
    pub context_channels: usize,
    /// Camera-aware MLP input length (27 in BEVHeight).
    #[serde(default = "default_mlp_input")]
    pub mlp_input_dim: usize,
    /// Number of BasicBlocks before the ASPP (3 in BEVHeight).
    #[serde(default = "default_num_blocks")]
    pub num_blocks: usize,
    /// ASPP dilations of the four conv branches (`[1, 6, 12, 18]`).
    #[serde(default = "default_aspp")]
    pub aspp_dilations: [usize; 4],
    /// DCN weight groups (4 in BEVHeight).
    #[serde(default = "default_dcn_groups")]
    pub dcn_groups: usize,
    /// DCN offset groups (1 in BEVHeight).
    #[serde(default = "default_one")]
    pub dcn_offset_groups: usize,
}

fn default_mlp_input() -> usize {
    27
}
fn default_num_blocks() -> usize {
    3
}
fn default_aspp() -> [usize; 4] {
    [1, 6, 12, 18]
}
fn default_dcn_groups() -> usize {
    4
}
fn default_one() -> usize {
    1
}

/// Height bins `h_i = min + (max − min)·(i/count)^alpha`, `i = 0..count` (upper bound excluded).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeightBinsConfig {
    /// Lowest bin, metres (`d_bound[0]`).
    pub min_m: f64,
    /// Upper bound (excluded), metres (`d_bound[1]`).
    pub max_m: f64,
    /// Number of bins `D` (`d_bound[2]`).
    pub count: usize,
    /// Discretisation exponent: 1.5 in the CVPR repo, 1.0 in BEVHeight++.
    pub alpha: f64,
}

/// BEV voxel grid: each axis is `[lo, hi, step]` in metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BevGridConfig {
    /// `x_bound`.
    pub x: [f64; 3],
    /// `y_bound`.
    pub y: [f64; 3],
    /// `z_bound`.
    pub z: [f64; 3],
}

impl BevGridConfig {
    /// The official `LongTensor((hi − lo) / step)` (truncation), the one rule the lift
    /// tables use too ([`crate::geometry::Axis::cells`]), so model and geometry never disagree.
    fn count(axis: &[f64; 3]) -> usize {
        crate::geometry::Axis::new(axis[0], axis[1], axis[2]).cells()
    }
    /// Cells along x (columns).
    pub fn nx(&self) -> usize {
        Self::count(&self.x)
    }
    /// Cells along y (rows).
    pub fn ny(&self) -> usize {
        Self::count(&self.y)
    }
    /// Cells along z.
    pub fn nz(&self) -> usize {
        Self::count(&self.z)
    }
}

/// One regression head of a `SeparateHead`: output channels and number of convs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeadSpec {
    /// Output channels of the final conv.
    pub channels: usize,
    /// Number of convs (all but the last are conv + BN + ReLU).
    pub num_conv: usize,
}

/// The `common_heads` of CenterHead, in their fixed official order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommonHeads {
    /// Sub-cell centre offset (2).
    pub reg: HeadSpec,
    /// Centre z (1).
    pub height: HeadSpec,
    /// log(w, l, h) (3).
    pub dim: HeadSpec,
    /// (sin, cos) yaw (2).
    pub rot: HeadSpec,
    /// Velocity (2).
    pub vel: HeadSpec,
}

/// One CenterHead task: the classes it detects.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    /// Class names of the task, in heatmap channel order.
    pub class_names: Vec<String>,
}

/// mmdet3d `CenterHead` with `SeparateHead`s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CenterHeadConfig {
    /// Input channels (BEV neck output).
    pub in_channels: usize,
    /// Shared 3×3 conv output channels.
    pub share_conv_channels: usize,
    /// Hidden width of every separate-head conv.
    pub head_conv: usize,
    /// Kernel size of the separate-head convs.
    pub final_kernel: usize,
    /// Number of convs of the heatmap head.
    pub heatmap_num_conv: usize,
    /// Regression heads.
    pub common_heads: CommonHeads,
    /// Tasks in order; global labels are task offset + class index.
    pub tasks: Vec<TaskConfig>,
}

impl CenterHeadConfig {
    /// Number of classes of each task.
    pub fn num_classes(&self) -> Vec<usize> {
        self.tasks.iter().map(|t| t.class_names.len()).collect()
    }
    /// All class names in global label order.
    pub fn class_names(&self) -> Vec<String> {
        self.tasks
            .iter()
            .flat_map(|t| t.class_names.clone())
            .collect()
    }
}

/// CenterPoint decoding and circle-NMS parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DecodeConfig {
    /// Top-K per class and then over classes (`max_num`).
    pub max_num: usize,
    /// Keep boxes with score strictly above this.
    pub score_threshold: f32,
    /// `[x_min, y_min, z_min, x_max, y_max, z_max]`, inclusive, on the box centre.
    pub post_center_range: [f32; 6],
    /// Head-map cell = `out_size_factor · voxel_size` metres.
    pub out_size_factor: usize,
    /// `[vx, vy]` of the coder, metres.
    pub voxel_size: [f32; 2],
    /// `[x_min, y_min]` of the coder's `pc_range`, metres.
    pub pc_range: [f32; 2],
    /// Circle-NMS squared-distance threshold per task, m².
    pub min_radius: Vec<f32>,
    /// Boxes kept per task after NMS.
    pub post_max_size: usize,
}

impl DecodeConfig {
    /// True when a head map of `rows` rows covers `y` symmetrically about 0 (`pc_range[1] =
    /// −rows·osf·vy / 2`), so the map of a view mirrored in `y` is this one with its rows
    /// reversed (test-time flipping).
    pub fn is_symmetric_in_y(&self, rows: usize) -> bool {
        let span = rows as f32 * self.out_size_factor as f32 * self.voxel_size[1];
        (2.0 * self.pc_range[1] + span).abs() <= 1e-4 * span.max(1.0)
    }
}

impl ModelConfig {
    /// True when the BEV grid and the head grid are centred on `y = 0`, so that the mirrored
    /// road (`y → −y`) covers the same cells: what test-time and training flips need.
    pub fn is_symmetric_in_y(&self) -> bool {
        let [lower, upper, _] = self.grid.y;
        let cell = self.decode.out_size_factor as f64 * f64::from(self.decode.voxel_size[1]);
        let rows = ((upper - lower) / cell).round() as usize;
        (lower + upper).abs() <= 1e-6 * upper.abs().max(1.0) && self.decode.is_symmetric_in_y(rows)
    }
}

impl ModelConfig {
    /// The lift geometry this network needs (input size, stride, height bins, BEV grid), for
    /// [`crate::geometry::Geometry::build`] / [`crate::geometry::build_table`].
    pub fn geometry_config(&self) -> crate::geometry::GeometryConfig {
        let axis = |a: &[f64; 3]| crate::geometry::Axis::new(a[0], a[1], a[2]);
        crate::geometry::GeometryConfig {
            input_width: self.input.width as u32,
            input_height: self.input.height as u32,
            stride: self.input.downsample_factor as u32,
            lifts: self.lifts(),
            grid: crate::geometry::BevGrid {
                x: axis(&self.grid.x),
                y: axis(&self.grid.y),
                z: axis(&self.grid.z),
            },
        }
    }

    /// The height bins as a geometry [`crate::geometry::BinSpec`].
    pub fn height_spec(&self) -> crate::geometry::BinSpec {
        crate::geometry::BinSpec::Height {
            min: self.bins.min_m,
            max: self.bins.max_m,
            count: self.bins.count,
            alpha: self.bins.alpha,
        }
    }

    /// The lifts in output-channel order: `[height]`, `[depth]` or `[depth, height]`.
    ///
    /// # Panics
    /// If a depth model has no `depth_bins` (rejected by [`validate`](Self::validate)).
    pub fn lifts(&self) -> Vec<crate::geometry::BinSpec> {
        let depth = || {
            self.depth_bins
                .as_ref()
                .expect("invariant: validated depth models have depth_bins")
                .spec()
        };
        match self.model_type {
            ModelType::Bevheight => vec![self.height_spec()],
            ModelType::Bevdepth => vec![depth()],
            ModelType::BevheightPlus => vec![depth(), self.height_spec()],
        }
    }

    /// Bin counts of [`lifts`](Self::lifts), in the same order.
    pub fn lift_bins(&self) -> Vec<usize> {
        self.lifts().iter().map(|b| b.len()).collect()
    }

    /// Channels of the lifted image features: the context, plus the height distribution for
    /// BEVHeight++ (image-view fusion).
    pub fn lifted_channels(&self) -> usize {
        match self.model_type {
            ModelType::BevheightPlus => self.height_net.context_channels + self.bins.count,
            _ => self.height_net.context_channels,
        }
    }

    /// Image-feature map size `(fH, fW)`.
    pub fn feature_size(&self) -> (usize, usize) {
        (
            self.input.height / self.input.downsample_factor,
            self.input.width / self.input.downsample_factor,
        )
    }
}

#[cfg(test)]
mod tests;
