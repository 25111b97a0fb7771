//! Small building blocks shared by the BEVHeight modules: conv/BN constructors and `ConvBn`.
//!
//! Weights are created with burn's default initialisers; the official checkpoint replaces
//! them through [`crate::model::weights`].

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};

/// PyTorch's BatchNorm epsilon default.
pub const BN_EPS: f64 = 1e-5;

/// Square conv hyper-parameters, written the PyTorch way.
#[derive(Debug, Clone, Copy)]
pub struct ConvSpec {
    /// Input channels.
    pub in_ch: usize,
    /// Output channels.
    pub out_ch: usize,
    /// Kernel size.
    pub kernel: usize,
    /// Stride.
    pub stride: usize,
    /// Symmetric zero padding.
    pub padding: usize,
    /// Dilation.
    pub dilation: usize,
    /// Groups.
    pub groups: usize,
    /// Whether the conv has a bias.
    pub bias: bool,
}

impl ConvSpec {
    /// A stride-1, undilated, ungrouped conv with "same" padding `kernel / 2`.
    pub fn same(in_ch: usize, out_ch: usize, kernel: usize, bias: bool) -> Self {
        Self {
            in_ch,
            out_ch,
            kernel,
            stride: 1,
            padding: kernel / 2,
            dilation: 1,
            groups: 1,
            bias,
        }
    }

    /// Sets the stride.
    pub fn stride(mut self, stride: usize) -> Self {
        self.stride = stride;
        self
    }

    /// Sets padding and dilation together (`padding = dilation` for a dilated 3×3).
    pub fn dilated(mut self, dilation: usize) -> Self {
        self.dilation = dilation;
        self.padding = dilation * (self.kernel / 2);
        self
    }

    /// Builds the burn conv.
    pub fn init(&self, device: &Device) -> Conv2d {
        let p = self.padding;
        Conv2dConfig::new([self.in_ch, self.out_ch], [self.kernel, self.kernel])
            .with_stride([self.stride, self.stride])
            .with_dilation([self.dilation, self.dilation])
            .with_groups(self.groups)
            .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
            .with_bias(self.bias)
            .init(device)
    }
}

/// A BatchNorm over `channels` with the given epsilon (inference uses running statistics).
pub fn batch_norm(channels: usize, eps: f64, device: &Device) -> BatchNorm {
    BatchNormConfig::new(channels)
        .with_epsilon(eps)
        .init(device)
}

/// Conv followed by BatchNorm (mmcv `ConvModule` keys `conv`, `bn`).
#[derive(Module, Debug)]
pub struct ConvBn {
    /// The convolution.
    pub conv: Conv2d,
    /// The batch norm after it.
    pub bn: BatchNorm,
}

impl ConvBn {
    /// Builds conv + BN (eps 1e-5).
    pub fn new(spec: ConvSpec, device: &Device) -> Self {
        Self {
            conv: spec.init(device),
            bn: batch_norm(spec.out_ch, BN_EPS, device),
        }
    }

    /// `bn(conv(x))`.
    ///
    /// # Shapes
    /// - `x`: `[batch, in_ch, h, w]`
    /// - output: `[batch, out_ch, h', w']`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.bn.forward(self.conv.forward(x))
    }

    /// `relu(bn(conv(x)))`.
    ///
    /// # Shapes
    /// As [`forward`](Self::forward).
    pub fn forward_relu(&self, x: Tensor<4>) -> Tensor<4> {
        relu(self.forward(x))
    }
}
