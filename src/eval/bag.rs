//! Evaluation on bags: detections (`vision_msgs/Detection3DArray`, road frame, geometric
//! centres) against a bag made by `bevheight convert` (its `/ground_truth` topic plus the JSON
//! side channel [`crate::data::sidecar`]).
//!
//! Both sides go through the official DAIR-V2X-I conversion of [`super::dair`] with the raw
//! calibration of the side channel, so a bag evaluates exactly like the DAIR folder it was
//! converted from:
//! - ground truth: each `Detection3D` of `/ground_truth` joined by `id` with its side-channel
//!   attributes (type, truncation, occlusion, 2D box) → [`ground_truth_to_kitti`];
//! - detections: one `Detection3DArray` per image, matched to its frame by `header.stamp`
//!   (replay keeps the image stamps), `class_id` a nuScenes class, kept when
//!   `score > threshold` (0.45 in the pipeline) → [`prediction_to_kitti`].
//!
//! The frames evaluated are the frames that have a detection message, as the official
//! evaluator takes the prediction folder's ids; a detection stamp that is no ground-truth
//! frame is an error. For Rope3D bags, truncation is set to 0 as the official `rope2kitti`
//! does. [`evaluate_bags`] uses the DAIR class mapping; [`evaluate_bags_rope3d`] the Rope3D
//! protocol of [`super::rope3d`] (Car / Big Vehicle, with each frame's ground plane taken from
//! its calibration for the AGD similarity).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use nalgebra::{Matrix3, Vector3};

use super::dair::{RoadBox, ground_truth_to_kitti, prediction_to_kitti};
use super::error::{EvalError, Result};
use super::frames::Frame;
use super::kitti::{Class, evaluate};
use super::report::Report;
use crate::bag::BagReader;
use crate::data::labels::LabelError;
use crate::data::labels::dair::{DairCalib, DairLabel};
use crate::data::sidecar::{GroundTruthSidecar, RawCalib};
use crate::msgs::vision_msgs::Detection3DArray;
use crate::wire::{WireBox, from_detection, time_to_ns};

/// Default topic of the detections (what `bevheight replay` writes).
pub const DETECTIONS_TOPIC: &str = "/detections";

/// The boxes of every `Detection3DArray` of `topic`, keyed by header stamp.
///
/// # Errors
/// Bag errors, a topic of another type, a repeated stamp, a malformed detection.
pub fn read_boxes(bag: &Path, topic: &str) -> Result<BTreeMap<i64, Vec<WireBox>>> {
    let reader = BagReader::open(bag)?;
    let mut out = BTreeMap::new();
    for item in reader.read_topic::<Detection3DArray>(topic)? {
        let (_, msg) = item?;
        let stamp_ns = time_to_ns(&msg.header.stamp).map_err(|e| EvalError::BagContent {
            path: bag.to_path_buf(),
            message: format!("{topic}: {e}"),
        })?;
        let boxes = msg
            .detections
            .iter()
            .map(from_detection)
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|source| EvalError::Wire {
                path: bag.to_path_buf(),
                stamp_ns,
                source,
            })?;
        if out.insert(stamp_ns, boxes).is_some() {
            return Err(EvalError::BagContent {
                path: bag.to_path_buf(),
                message: format!(
                    "two {topic} messages carry stamp {stamp_ns} ns; one message per image expected"
                ),
            });
        }
    }
    Ok(out)
}

/// The ground truth of a converted bag: its side channel and its boxes by stamp.
///
/// # Errors
/// A bag without side channel, bag errors.
pub fn read_ground_truth(bag: &Path) -> Result<(GroundTruthSidecar, BTreeMap<i64, Vec<WireBox>>)> {
    let sidecar = GroundTruthSidecar::read(bag)?;
    let boxes = read_boxes(bag, &sidecar.topics.ground_truth)?;
    Ok((sidecar, boxes))
}

/// The raw calibration as the DAIR conversion's type.
pub fn dair_calib(raw: &RawCalib) -> DairCalib {
    DairCalib {
        k: Matrix3::from_row_slice(&raw.cam_k),
        r: Matrix3::from_row_slice(&raw.rotation),
        t: Vector3::from(raw.translation),
    }
}

/// Builds the evaluator's frames from a converted bag's ground truth and detections by stamp.
/// `gt_bag` / `pred_bag` are used in error messages.
///
/// # Errors
/// [`EvalError::BagContent`] for a detection stamp without a ground-truth frame, a
/// ground-truth box without side-channel attributes, no detections at all;
/// [`LabelError::DairField`] for an unknown detection class.
pub fn bag_frames(
    sidecar: &GroundTruthSidecar,
    gt: &BTreeMap<i64, Vec<WireBox>>,
    detections: &BTreeMap<i64, Vec<WireBox>>,
    threshold: f64,
    gt_bag: &Path,
    pred_bag: &Path,
) -> Result<Vec<Frame>> {
    let frames = build_frames(sidecar, gt, detections, threshold, gt_bag, pred_bag, false)?;
    Ok(frames.into_iter().map(|(f, _)| f).collect())
}

/// As [`bag_frames`], with the Rope3D class mapping ([`super::rope3d::coarse_class`] for the
/// ground truth's dataset type, [`super::rope3d::prediction_class`] for the detections;
/// unmapped objects dropped, ground-truth truncation 0) and each frame's ground plane
/// `(a, b, c, d)` in camera coordinates, from its road → camera calibration.
///
/// # Errors
/// As [`bag_frames`].
pub fn rope3d_bag_frames(
    sidecar: &GroundTruthSidecar,
    gt: &BTreeMap<i64, Vec<WireBox>>,
    detections: &BTreeMap<i64, Vec<WireBox>>,
    threshold: f64,
    gt_bag: &Path,
    pred_bag: &Path,
) -> Result<(Vec<Frame>, Vec<[f64; 4]>)> {
    let frames = build_frames(sidecar, gt, detections, threshold, gt_bag, pred_bag, true)?;
    Ok(frames.into_iter().unzip())
}

/// The ground plane of a road → camera calibration in camera coordinates (the road z = 0
/// plane; normal = road +z, so `b < 0` for a camera looking down the road).
pub fn ground_plane(raw: &RawCalib) -> [f64; 4] {
    let r = Matrix3::from_row_slice(&raw.rotation);
    let t = Vector3::from(raw.translation);
    let n = r.column(2).into_owned();
    // Points p_cam = R·p_road + t with p_road.z = 0 satisfy n·p_cam = n·t.
    [n.x, n.y, n.z, -n.dot(&t)]
}

#[allow(clippy::too_many_arguments)]
fn build_frames(
    sidecar: &GroundTruthSidecar,
    gt: &BTreeMap<i64, Vec<WireBox>>,
    detections: &BTreeMap<i64, Vec<WireBox>>,
    threshold: f64,
    gt_bag: &Path,
    pred_bag: &Path,
    rope3d: bool,
) -> Result<Vec<(Frame, [f64; 4])>> {
    if detections.is_empty() {
        return Err(EvalError::BagContent {
            path: pred_bag.to_path_buf(),
            message: "no detection message: nothing to evaluate".into(),
        });
    }
    let zero_truncation = rope3d || sidecar.dataset == "rope3d";
    let mut frames = Vec::with_capacity(detections.len());
    for (&stamp_ns, boxes) in detections {
        let frame = sidecar
            .frame_at(stamp_ns)
            .ok_or_else(|| EvalError::BagContent {
                path: pred_bag.to_path_buf(),
                message: format!(
                    "detections at {stamp_ns} ns match no frame of {} (frames at {}..={} ns); \
                     detections must keep the image stamps",
                    gt_bag.display(),
                    sidecar.frames.first().map_or(0, |f| f.stamp_ns),
                    sidecar.frames.last().map_or(0, |f| f.stamp_ns),
                ),
            })?;
        let calib = dair_calib(&frame.calib);
        let attrs: HashMap<&str, _> = frame.objects.iter().map(|o| (o.id.as_str(), o)).collect();
        let mut gt_objects = Vec::new();
        for b in gt.get(&stamp_ns).map(Vec::as_slice).unwrap_or_default() {
            let a = attrs
                .get(b.id.as_str())
                .ok_or_else(|| EvalError::BagContent {
                    path: gt_bag.to_path_buf(),
                    message: format!(
                        "ground-truth box {:?} at {stamp_ns} ns has no entry in the side channel",
                        b.id
                    ),
                })?;
            let label = DairLabel {
                type_name: a.type_name.clone(),
                truncated_state: if zero_truncation {
                    0.0
                } else {
                    a.truncated_state
                },
                occluded_state: a.occluded_state,
                bbox: a.box_2d,
                l: b.size[0],
                w: b.size[1],
                h: b.size[2],
                centre: b.centre,
                rotation: b.yaw,
            };
            let Some(mut object) = ground_truth_to_kitti(&label, &calib) else {
                continue;
            };
            if rope3d {
                let Some(name) = super::rope3d::coarse_class(&a.type_name) else {
                    continue;
                };
                object.name = name.to_string();
            }
            gt_objects.push(object);
        }
        let mut pred = Vec::with_capacity(boxes.len());
        for (index, b) in boxes.iter().enumerate() {
            let rb = RoadBox::from_geometric_centre(
                &b.class, b.centre, b.size[0], b.size[1], b.size[2], b.yaw, b.score,
            );
            let converted = prediction_to_kitti(&rb, &calib, threshold).map_err(|message| {
                LabelError::DairField {
                    path: pred_bag.to_path_buf(),
                    object: Some(index),
                    field: format!("{stamp_ns}.class_id"),
                    message,
                }
            })?;
            let Some(mut object) = converted else {
                continue;
            };
            if rope3d {
                let Some(name) = super::rope3d::prediction_class(&b.class) else {
                    continue;
                };
                object.name = name.to_string();
            }
            pred.push(object);
        }
        frames.push((
            Frame {
                id: frame.id.clone(),
                gt: gt_objects,
                pred,
            },
            ground_plane(&frame.calib),
        ));
    }
    let missing = sidecar.frames.len().saturating_sub(frames.len());
    if missing > 0 {
        tracing::warn!(
            missing,
            "{} ground-truth frames have no detection message and are not evaluated",
            missing
        );
    }
    Ok(frames)
}

/// Evaluates the detections on `topic` of `pred_bag` against the converted bag `gt_bag`.
///
/// # Errors
/// As [`read_ground_truth`], [`read_boxes`] and [`bag_frames`].
pub fn evaluate_bags(
    gt_bag: &Path,
    pred_bag: &Path,
    topic: &str,
    classes: &[Class],
    threshold: f64,
) -> Result<Report> {
    if classes.is_empty() {
        return Err(EvalError::NoClasses);
    }
    let (sidecar, gt) = read_ground_truth(gt_bag)?;
    let detections = read_boxes(pred_bag, topic)?;
    let frames = bag_frames(&sidecar, &gt, &detections, threshold, gt_bag, pred_bag)?;
    Ok(Report::new(evaluate(&frames, classes)))
}

/// Evaluates the detections on `topic` of `pred_bag` against `gt_bag` with the Rope3D
/// protocol ([`super::rope3d`]).
///
/// # Errors
/// As [`read_ground_truth`], [`read_boxes`] and [`bag_frames`].
pub fn evaluate_bags_rope3d(
    gt_bag: &Path,
    pred_bag: &Path,
    topic: &str,
    threshold: f64,
) -> Result<super::rope3d::Rope3dReport> {
    let (sidecar, gt) = read_ground_truth(gt_bag)?;
    let detections = read_boxes(pred_bag, topic)?;
    let (frames, planes) =
        rope3d_bag_frames(&sidecar, &gt, &detections, threshold, gt_bag, pred_bag)?;
    Ok(super::rope3d::evaluate_rope3d(
        &frames,
        Some(&planes),
        super::rope3d::PlaneSource::PerFrame(format!(
            "per frame, from the calibration in {}",
            gt_bag.display()
        )),
    ))
}

/// The robustness table: 3D and BEV AP|R40 at the loose overlaps (the paper's DAIR numbers)
/// per class and difficulty, one column per run, each followed by its change from the
/// first run (the clean reference).
pub fn side_by_side(runs: &[(String, Report)]) -> String {
    use super::kitti::{Metric, Overlap};
    use super::report::{ApKind, Sampling};
    use std::fmt::Write as _;
    let mut out = String::from("AP|R40, loose IoU: runs side by side (Δ = change from run 1)\n");
    for (i, (label, _)) in runs.iter().enumerate() {
        let _ = writeln!(out, "  run {}: {label}", i + 1);
    }
    let _ = write!(out, "{:<26}", "metric");
    for i in 0..runs.len() {
        let _ = write!(out, " {:>8}", format!("run {}", i + 1));
        if i > 0 {
            let _ = write!(out, " {:>7}", "Δ");
        }
    }
    out.push('\n');
    let Some((_, first)) = runs.first() else {
        return out;
    };
    const DIFFICULTY: [&str; 3] = ["easy", "moderate", "hard"];
    for metric in [Metric::Box3d, Metric::Bev] {
        for (c, class) in first.evaluation.classes.iter().enumerate() {
            for (d, dname) in DIFFICULTY.iter().enumerate() {
                let name = format!("{} {} {}", metric.key(), class.name(), dname);
                let _ = write!(out, "{name:<26}");
                let ap = |r: &Report| {
                    r.ap(Sampling::R40, ApKind::Metric(metric), c, d, Overlap::Loose)
                        .unwrap_or(f64::NAN)
                };
                let base = ap(first);
                for (i, (_, r)) in runs.iter().enumerate() {
                    let v = ap(r);
                    let _ = write!(out, " {v:>8.2}");
                    if i > 0 {
                        let _ = write!(out, " {:>+7.2}", v - base);
                    }
                }
                out.push('\n');
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ground_plane_of_a_level_camera() {
        // Camera 6 m above the road origin looking along road +x: cam x = −road y,
        // cam y = −road z, cam z = road x; t = −R·(0, 0, 6) = (0, 6, 0).
        let raw = RawCalib {
            cam_k: [1000.0, 0.0, 960.0, 0.0, 1000.0, 540.0, 0.0, 0.0, 1.0],
            rotation: [0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0],
            translation: [0.0, 6.0, 0.0],
        };
        // The ground is y = 6 in the camera: 0·x − y + 0·z + 6 = 0.
        assert_eq!(ground_plane(&raw), [0.0, -1.0, 0.0, 6.0]);
    }
}
