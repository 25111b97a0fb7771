//! [`DetectStep`] backed by the crate's [`Detector`]: the node's production step.

use anyhow::Context as _;

use super::config::NodeConfig;
use super::step::{DetectStep, StepOutput};
use crate::detector::Detector;
use crate::frame::Frame;
use crate::geometry::{Geometry, GeometryConfig};

/// Stages reported on `debug/processing_time/<stage>_ms`.
pub const STAGES: [&str; 4] = ["preprocess", "network", "decode", "total"];

/// The loaded detector.
pub struct DetectorStep {
    detector: Detector,
}

impl DetectorStep {
    /// Wraps a loaded detector.
    pub fn new(detector: Detector) -> Self {
        Self { detector }
    }
}

/// Loads the detector named by `model.preset`, `model.weights` and `model.backend`.
///
/// # Errors
/// When no weights are given and `model.random_weights` is false, or loading fails.
pub fn load(config: &NodeConfig) -> anyhow::Result<Box<dyn DetectStep>> {
    if config.weights.is_none() && !config.random_weights {
        anyhow::bail!(
            "model.weights is required (a .bpk package, .safetensors or .ckpt); set \
             model.random_weights: true to run an untrained network on purpose"
        );
    }
    let device = config.backend.device()?;
    let mut detector = Detector::load(&config.preset, config.weights.as_deref(), &device)
        .with_context(|| {
            format!(
                "loading model.preset {} with model.weights {}",
                config.preset.display(),
                config
                    .weights
                    .as_ref()
                    .map_or("(random)".into(), |w| w.display().to_string())
            )
        })?;
    detector
        .set_settings(config.detection.clone())
        .context("score_threshold / model.test_views")?;
    Ok(Box::new(DetectorStep::new(detector)))
}

impl DetectStep for DetectorStep {
    fn geometry_config(&self) -> GeometryConfig {
        self.detector.config().geometry_config()
    }

    fn class_names(&self) -> Vec<String> {
        self.detector.class_names().to_vec()
    }

    fn stage_names(&self) -> Vec<String> {
        STAGES.iter().map(|s| (*s).to_owned()).collect()
    }

    fn detect(&mut self, frame: &Frame, geometry: &Geometry) -> Result<StepOutput, String> {
        let d = self
            .detector
            .detect(frame, geometry)
            .map_err(|e| e.to_string())?;
        let t = d.timings;
        Ok(StepOutput {
            boxes: d.boxes,
            stages_ms: vec![
                ("preprocess".into(), t.preprocess_ms),
                ("network".into(), t.network_ms),
                ("decode".into(), t.decode_ms),
                ("total".into(), t.total_ms),
            ],
        })
    }
}
