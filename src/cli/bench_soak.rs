//! `bevheight bench soak`: the node with the embedded model under a long 1080p JPEG stream
//! and a flapping pose parameter, sampled once per window.
//!
//! The rclpy peer (`tests/py/ros_peer.py`, scenario `soak`) publishes JPEG `CompressedImage`s
//! with their `CameraInfo` at `--hz` and sets `camera.pose.pitch` at `--param-hz`; once per
//! window it prints what it sent, the detections it got back (matched by stamp, latency from
//! the header stamp to arrival) and the node's `/diagnostics`. This command samples the node
//! process's resident memory from `/proc` every second (a row gives the window's median) and
//! its open file descriptors at each of those lines, and prints a table, then checks the run: no crash (the node alive throughout, exit 0 on
//! SIGTERM), resident memory within the drift bound after the first window, and every input
//! accounted for (published = received − counted drops − malformed, peer's count = published).

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, ExitCode, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::Duration;

use anyhow::{Context, anyhow};

use super::bench_ros::{PeerArgs, Setup};

/// Arguments of `bevheight bench soak`.
#[derive(Debug, Clone, clap::Args)]
pub struct SoakArgs {
    /// The peer.
    #[command(flatten)]
    pub peer: PeerArgs,
    /// The weights the node runs (default: the embedded model's package).
    #[arg(long, default_value = "models/bevheight_synth_tiny_640.bpk")]
    pub weights: PathBuf,
    /// Minutes streamed.
    #[arg(long, default_value_t = 30.0)]
    pub minutes: f64,
    /// Seconds per table row.
    #[arg(long, default_value_t = 60.0)]
    pub window_s: f64,
    /// Camera rate, Hz.
    #[arg(long, default_value_t = 10.0)]
    pub hz: f64,
    /// Rate of `camera.pose.pitch` sets, Hz (0: none).
    #[arg(long, default_value_t = 20.0)]
    pub param_hz: f64,
    /// Largest allowed growth of resident memory after the first window, percent.
    #[arg(long, default_value_t = 5.0)]
    pub max_rss_drift_percent: f64,
    /// `ROS_DOMAIN_ID` of the run (private to it).
    #[arg(long, default_value_t = 190)]
    pub domain: u32,
}

/// Resident memory and open descriptors of a process, from `/proc`.
#[derive(Debug, Clone, Copy)]
struct ProcSample {
    rss_kib: u64,
    /// The anonymous part of `rss_kib` (heap, stacks): what a leak or allocator slack grows.
    anon_kib: u64,
    /// The file-backed part (the binary's code and embedded data paged in on first use).
    file_kib: u64,
    fds: usize,
}

fn sample(pid: u32) -> anyhow::Result<ProcSample> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status"))
        .with_context(|| format!("/proc/{pid}/status (is the node still running?)"))?;
    let field = |name: &str| -> anyhow::Result<u64> {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.split_whitespace().next()?.parse().ok())
            .with_context(|| format!("{name} in /proc status"))
    };
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd"))?.count();
    Ok(ProcSample {
        rss_kib: field("VmRSS:")?,
        anon_kib: field("RssAnon:")?,
        file_kib: field("RssFile:")?,
        fds,
    })
}

/// A counter from the node's diagnostics (0 when absent: a cause never seen).
fn counter(diag: &serde_json::Value, key: &str) -> u64 {
    diag[key].as_str().and_then(|s| s.parse().ok()).unwrap_or(0)
}

/// The node's counters whose keys start with `prefix`, as `cause=n` texts and their sum.
fn counters(diag: &serde_json::Value, prefix: &str) -> (Vec<String>, u64) {
    let mut named = Vec::new();
    let mut sum = 0;
    if let Some(map) = diag.as_object() {
        for (k, v) in map {
            if let (Some(cause), Some(n)) = (
                k.strip_prefix(prefix),
                v.as_str().and_then(|s| s.parse::<u64>().ok()),
            ) {
                named.push(format!("{cause}={n}"));
                sum += n;
            }
        }
    }
    (named, sum)
}

/// Kills the node when dropped (a failed run leaves no process behind).
struct NodeProcess(Child);

impl Drop for NodeProcess {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Runs the soak and prints the table; exit status 1 when a check fails.
pub fn run(args: &SoakArgs) -> anyhow::Result<ExitCode> {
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
    let seconds = args.minutes * 60.0;
    let spec = setup.spec(serde_json::json!({
        "image_hz": args.hz, "param_hz": args.param_hz, "seconds": seconds,
        "window_s": args.window_s, "pitches": [11.5, 12.0, 12.5], "kind": "jpeg",
        "reliable_publisher": true, "timeout_s": 60,
    }));
    let spec_path = setup.dir.join("spec.json");
    std::fs::write(&spec_path, spec.to_string())?;
    let exe = std::env::current_exe().context("this binary's path")?;
    let domain = args.domain.to_string();
    let mut peer = Command::new(&args.peer.python)
        .arg(&args.peer.peer)
        .args(["soak".as_ref(), spec_path.as_os_str()])
        .env("ROS_DOMAIN_ID", &domain)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .with_context(|| format!("starting {} {}", args.peer.python, args.peer.peer.display()))?;
    let stdout = peer.stdout.take().context("peer stdout")?;
    let (tx, lines) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let patience = Duration::from_secs_f64(args.window_s * 3.0 + 90.0);
    let next = |what: &str| -> anyhow::Result<serde_json::Value> {
        let line = lines
            .recv_timeout(patience)
            .map_err(|_| anyhow!("the peer printed no {what} within {patience:?}"))??;
        if line == "READY" {
            return Ok(serde_json::json!({"ready": true}));
        }
        serde_json::from_str(&line).with_context(|| format!("peer line {line:?}"))
    };
    if next("READY")?.get("ready").is_none() {
        return Err(anyhow!("the peer did not start with READY"));
    }
    let log_path = setup.dir.join("node.log");
    let mut node = NodeProcess(
        Command::new(&exe)
            .args(["node", "--params-file"])
            .arg(setup.dir.join("params.yaml"))
            .args(["--ros-args", "-p", "image_transport:=compressed"])
            .env("ROS_DOMAIN_ID", &domain)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log_path)?)
            .spawn()
            .context("starting the node")?,
    );
    let pid = node.0.id();
    println!(
        "bench soak: {} ({}), {} min of 1920×1080 JPEG at {} Hz with camera.pose.pitch set at {} \
         Hz; rclpy peer and node on this machine; one row per {} s",
        super::demo::EMBEDDED_PRESET,
        args.weights.display(),
        args.minutes,
        args.hz,
        args.param_hz,
        args.window_s
    );
    let start = next("start line")?;
    if let Some(e) = start.get("error") {
        return Err(anyhow!("peer: {e}"));
    }
    let first = sample(pid)?;
    println!(
        "\n| minutes | RSS MiB (median of 1 s samples) | anon + file MiB | heap live MiB | open fds | sent | published | latency p50 | latency p95 | pose sets ok | node received | node published | dropped | malformed |"
    );
    println!("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|");
    let mib = |s: ProcSample| s.rss_kib as f64 / 1024.0;
    let parts = |s: ProcSample| {
        format!(
            "{:.1} + {:.1}",
            s.anon_kib as f64 / 1024.0,
            s.file_kib as f64 / 1024.0
        )
    };
    println!(
        "| start | {:.1} | {} | {} | {} | | | | | | {} | {} | | |",
        mib(first),
        parts(first),
        start["diagnostics"]["process.heap_live_mib"]
            .as_str()
            .unwrap_or("n/a"),
        first.fds,
        counter(&start["diagnostics"], "frames_received"),
        counter(&start["diagnostics"], "frames_processed"),
    );
    // Resident memory sampled every second; a row gives its window's median, so one frame's
    // buffers in flight (a decoded 1080p frame is 6 MB) do not decide the drift.
    let rss_samples = Arc::new(Mutex::new(Vec::<ProcSample>::new()));
    let sampling = Arc::new(AtomicBool::new(true));
    {
        let (rss_samples, sampling) = (rss_samples.clone(), sampling.clone());
        std::thread::spawn(move || {
            while sampling.load(Ordering::Relaxed) {
                if let Ok(s) = sample(pid) {
                    rss_samples
                        .lock()
                        .unwrap_or_else(|p| p.into_inner())
                        .push(s);
                }
                std::thread::sleep(Duration::from_secs(1));
            }
        });
    }
    let mut samples = Vec::new();
    let mut crashed = None;
    let last = loop {
        let line = next("window line")?;
        if let Some(status) = node.0.try_wait()? {
            crashed = Some(format!("the node exited during the run: {status}"));
        }
        let mut s = match sample(pid) {
            Ok(s) => s,
            Err(e) => {
                crashed.get_or_insert(format!("{e:#}"));
                break line;
            }
        };
        let window: Vec<ProcSample> =
            std::mem::take(&mut *rss_samples.lock().unwrap_or_else(|p| p.into_inner()));
        if !window.is_empty() {
            let median = |f: fn(&ProcSample) -> u64| {
                let mut v: Vec<u64> = window.iter().map(f).collect();
                v.sort_unstable();
                v[v.len() / 2]
            };
            s.rss_kib = median(|p| p.rss_kib);
            s.anon_kib = median(|p| p.anon_kib);
            s.file_kib = median(|p| p.file_kib);
        }
        samples.push(s);
        let d = &line["diagnostics"];
        let ms = |k: &str| {
            line[k]
                .as_f64()
                .map_or("n/a".into(), |v| format!("{v:.1} ms"))
        };
        let (drops, _) = counters(d, "dropped.");
        let (_, malformed) = counters(d, "malformed.");
        println!(
            "| {:.1}{} | {:.1} | {} | {} | {} | {} | {} | {} | {} | {}/{} | {} | {} | {} | {malformed} |",
            line["window"].as_f64().unwrap_or(0.0) * args.window_s / 60.0,
            if line["final"] == true { " (end)" } else { "" },
            mib(s),
            parts(s),
            d["process.heap_live_mib"].as_str().unwrap_or("n/a"),
            s.fds,
            line["sent"],
            line["received"],
            ms("latency_p50_ms"),
            ms("latency_p95_ms"),
            line["param_ok"],
            line["param_sets"],
            counter(d, "frames_received"),
            counter(d, "frames_processed"),
            if drops.is_empty() {
                "none".to_owned()
            } else {
                drops.join(", ")
            },
        );
        if line["final"] == true {
            break line;
        }
    };
    sampling.store(false, Ordering::Relaxed);
    let _ = peer.wait();
    let _ = Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status();
    let mut exit = None;
    for _ in 0..100 {
        if let Some(status) = node.0.try_wait()? {
            exit = Some(status);
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    if crashed.is_none() && !exit.is_some_and(|s| s.success()) {
        crashed = Some(format!(
            "the node did not exit 0 on SIGTERM within 10 s: {exit:?}"
        ));
    }
    let log = std::fs::read_to_string(&log_path).unwrap_or_default();
    let panics = log.lines().filter(|l| l.contains("panicked")).count();

    let d = &last["diagnostics"];
    let totals = &last["totals"];
    let sent = totals["sent"].as_u64().unwrap_or(0);
    let peer_received = totals["received"].as_u64().unwrap_or(0);
    let received = counter(d, "frames_received");
    let published = counter(d, "frames_processed");
    let (drops, dropped) = counters(d, "dropped.");
    let (_, malformed) = counters(d, "malformed.");
    let rss_base = samples.first().map_or(first.rss_kib, |s| s.rss_kib) as f64;
    let rss_max = samples.iter().map(|s| s.rss_kib).max().unwrap_or(0) as f64;
    let rss_end = samples.last().map_or(0, |s| s.rss_kib) as f64;
    let drift = 100.0 * (rss_max - rss_base) / rss_base;
    let fd_range = (
        samples.iter().map(|s| s.fds).min().unwrap_or(0),
        samples.iter().map(|s| s.fds).max().unwrap_or(0),
    );
    println!("\n| check | measured | holds |");
    println!("|---|---|---|");
    let mut ok = true;
    let mut check = |name: &str, measured: String, holds: bool| {
        ok &= holds;
        println!(
            "| {name} | {measured} | {} |",
            if holds { "yes" } else { "NO" }
        );
    };
    check(
        "no crash",
        crashed.clone().unwrap_or_else(|| {
            format!("alive for the whole run, exit 0 on SIGTERM; {panics} panics in the log")
        }),
        crashed.is_none() && panics == 0,
    );
    check(
        "RSS drift after the first window",
        format!(
            "first window {:.1} MiB, max {:.1} MiB, end {:.1} MiB: +{drift:.2} %",
            rss_base / 1024.0,
            rss_max / 1024.0,
            rss_end / 1024.0
        ),
        drift < args.max_rss_drift_percent,
    );
    check(
        "open fds",
        format!(
            "{}..{} after start ({} at start)",
            fd_range.0, fd_range.1, first.fds
        ),
        fd_range.1 <= first.fds + 8,
    );
    check(
        "published = received − dropped − malformed",
        format!(
            "{published} = {received} − {dropped} ({}) − {malformed}",
            if drops.is_empty() {
                "none".to_owned()
            } else {
                drops.join(", ")
            }
        ),
        published + dropped + malformed == received,
    );
    check(
        "peer got every published output",
        format!(
            "{peer_received} matched of {sent} sent (node received {received}, before the \
             soak {})",
            counter(&start["diagnostics"], "frames_received")
        ),
        // The frames before the soak (the first detection's) are the node's, not the peer's.
        peer_received + counter(&start["diagnostics"], "frames_processed") == published,
    );
    check(
        "pose sets answered",
        format!(
            "{} ok, {} refused, {} unanswered of {}",
            totals["param_ok"],
            totals["param_failed"],
            totals["param_unanswered"],
            totals["param_sets"]
        ),
        totals["param_failed"] == 0 && totals["param_unanswered"] == 0,
    );
    let _ = std::fs::remove_dir_all(&setup.dir);
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
