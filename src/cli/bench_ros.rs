//! `bevheight bench ros-ingest`: how fast 1080p frames from rclpy reach the node.
//!
//! For each case (raw bgr8 `Image` or JPEG `CompressedImage`; 10 or 25 Hz; reliable or
//! best-effort publisher) it starts the rclpy peer (`tests/py/ros_peer.py`, scenario `stream`)
//! and this binary's `node` with the tiny test model on a private `ROS_DOMAIN_ID`, streams for
//! a few seconds and reads the node's `/diagnostics` through the peer: frames received
//! (delivered rate) and the ingest latency (header stamp → decoded frame in the slot,
//! p50/p95 over the last 200 frames). Needs a Python with the packages of
//! `tests/py/requirements.txt` (`scripts/test.sh` makes `.venv` with them).

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, ExitCode, Stdio};
use std::time::Duration;

use anyhow::{Context, anyhow};

use crate::calib;

/// The rclpy peer and what it streams (shared by the ROS benchmarks).
#[derive(Debug, Clone, clap::Args)]
pub struct PeerArgs {
    /// The peer script.
    #[arg(long, default_value = "tests/py/ros_peer.py")]
    pub peer: PathBuf,
    /// A 1920×1080 image to stream.
    #[arg(
        long,
        default_value = "tests/fixtures/official_bevheight/input_image_1920x1080.png"
    )]
    pub image: PathBuf,
    /// Its calibration (K for CameraInfo, the pose for /tf_static).
    #[arg(long, default_value = "calib/roadside_example.yaml")]
    pub calib: PathBuf,
    /// Python interpreter (default: `BEVHEIGHT_PYTHON`, else `.venv/bin/python`, else `python3`).
    #[arg(long, default_value_t = super::python_interpreter())]
    pub python: String,
}

/// Arguments of `bevheight bench ros-ingest`.
#[derive(Debug, Clone, clap::Args)]
pub struct RosIngestArgs {
    /// The peer.
    #[command(flatten)]
    pub peer: PeerArgs,
    /// The model preset the node runs while it ingests.
    #[arg(long, default_value = "config/models/bevheight_tiny_random.yaml")]
    pub model: PathBuf,
    /// Seconds streamed per case.
    #[arg(long, default_value_t = 5.0)]
    pub seconds: f64,
}

struct Case {
    kind: &'static str,
    hz: f64,
    reliable: bool,
}

/// The peer's inputs written once: the frame raw and as JPEG, the calibration's pose and K,
/// and a node params file for `model_params` (the `model:` mapping).
pub(super) struct Setup {
    pub(super) dir: PathBuf,
    width: u32,
    height: u32,
    base_spec: serde_json::Value,
}

impl Setup {
    pub(super) fn new(
        image: &std::path::Path,
        calib_path: &std::path::Path,
        model_params: &str,
    ) -> anyhow::Result<Self> {
        let dir = std::env::temp_dir().join(format!("bevheight-bench-ros-{}", std::process::id()));
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let rgb = image::open(image)
            .with_context(|| format!("reading {}", image.display()))?
            .to_rgb8();
        std::fs::write(dir.join("image.rgb"), rgb.as_raw())?;
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 90).encode_image(&rgb)?;
        std::fs::write(dir.join("image.jpg"), &jpeg)?;
        let calibration = calib::load_complete(calib_path)?;
        let iso = calibration.extrinsics.camera_to_road;
        let (t, q, k) = (
            iso.translation.vector,
            iso.rotation.coords,
            calibration.intrinsics.k,
        );
        std::fs::write(
            dir.join("params.yaml"),
            format!(
                "/**:\n  ros__parameters:\n    model: {model_params}\n    \
                 road_frame: road\n    camera_frame: camera_optical\n    diagnostics_period_s: 0.25\n"
            ),
        )?;
        let base_spec = serde_json::json!({
            "image_raw": dir.join("image.rgb"), "image_jpeg": dir.join("image.jpg"),
            "width": rgb.width(), "height": rgb.height(), "camera_frame": "camera_optical",
            "k": [k[(0, 0)], k[(0, 1)], k[(0, 2)], k[(1, 0)], k[(1, 1)], k[(1, 2)],
                  k[(2, 0)], k[(2, 1)], k[(2, 2)]],
            "tf_static": [{"parent": "road", "child": "camera_optical",
                           "t": [t.x, t.y, t.z], "q": [q.x, q.y, q.z, q.w]}],
        });
        Ok(Self {
            dir,
            width: rgb.width(),
            height: rgb.height(),
            base_spec,
        })
    }

    /// The base spec with `extra`'s keys added.
    pub(super) fn spec(&self, extra: serde_json::Value) -> serde_json::Value {
        let mut spec = self.base_spec.clone();
        if let (Some(base), Some(extra)) = (spec.as_object_mut(), extra.as_object()) {
            base.extend(extra.clone());
        }
        spec
    }
}

/// Runs every case and prints the table.
pub fn run(args: &RosIngestArgs) -> anyhow::Result<ExitCode> {
    let model = std::fs::canonicalize(&args.model)
        .with_context(|| format!("model preset {}", args.model.display()))?;
    let setup = Setup::new(
        &args.peer.image,
        &args.peer.calib,
        &format!("{{preset: {}, random_weights: true}}", model.display()),
    )?;
    let exe = std::env::current_exe().context("this binary's path")?;
    let cases: Vec<Case> = ["raw", "jpeg"]
        .into_iter()
        .flat_map(|kind| {
            [10.0, 25.0].into_iter().flat_map(move |hz| {
                [true, false]
                    .into_iter()
                    .map(move |reliable| Case { kind, hz, reliable })
            })
        })
        .collect();
    println!(
        "| input | rate | publisher | sent | delivered | delivered rate | ingest p50 | ingest p95 |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (i, case) in cases.iter().enumerate() {
        let spec = setup.spec(serde_json::json!({
            "image_hz": case.hz, "param_hz": 0.0, "seconds": args.seconds, "pitches": [12.0],
            "kind": case.kind, "reliable_publisher": case.reliable, "timeout_s": 30,
        }));
        let spec_path = setup.dir.join("spec.json");
        std::fs::write(&spec_path, spec.to_string())?;
        let domain = (150 + i).to_string();
        let r = run_case(
            &args.peer.python,
            &args.peer.peer,
            &exe,
            &setup.dir,
            &spec_path,
            &domain,
            &[format!("image_transport:={}", transport(case.kind))],
        )?;
        let d = &r["diagnostics"];
        let before = &r["before"];
        let n = |v: &serde_json::Value, k: &str| -> u64 {
            v[k].as_str().and_then(|s| s.parse().ok()).unwrap_or(0)
        };
        let sent = r["sent"].as_array().map_or(0, Vec::len);
        let got = n(d, "frames_received") - n(before, "frames_received");
        println!(
            "| {}×{} {} | {} Hz | {} | {sent} | {got} | {:.1} Hz | {} ms | {} ms |",
            setup.width,
            setup.height,
            if case.kind == "raw" {
                "bgr8 Image"
            } else {
                "JPEG CompressedImage"
            },
            case.hz,
            if case.reliable {
                "reliable"
            } else {
                "best effort"
            },
            got as f64 / args.seconds,
            d["ingest_latency_p50_ms"].as_str().unwrap_or("n/a"),
            d["ingest_latency_p95_ms"].as_str().unwrap_or("n/a"),
        );
    }
    let _ = std::fs::remove_dir_all(&setup.dir);
    Ok(ExitCode::SUCCESS)
}

/// Arguments of `bevheight bench ros-node`.
#[derive(Debug, Clone, clap::Args)]
pub struct RosNodeArgs {
    /// The peer.
    #[command(flatten)]
    pub peer: PeerArgs,
    /// The weights the node runs (default: the embedded model's package).
    #[arg(long, default_value = "models/bevheight_synth_tiny_640.bpk")]
    pub weights: PathBuf,
    /// Camera rate, Hz.
    #[arg(long, default_value_t = 10.0)]
    pub hz: f64,
    /// Rate of `camera.pose.pitch` sets, Hz (0: none).
    #[arg(long, default_value_t = 20.0)]
    pub param_hz: f64,
    /// Seconds streamed per case.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
}

/// `bench ros-node`: the node with a real model under a camera stream and pose changes, from an
/// rclpy peer on this machine: frames sent, detections published (matched by stamp), the
/// fraction, and the latency from the header stamp to the detection's arrival at the peer.
pub fn run_node(args: &RosNodeArgs) -> anyhow::Result<ExitCode> {
    let weights = std::fs::canonicalize(&args.weights)
        .with_context(|| format!("weights {}", args.weights.display()))?;
    let setup = Setup::new(
        &args.peer.image,
        &args.peer.calib,
        &format!(
            "{{preset: {}, weights: {}}}",
            super::demo::EMBEDDED_PRESET,
            weights.display()
        ),
    )?;
    let exe = std::env::current_exe().context("this binary's path")?;
    println!(
        "bench ros-node: {} ({}) under a {} Hz stream, camera.pose.pitch set at {} Hz, {} s per \
         case; rclpy peer and node on this machine",
        super::demo::EMBEDDED_PRESET,
        args.weights.display(),
        args.hz,
        args.param_hz,
        args.seconds
    );
    println!(
        "\n| case | sent | published | published % | latency p50 | latency p95 | pose sets ok |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|");
    // The node's image reader best effort (the default) and, for raw frames, reliable: a raw
    // 1080p frame is ~95 UDP fragments, and a best-effort reader loses the whole frame with any
    // one of them; a reliable reader has lost fragments repaired.
    let cases = [
        ("jpeg", "best_effort"),
        ("raw", "best_effort"),
        ("raw", "reliable"),
    ];
    for (i, (kind, reliability)) in cases.into_iter().enumerate() {
        let spec = setup.spec(serde_json::json!({
            "image_hz": args.hz, "param_hz": args.param_hz, "seconds": args.seconds,
            "pitches": [11.5, 12.0, 12.5], "kind": kind, "reliable_publisher": true,
            "timeout_s": 60,
        }));
        let spec_path = setup.dir.join("spec.json");
        std::fs::write(&spec_path, spec.to_string())?;
        let domain = (170 + i).to_string();
        let r = run_case(
            &args.peer.python,
            &args.peer.peer,
            &exe,
            &setup.dir,
            &spec_path,
            &domain,
            &[
                format!("image_transport:={}", transport(kind)),
                format!("image_reliability:={reliability}"),
            ],
        )?;
        let sent = r["sent"].as_array().map_or(0, Vec::len);
        let mut latencies: Vec<f64> = r["received"]
            .as_array()
            .map(|v| {
                v.iter()
                    .filter_map(|d| {
                        let stamp = d["stamp_ns"].as_i64()?;
                        let recv = d["recv_ns"].as_i64()?;
                        Some((recv - stamp) as f64 / 1e6)
                    })
                    .collect()
            })
            .unwrap_or_default();
        let published = latencies.len();
        latencies.sort_by(f64::total_cmp);
        let at = |q: f64| {
            latencies
                .get(((latencies.len().max(1) - 1) as f64 * q).round() as usize)
                .map_or("n/a".to_string(), |v| format!("{v:.1} ms"))
        };
        println!(
            "| {}×{} {}, {reliability} reader | {sent} | {published} | {:.1} | {} | {} | {}/{} |",
            setup.width,
            setup.height,
            if kind == "raw" {
                "bgr8 Image"
            } else {
                "JPEG CompressedImage"
            },
            100.0 * published as f64 / sent.max(1) as f64,
            at(0.5),
            at(0.95),
            r["param_ok"].as_u64().unwrap_or(0),
            r["param_sets"].as_u64().unwrap_or(0),
        );
    }
    let _ = std::fs::remove_dir_all(&setup.dir);
    Ok(ExitCode::SUCCESS)
}

/// The node's `image_transport` for a peer input kind: the one stream the camera sends (the
/// node's `-p` overrides of a case are `name:=value` texts).
pub(super) fn transport(kind: &str) -> &'static str {
    if kind == "jpeg" { "compressed" } else { "raw" }
}

#[allow(clippy::too_many_arguments)]
fn run_case(
    python: &str,
    peer_script: &std::path::Path,
    exe: &std::path::Path,
    dir: &std::path::Path,
    spec: &std::path::Path,
    domain: &str,
    overrides: &[String],
) -> anyhow::Result<serde_json::Value> {
    let mut peer = Command::new(python)
        .arg(peer_script)
        .args(["stream".as_ref(), spec.as_os_str()])
        .env("ROS_DOMAIN_ID", domain)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .with_context(|| format!("starting {python} {}", peer_script.display()))?;
    let mut lines = BufReader::new(peer.stdout.take().context("peer stdout")?).lines();
    let ready = lines.next().transpose()?.unwrap_or_default();
    if ready != "READY" {
        let _ = peer.kill();
        return Err(anyhow!("the peer printed {ready:?} instead of READY"));
    }
    let mut node = Command::new(exe)
        .args(["node", "--params-file"])
        .arg(dir.join("params.yaml"))
        .arg("--ros-args")
        .args(overrides.iter().flat_map(|o| ["-p", o.as_str()]))
        .env("ROS_DOMAIN_ID", domain)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .context("starting the node")?;
    let result = lines.next().transpose()?.unwrap_or_default();
    let _ = peer.wait();
    let _ = Command::new("kill")
        .args(["-TERM", &node.id().to_string()])
        .status();
    std::thread::sleep(Duration::from_millis(200));
    let _ = node.kill();
    let _ = node.wait();
    serde_json::from_str(&result).with_context(|| format!("peer result {result:?}"))
}
