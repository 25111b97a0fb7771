//! A DAIR-V2X-I folder as training samples: `image/{id}.jpg`, the two calibration JSONs and
//! `label/camera/{id}.json` (boxes in the virtual-LiDAR frame) per frame id.
//!
//! Every frame has its own calibration, so every sample carries its own lift table
//! ([`PoolIndex`]) and 27-value MLP input; the image is preprocessed once with the official
//! test-time ida (§4.5) and kept in memory.

use std::path::Path;

use burn::tensor::Device;

use super::TrainError;
use super::preprocess::preprocess;
use super::targets::{GtBox, TargetConfig, TaskTargets, build_targets};
use crate::calib::formats::dair::{frame_calib_paths as calib_paths, load_pair};
use crate::eval::dair::{nuscenes_class_of_dair, read_dair_labels};
use crate::geometry::Geometry;
use crate::model::{ModelConfig, PoolIndex};

/// Which frames of the folder to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Split {
    /// `train` of `single-infrastructure-split-data.json`.
    Train,
    /// `val` of the split file.
    Val,
    /// Every frame with a camera label file, ignoring the split file.
    All,
}

/// One preprocessed training frame.
#[derive(Debug, Clone)]
pub struct Sample {
    /// Frame id (`000123`).
    pub id: String,
    /// Network input, CHW `3 × H × W`, normalised.
    pub image: Vec<f32>,
    /// The raw camera-aware MLP input.
    pub mlp_input: [f32; 27],
    /// The frame's lift table on the training device.
    pub pool: PoolIndex,
    /// Targets of every task.
    pub targets: Vec<TaskTargets>,
    /// Ground-truth boxes of trained classes (before range filtering).
    pub boxes: Vec<GtBox>,
}

const SPLIT_FILE: &str = "single-infrastructure-split-data.json";

/// The frame ids of `split` under `root`, sorted. Without a split file, `train` means every
/// labelled frame and `val` is an error.
///
/// # Errors
/// [`TrainError::Data`] when the folder has no labels, the split file does not parse or the
/// split is empty.
pub fn list_ids(root: &Path, split: Split) -> Result<Vec<String>, TrainError> {
    let split_path = root.join(SPLIT_FILE);
    let from_split = |key: &str| -> Result<Vec<String>, TrainError> {
        let text = std::fs::read_to_string(&split_path).map_err(|e| TrainError::Data {
            path: split_path.clone(),
            message: format!("{e}: a `{key}` split needs the split file (or use --split all)"),
        })?;
        let doc: serde_json::Value = serde_json::from_str(&text).map_err(|e| TrainError::Data {
            path: split_path.clone(),
            message: e.to_string(),
        })?;
        let ids = doc[key].as_array().ok_or_else(|| TrainError::Data {
            path: split_path.clone(),
            message: format!("field `{key}` must be a list of frame ids"),
        })?;
        let mut ids: Vec<String> = ids
            .iter()
            .map(|v| match v {
                serde_json::Value::String(s) => s.clone(),
                other => other.to_string(),
            })
            .collect();
        ids.sort();
        Ok(ids)
    };
    let ids = match split {
        Split::Train if split_path.exists() => from_split("train")?,
        Split::Val => from_split("val")?,
        Split::Train | Split::All => {
            let dir = root.join("label").join("camera");
            let entries = std::fs::read_dir(&dir).map_err(|e| TrainError::Data {
                path: dir.clone(),
                message: format!("{e}: expected a DAIR-V2X-I folder with label/camera/*.json"),
            })?;
            let mut ids: Vec<String> = entries
                .filter_map(|e| e.ok())
                .filter_map(|e| {
                    let p = e.path();
                    (p.extension()? == "json").then(|| p.file_stem()?.to_str().map(String::from))?
                })
                .collect();
            ids.sort();
            ids
        }
    };
    if ids.is_empty() {
        return Err(TrainError::Data {
            path: root.to_path_buf(),
            message: format!("the {split:?} split has no frames"),
        });
    }
    Ok(ids)
}

/// The trained ground-truth boxes of a frame: DAIR types mapped to the nuScenes classes
/// (`gen_info_dair.name2nuscenceclass`); types without a class (Trafficcone, …) are dropped.
///
/// # Errors
/// [`TrainError::Data`] when the label file is missing or malformed.
pub fn read_boxes(root: &Path, id: &str) -> Result<Vec<GtBox>, TrainError> {
    let labels = read_dair_labels(root, id).map_err(|e| TrainError::Data {
        path: crate::eval::dair::label_path(root, id),
        message: e.to_string(),
    })?;
    Ok(labels
        .iter()
        .filter_map(|l| {
            let class = nuscenes_class_of_dair(&l.type_name)?;
            Some(GtBox::new(class, l.centre, l.l, l.w, l.h, l.rotation))
        })
        .collect())
}

/// Loads and preprocesses one frame.
///
/// # Errors
/// [`TrainError::Data`] naming the file that is missing or malformed.
pub fn load_sample(
    root: &Path,
    id: &str,
    cfg: &ModelConfig,
    targets: &TargetConfig,
    device: &Device,
) -> Result<Sample, TrainError> {
    let img_path = root.join("image").join(format!("{id}.jpg"));
    let img = image::open(&img_path)
        .map_err(|e| TrainError::Data {
            path: img_path.clone(),
            message: e.to_string(),
        })?
        .to_rgb8();
    let (intr, extr) = calib_paths(root, id);
    let mut calib = load_pair(&intr, &extr)
        .and_then(|f| f.complete(&intr))
        .map_err(|e| TrainError::Data {
            path: intr.clone(),
            message: e.to_string(),
        })?;
    // DAIR intrinsic JSONs carry no size (1920×1080 is assumed); the image is the truth.
    (calib.intrinsics.width, calib.intrinsics.height) = img.dimensions();
    let geo = Geometry::build(&calib, &cfg.geometry_config(), 0).map_err(|e| TrainError::Data {
        path: intr.clone(),
        message: e.to_string(),
    })?;
    let boxes = read_boxes(root, id)?;
    Ok(Sample {
        id: id.to_string(),
        image: preprocess(&img, &geo.ida, &cfg.input),
        mlp_input: geo.mlp_input,
        pool: PoolIndex::new(&geo.tables[0], device),
        targets: build_targets(&boxes, targets),
        boxes,
    })
}
