//! DHFusion: the BEVHeight++ deformable cross-attention fusion of the depth BEV and the height
//! BEV (spec §2.4, [BHP] `layers/backbones/dh_fusion.py`).
//!
//! Per layer: `DeformAttention` with 2 BEV "queues" (the fixed value embedding and the current
//! query), 8 heads, 1 level, 4 points; then an FFN (`linear1` → ReLU → `linear2`, residual,
//! LayerNorm). Module paths mirror the official state dict:
//! `fusion_layers.{l}.cross_attn.{sampling_offsets, attention_weights, value_proj,
//! output_proj, norm}` and `fusion_layers.{l}.{linear1, linear2, norm}`. Dropout is identity
//! at inference.
//!
//! Conventions reproduced exactly:
//! - sine positional encoding of an all-zero mask, `num_feats = C/2`, normalised
//!   (`(i + 1)/(H + 1e-6)·2π`), channels `[pos_y | pos_x]`, each interleaved sin/cos;
//! - tokens are BEV cells in row-major (y then x) order; reference points
//!   `((x + 0.5)/W, (y + 0.5)/H)`; offsets are divided by `(W, H)`;
//! - sampling is `grid_sample(2·loc − 1)`, bilinear, zero padding, `align_corners = false`
//!   (mmcv `multi_scale_deformable_attn_pytorch`); the attention softmax is over the 4 points;
//!   the two queues' outputs are averaged;
//! - the batch quirk of the official stack/reshape: the first-queue features concatenated to the
//!   query are `stack[:B]` of the interleaved `[b0 value, b0 query, b1 value, …]`, which is the
//!   value embedding only for B = 1 (kept as is).

use burn::module::Module;
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::activation::{relu, softmax};
use burn::tensor::ops::GridSampleOptions;
use burn::tensor::{Device, Tensor, TensorData};

/// Which BEV is the fixed value (sampled) and which the evolving query.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FusionQuery {
    /// Roadside (the official DAIR/Rope3D setting): query = depth BEV, value = height BEV.
    #[default]
    Roadside,
    /// Ego-vehicle: query = height BEV, value = depth BEV.
    Ego,
}

/// DHFusion hyper-parameters (spec §2.4).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DhFusionConfig {
    /// Embedding channels (`bev_dim`, 160 for DAIR).
    pub channels: usize,
    /// Attention heads.
    #[serde(default = "default_heads")]
    pub heads: usize,
    /// Sampling points per head and queue.
    #[serde(default = "default_points")]
    pub points: usize,
    /// Fusion layers.
    #[serde(default = "default_layers")]
    pub layers: usize,
    /// FFN hidden width.
    #[serde(default = "default_ffn")]
    pub ffn_channels: usize,
    /// Which BEV is sampled.
    #[serde(default)]
    pub query: FusionQuery,
}

fn default_heads() -> usize {
    8
}
fn default_points() -> usize {
    4
}
fn default_layers() -> usize {
    3
}
fn default_ffn() -> usize {
    256
}

/// Number of BEV queues of the official DeformAttention.
const QUEUES: usize = 2;

/// The official `DeformAttention` (one level, two queues).
#[derive(Module, Debug)]
pub struct DeformAttention {
    /// `[value | query + pos]` (2C) → heads·queues·points·2 offsets.
    pub sampling_offsets: Linear,
    /// `[value | query + pos]` (2C) → heads·queues·points weights.
    pub attention_weights: Linear,
    /// C → C.
    pub value_proj: Linear,
    /// C → C.
    pub output_proj: Linear,
    /// LayerNorm after the residual.
    pub norm: LayerNorm,
    heads: usize,
    points: usize,
}

/// One fusion layer: cross attention, then the FFN.
#[derive(Module, Debug)]
pub struct DhFusionLayer {
    /// The deformable cross attention.
    pub cross_attn: DeformAttention,
    /// FFN in.
    pub linear1: Linear,
    /// FFN out.
    pub linear2: Linear,
    /// LayerNorm after the FFN residual.
    pub norm: LayerNorm,
}

/// The fusion module (official `backbone.dh_fusion`).
#[derive(Module, Debug)]
pub struct DhFusion {
    /// The layers, applied in order.
    pub fusion_layers: Vec<DhFusionLayer>,
    ego_query: bool,
}

impl DeformAttention {
    fn new(cfg: &DhFusionConfig, device: &Device) -> Self {
        let c = cfg.channels;
        let (h, p) = (cfg.heads, cfg.points);
        Self {
            sampling_offsets: LinearConfig::new(2 * c, h * QUEUES * p * 2).init(device),
            attention_weights: LinearConfig::new(2 * c, h * QUEUES * p).init(device),
            value_proj: LinearConfig::new(c, c).init(device),
            output_proj: LinearConfig::new(c, c).init(device),
            norm: LayerNormConfig::new(c).init(device),
            heads: h,
            points: p,
        }
    }

    /// One attention step.
    ///
    /// # Shapes
    /// - `query`, `value`, `pos`: `[B, H·W, C]`; `height`, `width`: the BEV size
    /// - output: `[B, H·W, C]`
    pub fn forward(
        &self,
        query: Tensor<3>,
        value: Tensor<3>,
        pos: Tensor<3>,
        height: usize,
        width: usize,
    ) -> Tensor<3> {
        let [b, n, c] = query.dims();
        let (heads, points) = (self.heads, self.points);
        let dh = c / heads;
        let device = query.device();
        let identity = query.clone();
        // value_stack = stack([value, query], dim=1).reshape(2B, N, C): [b0 v, b0 q, b1 v, …].
        let stack: Tensor<3> =
            Tensor::stack::<4>(vec![value, query.clone()], 1).reshape([2 * b, n, c]);
        let q = query + pos;
        let first = stack.clone().narrow(0, 0, b);
        let q_cat = Tensor::cat(vec![first, q], 2);
        let values = self.value_proj.forward(stack); // [2B, N, C]
        let offsets = self
            .sampling_offsets
            .forward(q_cat.clone())
            .reshape([b, n, heads, QUEUES, points, 2]);
        let attn = softmax(
            self.attention_weights
                .forward(q_cat)
                .reshape([b, n, heads, QUEUES, points]),
            4,
        );
        let reference = reference_points(height, width, &device); // [N, 2] (x, y) normalised
        let normaliser = Tensor::<1>::from_data(
            TensorData::new(vec![width as f32, height as f32], [2]),
            &device,
        )
        .reshape([1, 1, 1, 1, 2]);
        let mut sum: Option<Tensor<3>> = None;
        for k in 0..QUEUES {
            // Queue k of batch i is row 2i + k of the stack.
            let idx: Vec<i64> = (0..b).map(|i| (2 * i + k) as i64).collect();
            let idx = Tensor::<1, burn::tensor::Int>::from_data(TensorData::new(idx, [b]), &device);
            let v = values.clone().select(0, idx); // [B, N, C]
            let v = v
                .reshape([b, height, width, heads, dh])
                .permute([0, 3, 4, 1, 2])
                .reshape([b * heads, dh, height, width]);
            let off = offsets
                .clone()
                .narrow(3, k, 1)
                .reshape([b, n, heads, points, 2]);
            let loc = reference.clone().reshape([1, n, 1, 1, 2]) + off / normaliser.clone();
            let grid =
                (loc * 2.0 - 1.0)
                    .permute([0, 2, 1, 3, 4])
                    .reshape([b * heads, n, points, 2]);
            let sampled = v.grid_sample_2d(grid, GridSampleOptions::default()); // [B·h, dh, N, P]
            let w = attn
                .clone()
                .narrow(3, k, 1)
                .reshape([b, n, heads, points])
                .permute([0, 2, 1, 3])
                .reshape([b * heads, 1, n, points]);
            let out: Tensor<3> = (sampled * w)
                .sum_dim(3)
                .reshape([b, heads, dh, n])
                .permute([0, 3, 1, 2])
                .reshape([b, n, c]);
            sum = Some(match sum {
                Some(s) => s + out,
                None => out,
            });
        }
        let mean = sum.expect("invariant: two queues") / QUEUES as f32;
        self.norm.forward(self.output_proj.forward(mean) + identity)
    }
}

/// Normalised reference points `((x + 0.5)/W, (y + 0.5)/H)` of every cell, row-major: `[H·W, 2]`.
pub fn reference_points(height: usize, width: usize, device: &Device) -> Tensor<2> {
    let mut v = Vec::with_capacity(height * width * 2);
    for y in 0..height {
        for x in 0..width {
            v.push((x as f32 + 0.5) / width as f32);
            v.push((y as f32 + 0.5) / height as f32);
        }
    }
    Tensor::from_data(TensorData::new(v, [height * width, 2]), device)
}

/// The mmdet `SinePositionalEncoding(num_feats = C/2, normalize = True)` of an all-zero mask,
/// flattened to tokens: `[H·W, C]` with channels `[pos_y | pos_x]`.
pub fn sine_positional_encoding(
    height: usize,
    width: usize,
    channels: usize,
    device: &Device,
) -> Tensor<2> {
    let feats = channels / 2;
    let (eps, scale, temperature) = (1e-6f32, 2.0 * std::f32::consts::PI, 10000f32);
    let dim_t: Vec<f32> = (0..feats)
        .map(|k| temperature.powf(2.0 * (k / 2) as f32 / feats as f32))
        .collect();
    let encode = |embed: f32, out: &mut Vec<f32>| {
        for (k, d) in dim_t.iter().enumerate() {
            let a = embed / d;
            out.push(if k % 2 == 0 { a.sin() } else { a.cos() });
        }
    };
    let mut v = Vec::with_capacity(height * width * channels);
    for y in 0..height {
        let y_embed = (y as f32 + 1.0) / (height as f32 + eps) * scale;
        for x in 0..width {
            let x_embed = (x as f32 + 1.0) / (width as f32 + eps) * scale;
            encode(y_embed, &mut v);
            encode(x_embed, &mut v);
        }
    }
    Tensor::from_data(TensorData::new(v, [height * width, 2 * feats]), device)
}

impl DhFusion {
    /// Builds the module with random weights.
    pub fn new(cfg: &DhFusionConfig, device: &Device) -> Self {
        Self {
            fusion_layers: (0..cfg.layers)
                .map(|_| DhFusionLayer {
                    cross_attn: DeformAttention::new(cfg, device),
                    linear1: LinearConfig::new(cfg.channels, cfg.ffn_channels).init(device),
                    linear2: LinearConfig::new(cfg.ffn_channels, cfg.channels).init(device),
                    norm: LayerNormConfig::new(cfg.channels).init(device),
                })
                .collect(),
            ego_query: cfg.query == FusionQuery::Ego,
        }
    }

    /// Fuses the two BEVs.
    ///
    /// # Shapes
    /// - `bev_depth`, `bev_height`: `[B, C, H, W]`
    /// - output: `[B, C, H, W]`
    pub fn forward(&self, bev_depth: Tensor<4>, bev_height: Tensor<4>) -> Tensor<4> {
        let [b, c, h, w] = bev_depth.dims();
        let tokens = |t: Tensor<4>| t.permute([0, 2, 3, 1]).reshape([b, h * w, c]);
        let (query, value) = if self.ego_query {
            (tokens(bev_height), tokens(bev_depth))
        } else {
            (tokens(bev_depth), tokens(bev_height))
        };
        let pos = sine_positional_encoding(h, w, c, &query.device())
            .unsqueeze_dim::<3>(0)
            .repeat_dim(0, b);
        let mut out = query;
        for layer in &self.fusion_layers {
            let x = layer
                .cross_attn
                .forward(out, value.clone(), pos.clone(), h, w);
            let ffn = layer
                .linear2
                .forward(relu(layer.linear1.forward(x.clone())));
            out = layer.norm.forward(x + ffn);
        }
        out.reshape([b, h, w, c]).permute([0, 3, 1, 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::module::Param;

    fn zero(linear: &mut Linear) {
        let w = linear.weight.val().zeros_like();
        linear.weight = Param::from_tensor(w);
        if let Some(b) = &linear.bias {
            linear.bias = Some(Param::from_tensor(b.val().zeros_like()));
        }
    }

    #[test]
    fn positional_encoding_matches_the_closed_form() {
        let d = Device::flex();
        let pe = sine_positional_encoding(3, 4, 8, &d)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        // Token (y = 1, x = 2): y_embed = 2/3·2π, x_embed = 3/4·2π; dim_t = [1, 1, 100, 100].
        let t = 4 + 2;
        let (ye, xe) = (
            2.0 / 3.0 * std::f32::consts::TAU,
            0.75 * std::f32::consts::TAU,
        );
        let want = [
            ye.sin(),
            ye.cos(),
            (ye / 100.0).sin(),
            (ye / 100.0).cos(),
            xe.sin(),
            xe.cos(),
            (xe / 100.0).sin(),
            (xe / 100.0).cos(),
        ];
        for (k, w) in want.iter().enumerate() {
            assert!(
                (pe[t * 8 + k] - w).abs() < 1e-5,
                "channel {k}: {} vs {w}",
                pe[t * 8 + k]
            );
        }
    }

    #[test]
    fn zero_offsets_sample_each_cell_centre_exactly() {
        // With zero sampling offsets and attention logits, every point samples its own cell
        // centre with weight 1/4 each: the attention output is the mean over the two queues of
        // the projected value and query at that cell. With identity projections the result
        // before the norm is (value + query)/2 + query.
        let d = Device::flex();
        let cfg = DhFusionConfig {
            channels: 16,
            heads: 2,
            points: 4,
            layers: 1,
            ffn_channels: 8,
            query: FusionQuery::Roadside,
        };
        let mut att = DeformAttention::new(&cfg, &d);
        zero(&mut att.sampling_offsets);
        zero(&mut att.attention_weights);
        let eye = Tensor::<2>::eye(16, &d);
        att.value_proj.weight = Param::from_tensor(eye.clone());
        att.value_proj.bias = Some(Param::from_tensor(Tensor::zeros([16], &d)));
        att.output_proj.weight = Param::from_tensor(eye);
        att.output_proj.bias = Some(Param::from_tensor(Tensor::zeros([16], &d)));
        let (h, w) = (3, 5);
        let q = Tensor::<3>::random(
            [1, h * w, 16],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &d,
        );
        let v = Tensor::<3>::random(
            [1, h * w, 16],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &d,
        );
        let pos = sine_positional_encoding(h, w, 16, &d).unsqueeze_dim::<3>(0);
        let got = att.forward(q.clone(), v.clone(), pos, h, w);
        let want = att.norm.forward((v + q.clone()) / 2.0 + q);
        let diff: f32 = (got - want).abs().max().into_scalar();
        assert!(diff < 1e-5, "max |Δ| = {diff}");
    }

    #[test]
    fn fusion_keeps_the_bev_shape() {
        let d = Device::flex();
        let cfg = DhFusionConfig {
            channels: 16,
            heads: 8,
            points: 4,
            layers: 2,
            ffn_channels: 32,
            query: FusionQuery::Roadside,
        };
        let f = DhFusion::new(&cfg, &d);
        let x = Tensor::<4>::random(
            [1, 16, 6, 7],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &d,
        );
        let y = Tensor::<4>::random(
            [1, 16, 6, 7],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &d,
        );
        let out = f.forward(x, y);
        assert_eq!(out.dims(), [1, 16, 6, 7]);
        let v: Vec<f32> = out.into_data().try_to_vec().unwrap();
        assert!(v.iter().all(|x| x.is_finite()));
    }
}
