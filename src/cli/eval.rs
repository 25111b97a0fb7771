//! `bevheight eval`: evaluation jobs.

#![deny(missing_docs)]

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::{Args, Subcommand};

use crate::eval::{Class, EvalError, Sampling, evaluate_dirs, plot::write_pr_plots};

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
    /// Write the AP numbers as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write precision–recall PNGs into this folder.
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// Classes to evaluate, comma separated (Car, Pedestrian, Cyclist, Bus).
    #[arg(long, value_delimiter = ',', default_value = "Car,Pedestrian,Cyclist")]
    pub classes: Vec<String>,
}

/// Runs `bevheight eval …`.
pub fn run(args: EvalArgs) -> anyhow::Result<ExitCode> {
    match args.command {
        EvalCommand::Kitti(args) => run_kitti(args),
    }
}

/// Parses the class list.
fn parse_classes(names: &[String]) -> Result<Vec<Class>, EvalError> {
    let classes = names
        .iter()
        .filter(|n| !n.trim().is_empty())
        .map(|n| Class::parse(n).ok_or_else(|| EvalError::UnknownClass(n.clone())))
        .collect::<Result<Vec<_>, _>>()?;
    if classes.is_empty() {
        return Err(EvalError::NoClasses);
    }
    Ok(classes)
}

fn run_kitti(args: KittiArgs) -> anyhow::Result<ExitCode> {
    let classes = parse_classes(&args.classes)?;
    let report = evaluate_dirs(&args.gt, &args.pred, &classes)?;
    tracing::info!(frames = report.evaluation.num_frames, "evaluated");
    for sampling in Sampling::ALL {
        println!("{}", report.format_tables(sampling));
    }
    println!("{}", report.format_paper_table());
    if let Some(path) = &args.json {
        let text =
            serde_json::to_string_pretty(&report.to_json()).map_err(|source| EvalError::Json {
                path: path.clone(),
                source,
            })?;
        std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
        tracing::info!(file = %path.display(), "JSON written");
    }
    if let Some(dir) = &args.plots {
        let files = write_pr_plots(&report.evaluation, dir)?;
        tracing::info!(dir = %dir.display(), count = files.len(), "precision-recall plots written");
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn class_list() {
        let names = ["car".to_string(), " Cyclist".to_string()];
        assert_eq!(parse_classes(&names).unwrap(), [Class::Car, Class::Cyclist]);
        assert!(parse_classes(&["Truck".to_string()]).is_err());
        assert!(parse_classes(&[String::new()]).is_err());
    }
}
