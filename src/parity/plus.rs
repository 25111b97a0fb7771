//! Parity of the depth-carrying model types (BEVHeight++ `model_type 2`, BEVDepth
//! `model_type 0`) against a golden in the official BEVHeight_Plus tensor layout.
//!
//! Names recognised: `frustum` (height bins), `frustum_depth.d_column` (`frustum_depth[:, 0, 0]`),
//! `frustum_depth.plane0` (`frustum_depth[0]`), `mlp_input_raw`, `geom_xyz_height` (full) and
//! `geom_xyz_depth[.every7th_bin]`, `height_net_out` (`[depth | height | context]` or
//! `[depth | context]`), `bev_h`, `bev_d`, `bev_fused`, `bev_feat` — each full or as
//! `.crop_y48_80_x0_32` (`[C, 32, 32]`, rows = y), `.sum_over_hw` (`[1, C]`), `.sum_over_c`
//! (`[1, H, W]`) — `head.task{t}.{heatmap,reg,height,dim,rot,vel}`, `prenms.*`, `boxes.*`.
//!
//! Every row runs end to end from `img_input` (these goldens hold no intermediate to feed a
//! stage) and is held to the README tolerances: feature maps and head maps as in
//! [`super`], sums over many elements `1e-4·max(1, |ref|)` too (their float32 summation error
//! is far below that at these sizes).

use anyhow::Result;
use burn::tensor::{Device, Tensor, TensorData};

use super::boxes::{BoxRule, SetResult, compare_boxes};
use super::golden::{HostTensor, Tensors};
use super::rows::{Row, compare, compare_values};
use super::{GoldenCamera, geom_points_row};
use crate::geometry::{BinSpec, Frustum, LiftKind, build_table};
use crate::model::config::ModelType;
use crate::model::fused::{FusedBevHeight, is_flex_inference};
use crate::model::{BevHeight, ModelConfig, PoolIndex, task_maps};

/// The rows and box sets of one BEVHeight++ / BEVDepth golden.
pub(super) struct PlusParity {
    /// Tensor rows.
    pub rows: Vec<Row>,
    /// Box sets.
    pub sets: Vec<SetResult>,
    /// Box problems.
    pub problems: Vec<String>,
}

/// `[C, 32, 32]` crop at rows 48..80, columns 0..32 of a `[1, C, H, W]` map.
fn crop_y48_80_x0_32(bev: &Tensor<4>) -> Option<Tensor<3>> {
    let [_, c, h, w] = bev.dims();
    (h >= 80 && w >= 32).then(|| {
        bev.clone()
            .slice([0..1, 0..c, 48..80, 0..32])
            .reshape([c, 32, 32])
    })
}

/// Compares a BEV map in every form the golden holds it.
fn bev_rows(rows: &mut Vec<Row>, g: &Tensors, prefix: &str, name: &str, bev: &Tensor<4>) {
    let [_, c, h, w] = bev.dims();
    if let Some(want) = g.get(name) {
        rows.push(compare(&format!("{prefix}e2e {name}"), bev, want, 1e-4).e2e());
    }
    let key = format!("{name}.crop_y48_80_x0_32");
    if let Some(want) = g.get(&key) {
        match crop_y48_80_x0_32(bev) {
            Some(crop) => {
                rows.push(compare(&format!("{prefix}e2e {key}"), &crop, want, 1e-4).e2e())
            }
            None => rows.push(Row {
                name: format!("{prefix}e2e {key}"),
                shape: want.shape.clone(),
                max_abs: f32::INFINITY,
                max_scaled: f32::INFINITY,
                tol: 1e-4,
                bound: 1e-4,
                problem: Some(format!("our map is {h}×{w}, smaller than the crop")),
            }),
        }
    }
    let key = format!("{name}.sum_over_hw");
    if let Some(want) = g.get(&key) {
        let sum: Tensor<2> = bev.clone().sum_dim(3).sum_dim(2).reshape([1, c]);
        rows.push(compare(&format!("{prefix}e2e {key}"), &sum, want, 1e-4).e2e());
    }
    let key = format!("{name}.sum_over_c");
    if let Some(want) = g.get(&key) {
        let sum: Tensor<3> = bev.clone().sum_dim(1).reshape([1, h, w]);
        rows.push(compare(&format!("{prefix}e2e {key}"), &sum, want, 1e-4).e2e());
    }
}

/// The depth frustum's per-bin column at pixel (0, 0) and its first plane, from the official
/// `[D, fH, fW, 4]` buffer.
fn depth_frustum_views(frustum: &Frustum) -> (Vec<f32>, Vec<f32>) {
    let buf = frustum.to_official_buffer();
    let s = frustum.shape();
    let plane = s.rows * s.cols * 4;
    let column = (0..s.bins)
        .flat_map(|b| buf[b * plane..b * plane + 4].iter().copied())
        .collect();
    (column, buf[..plane].to_vec())
}

/// Runs the comparison for a model whose `cfg.model_type` is BEVHeight++ or BEVDepth.
///
/// # Errors
/// When golden box tensors are malformed.
pub(super) fn run(
    cfg: &ModelConfig,
    model: &BevHeight,
    g: &Tensors,
    gfile: &std::path::Path,
    img: &HostTensor,
    calibration: &GoldenCamera,
    device: &Device,
) -> Result<PlusParity> {
    let geo = cfg.geometry_config();
    // Would the official voxel index (truncation toward zero) keep this golden point?
    let inside = |p: &[f64]| {
        let axes = [&geo.grid.x, &geo.grid.y, &geo.grid.z];
        p.iter().zip(axes).all(|(&v, a)| {
            let i = ((v - a.lower) / a.step).trunc();
            v.is_finite() && i >= 0.0 && i < a.cells() as f64
        })
    };
    let mut rows = Vec::new();
    let frustums: Vec<Frustum> = geo
        .lifts
        .iter()
        .map(|spec| Frustum::new(geo.input_width, geo.input_height, geo.stride, spec))
        .collect();
    for (spec, frustum) in geo.lifts.iter().zip(&frustums) {
        match spec {
            BinSpec::Height { .. } => {
                if let Some(want) = g.get("frustum") {
                    let buf = frustum.to_official_buffer();
                    let shape = [buf.len() / 4, 4];
                    rows.push(compare_values("frustum (height)", &shape, &buf, want, 1e-4));
                }
                if let Some(want) = g.get("geom_xyz_height") {
                    rows.push(geom_points_row(
                        "geom_xyz_height",
                        frustum,
                        want,
                        1,
                        |u, v, h| calibration.camera.lift_height(u, v, h),
                        |_, p| inside(p),
                    ));
                }
            }
            BinSpec::Depth { .. } => {
                let (column, plane) = depth_frustum_views(frustum);
                if let Some(want) = g.get("frustum_depth.d_column") {
                    rows.push(compare_values(
                        "frustum_depth.d_column",
                        &[column.len() / 4, 4],
                        &column,
                        want,
                        1e-4,
                    ));
                }
                if let Some(want) = g.get("frustum_depth.plane0") {
                    rows.push(compare_values(
                        "frustum_depth.plane0",
                        &[plane.len() / 4, 4],
                        &plane,
                        want,
                        1e-4,
                    ));
                }
                for (key, every) in [("geom_xyz_depth", 1), ("geom_xyz_depth.every7th_bin", 7)] {
                    if let Some(want) = g.get(key) {
                        rows.push(geom_points_row(
                            key,
                            frustum,
                            want,
                            every,
                            |u, v, d| calibration.camera.lift_depth(u, v, d),
                            |_, p| inside(p),
                        ));
                    }
                }
            }
        }
    }
    if let Some(want) = g.get("mlp_input_raw") {
        rows.push(compare_values(
            "mlp_input_raw",
            &[1, 27],
            &calibration.mlp_input,
            want,
            1e-6,
        ));
    }

    let pools: Vec<PoolIndex> = geo
        .lifts
        .iter()
        .zip(&frustums)
        .map(|(spec, frustum)| {
            let kind = if spec.is_height() {
                LiftKind::Height
            } else {
                LiftKind::Depth
            };
            PoolIndex::new(
                &build_table(&calibration.camera, frustum, &geo.grid, kind),
                device,
            )
        })
        .collect();
    let (h, w) = (cfg.input.height, cfg.input.width);
    let img: Tensor<4> = Tensor::from_data(TensorData::new(img.f32s.clone(), [1, 3, h, w]), device);
    let mlp: Tensor<2> = Tensor::from_data(
        TensorData::new(calibration.mlp_input.to_vec(), [1, 27]),
        device,
    );
    let out = model.forward_lifts(img.clone(), mlp.clone(), &pools);
    // The fused CPU rewrite (what the detector runs on flex) beside the module tree.
    let fused_out = is_flex_inference(device)
        .then(|| FusedBevHeight::new(model).forward_lifts(img, mlp, &pools));
    let mut outs = vec![("", &out)];
    if let Some(o) = &fused_out {
        outs.push(("fused ", o));
    }
    let mut sets = Vec::new();
    let mut problems = Vec::new();
    // Every row here is downstream of the HeightNet ASPP: asserted at the end-to-end bound
    // (super::E2E_TOL), as the BEVHeight golden's end-to-end rows.
    for (prefix, out) in &outs {
        if let Some(want) = g.get("height_net_out") {
            let raw = Tensor::cat(
                vec![
                    out.height_net.height_logits.clone(),
                    out.height_net.context.clone(),
                ],
                1,
            );
            rows.push(compare(&format!("{prefix}e2e height_net_out"), &raw, want, 1e-4).e2e());
        }
        if cfg.model_type == ModelType::BevheightPlus {
            bev_rows(&mut rows, g, prefix, "bev_d", &out.bev_lifts[0]);
            bev_rows(&mut rows, g, prefix, "bev_h", &out.bev_lifts[1]);
            bev_rows(&mut rows, g, prefix, "bev_fused", &out.bev_feat);
        } else {
            bev_rows(&mut rows, g, prefix, "bev_feat", &out.bev_feat);
        }
        for (t, task) in out.tasks.iter().enumerate() {
            for (name, map) in task.named() {
                let key = format!("head.task{t}.{name}");
                if let Some(want) = g.get(&key) {
                    rows.push(compare(&format!("{prefix}e2e {key}"), map, want, 2e-4).e2e());
                }
            }
        }
        if g.contains_key("boxes.bboxes") {
            let label = format!("{prefix}e2e");
            let maps = task_maps(&out.tasks, 0);
            for s in compare_boxes(&label, &maps, g, cfg, gfile, &BoxRule::END_TO_END)? {
                problems.extend(s.problems.iter().cloned());
                if !s.diffs.within(&BoxRule::END_TO_END) {
                    problems.push(format!(
                        "{}: field diffs beyond the end-to-end bound: {:?}",
                        s.name, s.diffs
                    ));
                }
                sets.push(s);
            }
        }
    }
    Ok(PlusParity {
        rows,
        sets,
        problems,
    })
}
