//! `bevheight parity` on BEVHeight++ (model_type 2) and BEVDepth (model_type 0) goldens in the
//! official BEVHeight_Plus tensor layout (`tests/fixtures/plus_golden/`, made by
//! `scripts/make_plus_goldens.py` from the PyTorch reference written from the spec, with the
//! official config JSON in the meta file: the network is built from that JSON alone).
//!
//! Every named tensor must be recognised and within the README tolerance; a golden with one
//! value moved, or weights of the other model, must fail and name what differs.

use std::path::{Path, PathBuf};
use std::process::Command;

use bevheight::parity::{ParityInputs, ParityReport, run};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/plus_golden")
        .join(name)
}

fn inputs(model: &str) -> ParityInputs {
    ParityInputs {
        golden: fixture(&format!("{model}_golden.safetensors")),
        meta: fixture(&format!("{model}_meta.json")),
        weights: fixture(&format!("{model}_state_dict.safetensors")),
        input: None,
        backend: bevheight::detector::Backend::Flex,
    }
}

fn parity(inputs: &ParityInputs) -> ParityReport {
    run(inputs).unwrap_or_else(|e| panic!("parity on {}: {e:#}", inputs.golden.display()))
}

/// The compared tensor rows must cover `names` (each as a prefix of a row name), so a golden
/// tensor the command ignored cannot pass silently.
fn assert_covers(report: &ParityReport, names: &[&str]) {
    for name in names {
        assert!(
            report
                .rows
                .iter()
                .any(|r| r.name == *name || r.name.starts_with(&format!("{name} "))),
            "no row for `{name}`; rows: {:?}",
            report.rows.iter().map(|r| &r.name).collect::<Vec<_>>()
        );
    }
}

const SHARED: [&str; 8] = [
    "frustum_depth.d_column",
    "frustum_depth.plane0",
    "geom_xyz_depth.every7th_bin",
    "mlp_input_raw",
    "e2e height_net_out",
    "e2e head.task0.heatmap",
    "e2e head.task1.heatmap",
    "e2e bev_feat.crop_y48_80_x0_32",
];

#[test]
fn bevheight_plus_golden_passes_with_every_tensor_compared() {
    let report = parity(&inputs("bevheight_plus"));
    report.print();
    assert!(report.passed(), "{:?}", report.problems);
    let mut names: Vec<&str> = SHARED[..7].to_vec();
    names.extend([
        "frustum (height)",
        "geom_xyz_height",
        "e2e bev_d.crop_y48_80_x0_32",
        "e2e bev_d.sum_over_hw",
        "e2e bev_d.sum_over_c",
        "e2e bev_h.crop_y48_80_x0_32",
        "e2e bev_h.sum_over_hw",
        "e2e bev_h.sum_over_c",
        "e2e bev_fused.crop_y48_80_x0_32",
        "e2e bev_fused.sum_over_hw",
        "e2e bev_fused.sum_over_c",
    ]);
    assert_covers(&report, &names);
    let sets: Vec<(&str, usize)> = report
        .sets
        .iter()
        .map(|s| (s.name.as_str(), s.matched))
        .collect();
    // Pre-NMS per task and final, for the module tree and the fused rewrite.
    assert_eq!(sets.len(), 6, "{sets:?}");
    assert!(
        report
            .sets
            .iter()
            .all(|s| s.matched > 0 && s.problems.is_empty()),
        "{sets:?}"
    );
}

#[test]
fn bevdepth_golden_passes_with_every_tensor_compared() {
    let report = parity(&inputs("bevdepth"));
    report.print();
    assert!(report.passed(), "{:?}", report.problems);
    let mut names = SHARED.to_vec();
    names.extend(["e2e bev_feat.sum_over_hw", "e2e bev_feat.sum_over_c"]);
    assert_covers(&report, &names);
    assert!(
        report.rows.iter().all(|r| !r.name.contains("bev_h")),
        "BEVDepth has no height BEV"
    );
}

#[test]
fn a_moved_value_or_the_wrong_weights_fail_and_name_the_tensor() {
    let dir = tempfile::tempdir().unwrap();
    // One BEV-crop value moved by 1e-2: only that row (and nothing upstream) fails.
    let edited = dir.path().join("golden.safetensors");
    crate::support::rewrite_safetensors(
        &inputs("bevheight_plus").golden,
        &edited,
        |name, mut v| {
            if name == "bev_h.crop_y48_80_x0_32" {
                v[100] += 1e-2;
            }
            (name.to_owned(), v)
        },
    );
    let report = parity(&ParityInputs {
        golden: edited,
        ..inputs("bevheight_plus")
    });
    assert_eq!(
        report.problems,
        [
            "tensor `e2e bev_h.crop_y48_80_x0_32` beyond its bound",
            "tensor `fused e2e bev_h.crop_y48_80_x0_32` beyond its bound"
        ],
        "{:?}",
        report.problems
    );

    // BEVDepth weights under the BEVHeight++ config: refused at import, naming keys.
    let err = run(&ParityInputs {
        weights: inputs("bevdepth").weights,
        ..inputs("bevheight_plus")
    })
    .expect_err("BEVDepth weights load into BEVHeight++");
    let text = format!("{err:#}");
    assert!(
        text.contains("dh_fusion") || text.contains("shape"),
        "the error should name the missing or misshapen keys: {text}"
    );

    // The command line: exit 0 on the golden, 1 on the edited one.
    let status = |golden: &Path| {
        Command::new(env!("CARGO_BIN_EXE_bevheight"))
            .arg("parity")
            .arg("--golden")
            .arg(golden)
            .arg("--meta")
            .arg(fixture("bevdepth_meta.json"))
            .arg("--weights")
            .arg(fixture("bevdepth_state_dict.safetensors"))
            .output()
            .expect("run bevheight parity")
    };
    let ok = status(&fixture("bevdepth_golden.safetensors"));
    assert_eq!(
        ok.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&ok.stdout)
    );
    assert!(String::from_utf8_lossy(&ok.stdout).contains("parity: OK"));
    let edited = dir.path().join("depth.safetensors");
    crate::support::rewrite_safetensors(
        &fixture("bevdepth_golden.safetensors"),
        &edited,
        |name, mut v| {
            if name == "head.task1.heatmap" {
                v[5000] -= 0.01;
            }
            (name.to_owned(), v)
        },
    );
    let bad = status(&edited);
    assert_eq!(bad.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&bad.stdout).contains("tensor `e2e head.task1.heatmap` beyond"),
        "{}",
        String::from_utf8_lossy(&bad.stdout)
    );
}
