//! `bevheight demo`: the README's main job, with nothing to download. It generates a held-out
//! synthetic roadside set (its seed differs from the training set's), runs the embedded model
//! (`models/bevheight_synth_tiny_640.bpk`, trained by `bevheight train` on `bevheight synth`
//! scenes; see `models/README.md`), writes the first scene's image with the 3D boxes drawn, a
//! BEV plot and the detections JSON, and prints the model's AP on the whole set.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};

use crate::data::labels::dair::read_dair_labels;
use crate::data::synth::{self, SynthConfig, writer};
use crate::detector::{Backend, Box3d, DetectionSettings, Detector, TestView};
use crate::eval::dair::{DEFAULT_SCORE_THRESHOLD, dair_label_to_road_box, score_folder};
use crate::eval::kitti::{Metric, Overlap};
use crate::eval::report::{ApKind, Sampling};
use crate::eval::{Class, Report};
use crate::replay::PerturbSpec;
use crate::replay::folder::{detect_folder, read_frame};
use crate::train::dataset::{Split, list_ids};

/// The preset of the embedded model.
pub const EMBEDDED_PRESET: &str = "bevheight_synth_tiny_640";

/// Bytes with the alignment burn's zero-copy loading needs: `include_bytes!` alone gives
/// alignment 1, and `BurnpackStore::from_static` views tensors in place (a misaligned `f32`
/// view panics inside the backend).
#[repr(C, align(256))]
struct Aligned<const N: usize>([u8; N]);

const EMBEDDED_LEN: usize = include_bytes!("../../models/bevheight_synth_tiny_640.bpk").len();

static EMBEDDED_ALIGNED: Aligned<EMBEDDED_LEN> =
    Aligned(*include_bytes!("../../models/bevheight_synth_tiny_640.bpk"));

/// The embedded model's weights: a `.bpk` package of [`EMBEDDED_PRESET`], 256-byte aligned.
pub static EMBEDDED_WEIGHTS: &[u8] = &EMBEDDED_ALIGNED.0;

/// The test-time passes the demo runs the embedded model with, beside the frame itself: the
/// image flipped with the mirrored calibration, the input crop 8 rows higher, and both. Chosen
/// on the selection scenes (models/README.md); `--single-pass` runs without them.
pub const EMBEDDED_TEST_VIEWS: [&str; 3] = ["flip", "shift=0,-8", "flip+shift=0,-8"];

/// Arguments of `bevheight demo` (all optional).
#[derive(Debug, Clone, clap::Args)]
pub struct DemoArgs {
    /// Output folder: the held-out scenes (`heldout/`), the first scene's `*_boxes.png`,
    /// `*_bev.png` and `*_detections.json`, and `ap.json`.
    #[arg(short = 'o', long = "out", default_value = "demo-out")]
    pub out: PathBuf,
    /// Held-out scenes to generate and score.
    #[arg(long, default_value_t = 30)]
    pub scenes: usize,
    /// Seed of the held-out scenes (the embedded model was trained on seeds 2026 and up, see
    /// models/README.md).
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Use this `.bpk` package instead of the embedded model.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Compute backend: flex (CPU), or wgpu / cuda when built with that feature.
    #[arg(long, default_value = "flex")]
    pub backend: Backend,
    /// Run each scene once, without the test-time passes of [`EMBEDDED_TEST_VIEWS`] (a quarter
    /// of the network time).
    #[arg(long, conflicts_with = "test_views")]
    pub single_pass: bool,
    /// Test-time passes instead of [`EMBEDDED_TEST_VIEWS`] (as `eval model --test-view`,
    /// repeatable).
    #[arg(long = "test-view", value_name = "VIEW")]
    pub test_views: Vec<TestView>,
}

/// The synthetic scenes the embedded model was trained on: 640×360, default object counts.
fn scene_config() -> SynthConfig {
    SynthConfig {
        width: 640,
        height: 360,
        ..SynthConfig::default()
    }
}

/// Writes `n` seeded scenes to `root`, all in the `val` split.
pub(crate) fn write_heldout(root: &Path, n: usize, seed: u64) -> Result<()> {
    let cfg = scene_config();
    writer::create_layout(root)?;
    let mut entries = Vec::with_capacity(n);
    for i in 0..n {
        let scene = synth::generate(&cfg, synth::scene_seed(seed, i as u64));
        entries.push(writer::write_scene(root, &writer::frame_id(i), &scene, 95)?);
    }
    writer::write_index(root, &entries, &writer::split_ids(n, 1.0))?;
    Ok(())
}

/// The ground truth of frame `id` as detector boxes (score 1), for the BEV plot.
fn ground_truth_boxes(root: &Path, id: &str) -> Result<Vec<Box3d>> {
    Ok(read_dair_labels(root, id)?
        .iter()
        .filter_map(|l| dair_label_to_road_box(l, 1.0))
        .map(|b| Box3d {
            centre: b.centre(),
            class: b.class,
            score: 1.0,
            size: [b.l, b.w, b.h],
            yaw: b.yaw,
        })
        .collect())
}

/// Draws the first held-out scene: boxes over the image, a BEV plot with the ground truth,
/// the detections JSON. Returns the files written.
fn draw_first(detector: &Detector, root: &Path, id: &str, out: &Path) -> Result<Vec<PathBuf>> {
    let frame = read_frame(root, id)?;
    let geometry = detector.geometry(&frame.calibration, 1)?;
    let mut detections = detector.detect(&frame.frame, &geometry)?;
    detections
        .boxes
        .retain(|b| f64::from(b.score) > DEFAULT_SCORE_THRESHOLD);
    let files = super::detect::write_outputs(
        out,
        id,
        &frame.frame.image,
        &detections,
        &frame.calibration,
        detector,
        &ground_truth_boxes(root, id)?,
    )?;
    Ok(files.to_vec())
}

/// The test-time views a demo run uses: none with `--single-pass`, the listed ones, or the
/// embedded default.
fn demo_views(args: &DemoArgs) -> Vec<TestView> {
    if args.single_pass {
        Vec::new()
    } else if !args.test_views.is_empty() {
        args.test_views.clone()
    } else {
        embedded_test_views()
    }
}

/// [`EMBEDDED_TEST_VIEWS`], parsed.
pub fn embedded_test_views() -> Vec<TestView> {
    EMBEDDED_TEST_VIEWS
        .iter()
        .map(|v| {
            v.parse()
                .expect("invariant: EMBEDDED_TEST_VIEWS are valid views")
        })
        .collect()
}

/// Runs the job.
///
/// # Errors
/// An unwritable output folder or a model that does not load.
pub fn run(args: &DemoArgs) -> Result<ExitCode> {
    anyhow::ensure!(args.scenes > 0, "--scenes must be at least 1");
    let device = args.backend.device()?;
    let mut detector = match &args.weights {
        Some(path) => Detector::load_package(path, &device)?,
        None => Detector::load_static(EMBEDDED_PRESET, EMBEDDED_WEIGHTS, &device)?,
    };
    detector.set_settings(DetectionSettings::new(0.0, demo_views(args)))?;
    let views = detector.test_views().len();
    let model_name = format!(
        "{}{}",
        args.weights.as_ref().map_or_else(
            || format!("embedded {EMBEDDED_PRESET}"),
            |p| p.display().to_string(),
        ),
        match views {
            0 => " in a single pass".to_string(),
            n => format!(
                " with {n} test-time pass{} beside each frame",
                if n == 1 { "" } else { "es" }
            ),
        }
    );
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let root = args.out.join("heldout");
    if root.exists() {
        std::fs::remove_dir_all(&root).with_context(|| format!("clearing {}", root.display()))?;
    }
    let start = Instant::now();
    eprintln!(
        "generating {} held-out synthetic scenes (seed {}) in {}",
        args.scenes,
        args.seed,
        root.display()
    );
    write_heldout(&root, args.scenes, args.seed)?;
    let ids = list_ids(&root, Split::Val)?;
    let files = draw_first(&detector, &root, &ids[0], &args.out)?;
    let bar = ProgressBar::new(ids.len() as u64);
    bar.set_style(ProgressStyle::with_template(
        "detecting {bar:30} {pos}/{len} frames  {per_sec}  ETA {eta}",
    )?);
    let predictions = detect_folder(&detector, &root, &ids, &PerturbSpec::None, |_| bar.inc(1))?;
    bar.finish_and_clear();
    let report = score_folder(&root, &predictions, &Class::DAIR, DEFAULT_SCORE_THRESHOLD)?;
    let ap_path = args.out.join("ap.json");
    std::fs::write(
        &ap_path,
        serde_json::to_string_pretty(&report.to_json())? + "\n",
    )
    .with_context(|| format!("writing {}", ap_path.display()))?;
    println!(
        "bevheight demo: {model_name} on {} held-out synthetic scenes (seed {}), {:.1} s",
        ids.len(),
        args.seed,
        start.elapsed().as_secs_f64()
    );
    println!("{}", report.format_paper_table());
    println!("{}", headline(&report));
    for f in files.iter().chain(std::iter::once(&ap_path)) {
        println!("wrote {}", f.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// The headline number: AP3D|R40, loose IoU (Car 0.5), Car moderate.
fn headline(report: &Report) -> String {
    let ap = report
        .ap(
            Sampling::R40,
            ApKind::Metric(Metric::Box3d),
            0,
            1,
            Overlap::Loose,
        )
        .unwrap_or(f64::NAN);
    format!("AP3D|R40 Car moderate (IoU 0.5): {ap:.2}")
}
