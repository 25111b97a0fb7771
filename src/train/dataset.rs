//! A DAIR-V2X-I folder as training samples: `image/{id}.jpg`, the two calibration JSONs and
//! `label/camera/{id}.json` (boxes in the virtual-LiDAR frame) per frame id.
//!
//! Every frame has its own calibration, so every sample carries its own lift tables
//! ([`PoolIndex`], one per lift of the model: two for BEVHeight++) and 27-value MLP input; the image is preprocessed once with the official
//! test-time ida (§4.5) and kept in memory. With the official intrinsic/extrinsic augmentation
//! (spec §4.6, [`augment`]) the raw image and calibration are kept too, and an augmented
//! sample (warped image, new calibration, its own lift table and MLP input, the same road-frame
//! targets) is built per draw.

use std::path::Path;
use std::sync::Arc;

use burn::tensor::Device;
use image::RgbImage;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};

use super::TrainError;
use super::height_labels::{HeightRule, HeightTargets, height_targets};
use super::preprocess::preprocess;
use super::targets::{GtBox, TargetConfig, TaskTargets, build_targets};
use crate::calib::Calibration;
use crate::calib::formats::dair::{frame_calib_paths as calib_paths, load_pair};
use crate::data::height_map::{HeightMap, height_map_path};
use crate::data::labels::dair::{label_path, nuscenes_class_of_dair, read_dair_labels};
use crate::geometry::Geometry;
use crate::geometry::perturb::{AugmentationWarp, OfficialAugmentation, official_augmentation};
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
    /// The frame's lift tables on the training device, one per lift of the model in the
    /// order of [`ModelConfig::lifts`] (`[depth, height]` for BEVHeight++).
    pub pools: Vec<PoolIndex>,
    /// Targets of every task.
    pub targets: Vec<TaskTargets>,
    /// Ground-truth boxes of trained classes (before range filtering).
    pub boxes: Vec<GtBox>,
    /// The decoded frame, kept when training augments (see [`augment`]).
    pub raw: Option<Arc<RawFrame>>,
    /// Height-bin targets per image-feature cell (see [`height_targets`]), read from
    /// `height/{id}.png` when the height loss is on (augmented draws warp the map with the
    /// image); `None` otherwise.
    pub height_targets: Option<HeightTargets>,
}

impl Sample {
    /// A data error about this sample's frame.
    fn data_error(&self, message: String) -> TrainError {
        TrainError::Data {
            path: Path::new(&self.id).to_path_buf(),
            message,
        }
    }

    /// The kept raw frame, which `purpose` (augmentation, mirroring) rebuilds the sample from.
    fn raw_frame(&self, purpose: &str) -> Result<&RawFrame, TrainError> {
        self.raw.as_deref().ok_or_else(|| {
            self.data_error(format!("{purpose} needs the raw image: load with keep_raw"))
        })
    }
}

/// A frame as read from disk, before preprocessing: what [`augment`] warps.
#[derive(Debug, Clone)]
pub struct RawFrame {
    /// The decoded image.
    pub image: RgbImage,
    /// Its calibration.
    pub calib: Calibration,
    /// Its height map, read when the height loss is on.
    pub heights: Option<HeightMap>,
    /// The rule its height targets follow.
    pub height_rule: HeightRule,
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
        path: label_path(root, id),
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
    load(root, id, cfg, targets, device, false)
}

/// [`load_sample`] that also keeps the decoded image and calibration for [`augment`].
///
/// # Errors
/// As [`load_sample`].
pub fn load_sample_keep_raw(
    root: &Path,
    id: &str,
    cfg: &ModelConfig,
    targets: &TargetConfig,
    device: &Device,
) -> Result<Sample, TrainError> {
    load(root, id, cfg, targets, device, true)
}

/// [`load_sample`], keeping the raw image and calibration when `keep_raw`.
fn load(
    root: &Path,
    id: &str,
    cfg: &ModelConfig,
    targets: &TargetConfig,
    device: &Device,
    keep_raw: bool,
) -> Result<Sample, TrainError> {
    let (img, calib) = read_raw(root, id)?;
    let boxes = read_boxes(root, id)?;
    let task_targets = build_targets(&boxes, targets);
    let heights = match targets.height_loss {
        Some(_) => Some(read_height_map(root, id, &img)?),
        None => None,
    };
    let mut sample = sample_from(
        id,
        &img,
        &calib,
        boxes,
        task_targets,
        heights.as_ref().map(|m| (m, targets.height_rule)),
        cfg,
        device,
    )
    .map_err(|message| TrainError::Data {
        path: calib_paths(root, id).0,
        message,
    })?;
    if keep_raw {
        sample.raw = Some(Arc::new(RawFrame {
            image: img,
            calib,
            heights,
            height_rule: targets.height_rule,
        }));
    }
    Ok(sample)
}

/// Reads `height/{id}.png`, which must have the image's size.
///
/// # Errors
/// [`TrainError::Data`] naming the height map when it is missing, unreadable or of another size.
fn read_height_map(root: &Path, id: &str, img: &RgbImage) -> Result<HeightMap, TrainError> {
    let path = height_map_path(root, id);
    let data_err = |message: String| TrainError::Data {
        path: path.clone(),
        message,
    };
    if !path.exists() {
        return Err(data_err(
            "missing: the height loss needs the height maps `bevheight synth` writes \
             (regenerate the data, or train without --height-loss)"
                .into(),
        ));
    }
    let map = HeightMap::read_png(&path).map_err(data_err)?;
    if (map.width, map.height) != img.dimensions() {
        return Err(data_err(format!(
            "is {}×{}, its image {}×{}: a height map has the image's size",
            map.width,
            map.height,
            img.width(),
            img.height()
        )));
    }
    Ok(map)
}

/// Decodes `image/{id}.jpg` and its calibration pair, with the image size from the image.
///
/// # Errors
/// [`TrainError::Data`] naming the unreadable file.
fn read_raw(root: &Path, id: &str) -> Result<(RgbImage, Calibration), TrainError> {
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
    Ok((img, calib))
}

/// A sample from a decoded image and its calibration (lift table, MLP input, preprocessed
/// image, height labels from `heights`); `raw` is left empty.
///
/// # Errors
/// The geometry error as text (a calibration the preset's grid cannot use).
#[allow(clippy::too_many_arguments)]
fn sample_from(
    id: &str,
    img: &RgbImage,
    calib: &Calibration,
    boxes: Vec<GtBox>,
    targets: Vec<TaskTargets>,
    heights: Option<(&HeightMap, HeightRule)>,
    cfg: &ModelConfig,
    device: &Device,
) -> Result<Sample, String> {
    let geo = Geometry::build(calib, &cfg.geometry_config(), 0).map_err(|e| e.to_string())?;
    let height_targets = heights.map(|(map, rule)| {
        height_targets(
            map,
            &geo.ida,
            cfg.input.downsample_factor,
            &cfg.height_spec().values(),
            cfg.bins.max_m,
            rule,
        )
    });
    Ok(Sample {
        id: id.to_string(),
        image: preprocess(img, &geo.ida, &cfg.input),
        mlp_input: geo.mlp_input,
        pools: geo
            .tables
            .iter()
            .map(|t| PoolIndex::new(t, device))
            .collect(),
        targets,
        boxes,
        raw: None,
        height_targets,
    })
}

/// The official augmentation's draw for one sample (spec §4.6): applied with probability ½;
/// focal ratio `N(1, 0.2)` (clamped to [0.4, 1.6]: the official code has no guard against a
/// ratio ≤ 0), roll `N(0, 2°)`, pitch `N(0, 0.67°)`. `None` means "not augmented this time".
/// The draw depends only on `(seed, step, slot)`.
pub fn augmentation_draw(seed: u64, step: usize, slot: usize) -> Option<OfficialAugmentation> {
    let key = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add((step as u64) << 20)
        .wrapping_add(slot as u64);
    let mut rng = StdRng::seed_from_u64(key);
    if rand::Rng::random::<f64>(&mut rng) >= 0.5 {
        return None;
    }
    let normal = |sd: f64, rng: &mut StdRng| {
        Normal::new(0.0, sd)
            .expect("invariant: positive standard deviation")
            .sample(rng)
    };
    Some(OfficialAugmentation {
        ratio: (1.0 + normal(0.2, &mut rng)).clamp(0.4, 1.6),
        roll_deg: normal(2.0, &mut rng),
        pitch_deg: normal(0.67, &mut rng),
    })
}

/// The sample as the official training augmentation `aug` sees it: the image warped, the
/// intrinsics and extrinsics changed, the lift table and MLP input rebuilt; the road-frame
/// targets are unchanged.
///
/// # Errors
/// When the sample kept no raw image (loaded without augmentation) or the augmented camera
/// cannot be used by the preset's geometry.
pub fn augment(
    sample: &Sample,
    aug: &OfficialAugmentation,
    cfg: &ModelConfig,
    device: &Device,
) -> Result<Sample, TrainError> {
    let raw = sample.raw_frame("augmentation")?;
    let (img, calib) = (&raw.image, &raw.calib);
    let (image, intrinsics, extrinsics) =
        official_augmentation(img, &calib.intrinsics, &calib.extrinsics, aug);
    let heights = raw.heights.as_ref().map(|map| {
        let warp = AugmentationWarp::new(&calib.intrinsics, aug);
        map.resampled(map.width, map.height, |x, y| {
            warp.source(f64::from(x), f64::from(y))
        })
    });
    let calib = Calibration {
        intrinsics,
        extrinsics,
    };
    sample_from(
        &sample.id,
        &image,
        &calib,
        sample.boxes.clone(),
        sample.targets.clone(),
        heights.as_ref().map(|m| (m, raw.height_rule)),
        cfg,
        device,
    )
    .map_err(|m| sample.data_error(format!("augmented camera ({aug:?}): {m}")))
}

/// Whether sample `slot` of step `step` is trained mirrored (`train --flip`): probability ½,
/// drawn from `(seed, step, slot)` independently of [`augmentation_draw`].
pub fn flip_draw(seed: u64, step: usize, slot: usize) -> bool {
    let key = (seed ^ 0xF11F_F11F_F11F_F11F)
        .wrapping_mul(0xD134_2543_DE82_EF95)
        .wrapping_add((step as u64) << 20)
        .wrapping_add(slot as u64);
    rand::Rng::random::<f64>(&mut StdRng::seed_from_u64(key)) < 0.5
}

/// The sample seen in the mirror (`train --flip`): the image flipped left to right with the
/// mirrored calibration ([`crate::geometry::mirror`]), boxes at `(x, −y)` with yaw `−yaw`, the
/// targets rebuilt from them and the height map flipped. An exact new sample of the mirrored
/// road; its raw frame is the mirrored one, so [`augment`] can follow.
///
/// # Errors
/// When the sample kept no raw image or the mirrored camera cannot be used by the preset's
/// geometry.
pub fn mirror_sample(
    sample: &Sample,
    cfg: &ModelConfig,
    targets: &TargetConfig,
    device: &Device,
) -> Result<Sample, TrainError> {
    let raw = sample.raw_frame("mirroring")?;
    let image = crate::geometry::mirror::mirror_image(&raw.image);
    let calib = crate::geometry::mirror::mirror_calibration(&raw.calib);
    let boxes: Vec<GtBox> = sample
        .boxes
        .iter()
        .map(|b| {
            let mut m = b.clone();
            m.bbox[1] = -m.bbox[1];
            m.bbox[6] = -m.bbox[6];
            m.bbox[8] = -m.bbox[8];
            m
        })
        .collect();
    let heights = raw.heights.as_ref().map(|map| {
        let last = f64::from(map.width) - 1.0;
        map.resampled(map.width, map.height, |x, y| {
            (last - f64::from(x), f64::from(y))
        })
    });
    let task_targets = build_targets(&boxes, targets);
    let mut mirrored = sample_from(
        &sample.id,
        &image,
        &calib,
        boxes,
        task_targets,
        heights.as_ref().map(|m| (m, raw.height_rule)),
        cfg,
        device,
    )
    .map_err(|m| sample.data_error(format!("mirrored camera: {m}")))?;
    mirrored.raw = Some(Arc::new(RawFrame {
        image,
        calib,
        heights,
        height_rule: raw.height_rule,
    }));
    Ok(mirrored)
}
