//! `bevheight demo`, the README's main job: the embedded model on generated held-out scenes,
//! from the binary with no network and no data, and `eval model` on the same kind of folder.

use std::path::Path;
use std::process::Command;

use bevheight::cli::demo::{EMBEDDED_PRESET, EMBEDDED_WEIGHTS};
use bevheight::detector::package::package_preset;
use bevheight::model::ModelConfig;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bevheight"))
}

/// The AP3D|R40 Car moderate value printed by the demo's headline line.
fn headline_ap(stdout: &str) -> f64 {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("AP3D|R40 Car moderate"))
        .unwrap_or_else(|| panic!("no headline in\n{stdout}"));
    line.rsplit(':')
        .next()
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or_else(|| panic!("unparsable headline `{line}`"))
}

#[test]
fn embedded_weights_are_a_package_of_the_embedded_preset() {
    // burn views the tensors in place: the bytes must be aligned for f32.
    assert_eq!(EMBEDDED_WEIGHTS.as_ptr() as usize % 256, 0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("embedded.bpk");
    std::fs::write(&path, EMBEDDED_WEIGHTS).unwrap();
    let recorded = package_preset(&path).expect("the embedded file is a bevheight package");
    assert_eq!(recorded, ModelConfig::preset(EMBEDDED_PRESET).unwrap());
}

#[test]
fn demo_runs_with_no_arguments_but_an_output_folder() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let run = bin()
        .args(["demo", "--scenes", "4", "-o"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(
        run.status.success(),
        "demo failed: {stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let ap = headline_ap(&stdout);
    assert!((0.0..=100.0).contains(&ap), "AP {ap}");
    assert!(
        stdout.contains("with 3 test-time passes beside each frame"),
        "the demo runs the embedded test-time views by default: {stdout}"
    );
    let boxes_png = image::open(out.join("000000_boxes.png"))
        .expect("annotated image")
        .to_rgb8();
    let raw = image::open(out.join("heldout/image/000000.jpg"))
        .expect("held-out image")
        .to_rgb8();
    assert_eq!(boxes_png.dimensions(), raw.dimensions());
    let detections: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("000000_detections.json")).unwrap())
            .unwrap();
    let boxes = detections["boxes"].as_array().expect("boxes");
    assert!(
        boxes.iter().all(|b| b["score"].as_f64().unwrap() > 0.45),
        "the demo draws only boxes above the official 0.45"
    );
    assert!(
        !boxes.is_empty(),
        "the embedded model found nothing in scene 0"
    );
    // Boxes are drawn: the annotated image differs from the scene where the lines are.
    let changed = boxes_png
        .pixels()
        .zip(raw.pixels())
        .filter(|(a, b)| a.0.iter().zip(b.0).any(|(x, y)| x.abs_diff(y) > 60))
        .count();
    assert!(
        changed > 200,
        "only {changed} pixels differ: no boxes drawn?"
    );
    let bev = image::open(out.join("000000_bev.png")).expect("BEV plot");
    assert!(bev.width() > 100 && bev.height() > 100);
    let ap_json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("ap.json")).unwrap()).unwrap();
    let car_mod = ap_json["R40"]["3d"]["Car"]["moderate"]["loose"]
        .as_f64()
        .expect("Car moderate in ap.json");
    assert!((car_mod - ap).abs() < 0.006, "{car_mod} vs printed {ap}");
}

#[test]
fn eval_model_scores_a_folder_clean_and_perturbed() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    crate::support::synth_heldout(&data, 3);
    let weights = dir.path().join("embedded.bpk");
    std::fs::write(&weights, EMBEDDED_WEIGHTS).unwrap();
    let json = dir.path().join("runs.json");
    let preds = dir.path().join("preds.json");
    let run = bin()
        .args(["eval", "model", "--quiet", "--data"])
        .arg(&data)
        .arg("--weights")
        .arg(&weights)
        .args(["--perturb", "roll=1,pitch=1", "--json"])
        .arg(&json)
        .arg("--predictions")
        .arg(&preds)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(
        run.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(stdout.contains("runs side by side"), "{stdout}");
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let runs = doc["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    assert_eq!(runs[0]["label"], "clean");
    assert!(runs[1]["label"].as_str().unwrap().contains("roll=1"));
    // The saved clean predictions, scored by `eval dair`, give the clean run's numbers.
    let dair_json = dir.path().join("dair.json");
    let dair = bin()
        .args(["eval", "dair", "--root"])
        .arg(&data)
        .arg("--pred")
        .arg(&preds)
        .arg("--json")
        .arg(&dair_json)
        .output()
        .unwrap();
    assert!(dair.status.success());
    let dair: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&dair_json).unwrap()).unwrap();
    assert_eq!(dair, runs[0]["results"]);
    // Bad input names the problem.
    let bad = bin()
        .args(["eval", "model", "--no-clean", "--data"])
        .arg(&data)
        .arg("--weights")
        .arg(&weights)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--no-clean needs"));
    let missing = bin()
        .args(["eval", "model", "--data"])
        .arg(Path::new("/nonexistent/folder"))
        .arg("--weights")
        .arg(&weights)
        .output()
        .unwrap();
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("/nonexistent/folder"));
}
