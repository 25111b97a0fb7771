//! The Rope3D protocol on hand-built frames whose AP and Rope score are known exactly, and
//! `bevheight eval kitti --protocol rope3d` end to end.
//!
//! Every frame holds a van (→ Car) at x = 0 and a truck (→ Big_Vehicle) at x = 8, both 20 m
//! ahead, unoccluded and tall in the image (so valid at every difficulty).
//!
//! Why the numbers: with N = 80 ground-truth objects of a class found at one score, the
//! official `get_thresholds` keeps 41 thresholds, so precision is 1 at all 41 sample points and
//! AP|R40 = 100. With 40 of the 80 found it keeps 21 (i = 0 and every odd i), so precision is
//! 1 at sample points 0..=20 and AP|R40 = 20/40 = 50, AP|R11 = 6/11 (points 0, 4, …, 20).

use std::path::Path;
use std::process::Command;

use bevheight::data::labels::kitti::KittiObject;
use bevheight::eval::Frame;
use bevheight::eval::kitti::Overlap;
use bevheight::eval::report::{ApKind, Sampling};
use bevheight::eval::rope3d::{
    CLASSES, PlaneSource, Rope3dReport, evaluate_rope3d, rope_score, to_rope3d_frames,
};
use serde_json::Value;

const N: usize = 80;
const CAR_BBOX: [f64; 4] = [100.0, 100.0, 200.0, 300.0];
const TRUCK_BBOX: [f64; 4] = [400.0, 100.0, 700.0, 400.0];

fn obj(name: &str, x: f64, dims: [f64; 3], bbox: [f64; 4], score: f64) -> KittiObject {
    let [h, w, l] = dims;
    KittiObject {
        name: name.into(),
        truncated: 0.0,
        occluded: 0.0,
        alpha: 0.0,
        bbox,
        height: h,
        width: w,
        length: l,
        location: [x, 1.5, 20.0],
        rotation_y: 0.0,
        score,
    }
}

const CAR: [f64; 3] = [1.5, 1.8, 4.0];
const TRUCK: [f64; 3] = [3.0, 2.5, 10.0];

fn van_gt() -> KittiObject {
    obj("van", 0.0, CAR, CAR_BBOX, 0.0)
}

fn truck_gt() -> KittiObject {
    obj("truck", 8.0, TRUCK, TRUCK_BBOX, 0.0)
}

/// `N` frames of (van, truck) ground truth; `pred(i)` the detections of frame `i`.
fn frames(pred: impl Fn(usize) -> Vec<KittiObject>) -> Vec<Frame> {
    (0..N)
        .map(|i| Frame {
            id: format!("{i:06}"),
            gt: vec![van_gt(), truck_gt()],
            pred: pred(i),
        })
        .collect()
}

fn evaluate(frames: &[Frame]) -> Rope3dReport {
    evaluate_rope3d(&to_rope3d_frames(frames), None, PlaneSource::Default)
}

#[track_caller]
fn close(got: f64, expected: f64, what: &str) {
    assert!((got - expected).abs() < 1e-9, "{what}: {got} != {expected}");
}

#[test]
fn perfect_detections_score_100() {
    let r = evaluate(&frames(|_| {
        vec![
            obj("car", 0.0, CAR, CAR_BBOX, 0.9),
            obj("bus", 8.0, TRUCK, TRUCK_BBOX, 0.8),
        ]
    }));
    assert_eq!(r.report.evaluation.classes, CLASSES);
    for c in 0..2 {
        for d in 0..3 {
            close(r.ap3d(c, d, Overlap::Loose), 100.0, "AP@0.5");
            close(r.ap3d(c, d, Overlap::Strict), 100.0, "AP@0.7");
            close(r.rope(c, d).unwrap(), 100.0, "Rope");
        }
        let s = r.similarity[c].unwrap();
        assert_eq!(s.matches, N);
        close(s.mean(), 1.0, "S");
    }
}

#[test]
fn half_the_ground_truth_missed_at_one_score() {
    let r = evaluate(&frames(|i| {
        if i % 2 == 0 {
            vec![
                obj("Car", 0.0, CAR, CAR_BBOX, 0.7),
                obj("Big_Vehicle", 8.0, TRUCK, TRUCK_BBOX, 0.7),
            ]
        } else {
            Vec::new()
        }
    }));
    for c in 0..2 {
        for d in 0..3 {
            close(r.ap3d(c, d, Overlap::Loose), 50.0, "AP@0.5");
            close(r.ap3d(c, d, Overlap::Strict), 50.0, "AP@0.7");
            let r11 = r
                .report
                .ap(
                    Sampling::R11,
                    ApKind::Metric(bevheight::eval::Metric::Box3d),
                    c,
                    d,
                    Overlap::Loose,
                )
                .unwrap();
            close(r11, 600.0 / 11.0, "AP|R11");
            // Matched pairs are perfect: S = 1, Rope = (8·50 + 2·100)/10 = 60.
            close(r.rope(c, d).unwrap(), 60.0, "Rope");
        }
        assert_eq!(r.similarity[c].unwrap().matches, N / 2);
    }
}

#[test]
fn iou_between_05_and_07_counts_at_05_only() {
    // Shifted along their length: IoU (l − dx)/(l + dx) = 3/5 for the car (dx = 1) and
    // 7.5/12.5 for the truck (dx = 2.5), both 0.6.
    let r = evaluate(&frames(|_| {
        vec![
            obj("car", 1.0, CAR, CAR_BBOX, 0.9),
            obj("truck", 10.5, TRUCK, TRUCK_BBOX, 0.9),
        ]
    }));
    for c in 0..2 {
        for d in 0..3 {
            close(r.ap3d(c, d, Overlap::Loose), 100.0, "AP@0.5");
            close(r.ap3d(c, d, Overlap::Strict), 0.0, "AP@0.7");
        }
    }
    // Similarities by hand (2D boxes identical, so all 80 pairs match):
    // car: ACS = 1 − 1/|(0, 1.5, 20)|, AGD = 1 − (2/3)/20 (x off by 1 at four corners:
    // per-axis norms (2, 0, 0), mean 2/3); truck: ACS = 1 − 2.5/|(8, 1.5, 20)|,
    // AGD = 1 − (5/3)/√(8² + 20²). AOS = AAS = 1.
    let expected = [
        (1.0 / 402.25f64.sqrt(), (2.0 / 3.0) / (20.0 + 1e-7)),
        (
            2.5 / 466.25f64.sqrt(),
            (5.0 / 3.0) / (464.0f64.sqrt() + 1e-7),
        ),
    ];
    for (c, (rel_centre, rel_bottom)) in expected.into_iter().enumerate() {
        let s = r.similarity[c].unwrap();
        assert_eq!(s.matches, N);
        close(s.acs, 1.0 - rel_centre, "ACS");
        close(s.aos, 1.0, "AOS");
        close(s.aas, 1.0, "AAS");
        close(s.agd, 1.0 - rel_bottom, "AGD");
        let s_mean = (4.0 - rel_centre - rel_bottom) / 4.0;
        close(s.mean(), s_mean, "S");
        close(
            r.rope(c, 1).unwrap(),
            (8.0 * 100.0 + 2.0 * 100.0 * s_mean) / 10.0,
            "Rope",
        );
        close(r.rope(c, 1).unwrap(), rope_score(100.0, s_mean), "Rope");
    }
}

#[test]
fn class_mapping_keeps_classes_apart() {
    // Detections named for the other class find nothing: van/car is not a big vehicle.
    let r = evaluate(&frames(|_| {
        vec![
            obj("truck", 0.0, CAR, CAR_BBOX, 0.9),
            obj("van", 8.0, TRUCK, TRUCK_BBOX, 0.9),
        ]
    }));
    for c in 0..2 {
        close(r.ap3d(c, 1, Overlap::Loose), 0.0, "AP@0.5");
        assert!(r.similarity[c].is_none());
        assert!(r.rope(c, 1).is_none());
    }
}

fn line(o: &KittiObject, with_score: bool) -> String {
    let mut s = format!(
        "{} {} {} {} {} {} {} {} {} {} {} {} {} {} {}",
        o.name,
        o.truncated,
        o.occluded,
        o.alpha,
        o.bbox[0],
        o.bbox[1],
        o.bbox[2],
        o.bbox[3],
        o.height,
        o.width,
        o.length,
        o.location[0],
        o.location[1],
        o.location[2],
        o.rotation_y
    );
    if with_score {
        s.push_str(&format!(" {}", o.score));
    }
    s + "\n"
}

fn write_folders(root: &Path, frames: &[Frame]) {
    for (sub, pred) in [("gt", false), ("pred", true)] {
        std::fs::create_dir_all(root.join(sub)).unwrap();
        for f in frames {
            let objects = if pred { &f.pred } else { &f.gt };
            let text: String = objects.iter().map(|o| line(o, pred)).collect();
            std::fs::write(root.join(sub).join(format!("{}.txt", f.id)), text).unwrap();
        }
    }
}

fn bevheight() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bevheight"))
}

#[test]
fn eval_kitti_protocol_rope3d_prints_and_writes_json() {
    let dir = tempfile::tempdir().unwrap();
    // Raw Rope3D names; the GT van is truncated (zeroed as rope2kitti does, so still easy).
    let mut fs = frames(|_| {
        vec![
            obj("car", 1.0, CAR, CAR_BBOX, 0.9),
            obj("bus", 8.0, TRUCK, TRUCK_BBOX, 0.9),
        ]
    });
    for f in &mut fs {
        f.gt[0].truncated = 1.0;
    }
    write_folders(dir.path(), &fs);
    let json_path = dir.path().join("rope.json");
    let output = bevheight()
        .args(["eval", "kitti", "--protocol", "rope3d", "--gt"])
        .arg(dir.path().join("gt"))
        .arg("--pred")
        .arg(dir.path().join("pred"))
        .arg("--json")
        .arg(&json_path)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    for needle in [
        "Rope3D protocol",
        "Big_Vehicle",
        "AP3D@0.7",
        "UNVERIFIED",
        "liyingying0113/rope3d-dataset-tools",
    ] {
        assert!(stdout.contains(needle), "{needle:?} missing:\n{stdout}");
    }
    let json: Value = serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    let rope = &json["rope3d"];
    assert_eq!(rope["rope_score_verified"], Value::Bool(false));
    let car = &rope["classes"]["Car"];
    assert_eq!(car["ap3d_R40_iou0.5"]["easy"].as_f64(), Some(100.0));
    assert_eq!(car["ap3d_R40_iou0.7"]["moderate"].as_f64(), Some(0.0));
    // Big vehicle detected exactly.
    let big = &rope["classes"]["Big_Vehicle"];
    assert_eq!(big["ap3d_R40_iou0.7"]["hard"].as_f64(), Some(100.0));
    let s_car = (4.0 - 1.0 / 402.25f64.sqrt() - (2.0 / 3.0) / (20.0 + 1e-7)) / 4.0;
    let got = car["rope_score"]["moderate"].as_f64().unwrap();
    assert!((got - (80.0 + 20.0 * s_car)).abs() < 1e-9, "{got}");
    assert_eq!(big["rope_score"]["moderate"].as_f64(), Some(100.0));
    assert_eq!(big["similarity"]["matches"].as_u64(), Some(N as u64));
    // The full KITTI report rides along.
    assert!(
        json["kitti"]["R40"]["3d"]["Big_Vehicle"].is_object(),
        "{json}"
    );
}

#[test]
fn eval_kitti_rope3d_denorm_errors_name_the_fix() {
    let dir = tempfile::tempdir().unwrap();
    write_folders(dir.path(), &frames(|_| Vec::new())[..2]);
    let run = |extra: &[&str]| {
        let out = bevheight()
            .args(["eval", "kitti", "--gt"])
            .arg(dir.path().join("gt"))
            .arg("--pred")
            .arg(dir.path().join("pred"))
            .args(extra)
            .output()
            .unwrap();
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let denorm = dir.path().join("denorm");
    std::fs::create_dir_all(&denorm).unwrap();
    let denorm_arg = denorm.to_str().unwrap();
    let err = run(&["--denorm", denorm_arg]);
    assert!(err.contains("--protocol rope3d"), "{err}");
    let err = run(&["--protocol", "rope3d", "--denorm", denorm_arg]);
    assert!(
        err.contains("000000.txt") && err.contains("a b c d"),
        "{err}"
    );
    std::fs::write(denorm.join("000000.txt"), "0.0 -1.0 x 6.0\n").unwrap();
    let err = run(&["--protocol", "rope3d", "--denorm", denorm_arg]);
    assert!(
        err.contains("000000.txt") && err.contains("denorm"),
        "{err}"
    );
}
