//! `bevheight import CKPT --model PRESET -o model.bpk`: reads an official checkpoint once
//! (strict key check, frustum check) and writes a burn package that loads fast. A
//! `bevheight train` checkpoint folder (`OUT/checkpoints/epoch-NNNN`) is exported the same
//! way, with the preset it records.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};

use crate::detector::Detector;

/// Arguments of `bevheight import`.
#[derive(Debug, Clone, clap::Args)]
pub struct ImportArgs {
    /// The official weights (Lightning `.ckpt`, `.pth` state dict or `.safetensors`), or a
    /// `bevheight train` checkpoint folder.
    pub checkpoint: PathBuf,
    /// The preset the checkpoint was trained with (shipped name or YAML file). Optional for a
    /// training checkpoint folder, which records its preset (if given, it must equal that).
    #[arg(long = "model", alias = "preset")]
    pub model: Option<PathBuf>,
    /// Output package (`.bpk`).
    #[arg(short = 'o', long = "out")]
    pub out: PathBuf,
}

/// Refuses an output path that is not a `.bpk` package (`-o` of `import` and `average`).
///
/// # Errors
/// When `out` does not end in `.bpk`.
pub fn ensure_package_path(out: &Path) -> Result<()> {
    if out.extension().and_then(|e| e.to_str()) != Some("bpk") {
        anyhow::bail!(
            "-o {}: the package must end in .bpk (burn's burnpack format)",
            out.display()
        );
    }
    Ok(())
}

/// Runs the job.
///
/// # Errors
/// When the checkpoint does not fit the preset (every bad key is listed) or writing fails.
pub fn run(args: &ImportArgs) -> Result<ExitCode> {
    ensure_package_path(&args.out)?;
    let device = burn::tensor::Device::flex();
    let start = Instant::now();
    let detector = if args.checkpoint.is_dir() {
        let (model, config) = crate::train::checkpoint::load_model(&args.checkpoint, &device)
            .with_context(|| format!("importing {}", args.checkpoint.display()))?;
        if let Some(preset) = &args.model {
            let asked = crate::detector::package::resolve_preset(preset)?;
            anyhow::ensure!(
                asked == config,
                "--model {}: the checkpoint {} was trained with another preset (see its \
                 config.yaml); leave --model out to use the recorded one",
                preset.display(),
                args.checkpoint.display()
            );
        }
        Detector::new(config, model, device.clone())
    } else {
        let Some(preset) = &args.model else {
            anyhow::bail!(
                "--model is required for {} (the preset the checkpoint was trained with)",
                args.checkpoint.display()
            );
        };
        Detector::load(preset, Some(&args.checkpoint), &device)
            .with_context(|| format!("importing {}", args.checkpoint.display()))?
    };
    let read = start.elapsed();
    let source = args
        .checkpoint
        .components()
        .rev()
        .take(if args.checkpoint.is_dir() { 3 } else { 1 })
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect::<PathBuf>();
    let source = source.to_string_lossy().into_owned();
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
