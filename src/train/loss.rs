//! The CenterHead loss, as BEVHeight `BEVHeightHead.loss` (mmdet3d CenterHead with BEVDepth's
//! normalisation), per task, summed over tasks:
//!
//! ```text
//! p        = clamp(σ(heatmap_logits), 1e-4, 1 − 1e-4)                        (clip_sigmoid)
//! focal    = Σ [t = 1]·(−ln p)·(1 − p)^α + (1 − t)^γ·(−ln(1 − p))·p^α   α = 2, γ = 4
//! loss_hm  = focal / max(1, #(t = 1))
//! pred     = cat(reg, height, dim, rot, vel)[ind]                  gathered at the box cells
//! loss_box = 0.25 · Σ |pred − anno|·code_weights / max(1e-4, #boxes)
//! ```
//! (mmdet `GaussianFocalLoss` adds 1e-12 inside both logs; with `p` clipped to `[1e-4, 1 − 1e-4]`
//! that changes nothing at f32 precision and is kept for fidelity.)

use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Int, Tensor, TensorData};

use super::height_labels::HeightTargets;
use super::targets::{TargetConfig, TaskTargets};
use crate::model::TaskOutput;

/// Weight of the heatmap loss (`loss_cls.loss_weight`).
pub const HEATMAP_WEIGHT: f32 = 1.0;
/// Weight of the regression loss (`loss_bbox.loss_weight`).
pub const BBOX_WEIGHT: f32 = 0.25;
/// Focal-loss α (mmdet default).
pub const FOCAL_ALPHA: f32 = 2.0;
/// Focal-loss γ (mmdet default).
pub const FOCAL_GAMMA: f32 = 4.0;

/// mmdet3d `clip_sigmoid`: `clamp(σ(x), 1e-4, 1 − 1e-4)`.
pub fn clip_sigmoid(x: Tensor<4>) -> Tensor<4> {
    sigmoid(x).clamp(1e-4, 1.0 - 1e-4)
}

/// Un-normalised mmdet `gaussian_focal_loss` summed over every element.
///
/// # Shapes
/// - `pred`: probabilities `[batch, c, H, W]`; `target`: gaussian heatmap, same shape
/// - output: `[1]`
pub fn gaussian_focal_loss_sum(
    pred: Tensor<4>,
    target: Tensor<4>,
    alpha: f32,
    gamma: f32,
) -> Tensor<1> {
    let eps = 1e-12;
    let pos = target.clone().equal_elem(1.0).float();
    let neg_w = target.neg().add_scalar(1.0).powf_scalar(gamma);
    let one_minus = pred.clone().neg().add_scalar(1.0);
    let pos_loss =
        pred.clone().add_scalar(eps).log().neg() * one_minus.clone().powf_scalar(alpha) * pos;
    let neg_loss = one_minus.add_scalar(eps).log().neg() * pred.powf_scalar(alpha) * neg_w;
    (pos_loss + neg_loss).sum()
}

/// The height loss ([BHP] `get_height_loss`, after BEVDepth's `get_depth_loss`): binary
/// cross-entropy between the height distribution and each labelled cell's target (one-hot
/// under the official rule), summed over the bins and averaged over the labelled cells (`prob`
/// clamped to `[1e-6, 1 − 1e-6]` inside the logs). `targets[b]` is image `b`'s; `None`: no
/// labelled cell.
///
/// # Shapes
/// - `prob`: softmax over the height bins `[batch, D, fH, fW]` → `[1]`
///
/// # Panics
/// If a target's bins or cells differ from `prob`'s.
pub fn height_bce(prob: Tensor<4>, targets: &[Option<&HeightTargets>]) -> Tensor<1> {
    let [b, d, h, w] = prob.dims();
    let device = prob.device();
    let hw = h * w;
    let mut one_hot = vec![0f32; b * d * hw];
    let mut mask = vec![0f32; b * hw];
    for (img, t) in targets.iter().enumerate() {
        let Some(t) = t else { continue };
        assert_eq!(
            (t.bins, t.cells),
            (d, hw),
            "height targets of the bins and cells"
        );
        one_hot[img * d * hw..(img + 1) * d * hw].copy_from_slice(&t.share);
        for cell in 0..hw {
            if t.is_labelled(cell) {
                mask[img * hw + cell] = 1.0;
            }
        }
    }
    let labelled = mask.iter().filter(|&&m| m > 0.0).count();
    let y = Tensor::<4>::from_data(TensorData::new(one_hot, [b, d, h, w]), &device);
    let mask = Tensor::<4>::from_data(TensorData::new(mask, [b, 1, h, w]), &device);
    let p = prob.clamp(1e-6, 1.0 - 1e-6);
    let bce = (y.clone() * p.clone().log()
        + y.neg().add_scalar(1.0) * p.neg().add_scalar(1.0).log())
    .neg();
    (bce * mask).sum().div_scalar(labelled.max(1) as f32)
}

/// Weighted L1 summed over every element: `Σ |pred − target| · weight`.
///
/// # Shapes
/// - `pred`, `target`, `weight`: `[n, 10]` → `[1]`
pub fn weighted_l1_sum(pred: Tensor<2>, target: Tensor<2>, weight: Tensor<2>) -> Tensor<1> {
    ((pred - target).abs() * weight).sum()
}

/// The loss of one batch, total and per task.
#[derive(Debug, Clone)]
pub struct HeadLoss {
    /// `Σ_task (loss_hm + loss_box)`, the tensor to back-propagate, `[1]`.
    pub total: Tensor<1>,
    /// `loss_hm` of each task (host copy).
    pub heatmap: Vec<f32>,
    /// `loss_box` of each task, weight 0.25 included (host copy).
    pub bbox: Vec<f32>,
}

/// The targets of one task stacked over a batch, on the device.
struct TaskBatch {
    heatmap: Tensor<4>,
    num_pos: usize,
    /// `b · H · W + ind` of every box, `[n]`.
    gather: Option<Tensor<1, Int>>,
    anno: Option<Tensor<2>>,
    num_boxes: usize,
}

fn stack_task(per_image: &[&TaskTargets], cfg: &TargetConfig, device: &Device) -> TaskBatch {
    let hw = cfg.width * cfg.height;
    let c = per_image.first().map_or(0, |t| t.num_classes);
    let mut heat = Vec::with_capacity(per_image.len() * c * hw);
    let mut gather = Vec::new();
    let mut anno = Vec::new();
    for (b, t) in per_image.iter().enumerate() {
        heat.extend_from_slice(&t.heatmap);
        gather.extend(t.ind.iter().map(|&i| (b * hw + i) as i64));
        anno.extend(t.anno.iter().flatten().copied());
    }
    let num_pos = heat.iter().filter(|&&v| v == 1.0).count();
    let n = gather.len();
    let shape = [per_image.len(), c, cfg.height, cfg.width];
    TaskBatch {
        heatmap: Tensor::from_data(TensorData::new(heat, shape), device),
        num_pos,
        gather: (n > 0).then(|| Tensor::from_data(TensorData::new(gather, [n]), device)),
        anno: (n > 0).then(|| Tensor::from_data(TensorData::new(anno, [n, 10]), device)),
        num_boxes: n,
    }
}

/// The CenterHead loss of a batch: `outputs` are the head maps, `targets[b][t]` the targets of
/// image `b`, task `t` (from [`build_targets`](super::targets::build_targets)).
///
/// # Panics
/// If the number of tasks or the map sizes of `outputs` and `targets` disagree.
pub fn center_head_loss(
    outputs: &[TaskOutput],
    targets: &[Vec<TaskTargets>],
    cfg: &TargetConfig,
) -> HeadLoss {
    assert_eq!(outputs.len(), cfg.tasks.len(), "one output per task");
    let device = outputs[0].heatmap.device();
    let mut total: Option<Tensor<1>> = None;
    let (mut hm_parts, mut box_parts) = (Vec::new(), Vec::new());
    let weights: Vec<f32> = cfg.code_weights.to_vec();
    for (t, out) in outputs.iter().enumerate() {
        let per_image: Vec<&TaskTargets> = targets.iter().map(|img| &img[t]).collect();
        let batch = stack_task(&per_image, cfg, &device);
        assert_eq!(out.heatmap.dims(), batch.heatmap.dims(), "heatmap shape");
        let pred = clip_sigmoid(out.heatmap.clone());
        let hm = gaussian_focal_loss_sum(pred, batch.heatmap, FOCAL_ALPHA, FOCAL_GAMMA)
            .div_scalar(batch.num_pos.max(1) as f32)
            .mul_scalar(HEATMAP_WEIGHT);
        let mut task_loss = hm.clone();
        hm_parts.push(hm.into_scalar::<f32>());
        match (batch.gather, batch.anno) {
            (Some(idx), Some(anno)) => {
                let [b, _, h, w] = out.reg.dims();
                // [batch, 10, H, W] → [batch·H·W, 10], then the rows of the boxes.
                let pred = Tensor::cat(
                    vec![
                        out.reg.clone(),
                        out.height.clone(),
                        out.dim.clone(),
                        out.rot.clone(),
                        out.vel.clone(),
                    ],
                    1,
                )
                .permute([0, 2, 3, 1])
                .reshape([b * h * w, 10])
                .select(0, idx);
                let n = batch.num_boxes;
                let wts = Tensor::<1>::from_data(TensorData::new(weights.clone(), [10]), &device)
                    .unsqueeze_dim::<2>(0)
                    .expand([n, 10]);
                let bx = weighted_l1_sum(pred, anno, wts)
                    .div_scalar((n as f32).max(1e-4))
                    .mul_scalar(BBOX_WEIGHT);
                box_parts.push(bx.clone().into_scalar::<f32>());
                task_loss = task_loss + bx;
            }
            _ => box_parts.push(0.0),
        }
        total = Some(match total {
            Some(acc) => acc + task_loss,
            None => task_loss,
        });
    }
    HeadLoss {
        total: total.expect("invariant: at least one task"),
        heatmap: hm_parts,
        bbox: box_parts,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t4(v: Vec<f32>, shape: [usize; 4]) -> Tensor<4> {
        Tensor::from_data(TensorData::new(v, shape), &Device::flex())
    }

    #[test]
    fn focal_loss_matches_hand_computed_values() {
        // One positive (t = 1, p = 0.8), one inside a gaussian (t = 0.5, p = 0.3) and one
        // background cell (t = 0, p = 0.1):
        //   −ln 0.8 · 0.2² = 0.0089257;  −ln 0.7 · 0.3² · 0.5⁴ = 0.0020063;  −ln 0.9 · 0.1² = 0.0010536
        let pred = t4(vec![0.8, 0.3, 0.1], [1, 1, 1, 3]);
        let target = t4(vec![1.0, 0.5, 0.0], [1, 1, 1, 3]);
        let got = gaussian_focal_loss_sum(pred, target, 2.0, 4.0).into_scalar::<f32>();
        assert!(
            (got - (0.0089257 + 0.0020063 + 0.0010536)).abs() < 1e-6,
            "{got}"
        );
    }

    #[test]
    fn height_bce_sums_the_bins_and_averages_the_labelled_cells() {
        // Two bins, three cells: (0.7, 0.3) labelled 0, (0.2, 0.8) labelled 1, the third
        // unlabelled. Cell losses: −ln 0.7 − ln 0.7 and −ln 0.8 − ln 0.8; mean over 2 cells.
        let prob = t4(vec![0.7, 0.2, 0.5, 0.3, 0.8, 0.5], [1, 2, 1, 3]);
        let t = HeightTargets {
            bins: 2,
            cells: 3,
            share: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        };
        let got = height_bce(prob.clone(), &[Some(&t)]).into_scalar::<f32>();
        let want = (-2.0 * 0.7f32.ln() - 2.0 * 0.8f32.ln()) / 2.0;
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        // A soft target (first cell half and half): −(½ ln 0.7 + ½ ln 0.3) twice.
        let soft = HeightTargets {
            share: vec![0.5, 0.0, 0.0, 0.5, 1.0, 0.0],
            ..t.clone()
        };
        let got = height_bce(prob, &[Some(&soft)]).into_scalar::<f32>();
        let want = (-(0.7f32.ln() + 0.3f32.ln()) - 2.0 * 0.8f32.ln()) / 2.0;
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        // No labelled cell: zero, not NaN.
        let prob = t4(vec![0.5; 6], [1, 2, 1, 3]);
        assert_eq!(height_bce(prob, &[None]).into_scalar::<f32>(), 0.0);
    }

    #[test]
    fn clip_sigmoid_clamps_both_ends() {
        let v = clip_sigmoid(t4(vec![-30.0, 0.0, 30.0], [1, 1, 1, 3]))
            .into_data()
            .try_into_vec::<f32>()
            .expect("f32");
        assert_eq!(v, vec![1e-4, 0.5, 1.0 - 1e-4]);
    }

    #[test]
    fn head_loss_normalises_by_positives_and_boxes() {
        // A 1-class task on a 1×2 map. Heatmap logits 0 (p = 0.5) on both cells, targets [1, 0]:
        //   focal = −ln 0.5 · 0.25 + −ln 0.5 · 0.25 = 0.3465736; one positive → loss_hm = 0.3465736.
        // One box at cell 1 with anno = 0 except ln-dims 1 and velocities 2; predictions 0:
        //   L1 = 3·1 (dims) + 2·0.5·2 (vel, code weight 0.5) = 5; one box → 0.25 · 5 = 1.25.
        let cfg = TargetConfig {
            width: 2,
            height: 1,
            voxel_size: [0.2, 0.2],
            out_size_factor: 4,
            pc_range: [0.0, 0.0],
            gaussian_overlap: 0.1,
            min_radius: 2,
            max_objs: 500,
            code_weights: super::super::targets::OFFICIAL_CODE_WEIGHTS,
            tasks: vec![vec!["car".into()]],
            height_loss: None,
            height_rule: crate::train::height_labels::HeightRule::Lowest,
        };
        let zeros = |c: usize| t4(vec![0.0; 2 * c], [1, c, 1, 2]);
        let out = TaskOutput {
            reg: zeros(2),
            height: zeros(1),
            dim: zeros(3),
            rot: zeros(2),
            vel: zeros(2),
            heatmap: zeros(1),
        };
        let targets = vec![vec![TaskTargets {
            num_classes: 1,
            heatmap: vec![1.0, 0.0],
            ind: vec![1],
            anno: vec![[0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 2.0, 2.0]],
        }]];
        let loss = center_head_loss(&[out], &targets, &cfg);
        assert!(
            (loss.heatmap[0] - 0.3465736).abs() < 1e-6,
            "{:?}",
            loss.heatmap
        );
        assert!((loss.bbox[0] - 1.25).abs() < 1e-6, "{:?}", loss.bbox);
        let total = loss.total.into_scalar::<f32>();
        assert!((total - (0.3465736 + 1.25)).abs() < 1e-5, "{total}");
    }
}
