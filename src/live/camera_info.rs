//! Intrinsics from the fields of a `sensor_msgs/CameraInfo`, validated.

use std::path::Path;

use nalgebra::Matrix3;

use super::rejection::Rejection;
use crate::calib::{Distortion, DistortionModel, Intrinsics, validate};

/// `sensor_msgs/RegionOfInterest` fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Roi {
    /// `x_offset`.
    pub x_offset: u32,
    /// `y_offset`.
    pub y_offset: u32,
    /// `height` (0 = full image).
    pub height: u32,
    /// `width` (0 = full image).
    pub width: u32,
    /// `do_rectify`.
    pub do_rectify: bool,
}

/// The fields of a `sensor_msgs/CameraInfo` the calibration uses, borrowed from the message.
#[derive(Debug, Clone, Copy)]
pub struct CameraInfoFields<'a> {
    /// `width` of the calibrated image.
    pub width: u32,
    /// `height` of the calibrated image.
    pub height: u32,
    /// `distortion_model` (`plumb_bob`, `rational_polynomial`, `equidistant`, or empty).
    pub distortion_model: &'a str,
    /// `d`: distortion coefficients.
    pub d: &'a [f64],
    /// `k`: row-major 3×3 camera matrix.
    pub k: [f64; 9],
    /// `binning_x` (0 or 1 = none).
    pub binning_x: u32,
    /// `binning_y` (0 or 1 = none).
    pub binning_y: u32,
    /// `roi`.
    pub roi: Roi,
}

/// Validated intrinsics from CameraInfo fields.
///
/// Uses `k` (the raw camera matrix, as the official code uses DAIR's `cam_K`). Refuses, each
/// with its own cause: an all-zero K (`camera_info_uncalibrated`, the REP-104 way of saying
/// "not calibrated"), a non-finite K (`camera_info_k_not_finite`), any other bad K — focal
/// lengths ≤ 0, last row not `0 0 1`, singular — (`camera_info_k_invalid`), a zero size
/// (`camera_info_zero_size`), an unknown distortion model or a wrong/non-finite coefficient
/// list (`camera_info_distortion`), and binning or a sub-image ROI
/// (`camera_info_binning_roi`: the detector needs full-resolution calibration).
pub fn intrinsics_from_camera_info(info: &CameraInfoFields<'_>) -> Result<Intrinsics, Rejection> {
    let src = Path::new("camera_info");
    let k = Matrix3::from_row_slice(&info.k);
    if info.k.iter().all(|v| *v == 0.0) {
        return Err(Rejection::new(
            "camera_info_uncalibrated",
            "camera_info.k is all zero (the camera is uncalibrated): calibrate it \
             (camera_calibration) or give a calibration file",
        ));
    }
    if let Some(i) = info.k.iter().position(|v| !v.is_finite()) {
        return Err(Rejection::new(
            "camera_info_k_not_finite",
            format!(
                "camera_info.k[{i}] is {} (must be finite): fix the camera driver's calibration",
                info.k[i]
            ),
        ));
    }
    validate::camera_matrix(src, "k", &k)
        .map_err(|e| Rejection::new("camera_info_k_invalid", e.to_string()))?;
    if info.width == 0 || info.height == 0 {
        return Err(Rejection::new(
            "camera_info_zero_size",
            format!(
                "camera_info width×height is {}×{}: publish the calibrated image size",
                info.width, info.height
            ),
        ));
    }
    if info.binning_x > 1 || info.binning_y > 1 || roi_is_partial(&info.roi, info) {
        return Err(Rejection::new(
            "camera_info_binning_roi",
            format!(
                "camera_info has binning {}×{} / roi {:?}: publish full-resolution images \
                 without binning or ROI",
                info.binning_x, info.binning_y, info.roi
            ),
        ));
    }
    let model = DistortionModel::from_ros_name(info.distortion_model).ok_or_else(|| {
        Rejection::new(
            "camera_info_distortion",
            format!(
                "camera_info.distortion_model `{}` is unknown (use plumb_bob, \
                 rational_polynomial, equidistant or leave it empty)",
                info.distortion_model
            ),
        )
    })?;
    let intrinsics = Intrinsics {
        k,
        distortion: Distortion {
            model,
            coefficients: info.d.to_vec(),
        },
        width: info.width,
        height: info.height,
    };
    validate::intrinsics(src, &intrinsics)
        .map_err(|e| Rejection::new("camera_info_distortion", e.to_string()))?;
    Ok(intrinsics)
}

fn roi_is_partial(roi: &Roi, info: &CameraInfoFields<'_>) -> bool {
    let full =
        roi.width == 0 && roi.height == 0 || (roi.width == info.width && roi.height == info.height);
    !(full && roi.x_offset == 0 && roi.y_offset == 0)
}

/// True when two intrinsics differ beyond rounding (relative 1e-9 on every number).
pub fn intrinsics_differ(a: &Intrinsics, b: &Intrinsics) -> bool {
    let close = |x: f64, y: f64| (x - y).abs() <= 1e-9 * x.abs().max(y.abs()).max(1.0);
    a.width != b.width
        || a.height != b.height
        || a.distortion.model != b.distortion.model
        || a.distortion.coefficients.len() != b.distortion.coefficients.len()
        || a.k.iter().zip(b.k.iter()).any(|(x, y)| !close(*x, *y))
        || a.distortion
            .coefficients
            .iter()
            .zip(&b.distortion.coefficients)
            .any(|(x, y)| !close(*x, *y))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info(k: [f64; 9]) -> CameraInfoFields<'static> {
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

    const K: [f64; 9] = [2000.0, 0.0, 960.0, 0.0, 2000.0, 540.0, 0.0, 0.0, 1.0];

    #[test]
    fn valid_info_gives_the_intrinsics() {
        let intr = intrinsics_from_camera_info(&info(K)).unwrap();
        assert_eq!((intr.fx(), intr.cy(), intr.width), (2000.0, 540.0, 1920));
        assert!(!intrinsics_differ(&intr, &intr.clone()));
    }

    #[test]
    fn each_defect_has_its_cause() {
        let cause = |i: CameraInfoFields<'_>| intrinsics_from_camera_info(&i).unwrap_err().cause;
        assert_eq!(cause(info([0.0; 9])), "camera_info_uncalibrated");
        let mut nan = K;
        nan[4] = f64::NAN;
        assert_eq!(cause(info(nan)), "camera_info_k_not_finite");
        let mut neg = K;
        neg[0] = -5.0;
        assert_eq!(cause(info(neg)), "camera_info_k_invalid");
        let mut i = info(K);
        i.width = 0;
        assert_eq!(cause(i), "camera_info_zero_size");
        let mut i = info(K);
        i.binning_x = 2;
        assert_eq!(cause(i), "camera_info_binning_roi");
        let mut i = info(K);
        i.distortion_model = "kannala";
        assert_eq!(cause(i), "camera_info_distortion");
        let mut i = info(K);
        i.d = &[0.1, 0.2];
        assert_eq!(cause(i), "camera_info_distortion");
    }
}
