//! DAIR-V2X-I calibration: `calib/camera_intrinsic/{id}.json` (`cam_K`, `cam_D`) plus
//! `calib/virtuallidar_to_camera/{id}.json` (`rotation`, `translation`; p_cam = R·p_lidar + t).
//!
//! The road frame is the virtual-LiDAR frame (its z = 0 plane is the reference plane).

use std::path::Path;

use nalgebra::Vector3;

use super::{matrix3, sibling};
use crate::calib::error::CalibError;
use crate::calib::extrinsics::Extrinsics;
use crate::calib::fields::{Fields, parse_json, read};
use crate::calib::intrinsics::{Distortion, DistortionModel, Intrinsics};
use crate::calib::{CalibFormat, CalibrationFile, validate};

/// DAIR-V2X-I images are 1920×1080; used when the intrinsic JSON carries no size.
pub const DAIR_IMAGE_SIZE: (u32, u32) = (1920, 1080);

/// Folder of the intrinsic JSONs inside `calib/`.
pub const INTRINSIC_DIR: &str = "camera_intrinsic";
/// Folder of the extrinsic JSONs inside `calib/`.
pub const EXTRINSIC_DIR: &str = "virtuallidar_to_camera";

/// The intrinsic and extrinsic JSON paths of frame `id` under a DAIR-V2X-I root:
/// `calib/camera_intrinsic/{id}.json`, `calib/virtuallidar_to_camera/{id}.json`.
pub fn frame_calib_paths(root: &Path, id: &str) -> (std::path::PathBuf, std::path::PathBuf) {
    let c = root.join("calib");
    (
        c.join(INTRINSIC_DIR).join(format!("{id}.json")),
        c.join(EXTRINSIC_DIR).join(format!("{id}.json")),
    )
}

/// Parses a DAIR intrinsic JSON.
pub fn parse_intrinsics(file: &Path) -> Result<Intrinsics, CalibError> {
    let doc = parse_json(file, &read(file)?)?;
    let f = Fields::root(file, &doc)?;
    let k = matrix3(&f.numbers(
        "cam_K",
        &[9],
        "DAIR intrinsics need `cam_K` (9 numbers, row-major)",
    )?);
    let coefficients = if f.has("cam_D") {
        f.numbers("cam_D", &[], "")?
    } else {
        Vec::new()
    };
    let model = if coefficients.is_empty() {
        DistortionModel::None
    } else {
        DistortionModel::PlumbBob
    };
    let (width, height) = if f.has("width") && f.has("height") {
        (f.u32("width", "")?, f.u32("height", "")?)
    } else {
        DAIR_IMAGE_SIZE
    };
    let intr = Intrinsics {
        k,
        distortion: Distortion {
            model,
            coefficients,
        },
        width,
        height,
    };
    validate::camera_matrix(file, "cam_K", &intr.k)?;
    validate::finite(file, "cam_D", &intr.distortion.coefficients)?;
    Ok(intr)
}

/// Parses a DAIR virtual-LiDAR→camera JSON into camera→road extrinsics.
pub fn parse_extrinsics(file: &Path) -> Result<Extrinsics, CalibError> {
    let doc = parse_json(file, &read(file)?)?;
    let f = Fields::root(file, &doc)?;
    let r = matrix3(&f.numbers(
        "rotation",
        &[9],
        "DAIR extrinsics need `rotation` (3×3 nested list)",
    )?);
    let t = f.numbers(
        "translation",
        &[3],
        "DAIR extrinsics need `translation` (3×1 nested list)",
    )?;
    let r = validate::rotation(file, "rotation", &r)?;
    validate::finite(file, "translation", &t)?;
    let lidar_to_camera =
        Extrinsics::from_rotation_translation(&r, &Vector3::new(t[0], t[1], t[2]));
    let extr = Extrinsics {
        camera_to_road: lidar_to_camera.camera_to_road.inverse(),
    };
    validate::camera_height(file, "rotation/translation", &extr.camera_centre())?;
    Ok(extr)
}

/// Loads a DAIR calibration given either of its two JSON files; the other is found beside it.
pub fn load(file: &Path, is_intrinsic: bool) -> Result<CalibrationFile, CalibError> {
    let (intr_path, extr_path) = if is_intrinsic {
        (file.to_path_buf(), sibling(file, EXTRINSIC_DIR))
    } else {
        (sibling(file, INTRINSIC_DIR), file.to_path_buf())
    };
    load_pair(&intr_path, &extr_path)
}

/// Loads a DAIR calibration from its intrinsic and extrinsic JSON paths.
pub fn load_pair(intrinsic: &Path, extrinsic: &Path) -> Result<CalibrationFile, CalibError> {
    let intrinsics = parse_intrinsics(intrinsic)?;
    let extrinsics = parse_extrinsics(extrinsic)?;
    Ok(CalibrationFile {
        format: CalibFormat::DairV2xI,
        camera_name: intrinsic
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned()),
        intrinsics,
        extrinsics: Some(extrinsics),
    })
}
