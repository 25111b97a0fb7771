//! Rope3D calibration: `calib/{id}.txt` (`P2:` 3×4) plus `denorm/{id}.txt` (ground plane
//! `a b c d` in camera coordinates). The road frame is derived from the plane as the official
//! `get_cam2lidar` does: origin on the ground below the camera, z up, x forward, y left.

use std::path::Path;

use nalgebra::{Matrix3, Rotation3, Unit, Vector3};

use super::sibling;
use crate::calib::error::CalibError;
use crate::calib::extrinsics::Extrinsics;
use crate::calib::fields::read;
use crate::calib::intrinsics::Intrinsics;
use crate::calib::{CalibFormat, CalibrationFile, validate};

/// Rope3D images are 1920×1080.
pub const ROPE3D_IMAGE_SIZE: (u32, u32) = (1920, 1080);

fn numbers(file: &Path, field: &str, text: &str, count: usize) -> Result<Vec<f64>, CalibError> {
    let values: Result<Vec<f64>, _> = text.split_whitespace().map(str::parse::<f64>).collect();
    let values =
        values.map_err(|e| CalibError::invalid(file, field, format!("not a number list: {e}")))?;
    if values.len() != count {
        return Err(CalibError::invalid(
            file,
            field,
            format!("has {} numbers; expected {count}", values.len()),
        ));
    }
    validate::finite(file, field, &values)?;
    Ok(values)
}

/// Parses the `P2:` line of a Rope3D calib file into intrinsics.
pub fn parse_calib(file: &Path) -> Result<Intrinsics, CalibError> {
    let text = read(file)?;
    let line = text
        .lines()
        .find_map(|l| l.trim().strip_prefix("P2:"))
        .ok_or_else(|| {
            CalibError::missing(file, "P2", "add a line `P2: <12 numbers, row-major 3×4>`")
        })?;
    let p = numbers(file, "P2", line, 12)?;
    if p[3] != 0.0 || p[7] != 0.0 || p[11] != 0.0 {
        return Err(CalibError::invalid(
            file,
            "P2",
            "column 4 must be zero: a P2 with a translation term (stereo baseline) is not supported",
        ));
    }
    let k = Matrix3::new(p[0], p[1], p[2], p[4], p[5], p[6], p[8], p[9], p[10]);
    validate::camera_matrix(file, "P2", &k)?;
    let (w, h) = ROPE3D_IMAGE_SIZE;
    Ok(Intrinsics {
        k,
        ..Intrinsics::pinhole(1.0, 1.0, 0.0, 0.0, w, h)
    })
}

/// Parses a denorm file `a b c d` (the plane n·p + d = 0 in camera coordinates).
pub fn parse_denorm(file: &Path) -> Result<[f64; 4], CalibError> {
    let text = read(file)?;
    let line = text.lines().find(|l| !l.trim().is_empty()).unwrap_or("");
    let v = numbers(file, "denorm", line, 4)?;
    Ok([v[0], v[1], v[2], v[3]])
}

/// Camera→road extrinsics from a ground plane in camera coordinates (official `get_cam2lidar`).
///
/// The plane is normalised so that its normal points up in the camera frame (negative y);
/// the camera must then be on the positive side (d > 0).
pub fn extrinsics_from_plane(file: &Path, plane: [f64; 4]) -> Result<Extrinsics, CalibError> {
    let mut n = Vector3::new(plane[0], plane[1], plane[2]);
    let mut d = plane[3];
    let norm = n.norm();
    if norm < 1e-9 {
        return Err(CalibError::invalid(
            file,
            "denorm",
            "plane normal (a, b, c) is zero",
        ));
    }
    if n.y > 0.0 {
        n = -n;
        d = -d;
    }
    if d <= 0.0 {
        return Err(CalibError::invalid(
            file,
            "denorm",
            "camera lies below the ground plane (d ≤ 0 with the normal pointing up)",
        ));
    }
    let down = -n / norm;
    let to_virtual = rotation_onto(&down, &Vector3::y());
    let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0);
    let rz = Matrix3::new(0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let r = rz * rx * to_virtual;
    let extr = Extrinsics::from_rotation_translation(&r, &Vector3::new(0.0, 0.0, d / norm));
    validate::camera_height(file, "denorm", &extr.camera_centre())?;
    Ok(extr)
}

/// The minimal rotation taking unit vector `from` onto unit vector `to` (identity if parallel,
/// a half turn about x if opposite).
pub fn rotation_onto(from: &Vector3<f64>, to: &Vector3<f64>) -> Matrix3<f64> {
    let axis = from.cross(to);
    let cos = from.dot(to).clamp(-1.0, 1.0);
    if axis.norm() < 1e-12 {
        return if cos > 0.0 {
            Matrix3::identity()
        } else {
            *Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI).matrix()
        };
    }
    *Rotation3::from_axis_angle(&Unit::new_normalize(axis), cos.acos()).matrix()
}

/// Loads a Rope3D calibration given its calib or denorm file; the other is found beside it.
pub fn load(file: &Path, is_calib: bool) -> Result<CalibrationFile, CalibError> {
    let (calib, denorm) = if is_calib {
        (file.to_path_buf(), sibling(file, "denorm"))
    } else {
        (sibling(file, "calib"), file.to_path_buf())
    };
    let intrinsics = parse_calib(&calib)?;
    let extrinsics = extrinsics_from_plane(&denorm, parse_denorm(&denorm)?)?;
    Ok(CalibrationFile {
        format: CalibFormat::Rope3d,
        camera_name: calib.file_stem().map(|s| s.to_string_lossy().into_owned()),
        intrinsics,
        extrinsics: Some(extrinsics),
    })
}
