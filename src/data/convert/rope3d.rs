//! Rope3D reader for the bag converter (spec §4.2), one split folder:
//!
//! ```text
//! DIR/image_2/{id}.jpg     (or DIR/training-image_2a … d/, DIR/validation-image_2/)
//! DIR/calib/{id}.txt       P2: 12 numbers (K = P2[:3, :3])
//! DIR/denorm/{id}.txt      a b c d: the ground plane in camera coordinates
//! DIR/label_2/{id}.txt     KITTI lines: type trunc occ alpha x1 y1 x2 y2 h w l x y z ry
//! ```
//!
//! The road frame is derived from the plane as the official `get_cam2lidar`
//! ([`crate::calib::formats::rope3d::extrinsics_from_plane`]). Labels become road-frame boxes
//! as `gen_info_rope3d.get_annos`: the camera-frame bottom centre through camera → road,
//! `z += h/2`, `yaw = π/2 − ry`, dims (l, w, h); with the official `alpha2roty` quirk
//! (`alpha > π` → `alpha −= 2π`, `ry = alpha + atan2(x, z)` wrapped into (−π, π]).

use std::f64::consts::{FRAC_PI_2, PI};
use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use super::{ConvertError, DatasetFrame, GtObject, Result, sort_ids};
use crate::calib::Calibration;
use crate::calib::formats::rope3d::{extrinsics_from_plane, parse_calib, parse_denorm};
use crate::data::labels::kitti::{LabelKind, parse_labels};
use crate::data::sidecar::RawCalib;

fn layout(path: &Path, message: impl Into<String>) -> ConvertError {
    ConvertError::Layout {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Image folders looked in, in order.
const IMAGE_DIRS: [&str; 6] = [
    "image_2",
    "training-image_2a",
    "training-image_2b",
    "training-image_2c",
    "training-image_2d",
    "validation-image_2",
];

/// The frame ids of `root`: the stems of `label_2/*.txt`, sorted.
///
/// # Errors
/// [`ConvertError::Layout`] for a folder without `label_2/` or without any label.
pub fn frame_ids(root: &Path) -> Result<Vec<String>> {
    let dir = root.join("label_2");
    let entries = std::fs::read_dir(&dir).map_err(|_| {
        layout(
            &dir,
            "missing: a Rope3D folder holds label_2/, calib/, denorm/ and image_2/",
        )
    })?;
    let mut ids = Vec::new();
    for e in entries {
        let p = e
            .map_err(|source| ConvertError::Io {
                path: dir.clone(),
                source,
            })?
            .path();
        if p.extension().and_then(|e| e.to_str()) == Some("txt")
            && let Some(s) = p.file_stem().and_then(|s| s.to_str())
        {
            ids.push(s.to_string());
        }
    }
    sort_ids(&mut ids);
    if ids.is_empty() {
        return Err(layout(&dir, "no label_2/*.txt file"));
    }
    Ok(ids)
}

fn image_path(root: &Path, id: &str) -> Result<(PathBuf, String)> {
    for dir in IMAGE_DIRS {
        for ext in ["jpg", "png"] {
            let rel = format!("{dir}/{id}.{ext}");
            if root.join(&rel).is_file() {
                return Ok((root.join(&rel), rel));
            }
        }
    }
    Err(layout(
        &root.join("image_2").join(format!("{id}.jpg")),
        format!("frame {id} has no image in {}", IMAGE_DIRS.join(", ")),
    ))
}

fn wrap_pi(a: f64) -> f64 {
    let mut a = a % (2.0 * PI);
    if a > PI {
        a -= 2.0 * PI;
    }
    if a <= -PI {
        a += 2.0 * PI;
    }
    a
}

/// Reads frame `id` of the Rope3D folder `root`.
///
/// # Errors
/// Missing files, invalid calibration or labels (naming file, line and field).
pub fn read_frame(root: &Path, id: &str) -> Result<DatasetFrame> {
    let (image_path, image_rel) = image_path(root, id)?;
    let (_, width, height) = super::probe_image(&image_path)?;
    let calib_file = root.join("calib").join(format!("{id}.txt"));
    let denorm_file = root.join("denorm").join(format!("{id}.txt"));
    for p in [&calib_file, &denorm_file] {
        if !p.is_file() {
            return Err(layout(p, format!("frame {id} has no calibration file")));
        }
    }
    let mut intrinsics = parse_calib(&calib_file)?;
    intrinsics.width = width;
    intrinsics.height = height;
    let extrinsics = extrinsics_from_plane(&denorm_file, parse_denorm(&denorm_file)?)?;
    let r_cam2road = extrinsics.rotation();
    let t_cam2road = extrinsics.camera_centre();
    let r_road2cam = r_cam2road.transpose();
    let t_road2cam = -(r_road2cam * t_cam2road);
    let raw = RawCalib {
        cam_k: std::array::from_fn(|n| intrinsics.k[(n / 3, n % 3)]),
        rotation: std::array::from_fn(|n| r_road2cam[(n / 3, n % 3)]),
        translation: [t_road2cam.x, t_road2cam.y, t_road2cam.z],
    };
    let label_file = root.join("label_2").join(format!("{id}.txt"));
    let text = std::fs::read_to_string(&label_file).map_err(|source| ConvertError::Io {
        path: label_file.clone(),
        source,
    })?;
    let objects = parse_labels(&text, &label_file, LabelKind::GroundTruth)?
        .into_iter()
        .map(|o| {
            let [x, y, z] = o.location;
            let ry = if o.alpha > PI {
                wrap_pi(o.alpha - 2.0 * PI + x.atan2(z))
            } else {
                o.rotation_y
            };
            let bottom = r_cam2road * Vector3::new(x, y, z) + t_cam2road;
            GtObject {
                type_name: o.name,
                truncated_state: o.truncated,
                occluded_state: o.occluded,
                box_2d: o.bbox,
                centre: [bottom.x, bottom.y, bottom.z + o.height / 2.0],
                size: [o.length, o.width, o.height],
                yaw: FRAC_PI_2 - ry,
            }
        })
        .collect();
    Ok(DatasetFrame {
        id: id.to_string(),
        image_path,
        image_rel,
        calibration: Calibration {
            intrinsics,
            extrinsics,
        },
        distortion: (String::new(), Vec::new()),
        raw,
        objects,
    })
}
