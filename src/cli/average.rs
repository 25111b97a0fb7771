//! `bevheight average A B … -o model.bpk`: writes the element-wise mean of several trained
//! copies of one preset (packages or `bevheight train` checkpoint folders) as a package — weight
//! averaging over the end points of fine-tuning stages (`train::average`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use burn::tensor::Device;

use crate::detector::Detector;
use crate::model::{BevHeight, ModelConfig};

/// Arguments of `bevheight average`.
#[derive(Debug, Clone, clap::Args)]
pub struct AverageArgs {
    /// The networks to average: `.bpk` packages or `bevheight train` checkpoint folders
    /// (`OUT/checkpoints/epoch-NNNN`), all of one preset; at least two.
    #[arg(required = true, num_args = 2..)]
    pub inputs: Vec<PathBuf>,
    /// Output package (`.bpk`).
    #[arg(short = 'o', long = "out")]
    pub out: PathBuf,
}

/// A trained network and its preset, from a package or a checkpoint folder.
fn load_trained(path: &Path, device: &Device) -> Result<(BevHeight, ModelConfig)> {
    if path.is_dir() {
        let (model, config) = crate::train::checkpoint::load_model(path, device)
            .with_context(|| format!("reading {}", path.display()))?;
        return Ok((model, config));
    }
    let detector = Detector::load_package(path, device)
        .with_context(|| format!("reading {}", path.display()))?;
    Ok((detector.model().clone(), detector.config().clone()))
}

/// Runs the job.
///
/// # Errors
/// When an input cannot be read, the inputs record different presets, or writing fails.
pub fn run(args: &AverageArgs) -> Result<ExitCode> {
    super::import::ensure_package_path(&args.out)?;
    let device = Device::flex();
    let mut models = Vec::with_capacity(args.inputs.len());
    let mut config = None;
    for path in &args.inputs {
        let (model, recorded) = load_trained(path, &device)?;
        let first = config.get_or_insert_with(|| recorded.clone());
        anyhow::ensure!(
            *first == recorded,
            "{}: records another preset than {}; only copies of one preset can be averaged",
            path.display(),
            args.inputs[0].display()
        );
        models.push(model);
    }
    let config = config.context("no inputs to average")?;
    let mean = crate::train::average::average(&models)?;
    let names: Vec<String> = args
        .inputs
        .iter()
        .map(|p| p.display().to_string())
        .collect();
    let source = format!("average of {}", names.join(", "));
    Detector::new(config, mean, device).save_package(&args.out, &source)?;
    eprintln!(
        "averaged {} networks → {}",
        models.len(),
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
