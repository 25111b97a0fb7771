//! Loaders for every supported calibration file format.

pub mod bevheight_yaml;
pub mod camera_info_yaml;
pub mod dair;
pub mod rope3d;

use nalgebra::{Matrix3, Matrix4};

/// Builds a 3×3 matrix from 9 row-major numbers.
pub(crate) fn matrix3(v: &[f64]) -> Matrix3<f64> {
    Matrix3::from_row_slice(&v[..9])
}

/// Builds a 4×4 matrix from 16 row-major numbers.
pub(crate) fn matrix4(v: &[f64]) -> Matrix4<f64> {
    Matrix4::from_row_slice(&v[..16])
}
