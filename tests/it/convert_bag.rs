//! `convert dair-v2x-i` on a synthetic DAIR-V2X-I fixture (made by the synth generator at test
//! time), read back with our reader and with `rosbags`; `eval bag` on detection bags made from
//! the ground truth, checked against `eval dair` on the folder the bag came from.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use bevheight::bag::{BagReader, ReadFilter, StorageFormat, WriterOptions};
use bevheight::cli::synth::SynthArgs;
use bevheight::data::convert::{self, ConvertOptions, dair};
use bevheight::data::labels::dair::read_dair_labels;
use bevheight::data::sidecar::GroundTruthSidecar;
use bevheight::eval::bag::{evaluate_bags, read_boxes};
use bevheight::eval::dair::RoadBox;
use bevheight::eval::kitti::{Metric, Overlap};
use bevheight::eval::report::ApKind;
use bevheight::eval::{Class, Report, Sampling, evaluate_dair};
use bevheight::msgs::sensor_msgs::{CameraInfo, CompressedImage};
use bevheight::msgs::tf2_msgs::TFMessage;
use bevheight::msgs::vision_msgs::Detection3DArray;
use bevheight::wire::{self, WireBox};

use crate::py;

const CLASSES: [Class; 3] = [Class::Car, Class::Pedestrian, Class::Cyclist];

/// A synthetic DAIR-V2X-I folder: `scenes` frames of `width`×`height`, 30–40 objects each.
pub fn synth_fixture(root: &Path, scenes: usize, width: u32, height: u32) {
    let args = SynthArgs {
        scenes,
        seed: 5,
        out: root.to_path_buf(),
        width,
        height,
        val_fraction: 0.5,
        min_objects: 30,
        max_objects: 40,
        jpeg_quality: 90,
        preview: false,
    };
    bevheight::cli::synth::run(&args).expect("synth fixture");
}

/// Converts `root` with the library into `out`.
pub fn convert_fixture(root: &Path, out: &Path, storage: StorageFormat) -> PathBuf {
    let ids = dair::frame_ids(root, None, None).unwrap();
    let frames = ids
        .iter()
        .map(|id| dair::read_frame(root, id, dair::LabelSource::Auto));
    let options = ConvertOptions {
        storage,
        ..ConvertOptions::default()
    };
    convert::write_bag(frames, out, &options, "dair-v2x-i", root, |_| {})
        .unwrap()
        .bag
}

fn topic_count(reader: &BagReader, topic: &str) -> usize {
    reader
        .messages(&ReadFilter::default().topic(topic))
        .unwrap()
        .count()
}

#[test]
fn converted_bag_holds_the_dataset_as_stored() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("dair");
    synth_fixture(&root, 3, 480, 270);
    for storage in [StorageFormat::Mcap, StorageFormat::Sqlite3] {
        let bag = convert_fixture(&root, &dir.path().join(storage.identifier()), storage);
        let reader = BagReader::open(&bag).unwrap();
        let sidecar = GroundTruthSidecar::read(&bag).unwrap();
        assert_eq!(sidecar.frames.len(), 3);
        for t in [
            "/camera/image/compressed",
            "/camera/camera_info",
            "/ground_truth",
        ] {
            assert_eq!(topic_count(&reader, t), 3, "{t}");
        }
        // One camera per synthetic scene: the extrinsics change every frame.
        let tf: Vec<(u64, TFMessage)> = reader
            .read_topic::<TFMessage>("/tf_static")
            .unwrap()
            .map(Result::unwrap)
            .collect();
        assert_eq!(tf.len(), 3);
        let images: Vec<(u64, CompressedImage)> = reader
            .read_topic("/camera/image/compressed")
            .unwrap()
            .map(Result::unwrap)
            .collect();
        let infos: Vec<(u64, CameraInfo)> = reader
            .read_topic("/camera/camera_info")
            .unwrap()
            .map(Result::unwrap)
            .collect();
        let gts: Vec<(u64, Detection3DArray)> = reader
            .read_topic("/ground_truth")
            .unwrap()
            .map(Result::unwrap)
            .collect();
        for (i, frame) in sidecar.frames.iter().enumerate() {
            let stamp = 1_700_000_000_000_000_000 + 100_000_000 * i as i64;
            assert_eq!(frame.stamp_ns, stamp);
            let (log, img) = &images[i];
            assert_eq!(*log as i64, stamp);
            assert_eq!(wire::time_to_ns(&img.header.stamp), Ok(stamp));
            assert_eq!(img.format, "jpeg");
            let file = std::fs::read(root.join(&frame.image)).unwrap();
            assert_eq!(img.data, file, "frame {i}: image bytes as stored");
            let info = &infos[i].1;
            assert_eq!((info.width, info.height), (480, 270));
            assert_eq!(info.k, frame.calib.cam_k);
            assert_eq!(info.header.frame_id, "camera_optical");
            // tf_static is road ← camera: its rotation maps the camera axes with Rᵀ of the
            // raw road → camera rotation.
            let q = &tf[i].1.transforms[0].transform.rotation;
            let rot = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                q.w, q.x, q.y, q.z,
            ));
            let raw = nalgebra::Matrix3::from_row_slice(&frame.calib.rotation);
            let diff = (rot.to_rotation_matrix().matrix() - raw.transpose())
                .abs()
                .max();
            assert!(diff < 1e-6, "frame {i}: tf rotation off by {diff}");
            let labels = read_dair_labels(&root, &frame.id).unwrap();
            let boxes = &gts[i].1.detections;
            assert_eq!(boxes.len(), labels.len());
            assert_eq!(frame.objects.len(), labels.len());
            for (j, (d, l)) in boxes.iter().zip(&labels).enumerate() {
                let b = wire::from_detection(d).unwrap();
                assert_eq!(b.id, format!("{}/{j}", frame.id));
                assert_eq!(b.centre, l.centre);
                assert_eq!(b.size, [l.l, l.w, l.h]);
                assert!((b.yaw - l.rotation).abs() < 1e-12);
                let a = &frame.objects[j];
                assert_eq!(a.id, b.id);
                assert_eq!(a.type_name, l.type_name);
                assert_eq!(a.box_2d, l.bbox);
                assert_eq!(
                    (a.truncated_state, a.occluded_state),
                    (l.truncated_state, l.occluded_state)
                );
            }
        }
        // rosbags reads the same messages, byte for byte.
        let python = py::python();
        let digest = py::digest(&python, &bag);
        let mut theirs: Vec<(String, u64, String)> = digest["rosbags"]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| {
                (
                    m["topic"].as_str().unwrap().to_string(),
                    m["timestamp"].as_u64().unwrap(),
                    m["cdr"].as_str().unwrap().to_string(),
                )
            })
            .collect();
        let mut ours: Vec<(String, u64, String)> = reader
            .messages(&ReadFilter::default())
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                let hex: String = m.data.iter().map(|b| format!("{b:02x}")).collect();
                (m.topic.name.clone(), m.log_time_ns, hex)
            })
            .collect();
        assert_eq!(ours.len(), 3 * 4);
        theirs.sort();
        ours.sort();
        assert!(theirs == ours, "{storage:?}: rosbags reads other messages");
        for (topic, t) in digest["topics"].as_object().unwrap() {
            assert_eq!(t["stored_hash"], t["computed_hash"], "{topic}");
        }
        if storage == StorageFormat::Mcap {
            let n = digest["mcap"]["messages"].as_array().unwrap().len();
            assert_eq!(n, 12, "mcap package message count");
        }
        // The image payload decodes in rosbags to the stored JPEG.
        let first_img = digest["rosbags"]
            .as_array()
            .unwrap()
            .iter()
            .find(|m| m["topic"] == "/camera/image/compressed")
            .unwrap();
        let data: Vec<u8> = first_img["msg"]["data"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as u8)
            .collect();
        assert_eq!(
            data,
            std::fs::read(root.join(&sidecar.frames[0].image)).unwrap()
        );
    }
}

#[test]
fn convert_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("dair");
    let e = dair::frame_ids(&root, None, None).unwrap_err().to_string();
    assert!(e.contains("not a folder"), "{e}");
    synth_fixture(&root, 2, 64, 48);
    let e = dair::frame_ids(&root, Some("nope"), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("nope") && e.contains("split"), "{e}");
    std::fs::remove_file(root.join("calib/virtuallidar_to_camera/000001.json")).unwrap();
    let e = dair::read_frame(&root, "000001", dair::LabelSource::Auto)
        .unwrap_err()
        .to_string();
    assert!(e.contains("virtuallidar_to_camera/000001.json"), "{e}");
    std::fs::write(
        root.join("label/camera/000000.json"),
        r#"[{"type": "Car", "truncated_state": 0}]"#,
    )
    .unwrap();
    let e = dair::read_frame(&root, "000000", dair::LabelSource::Camera)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("000000.json") && e.contains("occluded_state"),
        "{e}"
    );
    std::fs::write(root.join("image/000000.jpg"), b"not a jpeg").unwrap();
    let e = dair::read_frame(&root, "000000", dair::LabelSource::Camera)
        .unwrap_err()
        .to_string();
    assert!(e.contains("image/000000.jpg"), "{e}");
    // A bag without a side channel is refused by eval bag with the reason.
    let bag = dir.path().join("plain");
    let mut w = bevheight::bag::BagWriter::create(&bag, WriterOptions::default()).unwrap();
    w.add_topic::<Detection3DArray>("/detections").unwrap();
    w.finish().unwrap();
    let e = evaluate_bags(&bag, &bag, "/detections", &CLASSES, 0.45)
        .unwrap_err()
        .to_string();
    assert!(e.contains("bevheight convert"), "{e}");
}

/// The ground truth of a converted bag as detections: nuScenes classes, distinct scores in
/// (0.5, 1), then `edit` applied to each frame's list.
fn gt_as_detections(
    bag: &Path,
    mut edit: impl FnMut(usize, &mut Vec<WireBox>),
) -> BTreeMap<i64, Vec<WireBox>> {
    let mut all = read_boxes(bag, "/ground_truth").unwrap();
    let total: usize = all.values().map(Vec::len).sum();
    let mut k = 0;
    for (frame, boxes) in all.values_mut().enumerate() {
        for b in boxes.iter_mut() {
            b.score = 0.5 + 0.49 * (k as f64 + 1.0) / total as f64;
            k += 1;
        }
        boxes.retain(|b| b.class != "trafficcone");
        edit(frame, boxes);
    }
    all
}

fn write_detection_bag(path: &Path, dets: &BTreeMap<i64, Vec<WireBox>>) {
    let mut w = bevheight::bag::BagWriter::create(path, WriterOptions::default()).unwrap();
    let t = w.add_topic::<Detection3DArray>("/detections").unwrap();
    for (&stamp, boxes) in dets {
        w.write(t, stamp as u64, &wire::to_array(boxes, stamp, "road"))
            .unwrap();
    }
    w.finish().unwrap();
}

/// The same detections as an `eval dair` prediction file (bottom centres).
fn write_prediction_json(
    path: &Path,
    sidecar: &GroundTruthSidecar,
    dets: &BTreeMap<i64, Vec<WireBox>>,
) {
    let mut out = serde_json::Map::new();
    for (stamp, boxes) in dets {
        let id = &sidecar.frame_at(*stamp).unwrap().id;
        let list: Vec<RoadBox> = boxes
            .iter()
            .map(|b| {
                RoadBox::from_geometric_centre(
                    &b.class, b.centre, b.size[0], b.size[1], b.size[2], b.yaw, b.score,
                )
            })
            .collect();
        out.insert(id.clone(), serde_json::to_value(list).unwrap());
    }
    std::fs::write(path, serde_json::to_string(&out).unwrap()).unwrap();
}

fn car_3d_moderate_loose(r: &Report) -> f64 {
    r.ap(
        Sampling::R40,
        ApKind::Metric(Metric::Box3d),
        0,
        1,
        Overlap::Loose,
    )
    .unwrap()
}

/// The ids (`frame/index`) of the valid moderate Car ground truth (truncation 0,
/// occlusion ≤ 1, 2D height > 25 px, w > 0).
fn moderate_cars(root: &Path, sidecar: &GroundTruthSidecar) -> std::collections::BTreeSet<String> {
    let mut ids = std::collections::BTreeSet::new();
    for f in &sidecar.frames {
        for (j, l) in read_dair_labels(root, &f.id).unwrap().iter().enumerate() {
            if bevheight::eval::dair::ground_truth_class(&l.type_name) == "Car"
                && l.truncated_state == 0.0
                && l.occluded_state <= 1.0
                && l.bbox[3] - l.bbox[1] > 25.0
                && l.w > 0.0
            {
                ids.insert(format!("{}/{j}", f.id));
            }
        }
    }
    ids
}

/// The AP|R40 of `k` true positives and no false positive among `n` valid objects, by the
/// official rule: `get_thresholds` keeps one score per 1/40 of recall (a threshold is taken
/// unless the next score lands closer to the current recall), precision is 1 at every kept
/// threshold, and AP sums the precision at sample points 1..40 over 40.
fn all_tp_r40(k: usize, n: usize) -> f64 {
    let mut current = 0.0;
    let mut thresholds = 0usize;
    for i in 0..k {
        let l = (i + 1) as f64 / n as f64;
        let r = if i + 1 < k {
            (i + 2) as f64 / n as f64
        } else {
            l
        };
        if r - current < current - l && i + 1 < k {
            continue;
        }
        thresholds += 1;
        current += 1.0 / 40.0;
    }
    (thresholds.min(41) - 1) as f64 / 40.0 * 100.0
}

#[test]
fn eval_bag_equals_eval_dair_on_the_source_folder() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("dair");
    synth_fixture(&root, 6, 960, 540);
    let gt_bag = convert_fixture(&root, &dir.path().join("gt"), StorageFormat::Mcap);
    let sidecar = GroundTruthSidecar::read(&gt_bag).unwrap();
    let valid = moderate_cars(&root, &sidecar);
    let n_cars = valid.len();
    assert!(
        n_cars >= 41,
        "fixture too small for R40 to reach 100 ({n_cars} moderate cars)"
    );
    let perfect = gt_as_detections(&gt_bag, |_, _| {});
    // Degraded: every second car dropped, every third remaining box moved 3 m along x.
    let degraded = gt_as_detections(&gt_bag, |_, boxes| {
        let mut n = 0;
        boxes.retain(|b| {
            n += 1;
            b.class != "car" || n % 2 == 0
        });
        for (i, b) in boxes.iter_mut().enumerate() {
            if i % 3 == 0 {
                b.centre[0] += 3.0;
            }
        }
    });
    // Half-correct: the detections of every second valid moderate car dropped, everything
    // else perfect: k true positives, no false positive, n − k misses.
    let mut nth = 0;
    let half = gt_as_detections(&gt_bag, |_, boxes| {
        boxes.retain(|b| {
            if !valid.contains(&b.id) {
                return true;
            }
            nth += 1;
            nth % 2 == 1
        })
    });
    let kept = n_cars.div_ceil(2);
    let expected_half = all_tp_r40(kept, n_cars);
    let mut results = Vec::new();
    for (name, dets) in [
        ("perfect", &perfect),
        ("degraded", &degraded),
        ("half", &half),
    ] {
        let det_bag = dir.path().join(name);
        write_detection_bag(&det_bag, dets);
        let json = dir.path().join(format!("{name}.json"));
        write_prediction_json(&json, &sidecar, dets);
        let on_bag = evaluate_bags(&gt_bag, &det_bag, "/detections", &CLASSES, 0.45).unwrap();
        let on_folder = evaluate_dair(&root, &json, &CLASSES, 0.45).unwrap();
        if let Some(d) = py::json_diff(name, &on_bag.to_json(), &on_folder.to_json()) {
            panic!("eval bag differs from eval dair: {d}");
        }
        results.push(car_3d_moderate_loose(&on_bag));
    }
    assert!((results[0] - 100.0).abs() < 1e-9, "perfect: {}", results[0]);
    assert!(results[1] < 90.0, "degraded: {}", results[1]);
    assert!(
        (results[2] - expected_half).abs() < 1e-9,
        "half-correct: {} != {expected_half} ({kept} of {n_cars})",
        results[2]
    );
    assert!(
        expected_half > 45.0 && expected_half < 55.0,
        "{expected_half}"
    );

    // A detection stamp that is no frame of the ground truth is refused.
    let mut off = perfect.clone();
    let (&first, boxes) = perfect.iter().next().unwrap();
    off.insert(first + 1, boxes.clone());
    let off_bag = dir.path().join("off");
    write_detection_bag(&off_bag, &off);
    let e = evaluate_bags(&gt_bag, &off_bag, "/detections", &CLASSES, 0.45)
        .unwrap_err()
        .to_string();
    assert!(e.contains("match no frame"), "{e}");

    // The CLI: two runs side by side, JSON with one entry per run.
    let out = dir.path().join("runs.json");
    let run = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args(["eval", "bag", "--gt"])
        .arg(&gt_bag)
        .arg("--pred")
        .arg(dir.path().join("perfect"))
        .arg("--pred")
        .arg(dir.path().join("degraded"))
        .arg("--json")
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(stdout.contains("side by side"), "{stdout}");
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let runs = json["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    let car = |i: usize| runs[i]["results"]["R40"]["3d"]["Car"]["moderate"]["loose"].as_f64();
    assert_eq!(car(0), Some(results[0]));
    assert_eq!(car(1), Some(results[1]));
}

#[test]
fn rope3d_folder_converts_with_the_official_frame() {
    use bevheight::data::convert::rope3d;
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("rope");
    for sub in ["image_2", "calib", "denorm", "label_2"] {
        std::fs::create_dir_all(root.join(sub)).unwrap();
    }
    let sample = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/calib/rope3d"));
    for sub in ["calib", "denorm"] {
        std::fs::copy(
            sample.join(sub).join("000000.txt"),
            root.join(sub).join("000007.txt"),
        )
        .unwrap();
    }
    image::RgbImage::from_pixel(64, 36, image::Rgb([90, 120, 30]))
        .save(root.join("image_2/000007.jpg"))
        .unwrap();
    // Camera frame, bottom centres: a car 30 m ahead, a pedestrian with alpha > π (quirk).
    std::fs::write(
        root.join("label_2/000007.txt"),
        "car 0 1 0.2 100 200 300 260 1.5 1.8 4.4 2.0 6.0 30.0 0.3\n\
         pedestrian 1 0 3.5 10 20 30 90 1.7 0.6 0.5 -3.0 6.2 20.0 0.0\n",
    )
    .unwrap();
    let ids = rope3d::frame_ids(&root).unwrap();
    assert_eq!(ids, ["000007"]);
    let frame = rope3d::read_frame(&root, "000007").unwrap();
    assert_eq!(frame.calibration.intrinsics.width, 64);
    // Road frame: origin on the ground below the camera, camera height = d / |n|.
    let h_cam = frame.calibration.extrinsics.camera_height();
    let n = [-0.022191561f64, -0.977895835, -0.207911691];
    let norm = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    assert!((h_cam - 6.1 / norm).abs() < 1e-9, "{h_cam}");
    // The raw road → camera transform takes each box's bottom centre back to its label.
    let r = nalgebra::Matrix3::from_row_slice(&frame.raw.rotation);
    let t = nalgebra::Vector3::from(frame.raw.translation);
    for (o, loc) in frame
        .objects
        .iter()
        .zip([[2.0, 6.0, 30.0], [-3.0, 6.2, 20.0]])
    {
        let bottom =
            nalgebra::Vector3::new(o.centre[0], o.centre[1], o.centre[2] - o.size[2] / 2.0);
        let cam = r * bottom + t;
        for i in 0..3 {
            assert!((cam[i] - loc[i]).abs() < 1e-9, "{o:?}");
        }
    }
    let car = &frame.objects[0];
    assert_eq!(car.size, [4.4, 1.8, 1.5]);
    assert!((car.yaw - (std::f64::consts::FRAC_PI_2 - 0.3)).abs() < 1e-12);
    // alpha 3.5 > π: ry = alpha − 2π + atan2(x, z).
    let ry = 3.5 - 2.0 * std::f64::consts::PI + (-3.0f64).atan2(20.0);
    assert!((frame.objects[1].yaw - (std::f64::consts::FRAC_PI_2 - ry)).abs() < 1e-12);
    let out = dir.path().join("bag");
    let summary = convert::write_bag(
        ids.iter().map(|id| rope3d::read_frame(&root, id)),
        &out,
        &ConvertOptions::default(),
        "rope3d",
        &root,
        |_| {},
    )
    .unwrap();
    assert_eq!((summary.frames, summary.objects), (1, 2));
    let sidecar = GroundTruthSidecar::read(&out).unwrap();
    assert_eq!(sidecar.dataset, "rope3d");
    assert_eq!(sidecar.frames[0].objects[1].type_name, "pedestrian");
}

#[test]
fn bench_bag_prints_both_storages_and_rosbags() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args([
            "bench",
            "bag",
            "--size-mb",
            "1",
            "--repetitions",
            "1",
            "--dir",
        ])
        .arg(dir.path())
        .env("BEVHEIGHT_PYTHON", py::python())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for storage in ["mcap", "sqlite3"] {
        let rows: Vec<&str> = stdout.lines().filter(|l| l.starts_with(storage)).collect();
        assert!(
            rows.iter().any(|l| l.contains("bevheight (read)")),
            "{stdout}"
        );
        assert!(
            rows.iter().any(|l| l.contains("rosbags (Python read)")),
            "{stdout}"
        );
    }
    // The generated bags are removed unless --keep.
    assert_eq!(
        std::fs::read_dir(dir.path())
            .map(|d| d.count())
            .unwrap_or(0),
        0
    );
}

#[test]
fn convert_cli_limits_frames_and_sets_stamps() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("dair");
    synth_fixture(&root, 3, 64, 48);
    let bag = dir.path().join("bag");
    let out = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args(["convert", "dair-v2x-i"])
        .arg(&root)
        .arg("-o")
        .arg(&bag)
        .args(["--storage", "sqlite3", "--limit", "2", "--rate-hz", "20"])
        .args(["--start-ns", "5000000000"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let reader = BagReader::open(&bag).unwrap();
    assert_eq!(reader.storage(), StorageFormat::Sqlite3);
    let stamps: Vec<u64> = reader
        .messages(&ReadFilter::default().topic("/camera/image/compressed"))
        .unwrap()
        .map(|m| m.unwrap().log_time_ns)
        .collect();
    assert_eq!(stamps, [5_000_000_000, 5_050_000_000]);
    // The val split of the synth split file (val fraction 0.5: frames 1 …).
    let split = GroundTruthSidecar::read(&bag).unwrap();
    assert_eq!(split.frames.len(), 2);
    let val = dair::frame_ids(&root, Some("val"), None).unwrap();
    assert!(!val.is_empty() && val.len() < 3, "{val:?}");
    // An existing output is refused, not overwritten.
    let again = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args(["convert", "dair-v2x-i"])
        .arg(&root)
        .arg("-o")
        .arg(&bag)
        .output()
        .unwrap();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("already exists"));
}

#[test]
fn eval_bag_selects_the_rope3d_protocol_for_rope3d_bags() {
    use bevheight::data::convert::rope3d;
    use bevheight::eval::bag::rope3d_bag_frames;
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("rope");
    for sub in ["image_2", "calib", "denorm", "label_2"] {
        std::fs::create_dir_all(root.join(sub)).unwrap();
    }
    let sample = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/calib/rope3d"));
    for sub in ["calib", "denorm"] {
        std::fs::copy(
            sample.join(sub).join("000000.txt"),
            root.join(sub).join("000003.txt"),
        )
        .unwrap();
    }
    image::RgbImage::from_pixel(64, 36, image::Rgb([90, 120, 30]))
        .save(root.join("image_2/000003.jpg"))
        .unwrap();
    // A van (→ Car), a truck (→ Big_Vehicle) and a cone (dropped by the Rope3D mapping).
    std::fs::write(
        root.join("label_2/000003.txt"),
        "van 1 0 0.2 100 200 300 260 1.5 1.8 4.4 2.0 6.0 30.0 0.3\n\
         truck 0 0 0.0 400 200 700 400 3.0 2.5 10.0 -4.0 6.0 40.0 0.0\n\
         trafficcone 0 0 0.0 800 200 820 230 0.7 0.3 0.3 6.0 6.0 25.0 0.0\n",
    )
    .unwrap();
    let ids = rope3d::frame_ids(&root).unwrap();
    let gt_bag = dir.path().join("gt");
    convert::write_bag(
        ids.iter().map(|id| rope3d::read_frame(&root, id)),
        &gt_bag,
        &ConvertOptions::default(),
        "rope3d",
        &root,
        |_| {},
    )
    .unwrap();
    // The ground truth as detections (nuScenes classes car, truck).
    let mut dets = read_boxes(&gt_bag, "/ground_truth").unwrap();
    for boxes in dets.values_mut() {
        boxes.retain(|b| b.class != "trafficcone");
        for b in boxes.iter_mut() {
            b.score = 0.9;
        }
    }
    let det_bag = dir.path().join("det");
    write_detection_bag(&det_bag, &dets);

    let sidecar = GroundTruthSidecar::read(&gt_bag).unwrap();
    let gt = read_boxes(&gt_bag, "/ground_truth").unwrap();
    let (frames, planes) =
        rope3d_bag_frames(&sidecar, &gt, &dets, 0.45, &gt_bag, &det_bag).unwrap();
    let names = |objects: &[bevheight::eval::KittiObject]| -> Vec<String> {
        objects.iter().map(|o| o.name.clone()).collect()
    };
    assert_eq!(names(&frames[0].gt), ["Car", "Big_Vehicle"]);
    assert_eq!(names(&frames[0].pred), ["Car", "Big_Vehicle"]);
    assert_eq!(frames[0].gt[0].truncated, 0.0);
    // The ground plane from the bag's calibration is the denorm file's, normalised.
    let n = [-0.022191561f64, -0.977895835, -0.207911691];
    let norm = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    for i in 0..3 {
        assert!((planes[0][i] - n[i] / norm).abs() < 1e-6, "{:?}", planes[0]);
    }
    assert!((planes[0][3] - 6.1 / norm).abs() < 1e-6, "{:?}", planes[0]);

    let json = dir.path().join("rope.json");
    let out = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args(["eval", "bag", "--gt"])
        .arg(&gt_bag)
        .arg("--pred")
        .arg(&det_bag)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("Rope3D protocol"), "{stdout}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let planes = v["rope3d"]["ground_planes"].as_str().unwrap();
    assert!(planes.starts_with("per frame"), "{planes}");
    assert!(v["rope3d"]["classes"]["Big_Vehicle"].is_object(), "{v}");
    // `--protocol dair` keeps the DAIR mapping (the truck is a Car there).
    let out = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args(["eval", "bag", "--protocol", "dair", "--gt"])
        .arg(&gt_bag)
        .arg("--pred")
        .arg(&det_bag)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && !stdout.contains("Rope3D protocol"),
        "{stdout}"
    );
}
