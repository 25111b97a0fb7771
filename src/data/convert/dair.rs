//! DAIR-V2X-I (`single-infrastructure-side`) reader for the bag converter (spec §4.1):
//!
//! ```text
//! DIR/image/{id}.jpg
//! DIR/calib/camera_intrinsic/{id}.json        cam_K (9), cam_D
//! DIR/calib/virtuallidar_to_camera/{id}.json  rotation (3×3), translation (3×1)
//! DIR/label/camera/{id}.json                  the labels the official evaluator uses
//! DIR/label/virtuallidar/{id}.json            fallback when label/camera/ is absent
//! DIR/data_info.json                          optional: the frame list (`image_path`)
//! DIR/single-infrastructure-split-data.json   optional: train / val / test ids (--split)
//! ```
//!
//! Frames are the `image_path`s of `data_info.json` when it exists, else every
//! `image/*.jpg|png`; sorted by id. The road frame is the virtual-LiDAR frame.

use std::path::{Path, PathBuf};

use nalgebra::Matrix3;

use super::{ConvertError, DatasetFrame, GtObject, Result, sort_ids};
use crate::calib::Calibration;
use crate::calib::formats::dair::{frame_calib_paths, load_pair};
use crate::data::labels::dair::{DairCalib, parse_dair_labels};
use crate::data::sidecar::RawCalib;

/// Which label folder to read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum LabelSource {
    /// `label/camera/` if it exists, else `label/virtuallidar/`.
    #[default]
    Auto,
    /// `label/camera/` (what the official evaluator uses).
    Camera,
    /// `label/virtuallidar/`.
    Virtuallidar,
}

/// The file name of the official split file.
pub const SPLIT_FILE: &str = "single-infrastructure-split-data.json";

fn layout(path: &Path, message: impl Into<String>) -> ConvertError {
    ConvertError::Layout {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

fn read_json(path: &Path) -> Result<serde_json::Value> {
    let text = std::fs::read_to_string(path).map_err(|source| ConvertError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| layout(path, format!("invalid JSON: {e}")))
}

/// The frame ids of `root`, sorted; restricted to the ids of `split` (`train`, `val`, `test`)
/// of `split_file` (default `root/single-infrastructure-split-data.json`) when given.
///
/// # Errors
/// [`ConvertError::Layout`] for a folder without `image/`, a malformed `data_info.json` or
/// split file, or an empty result.
pub fn frame_ids(
    root: &Path,
    split: Option<&str>,
    split_file: Option<&Path>,
) -> Result<Vec<String>> {
    if !root.is_dir() {
        return Err(layout(root, "not a folder (expected a DAIR-V2X-I root)"));
    }
    let info = root.join("data_info.json");
    let mut ids: Vec<String> = if info.is_file() {
        let doc = read_json(&info)?;
        let items = doc
            .as_array()
            .ok_or_else(|| layout(&info, "expected a list of frame entries"))?;
        items
            .iter()
            .enumerate()
            .map(|(i, e)| {
                let p = e
                    .get("image_path")
                    .and_then(|v| v.as_str())
                    .ok_or_else(|| {
                        layout(
                            &info,
                            format!("entry {i}: field `image_path` missing or not text"),
                        )
                    })?;
                Path::new(p)
                    .file_stem()
                    .and_then(|s| s.to_str())
                    .map(str::to_string)
                    .ok_or_else(|| {
                        layout(
                            &info,
                            format!("entry {i}: `image_path` {p:?} has no file name"),
                        )
                    })
            })
            .collect::<Result<_>>()?
    } else {
        let dir = root.join("image");
        let entries = std::fs::read_dir(&dir).map_err(|_| {
            layout(
                &dir,
                "missing: a DAIR-V2X-I root holds image/, calib/ and label/ (or data_info.json)",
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
            let ext = p.extension().and_then(|e| e.to_str()).unwrap_or("");
            if matches!(ext.to_ascii_lowercase().as_str(), "jpg" | "jpeg" | "png")
                && let Some(stem) = p.file_stem().and_then(|s| s.to_str())
            {
                ids.push(stem.to_string());
            }
        }
        ids
    };
    if let Some(split) = split {
        let file = split_file
            .map(Path::to_path_buf)
            .unwrap_or_else(|| root.join(SPLIT_FILE));
        let doc = read_json(&file)?;
        let list = doc.get(split).and_then(|v| v.as_array()).ok_or_else(|| {
            layout(
                &file,
                format!("no list `{split}` (the split file has keys train, val, test)"),
            )
        })?;
        let keep: std::collections::HashSet<String> = list
            .iter()
            .filter_map(|v| {
                v.as_str()
                    .map(str::to_string)
                    .or_else(|| v.as_u64().map(|n| format!("{n:06}")))
            })
            .collect();
        let before = ids.len();
        ids.retain(|id| keep.contains(id));
        if ids.is_empty() {
            return Err(layout(
                &file,
                format!(
                    "split `{split}` keeps none of the {before} frames of {}",
                    root.display()
                ),
            ));
        }
    }
    sort_ids(&mut ids);
    ids.dedup();
    if ids.is_empty() {
        return Err(layout(
            root,
            "no frame found (image/*.jpg, data_info.json, --split)",
        ));
    }
    Ok(ids)
}

fn image_path(root: &Path, id: &str) -> Result<(PathBuf, String)> {
    for ext in ["jpg", "jpeg", "png"] {
        let rel = format!("image/{id}.{ext}");
        let p = root.join(&rel);
        if p.is_file() {
            return Ok((p, rel));
        }
    }
    Err(layout(
        &root.join("image").join(format!("{id}.jpg")),
        format!("frame {id} has no image (image/{id}.jpg or .png)"),
    ))
}

fn label_file(root: &Path, id: &str, source: LabelSource) -> Result<PathBuf> {
    let camera = root.join("label/camera").join(format!("{id}.json"));
    let lidar = root.join("label/virtuallidar").join(format!("{id}.json"));
    let p = match source {
        LabelSource::Camera => camera,
        LabelSource::Virtuallidar => lidar,
        LabelSource::Auto if root.join("label/camera").is_dir() => camera,
        LabelSource::Auto => lidar,
    };
    if p.is_file() {
        Ok(p)
    } else {
        Err(layout(&p, format!("frame {id} has no label file")))
    }
}

/// Reads frame `id` of the DAIR-V2X-I root `root`.
///
/// # Errors
/// Missing files ([`ConvertError::Layout`]), invalid calibration ([`ConvertError::Calib`]),
/// invalid labels ([`ConvertError::Label`], naming file, object and field), unreadable image.
pub fn read_frame(root: &Path, id: &str, labels: LabelSource) -> Result<DatasetFrame> {
    let (image_path, image_rel) = image_path(root, id)?;
    let (_, width, height) = super::probe_image(&image_path)?;
    let (intr, extr) = frame_calib_paths(root, id);
    for p in [&intr, &extr] {
        if !p.is_file() {
            return Err(layout(p, format!("frame {id} has no calibration file")));
        }
    }
    let file = load_pair(&intr, &extr)?;
    let mut intrinsics = file.intrinsics;
    intrinsics.width = width;
    intrinsics.height = height;
    let extrinsics = file
        .extrinsics
        .ok_or_else(|| layout(&extr, "no extrinsics"))?;
    let distortion = (
        if intrinsics.distortion.coefficients.is_empty() {
            String::new()
        } else {
            "plumb_bob".to_string()
        },
        intrinsics.distortion.coefficients.clone(),
    );
    let raw = DairCalib::load(root, id)?;
    let row = |m: &Matrix3<f64>| -> [f64; 9] { std::array::from_fn(|n| m[(n / 3, n % 3)]) };
    let raw = RawCalib {
        cam_k: row(&raw.k),
        rotation: row(&raw.r),
        translation: [raw.t.x, raw.t.y, raw.t.z],
    };
    let label_path = label_file(root, id, labels)?;
    let text = std::fs::read_to_string(&label_path).map_err(|source| ConvertError::Io {
        path: label_path.clone(),
        source,
    })?;
    let objects = parse_dair_labels(&text, &label_path)?
        .into_iter()
        .map(|l| GtObject {
            type_name: l.type_name,
            truncated_state: l.truncated_state,
            occluded_state: l.occluded_state,
            box_2d: l.bbox,
            centre: l.centre,
            size: [l.l, l.w, l.h],
            yaw: l.rotation,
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
        distortion,
        raw,
        objects,
    })
}
