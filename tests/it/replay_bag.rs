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
