//! A [`Detector`] over a DAIR-V2X-I folder instead of a bag (a real one, or `bevheight synth`
//! output): every frame of the chosen ids is read, optionally perturbed (the robustness
//! protocol: image warped by `K·R·K⁻¹`, extrinsics rotated by the same `R`) and detected; the
//! boxes are scored by [`crate::eval::dair::score_folder`] exactly as `eval dair` scores a
//! prediction file.
//!
//! This is the bag-free path used by `bevheight eval model` and `bevheight demo`; the bag path
//! (`convert` → `replay` → `eval bag`) gives the same numbers through rosbag2 files.

use std::collections::BTreeMap;
use std::path::Path;

use super::PerturbSpec;
use crate::calib::Calibration;
use crate::calib::formats::dair::{frame_calib_paths, load_pair};
use crate::detector::{Box3d, Detector};
use crate::eval::RoadBox;
use crate::frame::Frame;
use crate::geometry::perturb::perturb_view;

/// One frame of a DAIR-V2X-I folder, ready for the detector.
#[derive(Debug, Clone)]
pub struct FolderFrame {
    /// Frame id (`000123`).
    pub id: String,
    /// The camera image.
    pub frame: Frame,
    /// Its calibration, with the image size taken from the image (DAIR intrinsic JSONs carry
    /// none).
    pub calibration: Calibration,
}

/// Reads frame `id` of the folder `root`: `image/{id}.jpg` and its calibration pair.
///
/// # Errors
/// A message naming the file that is missing or malformed.
pub fn read_frame(root: &Path, id: &str) -> anyhow::Result<FolderFrame> {
    let path = root.join("image").join(format!("{id}.jpg"));
    let image = image::open(&path)
        .map_err(|e| anyhow::anyhow!("reading image {}: {e}", path.display()))?
        .to_rgb8();
    let (intr, extr) = frame_calib_paths(root, id);
    let mut calibration = load_pair(&intr, &extr)
        .and_then(|f| f.complete(&intr))
        .map_err(|e| anyhow::anyhow!("calibration of frame {id}: {e}"))?;
    (calibration.intrinsics.width, calibration.intrinsics.height) = image.dimensions();
    Ok(FolderFrame {
        id: id.to_string(),
        frame: Frame {
            stamp_ns: 0,
            frame_id: id.to_string(),
            image,
        },
        calibration,
    })
}

/// Applies the robustness perturbation of frame number `index` (clean specs return the frame
/// unchanged).
pub fn perturb_frame(frame: FolderFrame, spec: &PerturbSpec, index: u64) -> FolderFrame {
    if spec.is_clean() {
        return frame;
    }
    let p = spec.for_frame(index);
    let (image, extrinsics) = perturb_view(
        &frame.frame.image,
        &frame.calibration.intrinsics,
        &frame.calibration.extrinsics,
        &p,
    );
    FolderFrame {
        frame: Frame {
            image,
            ..frame.frame
        },
        calibration: Calibration {
            intrinsics: frame.calibration.intrinsics,
            extrinsics,
        },
        ..frame
    }
}

/// A detector box as the evaluator's road-frame box (bottom-centre `z`).
pub fn road_box(b: &Box3d) -> RoadBox {
    RoadBox::from_geometric_centre(
        &b.class,
        b.centre,
        b.size[0],
        b.size[1],
        b.size[2],
        b.yaw,
        f64::from(b.score),
    )
}

/// Detects every frame of `ids` under `root` with perturbation `spec` (frame `i` of `ids`
/// gets the spec's draw `i`); `on_frame` is called after each frame (progress bars).
///
/// # Errors
/// The first frame that cannot be read or detected, named.
pub fn detect_folder(
    detector: &Detector,
    root: &Path,
    ids: &[String],
    spec: &PerturbSpec,
    mut on_frame: impl FnMut(&str),
) -> anyhow::Result<BTreeMap<String, Vec<RoadBox>>> {
    let mut out = BTreeMap::new();
    for (index, id) in ids.iter().enumerate() {
        let frame = perturb_frame(read_frame(root, id)?, spec, index as u64);
        let geometry = detector
            .geometry(&frame.calibration, index as u64 + 1)
            .map_err(|e| anyhow::anyhow!("geometry of frame {id}: {e}"))?;
        let detections = detector
            .detect(&frame.frame, &geometry)
            .map_err(|e| anyhow::anyhow!("detecting frame {id}: {e}"))?;
        out.insert(id.clone(), detections.boxes.iter().map(road_box).collect());
        on_frame(id);
    }
    Ok(out)
}
