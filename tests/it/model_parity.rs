//! Numerical parity of the burn BEVHeight port against the official golden data
//! (`tests/fixtures/official_bevheight`, a copy of the team reference, produced by ADLab-AutoDrive/BEVHeight @ dfc9cba on CPU).
//!
//! The comparison itself is `bevheight parity` (`src/parity/`): these tests run the command as
//! a user would, check that it passes with the official weights and that it fails when the
//! weights are wrong, and cover weight loading and the conditioning that sets
//! `bevheight::parity::E2E_TOL`.

use std::path::Path;
use std::process::Command;

use bevheight::geometry::{FrustumShape, LiftTable};
use bevheight::model::config::ModelConfig;
use bevheight::model::weights::{self, KeyProblem, WeightsError};
use bevheight::model::{BevHeight, PoolIndex};
use bevheight::parity::golden::{HostTensor, Tensors, read_all as read_tensors};
use burn::store::ModuleSnapshot;
use burn::tensor::{Device, Tensor, TensorData};
use safetensors::{Dtype, SafeTensors};

use crate::support::{official as golden, official_state_dict};

fn read_all(file: &str) -> Tensors {
    read_tensors(&golden(file)).unwrap_or_else(|e| panic!("{e:#}"))
}

fn config() -> ModelConfig {
    let text = std::fs::read_to_string(golden("bevheight_meta.json")).expect("golden meta");
    let meta: serde_json::Value = serde_json::from_str(&text).expect("meta JSON");
    ModelConfig::from_official(&meta["config"]).expect("official config")
}

fn to_device<const D: usize>(t: &HostTensor, device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(t.f32s.clone(), t.shape.clone()), device)
}

/// `bevheight parity` on the golden with the given weights.
fn parity_command(weights: &Path) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_bevheight"));
    command
        .args(["parity", "--golden"])
        .arg(golden("bevheight_golden.safetensors"))
        .arg("--meta")
        .arg(golden("bevheight_meta.json"))
        .arg("--weights")
        .arg(weights);
    command
}

/// Runs `bevheight parity` with the given weights; returns (exit code, stdout).
fn parity(weights: &Path) -> (Option<i32>, String) {
    let out = parity_command(weights)
        .arg("--input")
        .arg(golden("input_tensor_288x512.safetensors"))
        .output()
        .expect("run bevheight parity");
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    println!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    (out.status.code(), stdout)
}

/// The row line of a tensor in the parity table.
fn row<'a>(stdout: &'a str, name: &str) -> &'a str {
    stdout
        .lines()
        .find(|l| l.starts_with(name))
        .unwrap_or_else(|| panic!("no row `{name}` in the parity table"))
}

#[cfg(not(feature = "cuda"))]
#[test]
fn parity_on_a_backend_not_built_names_the_feature() {
    let out = parity_command(&official_state_dict())
        .args(["--backend", "cuda"])
        .output()
        .expect("run bevheight parity");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--features cuda"), "{err}");
}

#[test]
fn golden_parity_command_passes_with_the_official_weights() {
    for weights in [golden("bevheight.ckpt"), official_state_dict()] {
        let (code, stdout) = parity(&weights);
        assert_eq!(code, Some(0), "parity with {} failed", weights.display());
        assert!(stdout.contains("parity: OK"));
        // Every recognised golden tensor has a row, each ending in its verdict.
        for name in [
            "frustum (checkpoint buffer)",
            "mlp_input_raw",
            "geom_xyz",
            "geom_voxel_int (39454 kept",
            "img_feats",
            "dcn_out ← golden dcn_in+offset",
            "height_prob ← golden logits",
            "bev_feat ← golden prob+context",
            "head.task5.heatmap ← golden bev",
            "e2e bev_feat",
            "e2e head.task5.vel",
        ] {
            assert!(row(&stdout, name).trim_end().ends_with("yes"), "{name}");
        }
        assert!(
            row(&stdout, "golden-maps boxes").contains("399 golden 399 ours 399 matched"),
            "decode of the golden maps matches all 399 final boxes"
        );
        let e2e = row(&stdout, "e2e boxes ");
        // "e2e boxes   399 golden 398 ours 398 matched | …"
        let matched: usize = e2e
            .split(" ours ")
            .nth(1)
            .and_then(|s| s.split_whitespace().next())
            .and_then(|s| s.parse().ok())
            .expect("matched count");
        assert!(matched >= 397, "e2e: {matched} of 399 final boxes matched");
    }
}

#[test]
fn golden_parity_command_fails_on_wrong_weights() {
    // One weight of the BEV trunk scaled by 1.01: every downstream tensor moves.
    let bytes = std::fs::read(official_state_dict()).expect("state dict");
    let st = SafeTensors::deserialize(&bytes).expect("safetensors");
    let key = "head.trunk.layer1.0.conv1.weight";
    let scaled: Vec<u8> = st
        .tensor(key)
        .expect("trunk weight")
        .data()
        .chunks_exact(4)
        .flat_map(|b| (f32::from_le_bytes(b.try_into().unwrap()) * 1.01).to_le_bytes())
        .collect();
    let original = st.tensor(key).unwrap();
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = st
        .tensors()
        .into_iter()
        .map(|(n, v)| {
            if n == key {
                (
                    n,
                    safetensors::tensor::TensorView::new(
                        Dtype::F32,
                        original.shape().to_vec(),
                        &scaled,
                    )
                    .expect("view"),
                )
            } else {
                (n, v)
            }
        })
        .collect();
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("scaled.safetensors");
    safetensors::serialize_to_file(views, None, &path).expect("write");
    let (code, stdout) = parity(&path);
    assert_eq!(code, Some(1), "parity must fail with perturbed weights");
    assert!(stdout.contains("parity: FAILED"));
    assert!(
        row(&stdout, "head.task0.heatmap ← golden bev")
            .trim_end()
            .ends_with("NO"),
        "the head row from the golden BEV must fail"
    );
    // Stages upstream of the change still pass.
    assert!(row(&stdout, "img_feats").trim_end().ends_with("yes"));
}

/// Measures the conditioning that makes the end-to-end bound necessary: our own height branch
/// amplifies a 1e-7 input change (float32 rounding level) about a thousandfold, to the order of
/// the README's 1e-4. The exact figure depends on the CPU's float kernels (above 1e-4 on earlier
/// sessions' machines, 8.7e-5 on an AMD EPYC), so the bound is a 300-fold amplification.
#[test]
fn height_branch_is_ill_conditioned() {
    let device = Device::flex();
    let cfg = config();
    let g = read_all("bevheight_golden.safetensors");
    let mut model = BevHeight::new(&cfg, &device);
    weights::load_safetensors(&mut model, &cfg, &official_state_dict())
        .unwrap_or_else(|e| panic!("{e}"));
    let hn = &model.backbone.height_net;
    let x: Tensor<4> = to_device(&g["height_net.reduce_conv"], &device);
    let mlp: Tensor<2> = to_device(&g["mlp_input_raw"], &device);
    // Deterministic ±STEP checkerboard perturbation.
    const STEP: f32 = 1e-7;
    let n = x.shape().num_elements();
    let signs: Vec<f32> = (0..n)
        .map(|i| if i % 2 == 0 { STEP } else { -STEP })
        .collect();
    let noise: Tensor<4> = Tensor::from_data(TensorData::new(signs, x.dims()), &device);
    let base = hn.forward_reduced(x.clone(), mlp.clone()).dcn_in;
    let moved = hn.forward_reduced(x + noise, mlp).dcn_in;
    let change: f32 = (base - moved).abs().max().into_scalar();
    println!("dcn_in change under a {STEP:e} input perturbation: {change:.3e}");
    assert!(
        change > 300.0 * STEP,
        "conditioning changed: {change:e}; revisit E2E_TOL"
    );
}

#[test]
fn lightning_ckpt_loads_the_same_weights() {
    let device = Device::flex();
    let cfg = config();
    let mut a = BevHeight::new(&cfg, &device);
    let mut b = BevHeight::new(&cfg, &device);
    let ra = weights::load_safetensors(&mut a, &cfg, &official_state_dict())
        .unwrap_or_else(|e| panic!("{e}"));
    let rb = weights::load_lightning_ckpt(&mut b, &cfg, &golden("bevheight.ckpt"))
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(ra.applied, rb.applied);
    assert_eq!(ra.ignored.len(), rb.ignored.len());
    assert_eq!(
        ra.frustum.as_ref().map(|f| &f.1),
        rb.frustum.as_ref().map(|f| &f.1)
    );
    let ta = a.collect(None, None, true);
    let tb = b.collect(None, None, true);
    assert_eq!(ta.len(), tb.len());
    assert_eq!(ta.len(), ra.applied, "every module tensor was loaded");
    for (x, y) in ta.iter().zip(&tb) {
        assert_eq!(x.name, y.name);
        assert_eq!(
            x.to_bytes().expect("bytes"),
            y.to_bytes().expect("bytes"),
            "{} differs",
            x.name
        );
    }
}

#[test]
fn mismatched_config_names_key_and_both_shapes() {
    let device = Device::flex();
    let mut cfg = config();
    cfg.head.head_conv = 8; // the file has 16
    let mut model = BevHeight::new(&cfg, &device);
    let err = weights::load_safetensors(&mut model, &cfg, &official_state_dict())
        .expect_err("wrong head width must not load");
    let WeightsError::Keys { problems, .. } = &err else {
        panic!("{err}")
    };
    let hit = problems.iter().any(|p| {
        matches!(p, KeyProblem::ShapeMismatch { key, expected, found, .. }
            if key == "head.task_heads.0.reg.0.conv.weight" && expected == &[8, 64, 3, 3] && found == &[16, 64, 3, 3])
    });
    assert!(hit, "{err}");
}

#[test]
fn missing_and_unexpected_keys_are_errors() {
    // Rewrite the state dict without one key and with one extra key.
    let bytes = std::fs::read(official_state_dict()).expect("state dict");
    let st = SafeTensors::deserialize(&bytes).expect("safetensors");
    let drop = "head.shared_conv.bn.running_var";
    let extra = vec![0u8; 8];
    let mut views: Vec<(String, safetensors::tensor::TensorView<'_>)> = st
        .tensors()
        .into_iter()
        .filter(|(n, _)| n != drop)
        .collect();
    views.push((
        "head.bogus.weight".into(),
        safetensors::tensor::TensorView::new(Dtype::F32, vec![2], &extra).expect("view"),
    ));
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("edited.safetensors");
    safetensors::serialize_to_file(views, None, &path).expect("write");

    let device = Device::flex();
    let cfg = config();
    let mut model = BevHeight::new(&cfg, &device);
    let err =
        weights::load_safetensors(&mut model, &cfg, &path).expect_err("edited dict must not load");
    let WeightsError::Keys { problems, .. } = &err else {
        panic!("{err}")
    };
    assert!(
        problems.iter().any(|p| matches!(p, KeyProblem::Missing { path, expected } if path == "head.shared_conv.bn.running_var" && expected == &[64])),
        "{err}"
    );
    assert!(
        problems.iter().any(|p| matches!(p, KeyProblem::Unexpected { key, found } if key == "head.bogus.weight" && found == &[2])),
        "{err}"
    );
    assert_eq!(problems.len(), 2, "{err}");
}

/// Full-size run: the official R50 DAIR network with random weights on a 864×1536 input,
/// through a synthetic lift table, to check every shape of the real configuration (its speed is
/// `bevheight bench model`'s job).
#[test]
fn r50_full_size_forward_shapes() {
    let device = Device::flex();
    let cfg = ModelConfig::r50_dair_v2x_102();
    let model = BevHeight::new(&cfg, &device);
    let (rows, cols) = cfg.feature_size();
    let shape = FrustumShape {
        bins: cfg.bins.count,
        rows,
        cols,
    };
    let (nx, ny) = (cfg.grid.nx(), cfg.grid.ny());
    // Synthetic table: bin b of pixel (r, c) lands in cell (r + b / 3, c) when inside the grid.
    let cells = (0..shape.len()).map(|flat| {
        let (b, r, c) = (flat / (rows * cols), (flat / cols) % rows, flat % cols);
        let y = r + b / 3;
        (y < ny && c < nx).then(|| (y * nx + c) as u32)
    });
    let pool = PoolIndex::new(&LiftTable::from_cells(shape, nx, ny, cells), &device);
    let img = Tensor::<4>::zeros([1, 3, cfg.input.height, cfg.input.width], &device);
    let mlp = Tensor::<2>::zeros([1, 27], &device);
    let out = model.forward(img, mlp, &pool);
    let boxes = model.decode(&out, 0, &cfg.decode);
    assert!(boxes.len() <= cfg.decode.post_max_size * cfg.head.tasks.len());
    assert_eq!(out.img_feats.dims(), [1, 512, 54, 96]);
    assert_eq!(out.height_prob.dims(), [1, 90, 54, 96]);
    assert_eq!(out.bev_feat.dims(), [1, 80, 128, 128]);
    assert_eq!(out.tasks[1].heatmap.dims(), [1, 2, 128, 128]);
}
