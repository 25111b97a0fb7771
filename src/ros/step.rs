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

/// A fault injected into the detection step (`BEVHEIGHT_FAULT_INJECT`), so that tests can watch
/// the node's health and exit code when the detector fails or its thread panics: a seam for
/// supervision tests, never set in production.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// Every `detect` returns an error (`detector_error`).
    DetectorError,
    /// `detect` panics once this many frames have been detected (`panic_after=N`).
    PanicAfter(u64),
}

impl std::str::FromStr for Fault {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim() {
            "detector_error" => Ok(Self::DetectorError),
            other => other
                .strip_prefix("panic_after=")
                .and_then(|n| n.parse().ok())
                .map(Self::PanicAfter)
                .ok_or_else(|| {
                    format!(
                        "BEVHEIGHT_FAULT_INJECT={other:?}: expected detector_error or \
                         panic_after=N (or unset it)"
                    )
                }),
        }
    }
}

/// A [`DetectStep`] with a [`Fault`] injected.
pub struct FaultInjected {
    inner: Box<dyn DetectStep>,
    fault: Fault,
    frames: u64,
}

impl FaultInjected {
    /// Wraps `inner` with `fault`.
    pub fn new(inner: Box<dyn DetectStep>, fault: Fault) -> Self {
        Self {
            inner,
            fault,
            frames: 0,
        }
    }
}

impl DetectStep for FaultInjected {
    fn geometry_config(&self) -> GeometryConfig {
        self.inner.geometry_config()
    }
    fn class_names(&self) -> Vec<String> {
        self.inner.class_names()
    }
    fn stage_names(&self) -> Vec<String> {
        self.inner.stage_names()
    }
    fn detect(&mut self, frame: &Frame, geometry: &Geometry) -> Result<StepOutput, String> {
        match self.fault {
            Fault::DetectorError => Err("injected detector error (BEVHEIGHT_FAULT_INJECT)".into()),
            Fault::PanicAfter(n) if self.frames >= n => {
                panic!("injected panic after {n} frame(s) (BEVHEIGHT_FAULT_INJECT)")
            }
            Fault::PanicAfter(_) => {
                self.frames += 1;
                self.inner.detect(frame, geometry)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Fault;

    #[test]
    fn faults_parse_and_a_bad_one_names_the_variable() {
        assert_eq!("detector_error".parse(), Ok(Fault::DetectorError));
        assert_eq!("panic_after=3".parse(), Ok(Fault::PanicAfter(3)));
        let e = "panic".parse::<Fault>().unwrap_err();
        assert!(
            e.contains("BEVHEIGHT_FAULT_INJECT") && e.contains("panic_after=N"),
            "{e}"
        );
    }
}
