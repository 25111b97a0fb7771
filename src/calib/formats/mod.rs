//! Loaders for every supported calibration file format.

pub mod bevheight_yaml;
pub mod camera_info_yaml;
pub mod dair;
pub mod rope3d;

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Matrix4};

/// The file with the same name as `path` in the sibling folder `dir` (`../dir/name`): how the
/// two halves of a DAIR-V2X-I or Rope3D calibration find each other.
pub(crate) fn sibling(path: &Path, dir: &str) -> PathBuf {
    let name = path.file_name().unwrap_or_default();
    path.parent()
        .and_then(Path::parent)
        .unwrap_or(Path::new("."))
        .join(dir)
        .join(name)
}

/// Builds a 3×3 matrix from 9 row-major numbers.
pub(crate) fn matrix3(v: &[f64]) -> Matrix3<f64> {
    Matrix3::from_row_slice(&v[..9])
}

/// Builds a 4×4 matrix from 16 row-major numbers.
pub(crate) fn matrix4(v: &[f64]) -> Matrix4<f64> {
    Matrix4::from_row_slice(&v[..16])
}
