//! BEVHeight BEV head: ResNet trunk, SECONDFPN neck and mmdet3d CenterHead.
//!
//! Yin et al., "Center-based 3D Object Detection and Tracking", CVPR 2021 (arXiv:2006.11275);
//! structure of BEVHeight `layers/heads/bev_height_head.py` and mmdet3d v0.18.1
//! `dense_heads/centerpoint_head.py`. The neck sees `[raw BEV, trunk outputs…]`; the trunk has
//! no max-pool. Separate-head keys `{head}.{i}.conv/bn` and `{head}.{n-1}` are remapped to
//! `{head}.convs.{i}` and `{head}.final_conv`.

use burn::module::Module;
use burn::nn::conv::Conv2d;
use burn::tensor::{Device, Tensor};

use super::config::{CenterHeadConfig, HeadSpec, ModelConfig};
use super::layers::{ConvBn, ConvSpec};
use super::resnet::ResNet;
use super::second_fpn::SecondFpn;

/// One separate-head branch: `num_conv − 1` conv + BN + ReLU, then a conv with bias.
#[derive(Module, Debug)]
pub struct HeadBranch {
    /// Hidden conv + BN (+ ReLU) layers.
    pub convs: Vec<ConvBn>,
    /// Output conv with bias.
    pub final_conv: Conv2d,
}

impl HeadBranch {
    fn new(in_ch: usize, head_conv: usize, kernel: usize, spec: HeadSpec, device: &Device) -> Self {
        let n_hidden = spec.num_conv.saturating_sub(1);
        let convs = (0..n_hidden)
            .map(|i| {
                let c_in = if i == 0 { in_ch } else { head_conv };
                ConvBn::new(ConvSpec::same(c_in, head_conv, kernel, false), device)
            })
            .collect();
        let c_in = if n_hidden == 0 { in_ch } else { head_conv };
        Self {
            convs,
            final_conv: ConvSpec::same(c_in, spec.channels, kernel, true).init(device),
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let x = self.convs.iter().fold(x, |x, c| c.forward_relu(x));
        self.final_conv.forward(x)
    }
}

/// mmdet3d `SeparateHead` of one task.
#[derive(Module, Debug)]
pub struct SeparateHead {
    /// Centre offset (2).
    pub reg: HeadBranch,
    /// Centre z (1).
    pub height: HeadBranch,
    /// log dims (3).
    pub dim: HeadBranch,
    /// sin/cos yaw (2).
    pub rot: HeadBranch,
    /// Velocity (2).
    pub vel: HeadBranch,
    /// Class heatmap logits (classes of the task).
    pub heatmap: HeadBranch,
}

/// Raw maps of one task (heatmap before sigmoid, dim before exp), each `[batch, c, H, W]`.
#[derive(Debug, Clone)]
pub struct TaskOutput {
    /// `[batch, 2, H, W]`.
    pub reg: Tensor<4>,
    /// `[batch, 1, H, W]`.
    pub height: Tensor<4>,
    /// `[batch, 3, H, W]`.
    pub dim: Tensor<4>,
    /// `[batch, 2, H, W]`.
    pub rot: Tensor<4>,
    /// `[batch, 2, H, W]`.
    pub vel: Tensor<4>,
    /// `[batch, n_classes, H, W]`.
    pub heatmap: Tensor<4>,
}

impl TaskOutput {
    /// The maps by official name (`reg`, `height`, `dim`, `rot`, `vel`, `heatmap`).
    pub fn named(&self) -> [(&'static str, &Tensor<4>); 6] {
        [
            ("reg", &self.reg),
            ("height", &self.height),
            ("dim", &self.dim),
            ("rot", &self.rot),
            ("vel", &self.vel),
            ("heatmap", &self.heatmap),
        ]
    }
}

/// The BEV head: trunk, neck, shared conv and one separate head per task.
#[derive(Module, Debug)]
pub struct BevHead {
    /// ResNet trunk (no max-pool).
    pub trunk: ResNet,
    /// SECONDFPN over `[raw BEV, trunk outputs…]`.
    pub neck: SecondFpn,
    /// Shared 3×3 conv (no bias) + BN + ReLU.
    pub shared_conv: ConvBn,
    /// One separate head per task.
    pub task_heads: Vec<SeparateHead>,
}

impl BevHead {
    /// Builds the head.
    pub fn new(cfg: &ModelConfig, device: &Device) -> Self {
        let h: &CenterHeadConfig = &cfg.head;
        let share = h.share_conv_channels;
        let k = h.final_kernel;
        let branch = |spec| HeadBranch::new(share, h.head_conv, k, spec, device);
        let task_heads = h
            .tasks
            .iter()
            .map(|t| SeparateHead {
                reg: branch(h.common_heads.reg),
                height: branch(h.common_heads.height),
                dim: branch(h.common_heads.dim),
                rot: branch(h.common_heads.rot),
                vel: branch(h.common_heads.vel),
                heatmap: branch(HeadSpec {
                    channels: t.class_names.len(),
                    num_conv: h.heatmap_num_conv,
                }),
            })
            .collect();
        Self {
            trunk: ResNet::new(&cfg.bev_backbone, device),
            neck: SecondFpn::new(&cfg.bev_neck, device),
            shared_conv: ConvBn::new(ConvSpec::same(h.in_channels, share, 3, false), device),
            task_heads,
        }
    }

    /// # Shapes
    /// - `bev`: `[batch, C, ny, nx]`
    /// - output: one [`TaskOutput`] per task, maps `[batch, c, ny, nx]`
    pub fn forward(&self, bev: Tensor<4>) -> Vec<TaskOutput> {
        let mut levels = vec![bev.clone()];
        levels.extend(self.trunk.forward(bev));
        let x = self.shared_conv.forward_relu(self.neck.forward(&levels)); // [batch, share, ny, nx]
        self.task_heads
            .iter()
            .map(|t| TaskOutput {
                reg: t.reg.forward(x.clone()),
                height: t.height.forward(x.clone()),
                dim: t.dim.forward(x.clone()),
                rot: t.rot.forward(x.clone()),
                vel: t.vel.forward(x.clone()),
                heatmap: t.heatmap.forward(x.clone()),
            })
            .collect()
    }
}
