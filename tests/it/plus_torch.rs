//! BEVHeight++ and BEVDepth against a PyTorch reference written from the spec
//! (`scripts/torch_ref/bevheight_plus.py`; fixtures from `scripts/make_plus_fixtures.py` under
//! `tests/fixtures/plus/`, no PyTorch needed here).
//!
//! Per model: the seeded state dict under the official [BHP] keys is imported through
//! `Detector::load` (the BHP-style state-dict import: strict keys, no `frustum*` buffers, bins
//! recomputed); the lift geometry is built by `Detector::geometry` from
//! `calib/roadside_example_matrix.yaml` and compared point by point with the reference's cells;
//! then every intermediate is compared end to end and stage by stage (each stage fed the
//! reference's own input), at the tolerances of the BEVHeight golden test (`src/parity`:
//! feature maps 1e-4, softmaxes 1e-5, head maps 2e-4, as `|Δ| / max(1, |ref|)`), and the box
//! sets by the golden's rule 5 (`parity::boxes::compare_boxes`).

use std::path::{Path, PathBuf};

use bevheight::calib;
use bevheight::detector::Detector;
use bevheight::geometry::{DROPPED, LiftTable};
use bevheight::model::fused::FusedBevHeight;
use bevheight::model::{HeightNetOutput, PoolIndex, task_maps};
use bevheight::parity::boxes::{BoxRule, compare_boxes};
use bevheight::parity::golden::{HostTensor, Tensors, read_all};
use bevheight::parity::rows::{Row, compare, compare_values, print_rows};
use burn::tensor::{Device, Tensor, TensorData};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/plus")
        .join(name)
}

fn tensors(path: &Path) -> Tensors {
    read_all(path).unwrap_or_else(|e| panic!("{e:#}"))
}

fn dev<const D: usize>(t: &HostTensor, device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(t.f32s.clone(), t.shape.clone()), device)
}

/// Dense per-point cells of a lift table (`-1` = dropped), the fixture's layout.
fn dense_cells(table: &LiftTable) -> Vec<i32> {
    let mut cells = vec![-1; table.frustum.len()];
    for (&p, &c) in table.point_index.iter().zip(&table.cell_index) {
        cells[p as usize] = c as i32;
    }
    cells
}

/// Asserts every row, with max |Δ| and the scaled error of each tensor in the message.
fn assert_rows(model: &str, rows: &[Row]) {
    let bad: Vec<String> = rows
        .iter()
        .filter(|r| !r.ok())
        .map(|r| {
            format!(
                "{}: max |Δ| {:.3e}, max |Δ|/max(1,|ref|) {:.3e} > {:.0e}{}",
                r.name,
                r.max_abs,
                r.max_scaled,
                r.bound,
                r.problem
                    .as_deref()
                    .map(|p| format!(" ({p})"))
                    .unwrap_or_default()
            )
        })
        .collect();
    assert!(bad.is_empty(), "{model}: {}", bad.join("; "));
}

/// Compares one model with the reference; returns the tensor rows and the box problems.
fn check(preset: &str, state: &Path) -> (Vec<Row>, Vec<String>) {
    let device = Device::flex();
    let ref_path = fixture(&format!("{preset}_ref.safetensors"));
    let r = tensors(&ref_path);
    let input = tensors(&fixture("input.safetensors"));
    let det = Detector::load(preset, Some(state), &device)
        .unwrap_or_else(|e| panic!("{preset}: state dict import: {e}"));
    let cfg = det.config().clone();
    let model = det.model();
    let calibration = calib::load_complete(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/roadside_example_matrix.yaml"),
    )
    .expect("calibration");
    let geo = det.geometry(&calibration, 1).expect("geometry");
    let plus = geo.tables.len() == 2;

    // Geometry: the MLP input and every frustum point's BEV cell.
    let mut rows = vec![compare_values(
        "mlp_input",
        &[1, 27],
        &geo.mlp_input,
        &input["mlp_input"],
        1e-6,
    )];
    let lift_names: &[&str] = if plus {
        &["depth", "height"]
    } else {
        &["depth"]
    };
    for (table, name) in geo.tables.iter().zip(lift_names) {
        let want = &r[&format!("lift.{name}.cells")].i32s;
        let got = dense_cells(table);
        assert_eq!(got.len(), want.len(), "{preset} lift.{name}: point count");
        let differ = got.iter().zip(want).filter(|(a, b)| a != b).count();
        let kept = want.iter().filter(|&&c| c >= 0).count();
        println!("{preset} lift.{name}: {kept} kept points, {differ} cells differ");
        assert_eq!(
            differ,
            0,
            "{preset} lift.{name}: {differ} of {} points land in other cells",
            want.len()
        );
    }

    // End to end.
    let img: Tensor<4> = dev(&input["input.img"], &device);
    let mlp = Tensor::<2>::from_data(TensorData::new(geo.mlp_input.to_vec(), [1, 27]), &device);
    let pools = det.prepare(&geo).expect("pools");
    let out = model.forward_lifts(img, mlp.clone(), &pools);
    let logits = out.height_net.height_logits.clone();
    rows.push(compare("img_feats", &out.img_feats, &r["img_feats"], 1e-4));
    rows.push(compare("logits", &logits, &r["logits"], 1e-4));
    rows.push(compare(
        "context",
        &out.height_net.context,
        &r["context"],
        1e-4,
    ));
    let depth_prob = if plus {
        out.depth_prob.clone().expect("BEVHeight++ depth prob")
    } else {
        out.height_prob.clone()
    };
    rows.push(compare("depth_prob", &depth_prob, &r["depth_prob"], 1e-5));
    if plus {
        rows.push(compare(
            "height_prob",
            &out.height_prob,
            &r["height_prob"],
            1e-5,
        ));
        rows.push(compare("bev_d", &out.bev_lifts[0], &r["bev_d"], 1e-4));
        rows.push(compare("bev_h", &out.bev_lifts[1], &r["bev_h"], 1e-4));
        rows.push(compare("bev_fused", &out.bev_feat, &r["bev_fused"], 1e-4));
    } else {
        rows.push(compare("bev_feat", &out.bev_feat, &r["bev_feat"], 1e-4));
    }
    let heads = |rows: &mut Vec<Row>, label: &str, tasks: &[bevheight::model::TaskOutput]| {
        for (t, maps) in tasks.iter().enumerate() {
            for (k, m) in [
                ("reg", &maps.reg),
                ("height", &maps.height),
                ("dim", &maps.dim),
                ("rot", &maps.rot),
                ("vel", &maps.vel),
                ("heatmap", &maps.heatmap),
            ] {
                let name = format!("head.task{t}.{k}");
                rows.push(compare(&format!("{name}{label}"), m, &r[&name], 2e-4));
            }
        }
    };
    heads(&mut rows, "", &out.tasks);
    // The fused CPU rewrite the detector runs on flex, against the same reference.
    let fused = FusedBevHeight::new(model).forward_lifts(
        dev(&input["input.img"], &device),
        mlp.clone(),
        &pools,
    );
    rows.push(compare(
        "img_feats (fused)",
        &fused.img_feats,
        &r["img_feats"],
        1e-4,
    ));
    rows.push(compare(
        "logits (fused)",
        &fused.height_net.height_logits,
        &r["logits"],
        1e-4,
    ));
    rows.push(compare(
        "context (fused)",
        &fused.height_net.context,
        &r["context"],
        1e-4,
    ));
    let bev_key = if plus { "bev_fused" } else { "bev_feat" };
    rows.push(compare(
        &format!("{bev_key} (fused)"),
        &fused.bev_feat,
        &r[bev_key],
        1e-4,
    ));
    heads(&mut rows, " (fused)", &fused.tasks);

    // Stages, each fed the reference's own input.
    let ref_out = HeightNetOutput {
        reduce: dev(&r["context"], &device),
        dcn_in: dev(&r["context"], &device),
        dcn_offset: dev(&r["context"], &device),
        dcn_out: dev(&r["context"], &device),
        height_logits: dev(&r["logits"], &device),
        context: dev(&r["context"], &device),
    };
    let ref_pools: Vec<PoolIndex> = geo
        .tables
        .iter()
        .zip(lift_names)
        .map(|(t, name)| {
            let cells = r[&format!("lift.{name}.cells")]
                .i32s
                .iter()
                .map(|&c| if c < 0 { DROPPED } else { c as u32 })
                .collect::<Vec<_>>();
            PoolIndex::new(
                &LiftTable::from_cell_slice(t.frustum, t.nx, t.ny, &cells),
                &device,
            )
        })
        .collect();
    let lift = model.lift_and_pool(&ref_out, &ref_pools);
    let from = " ← ref logits+context";
    if plus {
        rows.push(compare(
            &format!("bev_d{from}"),
            &lift.bev_lifts[0],
            &r["bev_d"],
            1e-4,
        ));
        rows.push(compare(
            &format!("bev_h{from}"),
            &lift.bev_lifts[1],
            &r["bev_h"],
            1e-4,
        ));
        let fusion = model.backbone.dh_fusion.as_ref().expect("fusion module");
        let fused = fusion.forward(dev(&r["bev_d"], &device), dev(&r["bev_h"], &device));
        rows.push(compare(
            "bev_fused ← ref bev_d+bev_h",
            &fused,
            &r["bev_fused"],
            1e-4,
        ));
    } else {
        rows.push(compare(
            &format!("bev_feat{from}"),
            &lift.bev_feat,
            &r["bev_feat"],
            1e-4,
        ));
    }
    let bev_name = if plus { "bev_fused" } else { "bev_feat" };
    let head = model.head.forward(dev(&r[bev_name], &device));
    heads(&mut rows, &format!(" ← ref {bev_name}"), &head);
    print_rows(&rows);

    // Boxes: pre-NMS per task and final, from our head maps end to end.
    let rule = BoxRule {
        centre_m: 1e-3,
        fields: 2e-4,
        yaw_rad: 2e-4,
        score: 1e-5,
    };
    let mut sets = compare_boxes("e2e", &task_maps(&out.tasks, 0), &r, &cfg, &ref_path, &rule)
        .unwrap_or_else(|e| panic!("{e:#}"));
    let fused_maps = task_maps(&fused.tasks, 0);
    sets.extend(
        compare_boxes("fused e2e", &fused_maps, &r, &cfg, &ref_path, &rule)
            .unwrap_or_else(|e| panic!("{e:#}")),
    );
    let mut problems = Vec::new();
    for s in &sets {
        println!(
            "{preset} {}: ref {} ours {} matched {} | z/dims/vel {:.1e}/{:.1e}/{:.1e} yaw {:.1e} \
             score {:.1e}",
            s.name,
            s.golden,
            s.ours,
            s.matched,
            s.diffs.z,
            s.diffs.dims,
            s.diffs.vel,
            s.diffs.yaw,
            s.diffs.score
        );
        for line in &s.unmatched {
            println!("  {line}");
        }
        problems.extend(s.problems.iter().cloned());
        if !s.diffs.within(&rule) {
            problems.push(format!("{}: matched fields differ: {:?}", s.name, s.diffs));
        }
    }
    if sets.last().is_none_or(|s| s.golden == 0) {
        problems.push("the reference has no final boxes".into());
    }
    (rows, problems)
}

fn run(preset: &str, state: &Path) {
    let (rows, problems) = check(preset, state);
    assert_rows(preset, &rows);
    assert!(problems.is_empty(), "{preset}: {}", problems.join("; "));
}

/// The fixture state dict rewritten tensor by tensor (`edit` returns the new key and values).
fn rewritten(
    preset: &str,
    dir: &Path,
    edit: impl Fn(&str, Vec<f32>) -> (String, Vec<f32>),
) -> PathBuf {
    let src = fixture(&format!("{preset}_state.safetensors"));
    let out = dir.join(format!("{preset}_edited.safetensors"));
    crate::support::rewrite_safetensors(&src, &out, edit);
    out
}

#[test]
fn bevheight_plus_matches_the_pytorch_reference() {
    let preset = "bevheight_plus_tiny_ref";
    run(preset, &fixture(&format!("{preset}_state.safetensors")));
}

#[test]
fn bevdepth_matches_the_pytorch_reference() {
    let preset = "bevdepth_tiny_ref";
    run(preset, &fixture(&format!("{preset}_state.safetensors")));
}

/// The same BEVDepth weights under upstream [BD] names (`backbone.depth_net.*`, the final conv
/// as `depth_conv.5`) import to the same network.
#[test]
fn bevdepth_imports_upstream_depth_net_keys() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = rewritten("bevdepth_tiny_ref", dir.path(), |key, v| {
        let key = key
            .replace("height_net.height_layer.", "height_net.depth_conv.5.")
            .replace("height_net.height_", "height_net.depth_")
            .replace("backbone.height_net.", "backbone.depth_net.");
        (key, v)
    });
    run("bevdepth_tiny_ref", &path);
}

/// The comparison can fail: one DHFusion weight scaled by 1.01 moves the fused BEV and
/// everything after it, while the stages before the fusion still agree.
#[test]
fn bevheight_plus_parity_fails_on_a_perturbed_fusion_weight() {
    let preset = "bevheight_plus_tiny_ref";
    let dir = tempfile::tempdir().expect("tempdir");
    let key = "backbone.dh_fusion.fusion_layers.0.cross_attn.sampling_offsets.bias";
    let path = rewritten(preset, dir.path(), |k, v| {
        let v = if k == key {
            v.iter().map(|x| x * 1.01).collect()
        } else {
            v
        };
        (k.to_string(), v)
    });
    let (rows, _) = check(preset, &path);
    let ok = |name: &str| {
        rows.iter()
            .find(|r| r.name == name)
            .unwrap_or_else(|| panic!("no row {name}"))
            .ok()
    };
    for name in ["bev_d", "bev_h", "bev_d ← ref logits+context"] {
        assert!(ok(name), "{name} is upstream of the change");
    }
    for name in [
        "bev_fused",
        "bev_fused ← ref bev_d+bev_h",
        "head.task0.heatmap",
    ] {
        assert!(!ok(name), "{name} must fail with a perturbed fusion weight");
    }
}
