//! `bevheight bench detect`: the per-frame cost of the test-time views. The embedded model (or
//! a package) detects the same synthetic roadside frames in one pass, with the flip, and with
//! the demo's views, in one run; the table shows medians and their ratio to the single pass.
//!
//! Each frame's calibration is prepared (lift tables built, pooling indices uploaded) before
//! its timed detections, as the node does on a calibration change; that preparation is timed
//! on its own, once per frame and case.

#![deny(missing_docs)]

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;

use super::demo::{
    EMBEDDED_PRESET, EMBEDDED_TEST_VIEWS, EMBEDDED_WEIGHTS, embedded_test_views, write_heldout,
};
use super::stats::percentiles;
use crate::detector::{Backend, DetectionSettings, Detector, TestView};
use crate::replay::folder::{FolderFrame, read_frame};
use crate::train::dataset::{Split, list_ids};

/// Arguments of `bench detect`.
#[derive(Debug, Clone, clap::Args)]
pub struct DetectBenchArgs {
    /// A `.bpk` package instead of the embedded model.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Synthetic frames (the demo's 640×360 scenes) to time.
    #[arg(long, default_value_t = 4)]
    pub frames: usize,
    /// Seed of the frames.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Timed detections per frame and case, after one warm-up detection.
    #[arg(long, default_value_t = 3)]
    pub iterations: usize,
    /// Compute backend: flex (CPU), or wgpu / cuda when built with that feature.
    #[arg(long, default_value = "flex")]
    pub backend: Backend,
}

/// The compared cases: a label and the test-time views beside the frame.
fn cases() -> Vec<(String, Vec<TestView>)> {
    vec![
        ("one pass".into(), Vec::new()),
        ("flip".into(), vec![TestView::FLIP]),
        (
            format!("demo: {}", EMBEDDED_TEST_VIEWS.join(" ")),
            embedded_test_views(),
        ),
    ]
}

/// Medians of one case, milliseconds.
struct CaseTimes {
    prepare: f64,
    preprocess: f64,
    network: f64,
    decode: f64,
    total: f64,
}

/// Runs the benchmark and prints its table.
///
/// # Errors
/// A model that does not load, unwritable temporary scenes, or a detection error.
pub fn run(args: &DetectBenchArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.frames > 0, "--frames must be at least 1");
    anyhow::ensure!(args.iterations > 0, "--iterations must be at least 1");
    let device = args.backend.device()?;
    let mut detector = match &args.weights {
        Some(path) => Detector::load_package(path, &device)?,
        None => Detector::load_static(EMBEDDED_PRESET, EMBEDDED_WEIGHTS, &device)?,
    };
    let dir = tempfile::tempdir().context("creating a temporary folder for the frames")?;
    write_heldout(dir.path(), args.frames, args.seed)?;
    let frames = list_ids(dir.path(), Split::Val)?
        .iter()
        .map(|id| read_frame(dir.path(), id))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| {
        std::thread::available_parallelism()
            .map(|n| format!("{n} (all cores)"))
            .unwrap_or_else(|_| "?".into())
    });
    let cfg = detector.config();
    println!(
        "bench detect: {}, input {}×{}, {} frames of 640×360 (seed {}), backend {}",
        args.weights.as_ref().map_or_else(
            || format!("embedded {EMBEDDED_PRESET}"),
            |p| p.display().to_string()
        ),
        cfg.input.width,
        cfg.input.height,
        frames.len(),
        args.seed,
        args.backend
    );
    println!(
        "threads: {threads}; per frame 1 warm-up + {} timed detections per case; median ms\n",
        args.iterations
    );
    println!("| case | passes | prepare | preprocess | network | decode | total | × one pass |");
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    let mut single_total = None;
    for (label, views) in cases() {
        detector.set_settings(DetectionSettings::new(0.0, views))?;
        let times = time_case(&detector, &frames, args.iterations)?;
        let base = *single_total.get_or_insert(times.total);
        println!(
            "| {label} | {} | {:.1} | {:.1} | {:.1} | {:.2} | {:.1} | {:.2} |",
            detector.test_views().len() + 1,
            times.prepare,
            times.preprocess,
            times.network,
            times.decode,
            times.total,
            times.total / base
        );
    }
    println!(
        "\nprepare: lift tables and pooling indices of a new calibration (every view's), once per \
         calibration; the other columns per frame (network includes the views' preprocessing)"
    );
    Ok(ExitCode::SUCCESS)
}

/// Times one case on every frame: its preparation once, then the detections.
fn time_case(
    detector: &Detector,
    frames: &[FolderFrame],
    iterations: usize,
) -> anyhow::Result<CaseTimes> {
    let (mut prepare, mut runs) = (Vec::new(), Vec::new());
    for frame in frames {
        // Every build is a new snapshot id, so no case reuses another case's tables.
        let start = Instant::now();
        let geometry = detector.geometry(&frame.calibration, 0)?;
        detector.prepare(&geometry)?;
        prepare.push(start.elapsed().as_secs_f64() * 1e3);
        detector.detect(&frame.frame, &geometry)?;
        for _ in 0..iterations {
            runs.push(detector.detect(&frame.frame, &geometry)?.timings);
        }
    }
    let median =
        |f: fn(&crate::detector::StageTimings) -> f64| percentiles(runs.iter().map(f).collect()).0;
    Ok(CaseTimes {
        prepare: percentiles(prepare).0,
        preprocess: median(|t| t.preprocess_ms),
        network: median(|t| t.network_ms),
        decode: median(|t| t.decode_ms),
        total: median(|t| t.total_ms),
    })
}
