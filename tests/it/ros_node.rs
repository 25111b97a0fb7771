//! `bevheight node` against real ROS 2 peers: rclpy (PyPI `ros-jazzy-rclpy`, Fast DDS) publishes
//! images and CameraInfo and calls the parameter services; Cyclone DDS (PyPI `cyclonedds`)
//! publishes `/tf_static` and decodes the Detection3DArray, because the PyPI wheels have no
//! tf2_msgs / vision_msgs (see `tests/py/ros_peer.py`).
//!
//! Each test spawns the peer (which publishes `/tf_static` before the node starts), then the
//! built `bevheight` binary, on its own `ROS_DOMAIN_ID`; it stops the node with SIGTERM and
//! checks that it exits cleanly. The peers run in the interpreter of `crate::py` (the
//! repository's `.venv`); without it the tests fail with the fix.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use bevheight::calib::{self, Calibration};
use serde_json::{Value, json};

const PEER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/py/ros_peer.py");
const CALIB: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/calib/roadside_example.yaml");
const IMAGE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/official_bevheight/input_image_1920x1080.png"
);
const WEIGHTS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/official_bevheight/bevheight.ckpt"
);
const PRESET: &str = "bevheight_golden_small";
const CAMERA_FRAME: &str = "camera_optical";

struct Fixture {
    dir: tempfile::TempDir,
    calibration: Calibration,
    rgb: image::RgbImage,
}

impl Fixture {
    fn new() -> Self {
        let calibration = calib::load_complete(Path::new(CALIB)).expect("sample calibration");
        let rgb = image::open(IMAGE).expect("golden input image").to_rgb8();
        let dir = tempfile::tempdir().expect("tempdir");
        std::fs::write(dir.path().join("image.rgb"), rgb.as_raw()).expect("write raw");
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 90)
            .encode_image(&rgb)
            .expect("encode jpeg");
        std::fs::write(dir.path().join("image.jpg"), &jpeg).expect("write jpeg");
        Self {
            dir,
            calibration,
            rgb,
        }
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// The peer's spec: image files, K, and `/tf_static` road ← camera optical.
    fn spec(&self, extra: Value) -> PathBuf {
        let iso = self.calibration.extrinsics.camera_to_road;
        let (t, q) = (iso.translation.vector, iso.rotation.coords);
        let k = self.calibration.intrinsics.k;
        let mut spec = json!({
            "image_raw": self.path("image.rgb"),
            "image_jpeg": self.path("image.jpg"),
            "width": self.rgb.width(),
            "height": self.rgb.height(),
            "camera_frame": CAMERA_FRAME,
            "k": [k[(0, 0)], k[(0, 1)], k[(0, 2)], k[(1, 0)], k[(1, 1)], k[(1, 2)],
                  k[(2, 0)], k[(2, 1)], k[(2, 2)]],
            "tf_static": [{"parent": "road", "child": CAMERA_FRAME,
                           "t": [t.x, t.y, t.z], "q": [q.x, q.y, q.z, q.w]}],
            "timeout_s": 30,
        });
        if let (Value::Object(s), Value::Object(e)) = (&mut spec, extra) {
            s.extend(e);
        }
        let path = self.path("spec.json");
        std::fs::write(&path, spec.to_string()).expect("write spec");
        path
    }

    fn params(&self, extra: &str) -> PathBuf {
        let text = format!(
            "/**:\n  ros__parameters:\n    model:\n      preset: {PRESET}\n      weights: {WEIGHTS}\n    \
             road_frame: road\n    camera_frame: {CAMERA_FRAME}\n    diagnostics_period_s: 0.2\n    \
             image_transport: both\n{extra}"
        );
        let path = self.path("params.yaml");
        std::fs::write(&path, text).expect("write params");
        path
    }
}

struct Running {
    _turn: std::sync::MutexGuard<'static, ()>,
    node: Child,
    peer: Child,
    lines: mpsc::Receiver<String>,
    log: PathBuf,
}

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.peer.kill();
        let _ = self.node.kill();
        let _ = self.peer.wait();
        let _ = self.node.wait();
    }
}

/// One node test at a time: each runs a model and a DDS peer, and the timing checks need the
/// CPU they measure.
pub static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Starts the peer, waits for its `READY` (tf_static published), then starts the node.
fn start(
    py: &str,
    fx: &Fixture,
    scenario: &str,
    domain: u16,
    spec: &Path,
    params: &Path,
) -> Running {
    start_with_env(py, fx, scenario, domain, spec, params, &[])
}

/// [`start`] with extra environment variables for the node.
fn start_with_env(
    py: &str,
    fx: &Fixture,
    scenario: &str,
    domain: u16,
    spec: &Path,
    params: &Path,
    node_env: &[(&str, &str)],
) -> Running {
    let turn = ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let mut peer = Command::new(py)
        .args([PEER, scenario, spec.to_str().expect("utf-8")])
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn the python peer");
    let stdout = peer.stdout.take().expect("peer stdout");
    let (tx, lines) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let ready = lines
        .recv_timeout(Duration::from_secs(30))
        .expect("the peer did not print READY in 30 s");
    assert_eq!(ready, "READY", "peer said {ready:?}");
    let log = fx.path("node.log");
    let node = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args(["node", "--params-file", params.to_str().expect("utf-8")])
        .env("ROS_DOMAIN_ID", domain.to_string())
        .envs(node_env.iter().copied())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).expect("node log"))
        .spawn()
        .expect("spawn bevheight node");
    Running {
        _turn: turn,
        node,
        peer,
        lines,
        log,
    }
}

impl Running {
    /// The peer's result line, parsed.
    fn result(&self, timeout: Duration) -> Value {
        let line = self.lines.recv_timeout(timeout).unwrap_or_else(|_| {
            panic!(
                "no result from the peer in {timeout:?}; node log:\n{}",
                std::fs::read_to_string(&self.log).unwrap_or_default()
            )
        });
        serde_json::from_str(&line).unwrap_or_else(|e| panic!("peer printed {line:?}: {e}"))
    }

    /// Waits for the node to exit on its own; its status and log.
    fn node_exit(&mut self, timeout: Duration) -> (std::process::ExitStatus, String) {
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.node.try_wait().expect("wait node") {
                return (s, std::fs::read_to_string(&self.log).unwrap_or_default());
            }
            assert!(
                t0.elapsed() < timeout,
                "the node still runs after {timeout:?}; log:\n{}",
                std::fs::read_to_string(&self.log).unwrap_or_default()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// The peer's result, then a SIGTERM to the node, which must exit cleanly.
    fn finish(mut self, timeout: Duration) -> Value {
        let result = self.result(timeout);
        let pid = self.node.id().to_string();
        let status = Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .expect("kill -TERM");
        assert!(status.success());
        let t0 = Instant::now();
        let exit = loop {
            if let Some(s) = self.node.try_wait().expect("wait node") {
                break s;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(10),
                "the node did not stop within 10 s of SIGTERM"
            );
            std::thread::sleep(Duration::from_millis(50));
        };
        let log = std::fs::read_to_string(&self.log).unwrap_or_default();
        assert!(
            exit.success(),
            "node exit {exit:?} after SIGTERM; log:\n{log}"
        );
        assert!(log.contains("SIGTERM, shutting down"), "log:\n{log}");
        let misuse: Vec<&str> = log
            .lines()
            .filter(|l| l.contains("ERROR") && l.contains("ros2_client"))
            .take(3)
            .collect();
        assert!(
            misuse.is_empty(),
            "ros2-client complained about the node's endpoints: {misuse:?}"
        );
        result
    }
}

/// What `bevheight detect` gives for an image file with the sample calibration.
fn bevheight_detect(image: &Path) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args([
            "detect",
            image.to_str().expect("utf-8"),
            "--calib",
            CALIB,
            "--model",
            PRESET,
        ])
        .args(["--weights", WEIGHTS])
        .output()
        .expect("run bevheight detect");
    assert!(
        out.status.success(),
        "bevheight detect failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("detect JSON")
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// Boxes from the wire equal `bevheight detect`'s: same count and order, class, score,
/// geometric centre, size and yaw (the node's extrinsics came through TF, so allow float noise).
fn assert_same_boxes(wire: &Value, reference: &Value, what: &str) {
    let (w, r) = (
        wire["boxes"].as_array().expect("wire boxes"),
        reference["boxes"].as_array().expect("reference boxes"),
    );
    assert!(!r.is_empty(), "{what}: the reference has boxes to compare");
    assert_eq!(w.len(), r.len(), "{what}: box count");
    for (i, (a, b)) in w.iter().zip(r).enumerate() {
        assert_eq!(a["class"], b["class"], "{what} box {i}: class");
        assert!(
            (f(&a["score"]) - f(&b["score"])).abs() < 1e-5,
            "{what} box {i}: score {a} vs {b}"
        );
        for k in 0..3 {
            assert!(
                (f(&a["centre"][k]) - f(&b["centre"][k])).abs() < 1e-3,
                "{what} box {i}: centre {a} vs {b}"
            );
            assert!(
                (f(&a["size"][k]) - f(&b["size"][k])).abs() < 1e-4,
                "{what} box {i}: size {a} vs {b}"
            );
        }
        let dyaw = (f(&a["yaw"]) - f(&b["yaw"])).rem_euclid(std::f64::consts::TAU);
        assert!(
            dyaw.min(std::f64::consts::TAU - dyaw) < 1e-4,
            "{what} box {i}: yaw {a} vs {b}"
        );
        assert_eq!(
            a["quat_xy"],
            json!([0.0, 0.0]),
            "{what} box {i}: rotation about +z only"
        );
        assert_eq!(a["id"], json!(i.to_string()));
    }
}

fn diag<'a>(all: &'a Value, suffix: &str) -> &'a Value {
    let map = all.as_object().expect("diagnostics map");
    map.iter()
        .find(|(k, _)| k.ends_with(suffix))
        .map(|(_, v)| v)
        .unwrap_or_else(|| panic!("no diagnostics status ending {suffix:?} in {all}"))
}

fn count(d: &Value, key: &str) -> u64 {
    d[key].as_str().and_then(|s| s.parse().ok()).unwrap_or(0)
}

#[test]
fn detections_from_rclpy_images_equal_bevheight_detect() {
    let py = crate::py::rclpy();
    let fx = Fixture::new();
    let spec = fx.spec(json!({"markers": true}));
    let params = fx.params("    score_threshold: 0.0\n");
    let run = start(&py, &fx, "detect", 61, &spec, &params);
    let r = run.finish(Duration::from_secs(120));

    let png = fx.path("image.png");
    fx.rgb.save(&png).expect("png");
    let raw = &r["raw"];
    let det = &raw["detection"];
    assert!(det.is_object(), "no detection for the raw image: {r}");
    assert_eq!(
        det["stamp_ns"], raw["stamp_ns"],
        "header stamp = image stamp"
    );
    assert_eq!(det["frame_id"], "road", "header frame = road_frame");
    assert_same_boxes(det, &bevheight_detect(&png), "bgr8 Image");

    // The pose came from TF: the node does not echo it on /tf_static.
    assert_eq!(
        r["node_tf_static"],
        json!([]),
        "a pose from TF is never broadcast back"
    );

    let jpeg = &r["jpeg"];
    assert!(
        jpeg["detection"].is_object(),
        "no detection for the JPEG: {r}"
    );
    assert_eq!(jpeg["detection"]["stamp_ns"], jpeg["stamp_ns"]);
    assert_same_boxes(
        &jpeg["detection"],
        &bevheight_detect(&fx.path("image.jpg")),
        "JPEG",
    );

    let labels = &r["labels"];
    assert_eq!(
        labels["classes"].as_array().map(Vec::len),
        Some(10),
        "label_info {labels}"
    );
    assert_eq!(labels["ids"][0], 0);
    let markers = r["markers"].as_array().expect("markers");
    assert!(!markers.is_empty(), "a MarkerArray subscriber gets markers");
    assert_eq!(markers[0]["first_action"], 3, "DELETEALL first");
    assert_eq!(markers[0]["frame_id"], "road");
    let d = diag(&r["diagnostics"], ": camera");
    assert_eq!(d["intrinsics_source"], "camera_info");
    assert_eq!(d["extrinsics_source"], "tf");
    assert!(count(d, "frames_processed") >= 2, "{d}");
    assert!(
        d["latency_p50_ms"].as_str().is_some_and(|s| s != "n/a"),
        "{d}"
    );
}

const TINY: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/config/models/bevheight_tiny_random.yaml"
);

/// Node parameters with the tiny random-weight model (fast; its boxes mean nothing).
fn tiny_params(fx: &Fixture, extra: &str) -> PathBuf {
    model_params(fx, TINY, extra)
}

/// Node parameters running `preset` with random weights (with `cameras:` in `extra`, each
/// camera's own `camera_frame` goes in `extra` too: a top-level one is refused then).
fn model_params(fx: &Fixture, preset: &str, extra: &str) -> PathBuf {
    // Both image streams unless the test chooses one.
    let transport = if extra.contains("image_transport:") {
        ""
    } else {
        "    image_transport: both\n"
    };
    let camera_frame = if extra.contains("cameras:") {
        String::new()
    } else {
        format!("    camera_frame: {CAMERA_FRAME}\n")
    };
    let text = format!(
        "/**:\n  ros__parameters:\n    model:\n      preset: {preset}\n      random_weights: true\n    \
         road_frame: road\n{camera_frame}    diagnostics_period_s: 0.2\n{transport}{extra}"
    );
    let path = fx.path("params.yaml");
    std::fs::write(&path, text).expect("write params");
    path
}

/// Every received frame was processed or counted as replaced (newest wins) or as arriving
/// before the first calibration; at most one (the one being inferred) is still in flight.
fn assert_accounted(d: &Value) {
    let got = count(d, "frames_received");
    let accounted = count(d, "frames_processed")
        + count(d, "dropped.superseded")
        + count(d, "dropped.waiting_for_calibration");
    assert!(
        accounted <= got && got <= accounted + 1,
        "{got} received, {accounted} processed or counted: {d}"
    );
}

fn refused_with(results: &Value, needle: &str, what: &str) {
    let r = &results[0];
    assert_eq!(r["successful"], false, "{what} must be refused: {results}");
    let reason = r["reason"].as_str().unwrap_or_default();
    assert!(
        reason.to_lowercase().contains(needle),
        "{what}: reason {reason:?} should mention {needle:?}"
    );
}

#[test]
fn parameter_sets_change_the_generation_and_invalid_poses_are_refused() {
    let py = crate::py::rclpy();
    let fx = Fixture::new();
    let spec = fx.spec(json!({"new_pitch": 14.0}));
    let params = tiny_params(&fx, "");
    let r = start(&py, &fx, "params", 62, &spec, &params).finish(Duration::from_secs(120));

    assert_eq!(r["first"]["ok"], true, "{r}");
    assert_eq!(r["valid"][0]["successful"], true, "pitch 14° accepted: {r}");
    let (g0, g1) = (
        r["generation_before"].as_u64(),
        r["generation_after"].as_u64(),
    );
    assert!(g0.is_some() && g1 > g0, "generation {g0:?} → {g1:?}");
    assert_eq!(
        r["second"]["generation"].as_u64(),
        g1,
        "a later detection uses the new geometry: {r}"
    );
    let inv = &r["invalid"];
    refused_with(&inv["pitch_out_of_range"], "pitch", "pitch 170°");
    refused_with(&inv["below_plane"], "camera.pose.z", "z = −2 m");
    refused_with(&inv["wrong_type"], "type", "a string pitch");
    refused_with(&inv["fixed"], "fixed", "score_threshold at run time");
    assert_eq!(
        r["generation_end"].as_u64(),
        g1,
        "refusals keep the calibration"
    );
    let d = &r["diagnostics"];
    assert_eq!(d["extrinsics_source"], "parameters", "{d}");
}

#[test]
fn calibration_changes_at_20_hz_never_mix_or_lose_frames() {
    let py = crate::py::rclpy();
    let fx = Fixture::new();
    let spec = fx.spec(json!({
        "image_hz": 10.0, "param_hz": 20.0, "seconds": 4.0,
        "pitches": [12.0, 12.5, 13.0, 12.5],
        // JPEG frames: 6 MB raw bgr8 samples arrive only partly through RustDDS on a busy
        // 2-core machine (`bench ros-ingest`: 11–27 of 40–100), which would starve the stream.
        "kind": "jpeg",
    }));
    let params = tiny_params(&fx, "");
    let r = start(&py, &fx, "stream", 63, &spec, &params).finish(Duration::from_secs(120));

    let sets = r["param_sets"].as_u64().unwrap_or(0);
    assert!(sets >= 40, "about 80 parameter sets in 4 s: {sets}");
    assert_eq!(
        r["param_answered"].as_u64(),
        Some(sets),
        "every set answered"
    );
    assert_eq!(r["param_ok"].as_u64(), Some(sets), "every set accepted");
    let (before, after) = (&r["before"], &r["diagnostics"]);
    let delta = |k: &str| count(after, k) - count(before, k);
    // Every frame received during the stream was processed or replaced by a newer frame; none
    // waited for or was dropped by a rebuild.
    assert_eq!(delta("dropped.waiting_for_calibration"), 0, "{after}");
    assert_eq!(delta("dropped.detector_error"), 0, "{after}");
    // Over the whole run: at most the one frame being inferred is unaccounted for.
    assert_accounted(after);
    // The checks above hold at any rate; this one only asks for a real stream.
    assert!(
        delta("frames_received") >= 10,
        "a stream of frames: {after}"
    );
    // One generation per output stamp, and the generation moved during the stream.
    let mut per_stamp = std::collections::BTreeMap::new();
    for pair in after["recent_outputs"]
        .as_str()
        .unwrap_or_default()
        .split(',')
    {
        let (s, g) = pair.split_once(':').expect("stamp:generation");
        let prev = per_stamp.insert(s.to_owned(), g.to_owned());
        assert!(prev.is_none(), "stamp {s} output twice");
    }
    let gens: std::collections::BTreeSet<_> = per_stamp.values().collect();
    assert!(
        gens.len() >= 2,
        "outputs span several generations: {gens:?}"
    );
    let sent: std::collections::BTreeSet<i64> = r["sent"]
        .as_array()
        .expect("sent")
        .iter()
        .filter_map(Value::as_i64)
        .collect();
    let received = r["received"].as_array().expect("received");
    assert!(received.len() >= 2, "{r}");
    for d in received {
        assert!(sent.contains(&d["stamp_ns"].as_i64().unwrap_or(-1)));
    }
}

#[test]
fn a_publisher_faster_than_the_model_gets_bounded_latency_and_counted_drops() {
    let py = crate::py::rclpy();
    let fx = Fixture::new();
    let spec = fx.spec(json!({
        "image_hz": 25.0, "param_hz": 0.0, "seconds": 4.0, "pitches": [12.0],
        "reliable_publisher": false, "kind": "jpeg",
    }));
    // A model slower than the 40 ms period (the tiny test model keeps up with 25 Hz since the
    // fused CPU kernels): golden small, about 100 ms a frame on this 2-core machine.
    let params = model_params(&fx, "bevheight_golden_small", "");
    let r = start(&py, &fx, "stream", 64, &spec, &params).finish(Duration::from_secs(120));

    let (before, after) = (&r["before"], &r["diagnostics"]);
    let delta = |k: &str| count(after, k) - count(before, k);
    let (got, done, superseded) = (
        delta("frames_received"),
        delta("frames_processed"),
        delta("dropped.superseded"),
    );
    let sent = r["sent"].as_array().map_or(0, Vec::len);
    assert!(
        got >= 8,
        "a best-effort reader takes the stream: {got} of {sent} frames"
    );
    assert!(superseded > 0 && done < got, "the model is slower: {after}");
    assert_accounted(after);
    let received = r["received"].as_array().expect("received");
    let latencies: Vec<f64> = received
        .iter()
        .map(|d| (f(&d["recv_ns"]) - f(&d["stamp_ns"])) / 1e6)
        .collect();
    assert!(latencies.len() >= 2, "{r}");
    // No backlog: the newest frame wins, so latency stays near one inference, not growing.
    let p50: f64 = after["latency_p50_ms"]
        .as_str()
        .and_then(|s| s.parse().ok())
        .unwrap_or(f64::NAN);
    let worst = latencies.iter().cloned().fold(0.0, f64::max);
    assert!(
        worst < 4.0 * p50.max(250.0),
        "latencies {latencies:?} vs p50 {p50} ms"
    );
    eprintln!(
        "best-effort 1080p JPEG at up to 25 Hz: {sent} sent, {got} received, {done} processed, \
         {superseded} superseded, latency p50 {p50} ms, worst {worst:.0} ms"
    );
}

#[test]
fn malformed_inputs_are_counted_and_the_node_keeps_running() {
    let py = crate::py::rclpy();
    let fx = Fixture::new();
    let spec = fx.spec(json!({}));
    let params = tiny_params(&fx, "");
    let r = start(&py, &fx, "malformed", 65, &spec, &params).finish(Duration::from_secs(120));

    assert_eq!(r["first"], true, "{r}");
    assert_eq!(
        r["after"], true,
        "still detecting after the bad inputs: {r}"
    );
    let cam = diag(&r["diagnostics"], ": camera");
    let shared = diag(&r["diagnostics"], ": tf and parameters");
    let mut seen = 0;
    for key in [
        "malformed.step_too_small",
        "malformed.unknown_encoding",
        "malformed.data_too_short",
        "malformed.zero_size",
        "malformed.truncated_compressed",
        "malformed.format_mismatch",
        "malformed.corrupt_compressed",
        "malformed.unsupported_format",
        "malformed.empty_data",
        "malformed.camera_info_uncalibrated",
        "malformed.camera_info_k_not_finite",
    ] {
        assert!(count(cam, key) >= 1, "{key} counted: {cam}");
        seen += 1;
    }
    for key in [
        "malformed.tf_not_finite",
        "malformed.tf_non_unit_quaternion",
        "malformed.tf_empty_frame_id",
        "malformed.tf_self_transform",
    ] {
        assert!(count(shared, key) >= 1, "{key} counted: {shared}");
        seen += 1;
    }
    assert_eq!(r["params"]["pitch_nan"][0]["successful"], false, "{r}");
    refused_with(&r["params"]["pitch_range"], "pitch", "pitch 120°");
    assert_eq!(count(shared, "malformed.parameter_refused"), 2, "{shared}");
    seen += 2;
    assert!(seen >= 17);
}

#[test]
fn several_cameras_share_one_model_with_their_own_topics() {
    let py = crate::py::rclpy();
    let fx = Fixture::new();
    let spec = fx.spec(json!({"topic_prefix": "east/", "diag_suffix": ": east", "timeout_s": 40}));
    let params = tiny_params(
        &fx,
        "    cameras: [west, east]\n    west: {camera_frame: west_optical}\n",
    );
    let r = start(&py, &fx, "detect", 66, &spec, &params).finish(Duration::from_secs(150));

    let det = &r["raw"]["detection"];
    assert!(det.is_object(), "east/detections for east/image: {r}");
    assert_eq!(det["stamp_ns"], r["raw"]["stamp_ns"]);
    assert!(
        r["jpeg"]["detection"].is_object(),
        "east/image/compressed: {r}"
    );
    assert_eq!(
        r["labels"]["classes"],
        json!(["car", "pedestrian", "cyclist"])
    );
    let east = diag(&r["diagnostics"], ": east");
    let west = diag(&r["diagnostics"], ": west");
    assert!(count(east, "frames_processed") >= 2, "{east}");
    assert_eq!(east["extrinsics_source"], "tf", "{east}");
    assert_eq!(
        count(west, "frames_received"),
        0,
        "west got none of east's frames: {west}"
    );
    assert!(
        west["waiting_for"]
            .as_str()
            .is_some_and(|w| w.contains("intrinsics")),
        "{west}"
    );
}

/// Runs the node for `secs` seconds with `ros_args` after `--ros-args`, stops it with SIGTERM
/// and returns its stderr (the node must exit cleanly).
fn node_log_with(fx: &Fixture, domain: &str, ros_args: &[&str], secs: u64) -> String {
    let params = tiny_params(fx, "");
    let log = fx.path(&format!("log_{domain}.txt"));
    let mut node = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args(["node", "--params-file"])
        .arg(&params)
        .arg("--ros-args")
        .args(ros_args)
        .env("ROS_DOMAIN_ID", domain)
        .env_remove("RUST_LOG")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).expect("log file"))
        .spawn()
        .expect("spawn bevheight node");
    std::thread::sleep(Duration::from_secs(secs));
    let _ = Command::new("kill")
        .args(["-TERM", &node.id().to_string()])
        .status();
    let exit = node.wait().expect("wait node");
    let text = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(exit.success(), "node exit {exit:?}; log:\n{text}");
    text
}

#[test]
fn the_log_level_follows_ros_args() {
    let fx = Fixture::new();
    let _turn = ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let info = node_log_with(&fx, "72", &["-r", "__node:=loud"], 4);
    assert!(info.contains("running on ROS domain 72"), "{info}");
    let warn = node_log_with(&fx, "73", &["--log-level", "warn"], 4);
    assert!(
        !warn.contains("running on ROS domain") && !warn.contains(" INFO "),
        "INFO records at --log-level warn:\n{warn}"
    );
    let bad = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args(["node", "--ros-args", "--log-level", "loud"])
        .output()
        .expect("run bevheight node");
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--log-level \"loud\""));
}

#[test]
fn the_node_subscribes_only_to_the_chosen_image_transport_and_names_the_other() {
    let py = crate::py::rclpy();
    let fx = Fixture::new();
    let spec = fx.spec(json!({"raw_seconds": 3.0}));
    let params = tiny_params(&fx, "    image_transport: compressed\n");
    let r = start(&py, &fx, "transport", 67, &spec, &params).finish(Duration::from_secs(120));
    assert_eq!(r["raw_answered"], 0, "raw frames are not subscribed: {r}");
    assert_eq!(r["jpeg_answered"], true, "{r}");
    let subs = &r["subscribers_end"];
    assert_eq!(
        (subs["image"].as_u64(), subs["image/compressed"].as_u64()),
        (Some(0), Some(1)),
        "the node reads image/compressed only: {r}"
    );
    let d = &r["while_raw"];
    assert_eq!(d["image_transport"], "compressed", "{d}");
    assert_eq!(d["image_topics"], "image/compressed", "{d}");
    let hint = d["unsubscribed_publishers./image"]
        .as_str()
        .unwrap_or_default();
    assert!(
        hint.contains("set image_transport: raw"),
        "diagnostics name the fix: {d}"
    );
    let message = d["_message"].as_str().unwrap_or_default();
    assert_eq!(
        d["_level"], 2,
        "ERROR: no images on the subscribed stream: {d}"
    );
    assert!(
        message.contains("waiting for images") && message.contains("set image_transport: raw"),
        "the status message names the fix: {message}"
    );
}

#[test]
fn detector_errors_raise_the_camera_status_to_error() {
    let py = crate::py::rclpy();
    let fx = Fixture::new();
    // JPEG frames and a long window that ends once the status names the errors: 6 MB raw
    // frames through a best-effort reader can all be lost on a busy 2-core machine (a CI run
    // saw none of 30 arrive in 6 s).
    let spec = fx.spec(json!({"image_hz": 5.0, "seconds": 40.0, "kind": "jpeg",
                              "until_message": "detector failed", "after_s": 1.0}));
    let params = tiny_params(&fx, "");
    let run = start_with_env(
        &py,
        &fx,
        "faults",
        68,
        &spec,
        &params,
        &[("BEVHEIGHT_FAULT_INJECT", "detector_error")],
    );
    let r = run.finish(Duration::from_secs(120));
    assert_eq!(r["answered"], 0, "{r}");
    let statuses = r["statuses"].as_array().expect("statuses");
    let failed = statuses
        .iter()
        .find(|s| {
            s["message"]
                .as_str()
                .unwrap_or("")
                .contains("detector failed")
        })
        .unwrap_or_else(|| panic!("no status names the detector errors: {r}"));
    assert_eq!(failed["level"], 2, "ERROR when every frame fails: {failed}");
    let errors: u64 = failed["detector_errors"]
        .as_str()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    assert!(errors > 0, "{failed}");
    assert_eq!(failed["dropped.detector_error"], failed["detector_errors"]);
}

#[test]
fn a_panic_in_the_inference_thread_reports_error_and_exits_non_zero() {
    let py = crate::py::rclpy();
    let fx = Fixture::new();
    let spec = fx.spec(json!({"image_hz": 5.0, "seconds": 40.0, "kind": "jpeg",
                              "until_message": "panicked", "after_s": 0.5}));
    let params = tiny_params(&fx, "");
    let mut run = start_with_env(
        &py,
        &fx,
        "faults",
        69,
        &spec,
        &params,
        &[("BEVHEIGHT_FAULT_INJECT", "panic_after=2")],
    );
    let r = run.result(Duration::from_secs(120));
    let (status, log) = run.node_exit(Duration::from_secs(10));
    assert!(
        !status.success() && status.code().is_some(),
        "the node exits with an error code by itself: {status:?}\n{log}"
    );
    assert!(
        log.contains("the inference thread panicked: injected panic after 2 frame(s)"),
        "{log}"
    );
    assert_eq!(r["answered"], 2, "two frames before the panic: {r}");
    let statuses = r["statuses"].as_array().expect("statuses");
    let last = statuses
        .iter()
        .rev()
        .find(|s| s["message"].as_str().unwrap_or("").contains("panicked"))
        .unwrap_or_else(|| panic!("no status reports the panic: {r}"));
    assert_eq!(last["level"], 2, "{last}");
}

#[test]
fn a_stopped_and_continued_node_keeps_detecting() {
    // SIGSTOP/SIGCONT (docker pause, a supervisor, a debugger) makes epoll_wait fail with
    // EINTR in every DDS thread; unpatched rustdds ended its event loop and discovery threads
    // on it and the node went silent for good (vendor/rustdds/README.md).
    let py = crate::py::rclpy();
    let fx = Fixture::new();
    let pid_file = fx.path("node.pid");
    let spec = fx.spec(json!({"pid_file": pid_file, "cycles": 3, "stopped_s": 1.0}));
    let params = tiny_params(&fx, "    image_transport: compressed\n");
    let run = start(&py, &fx, "stop_continue", 75, &spec, &params);
    std::fs::write(&pid_file, run.node.id().to_string()).expect("pid file");
    let r = run.finish(Duration::from_secs(180));
    assert_eq!(r["first"], true, "{r}");
    assert_eq!(
        r["after_continue"],
        json!([true, true, true]),
        "detections after every stop and continue: {r}"
    );
}

#[test]
fn log_records_at_the_node_level_reach_rosout() {
    let py = crate::py::rclpy();
    let fx = Fixture::new();
    let spec = fx.spec(json!({}));
    let params = tiny_params(&fx, "");
    let t0 = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as i64;
    let r = start(&py, &fx, "rosout", 70, &spec, &params).finish(Duration::from_secs(120));
    assert_eq!(r["detected"], true, "{r}");
    assert_eq!(r["refused"][0]["successful"], false, "{r}");
    let logs = r["logs"].as_array().expect("logs");
    let find = |level: u64, needle: &str| {
        logs.iter()
            .find(|l| l["level"] == level && l["msg"].as_str().unwrap_or_default().contains(needle))
    };
    let started = find(20, "running on ROS domain 70")
        .unwrap_or_else(|| panic!("the INFO start line is not on /rosout: {logs:?}"));
    assert_eq!(started["name"], "bevheight", "rcl's logger name: {started}");
    assert!(
        started["function"]
            .as_str()
            .unwrap_or_default()
            .starts_with("bevheight::ros"),
        "{started}"
    );
    let stamp = started["stamp_ns"].as_i64().unwrap_or(0);
    assert!(
        stamp >= t0 && stamp < t0 + 120_000_000_000,
        "stamped on the node's clock: {started}"
    );
    let refused = find(30, "camera.pose.pitch")
        .unwrap_or_else(|| panic!("the WARN of the refused pose is not on /rosout: {logs:?}"));
    assert!(
        refused["msg"]
            .as_str()
            .unwrap_or_default()
            .contains("refused"),
        "{refused}"
    );
    assert!(
        logs.iter().all(|l| l["level"].as_u64() >= Some(20)),
        "nothing below the node's INFO level: {logs:?}"
    );
    assert!(
        logs.iter().all(|l| {
            let f = l["function"].as_str().unwrap_or_default();
            !f.starts_with("rustdds") && !f.starts_with("ros2_client")
        }),
        "the DDS stack's own records stay off /rosout: {logs:?}"
    );
}

#[test]
fn a_pose_from_the_file_or_parameters_is_broadcast_on_tf_static() {
    let py = crate::py::rclpy();
    let fx = Fixture::new();
    let spec = fx.spec(json!({"new_pitch": 14.0}));
    let params = tiny_params(
        &fx,
        &format!(
            "    calibration:\n      file: {CALIB}\n      precedence:\n        \
             extrinsics: [parameters, file]\n"
        ),
    );
    let r = start(&py, &fx, "tf_out", 71, &spec, &params).finish(Duration::from_secs(120));
    assert_eq!(r["detected"], true, "{r}");
    let first = r["first"].as_array().expect("first");
    let sent = first
        .last()
        .unwrap_or_else(|| panic!("the node put no pose on /tf_static: {r}"));
    let t = &sent[0];
    assert_eq!(
        (t["parent"].as_str(), t["child"].as_str()),
        (Some("road"), Some(CAMERA_FRAME))
    );
    let iso = fx.calibration.extrinsics.camera_to_road;
    let (tr, q) = (iso.translation.vector, iso.rotation.coords);
    let got = |key: &str, i: usize| t[key][i].as_f64().unwrap();
    for (i, want) in [tr.x, tr.y, tr.z].into_iter().enumerate() {
        assert!((got("t", i) - want).abs() < 1e-9, "translation: {t}");
    }
    for (i, want) in [q.x, q.y, q.z, q.w].into_iter().enumerate() {
        assert!((got("q", i) - want).abs() < 1e-9, "rotation: {t}");
    }
    assert_eq!(r["valid"][0]["successful"], true, "{r}");
    let all = r["all"].as_array().expect("all");
    let after = all.last().expect("a pose after the set");
    assert_ne!(
        after[0]["q"], t["q"],
        "the pitch set is republished: {all:?}"
    );
    assert_eq!(r["camera"]["extrinsics_source"], "parameters", "{r}");
    // The node reads /tf_static too: only the peer's one transform counts, never its own.
    let shared = r["shared"]
        .as_object()
        .and_then(|m| m.iter().find(|(k, _)| k.ends_with("tf and parameters")))
        .map(|(_, v)| v.clone())
        .unwrap_or_else(|| panic!("no tf status: {r}"));
    assert_eq!(shared["transforms_received"], "1", "{shared}");
}

#[test]
fn pose_parameters_read_the_pose_in_effect_and_every_parameter_describes_itself() {
    let py = crate::py::rclpy();
    let fx = Fixture::new();
    let pose = fx.calibration.extrinsics.pose();
    let moved = calib::Extrinsics::from_pose(&calib::CameraPose {
        pitch_deg: pose.pitch_deg + 2.0,
        ..pose
    })
    .camera_to_road;
    let (t, q) = (moved.translation.vector, moved.rotation.coords);
    let spec = fx.spec(json!({
        "new_pitch": 14.0,
        "describe": ["camera.pose.pitch", "score_threshold", "image_transport",
                     "health.stall_periods", "model.preset"],
        "tf_static_2": [{"parent": "road", "child": CAMERA_FRAME,
                         "t": [t.x, t.y, t.z], "q": [q.x, q.y, q.z, q.w]}],
    }));
    let params = tiny_params(&fx, "");
    let r = start(&py, &fx, "param_info", 72, &spec, &params).finish(Duration::from_secs(120));
    assert_eq!(r["services"], true, "{r}");
    assert_eq!(r["detected"], true, "{r}");
    const DOUBLE: u64 = 3;
    let read = |which: &str, name: &str| -> f64 {
        let v = &r[which][name];
        assert_eq!(
            v[0].as_u64(),
            Some(DOUBLE),
            "{which}.{name} is a double: {r}"
        );
        v[1].as_f64().unwrap()
    };
    // From TF: the pose the TF chain gives.
    for (name, want) in [
        ("z", pose.z),
        ("pitch", pose.pitch_deg),
        ("yaw", pose.yaw_deg),
    ] {
        let got = read("pose_from_tf", name);
        assert!((got - want).abs() < 1e-6, "{name}: {got} vs {want}");
    }
    // TF moved the camera: the parameters follow.
    let after = read("pose_after_tf", "pitch");
    assert!(
        (after - (pose.pitch_deg + 2.0)).abs() < 1e-6,
        "pitch after the TF change: {after}"
    );
    // A set goes through the store and reads back.
    assert_eq!(r["set"][0]["successful"], true, "{r}");
    assert!(
        (read("pose_after_set", "pitch") - 14.0).abs() < 1e-12,
        "{r}"
    );
    assert_eq!(r["set_read_only"][0]["successful"], false, "{r}");

    let d = &r["described"];
    let pitch = &d["camera.pose.pitch"];
    assert_eq!(pitch["type"], DOUBLE);
    assert_eq!(pitch["read_only"], false, "{pitch}");
    assert!(
        pitch["description"].as_str().unwrap().contains("degrees"),
        "{pitch}"
    );
    let threshold = &d["score_threshold"];
    assert_eq!(threshold["read_only"], true, "{threshold}");
    assert_eq!(threshold["fp_range"], json!([[0.0, 1.0]]), "{threshold}");
    assert!(
        threshold["description"].as_str().unwrap().contains("score"),
        "{threshold}"
    );
    assert_eq!(
        d["image_transport"]["constraints"], "one of: raw, compressed, both",
        "{d}"
    );
    assert_eq!(
        d["health.stall_periods"]["fp_range"],
        json!([[1.0, 1000.0]])
    );
    assert!(
        d["model.preset"]["description"]
            .as_str()
            .unwrap()
            .contains("preset")
    );
    let listed: Vec<&str> = r["listed"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_str)
        .collect();
    for name in [
        "camera.pose.pitch",
        "score_threshold",
        "image_transport",
        "use_sim_time",
    ] {
        assert!(listed.contains(&name), "{name} not listed: {listed:?}");
    }
}

#[test]
fn autoware_output_carries_the_same_boxes_as_detected_objects() {
    let py = crate::py::rclpy();
    let fx = Fixture::new();
    let spec = fx.spec(json!({}));
    let params = fx.params("    score_threshold: 0.0\n    output_format: autoware\n");
    let r = start(&py, &fx, "autoware", 73, &spec, &params).finish(Duration::from_secs(120));
    assert_eq!(r["detections_received"], 0, "vision_msgs is off: {r}");
    let objects = &r["objects"];
    assert!(objects.is_object(), "no DetectedObjects for the frame: {r}");
    assert_eq!(objects["frame_id"], "road");
    let png = fx.path("image.png");
    fx.rgb.save(&png).expect("png");
    let reference = bevheight_detect(&png);
    let (o, b) = (
        objects["objects"].as_array().unwrap(),
        reference["boxes"].as_array().unwrap(),
    );
    assert!(!b.is_empty());
    assert_eq!(o.len(), b.len(), "one object per box");
    // Autoware's ObjectClassification labels of our classes.
    let label = |class: &str| match class.to_ascii_lowercase().as_str() {
        "car" | "van" => 1,
        "truck" | "construction_vehicle" => 2,
        "bus" => 3,
        "trailer" => 4,
        "motorcycle" | "motorcyclist" => 5,
        "bicycle" | "cyclist" => 6,
        "pedestrian" => 7,
        _ => 0, // barrier, traffic_cone, …
    };
    for (i, (a, b)) in o.iter().zip(b).enumerate() {
        assert_eq!(
            a["label"],
            label(b["class"].as_str().unwrap()),
            "object {i}: {a} vs {b}"
        );
        assert!(
            (f(&a["existence"]) - f(&b["score"])).abs() < 1e-5,
            "object {i}: {a}"
        );
        assert_eq!(a["existence"], a["class_probability"]);
        for k in 0..3 {
            assert!(
                (f(&a["centre"][k]) - f(&b["centre"][k])).abs() < 1e-3,
                "object {i}: {a} vs {b}"
            );
            assert!(
                (f(&a["size"][k]) - f(&b["size"][k])).abs() < 1e-4,
                "object {i}: {a} vs {b}"
            );
        }
        let dyaw = (f(&a["yaw"]) - f(&b["yaw"])).rem_euclid(std::f64::consts::TAU);
        assert!(
            dyaw.min(std::f64::consts::TAU - dyaw) < 1e-4,
            "object {i}: {a} vs {b}"
        );
        assert_eq!(
            (
                a["shape_type"].as_u64(),
                a["orientation_availability"].as_u64()
            ),
            (Some(0), Some(2))
        );
        assert_eq!(a["has_twist"], false);
    }
}
