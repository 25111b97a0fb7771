//! The BEVHeight network in burn: image backbone → SECONDFPN → HeightNet → voxel pooling →
//! BEV trunk/neck → CenterHead → CenterPoint decoding.
//!
//! Yang et al., "BEVHeight", CVPR 2023 (arXiv:2303.08498), official code
//! ADLab-AutoDrive/BEVHeight @ dfc9cba. Module paths mirror the official state dict
//! (`backbone.img_backbone…`, `backbone.height_net…`, `head.trunk…`, `head.task_heads…`) so
//! [`weights`] needs only a few Sequential-index remaps. This module knows nothing about
//! files beyond weight import, ROS or the CLI; geometry (the lift table and the 27-value MLP
//! input) comes from [`crate::geometry`].
//!
//! ```text
//! let device = Device::flex();                                    // never Device::default()
//! let cfg = ModelConfig::r50_dair_v2x_102();                      // or from_yaml / from_official
//! let mut model = BevHeight::new(&cfg, &device);                  // random init
//! let report = weights::load(&mut model, &cfg, path)?;            // .safetensors or .ckpt
//! let geo = Geometry::build(&calib, &cfg.geometry_config(), gen)?; // crate::geometry
//! let pool = PoolIndex::new(&geo.tables[0], &device);             // once per calibration
//! let mlp = Tensor::<2>::from_data(TensorData::new(geo.mlp_input.to_vec(), [1, 27]), &device);
//! let out = model.forward(img, mlp, &pool);                       // every intermediate
//! let boxes = model.decode(&out, 0, &cfg.decode);                 // image 0 of the batch
//! ```
//! `report.frustum` is the checkpoint's `backbone.frustum` buffer, to compare with
//! `geometry::Frustum::to_official_buffer` (bins differ between the CVPR repo and BEVHeight++).

#![deny(missing_docs)]

pub mod bev_head;
pub mod config;
pub mod decode;
pub mod deform_conv;
pub mod dh_fusion;
pub mod fused;
pub mod height_net;
pub mod layers;
pub mod pooling;
pub mod resnet;
pub mod second_fpn;
pub mod view_average;
pub mod weights;

use burn::module::Module;
use burn::tensor::activation::softmax;
use burn::tensor::{Device, Tensor};

pub use bev_head::{BevHead, TaskOutput};
pub use config::ModelConfig;
pub use decode::{Detection, TaskMaps};
pub use height_net::{HeightNet, HeightNetOutput};
pub use pooling::{PoolIndex, voxel_pool};
pub use resnet::ResNet;
pub use second_fpn::SecondFpn;

/// The image-to-BEV part (official `backbone`: `LSSFPN`).
#[derive(Module, Debug)]
pub struct LssBackbone {
    /// Image ResNet.
    pub img_backbone: ResNet,
    /// Image SECONDFPN.
    pub img_neck: SecondFpn,
    /// Height network (for BEVDepth and BEVHeight++ it also emits the depth logits).
    pub height_net: HeightNet,
    /// BEVHeight++ depth/height BEV fusion (official `backbone.dh_fusion`).
    pub dh_fusion: Option<dh_fusion::DhFusion>,
}

/// The whole BEVHeight network.
#[derive(Module, Debug)]
pub struct BevHeight {
    /// Image → BEV.
    pub backbone: LssBackbone,
    /// BEV → head maps.
    pub head: BevHead,
    /// BEVHeight++ (two lifts, image-view concat, DHFusion); otherwise one lift.
    fused: bool,
    lift_bins: Vec<usize>,
}

/// The outputs of [`BevHeight::lift_and_pool`] (see the fields of [`ForwardOutput`]).
#[derive(Debug, Clone)]
pub struct LiftOutput {
    /// Softmax over the main lift's bins.
    pub height_prob: Tensor<4>,
    /// BEVHeight++: softmax over the depth bins.
    pub depth_prob: Option<Tensor<4>>,
    /// BEVHeight++: the depth and height BEVs before fusion.
    pub bev_lifts: Vec<Tensor<4>>,
    /// BEV features into the head.
    pub bev_feat: Tensor<4>,
}

/// Every tensor of one forward pass.
#[derive(Debug, Clone)]
pub struct ForwardOutput {
    /// Image-neck features `[batch, in_channels, fH, fW]`.
    pub img_feats: Tensor<4>,
    /// HeightNet intermediates and outputs.
    pub height_net: HeightNetOutput,
    /// Softmax over the bins of the model's main lift `[batch, D, fH, fW]`: the height bins
    /// (BEVHeight, BEVHeight++) or the depth bins (BEVDepth).
    pub height_prob: Tensor<4>,
    /// BEVHeight++ only: softmax over the depth bins `[batch, D_depth, fH, fW]`.
    pub depth_prob: Option<Tensor<4>>,
    /// BEVHeight++ only: the depth and height BEVs before fusion, `[batch, C, ny, nx]` each.
    pub bev_lifts: Vec<Tensor<4>>,
    /// BEV features into the head `[batch, C, ny, nx]` (pooled; fused for BEVHeight++).
    pub bev_feat: Tensor<4>,
    /// Raw head maps per task.
    pub tasks: Vec<TaskOutput>,
}

impl BevHeight {
    /// Builds the network with random weights (load official ones with [`weights`]).
    pub fn new(cfg: &ModelConfig, device: &Device) -> Self {
        Self {
            backbone: LssBackbone {
                img_backbone: ResNet::new(&cfg.img_backbone, device),
                img_neck: SecondFpn::new(&cfg.img_neck, device),
                height_net: HeightNet::new(&cfg.height_net, cfg.lift_bins().iter().sum(), device),
                dh_fusion: cfg
                    .fusion
                    .as_ref()
                    .map(|f| dh_fusion::DhFusion::new(f, device)),
            },
            head: BevHead::new(cfg, device),
            fused: cfg.model_type == config::ModelType::BevheightPlus,
            lift_bins: cfg.lift_bins(),
        }
    }

    /// Image-neck features.
    ///
    /// # Shapes
    /// - `img`: `[batch, 3, H, W]` normalised network input
    /// - output: `[batch, Σ neck out_channels, H / 16, W / 16]`
    pub fn image_features(&self, img: Tensor<4>) -> Tensor<4> {
        let feats = self.backbone.img_backbone.forward(img);
        self.backbone.img_neck.forward(&feats)
    }

    /// Full forward pass up to the raw head maps, keeping every intermediate.
    ///
    /// One lift table (one calibration) serves the whole batch.
    ///
    /// # Shapes
    /// - `img`: `[batch, 3, H, W]`
    /// - `mlp_input`: `[batch, 27]` raw camera-aware MLP input
    /// - output: see [`ForwardOutput`]
    pub fn forward(&self, img: Tensor<4>, mlp_input: Tensor<2>, pool: &PoolIndex) -> ForwardOutput {
        self.forward_lifts(img, mlp_input, std::slice::from_ref(pool))
    }

    /// Full forward pass with one pooling index per lift, in the order of
    /// [`ModelConfig::lifts`] (`[depth, height]` for BEVHeight++).
    ///
    /// # Panics
    /// If `pools` holds fewer indices than the model has lifts.
    pub fn forward_lifts(
        &self,
        img: Tensor<4>,
        mlp_input: Tensor<2>,
        pools: &[PoolIndex],
    ) -> ForwardOutput {
        let img_feats = self.image_features(img);
        let height_net = self
            .backbone
            .height_net
            .forward(img_feats.clone(), mlp_input);
        let LiftOutput {
            height_prob,
            depth_prob,
            bev_lifts,
            bev_feat,
        } = self.lift_and_pool(&height_net, pools);
        let tasks = self.head.forward(bev_feat.clone());
        ForwardOutput {
            img_feats,
            height_net,
            height_prob,
            depth_prob,
            bev_lifts,
            bev_feat,
            tasks,
        }
    }

    /// The lift stage: softmax over the bins, the lift through each pooling index and, for
    /// BEVHeight++, the image-view concat and DHFusion.
    ///
    /// # Panics
    /// If `pools` holds fewer indices than the model has lifts.
    pub fn lift_and_pool(&self, height_net: &HeightNetOutput, pools: &[PoolIndex]) -> LiftOutput {
        self.lift_features(
            height_net.height_logits.clone(),
            height_net.context.clone(),
            pools,
        )
    }

    /// [`lift_and_pool`](Self::lift_and_pool) on the HeightNet's two outputs alone, e.g. one
    /// image of a batch (training, where every image has its own calibration and pools).
    ///
    /// # Shapes
    /// - `logits`: `[batch, Σ lift bins, fH, fW]`, `context`: `[batch, C, fH, fW]`
    ///
    /// # Panics
    /// If `pools` holds fewer indices than the model has lifts.
    pub fn lift_features(
        &self,
        logits: Tensor<4>,
        context: Tensor<4>,
        pools: &[PoolIndex],
    ) -> LiftOutput {
        if !self.fused {
            let prob = softmax(logits, 1);
            let bev = voxel_pool(prob.clone(), context, &pools[0]);
            return LiftOutput {
                height_prob: prob,
                depth_prob: None,
                bev_lifts: Vec::new(),
                bev_feat: bev,
            };
        }
        let (nd, nh) = (self.lift_bins[0], self.lift_bins[1]);
        let depth = softmax(logits.clone().narrow(1, 0, nd), 1);
        let height = softmax(logits.narrow(1, nd, nh), 1);
        // Image-view fusion: the height distribution appended to the context.
        let feat = Tensor::cat(vec![context, height.clone()], 1);
        let bev_d = voxel_pool(depth.clone(), feat.clone(), &pools[0]);
        let bev_h = voxel_pool(height.clone(), feat, &pools[1]);
        let fused = self
            .backbone
            .dh_fusion
            .as_ref()
            .expect("invariant: BEVHeight++ has a fusion module")
            .forward(bev_d.clone(), bev_h.clone());
        LiftOutput {
            height_prob: height,
            depth_prob: Some(depth),
            bev_lifts: vec![bev_d, bev_h],
            bev_feat: fused,
        }
    }

    /// Pulls the head maps of image `b` to host memory and decodes the final boxes.
    ///
    /// # Panics
    /// If `b` is outside the batch.
    pub fn decode(
        &self,
        out: &ForwardOutput,
        b: usize,
        cfg: &config::DecodeConfig,
    ) -> Vec<Detection> {
        decode::decode(&task_maps(&out.tasks, b), cfg)
    }
}

/// Host copies of every task's maps for image `b`.
///
/// # Panics
/// If `b` is outside the batch.
pub fn task_maps(tasks: &[TaskOutput], b: usize) -> Vec<TaskMaps> {
    let host = |t: &Tensor<4>| -> Vec<f32> {
        t.clone()
            .narrow(0, b, 1)
            .into_data()
            .try_into_vec::<f32>()
            .expect("invariant: f32 head maps")
    };
    tasks
        .iter()
        .map(|t| {
            let [_, num_classes, height, width] = t.heatmap.dims();
            TaskMaps {
                height,
                width,
                num_classes,
                heatmap: host(&t.heatmap),
                reg: host(&t.reg),
                z: host(&t.height),
                dim: host(&t.dim),
                rot: host(&t.rot),
                vel: host(&t.vel),
            }
        })
        .collect()
}
