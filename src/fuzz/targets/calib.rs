//! Calibration files in every format `bevheight` reads (through [`crate::calib::load`], as the
//! node's `calibration_file` and `--calib` do), and the node's parameter files.

use std::path::{Path, PathBuf};

use crate::fuzz::{InputKind, Outcome, Target, scratch_dir};

fn text_bound(n: usize) -> usize {
    (8 << 20) + 256 * n
}

const TEXT_BOUND: &str = "8 MiB + 256 × input";

/// A calibration target: each case is written to `case` (inside a scratch tree that holds
/// `siblings`, the valid partner files a format needs beside it) and loaded.
fn calib_target(
    name: &'static str,
    about: &'static str,
    seeds: &[&str],
    case: &'static str,
    siblings: &'static [(&'static str, &'static str)],
) -> anyhow::Result<Target> {
    let dir = scratch_dir()?;
    for (rel, text) in siblings {
        let path = dir.path().join(rel);
        std::fs::create_dir_all(path.parent().unwrap_or(dir.path()))?;
        std::fs::write(path, text)?;
    }
    let path: PathBuf = dir.path().join(case);
    std::fs::create_dir_all(path.parent().unwrap_or(dir.path()))?;
    Ok(Target {
        name,
        about,
        seeds: seeds.iter().map(|s| s.as_bytes().to_vec()).collect(),
        kind: InputKind::Text,
        focus: None,
        alloc_bound: text_bound,
        alloc_bound_text: TEXT_BOUND,
        run: Box::new(move |bytes| {
            let _keep = &dir;
            if let Err(e) = std::fs::write(&path, bytes) {
                return Outcome::Rejected(format!("io/{}", e.kind()));
            }
            load(&path)
        }),
    })
}

fn load(path: &Path) -> Outcome {
    match crate::calib::load(path) {
        Ok(file) => match file.extrinsics {
            Some(e) => {
                std::hint::black_box(e.pose());
                Outcome::Accepted
            }
            None => Outcome::Accepted,
        },
        Err(e) => Outcome::rejected("calib", &e),
    }
}

const ROADSIDE: &str = include_str!("../../../calib/roadside_example.yaml");
const ROADSIDE_MATRIX: &str = include_str!("../../../calib/roadside_example_matrix.yaml");
const CAMERA_INFO: &str = include_str!("../../../calib/camera_info_example.yaml");
const DAIR_INTRINSIC: &str =
    include_str!("../../../calib/dair-v2x-i/calib/camera_intrinsic/000000.json");
const DAIR_EXTRINSIC: &str =
    include_str!("../../../calib/dair-v2x-i/calib/virtuallidar_to_camera/000000.json");
const ROPE3D_CALIB: &str = include_str!("../../../calib/rope3d/calib/000000.txt");
const ROPE3D_DENORM: &str = include_str!("../../../calib/rope3d/denorm/000000.txt");

/// The bevheight calibration YAML (pose and matrix forms).
pub fn bevheight_yaml() -> anyhow::Result<Target> {
    calib_target(
        "calib.bevheight_yaml",
        "bevheight calibration YAML (K, distortion, pose or camera_to_road matrix)",
        &[ROADSIDE, ROADSIDE_MATRIX],
        "case.yaml",
        &[],
    )
}

/// ROS `camera_info` YAML (camera_calibration's output).
pub fn camera_info_yaml() -> anyhow::Result<Target> {
    calib_target(
        "calib.camera_info_yaml",
        "ROS camera_info YAML (camera_calibration / camera_info_manager)",
        &[CAMERA_INFO],
        "case.yaml",
        &[],
    )
}

/// DAIR-V2X-I intrinsic JSON (with a valid extrinsic beside it).
pub fn dair_intrinsic() -> anyhow::Result<Target> {
    calib_target(
        "calib.dair_intrinsic",
        "DAIR-V2X-I camera_intrinsic JSON",
        &[DAIR_INTRINSIC],
        "camera_intrinsic/000000.json",
        &[("virtuallidar_to_camera/000000.json", DAIR_EXTRINSIC)],
    )
}

/// DAIR-V2X-I extrinsic JSON (with a valid intrinsic beside it).
pub fn dair_extrinsic() -> anyhow::Result<Target> {
    calib_target(
        "calib.dair_extrinsic",
        "DAIR-V2X-I virtuallidar_to_camera JSON",
        &[DAIR_EXTRINSIC],
        "virtuallidar_to_camera/000000.json",
        &[("camera_intrinsic/000000.json", DAIR_INTRINSIC)],
    )
}

/// Rope3D / KITTI-style `calib/*.txt` (with a valid denorm beside it).
pub fn rope3d_calib() -> anyhow::Result<Target> {
    calib_target(
        "calib.rope3d_calib",
        "Rope3D calib txt (P2: line)",
        &[ROPE3D_CALIB],
        "calib/000000.txt",
        &[("denorm/000000.txt", ROPE3D_DENORM)],
    )
}

/// Rope3D `denorm/*.txt` ground plane (with a valid calib beside it).
pub fn rope3d_denorm() -> anyhow::Result<Target> {
    calib_target(
        "calib.rope3d_denorm",
        "Rope3D denorm txt (ground plane)",
        &[ROPE3D_DENORM],
        "denorm/000000.txt",
        &[("calib/000000.txt", ROPE3D_CALIB)],
    )
}

/// The node's parameter files (`--params-file`) → the typed configuration.
pub fn params_yaml() -> anyhow::Result<Target> {
    const ONE: &str = include_str!("../../../config/bevheight.param.yaml");
    const FOUR: &str = include_str!("../../../config/bevheight_4cam.param.yaml");
    Ok(Target {
        name: "params.yaml",
        about: "node parameter file (ros__parameters) → NodeConfig",
        seeds: vec![ONE.as_bytes().to_vec(), FOUR.as_bytes().to_vec()],
        kind: InputKind::Text,
        focus: None,
        alloc_bound: text_bound,
        alloc_bound_text: TEXT_BOUND,
        run: Box::new(|bytes| {
            let Ok(text) = std::str::from_utf8(bytes) else {
                return Outcome::Rejected("input/not_utf8".into());
            };
            match crate::ros::params::parse_params_yaml(text, "/bevheight") {
                Ok(map) => match crate::ros::config::NodeConfig::from_params(&map) {
                    Ok(_) => Outcome::Accepted,
                    Err(e) => Outcome::rejected("config", &e),
                },
                Err(e) => Outcome::rejected("params", &e),
            }
        }),
    })
}
