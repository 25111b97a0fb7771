//! ROS `camera_info` YAML (camera_calibration_parsers layout): intrinsics only.

use std::path::Path;

use serde_yaml::Value;

use super::matrix3;
use crate::calib::error::CalibError;
use crate::calib::fields::{Fields, numbers_of};
use crate::calib::intrinsics::{Distortion, DistortionModel, Intrinsics};
use crate::calib::{CalibFormat, CalibrationFile, validate};

/// Reads a `{rows, cols, data}` matrix block and checks its declared and actual size.
fn matrix_block(
    f: &Fields,
    key: &str,
    rows: u32,
    cols: Option<u32>,
) -> Result<Vec<f64>, CalibError> {
    let block = f.child(
        key,
        &format!("add `{key}: {{rows: {rows}, cols: …, data: [...]}}`"),
    )?;
    let r = block.u32("rows", "")?;
    let c = block.u32("cols", "")?;
    if r != rows || cols.is_some_and(|want| want != c) {
        return Err(CalibError::invalid(
            f.file(),
            block.name("rows"),
            format!(
                "is {r}×{c}; expected {rows}×{}",
                cols.map_or("N".to_string(), |c| c.to_string())
            ),
        ));
    }
    let data = block.get("data", "add `data: [...]`")?;
    numbers_of(f.file(), &block.name("data"), data, &[(r * c) as usize])
}

/// Parses a ROS `camera_info` YAML document.
pub fn parse(file: &Path, doc: &Value) -> Result<CalibrationFile, CalibError> {
    let f = Fields::root(file, doc)?;
    let width = f.u32("image_width", "add `image_width: <pixels>`")?;
    let height = f.u32("image_height", "add `image_height: <pixels>`")?;
    let k = matrix3(&matrix_block(&f, "camera_matrix", 3, Some(3))?);
    let name = if f.has("distortion_model") {
        f.str("distortion_model", "")?
    } else {
        "none"
    };
    let model = DistortionModel::from_ros_name(name).ok_or_else(|| {
        CalibError::invalid(file, "distortion_model", format!("unknown model {name:?}"))
    })?;
    let coefficients = if f.has("distortion_coefficients") {
        matrix_block(&f, "distortion_coefficients", 1, None)?
    } else {
        vec![]
    };
    if f.has("rectification_matrix") {
        let r = matrix3(&matrix_block(&f, "rectification_matrix", 3, Some(3))?);
        validate::rotation(file, "rectification_matrix.data", &r)?;
    }
    if f.has("projection_matrix") {
        let p = matrix_block(&f, "projection_matrix", 3, Some(4))?;
        validate::finite(file, "projection_matrix.data", &p)?;
    }
    let intrinsics = Intrinsics {
        k,
        distortion: Distortion {
            model,
            coefficients,
        },
        width,
        height,
    };
    validate::intrinsics(file, &intrinsics)?;
    let camera_name = if f.has("camera_name") {
        Some(f.str("camera_name", "")?.to_string())
    } else {
        None
    };
    Ok(CalibrationFile {
        format: CalibFormat::RosCameraInfo,
        camera_name,
        intrinsics,
        extrinsics: None,
    })
}
