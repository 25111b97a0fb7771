//! `bevheight replay` stopped by SIGINT mid-run finishes its bag: `metadata.yaml` written, the
//! bag at its final path, every detection so far readable by rosbags, exit code 130.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use bevheight::bag::{BagReader, ReadFilter, StorageFormat};

use crate::convert_bag::{convert_fixture, synth_fixture};

const SCENES: usize = 100;

#[test]
fn replay_interrupted_by_sigint_leaves_a_valid_bag() {
    let py = crate::py::python();
    let dir = tempfile::tempdir().expect("tempdir");
    let root = dir.path().join("scenes");
    synth_fixture(&root, SCENES, 960, 540);
    let input = convert_fixture(&root, &dir.path().join("in"), StorageFormat::Mcap);
    let out = dir.path().join("out");
    let partial = dir.path().join("out.partial");
    let child = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .arg("replay")
        .arg(&input)
        .arg("-o")
        .arg(&out)
        .args(["--model", "bevheight_synth_tiny_640", "--weights"])
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/models/bevheight_synth_tiny_640.bpk"
        ))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run bevheight replay");
    let t0 = Instant::now();
    while !partial.exists() {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "replay never started writing"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(400));
    Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill -INT");
    let output = child.wait_with_output().expect("wait");
    let (stdout, stderr) = (
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr),
    );
    assert_eq!(
        output.status.code(),
        Some(130),
        "stopped by the signal: {stdout}\n{stderr}"
    );
    assert!(stdout.contains("interrupted"), "{stdout}");
    assert!(!partial.exists(), "the bag moved to its final path");
    assert!(out.join("metadata.yaml").is_file());

    let reader = BagReader::open(&out).expect("our reader opens it");
    let ours = reader
        .messages(&ReadFilter::default().topic("/detections"))
        .expect("messages")
        .collect::<Result<Vec<_>, _>>()
        .expect("every message reads");
    let n = ours.len();
    assert!(
        n > 0 && n < SCENES,
        "stopped part way: {n} of {SCENES} frames"
    );
    let digest = crate::py::digest(&py, &out);
    let theirs = digest["rosbags"]
        .as_array()
        .expect("rosbags messages")
        .iter()
        .filter(|m| m["topic"] == "/detections")
        .count();
    assert_eq!(theirs, n, "rosbags reads every detection");
    assert_eq!(
        digest["topics"]["/detections"]["count"].as_u64(),
        Some(n as u64),
        "metadata counts what was written"
    );
}
