//! `bevheight eval kitti` end to end on the golden one-frame set, and its error reporting.

use std::path::PathBuf;
use std::process::Command;

use serde_json::Value;

fn tiny() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/kitti_eval/set_e_tiny"
    ))
}

fn bevheight() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bevheight"))
}

#[track_caller]
fn approx(json: &Value, path: &[&str], expected: f64) {
    let mut v = json;
    for key in path {
        v = &v[*key];
    }
    let got = v
        .as_f64()
        .unwrap_or_else(|| panic!("{path:?}: not a number: {v}"));
    assert!(
        (got - expected).abs() < 1e-4,
        "{path:?}: {got} != {expected}"
    );
}

/// Every numeric leaf of `golden` must be in `ours` at the same path, within 1e-4.
fn same_numbers<'a>(golden: &'a Value, ours: &Value, path: &mut Vec<&'a str>, n: &mut usize) {
    match golden {
        Value::Object(map) => {
            for (key, g) in map {
                path.push(key);
                same_numbers(g, ours, path, n);
                path.pop();
            }
        }
        Value::Number(g) => {
            approx(ours, path, g.as_f64().unwrap());
            *n += 1;
        }
        other => panic!("{path:?}: unexpected golden value {other}"),
    }
}

#[test]
fn eval_kitti_on_set_e_tiny_writes_json_and_plots() {
    let out = tempfile::tempdir().unwrap();
    let json_path = out.path().join("ap.json");
    let plots = out.path().join("plots");
    let output = bevheight()
        .args(["eval", "kitti", "--gt"])
        .arg(tiny().join("gt"))
        .arg("--pred")
        .arg(tiny().join("pred"))
        .arg("--json")
        .arg(&json_path)
        .arg("--plots")
        .arg(&plots)
        .output()
        .expect("run bevheight");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "exit {:?}\nstdout:\n{stdout}\nstderr:\n{}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(
        stdout.contains("Car AP|R40@0.70, 0.70, 0.70 (strict)"),
        "{stdout}"
    );
    assert!(stdout.contains("3D AP|R40 (loose IoU"), "{stdout}");
    let json: Value = serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    assert_eq!(json["num_frames"], 1);
    // The small-sample quirk: one GT found gives R40 0 and R11 100/11.
    for kind in ["bbox", "bev", "3d", "aos"] {
        approx(&json, &["R40", kind, "Car", "moderate", "strict"], 0.0);
        approx(
            &json,
            &["R11", kind, "Car", "moderate", "strict"],
            100.0 / 11.0,
        );
        approx(
            &json,
            &["R11", kind, "Pedestrian", "easy", "loose"],
            50.0 / 11.0,
        );
        approx(&json, &["R11", kind, "Cyclist", "hard", "loose"], 0.0);
    }
    approx(
        &json,
        &["R11", "overall_strict_mean_over_classes", "3D_easy"],
        50.0 / 11.0,
    );
    // Same numbers as the official evaluator's set_e_tiny entry, key by key.
    let golden: Value =
        serde_json::from_str(&std::fs::read_to_string(tiny().join("../results.json")).unwrap())
            .unwrap();
    let mut compared = 0;
    same_numbers(
        &golden["sets"]["set_e_tiny"],
        &json,
        &mut Vec::new(),
        &mut compared,
    );
    assert!(compared >= 162, "only {compared} numbers compared");
    let pngs = std::fs::read_dir(&plots).unwrap().count();
    assert_eq!(pngs, 3 * 3 * 2, "one PNG per metric, class and overlap set");
    let png = std::fs::read(plots.join("3d_Car_loose.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
}

#[test]
fn eval_kitti_class_subset() {
    let out = tempfile::tempdir().unwrap();
    let json_path = out.path().join("ap.json");
    let status = bevheight()
        .args(["eval", "kitti", "--classes", "Pedestrian", "--gt"])
        .arg(tiny().join("gt"))
        .arg("--pred")
        .arg(tiny().join("pred"))
        .arg("--json")
        .arg(&json_path)
        .output()
        .unwrap();
    assert!(status.status.success());
    let json: Value = serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    assert!(json["R40"]["bbox"].get("Car").is_none());
    assert!(
        json["R40"]
            .get("overall_strict_mean_over_classes")
            .is_none()
    );
    approx(
        &json,
        &["R11", "3d", "Pedestrian", "hard", "strict"],
        50.0 / 11.0,
    );
}

#[test]
fn eval_kitti_reports_bad_input_by_file() {
    let dir = tempfile::tempdir().unwrap();
    let gt = dir.path().join("gt");
    let pred = dir.path().join("pred");
    std::fs::create_dir_all(&gt).unwrap();
    std::fs::create_dir_all(&pred).unwrap();
    let line = "Car 0 0 0 1 2 3 50 1 1 1 0 0 10 0";
    std::fs::write(pred.join("000007.txt"), format!("{line} 0.9\n")).unwrap();
    let run = || {
        let out = bevheight()
            .args(["eval", "kitti", "--gt"])
            .arg(&gt)
            .arg("--pred")
            .arg(&pred)
            .output()
            .unwrap();
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let err = run();
    assert!(
        err.contains("000007.txt") && err.contains("ground-truth"),
        "{err}"
    );
    std::fs::write(
        gt.join("000007.txt"),
        format!("{line}\nCar 0 0 0 1 2 3 oops\n"),
    )
    .unwrap();
    let err = run();
    assert!(err.contains("000007.txt:2"), "{err}");
    let out = bevheight()
        .args(["eval", "kitti", "--gt", "/nonexistent/gt", "--pred"])
        .arg(&pred)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/gt"));
}
