//! One detection path: a converted synthetic bag through the running node (`replay --realtime`
//! against a real `bevheight node` process, RustDDS on both sides, at a twentieth of the bag's
//! pace), through `bevheight replay` and, frame by frame, through `bevheight detect`, all with the
//! shipped model and one score threshold, gives the same boxes; the node's are stamped like
//! their images and logged at the simulated time they arrived; rclpy
//! (Fast DDS) sees the player's `/clock` follow the bag's time line. Without a node the player
//! says what it waited for and leaves no bag.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use bevheight::bag::{BagReader, ReadFilter, StorageFormat};
use bevheight::data::convert::dair;
use bevheight::detector::Detections;
use bevheight::msgs::diagnostic_msgs::DiagnosticArray;
use bevheight::msgs::vision_msgs::Detection3DArray;

use crate::convert_bag::{convert_fixture, synth_fixture};

const WEIGHTS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/models/bevheight_synth_tiny_640.bpk"
);
const PRESET: &str = "bevheight_synth_tiny_640";
const FRAMES: usize = 4;
/// The node's `score_threshold` and the `--min-score` of `replay` and `detect`.
const THRESHOLD: &str = "0.3";

/// Subscribes `/clock` (best effort, like rclpy's TimeSource) until its stdin closes (or
/// `argv[1]` seconds pass) and prints how many it got and the first and last time.
const CLOCK_PROBE: &str = r#"
import json, sys, threading, time
import rclpy
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
rclpy.init()
node = rclpy.create_node("clock_probe")
got = []
node.create_subscription(Clock, "/clock", lambda m: got.append(m.clock.sec * 10**9 + m.clock.nanosec), qos_profile_sensor_data)
print("READY", flush=True)
done = threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
end = time.time() + float(sys.argv[1])
while time.time() < end and not done.is_set():
    rclpy.spin_once(node, timeout_sec=0.05)
print(json.dumps({"n": len(got), "first": got[0] if got else None, "last": got[-1] if got else None,
                  "sorted": got == sorted(got)}), flush=True)
"#;

fn read<T: bevheight::msgs::RosMessage>(bag: &Path, topic: &str) -> Vec<(u64, T)> {
    BagReader::open(bag)
        .unwrap()
        .messages(&ReadFilter::default().topic(topic))
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.log_time_ns, m.decode().unwrap())
        })
        .collect()
}

fn stamp_ns(a: &Detection3DArray) -> i64 {
    i64::from(a.header.stamp.sec) * 1_000_000_000 + i64::from(a.header.stamp.nanosec)
}

fn assert_same_detections(wire: &Detection3DArray, offline: &Detection3DArray) {
    assert_eq!(wire.header.frame_id, offline.header.frame_id);
    assert_eq!(
        wire.detections.len(),
        offline.detections.len(),
        "box count at {}",
        stamp_ns(wire)
    );
    for (w, o) in wire.detections.iter().zip(&offline.detections) {
        let (wb, ob) = (&w.bbox, &o.bbox);
        let close = |a: f64, b: f64, what: &str| {
            assert!((a - b).abs() <= 1e-4, "{what}: node {a} vs offline {b}");
        };
        close(wb.center.position.x, ob.center.position.x, "x");
        close(wb.center.position.y, ob.center.position.y, "y");
        close(wb.center.position.z, ob.center.position.z, "z");
        close(wb.size.x, ob.size.x, "length");
        close(wb.size.y, ob.size.y, "width");
        close(wb.size.z, ob.size.z, "height");
        close(
            wb.center.orientation.z,
            ob.center.orientation.z,
            "yaw quaternion z",
        );
        assert_eq!(w.results.len(), o.results.len());
        for (wr, or) in w.results.iter().zip(&o.results) {
            assert_eq!(wr.hypothesis.class_id, or.hypothesis.class_id);
            close(wr.hypothesis.score, or.hypothesis.score, "score");
        }
    }
}

/// The shipped model and a score threshold, as `replay` and `detect` take them.
fn model_args(min_score: &str) -> [&str; 6] {
    [
        "--model",
        PRESET,
        "--weights",
        WEIGHTS,
        "--min-score",
        min_score,
    ]
}

/// `bevheight replay` of `input` into `out` with the shipped model; its `/detections`.
fn offline_replay(input: &Path, out: &Path, min_score: &str) -> Vec<(u64, Detection3DArray)> {
    let run = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .arg("replay")
        .arg(input)
        .arg("-o")
        .arg(out)
        .args(model_args(min_score))
        .output()
        .expect("run bevheight replay");
    assert!(
        run.status.success(),
        "replay: {}",
        String::from_utf8_lossy(&run.stderr)
    );
    read(out, "/detections")
}

/// Frame `id`'s DAIR calibration as a bevheight YAML file with the image's size (DAIR's
/// intrinsic JSON has none; `convert` takes it from the image, as a camera_info would carry it).
fn calibration_yaml(root: &Path, id: &str, image: &Path, dir: &Path) -> std::path::PathBuf {
    let (intrinsic, _) = bevheight::calib::formats::dair::frame_calib_paths(root, id);
    let calib = bevheight::calib::load_complete(&intrinsic).unwrap();
    let (width, height) = image::image_dimensions(image).unwrap();
    let k: Vec<f64> = calib.intrinsics.k.transpose().iter().copied().collect();
    let m = calib.extrinsics.camera_to_road_matrix();
    let m: Vec<f64> = m.transpose().iter().copied().collect();
    let d = &calib.intrinsics.distortion;
    let text = format!(
        "image_width: {width}\nimage_height: {height}\ncamera_matrix: {k:?}\n\
         distortion_model: {}\ndistortion_coefficients: {:?}\ncamera_to_road:\n  matrix: {m:?}\n",
        d.model.ros_name(),
        d.coefficients
    );
    let path = dir.join(format!("{id}.yaml"));
    std::fs::write(&path, text).unwrap();
    path
}

/// `detect`'s boxes of frame `id` against the replay's, box by box in order.
fn assert_detect_matches(id: &str, detected: &Detections, reference: &Detection3DArray) {
    assert_eq!(
        detected.boxes.len(),
        reference.detections.len(),
        "frame {id}: detect and replay box counts"
    );
    for (b, r) in detected.boxes.iter().zip(&reference.detections) {
        let close = |a: f64, w: f64, what: &str| {
            assert!(
                (a - w).abs() <= 1e-5,
                "frame {id} {what}: detect {a} vs replay {w}"
            );
        };
        let (c, size) = (&r.bbox.center.position, &r.bbox.size);
        close(b.centre[0], c.x, "x");
        close(b.centre[1], c.y, "y");
        close(b.centre[2], c.z, "z");
        close(b.size[0], size.x, "length");
        close(b.size[1], size.y, "width");
        close(b.size[2], size.z, "height");
        close(
            (b.yaw / 2.0).sin(),
            r.bbox.center.orientation.z,
            "yaw quaternion z",
        );
        assert_eq!(b.class, r.results[0].hypothesis.class_id, "frame {id}");
        close(f64::from(b.score), r.results[0].hypothesis.score, "score");
    }
}

#[test]
fn one_bag_gives_the_same_boxes_through_the_node_replay_and_detect() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("dair");
    synth_fixture(&root, FRAMES, 640, 360);
    let input = convert_fixture(&root, &dir.path().join("in"), StorageFormat::Mcap);

    // The reference: `bevheight replay` with the same model and threshold.
    let offline_bag = dir.path().join("offline");
    let offline = offline_replay(&input, &offline_bag, THRESHOLD);
    assert_eq!(offline.len(), FRAMES);
    assert!(
        offline.iter().any(|(_, a)| !a.detections.is_empty()),
        "the shipped model finds nothing in the fixture: the comparison would be empty"
    );
    let everything = offline_replay(&input, &dir.path().join("all"), "0");
    let count = |v: &[(u64, Detection3DArray)]| v.iter().map(|(_, a)| a.detections.len()).sum();
    let (kept, all): (usize, usize) = (count(&offline), count(&everything));
    assert!(
        kept < all,
        "the threshold drops boxes ({kept} of {all} kept)"
    );

    // `bevheight detect` on each frame's image and calibration files.
    let ids = dair::frame_ids(&root, None, None).unwrap();
    assert_eq!(ids.len(), FRAMES);
    for (id, (_, reference)) in ids.iter().zip(&offline) {
        let image = root.join("image").join(format!("{id}.jpg"));
        let calib = calibration_yaml(&root, id, &image, dir.path());
        let out = Command::new(env!("CARGO_BIN_EXE_bevheight"))
            .arg("detect")
            .arg(&image)
            .arg("--calib")
            .arg(&calib)
            .args(model_args(THRESHOLD))
            .output()
            .expect("run bevheight detect");
        assert!(
            out.status.success(),
            "detect {id}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let detected: Detections = serde_json::from_slice(&out.stdout).expect("detect JSON");
        assert_detect_matches(id, &detected, reference);
    }

    let _turn = crate::ros_node::ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let domain = "71";
    let params = dir.path().join("params.yaml");
    std::fs::write(
        &params,
        format!(
            "/**:\n  ros__parameters:\n    model:\n      preset: {PRESET}\n      weights: {WEIGHTS}\n    \
             cameras: [camera]\n    road_frame: road\n    score_threshold: {THRESHOLD}\n    \
             diagnostics_period_s: 0.5\n    image_transport: compressed\n    use_sim_time: true\n"
        ),
    )
    .unwrap();
    let log = dir.path().join("node.log");
    let mut node = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args(["node", "--params-file", params.to_str().unwrap()])
        .env("ROS_DOMAIN_ID", domain)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .expect("spawn bevheight node");

    let probe = {
        let mut child = Command::new(crate::py::rclpy())
            .args(["-c", CLOCK_PROBE, "120"])
            .env("ROS_DOMAIN_ID", domain)
            .env("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn the clock probe");
        let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
        let ready = lines.next().and_then(Result::ok);
        assert_eq!(ready.as_deref(), Some("READY"), "clock probe did not start");
        (child, lines)
    };

    let out = dir.path().join("realtime");
    let played = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .arg("replay")
        .arg(&input)
        .args([
            "--realtime",
            "--rate",
            "0.05",
            "--wait-for-node",
            "120",
            "--drain",
            "3",
            // The node's best-effort `camera_info` subscription drops the first frame's
            // intrinsics if they come before its side of the match; CI's 2 cores run other
            // tests beside this one, so give discovery more than the default second.
            "--delay",
            "2",
        ])
        .args(["--record", "/camera/detections", "--record", "/diagnostics"])
        .arg("-o")
        .arg(&out)
        .env("ROS_DOMAIN_ID", domain)
        .output()
        .expect("run replay --realtime");
    let _ = Command::new("kill")
        .args(["-TERM", &node.id().to_string()])
        .status();
    let status = node.wait().unwrap();
    let node_log = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(
        played.status.success(),
        "replay --realtime failed:\n{}\nnode log:\n{node_log}",
        String::from_utf8_lossy(&played.stderr)
    );
    assert!(
        status.success(),
        "the node did not stop cleanly:\n{node_log}"
    );
    let stdout = String::from_utf8_lossy(&played.stdout);
    assert!(
        stdout.contains(&format!("played {FRAMES} images")),
        "{stdout}"
    );

    let recorded: Vec<(u64, Detection3DArray)> = read(&out, "/camera/detections");
    assert_eq!(
        recorded.len(),
        FRAMES,
        "at a twentieth of the bag's pace the node keeps up with every frame; node log:\n{node_log}"
    );
    for ((log_ns, wire), (offline_log_ns, reference)) in recorded.iter().zip(&offline) {
        assert_eq!(stamp_ns(wire), stamp_ns(reference), "frames in order");
        assert_eq!(*offline_log_ns as i64, stamp_ns(reference));
        // Logged at the simulated time it arrived: after its image, within the 0.1 s between
        // frames of the bag's time line (2 s of wall time at rate 0.05).
        let latency = *log_ns as i64 - stamp_ns(wire);
        assert!(
            (0..100_000_000).contains(&latency),
            "sim-time latency {latency} ns at {}",
            stamp_ns(wire)
        );
        assert_same_detections(wire, reference);
    }
    let diagnostics: Vec<(u64, DiagnosticArray)> = read(&out, "/diagnostics");
    assert!(!diagnostics.is_empty(), "no /diagnostics recorded");
    // Every frame ran with the camera_info and TF of its own stamp (the fixture's camera
    // changes every frame), none after giving up waiting and none dropped for want of them.
    let (_, last) = diagnostics.last().unwrap();
    let camera = last
        .status
        .iter()
        .find(|s| s.values.iter().any(|kv| kv.key == "frames_processed"))
        .expect("a camera status in /diagnostics");
    let value = |key: &str| {
        camera
            .values
            .iter()
            .find(|kv| kv.key == key)
            .map(|kv| kv.value.as_str())
    };
    let processed = FRAMES.to_string();
    assert_eq!(
        value("frames_processed"),
        Some(processed.as_str()),
        "{camera:?}"
    );
    // use_sim_time: the node's latency and status stamps are on the bag's time line (the
    // player's /clock), not the wall clock, which is years past the bag's stamps.
    assert_eq!(value("clock"), Some("sim"), "{camera:?}");
    let node_latency_ms: f64 = value("latency_p50_ms")
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no latency in {camera:?}"));
    assert!(
        (0.0..100.0).contains(&node_latency_ms),
        "the node's sim-time latency is {node_latency_ms} ms"
    );
    let first_stamp = stamp_ns(&offline[0].1);
    let last_stamp = stamp_ns(&offline[FRAMES - 1].1);
    let status_ns = bevheight::wire::time_to_ns(&last.header.stamp).unwrap();
    assert!(
        (first_stamp..last_stamp + 2_000_000_000).contains(&status_ns),
        "/diagnostics stamped {status_ns}, off the bag's time line {first_stamp}..{last_stamp}"
    );
    assert!(
        camera.values.iter().all(|kv| {
            !kv.key.starts_with("calibration_not_at_stamp") && !kv.key.starts_with("dropped.")
        }),
        "{camera:?}"
    );
    let metadata = std::fs::read_to_string(out.join("metadata.yaml")).unwrap();
    assert!(metadata.contains("/camera/detections"));

    let (mut child, mut lines) = probe;
    drop(child.stdin.take());
    let line = lines.next().and_then(Result::ok).unwrap_or_default();
    let _ = child.wait_timeout_or_kill(Duration::from_secs(10));
    let clock: serde_json::Value =
        serde_json::from_str(&line).unwrap_or_else(|e| panic!("clock probe printed {line:?}: {e}"));
    let n = clock["n"].as_u64().unwrap();
    // 40 Hz over ≥ 3 s of playback and drain.
    assert!(n >= 40, "rclpy got {n} /clock messages");
    assert_eq!(clock["sorted"], true, "/clock went backwards");
    let (first, last) = (
        clock["first"].as_i64().unwrap(),
        clock["last"].as_i64().unwrap(),
    );
    assert!(
        first >= first_stamp,
        "/clock began at {first}, before the bag ({first_stamp})"
    );
    assert!(
        last > last_stamp,
        "/clock ended at {last}, before the last image ({last_stamp})"
    );
    assert!(
        last < last_stamp + 2_000_000_000,
        "/clock ran {} ns past the bag at rate 0.05",
        last - last_stamp
    );
}

/// `wait` with a deadline for the probe, which exits on its own after its window.
trait WaitTimeout {
    fn wait_timeout_or_kill(&mut self, limit: Duration) -> std::io::Result<()>;
}

impl WaitTimeout for std::process::Child {
    fn wait_timeout_or_kill(&mut self, limit: Duration) -> std::io::Result<()> {
        let end = std::time::Instant::now() + limit;
        while std::time::Instant::now() < end {
            if self.try_wait()?.is_some() {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        self.kill()
    }
}

#[test]
fn realtime_replay_without_a_node_names_what_it_waited_for() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("dair");
    synth_fixture(&root, 1, 320, 180);
    let input = convert_fixture(&root, &dir.path().join("in"), StorageFormat::Sqlite3);
    let out = dir.path().join("realtime");
    let played = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .arg("replay")
        .arg(&input)
        .args([
            "--realtime",
            "--wait-for-node",
            "1",
            "--record",
            "/camera/detections",
        ])
        .arg("-o")
        .arg(&out)
        .env("ROS_DOMAIN_ID", "72")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&played.stderr);
    assert!(!played.status.success(), "succeeded without a node");
    assert!(
        stderr.contains("no subscriber on /camera/image/compressed")
            && stderr.contains("no publisher on /camera/detections")
            && stderr.contains("ROS_DOMAIN_ID=72"),
        "{stderr}"
    );
    assert!(!out.exists(), "an empty bag was left behind");
    let partial = dir.path().join("realtime.partial");
    assert!(!partial.exists(), "a partial bag was left behind");

    let refused = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .arg("replay")
        .arg(&input)
        .args(["--realtime", "--weights", WEIGHTS])
        .arg("-o")
        .arg(dir.path().join("x"))
        .output()
        .unwrap();
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("has its own model"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );

    let negative = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .arg("replay")
        .arg(&input)
        .args(["--realtime", "--delay=-1"])
        .arg("-o")
        .arg(dir.path().join("y"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&negative.stderr);
    assert!(!negative.status.success());
    assert!(
        stderr.contains("--delay -1: must be a non-negative"),
        "{stderr}"
    );
}
