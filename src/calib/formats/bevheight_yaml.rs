//! Our own calibration file: one YAML file holding intrinsics and the camera pose.
//!
//! ```yaml
//! camera_name: roadside_0            # optional
//! image_width: 1920
//! image_height: 1080
//! camera_matrix: [2180.5, 0, 957.25, 0, 2176.75, 545.5, 0, 0, 1]   # row-major 3×3 (or nested)
//! distortion_model: plumb_bob        # optional, default none
//! distortion_coefficients: [0, 0, 0, 0, 0]
//! camera_to_road:                    # exactly one of `pose` or `matrix`
//!   pose: {x: 0.35, y: -0.42, z: 6.1, roll_deg: 1.3, pitch_deg: 12.0, yaw_deg: 2.0}
//!   # matrix: 4×4 row-major camera→road (sensor2ego)
//! ```

use std::path::Path;

use nalgebra::Vector3;
use serde_yaml::Value;

use super::{matrix3, matrix4};
use crate::calib::error::CalibError;
use crate::calib::extrinsics::{CameraPose, Extrinsics};
use crate::calib::fields::Fields;
use crate::calib::intrinsics::{Distortion, DistortionModel, Intrinsics};
use crate::calib::{CalibFormat, CalibrationFile, validate};

/// Parses intrinsics written with flat keys (`image_width`, `camera_matrix`, …).
pub(crate) fn intrinsics_flat(f: &Fields) -> Result<Intrinsics, CalibError> {
    let width = f.u32("image_width", "add `image_width: <pixels>`")?;
    let height = f.u32("image_height", "add `image_height: <pixels>`")?;
    let k = matrix3(&f.numbers(
        "camera_matrix",
        &[9],
        "add `camera_matrix: [fx,0,cx, 0,fy,cy, 0,0,1]`",
    )?);
    let distortion = if f.has("distortion_model") || f.has("distortion_coefficients") {
        let name = if f.has("distortion_model") {
            f.str("distortion_model", "")?
        } else {
            "plumb_bob"
        };
        let model = DistortionModel::from_ros_name(name).ok_or_else(|| {
            CalibError::invalid(
                f.file(),
                f.name("distortion_model"),
                format!("unknown model {name:?}; use none, plumb_bob, rational_polynomial or equidistant"),
            )
        })?;
        let coefficients = if f.has("distortion_coefficients") {
            f.numbers("distortion_coefficients", &[], "")?
        } else {
            Vec::new()
        };
        Distortion {
            model,
            coefficients,
        }
    } else {
        Distortion::none()
    };
    let intr = Intrinsics {
        k,
        distortion,
        width,
        height,
    };
    validate::intrinsics(f.file(), &intr)?;
    Ok(intr)
}

/// Parses the `camera_to_road` block: a pose or a 4×4 matrix.
pub(crate) fn extrinsics_block(f: &Fields) -> Result<Extrinsics, CalibError> {
    let block = f.child(
        "camera_to_road",
        "add `camera_to_road: {pose: {x, y, z, roll_deg, pitch_deg, yaw_deg}}`",
    )?;
    let extr = match (block.has("pose"), block.has("matrix")) {
        (true, true) => {
            return Err(CalibError::invalid(
                f.file(),
                block.name("pose"),
                "give either `pose` or `matrix`, not both",
            ));
        }
        (true, false) => {
            let p = block.child("pose", "")?;
            let hint = "pose needs x, y, z (metres) and roll_deg, pitch_deg, yaw_deg";
            let pose = CameraPose {
                x: p.f64("x", hint)?,
                y: p.f64("y", hint)?,
                z: p.f64("z", hint)?,
                roll_deg: p.f64("roll_deg", hint)?,
                pitch_deg: p.f64("pitch_deg", hint)?,
                yaw_deg: p.f64("yaw_deg", hint)?,
            };
            let values = [
                pose.x,
                pose.y,
                pose.z,
                pose.roll_deg,
                pose.pitch_deg,
                pose.yaw_deg,
            ];
            validate::finite(f.file(), &block.name("pose"), &values)?;
            Extrinsics::from_pose(&pose)
        }
        (false, true) => {
            let m = matrix4(&block.numbers("matrix", &[16], "")?);
            validate::finite(f.file(), &block.name("matrix"), m.transpose().as_slice())?;
            if m.row(3).iter().copied().collect::<Vec<_>>() != [0.0, 0.0, 0.0, 1.0] {
                return Err(CalibError::invalid(
                    f.file(),
                    block.name("matrix"),
                    "last row must be [0, 0, 0, 1] (a rigid 4×4 transform)",
                ));
            }
            let r = validate::rotation(
                f.file(),
                &block.name("matrix"),
                &m.fixed_view::<3, 3>(0, 0).into_owned(),
            )?;
            let t = Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
            Extrinsics::from_rotation_translation(&r, &t)
        }
        (false, false) => {
            return Err(CalibError::missing(
                f.file(),
                block.name("pose"),
                "`camera_to_road` needs `pose: {x, y, z, roll_deg, pitch_deg, yaw_deg}` or `matrix: [16 numbers]`",
            ));
        }
    };
    validate::camera_height(f.file(), &f.name("camera_to_road"), &extr.camera_centre())?;
    Ok(extr)
}

/// Parses our calibration YAML document.
pub fn parse(file: &Path, doc: &Value) -> Result<CalibrationFile, CalibError> {
    let f = Fields::root(file, doc)?;
    let intrinsics = intrinsics_flat(&f)?;
    let extrinsics = extrinsics_block(&f)?;
    let camera_name = if f.has("camera_name") {
        Some(f.str("camera_name", "")?.to_string())
    } else {
        None
    };
    Ok(CalibrationFile {
        format: CalibFormat::BevheightYaml,
        camera_name,
        intrinsics,
        extrinsics: Some(extrinsics),
    })
}
