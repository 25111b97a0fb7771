//! The boundary between the node and the detector: one frame and one geometry snapshot in,
//! boxes and stage timings out. The node only sees [`DetectStep`], so its wiring (topics,
//! backpressure, calibration, diagnostics) does not depend on how the network runs.

use crate::frame::Frame;
use crate::geometry::{Geometry, GeometryConfig};

/// One 3D box in the road frame, as the node publishes it.
#[derive(Debug, Clone, PartialEq)]
pub struct OutputBox {
    /// Class name.
    pub class: String,
    /// Score in [0, 1].
    pub score: f32,
    /// Geometric centre (x, y, z), metres, road frame.
    pub centre: [f64; 3],
    /// Length, width, height, metres.
    pub size: [f64; 3],
    /// Heading about +z, radians.
    pub yaw: f64,
}

/// What one detection step gives.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepOutput {
    /// The boxes.
    pub boxes: Vec<OutputBox>,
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
