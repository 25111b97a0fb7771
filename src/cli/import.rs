//! `bevheight import CKPT --model PRESET -o model.bpk`: reads an official checkpoint once
//! (strict key check, frustum check) and writes a burn package that loads fast.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};

use crate::detector::Detector;

/// Arguments of `bevheight import`.
#[derive(Debug, Clone, clap::Args)]
pub struct ImportArgs {
    /// The official weights: Lightning `.ckpt`, `.pth` state dict or `.safetensors`.
    pub checkpoint: PathBuf,
    /// The preset the checkpoint was trained with (shipped name or YAML file).
    #[arg(long = "model", alias = "preset")]
    pub model: PathBuf,
    /// Output package (`.bpk`).
    #[arg(short = 'o', long = "out")]
    pub out: PathBuf,
}

/// Runs the job.
///
/// # Errors
/// When the checkpoint does not fit the preset (every bad key is listed) or writing fails.
pub fn run(args: &ImportArgs) -> Result<ExitCode> {
    if args.out.extension().and_then(|e| e.to_str()) != Some("bpk") {
        anyhow::bail!(
            "-o {}: the package must end in .bpk (burn's burnpack format)",
            args.out.display()
        );
    }
    let device = burn::tensor::Device::flex();
    let start = Instant::now();
    let detector = Detector::load(&args.model, Some(&args.checkpoint), &device)
        .with_context(|| format!("importing {}", args.checkpoint.display()))?;
    let read = start.elapsed();
    let source = args
        .checkpoint
        .file_name()
        .and_then(|s| s.to_str())
        .unwrap_or_default()
        .to_string();
    detector.save_package(&args.out, &source)?;
    eprintln!(
        "imported {} ({:.2} s) → {} ({:.2} s total)",
        args.checkpoint.display(),
        read.as_secs_f64(),
        args.out.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(ExitCode::SUCCESS)
}
