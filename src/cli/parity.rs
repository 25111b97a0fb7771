//! `bevheight parity --golden G --meta META --weights W [--input T]`: the official-golden
//! comparison table; exit 1 when anything is out of bound.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;

use crate::detector::Backend;
use crate::parity::{ParityInputs, run as run_parity};

/// Arguments of `bevheight parity`.
#[derive(Debug, Clone, clap::Args)]
pub struct ParityArgs {
    /// Golden tensors (safetensors).
    #[arg(long)]
    pub golden: PathBuf,
    /// Meta JSON with the official config (under `config`).
    #[arg(long)]
    pub meta: PathBuf,
    /// Weights (.safetensors, .ckpt or .bpk).
    #[arg(long)]
    pub weights: PathBuf,
    /// Safetensors file with `img_input` (default: the golden file).
    #[arg(long)]
    pub input: Option<PathBuf>,
    /// Compute backend: flex (CPU), or wgpu / cuda when built with that feature.
    #[arg(long, default_value = "flex")]
    pub backend: Backend,
}

/// Runs the job.
///
/// # Errors
/// On unreadable inputs; numeric failures are exit code 1.
pub fn run(args: &ParityArgs) -> Result<ExitCode> {
    let report = run_parity(&ParityInputs {
        golden: args.golden.clone(),
        meta: args.meta.clone(),
        weights: args.weights.clone(),
        input: args.input.clone(),
        backend: args.backend,
    })?;
    report.print();
    Ok(if report.passed() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
