//! `eval dair`: a generated DAIR-V2X-I folder (3 frames, the sample calibration) evaluated
//! against detections made from its own labels — perfect, degraded (one box shifted by 3 m,
//! one missing), heading-flipped (the π offset / AOS) — plus malformed labels and the CLI.
//!
//! Each class has ≥ 41 valid ground-truth objects: with fewer, the official R40 rule cannot
//! reach 100 even for perfect detections (it samples one threshold per TP score; AP is the
//! sum of precision at sample points 1..40, over 40).

use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};
use std::process::Command;

use bevheight::data::labels::dair::{DairCalib, DairLabel, read_dair_labels};
use bevheight::eval::dair::{
    DEFAULT_SCORE_THRESHOLD, RoadBox, dair_label_to_road_box, ground_truth_to_kitti,
    prediction_to_kitti, projected_bbox,
};
use bevheight::eval::kitti::{Metric, Overlap};
use bevheight::eval::report::ApKind;
use bevheight::eval::{Class, Report, Sampling, evaluate_dair};
use serde_json::{Value, json};

const FRAMES: [&str; 3] = ["000000", "000001", "000002"];
/// The car shifted by 3 m in the degraded set: frame 0, last row, first column.
const SHIFTED: (usize, usize) = (0, 6 * 6);
/// The car left out of the degraded set: frame 1, first row, fourth column.
const MISSING: (usize, usize) = (1, 3);

fn sample_calib() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/calib/dair-v2x-i/calib"
    ))
}

/// One DAIR label object (centre in virtual-LiDAR coordinates), with its annotated 2D box
/// set to the clipped projection of its corners.
fn object(
    calib: &DairCalib,
    ty: &str,
    centre: [f64; 3],
    lwh: [f64; 3],
    yaw: f64,
    occluded: u8,
) -> Value {
    let b = RoadBox::from_geometric_centre("car", centre, lwh[0], lwh[1], lwh[2], yaw, 1.0);
    let bb = projected_bbox(&b, calib);
    json!({
        "type": ty,
        "truncated_state": 0,
        "occluded_state": occluded,
        "alpha": 0.0,
        "2d_box": {"xmin": bb[0], "ymin": bb[1], "xmax": bb[2], "ymax": bb[3]},
        "3d_dimensions": {"h": lwh[2], "w": lwh[1], "l": lwh[0]},
        "3d_location": {"x": centre[0], "y": centre[1], "z": centre[2]},
        "rotation": yaw,
    })
}

/// Writes the fixture: per frame a grid of 7 rows (x = 28…64 m) × 6 columns
/// (y = −7.5…7.5 m); columns 0 and 3 hold vehicles (Car/Van/Truck/Bus), 1 and 4
/// pedestrians, 2 and 5 cyclists (Cyclist/Tricyclist/Motorcyclist/Barrowlist). Frame 2's
/// last car is a Trafficcone instead (41 cars, 42 pedestrians, 42 cyclists), and frame 0
/// also has a car with `w = 0` (dropped from the ground truth).
fn write_fixture(root: &Path) {
    for sub in ["camera_intrinsic", "virtuallidar_to_camera"] {
        let dir = root.join("calib").join(sub);
        std::fs::create_dir_all(&dir).unwrap();
        for id in FRAMES {
            std::fs::copy(
                sample_calib().join(sub).join("000000.json"),
                dir.join(format!("{id}.json")),
            )
            .unwrap();
        }
    }
    std::fs::create_dir_all(root.join("label/camera")).unwrap();
    let calib = DairCalib::load(root, "000000").unwrap();
    let vehicles = [
        ("Car", [4.4, 1.8, 1.5]),
        ("Van", [4.6, 1.9, 1.9]),
        ("Truck", [4.8, 2.0, 2.4]),
        ("Bus", [4.8, 2.2, 2.8]),
    ];
    let cyclists = ["Cyclist", "Tricyclist", "Motorcyclist", "Barrowlist"];
    for (f, id) in FRAMES.iter().enumerate() {
        let mut objects = Vec::new();
        for r in 0..7 {
            for c in 0..6 {
                let x = 28.0 + 6.0 * r as f64;
                let y = -7.5 + 3.0 * c as f64;
                let yaw = 0.7 * r as f64 - 0.45 * c as f64 + 0.3 * f as f64 - 1.0;
                let occ = ((r + c) % 2) as u8;
                let k = r + c + f;
                let (ty, lwh) = match c % 3 {
                    0 if f == 2 && r == 6 && c == 3 => ("Trafficcone", [0.4, 0.4, 0.7]),
                    0 => vehicles[k % 4],
                    1 => ("Pedestrian", [0.6, 0.6, 1.7]),
                    _ => (cyclists[k % 4], [1.7, 0.6, 1.6]),
                };
                objects.push(object(&calib, ty, [x, y, lwh[2] / 2.0], lwh, yaw, occ));
            }
        }
        if f == 0 {
            objects.push(object(
                &calib,
                "Car",
                [80.0, 0.0, 0.75],
                [4.4, 0.0, 1.5],
                0.0,
                0,
            ));
        }
        std::fs::write(
            root.join("label/camera").join(format!("{id}.json")),
            serde_json::to_string_pretty(&Value::Array(objects)).unwrap(),
        )
        .unwrap();
    }
}

/// Detections made from the labels (untrained types and `w ≤ 0` skipped), distinct scores
/// from 0.99 down; `edit(frame, object index, box)` may change or drop (`false`) a box.
fn predictions(
    root: &Path,
    mut edit: impl FnMut(usize, usize, &mut RoadBox) -> bool,
) -> BTreeMap<String, Vec<RoadBox>> {
    let mut out = BTreeMap::new();
    let mut k = 0;
    for (f, id) in FRAMES.iter().enumerate() {
        let mut boxes = Vec::new();
        for (i, label) in read_dair_labels(root, id).unwrap().iter().enumerate() {
            if label.w <= 0.0 {
                continue;
            }
            let Some(mut b) = dair_label_to_road_box(label, 0.99 - 0.003 * k as f64) else {
                continue;
            };
            k += 1;
            if edit(f, i, &mut b) {
                boxes.push(b);
            }
        }
        out.insert(id.to_string(), boxes);
    }
    out
}

fn write_predictions(path: &Path, preds: &BTreeMap<String, Vec<RoadBox>>) {
    std::fs::write(path, serde_json::to_string(preds).unwrap()).unwrap();
}

fn run(root: &Path, preds: &BTreeMap<String, Vec<RoadBox>>) -> Report {
    let path = root.join("pred.json");
    write_predictions(&path, preds);
    evaluate_dair(root, &path, &Class::DAIR, DEFAULT_SCORE_THRESHOLD).unwrap()
}

fn ap(report: &Report, kind: ApKind, class: usize, overlap: Overlap) -> f64 {
    report
        .ap(Sampling::R40, kind, class, 1, overlap)
        .expect("AP computed")
}

#[track_caller]
fn assert_ap(report: &Report, kind: ApKind, class: usize, overlap: Overlap, expected: f64) {
    let got = ap(report, kind, class, overlap);
    assert!(
        (got - expected).abs() < 1e-6,
        "{kind:?} {:?} {overlap:?} moderate R40: {got} != {expected}",
        Class::DAIR[class]
    );
}

#[test]
fn perfect_detections_give_ap_100() {
    let dir = tempfile::tempdir().unwrap();
    write_fixture(dir.path());
    let report = run(dir.path(), &predictions(dir.path(), |_, _, _| true));
    assert_eq!(report.evaluation.num_frames, 3);
    for class in 0..3 {
        for overlap in Overlap::ALL {
            for metric in Metric::ALL {
                assert_ap(&report, ApKind::Metric(metric), class, overlap, 100.0);
            }
            // GT and prediction alpha come from the same corners: full orientation score
            // despite the π offset in rotation_y.
            assert_ap(&report, ApKind::Aos, class, overlap, 100.0);
        }
    }
}

#[test]
fn shifted_and_missing_car_give_the_r40_value() {
    let dir = tempfile::tempdir().unwrap();
    write_fixture(dir.path());
    let preds = predictions(dir.path(), |f, i, b| {
        if (f, i) == SHIFTED {
            assert!(matches!(b.class.as_str(), "car" | "truck" | "bus"), "{b:?}");
            b.x += 3.0;
            b.score = 0.999;
        }
        (f, i) != MISSING
    });
    let report = run(dir.path(), &preds);
    // By hand: 41 valid cars; 39 TPs, 1 FP (the shifted box, scored highest), 2 FNs.
    // get_thresholds(39 TP scores, 41 GT) keeps all 39 (skip only when
    // (2i+3)/41 < 2i/40, i.e. i > 60). At threshold i: precision (i+1)/(i+2); the running
    // max from the right makes prec[0..=38] = 39/40 and prec[39], prec[40] = 0.
    // AP|R40 = Σ_{i=1..40} prec[i] / 40 · 100 = 38 · (39/40) / 40 · 100 = 92.625.
    let expected: f64 = 38.0 * 39.0 / 40.0 / 40.0 * 100.0;
    assert!((expected - 92.625).abs() < 1e-12);
    for overlap in Overlap::ALL {
        for metric in [Metric::Bev, Metric::Box3d] {
            assert_ap(&report, ApKind::Metric(metric), 0, overlap, expected);
            assert_ap(&report, ApKind::Metric(metric), 1, overlap, 100.0);
            assert_ap(&report, ApKind::Metric(metric), 2, overlap, 100.0);
        }
    }
}

#[test]
fn pi_offset_between_gt_and_prediction_and_its_aos_effect() {
    let dir = tempfile::tempdir().unwrap();
    write_fixture(dir.path());
    // Per object: the prediction's rotation_y is the ground truth's + π, alpha is equal.
    let calib = DairCalib::load(dir.path(), "000001").unwrap();
    let labels: Vec<DairLabel> = read_dair_labels(dir.path(), "000001").unwrap();
    for label in &labels {
        let gt = ground_truth_to_kitti(label, &calib).unwrap();
        let b = dair_label_to_road_box(label, 0.9).unwrap();
        let p = prediction_to_kitti(&b, &calib, DEFAULT_SCORE_THRESHOLD)
            .unwrap()
            .unwrap();
        assert!(
            (p.rotation_y - gt.rotation_y - PI).abs() < 1e-4,
            "{label:?}"
        );
        assert!((p.alpha - gt.alpha).abs() < 1e-4, "{label:?}");
        // A flipped heading cancels the offset in rotation_y but turns alpha by π.
        let mut flipped = b.clone();
        flipped.yaw += PI;
        let q = prediction_to_kitti(&flipped, &calib, DEFAULT_SCORE_THRESHOLD)
            .unwrap()
            .unwrap();
        assert!((q.rotation_y - gt.rotation_y).abs() < 1e-4, "{label:?}");
        let d = q.alpha - gt.alpha;
        assert!((d.cos() + 1.0).abs() < 1e-6, "{label:?}: Δalpha {d}");
    }
    // Whole set with flipped headings: 3D / BEV unchanged (boxes are point-symmetric),
    // AOS (1 + cos Δalpha)/2 = 0 for every match.
    let report = run(
        dir.path(),
        &predictions(dir.path(), |_, _, b| {
            b.yaw += PI;
            true
        }),
    );
    for class in 0..3 {
        for overlap in Overlap::ALL {
            assert_ap(
                &report,
                ApKind::Metric(Metric::Box3d),
                class,
                overlap,
                100.0,
            );
            assert_ap(&report, ApKind::Metric(Metric::Bev), class, overlap, 100.0);
            let aos = ap(&report, ApKind::Aos, class, overlap);
            assert!(aos.abs() < 1e-6, "AOS {aos}");
        }
    }
}

#[test]
fn malformed_label_names_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    write_fixture(dir.path());
    let preds = predictions(dir.path(), |_, _, _| true);
    let path = dir.path().join("label/camera/000001.json");
    let original: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();

    let mut doc = original.clone();
    doc[3]["3d_dimensions"]["w"] = json!("abc");
    std::fs::write(&path, doc.to_string()).unwrap();
    let pred_path = dir.path().join("pred.json");
    write_predictions(&pred_path, &preds);
    let err = evaluate_dair(dir.path(), &pred_path, &Class::DAIR, 0.45).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("label/camera/000001.json")
            && msg.contains("object 3")
            && msg.contains("`3d_dimensions.w`")
            && msg.contains("abc"),
        "{msg}"
    );

    let mut doc = original.clone();
    doc[0].as_object_mut().unwrap().remove("rotation");
    std::fs::write(&path, doc.to_string()).unwrap();
    let msg = evaluate_dair(dir.path(), &pred_path, &Class::DAIR, 0.45)
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("000001.json") && msg.contains("`rotation`") && msg.contains("missing"),
        "{msg}"
    );

    std::fs::write(&path, "[{\"type\": \"Car\",").unwrap();
    let msg = evaluate_dair(dir.path(), &pred_path, &Class::DAIR, 0.45)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("000001.json"), "{msg}");
}

#[test]
fn cli_eval_dair_prints_tables_and_writes_json() {
    let dir = tempfile::tempdir().unwrap();
    write_fixture(dir.path());
    let pred_path = dir.path().join("pred.json");
    write_predictions(&pred_path, &predictions(dir.path(), |_, _, _| true));
    let json_path = dir.path().join("ap.json");
    let output = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args(["eval", "dair", "--root"])
        .arg(dir.path())
        .arg("--pred")
        .arg(&pred_path)
        .arg("--json")
        .arg(&json_path)
        .output()
        .expect("run bevheight");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "stdout:\n{stdout}\nstderr:\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(
        stdout.contains("Car AP|R40@0.70, 0.70, 0.70 (strict)"),
        "{stdout}"
    );
    let json: Value = serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    assert_eq!(json["num_frames"], 3);
    for class in ["Car", "Pedestrian", "Cyclist"] {
        let v = json["R40"]["3d"][class]["moderate"]["loose"]
            .as_f64()
            .unwrap();
        assert!((v - 100.0).abs() < 1e-6, "{class}: {v}");
    }

    // An unknown detection class is an error naming the file and frame.
    let mut bad = predictions(dir.path(), |_, _, _| true);
    bad.get_mut("000002").unwrap()[1].class = "Car".into();
    write_predictions(&pred_path, &bad);
    let output = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args(["eval", "dair", "--root"])
        .arg(dir.path())
        .arg("--pred")
        .arg(&pred_path)
        .output()
        .expect("run bevheight");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(
        stderr.contains("pred.json") && stderr.contains("000002") && stderr.contains("\"Car\""),
        "{stderr}"
    );
}
