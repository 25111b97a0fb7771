//! Camera calibration: intrinsics, extrinsics, file loaders and validation.
//!
//! Supported files (auto-detected by [`load`]):
//! - our YAML (`calib/*.yaml` with `camera_to_road`), see [`formats::bevheight_yaml`];
//! - ROS `camera_info` YAML (intrinsics only), see [`formats::camera_info_yaml`];
//! - DAIR-V2X-I `camera_intrinsic/*.json` + `virtuallidar_to_camera/*.json`, see [`formats::dair`];
//! - Rope3D `calib/*.txt` (`P2:`) + `denorm/*.txt`, see [`formats::rope3d`].

pub mod error;
pub mod extrinsics;
mod fields;
pub mod formats;
pub mod intrinsics;
pub mod validate;

use std::path::Path;

pub use error::CalibError;
pub use extrinsics::{CameraPose, Extrinsics};
pub use intrinsics::{Distortion, DistortionModel, Intrinsics};
use serde::{Deserialize, Serialize};

/// Which file format a calibration came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum CalibFormat {
    /// Our own YAML file.
    BevheightYaml,
    /// ROS `camera_info` YAML.
    RosCameraInfo,
    /// DAIR-V2X-I JSON pair.
    DairV2xI,
    /// Rope3D `P2` + denorm text files.
    Rope3d,
}

impl CalibFormat {
    /// Human-readable name.
    pub fn name(self) -> &'static str {
        match self {
            Self::BevheightYaml => "bevheight YAML",
            Self::RosCameraInfo => "ROS camera_info YAML (intrinsics only)",
            Self::DairV2xI => "DAIR-V2X-I JSON",
            Self::Rope3d => "Rope3D calib + denorm",
        }
    }
}

/// A complete, validated calibration: intrinsics and camera→road extrinsics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Camera intrinsics at native resolution.
    pub intrinsics: Intrinsics,
    /// Camera pose in the road frame.
    pub extrinsics: Extrinsics,
}

/// What one calibration file holds: intrinsics, and extrinsics where the format has them.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationFile {
    /// The detected format.
    pub format: CalibFormat,
    /// Camera name, where the file gives one.
    pub camera_name: Option<String>,
    /// Intrinsics.
    pub intrinsics: Intrinsics,
    /// Extrinsics, absent for ROS camera_info files.
    pub extrinsics: Option<Extrinsics>,
}

impl CalibrationFile {
    /// The complete calibration, or an error if the file has no extrinsics.
    pub fn complete(self, file: &Path) -> Result<Calibration, CalibError> {
        match self.extrinsics {
            Some(extrinsics) => Ok(Calibration {
                intrinsics: self.intrinsics,
                extrinsics,
            }),
            None => Err(CalibError::missing(
                file,
                "camera_to_road",
                "this file holds intrinsics only; give the camera pose by tf, by the \
                 camera.pose.* parameters or with a bevheight calibration YAML",
            )),
        }
    }
}

/// Loads any supported calibration file, detecting its format from its name and content.
pub fn load(file: &Path) -> Result<CalibrationFile, CalibError> {
    let ext = file
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let parent = file
        .parent()
        .and_then(Path::file_name)
        .and_then(|n| n.to_str())
        .unwrap_or("");
    match ext.as_str() {
        "json" => {
            let text = fields::read(file)?;
            if text.contains("\"cam_K\"") || parent == formats::dair::INTRINSIC_DIR {
                formats::dair::load(file, true)
            } else if text.contains("\"rotation\"") || parent == formats::dair::EXTRINSIC_DIR {
                formats::dair::load(file, false)
            } else {
                Err(unknown(file))
            }
        }
        "txt" => {
            let text = fields::read(file)?;
            if text.contains("P2:") || parent == "calib" {
                formats::rope3d::load(file, true)
            } else if parent == "denorm" {
                formats::rope3d::load(file, false)
            } else {
                Err(unknown(file))
            }
        }
        "yaml" | "yml" => {
            let doc = fields::parse_yaml(file, &fields::read(file)?)?;
            let ros_layout = doc
                .get("camera_matrix")
                .is_some_and(|m| m.get("data").is_some());
            if ros_layout {
                formats::camera_info_yaml::parse(file, &doc)
            } else {
                formats::bevheight_yaml::parse(file, &doc)
            }
        }
        _ => Err(unknown(file)),
    }
}

/// Loads a file and requires both intrinsics and extrinsics.
pub fn load_complete(file: &Path) -> Result<Calibration, CalibError> {
    load(file)?.complete(file)
}

fn unknown(file: &Path) -> CalibError {
    CalibError::UnknownFormat {
        file: file.into(),
        hint: "expected a bevheight or ROS camera_info .yaml, a DAIR-V2X-I camera_intrinsic / \
               virtuallidar_to_camera .json, or a Rope3D calib / denorm .txt"
            .into(),
    }
}
