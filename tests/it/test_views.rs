//! Test-time views (`--flip-test`, `--test-view`) and ensembles (`--ensemble`): the mirrored
//! view seen by the shipped model, the averaging of passes, and the errors of presets the flip
//! or an ensemble cannot serve.

use std::path::Path;
use std::process::Command;

use bevheight::cli::demo::{EMBEDDED_PRESET, EMBEDDED_WEIGHTS};
use bevheight::detector::{Box3d, DetectionSettings, Detector, DetectorError, TestView};
use bevheight::frame::Frame;
use bevheight::geometry::mirror::{mirror_calibration, mirror_image};
use bevheight::model::BevHeight;
use bevheight::replay::folder::{FolderFrame, read_frame};
use burn::tensor::Device;

/// Three held-out synthetic scenes (seed 7) at the embedded model's resolution.
fn scenes(dir: &Path) -> Vec<FolderFrame> {
    let data = dir.join("data");
    crate::support::synth_heldout(&data, 3);
    (0..3)
        .map(|i| read_frame(&data, &format!("{i:06}")).expect("synth frame"))
        .collect()
}

fn embedded() -> Detector {
    Detector::load_static(EMBEDDED_PRESET, EMBEDDED_WEIGHTS, &Device::default()).unwrap()
}

/// Settings with these test views and every box the decoder keeps.
fn views(test_views: Vec<TestView>) -> DetectionSettings {
    DetectionSettings::new(0.0, test_views)
}

fn cars(boxes: &[Box3d]) -> Vec<&Box3d> {
    boxes
        .iter()
        .filter(|b| b.class == "car" && b.score > 0.45)
        .collect()
}

/// How many of `want` have a box of `got` within 1.5 m (centre, bird's eye view).
fn matched(want: &[&Box3d], got: &[Box3d]) -> usize {
    want.iter()
        .filter(|w| {
            got.iter().any(|g| {
                (g.centre[0] - w.centre[0]).hypot(g.centre[1] - w.centre[1]) < 1.5
                    && g.class == w.class
            })
        })
        .count()
}

#[test]
fn the_shipped_model_sees_the_flipped_image_as_the_mirrored_road() {
    let dir = tempfile::tempdir().unwrap();
    let detector = embedded();
    let (mut found, mut total, mut unmirrored_found) = (0, 0, 0);
    for scene in scenes(dir.path()) {
        let geometry = detector.geometry(&scene.calibration, 1).unwrap();
        let real = detector.detect(&scene.frame, &geometry).unwrap().boxes;
        let mirrored_frame = Frame {
            image: mirror_image(&scene.frame.image),
            ..scene.frame.clone()
        };
        let mirrored_geometry = detector
            .geometry(&mirror_calibration(&scene.calibration), 2)
            .unwrap();
        let seen = detector
            .detect(&mirrored_frame, &mirrored_geometry)
            .unwrap()
            .boxes;
        // The mirrored view's boxes, brought back: y and yaw negated.
        let back: Vec<Box3d> = seen
            .iter()
            .map(|b| Box3d {
                centre: [b.centre[0], -b.centre[1], b.centre[2]],
                yaw: -b.yaw,
                ..b.clone()
            })
            .collect();
        let want = cars(&real);
        total += want.len();
        found += matched(&want, &back);
        unmirrored_found += matched(&want, &seen);
    }
    println!(
        "{found} of {total} cars found again in the mirrored view ({unmirrored_found} without mirroring back)"
    );
    assert!(total >= 10, "the scenes hold cars: {total}");
    assert!(found * 10 >= total * 8, "{found} of {total}");
    assert!(
        unmirrored_found * 3 < found,
        "{unmirrored_found} vs {found}"
    );
}

#[test]
fn an_identity_view_averages_to_the_plain_detection() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scenes(dir.path()).remove(0);
    let mut detector = embedded();
    let geometry = detector.geometry(&scene.calibration, 1).unwrap();
    let plain = detector.detect(&scene.frame, &geometry).unwrap().boxes;
    detector
        .set_settings(views(vec![TestView::default()]))
        .unwrap();
    let twice = detector.detect(&scene.frame, &geometry).unwrap().boxes;
    assert_eq!(plain.len(), twice.len());
    for (a, b) in plain.iter().zip(&twice) {
        assert_eq!(a.class, b.class);
        assert!((a.score - b.score).abs() < 1e-4, "{a:?} {b:?}");
        assert!((0..3).all(|i| (a.centre[i] - b.centre[i]).abs() < 1e-4));
        assert!(
            (a.yaw - b.yaw).abs() < 1e-4
                || ((a.yaw - b.yaw).abs() - 2.0 * std::f64::consts::PI).abs() < 1e-4
        );
    }
    // The flip changes the boxes, and keeps most cars where they were.
    detector.set_settings(views(vec![TestView::FLIP])).unwrap();
    let flipped = detector.detect(&scene.frame, &geometry).unwrap().boxes;
    assert_ne!(plain, flipped);
    let want = cars(&plain);
    assert!(matched(&want, &flipped) * 10 >= want.len() * 8);
}

#[test]
fn a_shifted_view_moves_the_crop_and_keeps_the_cars() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scenes(dir.path()).remove(1);
    let mut detector = embedded();
    let geometry = detector.geometry(&scene.calibration, 1).unwrap();
    let plain = detector.detect(&scene.frame, &geometry).unwrap().boxes;
    detector
        .set_settings(views(vec!["shift=0,-8".parse().unwrap()]))
        .unwrap();
    let shifted = detector.detect(&scene.frame, &geometry).unwrap().boxes;
    assert_ne!(plain, shifted);
    let want = cars(&plain);
    assert!(!want.is_empty());
    assert!(matched(&want, &shifted) * 10 >= want.len() * 8);
}

#[test]
fn the_flip_refuses_a_grid_off_centre_and_names_it() {
    let mut config = bevheight::model::ModelConfig::preset(EMBEDDED_PRESET).unwrap();
    config.grid.y = [-30.0, 46.8, 1.2];
    let device = Device::default();
    let model = BevHeight::new(&config, &device);
    let mut detector = Detector::new(config, model, device);
    let err = detector
        .set_settings(views(vec![TestView::FLIP]))
        .unwrap_err();
    assert!(matches!(err, DetectorError::FlipNeedsSymmetricGrid { .. }));
    let text = err.to_string();
    assert!(
        text.contains("[-30, 46.8]") && text.contains("grid.y"),
        "{text}"
    );
    assert!(detector.test_views().is_empty());
    detector
        .set_settings(views(vec!["shift=4,0".parse().unwrap()]))
        .expect("a shift needs no symmetric grid");
}

#[test]
fn the_score_threshold_applies_inside_the_detector() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scenes(dir.path()).remove(0);
    let mut detector = embedded();
    let geometry = detector.geometry(&scene.calibration, 1).unwrap();
    let plain = detector.detect(&scene.frame, &geometry).unwrap().boxes;
    let threshold = 0.3;
    let want: Vec<Box3d> = plain
        .iter()
        .filter(|b| b.score >= threshold)
        .cloned()
        .collect();
    assert!(
        !want.is_empty() && want.len() < plain.len(),
        "a threshold that keeps some boxes and drops others: {} of {}",
        want.len(),
        plain.len()
    );
    detector
        .set_settings(DetectionSettings::new(threshold, Vec::new()))
        .unwrap();
    assert_eq!(
        detector.detect(&scene.frame, &geometry).unwrap().boxes,
        want
    );
    let err = detector
        .set_settings(DetectionSettings::new(1.5, Vec::new()))
        .unwrap_err();
    assert!(err.to_string().contains("score_threshold 1.5"), "{err}");
    assert_eq!(detector.settings().score_threshold, threshold);
}

#[test]
fn test_views_parse_and_bad_ones_are_named() {
    let both: TestView = "flip+shift=0,-8".parse().unwrap();
    assert_eq!(
        both,
        TestView {
            mirror: true,
            shift: [0, -8]
        }
    );
    assert_eq!("flip".parse::<TestView>().unwrap(), TestView::FLIP);
    let err = "shift=3".parse::<TestView>().unwrap_err();
    assert!(err.contains("shift=0,-8"), "{err}");
    let err = "mirror".parse::<TestView>().unwrap_err();
    assert!(err.contains("flip"), "{err}");
    let err = "shift=a,1".parse::<TestView>().unwrap_err();
    assert!(err.contains("\"a,1\""), "{err}");
}

#[test]
fn eval_model_takes_the_flip_test() {
    let dir = tempfile::tempdir().unwrap();
    scenes(dir.path());
    let weights = dir.path().join("embedded.bpk");
    std::fs::write(&weights, EMBEDDED_WEIGHTS).unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args(["eval", "model", "--quiet", "--flip-test", "--data"])
        .arg(dir.path().join("data"))
        .arg("--weights")
        .arg(&weights)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(stdout.contains("Car @0.5"), "{stdout}");
    let bad = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args(["eval", "model", "--quiet", "--test-view", "turn", "--data"])
        .arg(dir.path().join("data"))
        .arg("--weights")
        .arg(&weights)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("`flip`"));
}

#[test]
fn the_demo_runs_single_pass_on_request() {
    let dir = tempfile::tempdir().unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args(["demo", "--scenes", "1", "--single-pass", "-o"])
        .arg(dir.path().join("demo"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "{stdout}");
    assert!(stdout.contains("in a single pass"), "{stdout}");
}

#[test]
fn an_ensemble_of_the_same_weights_is_the_plain_detection_and_other_presets_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scenes(dir.path()).remove(2);
    let weights = dir.path().join("embedded.bpk");
    std::fs::write(&weights, EMBEDDED_WEIGHTS).unwrap();
    let mut detector = embedded();
    let geometry = detector.geometry(&scene.calibration, 1).unwrap();
    let plain = detector.detect(&scene.frame, &geometry).unwrap().boxes;
    detector.add_member_package(&weights).unwrap();
    assert_eq!(detector.networks(), 2);
    let pair = detector.detect(&scene.frame, &geometry).unwrap().boxes;
    assert_eq!(plain.len(), pair.len());
    assert!(
        plain
            .iter()
            .zip(&pair)
            .all(|(a, b)| (a.score - b.score).abs() < 1e-4
                && (a.centre[0] - b.centre[0]).abs() < 1e-4)
    );

    let other = dir.path().join("other.bpk");
    Detector::load("bevheight_synth_tiny", None, &Device::default())
        .unwrap()
        .save_package(&other, "random")
        .unwrap();
    let err = detector.add_member_package(&other).unwrap_err();
    assert!(matches!(err, DetectorError::EnsembleMismatch), "{err}");
    assert!(err.to_string().contains("same preset"));
    assert_eq!(detector.networks(), 2);
}

#[test]
fn bench_detect_prints_one_pass_flip_and_the_demo_views_side_by_side() {
    let out = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args(["bench", "detect", "--frames", "1", "--iterations", "1"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows = crate::support::table_rows(&text);
    assert_eq!(rows.len(), 3, "{text}");
    assert_eq!(rows[0][0], "one pass");
    assert_eq!(rows[1][0], "flip");
    assert!(rows[2][0].starts_with("demo: flip shift=0,-8"), "{text}");
    let passes: Vec<&str> = rows.iter().map(|r| r[1]).collect();
    assert_eq!(passes, ["1", "2", "4"]);
    assert_eq!(rows[0][7], "1.00");
    for row in &rows {
        let total: f64 = row[6].parse().unwrap();
        let ratio: f64 = row[7].parse().unwrap();
        assert!(total > 0.0 && ratio > 0.0, "{text}");
    }
}
