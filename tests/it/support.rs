//! Helpers shared by several integration-test modules.

use bevheight::live::{CameraInfoFields, Roi};

/// A valid 1920×1080 CameraInfo with camera matrix `k` (row-major) and zero distortion.
pub fn camera_info(k: [f64; 9]) -> CameraInfoFields<'static> {
    CameraInfoFields {
        width: 1920,
        height: 1080,
        distortion_model: "plumb_bob",
        d: &[0.0; 5],
        k,
        binning_x: 0,
        binning_y: 0,
        roi: Roi::default(),
    }
}
