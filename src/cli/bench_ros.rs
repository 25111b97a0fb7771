//! `bevheight bench ros-ingest`: how fast 1080p frames from rclpy reach the node.
//!
//! For each case (raw bgr8 `Image` or JPEG `CompressedImage`; 10 or 25 Hz; reliable or
//! best-effort publisher) it starts the rclpy peer (`tests/py/ros_peer.py`, scenario `stream`)
//! and this binary's `node` with the tiny test model on a private `ROS_DOMAIN_ID`, streams for
//! a few seconds and reads the node's `/diagnostics` through the peer: frames received
//! (delivered rate) and the ingest latency (header stamp → decoded frame in the slot,
//! p50/p95 over the last 200 frames). Needs `python3` with the packages of `.ci/run`.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, ExitCode, Stdio};
use std::time::Duration;

use anyhow::{Context, anyhow};

use crate::calib;

/// Arguments of `bevheight bench ros-ingest`.
#[derive(Debug, Clone, clap::Args)]
pub struct RosIngestArgs {
    /// The peer script.
    #[arg(long, default_value = "tests/py/ros_peer.py")]
    pub peer: PathBuf,
    /// A 1920×1080 image to stream.
    #[arg(
        long,
        default_value = "../shared/golden/official_bevheight/input_image_1920x1080.png"
    )]
    pub image: PathBuf,
    /// Its calibration (K for CameraInfo, the pose for /tf_static).
    #[arg(long, default_value = "calib/roadside_example.yaml")]
    pub calib: PathBuf,
    /// The model preset the node runs while it ingests.
    #[arg(long, default_value = "config/models/bevheight_tiny_random.yaml")]
    pub model: PathBuf,
    /// Seconds streamed per case.
    #[arg(long, default_value_t = 5.0)]
    pub seconds: f64,
    /// Python interpreter.
    #[arg(long, default_value = "python3")]
    pub python: String,
}

struct Case {
    kind: &'static str,
    hz: f64,
    reliable: bool,
}

/// Runs every case and prints the table.
pub fn run(args: &RosIngestArgs) -> anyhow::Result<ExitCode> {
    let dir = std::env::temp_dir().join(format!("bevheight-bench-ros-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let rgb = image::open(&args.image)
        .with_context(|| format!("reading {}", args.image.display()))?
        .to_rgb8();
    std::fs::write(dir.join("image.rgb"), rgb.as_raw())?;
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 90).encode_image(&rgb)?;
    std::fs::write(dir.join("image.jpg"), &jpeg)?;
    let calibration = calib::load_complete(&args.calib)?;
    let iso = calibration.extrinsics.camera_to_road;
    let (t, q, k) = (
        iso.translation.vector,
        iso.rotation.coords,
        calibration.intrinsics.k,
    );
    let model = std::fs::canonicalize(&args.model)
        .with_context(|| format!("model preset {}", args.model.display()))?;
    std::fs::write(
        dir.join("params.yaml"),
        format!(
            "/**:\n  ros__parameters:\n    model: {{preset: {}, random_weights: true}}\n    \
             road_frame: road\n    camera_frame: camera_optical\n    diagnostics_period_s: 0.25\n",
            model.display()
        ),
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
        let spec = serde_json::json!({
            "image_raw": dir.join("image.rgb"), "image_jpeg": dir.join("image.jpg"),
            "width": rgb.width(), "height": rgb.height(), "camera_frame": "camera_optical",
            "k": [k[(0, 0)], k[(0, 1)], k[(0, 2)], k[(1, 0)], k[(1, 1)], k[(1, 2)],
                  k[(2, 0)], k[(2, 1)], k[(2, 2)]],
            "tf_static": [{"parent": "road", "child": "camera_optical",
                           "t": [t.x, t.y, t.z], "q": [q.x, q.y, q.z, q.w]}],
            "image_hz": case.hz, "param_hz": 0.0, "seconds": args.seconds, "pitches": [12.0],
            "kind": case.kind, "reliable_publisher": case.reliable, "timeout_s": 30,
        });
        let spec_path = dir.join("spec.json");
        std::fs::write(&spec_path, spec.to_string())?;
        let domain = (150 + i).to_string();
        let r = run_case(args, &exe, &dir, &spec_path, &domain)?;
        let d = &r["diagnostics"];
        let before = &r["before"];
        let n = |v: &serde_json::Value, k: &str| -> u64 {
            v[k].as_str().and_then(|s| s.parse().ok()).unwrap_or(0)
        };
        let sent = r["sent"].as_array().map_or(0, Vec::len);
        let got = n(d, "frames_received") - n(before, "frames_received");
        println!(
            "| 1920×1080 {} | {} Hz | {} | {sent} | {got} | {:.1} Hz | {} ms | {} ms |",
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
    let _ = std::fs::remove_dir_all(&dir);
    Ok(ExitCode::SUCCESS)
}

fn run_case(
    args: &RosIngestArgs,
    exe: &std::path::Path,
    dir: &std::path::Path,
    spec: &std::path::Path,
    domain: &str,
) -> anyhow::Result<serde_json::Value> {
    let mut peer = Command::new(&args.python)
        .arg(&args.peer)
        .args(["stream".as_ref(), spec.as_os_str()])
        .env("ROS_DOMAIN_ID", domain)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .with_context(|| format!("starting {} {}", args.python, args.peer.display()))?;
    let mut lines = BufReader::new(peer.stdout.take().context("peer stdout")?).lines();
    let ready = lines.next().transpose()?.unwrap_or_default();
    if ready != "READY" {
        let _ = peer.kill();
        return Err(anyhow!("the peer printed {ready:?} instead of READY"));
    }
    let mut node = Command::new(exe)
        .args(["node", "--params-file"])
        .arg(dir.join("params.yaml"))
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
