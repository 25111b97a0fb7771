//! `replay` on a converted synthetic bag with the small golden-structure model: one
//! detection message per image with the image's stamp, deterministic output, the robustness
//! perturbations recorded per frame, `--copy-inputs`, rosbags reading the result, and
//! `eval bag` on clean vs perturbed runs.

use std::path::{Path, PathBuf};
use std::process::Command;

use bevheight::bag::{BagReader, ReadFilter, StorageFormat};
use bevheight::data::sidecar::GroundTruthSidecar;
use bevheight::detector::Detector;
use bevheight::msgs::vision_msgs::Detection3DArray;
use bevheight::msgs::visualization_msgs::MarkerArray;
use bevheight::replay::PerturbSpec;
use bevheight::replay::run::{ReplayOptions, replay};
use bevheight::wire;

use crate::convert_bag::{convert_fixture, synth_fixture};
use crate::py;

const PRESET: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/config/models/bevheight_golden_small.yaml"
);

fn detections(bag: &Path) -> Vec<(u64, Detection3DArray, Vec<u8>)> {
    let reader = BagReader::open(bag).unwrap();
    reader
        .messages(&ReadFilter::default().topic("/detections"))
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.log_time_ns, m.decode().unwrap(), m.data)
        })
        .collect()
}

fn run(
    input: &Path,
    out: &Path,
    detector: &Detector,
    options: &ReplayOptions,
) -> bevheight::replay::ReplayRecord {
    replay(
        input,
        out,
        detector,
        "golden small, random weights",
        options,
        |_| {},
    )
    .unwrap()
}

#[test]
fn replay_writes_deterministic_stamped_detections() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("dair");
    synth_fixture(&root, 2, 960, 540);
    let input = convert_fixture(&root, &dir.path().join("in"), StorageFormat::Mcap);
    let sidecar = GroundTruthSidecar::read(&input).unwrap();
    let device = burn::tensor::Device::flex();
    let detector = Detector::load(Path::new(PRESET), None, &device).unwrap();

    let clean = dir.path().join("clean");
    let record = run(&input, &clean, &detector, &ReplayOptions::default());
    assert_eq!(record.frames.len(), 2);
    assert_eq!(record.skipped_without_calibration, 0);
    assert_eq!(record.perturbation, "clean");
    // Two scenes, two cameras: the geometry was rebuilt for the second frame.
    let gens: Vec<u64> = record.frames.iter().map(|f| f.generation).collect();
    assert_eq!(gens, [1, 2]);
    let dets = detections(&clean);
    assert_eq!(dets.len(), 2);
    for ((log, msg, _), frame) in dets.iter().zip(&sidecar.frames) {
        assert_eq!(*log as i64, frame.stamp_ns);
        assert_eq!(wire::time_to_ns(&msg.header.stamp), Ok(frame.stamp_ns));
        assert_eq!(msg.header.frame_id, "road");
        for d in &msg.detections {
            wire::from_detection(d).unwrap();
        }
    }
    let reader = BagReader::open(&clean).unwrap();
    let markers: Vec<(u64, MarkerArray)> = reader
        .read_topic("/markers")
        .unwrap()
        .map(Result::unwrap)
        .collect();
    assert_eq!(markers.len(), 2);
    for ((_, m), (_, d, _)) in markers.iter().zip(&dets) {
        assert_eq!(
            m.markers.len(),
            3 * d.detections.len() + 1,
            "DELETEALL, then cube, arrow, label"
        );
    }

    // Deterministic: the same bytes again.
    let again = dir.path().join("again");
    run(&input, &again, &detector, &ReplayOptions::default());
    let a: Vec<Vec<u8>> = detections(&again).into_iter().map(|d| d.2).collect();
    let c: Vec<Vec<u8>> = dets.iter().map(|d| d.2.clone()).collect();
    assert!(a == c, "replay is not deterministic");

    // Perturbations are recorded per frame; noise depends on seed and frame index only.
    let fixed = PerturbSpec::parse_fixed("roll=1,pitch=1").unwrap();
    let fixed_out = dir.path().join("fixed");
    let rec = run(
        &input,
        &fixed_out,
        &detector,
        &ReplayOptions {
            perturb: fixed,
            limit: Some(1),
            ..ReplayOptions::default()
        },
    );
    assert_eq!(rec.frames.len(), 1);
    for f in &rec.frames {
        assert_eq!((f.roll_deg, f.pitch_deg, f.yaw_deg), (1.0, 1.0, 0.0));
    }
    let noise = PerturbSpec::parse_noise("sigma=1.67", 11).unwrap();
    let noise_out = dir.path().join("noise");
    let rec = run(
        &input,
        &noise_out,
        &detector,
        &ReplayOptions {
            perturb: noise,
            copy_inputs: true,
            ..ReplayOptions::default()
        },
    );
    for (i, f) in rec.frames.iter().enumerate() {
        let p = noise.for_frame(i as u64);
        assert_eq!((f.roll_deg, f.pitch_deg), (p.roll_deg, p.pitch_deg));
    }
    // --copy-inputs: the input topics are there, byte for byte.
    let copied = BagReader::open(&noise_out).unwrap();
    let src = BagReader::open(&input).unwrap();
    let payloads = |r: &BagReader, t: &str| -> Vec<Vec<u8>> {
        r.messages(&ReadFilter::default().topic(t))
            .unwrap()
            .map(|m| m.unwrap().data)
            .collect()
    };
    for t in [
        "/camera/image/compressed",
        "/camera/camera_info",
        "/tf_static",
        "/ground_truth",
    ] {
        assert!(payloads(&copied, t) == payloads(&src, t), "{t} copied");
    }

    // rosbags reads the replay output.
    let digest = py::digest(&py::python(), &clean);
    assert_eq!(digest["message_count"].as_u64(), Some(4));
    for (topic, t) in digest["topics"].as_object().unwrap() {
        assert_eq!(t["stored_hash"], t["computed_hash"], "{topic}");
    }

    // eval bag: clean and perturbed runs side by side.
    let json = dir.path().join("robust.json");
    let out = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args(["eval", "bag", "--gt"])
        .arg(&input)
        .args(["--pred"])
        .arg(&clean)
        .args(["--pred"])
        .arg(&fixed_out)
        .args(["--pred"])
        .arg(&noise_out)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("fixed roll=1 pitch=1"), "{stdout}");
    assert!(stdout.contains("noise roll~N(0,1.67)"), "{stdout}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(v["runs"].as_array().map(Vec::len), Some(3));
}

#[test]
fn replay_cli_refuses_bad_flags_and_bags() {
    let dir = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_bevheight");
    let out = Command::new(bin)
        .args([
            "replay",
            "nope",
            "--model",
            PRESET,
            "--random-weights",
            "-o",
        ])
        .arg(dir.path().join("o"))
        .args(["--perturb", "tilt=1"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("tilt"));
    // A bag without images.
    let empty: PathBuf = dir.path().join("empty");
    let mut w = bevheight::bag::BagWriter::create(&empty, bevheight::bag::WriterOptions::default())
        .unwrap();
    w.add_topic::<Detection3DArray>("/x").unwrap();
    w.finish().unwrap();
    let out = Command::new(bin)
        .arg("replay")
        .arg(&empty)
        .args(["--model", PRESET, "--random-weights", "-o"])
        .arg(dir.path().join("o2"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no image topic"), "{err}");
}

/// Log times in the order a bag's storage holds them (the MCAP records or sqlite3 rows as
/// written, not as [`BagReader`] yields them).
fn storage_order_times(bag: &Path, storage: StorageFormat) -> Vec<u64> {
    let file = std::fs::read_dir(bag)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == storage.extension()))
        .expect("a storage file");
    match storage {
        StorageFormat::Mcap => {
            let bytes = std::fs::read(&file).unwrap();
            mcap::MessageStream::new(&bytes)
                .unwrap()
                .map(|m| m.unwrap().log_time)
                .collect()
        }
        StorageFormat::Sqlite3 => {
            let conn = rusqlite::Connection::open(&file).unwrap();
            let mut stmt = conn
                .prepare("SELECT timestamp FROM messages ORDER BY id")
                .unwrap();
            stmt.query_map([], |r| r.get::<_, i64>(0))
                .unwrap()
                .map(|t| t.unwrap() as u64)
                .collect()
        }
    }
}

#[test]
fn a_bag_stored_out_of_log_time_order_replays_and_evaluates_like_its_sorted_copy() {
    use bevheight::bag::{BagWriter, WriterOptions};
    use bevheight::data::sidecar::SIDECAR_FILE;

    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("dair");
    synth_fixture(&root, 3, 960, 540);
    let sorted = convert_fixture(&root, &dir.path().join("in"), StorageFormat::Mcap);
    let device = burn::tensor::Device::flex();
    let detector = Detector::load(Path::new(PRESET), None, &device).unwrap();
    let eval = |gt: &Path, pred: &Path| -> String {
        let out = Command::new(env!("CARGO_BIN_EXE_bevheight"))
            .args(["eval", "bag", "--gt"])
            .arg(gt)
            .arg("--pred")
            .arg(pred)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let reference = dir.path().join("sorted_out");
    run(&sorted, &reference, &detector, &ReplayOptions::default());
    let want = detections(&reference);
    assert_eq!(want.len(), 3);
    let want_eval = eval(&sorted, &reference);

    // The same messages stored newest stamp first (messages of one stamp keep their order:
    // rosbag2 breaks ties by storage order, so a reordered tie is a different bag).
    let reader = BagReader::open(&sorted).unwrap();
    let mut groups: Vec<Vec<bevheight::bag::BagMessage>> = Vec::new();
    for m in reader.messages(&ReadFilter::default()).unwrap() {
        let m = m.unwrap();
        match groups.last_mut() {
            Some(g) if g[0].log_time_ns == m.log_time_ns => g.push(m),
            _ => groups.push(vec![m]),
        }
    }
    assert!(groups.len() >= 3, "several stamps to reorder");
    let all: Vec<_> = groups.into_iter().rev().flatten().collect();
    for storage in [StorageFormat::Mcap, StorageFormat::Sqlite3] {
        let shuffled = dir
            .path()
            .join(format!("reversed_{}", storage.identifier()));
        let mut w = BagWriter::create(&shuffled, WriterOptions::new(storage)).unwrap();
        let mut ids = std::collections::HashMap::new();
        for t in reader.topics() {
            ids.insert(
                t.name.clone(),
                w.add_topic_by_name(&t.name, &t.type_name).unwrap(),
            );
        }
        for m in &all {
            w.write_raw(ids[&m.topic.name], m.log_time_ns, &m.data)
                .unwrap();
        }
        w.finish().unwrap();
        std::fs::copy(sorted.join(SIDECAR_FILE), shuffled.join(SIDECAR_FILE)).unwrap();
        let stored = storage_order_times(&shuffled, storage);
        assert!(
            stored.windows(2).any(|w| w[0] > w[1]),
            "{storage:?}: the storage order must differ from log time"
        );

        let out = dir.path().join(format!("out_{}", storage.identifier()));
        let record = run(&shuffled, &out, &detector, &ReplayOptions::default());
        assert_eq!(record.skipped_without_calibration, 0, "{storage:?}");
        let got = detections(&out);
        assert_eq!(got.len(), want.len(), "{storage:?}");
        for ((gt, _, gb), (wt, _, wb)) in got.iter().zip(&want) {
            assert_eq!(gt, wt, "{storage:?}: log time");
            assert!(
                gb == wb,
                "{storage:?}: detections at {gt} differ from the sorted bag's"
            );
        }
        assert_eq!(eval(&shuffled, &out), want_eval, "{storage:?}: eval bag");
    }
}
