//! The inference network: the trained [`BevHeight`] rewritten once at load into packed,
//! fused CPU kernels, producing the same [`ForwardOutput`] as the module tree.
//!
//! Rewrites (all exact up to fp32 rounding):
//! - every BatchNorm folded into the conv or deconv before it;
//! - bias, ReLU and the residual add in the conv epilogue (ResNet blocks, ASPP, head);
//! - ASPP's image-pool branch folded into the projection conv's bias (a broadcast map times a
//!   1×1 conv is a per-image constant);
//! - the CenterHead's parallel branch convs: the first conv of every branch of every task reads
//!   the same shared map, so they are one conv with the weights stacked; the later convs are
//!   one grouped conv per depth, each group its branch's channels;
//! - feature maps stay in plain NCHW buffers ([`Fmap`]) between layers.
//!
//! The module tree stays the training path (autodiff) and the GPU path; this is for the CPU
//! (flex) device. The lift (softmax, voxel pooling, BEVHeight++ fusion) and the camera-aware
//! MLP and SE gates stay on burn ops; the DCN has its own kernel ([`deform`]).

pub mod conv;
pub mod deform;
pub mod fmap;
pub mod fold;
pub mod sgemm;
mod shared;
pub mod winograd;

use burn::tensor::activation::{relu, sigmoid};
use burn::tensor::{Device, Tensor};

use self::conv::{PackedConv, PackedDeconv, max_pool2d};
pub use self::fmap::Fmap;
use super::bev_head::{HeadBranch, TaskOutput};
use super::height_net::{HeightNet, HeightNetOutput, SeLayer};
use super::resnet::{ResBlock, ResNet};
use super::second_fpn::{SecondFpn, UpConv};
use super::{BevHeight, ForwardOutput, PoolIndex};

/// One residual block with its convs folded.
#[derive(Debug, Clone)]
struct FusedBlock {
    conv1: PackedConv,
    conv2: PackedConv,
    conv3: Option<PackedConv>,
    downsample: Option<PackedConv>,
}

impl FusedBlock {
    /// Every conv of a block ends in ReLU: the last one after the residual add.
    fn new(b: &ResBlock) -> Self {
        Self {
            conv1: fold::conv(&b.conv1, Some(&b.bn1), true),
            conv2: fold::conv(&b.conv2, Some(&b.bn2), true),
            conv3: b
                .conv3
                .as_ref()
                .zip(b.bn3.as_ref())
                .map(|(c, bn)| fold::conv(c, Some(bn), true)),
            downsample: b.downsample.as_ref().map(|d| fold::conv_bn(d, false)),
        }
    }

    fn forward(&self, x: Fmap) -> Fmap {
        let identity = self.downsample.as_ref().map(|d| d.forward(&x, None));
        let identity = identity.as_ref().unwrap_or(&x);
        let out = self.conv1.forward(&x, None);
        match &self.conv3 {
            Some(conv3) => conv3.forward(&self.conv2.forward(&out, None), Some(identity)),
            None => self.conv2.forward(&out, Some(identity)),
        }
    }
}

/// A ResNet (image backbone or BEV trunk) with its convs folded.
#[derive(Debug, Clone)]
pub struct FusedResNet {
    stem: PackedConv,
    maxpool: bool,
    stages: Vec<Vec<FusedBlock>>,
    out_indices: Vec<usize>,
}

impl FusedResNet {
    /// Folds a ResNet.
    pub fn new(net: &ResNet) -> Self {
        Self {
            stem: fold::conv(&net.conv1, Some(&net.bn1), true),
            maxpool: net.maxpool.is_some(),
            stages: [&net.layer1, &net.layer2, &net.layer3, &net.layer4]
                .into_iter()
                .map(|s| s.iter().map(FusedBlock::new).collect())
                .collect(),
            out_indices: net.out_indices.clone(),
        }
    }

    /// The outputs of the stages in `out_indices`, as [`ResNet::forward`].
    pub fn forward(&self, x: &Fmap) -> Vec<Fmap> {
        let mut x = self.stem.forward(x, None);
        if self.maxpool {
            x = max_pool2d(&x, 3, 2, 1);
        }
        let mut outs = Vec::with_capacity(self.out_indices.len());
        for (i, stage) in self.stages.iter().enumerate() {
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

/// One SECONDFPN level's resampling, folded.
#[derive(Debug, Clone)]
enum FusedUp {
    Conv(PackedConv),
    Deconv(PackedDeconv),
}

/// SECONDFPN with its deblocks folded.
#[derive(Debug, Clone)]
pub struct FusedFpn {
    deblocks: Vec<FusedUp>,
}

impl FusedFpn {
    /// Folds a SECONDFPN.
    pub fn new(fpn: &SecondFpn) -> Self {
        Self {
            deblocks: fpn
                .deblocks
                .iter()
                .map(|d| match &d.conv {
                    UpConv::Conv(c) => FusedUp::Conv(fold::conv(c, Some(&d.bn), true)),
                    UpConv::Deconv(c) => FusedUp::Deconv(fold::deconv(c, &d.bn, true)),
                })
                .collect(),
        }
    }

    /// Every level resampled, then concatenated along the channels.
    ///
    /// # Panics
    /// If the number of levels differs from the deblocks'.
    pub fn forward(&self, feats: &[Fmap]) -> Fmap {
        assert_eq!(feats.len(), self.deblocks.len(), "one map per level");
        let ups: Vec<Fmap> = feats
            .iter()
            .zip(&self.deblocks)
            .map(|(x, d)| match d {
                FusedUp::Conv(c) => c.forward(x, None),
                FusedUp::Deconv(c) => c.forward(x),
            })
            .collect();
        Fmap::concat_channels(&ups.iter().collect::<Vec<_>>())
    }
}

/// The HeightNet's convolutional trunk, folded (gates and DCN sampling stay on burn).
#[derive(Debug, Clone)]
struct FusedHeightNet {
    reduce: PackedConv,
    context: PackedConv,
    blocks: Vec<FusedBlock>,
    aspp_branches: Vec<PackedConv>,
    /// The image-pool branch `relu(bn(conv(mean)))`, kept unfolded and run in f64: its
    /// BatchNorm can be ill-conditioned (the official golden's running variance ≈ 6e-7 makes
    /// it a ×300 gain), so no rounding of ours is added before that gain.
    pool: ImagePool,
    /// The projection over the four spatial branches (BN folded, ReLU).
    project: PackedConv,
    /// The projection's columns for the image-pool branch, `[out][mid]`, BN scale folded.
    project_pool: Vec<f64>,
    offset: PackedConv,
    dcn: deform::PackedDcn,
    height_layer: PackedConv,
}

impl FusedHeightNet {
    fn new(hn: &HeightNet) -> Self {
        let aspp = &hn.aspp;
        let pool = ImagePool::new(&aspp.global_avg_pool);
        let [out, cat, _, _] = aspp.conv1.weight.dims();
        let mid = pool.shift.len();
        let (w, b) = fold::folded_weights(&aspp.conv1, Some(&aspp.bn1));
        let spatial = cat - mid;
        let mut w_spatial = Vec::with_capacity(out * spatial);
        let mut w_pool = Vec::with_capacity(out * mid);
        for row in w.chunks(cat) {
            w_spatial.extend_from_slice(&row[..spatial]);
            w_pool.extend(row[spatial..].iter().map(|&v| f64::from(v)));
        }
        let project = PackedConv::new(
            &w_spatial,
            Some(&b),
            spatial,
            out,
            1,
            fold::geometry(&aspp.conv1),
            true,
        );
        Self {
            reduce: fold::conv_bn(&hn.reduce_conv, true),
            context: fold::conv(&hn.context_conv, None, false),
            blocks: hn.blocks.iter().map(FusedBlock::new).collect(),
            aspp_branches: [&aspp.aspp1, &aspp.aspp2, &aspp.aspp3, &aspp.aspp4]
                .into_iter()
                .map(|a| fold::conv(&a.atrous_conv, Some(&a.bn), true))
                .collect(),
            pool,
            project,
            project_pool: w_pool,
            offset: fold::conv(&hn.dcn.conv_offset, None, false),
            dcn: {
                let [out, in_g, kh, kw] = hn.dcn.weight.dims();
                deform::PackedDcn::new(
                    fold::host(hn.dcn.weight.val()),
                    in_g * hn.dcn.groups,
                    out,
                    [kh, kw],
                    hn.dcn.groups,
                    hn.dcn.offset_groups,
                )
            },
            height_layer: fold::conv(&hn.height_layer, None, false),
        }
    }

    /// ASPP: four branches, the image-pool branch as a per-image bias of the projection.
    fn aspp(&self, x: &Fmap) -> Fmap {
        let means = x.channel_means();
        let c = x.channels;
        let mid = self.pool.shift.len();
        let out = self.project.out_channels();
        let mut bias = Vec::with_capacity(x.batch * out);
        for b in 0..x.batch {
            let pooled = self.pool.forward(&means[b * c..(b + 1) * c]);
            for o in 0..out {
                let dot: f64 = self.project_pool[o * mid..(o + 1) * mid]
                    .iter()
                    .zip(&pooled)
                    .map(|(w, v)| w * v)
                    .sum();
                bias.push((f64::from(self.project.bias()[o]) + dot) as f32);
            }
        }
        let branches: Vec<Fmap> = self
            .aspp_branches
            .iter()
            .map(|a| a.forward(x, None))
            .collect();
        let cat = Fmap::concat_channels(&branches.iter().collect::<Vec<_>>());
        self.project.forward_with_bias(&cat, None, &bias)
    }
}

/// ASPP's image-pool branch, `relu(bn(conv1×1(mean)))` on a per-image vector, in f64.
#[derive(Debug, Clone)]
struct ImagePool {
    /// `[mid][c]` conv weights.
    weight: Vec<f64>,
    /// BatchNorm `γ / √(σ² + ε)` and `β − μ · γ / √(σ² + ε)`, kept apart from the weights.
    scale: Vec<f64>,
    shift: Vec<f64>,
    /// The conv's running mean, subtracted before the scale (no cancellation after the gain).
    mean: Vec<f64>,
}

impl ImagePool {
    fn new(c: &crate::model::layers::ConvBn) -> Self {
        let f64s = |v: Vec<f32>| v.into_iter().map(f64::from).collect::<Vec<_>>();
        let gamma = f64s(fold::host(c.bn.gamma.val()));
        let beta = f64s(fold::host(c.bn.beta.val()));
        let mean = f64s(fold::host(c.bn.running_mean.value()));
        let var = f64s(fold::host(c.bn.running_var.value()));
        let scale: Vec<f64> = gamma
            .iter()
            .zip(&var)
            .map(|(g, v)| g / (v + c.bn.epsilon).sqrt())
            .collect();
        Self {
            weight: f64s(fold::host(c.conv.weight.val())),
            shift: beta,
            scale,
            mean,
        }
    }

    fn forward(&self, means: &[f64]) -> Vec<f64> {
        let c = means.len();
        (0..self.shift.len())
            .map(|o| {
                let dot: f64 = self.weight[o * c..(o + 1) * c]
                    .iter()
                    .zip(means)
                    .map(|(w, v)| w * v)
                    .sum();
                ((dot - self.mean[o]) * self.scale[o] + self.shift[o]).max(0.0)
            })
            .collect()
    }
}

/// An SE layer's gate alone, `σ(expand(relu(reduce(x_se))))`, `[batch, c]`.
fn se_gate(se: &SeLayer, x_se: Tensor<2>) -> Tensor<2> {
    let [b, c] = x_se.dims();
    let s = x_se.reshape([b, c, 1, 1]);
    sigmoid(se.conv_expand.forward(relu(se.conv_reduce.forward(s)))).reshape([b, c])
}

/// Where one head output sits: level, first channel, channel count.
#[derive(Debug, Clone, Copy)]
struct HeadSlot {
    level: usize,
    start: usize,
    len: usize,
}

/// The BEV head: trunk, neck, shared conv and the merged branch convs.
#[derive(Debug, Clone)]
struct FusedHead {
    trunk: FusedResNet,
    neck: FusedFpn,
    shared: PackedConv,
    /// Depth `L` of every branch at once.
    levels: Vec<PackedConv>,
    /// Per task, the six outputs (reg, height, dim, rot, vel, heatmap).
    slots: Vec<[HeadSlot; 6]>,
}

impl FusedHead {
    fn new(head: &super::BevHead) -> Self {
        let branches: Vec<&HeadBranch> = head
            .task_heads
            .iter()
            .flat_map(|t| [&t.reg, &t.height, &t.dim, &t.rot, &t.vel, &t.heatmap])
            .collect();
        type Layer<'a> = (
            &'a burn::nn::conv::Conv2d,
            Option<&'a burn::nn::BatchNorm>,
            bool,
        );
        let layers: Vec<Vec<Layer>> = branches
            .iter()
            .map(|b| {
                b.convs
                    .iter()
                    .map(|c| (&c.conv, Some(&c.bn), true))
                    .chain(std::iter::once((&b.final_conv, None, false)))
                    .collect()
            })
            .collect();
        let depth = layers.iter().map(Vec::len).max().unwrap_or(0);
        let in_ch = head.shared_conv.conv.weight.dims()[0];
        let mut levels = Vec::with_capacity(depth);
        // Per branch: (level, start, len) of its latest output.
        let mut latest: Vec<Option<HeadSlot>> = vec![None; branches.len()];
        let mut level_in = in_ch;
        for level in 0..depth {
            let mut parts = Vec::new();
            let mut co = 0;
            for (bi, l) in layers.iter().enumerate() {
                let Some(&(conv, bn, act)) = l.get(level) else {
                    continue;
                };
                let ci_start = latest[bi].map_or(0, |s| s.start);
                parts.push((conv, bn, act, ci_start));
                let len = conv.weight.dims()[0];
                latest[bi] = Some(HeadSlot {
                    level,
                    start: co,
                    len,
                });
                co += len;
            }
            levels.push(fold::grouped(&parts, level_in));
            level_in = co;
        }
        let slots = latest
            .chunks(6)
            .map(|c| {
                let slot = |i: usize| c[i].expect("invariant: every branch has a final conv");
                [slot(0), slot(1), slot(2), slot(3), slot(4), slot(5)]
            })
            .collect();
        Self {
            trunk: FusedResNet::new(&head.trunk),
            neck: FusedFpn::new(&head.neck),
            shared: fold::conv_bn(&head.shared_conv, true),
            levels,
            slots,
        }
    }

    fn forward(&self, bev: Fmap, device: &Device) -> Vec<TaskOutput> {
        let mut levels = self.trunk.forward(&bev);
        levels.insert(0, bev);
        let x = self.shared.forward(&self.neck.forward(&levels), None);
        let mut outs: Vec<Fmap> = Vec::with_capacity(self.levels.len());
        for conv in &self.levels {
            let input = outs.last().unwrap_or(&x);
            let y = conv.forward(input, None);
            outs.push(y);
        }
        let take = |s: HeadSlot| {
            outs[s.level]
                .channel_slice(s.start, s.len)
                .into_tensor(device)
        };
        self.slots
            .iter()
            .map(|s| TaskOutput {
                reg: take(s[0]),
                height: take(s[1]),
                dim: take(s[2]),
                rot: take(s[3]),
                vel: take(s[4]),
                heatmap: take(s[5]),
            })
            .collect()
    }
}

/// The whole network, rewritten for CPU inference (see the module docs).
#[derive(Debug, Clone)]
pub struct FusedBevHeight {
    model: BevHeight,
    img_backbone: FusedResNet,
    img_neck: FusedFpn,
    height_net: FusedHeightNet,
    head: FusedHead,
}

impl FusedBevHeight {
    /// Rewrites a network (its current weights; rebuild after loading new ones).
    pub fn new(model: &BevHeight) -> Self {
        Self {
            model: model.clone(),
            img_backbone: FusedResNet::new(&model.backbone.img_backbone),
            img_neck: FusedFpn::new(&model.backbone.img_neck),
            height_net: FusedHeightNet::new(&model.backbone.height_net),
            head: FusedHead::new(&model.head),
        }
    }

    /// The module tree it was built from.
    pub fn model(&self) -> &BevHeight {
        &self.model
    }

    /// The image backbone's outputs.
    pub fn backbone(&self, img: &Fmap) -> Vec<Fmap> {
        self.img_backbone.forward(img)
    }

    /// The image neck.
    pub fn neck(&self, feats: &[Fmap]) -> Fmap {
        self.img_neck.forward(feats)
    }

    /// The HeightNet on the neck features, as [`HeightNet::forward`].
    pub fn height_net(&self, feats: &Fmap, mlp_input: Tensor<2>) -> HeightNetOutput {
        let device = mlp_input.device();
        let hn = &self.model.backbone.height_net;
        let fused = &self.height_net;
        let x = fused.reduce.forward(feats, None);
        let m = hn.bn.forward(mlp_input);
        let gate_c = fold::host(se_gate(&hn.context_se, hn.context_mlp.forward(m.clone())));
        let gate_h = fold::host(se_gate(&hn.height_se, hn.height_mlp.forward(m)));
        let mut xc = x.clone();
        xc.scale_channels(&gate_c);
        let context = fused.context.forward(&xc, None);
        let mut h = x.clone();
        h.scale_channels(&gate_h);
        let h = fused.blocks.iter().fold(h, |h, b| b.forward(h));
        let dcn_in = fused.aspp(&h);
        let dcn_offset = fused.offset.forward(&dcn_in, None);
        let dcn_out = fused.dcn.forward(&dcn_in, &dcn_offset);
        let height_logits = fused.height_layer.forward(&dcn_out, None);
        HeightNetOutput {
            reduce: x.into_tensor(&device),
            dcn_in: dcn_in.into_tensor(&device),
            dcn_offset: dcn_offset.into_tensor(&device),
            dcn_out: dcn_out.into_tensor(&device),
            height_logits: height_logits.into_tensor(&device),
            context: context.into_tensor(&device),
        }
    }

    /// The BEV trunk, neck and head on pooled BEV features.
    pub fn head(&self, bev: Tensor<4>) -> Vec<TaskOutput> {
        let device = bev.device();
        self.head.forward(Fmap::from_tensor(bev), &device)
    }

    /// Full forward pass, as [`BevHeight::forward`].
    pub fn forward(&self, img: Tensor<4>, mlp_input: Tensor<2>, pool: &PoolIndex) -> ForwardOutput {
        self.forward_lifts(img, mlp_input, std::slice::from_ref(pool))
    }

    /// Full forward pass with one pooling index per lift, as [`BevHeight::forward_lifts`].
    ///
    /// # Panics
    /// If `pools` holds fewer indices than the model has lifts.
    pub fn forward_lifts(
        &self,
        img: Tensor<4>,
        mlp_input: Tensor<2>,
        pools: &[PoolIndex],
    ) -> ForwardOutput {
        let device = img.device();
        let img_feats = self.neck(&self.backbone(&Fmap::from_tensor(img)));
        let height_net = self.height_net(&img_feats, mlp_input);
        let lift = self.model.lift_and_pool(&height_net, pools);
        let tasks = self.head(lift.bev_feat.clone());
        ForwardOutput {
            img_feats: img_feats.into_tensor(&device),
            height_net,
            height_prob: lift.height_prob,
            depth_prob: lift.depth_prob,
            bev_lifts: lift.bev_lifts,
            bev_feat: lift.bev_feat,
            tasks,
        }
    }
}

/// The network a detector runs: the fused CPU rewrite on the flex device, the module tree on
/// any other (GPU backends, autodiff).
#[derive(Debug, Clone)]
pub enum InferenceNet {
    /// burn's module tree, op by op.
    Modules(Box<BevHeight>),
    /// The load-time rewrite ([`FusedBevHeight`]).
    Fused(Box<FusedBevHeight>),
}

impl InferenceNet {
    /// The fused rewrite when `device` is the (non-autodiff) flex CPU device, else the modules.
    pub fn for_device(model: &BevHeight, device: &Device) -> Self {
        if is_flex_inference(device) {
            Self::Fused(Box::new(FusedBevHeight::new(model)))
        } else {
            Self::Modules(Box::new(model.clone()))
        }
    }

    /// The module tree (weights, config, saving).
    pub fn model(&self) -> &BevHeight {
        match self {
            Self::Modules(m) => m,
            Self::Fused(f) => f.model(),
        }
    }

    /// Full forward pass, as [`BevHeight::forward_lifts`].
    ///
    /// # Panics
    /// If `pools` holds fewer indices than the model has lifts.
    pub fn forward_lifts(
        &self,
        img: Tensor<4>,
        mlp_input: Tensor<2>,
        pools: &[PoolIndex],
    ) -> ForwardOutput {
        match self {
            Self::Modules(m) => m.forward_lifts(img, mlp_input, pools),
            Self::Fused(f) => f.forward_lifts(img, mlp_input, pools),
        }
    }
}

/// Whether `device` is flex without autodiff: where the fused CPU kernels apply.
pub fn is_flex_inference(device: &Device) -> bool {
    !device.is_autodiff() && *device == Device::flex()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ModelConfig;
    use burn::tensor::Distribution;

    fn max_rel(a: &Tensor<4>, b: &Tensor<4>) -> f32 {
        let a = fold::host(a.clone());
        let b = fold::host(b.clone());
        assert_eq!(a.len(), b.len());
        let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
        a.iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
            / scale
    }

    fn stages_match(cfg: &ModelConfig, img_hw: [usize; 2]) {
        let device = Device::flex();
        let model = BevHeight::new(cfg, &device);
        let fused = FusedBevHeight::new(&model);
        let img: Tensor<4> = Tensor::random(
            [1, 3, img_hw[0], img_hw[1]],
            Distribution::Normal(0.0, 1.0),
            &device,
        );
        let want = model.backbone.img_backbone.forward(img.clone());
        let got = fused.backbone(&Fmap::from_tensor(img));
        for (g, w) in got.iter().zip(&want) {
            let e = max_rel(&g.to_tensor(&device), w);
            assert!(e < 1e-4, "backbone level: {e}");
        }
        let want_neck = model.backbone.img_neck.forward(&want);
        let got_neck = fused.neck(&got);
        let e = max_rel(&got_neck.to_tensor(&device), &want_neck);
        assert!(e < 1e-4, "neck: {e}");
        let mlp: Tensor<2> = Tensor::random([1, 27], Distribution::Normal(0.0, 1.0), &device);
        let want = model.backbone.height_net.forward(want_neck, mlp.clone());
        let got = fused.height_net(&got_neck, mlp);
        for (n, g, w) in [
            ("reduce", &got.reduce, &want.reduce),
            ("context", &got.context, &want.context),
            ("dcn_in", &got.dcn_in, &want.dcn_in),
            ("dcn_offset", &got.dcn_offset, &want.dcn_offset),
            ("dcn_out", &got.dcn_out, &want.dcn_out),
            ("logits", &got.height_logits, &want.height_logits),
        ] {
            let e = max_rel(g, w);
            assert!(e < 1e-4, "height net {n}: {e}");
        }
        let bev: Tensor<4> = Tensor::random(
            [
                1,
                cfg.bev_backbone.in_channels,
                cfg.grid.ny(),
                cfg.grid.nx(),
            ],
            Distribution::Normal(0.0, 1.0),
            &device,
        );
        let want = model.head.forward(bev.clone());
        let got = fused.head(bev);
        for (g, w) in got.iter().zip(&want) {
            for ((n, a), (_, b)) in g.named().iter().zip(w.named().iter()) {
                let e = max_rel(a, b);
                assert!(e < 1e-4, "head {n}: {e}");
            }
        }
    }

    #[test]
    fn fused_stages_match_the_module_tree() {
        for name in [
            "bevheight_golden_small",
            "bevdepth_small",
            "bevheight_plus_small",
        ] {
            let cfg = ModelConfig::preset(name).expect("shipped preset");
            stages_match(&cfg, [64, 96]);
        }
    }
}
