//! mmdet3d `SECONDFPN`: per-level resampling to a common stride, then channel concatenation.
//!
//! Yan et al., "SECOND: Sparsely Embedded Convolutional Detection", Sensors 2018; structure of
//! `mmdet3d/models/necks/second_fpn.py` (v0.18.1). Level `i` with stride `s`:
//! `s ≥ 1` → `ConvTranspose2d(k = s, stride = s, no bias)`, `s < 1` → `Conv2d(k = 1/s,
//! stride = 1/s, no bias)`; then BN (eps 1e-3) and ReLU. Keys `deblocks.{i}.{0,1}` are remapped
//! to `deblocks.{i}.{conv,bn}`.

use burn::module::Module;
use burn::nn::BatchNorm;
use burn::nn::conv::{Conv2d, ConvTranspose2d, ConvTranspose2dConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};

use super::config::SecondFpnConfig;
use super::layers::{ConvSpec, batch_norm};

/// The resampling conv of one level.
#[derive(Module, Debug)]
pub enum UpConv {
    /// Down-sampling conv (stride < 1). Weight `[out, in, k, k]`.
    Conv(Conv2d),
    /// Up-sampling transposed conv (stride ≥ 1). Weight `[in, out, k, k]`.
    Deconv(ConvTranspose2d),
}

/// One level: resampling conv, BN, ReLU.
#[derive(Module, Debug)]
pub struct Deblock {
    /// The conv or transposed conv.
    pub conv: UpConv,
    /// The batch norm (eps 1e-3).
    pub bn: BatchNorm,
}

/// The SECONDFPN neck.
#[derive(Module, Debug)]
pub struct SecondFpn {
    /// One block per input level.
    pub deblocks: Vec<Deblock>,
}

impl SecondFpn {
    /// Builds the neck.
    pub fn new(cfg: &SecondFpnConfig, device: &Device) -> Self {
        let deblocks = cfg
            .in_channels
            .iter()
            .zip(&cfg.upsample_strides)
            .zip(&cfg.out_channels)
            .map(|((&inp, &stride), &out)| {
                let conv = if stride >= 1.0 {
                    let k = stride.round() as usize;
                    UpConv::Deconv(
                        ConvTranspose2dConfig::new([inp, out], [k, k])
                            .with_stride([k, k])
                            .with_bias(false)
                            .init(device),
                    )
                } else {
                    let k = (1.0 / stride).round() as usize;
                    let mut spec = ConvSpec::same(inp, out, k, false).stride(k);
                    spec.padding = 0;
                    UpConv::Conv(spec.init(device))
                };
                Deblock {
                    conv,
                    bn: batch_norm(out, cfg.bn_eps, device),
                }
            })
            .collect();
        Self { deblocks }
    }

    /// Resamples every level to the common stride and concatenates on channels.
    ///
    /// # Shapes
    /// - `feats[i]`: `[batch, in_channels[i], h_i, w_i]`
    /// - output: `[batch, Σ out_channels, h, w]`
    ///
    /// # Panics
    /// If `feats.len()` differs from the number of levels or the resampled sizes differ.
    pub fn forward(&self, feats: &[Tensor<4>]) -> Tensor<4> {
        assert_eq!(
            feats.len(),
            self.deblocks.len(),
            "one feature map per SECONDFPN level"
        );
        let ups = feats
            .iter()
            .zip(&self.deblocks)
            .map(|(x, block)| {
                let y = match &block.conv {
                    UpConv::Conv(c) => c.forward(x.clone()),
                    UpConv::Deconv(c) => c.forward(x.clone()),
                };
                relu(block.bn.forward(y))
            })
            .collect();
        Tensor::cat(ups, 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conv_below_one_deconv_from_one_and_concat() {
        let device = Device::flex();
        let cfg = SecondFpnConfig {
            in_channels: vec![2, 3, 4, 5],
            upsample_strides: vec![0.25, 0.5, 1.0, 2.0],
            out_channels: vec![1, 2, 3, 4],
            bn_eps: 1e-3,
        };
        let fpn = SecondFpn::new(&cfg, &device);
        assert!(matches!(fpn.deblocks[0].conv, UpConv::Conv(_)));
        assert!(matches!(fpn.deblocks[2].conv, UpConv::Deconv(_)));
        let feats = [
            Tensor::ones([1, 2, 16, 16], &device),
            Tensor::ones([1, 3, 8, 8], &device),
            Tensor::ones([1, 4, 4, 4], &device),
            Tensor::ones([1, 5, 2, 2], &device),
        ];
        assert_eq!(fpn.forward(&feats).dims(), [1, 10, 4, 4]);
        assert_eq!(fpn.deblocks[1].bn.epsilon, 1e-3);
    }
}
