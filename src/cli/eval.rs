//! `bevheight eval`: evaluation jobs.

#![deny(missing_docs)]

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Subcommand, ValueEnum};

use super::eval_output::{OutputArgs, parse_classes, write_json};
use crate::eval::dair::DEFAULT_SCORE_THRESHOLD;
use crate::eval::{Report, Sampling, evaluate_dair, evaluate_dirs, plot::write_pr_plots};

/// Arguments of `bevheight eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Which evaluation to run.
    #[command(subcommand)]
    pub command: EvalCommand,
}

/// Evaluation protocols.
#[derive(Debug, Subcommand)]
pub enum EvalCommand {
    /// KITTI-format AP exactly as the official DAIR-V2X-I / BEVHeight evaluator.
    Kitti(KittiArgs),
    /// A DAIR-V2X-I folder and road-frame detections, converted to KITTI objects as the
    /// official `dair2kitti` / `result2kitti`, then evaluated as `eval kitti`.
    Dair(DairArgs),
    /// Detection bags (`Detection3DArray` per image) against a bag made by `bevheight
    /// convert` (its `/ground_truth` topic and side channel), with the DAIR conversion rules.
    /// Several `--pred` bags (e.g. clean and perturbed replays) are reported side by side.
    Bag(BagArgs),
    /// A model run over a DAIR-V2X-I folder (e.g. `bevheight synth` output) and scored
    /// there; with `--perturb` / `--perturb-noise`, clean and perturbed runs side by side
    /// (the robustness protocol, without bags).
    Model(super::eval_model::ModelEvalArgs),
}

/// Evaluation protocol: class mapping, classes and tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Protocol {
    /// DAIR-V2X-I / KITTI: the `--classes` as given, strict and loose overlap sets.
    Dair,
    /// Rope3D: fine types mapped to Car / Big_Vehicle (rope3d-dataset-tools), 3D AP|R40 at
    /// IoU 0.5 and 0.7 and the Rope score (its weights are unverified; the output says so).
    /// `--classes` is ignored.
    Rope3d,
}

/// Arguments of `bevheight eval bag`.
#[derive(Debug, Args)]
pub struct BagArgs {
    /// Ground-truth bag made by `bevheight convert`.
    #[arg(long)]
    pub gt: PathBuf,
    /// Detection bag(s); repeat for a side-by-side comparison (the first is the reference).
    #[arg(long, required = true)]
    pub pred: Vec<PathBuf>,
    /// Detection topic in the prediction bags.
    #[arg(long, default_value = crate::eval::bag::DETECTIONS_TOPIC)]
    pub topic: String,
    /// Classes and where to write the results (with several bags, the JSON holds one entry
    /// per bag under `runs` and plots go to one sub-folder per bag).
    #[command(flatten)]
    pub output: OutputArgs,
    /// Keep only detections scoring strictly more than this (official: 0.45).
    #[arg(long, default_value_t = DEFAULT_SCORE_THRESHOLD)]
    pub score_threshold: f64,
    /// Protocol; by default `rope3d` for a bag converted from Rope3D, else `dair`.
    #[arg(long, value_enum)]
    pub protocol: Option<Protocol>,
}

/// Arguments of `bevheight eval dair`.
#[derive(Debug, Args)]
pub struct DairArgs {
    /// DAIR-V2X-I root (`label/camera/{id}.json`, `calib/camera_intrinsic/{id}.json`,
    /// `calib/virtuallidar_to_camera/{id}.json`).
    #[arg(long)]
    pub root: PathBuf,
    /// Detections: a JSON object mapping frame id to a list of boxes
    /// `{"class", "x", "y", "z" (bottom centre, road frame), "l", "w", "h", "yaw", "score"}`;
    /// its ids define the frames.
    #[arg(long)]
    pub pred: PathBuf,
    /// Classes and where to write the results.
    #[command(flatten)]
    pub output: OutputArgs,
    /// Keep only detections scoring strictly more than this (official: 0.45).
    #[arg(long, default_value_t = DEFAULT_SCORE_THRESHOLD)]
    pub score_threshold: f64,
}

/// Arguments of `bevheight eval kitti`.
#[derive(Debug, Args)]
pub struct KittiArgs {
    /// Ground-truth label folder (`NNNNNN.txt`).
    #[arg(long)]
    pub gt: PathBuf,
    /// Prediction folder (`NNNNNN.txt` with scores); its files define the frames.
    #[arg(long)]
    pub pred: PathBuf,
    /// Classes and where to write the results.
    #[command(flatten)]
    pub output: OutputArgs,
    /// Protocol (`rope3d`: Rope3D labels, Car / Big_Vehicle and the Rope score).
    #[arg(long, value_enum, default_value = "dair")]
    pub protocol: Protocol,
    /// With `--protocol rope3d`: Rope3D `denorm` folder (`NNNNNN.txt`, one line `a b c d`)
    /// giving each frame's ground plane for the AGD similarity; without it the plane is
    /// camera y down.
    #[arg(long)]
    pub denorm: Option<PathBuf>,
}

/// Runs `bevheight eval …`.
pub fn run(args: EvalArgs) -> anyhow::Result<ExitCode> {
    match args.command {
        EvalCommand::Kitti(args) => run_kitti(args),
        EvalCommand::Dair(args) => run_dair(args),
        EvalCommand::Bag(args) => run_bag(args),
        EvalCommand::Model(args) => super::eval_model::run(&args),
    }
}

fn run_kitti(args: KittiArgs) -> anyhow::Result<ExitCode> {
    if args.protocol == Protocol::Rope3d {
        return run_kitti_rope3d(&args);
    }
    anyhow::ensure!(
        args.denorm.is_none(),
        "--denorm is only used with --protocol rope3d; add `--protocol rope3d` or drop --denorm"
    );
    let classes = parse_classes(&args.output.classes)?;
    let report = evaluate_dirs(&args.gt, &args.pred, &classes)?;
    output(
        &report,
        args.output.json.as_deref(),
        args.output.plots.as_deref(),
    )
}

fn run_kitti_rope3d(args: &KittiArgs) -> anyhow::Result<ExitCode> {
    use crate::eval::rope3d::{PlaneSource, evaluate_rope3d, to_rope3d_frames};
    let frames = to_rope3d_frames(&crate::eval::load_frames(&args.gt, &args.pred)?);
    let (planes, source) = match &args.denorm {
        Some(dir) => {
            let mut planes = Vec::with_capacity(frames.len());
            for f in &frames {
                let file = dir.join(format!("{}.txt", f.id));
                anyhow::ensure!(
                    file.is_file(),
                    "--denorm {}: frame {} has no denorm file {} (one line `a b c d` per frame, \
                     named like the prediction files)",
                    dir.display(),
                    f.id,
                    file.display()
                );
                planes.push(crate::calib::formats::rope3d::parse_denorm(&file)?);
            }
            let source = PlaneSource::PerFrame(format!("per frame, from {}", dir.display()));
            (Some(planes), source)
        }
        None => (None, PlaneSource::Default),
    };
    let report = evaluate_rope3d(&frames, planes.as_deref(), source);
    output_rope3d(
        &report,
        args.output.json.as_deref(),
        args.output.plots.as_deref(),
    )
}

fn run_dair(args: DairArgs) -> anyhow::Result<ExitCode> {
    let classes = parse_classes(&args.output.classes)?;
    anyhow::ensure!(
        args.score_threshold.is_finite(),
        "--score-threshold must be a finite number"
    );
    let report = evaluate_dair(&args.root, &args.pred, &classes, args.score_threshold)?;
    output(
        &report,
        args.output.json.as_deref(),
        args.output.plots.as_deref(),
    )
}

fn run_bag(args: BagArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(
        args.score_threshold.is_finite(),
        "--score-threshold must be a finite number"
    );
    let protocol = match args.protocol {
        Some(p) => p,
        None => {
            let sidecar = crate::data::sidecar::GroundTruthSidecar::read(&args.gt)?;
            if sidecar.dataset == "rope3d" {
                tracing::info!("ground truth converted from Rope3D: --protocol rope3d");
                Protocol::Rope3d
            } else {
                Protocol::Dair
            }
        }
    };
    if protocol == Protocol::Rope3d {
        return run_bag_rope3d(&args);
    }
    let classes = parse_classes(&args.output.classes)?;
    let mut runs = Vec::with_capacity(args.pred.len());
    for pred in &args.pred {
        let report = crate::eval::bag::evaluate_bags(
            &args.gt,
            pred,
            &args.topic,
            &classes,
            args.score_threshold,
        )?;
        runs.push((run_label(pred), report));
    }
    if let [(_, report)] = runs.as_slice() {
        return output(
            report,
            args.output.json.as_deref(),
            args.output.plots.as_deref(),
        );
    }
    for (label, report) in &runs {
        println!("== {label}");
        println!("{}", report.format_paper_table());
    }
    println!("{}", crate::eval::bag::side_by_side(&runs));
    if let Some(path) = &args.output.json {
        let json = serde_json::json!({
            "runs": runs.iter().zip(&args.pred).map(|((label, r), bag)| serde_json::json!({
                "label": label, "bag": bag, "results": r.to_json(),
            })).collect::<Vec<_>>(),
        });
        write_json(path, &json)?;
    }
    if let Some(dir) = &args.output.plots {
        for (i, (_, report)) in runs.iter().enumerate() {
            write_pr_plots(&report.evaluation, &dir.join(format!("run{i}")))?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn run_bag_rope3d(args: &BagArgs) -> anyhow::Result<ExitCode> {
    let mut runs = Vec::with_capacity(args.pred.len());
    for pred in &args.pred {
        let report = crate::eval::bag::evaluate_bags_rope3d(
            &args.gt,
            pred,
            &args.topic,
            args.score_threshold,
        )?;
        runs.push((run_label(pred), report));
    }
    if let [(_, report)] = runs.as_slice() {
        return output_rope3d(
            report,
            args.output.json.as_deref(),
            args.output.plots.as_deref(),
        );
    }
    for (label, report) in &runs {
        println!("== {label}");
        println!("{}", report.format_table());
    }
    if let Some(path) = &args.output.json {
        let json = serde_json::json!({
            "runs": runs.iter().zip(&args.pred).map(|((label, r), bag)| serde_json::json!({
                "label": label, "bag": bag, "results": r.to_json(),
            })).collect::<Vec<_>>(),
        });
        write_json(path, &json)?;
    }
    if let Some(dir) = &args.output.plots {
        for (i, (_, report)) in runs.iter().enumerate() {
            write_pr_plots(&report.report.evaluation, &dir.join(format!("run{i}")))?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Prints the Rope3D table and writes the optional JSON and plots.
fn output_rope3d(
    report: &crate::eval::rope3d::Rope3dReport,
    json: Option<&std::path::Path>,
    plots: Option<&std::path::Path>,
) -> anyhow::Result<ExitCode> {
    tracing::info!(
        frames = report.report.evaluation.num_frames,
        "evaluated (Rope3D)"
    );
    println!("{}", report.format_table());
    if let Some(path) = json {
        write_json(path, &report.to_json())?;
    }
    if let Some(dir) = plots {
        let files = write_pr_plots(&report.report.evaluation, dir)?;
        tracing::info!(dir = %dir.display(), count = files.len(), "precision-recall plots written");
    }
    Ok(ExitCode::SUCCESS)
}

/// The label of a detection bag: its replay record's perturbation, else its directory name.
fn run_label(bag: &std::path::Path) -> String {
    let name = bag
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| bag.display().to_string());
    match crate::replay::ReplayRecord::read(bag) {
        Ok(record) => format!("{name} ({})", record.perturbation),
        Err(_) => name,
    }
}

/// Prints the tables and writes the optional JSON and plots.
fn output(
    report: &Report,
    json: Option<&std::path::Path>,
    plots: Option<&std::path::Path>,
) -> anyhow::Result<ExitCode> {
    tracing::info!(frames = report.evaluation.num_frames, "evaluated");
    for sampling in Sampling::ALL {
        println!("{}", report.format_tables(sampling));
    }
    println!("{}", report.format_paper_table());
    if let Some(path) = json {
        write_json(path, &report.to_json())?;
    }
    if let Some(dir) = plots {
        let files = write_pr_plots(&report.evaluation, dir)?;
        tracing::info!(dir = %dir.display(), count = files.len(), "precision-recall plots written");
    }
    Ok(ExitCode::SUCCESS)
}
