//! BEVHeight `HeightNet`: per-pixel height-bin logits and context features.
//!
//! Yang et al., "BEVHeight: A Robust Framework for Vision-based Roadside 3D Object Detection",
//! CVPR 2023 (arXiv:2303.08498); structure of `layers/backbones/lss_fpn.py::HeightNet`
//! (ADLab-AutoDrive/BEVHeight @ dfc9cba):
//!
//! ```text
//! x   = relu(bn(reduce_conv(feats)))                       reduce conv 3×3 with bias
//! m   = bn1d(mlp_input)                                    27 camera values
//! ctx = context_conv(x · σ(se_c(mlp_c(m))))                1×1 → context channels
//! h   = x · σ(se_h(mlp_h(m)))
//! h   = dcn(aspp(block3(block2(block1(h)))))               DCNv1, 4 weight groups
//! logits = height_layer(h)                                 1×1 → D bins
//! ```
//! Keys mirror the state dict; `reduce_conv.{0,1}`, `height_conv.{i}` and
//! `global_avg_pool.{1,2}` are remapped (see [`crate::model::weights`]).

use burn::module::{Module, Param};
use burn::nn::conv::Conv2d;
use burn::nn::{BatchNorm, Linear, LinearConfig};
use burn::tensor::activation::{relu, sigmoid};
use burn::tensor::module::{adaptive_avg_pool2d, deform_conv2d};
use burn::tensor::ops::DeformConvOptions;
use burn::tensor::{Device, Tensor};

use super::config::{BlockKind, HeightNetConfig};
use super::deform_conv::deform_conv2d_sampled;
use super::layers::{BN_EPS, ConvBn, ConvSpec, batch_norm};
use super::resnet::ResBlock;

/// Two-layer perceptron `fc2(relu(fc1(x)))` (dropouts are 0 in BEVHeight).
#[derive(Module, Debug)]
pub struct Mlp {
    /// First linear layer.
    pub fc1: Linear,
    /// Second linear layer.
    pub fc2: Linear,
}

impl Mlp {
    fn new(d_in: usize, hidden: usize, d_out: usize, device: &Device) -> Self {
        Self {
            fc1: LinearConfig::new(d_in, hidden).init(device),
            fc2: LinearConfig::new(hidden, d_out).init(device),
        }
    }

    /// # Shapes
    /// - `x`: `[batch, d_in]` → `[batch, d_out]`
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.fc2.forward(relu(self.fc1.forward(x)))
    }
}

/// Squeeze-excitation gate driven by an external vector:
/// `x · σ(conv_expand(relu(conv_reduce(x_se))))`.
#[derive(Module, Debug)]
pub struct SeLayer {
    /// 1×1 conv with bias.
    pub conv_reduce: Conv2d,
    /// 1×1 conv with bias.
    pub conv_expand: Conv2d,
}

impl SeLayer {
    fn new(channels: usize, device: &Device) -> Self {
        Self {
            conv_reduce: ConvSpec::same(channels, channels, 1, true).init(device),
            conv_expand: ConvSpec::same(channels, channels, 1, true).init(device),
        }
    }

    /// # Shapes
    /// - `x`: `[batch, c, h, w]`, `x_se`: `[batch, c]` → `[batch, c, h, w]`
    pub fn forward(&self, x: Tensor<4>, x_se: Tensor<2>) -> Tensor<4> {
        let [b, c, h, w] = x.dims();
        let s = x_se.reshape([b, c, 1, 1]);
        let gate = sigmoid(self.conv_expand.forward(relu(self.conv_reduce.forward(s))));
        x * gate.expand([b, c, h, w])
    }
}

/// One ASPP branch: dilated conv (no bias), BN, ReLU.
#[derive(Module, Debug)]
pub struct AsppBranch {
    /// 1×1 (dilation 1) or dilated 3×3 conv.
    pub atrous_conv: Conv2d,
    /// Batch norm.
    pub bn: BatchNorm,
}

impl AsppBranch {
    fn new(channels: usize, mid: usize, dilation: usize, device: &Device) -> Self {
        let kernel = if dilation == 1 { 1 } else { 3 };
        Self {
            atrous_conv: ConvSpec::same(channels, mid, kernel, false)
                .dilated(dilation)
                .init(device),
            bn: batch_norm(mid, BN_EPS, device),
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        relu(self.bn.forward(self.atrous_conv.forward(x)))
    }
}

/// Atrous spatial pyramid pooling: four dilated branches plus a global-average branch
/// (broadcast back to the map), concatenated and fused by a 1×1 conv + BN + ReLU.
#[derive(Module, Debug)]
pub struct Aspp {
    /// Branch with dilation `aspp_dilations[0]` (1×1).
    pub aspp1: AsppBranch,
    /// Branch with dilation `aspp_dilations[1]`.
    pub aspp2: AsppBranch,
    /// Branch with dilation `aspp_dilations[2]`.
    pub aspp3: AsppBranch,
    /// Branch with dilation `aspp_dilations[3]`.
    pub aspp4: AsppBranch,
    /// Global branch: adaptive-avg-pool to 1×1, then 1×1 conv (no bias) + BN + ReLU.
    pub global_avg_pool: ConvBn,
    /// Fusion conv 1×1 over `5·mid` channels, no bias.
    pub conv1: Conv2d,
    /// Fusion BN.
    pub bn1: BatchNorm,
}

impl Aspp {
    fn new(channels: usize, mid: usize, dilations: [usize; 4], device: &Device) -> Self {
        Self {
            aspp1: AsppBranch::new(channels, mid, dilations[0], device),
            aspp2: AsppBranch::new(channels, mid, dilations[1], device),
            aspp3: AsppBranch::new(channels, mid, dilations[2], device),
            aspp4: AsppBranch::new(channels, mid, dilations[3], device),
            global_avg_pool: ConvBn::new(ConvSpec::same(channels, mid, 1, false), device),
            conv1: ConvSpec::same(5 * mid, channels, 1, false).init(device),
            bn1: batch_norm(channels, BN_EPS, device),
        }
    }

    /// # Shapes
    /// - `x`: `[batch, c, h, w]` → `[batch, c, h, w]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let [b, _, h, w] = x.dims();
        let pooled = adaptive_avg_pool2d(x.clone(), [1, 1]); // [b, c, 1, 1]
        let global = self.global_avg_pool.forward_relu(pooled);
        let mid = global.dims()[1];
        // bilinear, align_corners=True from 1×1 is a broadcast
        let global = global.expand([b, mid, h, w]);
        let cat = Tensor::cat(
            vec![
                self.aspp1.forward(x.clone()),
                self.aspp2.forward(x.clone()),
                self.aspp3.forward(x.clone()),
                self.aspp4.forward(x),
                global,
            ],
            1,
        ); // [b, 5·mid, h, w]
        relu(self.bn1.forward(self.conv1.forward(cat)))
    }
}

/// mmcv `DeformConv2dPack` (DCNv1): a 3×3 conv predicts the offsets
/// `[dy0, dx0, …, dy8, dx8]` per offset group, then a grouped deformable 3×3 conv, no bias.
#[derive(Module, Debug)]
pub struct Dcn {
    /// Deformable conv weight `[out, in / groups, 3, 3]`.
    pub weight: Param<Tensor<4>>,
    /// Offset conv 3×3, padding 1, with bias: `in → 2·offset_groups·9`.
    pub conv_offset: Conv2d,
    /// Weight groups.
    #[module(skip)]
    pub groups: usize,
    /// Offset groups.
    #[module(skip)]
    pub offset_groups: usize,
}

impl Dcn {
    fn new(channels: usize, groups: usize, offset_groups: usize, device: &Device) -> Self {
        Self {
            weight: Param::from_tensor(Tensor::zeros([channels, channels / groups, 3, 3], device)),
            conv_offset: ConvSpec::same(channels, 2 * offset_groups * 9, 3, true).init(device),
            groups,
            offset_groups,
        }
    }

    /// The predicted offsets.
    ///
    /// # Shapes
    /// - `x`: `[batch, c, h, w]` → `[batch, 18·offset_groups, h, w]`
    pub fn offset(&self, x: Tensor<4>) -> Tensor<4> {
        self.conv_offset.forward(x)
    }

    /// Deformable conv with given offsets (torchvision / mmcv layout, (dy, dx) pairs).
    ///
    /// On an autodiff device this is [`deform_conv2d_sampled`], whose backward is much
    /// cheaper than burn-flex's; otherwise burn's `deform_conv2d`. Both compute the same
    /// forward (`model::deform_conv` tests).
    ///
    /// # Shapes
    /// - `x`: `[batch, c, h, w]`, `offset`: `[batch, 18·offset_groups, h, w]` → `[batch, c, h, w]`
    pub fn forward_with_offset(&self, x: Tensor<4>, offset: Tensor<4>) -> Tensor<4> {
        let options =
            DeformConvOptions::new([1, 1], [1, 1], [1, 1], self.groups, self.offset_groups);
        if x.device().is_autodiff() {
            deform_conv2d_sampled(x, offset, self.weight.val(), &options)
        } else {
            deform_conv2d(x, offset, self.weight.val(), None, None, options)
        }
    }
}

/// Intermediate and final tensors of one HeightNet pass.
#[derive(Debug, Clone)]
pub struct HeightNetOutput {
    /// After reduce conv + BN + ReLU, `[batch, mid, fH, fW]`.
    pub reduce: Tensor<4>,
    /// DCN input (ASPP output), `[batch, mid, fH, fW]`.
    pub dcn_in: Tensor<4>,
    /// DCN offsets, `[batch, 18, fH, fW]`.
    pub dcn_offset: Tensor<4>,
    /// DCN output, `[batch, mid, fH, fW]`.
    pub dcn_out: Tensor<4>,
    /// Height-bin logits, `[batch, D, fH, fW]`.
    pub height_logits: Tensor<4>,
    /// Context features, `[batch, C, fH, fW]`.
    pub context: Tensor<4>,
}

/// The BEVHeight height network.
#[derive(Module, Debug)]
pub struct HeightNet {
    /// Reduce conv 3×3 (with bias) + BN (+ ReLU).
    pub reduce_conv: ConvBn,
    /// BatchNorm1d over the camera-aware MLP input.
    pub bn: BatchNorm,
    /// Context MLP.
    pub context_mlp: Mlp,
    /// Context SE gate.
    pub context_se: SeLayer,
    /// Context 1×1 conv with bias.
    pub context_conv: Conv2d,
    /// Height MLP.
    pub height_mlp: Mlp,
    /// Height SE gate.
    pub height_se: SeLayer,
    /// BasicBlocks of `height_conv` (official indices `0..num_blocks`).
    pub blocks: Vec<ResBlock>,
    /// ASPP of `height_conv` (official index `num_blocks`).
    pub aspp: Aspp,
    /// DCN of `height_conv` (official index `num_blocks + 1`).
    pub dcn: Dcn,
    /// Height logits 1×1 conv with bias.
    pub height_layer: Conv2d,
}

impl HeightNet {
    /// Builds the network for `num_bins` height bins.
    pub fn new(cfg: &HeightNetConfig, num_bins: usize, device: &Device) -> Self {
        let mid = cfg.mid_channels;
        Self {
            reduce_conv: ConvBn::new(ConvSpec::same(cfg.in_channels, mid, 3, true), device),
            bn: batch_norm(cfg.mlp_input_dim, BN_EPS, device),
            context_mlp: Mlp::new(cfg.mlp_input_dim, mid, mid, device),
            context_se: SeLayer::new(mid, device),
            context_conv: ConvSpec::same(mid, cfg.context_channels, 1, true).init(device),
            height_mlp: Mlp::new(cfg.mlp_input_dim, mid, mid, device),
            height_se: SeLayer::new(mid, device),
            blocks: (0..cfg.num_blocks)
                .map(|_| ResBlock::new(BlockKind::Basic, mid, mid, 1, 1, device))
                .collect(),
            aspp: Aspp::new(mid, mid, cfg.aspp_dilations, device),
            dcn: Dcn::new(mid, cfg.dcn_groups, cfg.dcn_offset_groups, device),
            height_layer: ConvSpec::same(mid, num_bins, 1, true).init(device),
        }
    }

    /// # Shapes
    /// - `feats`: `[batch, in_channels, fH, fW]`
    /// - `mlp_input`: `[batch, 27]` raw camera values (BN is applied here)
    /// - output: see [`HeightNetOutput`]
    pub fn forward(&self, feats: Tensor<4>, mlp_input: Tensor<2>) -> HeightNetOutput {
        let x = self.reduce_conv.forward_relu(feats); // [batch, mid, fH, fW]
        self.forward_reduced(x, mlp_input)
    }

    /// The pass after the reduce conv (for parity checks from a reference reduce output).
    ///
    /// # Shapes
    /// - `x`: `[batch, mid, fH, fW]` reduce-conv output
    /// - `mlp_input`: `[batch, 27]`
    pub fn forward_reduced(&self, x: Tensor<4>, mlp_input: Tensor<2>) -> HeightNetOutput {
        let m = self.bn.forward(mlp_input); // [batch, 27]
        let context = self.context_conv.forward(
            self.context_se
                .forward(x.clone(), self.context_mlp.forward(m.clone())),
        );
        let h = self
            .height_se
            .forward(x.clone(), self.height_mlp.forward(m));
        let h = self.blocks.iter().fold(h, |h, block| block.forward(h));
        let dcn_in = self.aspp.forward(h);
        let dcn_offset = self.dcn.offset(dcn_in.clone());
        let dcn_out = self
            .dcn
            .forward_with_offset(dcn_in.clone(), dcn_offset.clone());
        let height_logits = self.height_layer.forward(dcn_out.clone());
        HeightNetOutput {
            reduce: x,
            dcn_in,
            dcn_offset,
            dcn_out,
            height_logits,
            context,
        }
    }
}
