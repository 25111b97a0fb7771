//! Model hyper-parameters: every width, depth, bin count and grid of the BEVHeight network.
//!
//! One [`ModelConfig`] describes a whole network. It is loaded either from our YAML presets
//! (`config/models/*.yaml`, [`ModelConfig::from_yaml`]) or from the official BEVHeight config
//! dict (`backbone_conf`, `head_conf`, `ida_aug_conf`, `img_conf`, as saved in the golden's
//! `bevheight_meta.json` → `config`, [`ModelConfig::from_official`]). Defaults follow the
//! official code (ADLab-AutoDrive/BEVHeight, mmdet ResNet, mmdet3d SECONDFPN / CenterHead).

use serde::{Deserialize, Serialize};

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

    fn validate(&self, name: &str) -> Result<(), ConfigError> {
        let bad = |m: String| Err(ConfigError::Inconsistent(format!("{name}: {m}")));
        if self.arch().is_none() {
            return bad(format!("unsupported ResNet depth {}", self.depth));
        }
        if !(1..=4).contains(&self.num_stages) {
            return bad(format!("num_stages {} not in 1..=4", self.num_stages));
        }
        if self.strides.len() < self.num_stages || self.dilations.len() < self.num_stages {
            return bad("strides/dilations shorter than num_stages".into());
        }
        if self.out_indices.iter().any(|&i| i >= self.num_stages) {
            return bad("out_index beyond num_stages".into());
        }
        Ok(())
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

/// The shipped presets: (name, YAML text) of every `config/models/*.yaml`.
pub const PRESETS: [(&str, &str); 18] = [
    (
        "bevheight_golden_small",
        include_str!("../../config/models/bevheight_golden_small.yaml"),
    ),
    (
        "bevheight_r50_dair_102_128x128",
        include_str!("../../config/models/bevheight_r50_dair_102_128x128.yaml"),
    ),
    (
        "bevheight_r101_dair_102_256x256",
        include_str!("../../config/models/bevheight_r101_dair_102_256x256.yaml"),
    ),
    (
        "bevheight_r50_rope3d_102_128x128",
        include_str!("../../config/models/bevheight_r50_rope3d_102_128x128.yaml"),
    ),
    (
        "bevheight_r50_rope3d_140_176x176",
        include_str!("../../config/models/bevheight_r50_rope3d_140_176x176.yaml"),
    ),
    (
        "bevheight_plus_r101_dair_102_256x256",
        include_str!("../../config/models/bevheight_plus_r101_dair_102_256x256.yaml"),
    ),
    (
        "bevheight_plus_r101_rope3d_102_256x256",
        include_str!("../../config/models/bevheight_plus_r101_rope3d_102_256x256.yaml"),
    ),
    (
        "bevdepth_r101_dair_102_256x256",
        include_str!("../../config/models/bevdepth_r101_dair_102_256x256.yaml"),
    ),
    (
        "bevheight_plus_small",
        include_str!("../../config/models/bevheight_plus_small.yaml"),
    ),
    (
        "bevdepth_small",
        include_str!("../../config/models/bevdepth_small.yaml"),
    ),
    (
        "bevheight_synth_tiny",
        include_str!("../../config/models/bevheight_synth_tiny.yaml"),
    ),
    (
        "bevheight_synth_tiny_640",
        include_str!("../../config/models/bevheight_synth_tiny_640.yaml"),
    ),
    (
        "bevheight_synth_tiny_1280",
        include_str!("../../config/models/bevheight_synth_tiny_1280.yaml"),
    ),
    (
        "bevheight_synth_tiny_640_fine",
        include_str!("../../config/models/bevheight_synth_tiny_640_fine.yaml"),
    ),
    (
        "bevdepth_synth_tiny",
        include_str!("../../config/models/bevdepth_synth_tiny.yaml"),
    ),
    (
        "bevheight_plus_synth_tiny",
        include_str!("../../config/models/bevheight_plus_synth_tiny.yaml"),
    ),
    (
        "bevheight_plus_tiny_ref",
        include_str!("../../config/models/bevheight_plus_tiny_ref.yaml"),
    ),
    (
        "bevdepth_tiny_ref",
        include_str!("../../config/models/bevdepth_tiny_ref.yaml"),
    ),
];

impl ModelConfig {
    /// A shipped preset by name (see [`PRESETS`]), or `None` for an unknown name.
    ///
    /// # Panics
    /// If a shipped preset fails to parse (checked by the unit tests).
    pub fn preset(name: &str) -> Option<Self> {
        PRESETS
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, text)| Self::from_yaml(text).expect("invariant: shipped preset is valid"))
    }

    /// The official DAIR-V2X-I R50 config (`bev_height_lss_r50_864_1536_128x128_102`).
    pub fn r50_dair_v2x_102() -> Self {
        Self::preset("bevheight_r50_dair_102_128x128").expect("invariant: preset exists")
    }

    /// The official DAIR-V2X-I R101 config (`bev_height_lss_r101_864_1536_256x256_102`).
    pub fn r101_dair_v2x_102() -> Self {
        Self::preset("bevheight_r101_dair_102_256x256").expect("invariant: preset exists")
    }

    /// The small configuration of the official golden data.
    pub fn golden_small() -> Self {
        Self::preset("bevheight_golden_small").expect("invariant: preset exists")
    }

    /// Parses a YAML preset and validates it.
    ///
    /// # Errors
    /// [`ConfigError::Yaml`] on a parse error, [`ConfigError::Inconsistent`] if it fails
    /// [`validate`](Self::validate).
    pub fn from_yaml(text: &str) -> Result<Self, ConfigError> {
        let cfg: Self = serde_yaml::from_str(text)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Serialises to YAML.
    ///
    /// # Errors
    /// Only if serde_yaml fails (not expected for this type).
    pub fn to_yaml(&self) -> Result<String, ConfigError> {
        Ok(serde_yaml::to_string(self)?)
    }

    /// Checks that the parts agree (channel chains, task counts, depth support).
    ///
    /// # Errors
    /// [`ConfigError::Inconsistent`] naming the first contradiction.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |m: String| Err(ConfigError::Inconsistent(m));
        self.img_backbone.validate("img_backbone")?;
        self.bev_backbone.validate("bev_backbone")?;
        let img_out: Vec<usize> = {
            let ch = self.img_backbone.stage_channels();
            self.img_backbone
                .out_indices
                .iter()
                .map(|&i| ch[i])
                .collect()
        };
        if img_out != self.img_neck.in_channels {
            return bad(format!(
                "img_neck.in_channels {:?} ≠ backbone outputs {img_out:?}",
                self.img_neck.in_channels
            ));
        }
        for (name, fpn) in [("img_neck", &self.img_neck), ("bev_neck", &self.bev_neck)] {
            let n = fpn.in_channels.len();
            if fpn.upsample_strides.len() != n || fpn.out_channels.len() != n {
                return bad(format!("{name}: per-level lists differ in length"));
            }
        }
        if self.img_neck.total_out() != self.height_net.in_channels {
            return bad("height_net.in_channels ≠ img_neck output".into());
        }
        match (self.model_type, &self.depth_bins, &self.fusion) {
            (ModelType::Bevheight, _, None) => {}
            (ModelType::Bevdepth, Some(d), None) if !d.spec().is_empty() => {}
            (ModelType::BevheightPlus, Some(d), Some(f)) if !d.spec().is_empty() => {
                if f.channels != self.lifted_channels() || f.heads == 0 || f.channels % f.heads != 0
                {
                    return bad(format!(
                        "fusion.channels {} must equal context + height bins {} and divide by fusion.heads",
                        f.channels,
                        self.lifted_channels()
                    ));
                }
            }
            (t, _, _) => {
                return bad(format!(
                    "model_type {t:?} needs: bevheight → no depth_bins use and no fusion; bevdepth → \
                     depth_bins (non-empty); bevheight_plus → depth_bins and fusion"
                ));
            }
        }
        if self.bev_backbone.in_channels != self.lifted_channels() {
            return bad(format!(
                "bev_backbone.in_channels {} ≠ lifted channels {} (context{})",
                self.bev_backbone.in_channels,
                self.lifted_channels(),
                if self.model_type == ModelType::BevheightPlus {
                    " + height bins"
                } else {
                    ""
                }
            ));
        }
        let mut bev_in = vec![self.lifted_channels()];
        let ch = self.bev_backbone.stage_channels();
        bev_in.extend(self.bev_backbone.out_indices.iter().map(|&i| ch[i]));
        if bev_in != self.bev_neck.in_channels {
            return bad(format!(
                "bev_neck.in_channels {:?} ≠ {bev_in:?}",
                self.bev_neck.in_channels
            ));
        }
        if self.bev_neck.total_out() != self.head.in_channels {
            return bad("head.in_channels ≠ bev_neck output".into());
        }
        if self.decode.min_radius.len() != self.head.tasks.len() {
            return bad("decode.min_radius length ≠ number of tasks".into());
        }
        let hn = &self.height_net;
        if !hn.mid_channels.is_multiple_of(hn.dcn_groups) {
            return bad("height_net.mid_channels not divisible by dcn_groups".into());
        }
        let (h, w, f) = (
            self.input.height,
            self.input.width,
            self.input.downsample_factor,
        );
        if !h.is_multiple_of(f) || !w.is_multiple_of(f) {
            return bad("input size not divisible by downsample_factor".into());
        }
        // The SECONDFPN levels only align when every stage divides the size exactly.
        let s = self.img_backbone.max_output_stride();
        if !h.is_multiple_of(s) || !w.is_multiple_of(s) {
            return bad(format!(
                "input {h}x{w} (input.height x input.width): both must be multiples of {s}, \
                 the image backbone's deepest output stride, so the img_neck levels align"
            ));
        }
        let s = self.bev_backbone.max_output_stride();
        let (ny, nx) = (self.grid.ny(), self.grid.nx());
        if !ny.is_multiple_of(s) || !nx.is_multiple_of(s) {
            return bad(format!(
                "BEV grid {ny}x{nx} (grid.y, grid.x): both must be multiples of {s}, the BEV \
                 trunk's deepest output stride, so the bev_neck levels align"
            ));
        }
        Ok(())
    }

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

    /// Builds the configuration from the official BEVHeight config dict (the
    /// `bevheight_meta.json` → `config` object, or the exp file's dicts dumped to JSON):
    /// keys `backbone_conf`, `head_conf`, `ida_aug_conf`, `img_conf`.
    ///
    /// The official code fixes what the dict does not carry: α = 1.5 bins, no maxpool in the BEV
    /// trunk, ASPP dilations 1/6/12/18, DCN groups 4, heatmap 2 convs, final kernel 3.
    ///
    /// # Errors
    /// [`ConfigError::Official`] when a needed key is missing or mistyped, then any
    /// [`validate`](Self::validate) error.
    pub fn from_official(config: &serde_json::Value) -> Result<Self, ConfigError> {
        official::parse(config)
    }
}

mod official {
    use super::*;
    use serde_json::Value;

    fn get<'a>(v: &'a Value, path: &str) -> Result<&'a Value, ConfigError> {
        path.split('.').try_fold(v, |v, k| {
            v.get(k)
                .ok_or_else(|| ConfigError::Official(format!("missing key `{path}`")))
        })
    }
    fn f64_at(v: &Value, path: &str) -> Result<f64, ConfigError> {
        get(v, path)?
            .as_f64()
            .ok_or_else(|| ConfigError::Official(format!("`{path}` is not a number")))
    }
    fn usize_at(v: &Value, path: &str) -> Result<usize, ConfigError> {
        let x = f64_at(v, path)?;
        Ok(x as usize)
    }
    fn f64s(v: &Value, path: &str) -> Result<Vec<f64>, ConfigError> {
        get(v, path)?
            .as_array()
            .ok_or_else(|| ConfigError::Official(format!("`{path}` is not a list")))?
            .iter()
            .map(|x| {
                x.as_f64()
                    .ok_or_else(|| ConfigError::Official(format!("`{path}` has a non-number")))
            })
            .collect()
    }
    fn usizes(v: &Value, path: &str) -> Result<Vec<usize>, ConfigError> {
        Ok(f64s(v, path)?.into_iter().map(|x| x as usize).collect())
    }
    fn arr3(v: &Value, path: &str) -> Result<[f64; 3], ConfigError> {
        let x = f64s(v, path)?;
        x.try_into()
            .map_err(|_| ConfigError::Official(format!("`{path}` must have 3 entries")))
    }
    fn opt<T>(r: Result<T, ConfigError>, default: T) -> T {
        r.unwrap_or(default)
    }

    fn resnet(v: &Value, path: &str, maxpool: bool) -> Result<ResNetConfig, ConfigError> {
        let p = |k: &str| format!("{path}.{k}");
        let depth = usize_at(v, &p("depth"))?;
        let mut r = ResNetConfig::mmdet(depth);
        r.in_channels = opt(usize_at(v, &p("in_channels")), 3);
        r.base_channels = opt(usize_at(v, &p("base_channels")), 64);
        r.stem_channels = usize_at(v, &p("stem_channels")).ok();
        r.num_stages = opt(usize_at(v, &p("num_stages")), 4);
        r.strides = opt(usizes(v, &p("strides")), vec![1, 2, 2, 2]);
        r.dilations = opt(usizes(v, &p("dilations")), vec![1, 1, 1, 1]);
        r.out_indices = opt(usizes(v, &p("out_indices")), vec![0, 1, 2, 3]);
        r.maxpool = maxpool;
        Ok(r)
    }

    fn fpn(v: &Value, path: &str) -> Result<SecondFpnConfig, ConfigError> {
        let p = |k: &str| format!("{path}.{k}");
        Ok(SecondFpnConfig {
            in_channels: usizes(v, &p("in_channels"))?,
            upsample_strides: f64s(v, &p("upsample_strides"))?,
            out_channels: usizes(v, &p("out_channels"))?,
            bn_eps: 1e-3,
        })
    }

    fn head_spec(v: &Value, name: &str) -> Result<HeadSpec, ConfigError> {
        let x = usizes(v, &format!("head_conf.common_heads.{name}"))?;
        match x.as_slice() {
            [channels, num_conv] => Ok(HeadSpec {
                channels: *channels,
                num_conv: *num_conv,
            }),
            _ => Err(ConfigError::Official(format!(
                "common_heads.{name} must be [ch, n]"
            ))),
        }
    }

    pub(super) fn parse(v: &Value) -> Result<ModelConfig, ConfigError> {
        let final_dim = usizes(v, "ida_aug_conf.final_dim")?;
        let [height, width] = final_dim[..] else {
            return Err(ConfigError::Official("final_dim must be [H, W]".into()));
        };
        let mean = f64s(v, "img_conf.img_mean")?;
        let std = f64s(v, "img_conf.img_std")?;
        let to3 = |x: Vec<f64>, n: &str| -> Result<[f32; 3], ConfigError> {
            let x: Vec<f32> = x.into_iter().map(|x| x as f32).collect();
            x.try_into()
                .map_err(|_| ConfigError::Official(format!("{n} must have 3 entries")))
        };
        let to_rgb = get(v, "img_conf.to_rgb")
            .ok()
            .and_then(Value::as_bool)
            .unwrap_or(true);
        let d_bound = arr3(v, "backbone_conf.d_bound")?;
        let ctx = usize_at(v, "backbone_conf.output_channels")?;
        let tasks: Vec<TaskConfig> = get(v, "head_conf.tasks")?
            .as_array()
            .ok_or_else(|| ConfigError::Official("head_conf.tasks is not a list".into()))?
            .iter()
            .map(|t| {
                let names = t
                    .get("class_names")
                    .and_then(Value::as_array)
                    .ok_or_else(|| ConfigError::Official("task without class_names".into()))?;
                Ok(TaskConfig {
                    class_names: names
                        .iter()
                        .map(|n| n.as_str().unwrap_or_default().to_string())
                        .collect(),
                })
            })
            .collect::<Result<_, ConfigError>>()?;
        let pcr = f64s(v, "head_conf.bbox_coder.post_center_range")?;
        let post_center_range: [f32; 6] = pcr
            .iter()
            .map(|&x| x as f32)
            .collect::<Vec<_>>()
            .try_into()
            .map_err(|_| ConfigError::Official("post_center_range must have 6 entries".into()))?;
        let vs = f64s(v, "head_conf.bbox_coder.voxel_size")?;
        let pc = f64s(v, "head_conf.bbox_coder.pc_range")?;
        if vs.len() < 2 || pc.len() < 2 {
            return Err(ConfigError::Official(
                "bbox_coder voxel_size/pc_range too short".into(),
            ));
        }
        let head_in = usize_at(v, "head_conf.in_channels")?;
        let mut cfg = ModelConfig {
            model_type: ModelType::Bevheight,
            depth_bins: None,
            fusion: None,
            input: InputConfig {
                height,
                width,
                source_height: usize_at(v, "ida_aug_conf.H")?,
                source_width: usize_at(v, "ida_aug_conf.W")?,
                mean: to3(mean, "img_mean")?,
                std: to3(std, "img_std")?,
                bgr: to_rgb,
                downsample_factor: usize_at(v, "backbone_conf.downsample_factor")?,
            },
            img_backbone: resnet(v, "backbone_conf.img_backbone_conf", true)?,
            img_neck: fpn(v, "backbone_conf.img_neck_conf")?,
            height_net: HeightNetConfig {
                in_channels: usize_at(v, "backbone_conf.height_net_conf.in_channels")?,
                mid_channels: usize_at(v, "backbone_conf.height_net_conf.mid_channels")?,
                context_channels: ctx,
                mlp_input_dim: default_mlp_input(),
                num_blocks: default_num_blocks(),
                aspp_dilations: default_aspp(),
                dcn_groups: default_dcn_groups(),
                dcn_offset_groups: 1,
            },
            bins: HeightBinsConfig {
                min_m: d_bound[0],
                max_m: d_bound[1],
                count: d_bound[2] as usize,
                alpha: 1.5,
            },
            grid: BevGridConfig {
                x: arr3(v, "backbone_conf.x_bound")?,
                y: arr3(v, "backbone_conf.y_bound")?,
                z: arr3(v, "backbone_conf.z_bound")?,
            },
            bev_backbone: resnet(v, "head_conf.bev_backbone_conf", false)?,
            bev_neck: fpn(v, "head_conf.bev_neck_conf")?,
            head: CenterHeadConfig {
                in_channels: head_in,
                share_conv_channels: opt(usize_at(v, "head_conf.share_conv_channel"), 64),
                head_conv: opt(usize_at(v, "head_conf.separate_head.head_conv"), 64),
                final_kernel: opt(usize_at(v, "head_conf.separate_head.final_kernel"), 3),
                heatmap_num_conv: opt(usize_at(v, "head_conf.num_heatmap_convs"), 2),
                common_heads: CommonHeads {
                    reg: head_spec(v, "reg")?,
                    height: head_spec(v, "height")?,
                    dim: head_spec(v, "dim")?,
                    rot: head_spec(v, "rot")?,
                    vel: head_spec(v, "vel")?,
                },
                tasks,
            },
            decode: DecodeConfig {
                max_num: usize_at(v, "head_conf.bbox_coder.max_num")?,
                score_threshold: f64_at(v, "head_conf.bbox_coder.score_threshold")? as f32,
                post_center_range,
                out_size_factor: usize_at(v, "head_conf.bbox_coder.out_size_factor")?,
                voxel_size: [vs[0] as f32, vs[1] as f32],
                pc_range: [pc[0] as f32, pc[1] as f32],
                min_radius: f64s(v, "head_conf.test_cfg.min_radius")?
                    .into_iter()
                    .map(|x| x as f32)
                    .collect(),
                post_max_size: usize_at(v, "head_conf.test_cfg.post_max_size")?,
            },
        };
        // [BHP] configs carry `model_type` (0 BEVDepth, 1 BEVHeight, 2 BEVHeight++), and then
        // `d_bound` is the depth range and `h_bound` the (uniform) height bins.
        let model_type = get(v, "backbone_conf.model_type")
            .or_else(|_| get(v, "model_type"))
            .ok()
            .and_then(Value::as_u64);
        if let Some(t) = model_type {
            cfg.model_type = match t {
                0 => ModelType::Bevdepth,
                1 => ModelType::Bevheight,
                2 => ModelType::BevheightPlus,
                other => {
                    return Err(ConfigError::Official(format!(
                        "model_type {other}: expected 0 (BEVDepth), 1 (BEVHeight) or 2 (BEVHeight++)"
                    )));
                }
            };
            if t != 1 {
                cfg.depth_bins = Some(DepthBinsConfig {
                    min_m: d_bound[0],
                    max_m: d_bound[1],
                    step_m: d_bound[2],
                });
                if let Ok(h) = arr3(v, "backbone_conf.h_bound") {
                    cfg.bins = HeightBinsConfig {
                        min_m: h[0],
                        max_m: h[1],
                        count: h[2] as usize,
                        alpha: 1.0,
                    };
                }
            } else if let Ok(h) = arr3(v, "backbone_conf.h_bound") {
                cfg.bins = HeightBinsConfig {
                    min_m: h[0],
                    max_m: h[1],
                    count: h[2] as usize,
                    alpha: 1.0,
                };
            }
            if t == 2 {
                cfg.fusion = Some(crate::model::dh_fusion::DhFusionConfig {
                    channels: cfg.lifted_channels(),
                    heads: 8,
                    points: 4,
                    layers: 3,
                    ffn_channels: 256,
                    query: crate::model::dh_fusion::FusionQuery::Roadside,
                });
            }
        }
        cfg.validate()?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOLDEN_META: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/official_bevheight/bevheight_meta.json"
    );
    const SMALL_PRESET: &str = include_str!(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/models/bevheight_golden_small.yaml"
    ));
    const R50_PRESET: &str = include_str!(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/models/bevheight_r50_dair_102_128x128.yaml"
    ));

    #[test]
    fn official_golden_config_matches_small_preset() {
        let Ok(text) = std::fs::read_to_string(GOLDEN_META) else {
            panic!("golden meta not found at {GOLDEN_META}");
        };
        let meta: serde_json::Value = serde_json::from_str(&text).expect("meta JSON");
        let official = ModelConfig::from_official(&meta["config"]).expect("official config");
        let preset = ModelConfig::from_yaml(SMALL_PRESET).expect("preset");
        assert_eq!(official, preset);
        assert_eq!(official.feature_size(), (18, 32));
        assert_eq!(
            (official.grid.nx(), official.grid.ny(), official.grid.nz()),
            (128, 128, 1)
        );
    }

    #[test]
    fn r50_preset_validates_with_official_shapes() {
        let cfg = ModelConfig::from_yaml(R50_PRESET).expect("preset");
        assert_eq!(
            cfg.img_backbone.stage_channels(),
            vec![256, 512, 1024, 2048]
        );
        assert_eq!(cfg.feature_size(), (54, 96));
        assert_eq!(cfg.bev_backbone.stage_channels(), vec![160, 320, 640]);
        assert_eq!(cfg.head.num_classes(), vec![1, 2, 2, 1, 2, 2]);
    }

    #[test]
    fn grid_cells_follow_the_official_truncation_like_the_lift_tables() {
        // 0.3 / 0.1 = 2.9999999999999996: the official LongTensor gives 2 cells.
        let grid = BevGridConfig {
            x: [0.0, 0.3, 0.1],
            y: [-51.2, 51.2, 0.8],
            z: [-5.0, 3.0, 8.0],
        };
        assert_eq!((grid.nx(), grid.ny(), grid.nz()), (2, 128, 1));
        assert_eq!(crate::geometry::Axis::new(0.0, 0.3, 0.1).cells(), grid.nx());
        for (name, text) in PRESETS {
            let cfg = ModelConfig::from_yaml(text).unwrap_or_else(|e| panic!("{name}: {e}"));
            let geo = cfg.geometry_config().grid;
            assert_eq!(
                (cfg.grid.nx(), cfg.grid.ny()),
                (geo.x.cells(), geo.y.cells()),
                "{name}"
            );
        }
    }

    #[test]
    fn every_shipped_preset_parses_and_round_trips() {
        for (name, text) in PRESETS {
            let cfg = ModelConfig::from_yaml(text).unwrap_or_else(|e| panic!("{name}: {e}"));
            let again = ModelConfig::from_yaml(&cfg.to_yaml().expect("yaml")).expect("reparse");
            assert_eq!(cfg, again, "{name}");
        }
        let r101 = ModelConfig::r101_dair_v2x_102();
        assert_eq!((r101.grid.nx(), r101.grid.ny()), (256, 256));
        assert_eq!(r101.img_backbone.arch().map(|a| a.1[2]), Some(23));
        assert_eq!(ModelConfig::r50_dair_v2x_102().grid.nx(), 128);
        assert!(ModelConfig::preset("nope").is_none());
    }

    /// The dotted paths of every leaf where two configurations differ (field by field over the
    /// parsed [`ModelConfig`]s, via their serialised form).
    fn differing_fields(a: &ModelConfig, b: &ModelConfig) -> Vec<String> {
        fn walk(path: &str, a: &serde_yaml::Value, b: &serde_yaml::Value, out: &mut Vec<String>) {
            use serde_yaml::Value;
            match (a, b) {
                (Value::Mapping(ma), Value::Mapping(mb)) => {
                    let keys: Vec<&Value> = ma.keys().chain(mb.keys()).collect();
                    let mut seen = Vec::new();
                    for k in keys {
                        if seen.contains(&k) {
                            continue;
                        }
                        seen.push(k);
                        let name = k.as_str().unwrap_or("?");
                        let p = if path.is_empty() {
                            name.to_string()
                        } else {
                            format!("{path}.{name}")
                        };
                        match (ma.get(k), mb.get(k)) {
                            (Some(x), Some(y)) => walk(&p, x, y, out),
                            _ => out.push(p),
                        }
                    }
                }
                _ if a != b => out.push(path.to_string()),
                _ => {}
            }
        }
        let va = serde_yaml::to_value(a).expect("serialise");
        let vb = serde_yaml::to_value(b).expect("serialise");
        let mut out = Vec::new();
        walk("", &va, &vb, &mut out);
        out.sort();
        out
    }

    fn assert_bins(values: &[f64], n: usize, first: f64, mid: f64, last: f64, name: &str) {
        assert_eq!(values.len(), n, "{name}: bin count");
        for (what, got, want) in [
            ("first", values[0], first),
            ("middle", values[n / 2], mid),
            ("last", values[n - 1], last),
        ] {
            assert!(
                (got - want).abs() < 1e-4,
                "{name}: {what} bin {got} ≠ {want}"
            );
        }
    }

    #[test]
    fn synthetic_presets_share_every_weight_shape() {
        // The 320, 640 and 1280 presets fine-tune from each other's weights, and the 0.6 m one
        // from the 640 weights: they may differ only in the input size or the BEV grid.
        let get = |n: &str| ModelConfig::preset(n).unwrap_or_else(|| panic!("preset {n}"));
        let p640 = get("bevheight_synth_tiny_640");
        for other in ["bevheight_synth_tiny", "bevheight_synth_tiny_1280"] {
            assert_eq!(
                differing_fields(&p640, &get(other)),
                ["input.height", "input.width"],
                "{other}"
            );
        }
        assert_eq!(
            differing_fields(&p640, &get("bevheight_synth_tiny_640_fine")),
            ["decode.voxel_size", "grid.x", "grid.y"]
        );
        let p1280 = get("bevheight_synth_tiny_1280");
        assert_eq!((p1280.input.width, p1280.input.height), (1280, 704));
    }

    #[test]
    fn rope3d_presets_differ_from_dair_only_where_the_spec_says() {
        let get = |n: &str| ModelConfig::preset(n).unwrap_or_else(|| panic!("preset {n}"));
        let dair50 = get("bevheight_r50_dair_102_128x128");
        let rope50 = get("bevheight_r50_rope3d_102_128x128");
        let rope50_140 = get("bevheight_r50_rope3d_140_176x176");
        let dair_plus = get("bevheight_plus_r101_dair_102_256x256");
        let rope_plus = get("bevheight_plus_r101_rope3d_102_256x256");

        // Spec §1.1: the Rope3D configs are the DAIR ones with d_bound [-1.5, 3.0, 180] (the
        // class filter, pkl names and epochs are not model fields). Alpha stays 1.5.
        assert_eq!(
            differing_fields(&dair50, &rope50),
            ["bins.count", "bins.max_m", "bins.min_m"]
        );
        // The 140 m config (spec §1.1 table + the official coder ranges): grid and coder only.
        assert_eq!(
            differing_fields(&rope50, &rope50_140),
            [
                "decode.pc_range",
                "decode.post_center_range",
                "grid.x",
                "grid.y"
            ]
        );
        assert_eq!((rope50_140.grid.nx(), rope50_140.grid.ny()), (176, 176));
        assert_eq!(rope50_140.grid.x, [0.0, 140.8, 0.8]);
        assert_eq!(rope50_140.grid.y, [-70.4, 70.4, 0.8]);
        assert_eq!((rope50.grid.nx(), rope50.grid.ny()), (128, 128));
        // BEVHeight++ Rope3D (spec §1.6): h_bound [-1.5, 3.0, 80]; the count is unchanged.
        assert_eq!(
            differing_fields(&dair_plus, &rope_plus),
            ["bins.max_m", "bins.min_m"]
        );
        assert_eq!(rope_plus.lift_bins(), vec![202, 80]);
        assert_eq!(rope_plus.head.tasks, dair_plus.head.tasks);

        // Bin values. [BH]: h_i = -1.5 + 4.5·(i/180)^1.5 → -1.5, 0.090990 (i = 90), 2.9626.
        assert_bins(
            &rope50.height_spec().values(),
            180,
            -1.5,
            -1.5 + 4.5 * 0.5f64.powf(1.5),
            2.962557,
            "bevheight rope3d",
        );
        assert_eq!(rope50.height_spec(), rope50_140.height_spec());
        // [BHP]: h_i = -1.5 + 4.5·i/80 = -1.5 + 0.05625·i → -1.5, 0.75 (i = 40), 2.94375.
        assert_bins(
            &rope_plus.height_spec().values(),
            80,
            -1.5,
            0.75,
            2.94375,
            "bevheight++ rope3d",
        );
        // The DAIR sibling keeps the spec's DAIR bins: -2.0, -1.29289 (i = 45), -0.03324.
        assert_bins(
            &dair50.height_spec().values(),
            90,
            -2.0,
            -1.29289,
            -0.03324,
            "bevheight dair",
        );
    }

    #[test]
    fn geometry_config_of_r50_is_the_official_dair_geometry() {
        let geo = ModelConfig::r50_dair_v2x_102().geometry_config();
        assert_eq!(geo, crate::geometry::GeometryConfig::dair_r50_102());
    }

    #[test]
    fn validate_rejects_sizes_the_necks_cannot_align() {
        let mut cfg = ModelConfig::from_yaml(R50_PRESET).expect("preset");
        assert_eq!(cfg.img_backbone.max_output_stride(), 32);
        assert_eq!(cfg.bev_backbone.max_output_stride(), 8);
        cfg.input.height = 432; // divisible by 16 but not 32: layer4 would be 14 rows, not 13.5
        let err = cfg.validate().expect_err("432 rows").to_string();
        assert!(
            err.contains("432x1536") && err.contains("multiples of 32"),
            "{err}"
        );
        cfg.input.height = 448;
        cfg.validate().expect("448 rows align");
        cfg.grid.x[1] = 100.0; // 125 columns
        let err = cfg.validate().expect_err("125 columns").to_string();
        assert!(
            err.contains("grid") && err.contains("multiples of 8"),
            "{err}"
        );
    }

    #[test]
    fn validate_rejects_channel_mismatch() {
        let mut cfg = ModelConfig::from_yaml(R50_PRESET).expect("preset");
        cfg.img_neck.in_channels[0] = 64;
        assert!(matches!(cfg.validate(), Err(ConfigError::Inconsistent(_))));
    }
}
