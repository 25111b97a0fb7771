//! The boundary between the node and the detector: one frame and one geometry snapshot in,
//! boxes and stage timings out. The node only sees [`DetectStep`], so its wiring (topics,
//! backpressure, calibration, diagnostics) does not depend on how the network runs.

use crate::detector::Box3d;
use crate::frame::Frame;
use crate::geometry::{Geometry, GeometryConfig};

/// What one detection step gives.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepOutput {
    /// The boxes, road frame, after the detection settings.
    pub boxes: Vec<Box3d>,
    /// Per-stage wall times `(stage, ms)`, e.g. `("preprocess", 3.1)`.
    pub stages_ms: Vec<(String, f64)>,
}

/// A detector as the node drives it. Runs on the node's inference thread only.
pub trait DetectStep: Send {
    /// The lift geometry the model needs (for the calibration stores' rebuilds).
    fn geometry_config(&self) -> GeometryConfig;
    /// The class names, index = class id on `label_info`.
    fn class_names(&self) -> Vec<String>;
    /// Names of the stages `detect` reports timings for (one `debug/processing_time/<stage>_ms`
    /// topic each).
    fn stage_names(&self) -> Vec<String>;
    /// Detects the boxes in one frame with one geometry snapshot.
    fn detect(&mut self, frame: &Frame, geometry: &Geometry) -> Result<StepOutput, String>;
}
