//! The `bevheight calib` and `bench geometry` front doors, run as a user would.

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bevheight"))
}

fn sample(name: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("calib")
        .join(name)
        .display()
        .to_string()
}

#[test]
fn calib_show_prints_pose_height_and_horizon() {
    for file in [
        "roadside_example.yaml",
        "dair-v2x-i/calib/camera_intrinsic/000000.json",
    ] {
        let out = bin()
            .args(["calib", "show", &sample(file)])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let text = String::from_utf8(out.stdout).unwrap();
        assert!(text.contains("pitch 12.000° (down)"), "{text}");
        assert!(text.contains("roll 1.300°"), "{text}");
        assert!(
            text.contains("6.1000 m above the reference plane"),
            "{text}"
        );
        // Horizon: the optical axis is 12° down, so the horizon is fy·tan(12°) ≈ 463 px above cy.
        let row: f64 = text
            .lines()
            .find_map(|l| l.strip_prefix("horizon row: "))
            .and_then(|l| l.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .expect("horizon row line");
        assert!(
            (row - (545.5 - 2176.75 * 12f64.to_radians().tan())).abs() < 15.0,
            "{row}"
        );
    }
}

#[test]
fn calib_check_exits_one_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.yaml");
    std::fs::write(&bad, "image_width: 1920\nimage_height: 1080\ncamera_matrix: [0, 0, 960, 0, 2000, 540, 0, 0, 1]\n").unwrap();
    let out = bin()
        .args(["calib", "check", bad.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("INVALID") && text.contains("camera_matrix") && text.contains("positive"),
        "{text}"
    );
    let good = bin()
        .args(["calib", "check", &sample("camera_info_example.yaml")])
        .output()
        .unwrap();
    assert!(good.status.success());
    assert!(
        String::from_utf8(good.stdout)
            .unwrap()
            .contains("no extrinsics")
    );
}

#[test]
fn bench_geometry_prints_a_table() {
    let out = bin()
        .args(["bench", "geometry", "--iterations", "2"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("| BEVHeight 90 h-bins, 128×128 | 466560 |"),
        "{text}"
    );
    assert!(text.contains("202 d + 80 h bins"), "{text}");
}

/// `bevheight bench model --preset bevheight_synth_tiny` with further arguments.
fn bench_model(args: &[&str]) -> std::process::Output {
    bin()
        .args(["bench", "model", "--preset", "bevheight_synth_tiny"])
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn bench_model_prints_a_row_per_case_and_backend() {
    let out = bench_model(&[
        "--preset",
        "bevheight_synth_tiny@64x96",
        "--backend",
        "flex,cpu",
        "--iterations",
        "1",
        "--warmup",
        "0",
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    let rows = crate::support::table_rows(&text);
    // On flex each case and backend has two rows: the module tree and the fused rewrite.
    assert_eq!(
        rows.len(),
        8,
        "two cases × two backends × two engines: {text}"
    );
    let engines: Vec<&str> = rows.iter().map(|r| r[1]).collect();
    assert_eq!(engines, ["flex", "flex fused"].repeat(4), "{text}");
    assert!(rows.iter().all(|r| r.len() == 9), "{text}");
    assert!(rows[4][0].contains("64x96"), "{text}");
    assert_eq!(text.matches("kept lift points").count(), 2, "{text}");
    for row in &rows {
        let total: f64 = row[8].parse().unwrap();
        assert!(total > 0.0, "{text}");
    }
    // --fused-only: the rewrite alone, one row per case and backend.
    let out = bench_model(&["--fused-only", "--iterations", "1", "--warmup", "0"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    let rows = crate::support::table_rows(&text);
    assert_eq!(rows.len(), 1, "{text}");
    assert_eq!(rows[0][1], "flex fused", "{text}");
}

#[test]
fn bench_frame_and_sgemm_print_their_tables() {
    let out = bin()
        .args([
            "bench",
            "frame",
            "--width",
            "320",
            "--height",
            "180",
            "--iterations",
            "2",
        ])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    let rows = crate::support::table_rows(&text);
    let inputs: Vec<&str> = rows.iter().map(|r| r[0]).collect();
    assert_eq!(inputs, ["bgr8 raw", "rgb8 raw", "JPEG"], "{text}");
    for row in &rows {
        // Four stage columns, each "median (p10–p90)" with a positive total.
        assert_eq!(row.len(), 5, "{text}");
        let total: f64 = row[4].split(' ').next().unwrap().parse().unwrap();
        assert!(total > 0.0, "{text}");
    }
    let out = bin()
        .args(["bench", "sgemm", "--n", "128", "--iterations", "2"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains("GFLOP/s"), "{text}");
}

#[cfg(not(feature = "cuda"))]
#[test]
fn bench_model_on_a_backend_not_built_names_the_feature() {
    let out = bench_model(&["--backend", "cuda"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--features cuda"), "{err}");
}
