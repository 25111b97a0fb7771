//! Validation of intrinsics and extrinsics, with errors naming the field and the fix.

use std::path::Path;

use nalgebra::{Matrix3, Vector3};

use super::error::CalibError;
use super::extrinsics::ORTHONORMAL_TOLERANCE;
use super::intrinsics::Intrinsics;

/// Smallest accepted camera height above the reference plane, metres.
pub const MIN_CAMERA_HEIGHT: f64 = 0.05;

/// Checks that every value is finite.
pub fn finite(file: &Path, field: &str, values: &[f64]) -> Result<(), CalibError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(CalibError::invalid(
            file,
            field,
            format!("element {i} is {} (must be a finite number)", values[i]),
        )),
        None => Ok(()),
    }
}

/// Checks a camera matrix: finite, positive focal lengths, last row `0 0 1`, invertible.
pub fn camera_matrix(file: &Path, field: &str, k: &Matrix3<f64>) -> Result<(), CalibError> {
    finite(file, field, k.transpose().as_slice())?;
    if k[(0, 0)] <= 0.0 || k[(1, 1)] <= 0.0 {
        return Err(CalibError::invalid(
            file,
            field,
            format!(
                "focal lengths fx={} fy={} must be positive (row-major [fx,0,cx, 0,fy,cy, 0,0,1])",
                k[(0, 0)],
                k[(1, 1)]
            ),
        ));
    }
    let last = [k[(2, 0)], k[(2, 1)], k[(2, 2)]];
    if last != [0.0, 0.0, 1.0] {
        return Err(CalibError::invalid(
            file,
            field,
            format!("last row is {last:?}; a pinhole camera matrix has last row [0, 0, 1]"),
        ));
    }
    if k[(1, 0)] != 0.0 {
        return Err(CalibError::invalid(
            file,
            field,
            "element (1,0) must be 0 (upper-triangular K)",
        ));
    }
    if k.determinant().abs() < 1e-9 {
        return Err(CalibError::invalid(file, field, "matrix is singular"));
    }
    Ok(())
}

/// Checks intrinsics: the camera matrix, the image size and the distortion coefficient count.
pub fn intrinsics(file: &Path, intr: &Intrinsics) -> Result<(), CalibError> {
    camera_matrix(file, "camera_matrix", &intr.k)?;
    if intr.width == 0 || intr.height == 0 {
        return Err(CalibError::invalid(
            file,
            "image_width/image_height",
            format!("image size {}×{} must be positive", intr.width, intr.height),
        ));
    }
    finite(
        file,
        "distortion_coefficients",
        &intr.distortion.coefficients,
    )?;
    let accepted = intr.distortion.model.accepted_counts();
    let n = intr.distortion.coefficients.len();
    let all_zero_padding = intr.distortion.is_zero() && n <= 14;
    if !(accepted.contains(&n) || all_zero_padding) {
        return Err(CalibError::invalid(
            file,
            "distortion_coefficients",
            format!(
                "{n} coefficients for model `{}`; expected {accepted:?}",
                intr.distortion.model.ros_name()
            ),
        ));
    }
    Ok(())
}

/// Checks a rotation: finite, orthonormal within [`ORTHONORMAL_TOLERANCE`], determinant +1.
pub fn rotation(file: &Path, field: &str, r: &Matrix3<f64>) -> Result<Matrix3<f64>, CalibError> {
    finite(file, field, r.transpose().as_slice())?;
    let error = (r.transpose() * r - Matrix3::identity()).abs().max();
    if error > ORTHONORMAL_TOLERANCE {
        return Err(CalibError::invalid(
            file,
            field,
            format!(
                "not orthonormal: max |RᵀR − I| = {error:.3e} > {ORTHONORMAL_TOLERANCE:e}; \
                 give a proper rotation matrix"
            ),
        ));
    }
    if r.determinant() < 0.0 {
        return Err(CalibError::invalid(
            file,
            field,
            "determinant is −1 (a reflection, not a rotation): check the axis conventions",
        ));
    }
    Ok(orthonormalise(r))
}

/// The nearest rotation to `r` (SVD projection); removes rounding noise of stored matrices.
pub fn orthonormalise(r: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = r.svd(true, true);
    let (u, v_t) = (svd.u.expect("u requested"), svd.v_t.expect("v_t requested"));
    u * v_t
}

/// Checks that the camera sits above the reference plane.
pub fn camera_height(file: &Path, field: &str, centre: &Vector3<f64>) -> Result<(), CalibError> {
    finite(file, field, centre.as_slice())?;
    if centre.z < MIN_CAMERA_HEIGHT {
        return Err(CalibError::invalid(
            file,
            field,
            format!(
                "camera is {:.3} m above the reference plane (must be ≥ {MIN_CAMERA_HEIGHT} m): \
                 the extrinsics may be inverted (road→camera instead of camera→road)",
                centre.z
            ),
        ));
    }
    Ok(())
}
