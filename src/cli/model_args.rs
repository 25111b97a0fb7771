//! The model arguments shared by every job that runs the network.

use std::path::PathBuf;

use anyhow::{Context, Result};

use crate::detector::{Backend, DetectionSettings, Detector, TestView};

/// `--model`, `--weights`, `--backend` and the [`DetectionSettings`] flags.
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
    /// Test-time flip: also run every image flipped left to right with the mirrored
    /// calibration and average the two passes' head maps before decoding (twice the network
    /// time). Needs a preset whose BEV grid is centred on y = 0.
    #[arg(long)]
    pub flip_test: bool,
    /// An extra test-time pass, averaged like `--flip-test`'s (repeatable): `flip`,
    /// `shift=DX,DY` (the input crop moved right/down by whole pixels: an exact shift, the
    /// lift tables follow) or both, `flip+shift=0,-8`.
    #[arg(long = "test-view", value_name = "VIEW")]
    pub test_views: Vec<TestView>,
    /// Keep only boxes with at least this score (the node's `score_threshold`; 0 keeps every
    /// box the decoder keeps, i.e. above the preset's `decode.score_threshold`).
    #[arg(long, default_value_t = 0.0)]
    pub min_score: f32,
    /// A further `.bpk` package of the same preset whose head maps are averaged with the main
    /// weights' (an ensemble, repeatable; one more network pass per view each).
    #[arg(long = "ensemble", value_name = "W.bpk")]
    pub ensemble: Vec<PathBuf>,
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
        let mut detector = match (&self.model, &self.weights) {
            (Some(preset), weights) => Detector::load(preset, weights.as_deref(), &device)?,
            (None, Some(w)) if w.extension().and_then(|e| e.to_str()) == Some("bpk") => {
                Detector::load_package(w, &device)?
            }
            (None, _) => anyhow::bail!(
                "--model is required (a shipped preset name or a preset YAML) unless --weights \
                 is a .bpk package"
            ),
        };
        detector.set_settings(self.settings())?;
        for member in &self.ensemble {
            detector
                .add_member_package(member)
                .with_context(|| format!("--ensemble {}", member.display()))?;
        }
        Ok(detector)
    }

    /// The detection settings of `--min-score`, `--flip-test` and `--test-view`.
    pub fn settings(&self) -> DetectionSettings {
        DetectionSettings::new(self.min_score, test_views(self.flip_test, &self.test_views))
    }

    /// A short description for logs.
    pub fn describe(&self) -> String {
        format!(
            "model {} weights {} on {}{}",
            self.model
                .as_ref()
                .map_or("(from package)".into(), |p| p.display().to_string()),
            self.weights
                .as_ref()
                .map_or("(random)".into(), |p| p.display().to_string()),
            self.backend,
            match (self.flip_test, self.test_views.len()) {
                (false, 0) => String::new(),
                (true, 0) => " with test-time flip".into(),
                (flip, n) => format!(" with {} test-time views", n + usize::from(flip)),
            }
        )
    }
}

/// The test-time views of `--flip-test` and `--test-view`: the flip first (once), then the
/// listed views in order.
pub fn test_views(flip_test: bool, listed: &[TestView]) -> Vec<TestView> {
    let mut views = listed.to_vec();
    if flip_test && !views.contains(&TestView::FLIP) {
        views.insert(0, TestView::FLIP);
    }
    views
}

/// Loads with context naming the arguments.
///
/// # Errors
/// As [`ModelArgs::load`].
pub fn load_detector(args: &ModelArgs) -> Result<Detector> {
    args.load()
        .with_context(|| format!("loading {}", args.describe()))
}
