//! mmdet `ResNet` ("pytorch" style: the stride sits on the 3×3 conv), BasicBlock and Bottleneck.
//!
//! He et al., "Deep Residual Learning for Image Recognition", CVPR 2016 (arXiv:1512.03385);
//! structure of `mmdet/models/backbones/resnet.py`. Keys mirror the state dict
//! (`conv1`, `bn1`, `layer{1..4}.{i}.conv{1,2,3}`, `.bn{1,2,3}`); the only remap is
//! `downsample.{0,1}` → `downsample.{conv,bn}` (see [`crate::model::weights`]).

use burn::module::Module;
use burn::nn::conv::Conv2d;
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{BatchNorm, PaddingConfig2d};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};

use super::config::{BlockKind, ResNetConfig};
use super::layers::{BN_EPS, ConvBn, ConvSpec, batch_norm};

/// One residual block: BasicBlock (`conv3 = None`) or Bottleneck.
///
/// `y = relu(F(x) + shortcut(x))` where `F` is conv-BN-ReLU-conv-BN (Basic) or
/// conv1×1-BN-ReLU-conv3×3-BN-ReLU-conv1×1-BN (Bottleneck), and `shortcut` is the identity or a
/// strided 1×1 conv + BN.
#[derive(Module, Debug)]
pub struct ResBlock {
    /// First conv (3×3 strided for Basic, 1×1 for Bottleneck).
    pub conv1: Conv2d,
    /// BN after `conv1`.
    pub bn1: BatchNorm,
    /// Second conv (3×3; strided for Bottleneck).
    pub conv2: Conv2d,
    /// BN after `conv2`.
    pub bn2: BatchNorm,
    /// Third conv (1×1 expansion), Bottleneck only.
    pub conv3: Option<Conv2d>,
    /// BN after `conv3`, Bottleneck only.
    pub bn3: Option<BatchNorm>,
    /// Projection shortcut when the shape changes.
    pub downsample: Option<ConvBn>,
}

impl ResBlock {
    /// Builds a block taking `in_ch` to `planes · expansion` channels.
    pub fn new(
        kind: BlockKind,
        in_ch: usize,
        planes: usize,
        stride: usize,
        dilation: usize,
        device: &Device,
    ) -> Self {
        let (out_ch, conv1, conv2, conv3) = match kind {
            BlockKind::Basic => (
                planes,
                ConvSpec::same(in_ch, planes, 3, false)
                    .stride(stride)
                    .dilated(dilation),
                ConvSpec::same(planes, planes, 3, false),
                None,
            ),
            BlockKind::Bottleneck => (
                planes * 4,
                ConvSpec::same(in_ch, planes, 1, false),
                ConvSpec::same(planes, planes, 3, false)
                    .stride(stride)
                    .dilated(dilation),
                Some(ConvSpec::same(planes, planes * 4, 1, false)),
            ),
        };
        let downsample = (stride != 1 || in_ch != out_ch).then(|| {
            ConvBn::new(
                ConvSpec::same(in_ch, out_ch, 1, false).stride(stride),
                device,
            )
        });
        Self {
            conv1: conv1.init(device),
            bn1: batch_norm(conv1.out_ch, BN_EPS, device),
            conv2: conv2.init(device),
            bn2: batch_norm(conv2.out_ch, BN_EPS, device),
            conv3: conv3.map(|c| c.init(device)),
            bn3: conv3.map(|c| batch_norm(c.out_ch, BN_EPS, device)),
            downsample,
        }
    }

    /// # Shapes
    /// - `x`: `[batch, in_ch, h, w]`
    /// - output: `[batch, out_ch, h / stride, w / stride]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let identity = match &self.downsample {
            Some(ds) => ds.forward(x.clone()),
            None => x.clone(),
        };
        let out = relu(self.bn1.forward(self.conv1.forward(x)));
        let mut out = self.bn2.forward(self.conv2.forward(out));
        if let (Some(conv3), Some(bn3)) = (&self.conv3, &self.bn3) {
            out = bn3.forward(conv3.forward(relu(out)));
        }
        relu(out + identity)
    }
}

/// mmdet ResNet: stem (7×7/2 conv, BN, ReLU, optional 3×3/2 max-pool) and up to 4 stages.
#[derive(Module, Debug)]
pub struct ResNet {
    /// Stem conv 7×7, stride 2, padding 3, no bias.
    pub conv1: Conv2d,
    /// Stem BN.
    pub bn1: BatchNorm,
    /// Stem max-pool (3×3, stride 2, padding 1), absent in the BEV trunk.
    pub maxpool: Option<MaxPool2d>,
    /// Stage 0 blocks.
    pub layer1: Vec<ResBlock>,
    /// Stage 1 blocks (empty when `num_stages < 2`).
    pub layer2: Vec<ResBlock>,
    /// Stage 2 blocks (empty when `num_stages < 3`).
    pub layer3: Vec<ResBlock>,
    /// Stage 3 blocks (empty when `num_stages < 4`).
    pub layer4: Vec<ResBlock>,
    /// Stages whose outputs [`forward`](Self::forward) returns.
    #[module(skip)]
    pub out_indices: Vec<usize>,
}

impl ResNet {
    /// Builds the network for a validated config.
    ///
    /// # Panics
    /// If the depth is unsupported (see [`ResNetConfig::arch`]).
    pub fn new(cfg: &ResNetConfig, device: &Device) -> Self {
        let (kind, blocks) = cfg.arch().expect("invariant: ResNet depth validated");
        let stem = cfg.stem_width();
        let conv1 = ConvSpec::same(cfg.in_channels, stem, 7, false)
            .stride(2)
            .init(device);
        let bn1 = batch_norm(stem, BN_EPS, device);
        let maxpool = cfg.maxpool.then(|| {
            MaxPool2dConfig::new([3, 3])
                .with_strides([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init()
        });
        let mut in_ch = stem;
        let mut stages: Vec<Vec<ResBlock>> = Vec::new();
        let channels = cfg.stage_channels();
        for (i, &out_ch) in channels.iter().enumerate() {
            let planes = cfg.base_channels << i;
            let stage = (0..blocks[i])
                .map(|b| {
                    let stride = if b == 0 { cfg.strides[i] } else { 1 };
                    let inp = if b == 0 { in_ch } else { out_ch };
                    ResBlock::new(kind, inp, planes, stride, cfg.dilations[i], device)
                })
                .collect();
            stages.push(stage);
            in_ch = out_ch;
        }
        stages.resize_with(4, Vec::new);
        let mut it = stages.into_iter();
        let mut next = || it.next().unwrap_or_default();
        Self {
            conv1,
            bn1,
            maxpool,
            layer1: next(),
            layer2: next(),
            layer3: next(),
            layer4: next(),
            out_indices: cfg.out_indices.clone(),
        }
    }

    /// The stem: conv1, BN, ReLU and the max-pool (if any); the input of `layer1`.
    ///
    /// # Shapes
    /// - `x`: `[batch, in_channels, h, w]`
    /// - output: `[batch, stem_width, h / s, w / s]`, `s` = 2, or 4 with the max-pool
    pub fn stem(&self, x: Tensor<4>) -> Tensor<4> {
        let x = relu(self.bn1.forward(self.conv1.forward(x)));
        match &self.maxpool {
            Some(pool) => pool.forward(x),
            None => x,
        }
    }

    /// Runs the stem and the stages and returns the outputs of `out_indices`, in order.
    ///
    /// # Shapes
    /// - `x`: `[batch, in_channels, h, w]`
    /// - output `k`: `[batch, stage_channels[i], h / s_i, w / s_i]` for `i = out_indices[k]`,
    ///   with `s_i` = 2 (stem) · 2 (maxpool, if any) · Π strides[..=i]
    pub fn forward(&self, x: Tensor<4>) -> Vec<Tensor<4>> {
        let mut x = self.stem(x);
        let mut outs = Vec::with_capacity(self.out_indices.len());
        for (i, stage) in [&self.layer1, &self.layer2, &self.layer3, &self.layer4]
            .into_iter()
            .enumerate()
        {
            if stage.is_empty() {
                break;
            }
            x = stage.iter().fold(x, |x, block| block.forward(x));
            if self.out_indices.contains(&i) {
                outs.push(x.clone());
            }
        }
        outs
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny(depth: usize, maxpool: bool) -> ResNetConfig {
        ResNetConfig {
            base_channels: 4,
            maxpool,
            ..ResNetConfig::mmdet(depth)
        }
    }

    #[test]
    fn bottleneck_resnet_stage_shapes() {
        let device = Device::flex();
        let cfg = tiny(50, true);
        let net = ResNet::new(&cfg, &device);
        assert_eq!(net.layer3.len(), 6);
        assert!(net.layer1[0].conv3.is_some() && net.layer1[0].downsample.is_some());
        let outs = net.forward(Tensor::ones([1, 3, 64, 96], &device));
        let dims: Vec<[usize; 4]> = outs.iter().map(|t| t.dims()).collect();
        assert_eq!(
            dims,
            vec![
                [1, 16, 16, 24],
                [1, 32, 8, 12],
                [1, 64, 4, 6],
                [1, 128, 2, 3]
            ]
        );
        assert_eq!(cfg.stage_channels(), vec![16, 32, 64, 128]);
    }

    #[test]
    fn basic_trunk_without_maxpool_keeps_stem_stride() {
        let device = Device::flex();
        let cfg = ResNetConfig {
            in_channels: 5,
            num_stages: 3,
            strides: vec![1, 2, 2],
            dilations: vec![1, 1, 1],
            out_indices: vec![0, 1, 2],
            ..tiny(18, false)
        };
        let net = ResNet::new(&cfg, &device);
        assert!(net.layer4.is_empty() && net.layer1[0].downsample.is_none());
        let outs = net.forward(Tensor::ones([2, 5, 32, 32], &device));
        let dims: Vec<[usize; 4]> = outs.iter().map(|t| t.dims()).collect();
        assert_eq!(dims, vec![[2, 4, 16, 16], [2, 8, 8, 8], [2, 16, 4, 4]]);
    }

    /// Naive NCHW conv (batch 1, no groups, no bias), for an independent reference. The
    /// stride `s` is the spec's, not read from the module, so a misplaced stride fails.
    fn conv_ref(
        x: &[f32],
        c_in: usize,
        h: usize,
        w: usize,
        conv: &Conv2d,
        s: usize,
    ) -> (Vec<f32>, usize, usize) {
        let [c_out, _, k, _] = conv.weight.dims();
        let wt = conv
            .weight
            .val()
            .into_data()
            .try_into_vec::<f32>()
            .expect("f32");
        let p = k / 2;
        let (ho, wo) = ((h + 2 * p - k) / s + 1, (w + 2 * p - k) / s + 1);
        let mut y = vec![0.0; c_out * ho * wo];
        for o in 0..c_out {
            for i in 0..ho {
                for j in 0..wo {
                    let mut acc = 0.0;
                    for c in 0..c_in {
                        for a in 0..k {
                            for b in 0..k {
                                let (r, q) = (
                                    (i * s + a) as isize - p as isize,
                                    (j * s + b) as isize - p as isize,
                                );
                                if r >= 0 && q >= 0 && (r as usize) < h && (q as usize) < w {
                                    acc += wt[((o * c_in + c) * k + a) * k + b]
                                        * x[(c * h + r as usize) * w + q as usize];
                                }
                            }
                        }
                    }
                    y[(o * ho + i) * wo + j] = acc;
                }
            }
        }
        (y, ho, wo)
    }

    /// Default-initialised BN in inference: x / sqrt(1 + eps).
    fn bn_ref(x: Vec<f32>, relu: bool) -> Vec<f32> {
        let scale = 1.0 / (1.0f32 + BN_EPS as f32).sqrt();
        x.into_iter()
            .map(|v| {
                if relu {
                    (v * scale).max(0.0)
                } else {
                    v * scale
                }
            })
            .collect()
    }

    /// A Bottleneck block against a hand-written mmdet "pytorch"-style reference: 1×1 → 3×3
    /// (strided) → 1×1 expansion, BN after each, ReLU between, projection shortcut, ReLU.
    #[test]
    fn bottleneck_matches_naive_reference() {
        let device = Device::flex();
        let (c_in, planes, h, w) = (3, 2, 7, 6);
        let block = ResBlock::new(BlockKind::Bottleneck, c_in, planes, 2, 1, &device);
        let x: Vec<f32> = (0..c_in * h * w)
            .map(|i| ((i * 37 % 11) as f32 - 5.0) / 4.0)
            .collect();
        let got = block
            .forward(Tensor::from_data(
                burn::tensor::TensorData::new(x.clone(), [1, c_in, h, w]),
                &device,
            ))
            .into_data()
            .try_into_vec::<f32>()
            .expect("f32");
        let (y, h1, w1) = conv_ref(&x, c_in, h, w, &block.conv1, 1);
        let y = bn_ref(y, true);
        let (y, h2, w2) = conv_ref(&y, planes, h1, w1, &block.conv2, 2);
        let y = bn_ref(y, true);
        let (y, _, _) = conv_ref(
            &y,
            planes,
            h2,
            w2,
            block.conv3.as_ref().expect("bottleneck"),
            1,
        );
        let y = bn_ref(y, false);
        let ds = block.downsample.as_ref().expect("projection");
        let (sc, hs, ws) = conv_ref(&x, c_in, h, w, &ds.conv, 2);
        assert_eq!((hs, ws), (h2, w2));
        let want: Vec<f32> = y
            .iter()
            .zip(bn_ref(sc, false))
            .map(|(a, b)| (a + b).max(0.0))
            .collect();
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-5, "{g} vs {w}");
        }
    }
}
