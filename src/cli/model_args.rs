//! The model arguments shared by every job that runs the network.

use std::path::PathBuf;

use anyhow::{Context, Result};

use crate::detector::{Backend, Detector};

/// `--model`, `--weights`, `--backend`.
#[derive(Debug, Clone, clap::Args)]
pub struct ModelArgs {
    /// Model preset: a shipped name (e.g. `bevheight_golden_small`) or a preset YAML file. May be
    /// left out when `--weights` is a `.bpk` package (which records its preset).
    #[arg(long = "model")]
    pub model: Option<PathBuf>,
    /// Weights: a `.bpk` package (`bevheight import`), an official `.safetensors` state dict
    /// or a Lightning `.ckpt` / `.pth`.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Compute backend: flex (CPU), or wgpu / cuda when built with that feature.
    #[arg(long, default_value = "flex")]
    pub backend: Backend,
    /// Run with random weights (testing only); otherwise `--weights` is required.
    #[arg(long)]
    pub random_weights: bool,
}

impl ModelArgs {
    /// Loads the Detector these arguments describe.
    ///
    /// # Errors
    /// When neither a preset nor a package is given, or loading fails.
    pub fn load(&self) -> Result<Detector> {
        let device = self.backend.device()?;
        if self.weights.is_none() && !self.random_weights {
            anyhow::bail!(
                "--weights is required (a .bpk package, .safetensors or .ckpt); pass \
                 --random-weights to run an untrained network on purpose"
            );
        }
        let detector = match (&self.model, &self.weights) {
            (Some(preset), weights) => Detector::load(preset, weights.as_deref(), &device)?,
            (None, Some(w)) if w.extension().and_then(|e| e.to_str()) == Some("bpk") => {
                Detector::load_package(w, &device)?
            }
            (None, _) => anyhow::bail!(
                "--model is required (a shipped preset name or a preset YAML) unless --weights \
                 is a .bpk package"
            ),
        };
        Ok(detector)
    }

    /// A short description for logs.
    pub fn describe(&self) -> String {
        format!(
            "model {} weights {} on {}",
            self.model
                .as_ref()
                .map_or("(from package)".into(), |p| p.display().to_string()),
            self.weights
                .as_ref()
                .map_or("(random)".into(), |p| p.display().to_string()),
            self.backend
        )
    }
}

/// Loads with context naming the arguments.
///
/// # Errors
/// As [`ModelArgs::load`].
pub fn load_detector(args: &ModelArgs) -> Result<Detector> {
    args.load()
        .with_context(|| format!("loading {}", args.describe()))
}
