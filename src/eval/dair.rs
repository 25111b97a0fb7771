//! DAIR-V2X-I folders evaluated directly: DAIR camera labels and road-frame detections are
//! converted to KITTI objects exactly as the official BEVHeight pipeline does, then fed to
//! [`evaluate`](super::evaluate).
//!
//! Ground truth (`scripts/data_converter/dair2kitti.py`: `label_lidarcoord_to_cameracoord`,
//! `label_json2kitti`, `rewrite_txt`, `label_filter`), per object of `label/camera/{id}.json`:
//! - `3d_location` is the box **centre** in virtual-LiDAR coordinates; the KITTI location is
//!   the bottom centre `(x, y, z − h/2)` mapped with `virtuallidar_to_camera` (p = R·p + t);
//! - dims `h w l` as given; `rotation_y = −π/2 − rotation`;
//! - `alpha` is recomputed from the corners ([`observation_angle`]); the annotated `alpha`
//!   is not used (the official converter overwrites it);
//! - the 2D box is the annotated `2d_box`;
//! - type: Python `str.title()`, then Truck/Van/Bus → Car and
//!   Tricyclist/Motorcyclist/Barrowlist → Cyclist (substring replacement, as `rewrite_txt`);
//!   other types (Trafficcone, …) are kept under their name, which the evaluator ignores;
//! - objects with `w ≤ 0` are dropped.
//!
//! Predictions (`evaluators/result2kitti.py`), per [`RoadBox`]:
//! - only `score > threshold` ([`DEFAULT_SCORE_THRESHOLD`] = 0.45) and classes car, van,
//!   truck, bus → Car; pedestrian → Pedestrian; bicycle, trailer, motorcycle → Cyclist;
//!   construction_vehicle, barrier and traffic_cone are dropped (see [`prediction_class`]);
//! - location = bottom centre mapped to the camera; `rotation_y = π/2 − yaw`;
//! - `alpha` from the corners, the 2D box from the 8 projected corners clipped to
//!   `[0, 1920] × [0, 1080]`;
//! - every number rounded to 4 decimals, as the official text file holds them;
//!   truncation and occlusion 0.
//!
//! **The π offset.** For the same box, the prediction's `rotation_y` is the ground truth's
//! plus π. 3D and BEV IoU do not see it (boxes are point-symmetric), and neither does AOS:
//! the evaluator's orientation similarity uses `alpha`, and both sides compute `alpha` from
//! the same corners. A detection whose heading is flipped (yaw + π) therefore has the *same*
//! `rotation_y` as its ground truth but an `alpha` off by π, and scores AOS 0 while its
//! 3D AP is unchanged.
//!
//! Departures from the official code (input it would crash on or silently accept):
//! - a detection class outside the 10 nuScenes classes (and `van`) is an error, not dropped;
//! - missing or non-numeric label fields are errors naming the file, object and field
//!   (numbers written as strings, as some DAIR files do, are accepted like Python `float`);
//! - prediction frame ids may be `123`, `000123` or a path such as `image/000123.jpg`, and
//!   are written as six digits.

use std::collections::BTreeMap;
use std::f64::consts::{FRAC_PI_2, PI};
use std::path::Path;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::error::{EvalError, Result};
use super::frames::Frame;
use super::kitti::{Class, evaluate};
use super::report::Report;
use crate::calib::formats::dair::DAIR_IMAGE_SIZE;
use crate::data::labels::LabelError;
use crate::data::labels::dair::{
    DairCalib, DairLabel, NUSCENES_CLASSES, label_path, nuscenes_class_of_dair, read_dair_labels,
};
use crate::data::labels::kitti::KittiObject;

/// Detections must score strictly more than this (`result2kitti`: `score > 0.45`).
pub const DEFAULT_SCORE_THRESHOLD: f64 = 0.45;

/// One detection in the road (virtual-LiDAR) frame: x forward, y left, z up.
///
/// The position is the **bottom centre** (the centre of the footprint on the box's lowest
/// face), which is what the BEVHeight head outputs after `z − h/2` and what `result2kitti`
/// reads; use [`RoadBox::from_geometric_centre`] for a box given by its centre.
///
/// Dims are the true ones: `l` along the heading, `w` across, `h` up. (The network's raw
/// `dim` is `(w, l, h)`; undo that swap before building a `RoadBox`.)
///
/// JSON form (one element of the lists in the prediction file, see [`read_predictions`]):
/// `{"class": "car", "x": 40.1, "y": -3.2, "z": 0.0, "l": 4.4, "w": 1.8, "h": 1.5,
///   "yaw": 0.3, "score": 0.87}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoadBox {
    /// nuScenes class name (one of [`NUSCENES_CLASSES`], or `van`).
    pub class: String,
    /// Bottom-centre x in metres.
    pub x: f64,
    /// Bottom-centre y in metres.
    pub y: f64,
    /// Bottom-centre z in metres.
    pub z: f64,
    /// Length (along the heading) in metres.
    pub l: f64,
    /// Width in metres.
    pub w: f64,
    /// Height in metres.
    pub h: f64,
    /// Heading about +z in radians; 0 points the length along +x, counter-clockwise.
    pub yaw: f64,
    /// Detection score.
    pub score: f64,
}

impl RoadBox {
    /// A box given by its geometric centre (`z` at half height), as DAIR labels are.
    #[allow(clippy::too_many_arguments)]
    pub fn from_geometric_centre(
        class: &str,
        centre: [f64; 3],
        l: f64,
        w: f64,
        h: f64,
        yaw: f64,
        score: f64,
    ) -> Self {
        Self {
            class: class.to_string(),
            x: centre[0],
            y: centre[1],
            z: centre[2] - h / 2.0,
            l,
            w,
            h,
            yaw,
            score,
        }
    }

    /// The geometric centre.
    pub fn centre(&self) -> [f64; 3] {
        [self.x, self.y, self.z + self.h / 2.0]
    }
}

/// Python's `str.title()`: the first letter of every run of letters upper case, the rest
/// lower case.
fn python_title(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut prev_cased = false;
    for c in s.chars() {
        if c.is_alphabetic() {
            if prev_cased {
                out.extend(c.to_lowercase());
            } else {
                out.extend(c.to_uppercase());
            }
            prev_cased = true;
        } else {
            out.push(c);
            prev_cased = false;
        }
    }
    out
}

/// The KITTI class name the official converter writes for a DAIR `type`.
pub fn ground_truth_class(dair_type: &str) -> String {
    let mut name = python_title(dair_type);
    for (from, to) in [
        ("Truck", "Car"),
        ("Van", "Car"),
        ("Bus", "Car"),
        ("Tricyclist", "Cyclist"),
        ("Motorcyclist", "Cyclist"),
        ("Barrowlist", "Cyclist"),
    ] {
        if name.contains(from) {
            name = name.replace(from, to);
        }
    }
    name
}

/// The KITTI class of a detection (`category_map_dair`): `Ok(None)` for the dropped classes
/// (construction_vehicle, barrier, traffic_cone), an error for a name outside
/// [`NUSCENES_CLASSES`] and `van`.
pub fn prediction_class(name: &str) -> std::result::Result<Option<&'static str>, String> {
    Ok(match name {
        "car" | "van" | "truck" | "bus" => Some("Car"),
        "pedestrian" => Some("Pedestrian"),
        "bicycle" | "trailer" | "motorcycle" => Some("Cyclist"),
        "construction_vehicle" | "barrier" | "traffic_cone" => None,
        other => {
            return Err(format!(
                "unknown detection class {other:?} (expected one of {})",
                NUSCENES_CLASSES.join(", ")
            ));
        }
    })
}

/// The 8 corners (road frame) of a box with length `len_x` along its local x, width
/// `len_y`, height `h`, heading `yaw`, bottom centre `bottom` (official corner order).
fn corners(len_x: f64, len_y: f64, h: f64, yaw: f64, bottom: [f64; 3]) -> [Vector3<f64>; 8] {
    let (s, c) = yaw.sin_cos();
    let xs = [1.0, 1.0, -1.0, -1.0, 1.0, 1.0, -1.0, -1.0];
    let ys = [1.0, -1.0, -1.0, 1.0, 1.0, -1.0, -1.0, 1.0];
    std::array::from_fn(|i| {
        let (px, py) = (xs[i] * len_x / 2.0, ys[i] * len_y / 2.0);
        let pz = if i < 4 { 0.0 } else { h };
        Vector3::new(
            c * px - s * py + bottom[0],
            s * px + c * py + bottom[1],
            pz + bottom[2],
        )
    })
}

/// The official `normalize_angle`: `atan(tan a)`, plus π where `cos a < 0`
/// (the result lies in (−π/2, 3π/2)).
fn normalize_angle(angle: f64) -> f64 {
    let a = angle.tan().atan();
    if angle.cos() < 0.0 { a + PI } else { a }
}

/// KITTI `alpha` of a box, as `get_camera_3d_8points`: the camera-frame heading
/// `atan2(−dz, dx)` of corner 0 minus corner 3, minus `atan2(x_c, z_c)` of the bottom
/// centre, wrapped into (−π, π] and folded by `normalize_angle`.
///
/// `len_x` is the size the official code puts along local x: the true length for ground
/// truth, but the true *width* for predictions (its `obj_size` naming shuffle). Only its
/// sign matters, except at 0.
pub fn observation_angle(len_x: f64, yaw: f64, bottom: [f64; 3], calib: &DairCalib) -> f64 {
    let cs = corners(len_x, 0.0, 0.0, yaw, bottom);
    let c0 = calib.to_camera(&cs[0]);
    let c3 = calib.to_camera(&cs[3]);
    let (dx, dz) = (c0.x - c3.x, c0.z - c3.z);
    let heading = (-dz).atan2(dx);
    let centre = calib.to_camera(&Vector3::from(bottom));
    let mut alpha = heading - centre.x.atan2(centre.z);
    if alpha > PI {
        alpha -= 2.0 * PI;
    }
    if alpha <= -PI {
        alpha += 2.0 * PI;
    }
    normalize_angle(alpha)
}

/// The 2D box of a road-frame box: its 8 corners projected with K, then clipped to the
/// DAIR image (`bbbox2bbox`; no check for corners behind the camera, as officially).
pub fn projected_bbox(b: &RoadBox, calib: &DairCalib) -> [f64; 4] {
    let (w, h) = (f64::from(DAIR_IMAGE_SIZE.0), f64::from(DAIR_IMAGE_SIZE.1));
    let mut bb = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for p in corners(b.l, b.w, b.h, b.yaw, [b.x, b.y, b.z]) {
        let q = calib.k * calib.to_camera(&p);
        let (u, v) = (q.x / q.z, q.y / q.z);
        bb = [bb[0].min(u), bb[1].min(v), bb[2].max(u), bb[3].max(v)];
    }
    [bb[0].max(0.0), bb[1].max(0.0), bb[2].min(w), bb[3].min(h)]
}

/// Python `round(x, 4)` as read back from the text file.
fn round4(x: f64) -> f64 {
    format!("{x:.4}").parse().unwrap_or(x)
}

/// One DAIR label as the official KITTI ground-truth line, or `None` when `w ≤ 0`
/// (`label_filter`).
pub fn ground_truth_to_kitti(label: &DairLabel, calib: &DairCalib) -> Option<KittiObject> {
    if label.w <= 0.0 {
        return None;
    }
    let bottom = [
        label.centre[0],
        label.centre[1],
        label.centre[2] - label.h / 2.0,
    ];
    let cam = calib.to_camera(&Vector3::from(bottom));
    Some(KittiObject {
        name: ground_truth_class(&label.type_name),
        truncated: label.truncated_state,
        occluded: label.occluded_state,
        alpha: observation_angle(label.l, label.rotation, bottom, calib),
        bbox: label.bbox,
        height: label.h,
        width: label.w,
        length: label.l,
        location: [cam.x, cam.y, cam.z],
        rotation_y: -FRAC_PI_2 - label.rotation,
        score: 0.0,
    })
}

/// One detection as the official `result2kitti` line, or `None` when it is filtered out
/// (`score ≤ threshold` or a dropped class). An unknown class is an error (message).
pub fn prediction_to_kitti(
    b: &RoadBox,
    calib: &DairCalib,
    threshold: f64,
) -> std::result::Result<Option<KittiObject>, String> {
    let Some(name) = prediction_class(&b.class)? else {
        return Ok(None);
    };
    // `score > threshold` as in Python: a NaN score is dropped too.
    if b.score.partial_cmp(&threshold) != Some(std::cmp::Ordering::Greater) {
        return Ok(None);
    }
    let bottom = [b.x, b.y, b.z];
    let cam = calib.to_camera(&Vector3::from(bottom));
    let bbox = projected_bbox(b, calib);
    Ok(Some(KittiObject {
        name: name.to_string(),
        truncated: 0.0,
        occluded: 0.0,
        alpha: round4(observation_angle(b.w, b.yaw, bottom, calib)),
        bbox: bbox.map(round4),
        height: round4(b.h),
        width: round4(b.w),
        length: round4(b.l),
        location: [round4(cam.x), round4(cam.y), round4(cam.z)],
        rotation_y: round4(FRAC_PI_2 - b.yaw),
        score: round4(b.score),
    }))
}

/// The DAIR label as the road box it describes (class via [`nuscenes_class_of_dair`]),
/// or `None` for untrained types. Useful to turn ground truth into perfect detections.
pub fn dair_label_to_road_box(label: &DairLabel, score: f64) -> Option<RoadBox> {
    let class = nuscenes_class_of_dair(&label.type_name)?;
    Some(RoadBox::from_geometric_centre(
        class,
        label.centre,
        label.l,
        label.w,
        label.h,
        label.rotation,
        score,
    ))
}

/// The official KITTI ground truth of frame `id`.
pub fn load_ground_truth(root: &Path, id: &str, calib: &DairCalib) -> Result<Vec<KittiObject>> {
    Ok(read_dair_labels(root, id)?
        .iter()
        .filter_map(|l| ground_truth_to_kitti(l, calib))
        .collect())
}

/// A frame id as six digits: accepts `123`, `000123`, or a path like `image/000123.jpg`.
pub fn normalize_frame_id(key: &str) -> Option<String> {
    let stem = Path::new(key).file_stem()?.to_str()?;
    if stem.is_empty() || !stem.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let n: u64 = stem.parse().ok()?;
    Some(format!("{n:06}"))
}

/// Reads a prediction file: a JSON object mapping frame id to a list of [`RoadBox`]es,
/// e.g. `{"000000": [{"class": "car", "x": 40.1, "y": -3.2, "z": 0.0, "l": 4.4,
/// "w": 1.8, "h": 1.5, "yaw": 0.3, "score": 0.87}], "000001": []}`.
/// Frame ids are normalised by [`normalize_frame_id`]; a frame with an empty list is
/// evaluated with no detections. The result is sorted by id.
pub fn read_predictions(path: &Path) -> Result<BTreeMap<String, Vec<RoadBox>>> {
    let text = std::fs::read_to_string(path).map_err(|source| EvalError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let raw: BTreeMap<String, Vec<RoadBox>> =
        serde_json::from_str(&text).map_err(|source| LabelError::JsonParse {
            path: path.to_path_buf(),
            source,
        })?;
    let mut out = BTreeMap::new();
    for (key, boxes) in raw {
        let id = normalize_frame_id(&key).ok_or_else(|| LabelError::DairField {
            path: path.to_path_buf(),
            object: None,
            field: key.clone(),
            message: "frame id must be digits (e.g. 000123 or image/000123.jpg)".into(),
        })?;
        if out.insert(id.clone(), boxes).is_some() {
            return Err(LabelError::DairField {
                path: path.to_path_buf(),
                object: None,
                field: key,
                message: format!("frame {id} is given twice"),
            }
            .into());
        }
    }
    Ok(out)
}

/// Builds the evaluator's frames: one per prediction frame (as the official evaluator takes
/// the prediction folder's ids), with its ground truth and calibration read from `root`.
/// `pred_path` is only used in error messages.
pub fn load_dair_frames(
    root: &Path,
    predictions: &BTreeMap<String, Vec<RoadBox>>,
    threshold: f64,
    pred_path: &Path,
) -> Result<Vec<Frame>> {
    if !root.is_dir() {
        return Err(EvalError::NotADirectory {
            path: root.to_path_buf(),
        });
    }
    if predictions.is_empty() {
        return Err(EvalError::NoFrames {
            path: pred_path.to_path_buf(),
        });
    }
    let mut frames = Vec::with_capacity(predictions.len());
    for (id, boxes) in predictions {
        let gt_path = label_path(root, id);
        if !gt_path.is_file() {
            return Err(EvalError::MissingGroundTruth {
                pred: pred_path.to_path_buf(),
                gt: gt_path,
            });
        }
        let calib = DairCalib::load(root, id)?;
        let gt = load_ground_truth(root, id, &calib)?;
        let mut pred = Vec::with_capacity(boxes.len());
        for (index, b) in boxes.iter().enumerate() {
            let converted = prediction_to_kitti(b, &calib, threshold).map_err(|message| {
                LabelError::DairField {
                    path: pred_path.to_path_buf(),
                    object: Some(index),
                    field: format!("{id}.class"),
                    message,
                }
            })?;
            pred.extend(converted);
        }
        frames.push(Frame {
            id: id.clone(),
            gt,
            pred,
        });
    }
    Ok(frames)
}

/// Evaluates the prediction file `pred_path` against the DAIR-V2X-I folder `root`
/// (the whole official `result2kitti` + `dair2kitti` + `kitti_eval`).
pub fn evaluate_dair(
    root: &Path,
    pred_path: &Path,
    classes: &[Class],
    threshold: f64,
) -> Result<Report> {
    if classes.is_empty() {
        return Err(EvalError::NoClasses);
    }
    let predictions = read_predictions(pred_path)?;
    let frames = load_dair_frames(root, &predictions, threshold, pred_path)?;
    Ok(Report::new(evaluate(&frames, classes)))
}

/// Scores in-memory `predictions` (frame id → boxes) against the folder's labels, as
/// [`evaluate_dair`] scores a prediction file.
///
/// # Errors
/// Missing labels or calibration, or no classes.
pub fn score_folder(
    root: &Path,
    predictions: &BTreeMap<String, Vec<RoadBox>>,
    classes: &[Class],
    threshold: f64,
) -> Result<Report> {
    if classes.is_empty() {
        return Err(EvalError::NoClasses);
    }
    let frames = load_dair_frames(root, predictions, threshold, root)?;
    Ok(Report::new(evaluate(&frames, classes)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn calib() -> DairCalib {
        let root = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/calib/dair-v2x-i"));
        DairCalib::load(root, "000000").unwrap()
    }

    #[test]
    fn titles_and_class_maps() {
        assert_eq!(python_title("car"), "Car");
        assert_eq!(python_title("TRUCK"), "Truck");
        assert_eq!(python_title("motor_cyclist"), "Motor_Cyclist");
        for (t, k) in [
            ("Car", "Car"),
            ("van", "Car"),
            ("Truck", "Car"),
            ("Bus", "Car"),
            ("Pedestrian", "Pedestrian"),
            ("Cyclist", "Cyclist"),
            ("Tricyclist", "Cyclist"),
            ("Motorcyclist", "Cyclist"),
            ("Barrowlist", "Cyclist"),
            ("Trafficcone", "Trafficcone"),
        ] {
            assert_eq!(ground_truth_class(t), k, "{t}");
        }
        assert_eq!(prediction_class("trailer"), Ok(Some("Cyclist")));
        assert_eq!(prediction_class("barrier"), Ok(None));
        assert!(prediction_class("Car").is_err());
    }

    #[test]
    fn normalize_angle_matches_numpy() {
        assert!((normalize_angle(3.0) - 3.0).abs() < 1e-12);
        assert!((normalize_angle(-3.0) - (2.0 * PI - 3.0)).abs() < 1e-12);
        assert!((normalize_angle(0.5) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn frame_ids() {
        assert_eq!(normalize_frame_id("12").as_deref(), Some("000012"));
        assert_eq!(
            normalize_frame_id("image/000123.jpg").as_deref(),
            Some("000123")
        );
        assert_eq!(normalize_frame_id("abc"), None);
    }

    #[test]
    fn prediction_file_ids() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.json");
        let b = r#"{"class": "car", "x": 1, "y": 2, "z": 0, "l": 4, "w": 2, "h": 1.5, "yaw": 0, "score": 0.9}"#;
        std::fs::write(&path, format!(r#"{{"image/000007.jpg": [{b}], "3": []}}"#)).unwrap();
        let preds = read_predictions(&path).unwrap();
        let ids: Vec<_> = preds.keys().map(String::as_str).collect();
        assert_eq!(ids, ["000003", "000007"]);
        assert_eq!(preds["000007"][0].l, 4.0);
        std::fs::write(&path, r#"{"7": [], "000007": []}"#).unwrap();
        let msg = read_predictions(&path).unwrap_err().to_string();
        assert!(msg.contains("p.json") && msg.contains("twice"), "{msg}");
        std::fs::write(&path, r#"{"x7": []}"#).unwrap();
        assert!(read_predictions(&path).is_err());
        std::fs::write(
            &path,
            format!(r#"{{"1": [{}]}}"#, b.replace(", \"score\": 0.9", "")),
        )
        .unwrap();
        let msg = read_predictions(&path).unwrap_err().to_string();
        assert!(msg.contains("p.json") && msg.contains("score"), "{msg}");
        // A prediction frame without a label file.
        let msg = load_dair_frames(dir.path(), &preds, 0.45, &path)
            .unwrap_err()
            .to_string();
        assert!(msg.contains("label/camera/000003.json"), "{msg}");
    }

    #[test]
    fn prediction_filters_and_pi_offset() {
        let c = calib();
        let mut b =
            RoadBox::from_geometric_centre("car", [40.0, 2.0, 0.75], 4.4, 1.8, 1.5, 0.3, 0.9);
        let label = DairLabel {
            type_name: "Car".into(),
            truncated_state: 0.0,
            occluded_state: 0.0,
            bbox: projected_bbox(&b, &c),
            l: b.l,
            w: b.w,
            h: b.h,
            centre: b.centre(),
            rotation: b.yaw,
        };
        let gt = ground_truth_to_kitti(&label, &c).unwrap();
        let p = prediction_to_kitti(&b, &c, DEFAULT_SCORE_THRESHOLD)
            .unwrap()
            .unwrap();
        assert!((p.rotation_y - gt.rotation_y - PI).abs() < 1e-4);
        assert!((p.alpha - gt.alpha).abs() < 1e-4);
        for i in 0..3 {
            assert!((p.location[i] - gt.location[i]).abs() < 1e-4);
        }
        assert_eq!(p.bbox, gt.bbox.map(round4));
        b.score = 0.45;
        assert_eq!(prediction_to_kitti(&b, &c, 0.45), Ok(None));
        assert!(prediction_to_kitti(&b, &c, 0.4).unwrap().is_some());
        b.class = "traffic_cone".into();
        b.score = 0.9;
        assert_eq!(prediction_to_kitti(&b, &c, 0.45), Ok(None));
        let mut zero_w = label.clone();
        zero_w.w = 0.0;
        assert!(ground_truth_to_kitti(&zero_w, &c).is_none());
    }
}
