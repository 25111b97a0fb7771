//! `bevheight eval model`: runs a model over a DAIR-V2X-I folder (clean, then under each
//! requested perturbation) and reports the AP tables side by side: the robustness protocol
//! without going through bags.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use super::eval_output::{OutputArgs, parse_classes, write_json};
use super::model_args::{ModelArgs, load_detector};
use crate::eval::Report;
use crate::eval::bag::side_by_side;
use crate::eval::dair::DEFAULT_SCORE_THRESHOLD;
use crate::eval::dair::score_folder;
use crate::replay::PerturbSpec;
use crate::replay::folder::detect_folder;
use crate::train::dataset::{Split, list_ids};

/// Arguments of `bevheight eval model`.
#[derive(Debug, Args)]
pub struct ModelEvalArgs {
    /// DAIR-V2X-I folder (`image/`, `calib/`, `label/camera/`), e.g. `bevheight synth` output.
    #[arg(long)]
    pub data: PathBuf,
    /// Frames to evaluate.
    #[arg(long, value_enum, default_value = "val")]
    pub split: Split,
    /// Evaluate at most this many frames (the first ids of the split).
    #[arg(long)]
    pub limit: Option<usize>,
    /// The network.
    #[command(flatten)]
    pub model: ModelArgs,
    /// Also run with this fixed perturbation, degrees: `roll=1,pitch=1[,yaw=0]` (repeatable).
    #[arg(long)]
    pub perturb: Vec<String>,
    /// Also run with per-frame normal noise, degrees: `sigma=1.67` or `roll=2,pitch=0.67`
    /// (repeatable).
    #[arg(long)]
    pub perturb_noise: Vec<String>,
    /// Seed of `--perturb-noise`.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Skip the clean run (only with at least one perturbation).
    #[arg(long)]
    pub no_clean: bool,
    /// Classes and where to write the results (with several runs the JSON holds one entry
    /// per run under `runs`, and plots go to one sub-folder per run).
    #[command(flatten)]
    pub output: OutputArgs,
    /// Keep only detections scoring strictly more than this (official: 0.45).
    #[arg(long, default_value_t = DEFAULT_SCORE_THRESHOLD)]
    pub score_threshold: f64,
    /// Write the clean run's detections here (the `eval dair --pred` JSON: frame id → boxes,
    /// bottom-centre z, every score the decoder kept).
    #[arg(long)]
    pub predictions: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// The runs these arguments ask for, clean first.
fn runs(args: &ModelEvalArgs) -> anyhow::Result<Vec<PerturbSpec>> {
    let mut specs = Vec::new();
    if !args.no_clean {
        specs.push(PerturbSpec::None);
    }
    for text in &args.perturb {
        specs.push(PerturbSpec::parse_fixed(text).map_err(anyhow::Error::msg)?);
    }
    for text in &args.perturb_noise {
        specs.push(PerturbSpec::parse_noise(text, args.seed).map_err(anyhow::Error::msg)?);
    }
    anyhow::ensure!(
        !specs.is_empty(),
        "--no-clean needs at least one --perturb or --perturb-noise"
    );
    Ok(specs)
}

/// Runs the job.
///
/// # Errors
/// Bad arguments, an unreadable folder or model, or a frame that cannot be detected.
pub fn run(args: &ModelEvalArgs) -> anyhow::Result<ExitCode> {
    let classes = parse_classes(&args.output.classes)?;
    anyhow::ensure!(
        args.score_threshold.is_finite(),
        "--score-threshold must be a finite number"
    );
    let specs = runs(args)?;
    let mut ids = list_ids(&args.data, args.split)?;
    if let Some(limit) = args.limit {
        ids.truncate(limit.max(1));
    }
    let detector = load_detector(&args.model)?;
    let mut results: Vec<(String, Report)> = Vec::with_capacity(specs.len());
    for spec in &specs {
        let label = spec.describe();
        let bar = if args.quiet {
            ProgressBar::hidden()
        } else {
            ProgressBar::new(ids.len() as u64)
        };
        bar.set_style(
            ProgressStyle::with_template("{msg} {bar:30} {pos}/{len} frames  {per_sec}  ETA {eta}")
                .expect("invariant: valid template"),
        );
        bar.set_message(label.clone());
        let predictions = detect_folder(&detector, &args.data, &ids, spec, |_| bar.inc(1))?;
        bar.finish_and_clear();
        if let (Some(path), PerturbSpec::None) = (&args.predictions, spec) {
            let text = serde_json::to_string_pretty(&predictions)?;
            std::fs::write(path, text + "\n")
                .with_context(|| format!("writing {}", path.display()))?;
        }
        let report = score_folder(&args.data, &predictions, &classes, args.score_threshold)?;
        tracing::info!(run = %label, frames = ids.len(), "evaluated");
        results.push((label, report));
    }
    for (label, report) in &results {
        println!("== {label}");
        println!("{}", report.format_paper_table());
    }
    if results.len() > 1 {
        println!("{}", side_by_side(&results));
    }
    if let Some(path) = &args.output.json {
        let json = serde_json::json!({
            "data": args.data,
            "split": format!("{:?}", args.split).to_lowercase(),
            "frames": ids.len(),
            "runs": results.iter().map(|(label, r)| serde_json::json!({
                "label": label, "results": r.to_json(),
            })).collect::<Vec<_>>(),
        });
        write_json(path, &json)?;
    }
    if let Some(dir) = &args.output.plots {
        for (i, (_, report)) in results.iter().enumerate() {
            crate::eval::plot::write_pr_plots(&report.evaluation, &dir.join(format!("run{i}")))?;
        }
    }
    Ok(ExitCode::SUCCESS)
}
