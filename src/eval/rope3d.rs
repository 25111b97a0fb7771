//! The Rope3D protocol: classes Car and Big Vehicle, 3D AP|R40 at IoU 0.5 and 0.7, and the
//! Rope score.
//!
//! Sources (read in this session):
//! - **[DEVKIT]** the official Rope3D tools, <https://github.com/liyingying0113/rope3d-dataset-tools>,
//!   `eval_tools/` (commit `f77fa3e1`). BEVHeight points there for Rope3D evaluation
//!   (ADLab-AutoDrive/BEVHeight issue #4).
//!   - `convert_FineclsToCoarse.py`: car, van → car; bus, truck → big_vehicle; cyclist,
//!     motorcyclist, tricyclist → cyclist; pedestrian, barrow → pedestrian; every other type
//!     is dropped from the label ([`coarse_class`]).
//!   - `run_eval_distance_v2x_ground_4categories.py`: the four similarities ACS, AOS, AAS,
//!     AGD on matched pairs and their mean (printed as `Added`). **It prints the Rope score
//!     as `-`: the devkit does not compute it.**
//! - **The Rope score formula** `Rope = (ω1·AP + ω2·S) / (ω1 + ω2)`, S the similarity mean, is
//!   the Rope3D paper's (Ye et al., "Rope3D: The Roadside Perception Dataset for Autonomous
//!   Driving and Monocular 3D Object Detection Task", CVPR 2022, pp. 21341–21350). The form is
//!   quoted from the paper in Traffic-X/MonoUNI issue #17, where the MonoUNI authors say they
//!   computed it "by the formula" themselves. **The weights ω1 = 8, ω2 = 2 could not be
//!   checked against the paper text in this session** (they are the project spec's §5.3,
//!   written from memory); the output says so ([`ROPE_SCORE_STATUS`]). Which AP enters the
//!   score (difficulty, IoU) is not stated in any source read; this module uses 3D AP|R40 at
//!   IoU 0.5 and reports it for each difficulty.
//!
//! The AP is the official KITTI evaluator of [`super::kitti`] on frames mapped as
//! [`to_rope3d_frames`] (coarse classes; ground-truth truncation set to 0 as BEVHeight's
//! `rope2kitti.convert_label` does). Its strict set gives 3D IoU 0.7 and its loose set 0.5
//! for both classes.
//!
//! The similarities follow [DEVKIT] line by line, quirks included ([`pair_similarity`]):
//! - matching ([`match_pairs`]): per class, objects taller than 1 m with camera z > 0; a
//!   detection matches the ground truth of highest **2D** IoU when that IoU is > 0.5 and the
//!   detection is also that ground truth's highest-IoU detection; all detections count,
//!   whatever their score;
//! - ACS = 1 − min(1, |Δ location| / |location_gt|) (camera-frame bottom centres);
//! - AOS: the devkit maps the heading difference twice, `(1 + (1 + cos Δ)/2) / 2`, after
//!   flipping the detection by π when its raw `rotation_y` differs by more than π/2;
//! - AAS = 1 − min(1, |w·l − w_gt·l_gt| / (w_gt·l_gt));
//! - AGD = 1 − min(1, d / (√(x_gt² + z_gt²) + 1e-7)), with d the devkit's `compute_min_dist`
//!   of the four bottom corners on the ground plane `denorm` — a per-axis norm over the
//!   corners averaged over x, y, z, minimised over cyclic shifts of the *axes* (the devkit
//!   shifts columns, not corners) and over the π-flipped detection.
//!
//! Departures: a zero ground-truth area gives AAS term 0 (numpy would give inf/NaN); no
//! detection file, mask or ROI filter is applied (BEVHeight issue #50: "we did not filter
//! any GT boxes").

use std::f64::consts::PI;
use std::fmt::Write as _;

use serde_json::{Map, Value, json};

use super::frames::Frame;
use super::kitti::{Class, DIFFICULTIES, Metric, Overlap, evaluate};
use super::report::{ApKind, Report, Sampling};
use crate::data::labels::kitti::KittiObject;

/// The two Rope3D classes, in table order.
pub const CLASSES: [Class; 2] = [Class::Car, Class::BigVehicle];

/// Weight of the AP in the Rope score (ω1; unverified, see [`ROPE_SCORE_STATUS`]).
pub const W_AP: f64 = 8.0;
/// Weight of the similarity mean in the Rope score (ω2; unverified).
pub const W_SIMILARITY: f64 = 2.0;
/// 2D IoU a similarity match must exceed (the devkit README runs `--iou_thresh 0.5`).
pub const SIMILARITY_IOU: f64 = 0.5;
/// Objects must be taller than this (m) to enter the similarity (`h_thres`).
pub const MIN_OBJECT_HEIGHT: f64 = 1.0;
/// The ground plane assumed without a denorm file: camera y down, so the devkit's plane
/// rotation is the identity.
pub const DEFAULT_DENORM: [f64; 4] = [0.0, -1.0, 0.0, 0.0];

/// Where the similarity terms come from (printed and written to the JSON).
pub const SIMILARITY_SOURCE: &str = "github.com/liyingying0113/rope3d-dataset-tools \
    eval_tools/run_eval_distance_v2x_ground_4categories.py (commit f77fa3e1): ACS, AOS, AAS, \
    AGD and their mean S";
/// Where the Rope score comes from and what is not verified.
pub const ROPE_SCORE_STATUS: &str = "Rope = (w1*AP + w2*S)/(w1 + w2), form from Ye et al., \
    Rope3D, CVPR 2022 (quoted in github.com/Traffic-X/MonoUNI issue #17); the devkit prints \
    R_score as '-' and does not compute it. UNVERIFIED: the weights w1 = 8, w2 = 2 and the AP \
    used (here 3D AP|R40 @ IoU 0.5, per difficulty) could not be checked against the paper text";

/// Rope3D fine type → coarse class name (`convert_FineclsToCoarse.py`, case-insensitive),
/// or `None` for types the devkit drops. Already coarse names (`big_vehicle`) and `DontCare`
/// are kept.
pub fn coarse_class(fine: &str) -> Option<&'static str> {
    Some(match fine.trim().to_ascii_lowercase().as_str() {
        "car" | "van" => "Car",
        "bus" | "truck" | "big_vehicle" => "Big_Vehicle",
        "cyclist" | "motorcyclist" | "tricyclist" => "Cyclist",
        "pedestrian" | "barrow" => "Pedestrian",
        "dontcare" => "DontCare",
        _ => return None,
    })
}

/// A detection's nuScenes class → Rope3D coarse class, the inverse of
/// `gen_info_rope3d.name2nuscenceclass` (car/van → car, truck, bus, tricyclist → trailer,
/// motorcyclist → motorcycle, cyclist → bicycle), or `None` for classes without a Rope3D
/// counterpart (construction_vehicle, barrier, traffic_cone).
pub fn prediction_class(nuscenes: &str) -> Option<&'static str> {
    Some(match nuscenes {
        "car" | "van" => "Car",
        "truck" | "bus" => "Big_Vehicle",
        "bicycle" | "motorcycle" | "trailer" => "Cyclist",
        "pedestrian" => "Pedestrian",
        _ => return None,
    })
}

/// Maps ground truth and detections to the coarse classes ([`coarse_class`], unmapped
/// objects dropped) and sets ground-truth truncation > 0 to 0 (`rope2kitti.convert_label`).
pub fn to_rope3d_frames(frames: &[Frame]) -> Vec<Frame> {
    let map = |objects: &[KittiObject], gt: bool| -> Vec<KittiObject> {
        objects
            .iter()
            .filter_map(|o| {
                let name = coarse_class(&o.name)?;
                let mut o = o.clone();
                o.name = name.to_string();
                if gt && o.truncated > 0.0 {
                    o.truncated = 0.0;
                }
                Some(o)
            })
            .collect()
    };
    frames
        .iter()
        .map(|f| Frame {
            id: f.id.clone(),
            gt: map(&f.gt, true),
            pred: map(&f.pred, false),
        })
        .collect()
}

/// The devkit's `calc_iou` of two 2D boxes: −1 for a degenerate box, 0 without overlap.
pub fn devkit_iou(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let [ax1, ay1, ax2, ay2] = *a;
    let [bx1, by1, bx2, by2] = *b;
    if ax1 >= ax2 || ay1 >= ay2 || bx1 >= bx2 || by1 >= by2 {
        return -1.0;
    }
    if ax2 <= bx1 || bx2 <= ax1 || ay2 <= by1 || by2 <= ay1 {
        return 0.0;
    }
    let area_a = (ax2 - ax1) * (ay2 - ay1);
    let area_b = (bx2 - bx1) * (by2 - by1);
    let inter = (ax2.min(bx2) - ax1.max(bx1)) * (ay2.min(by2) - ay1.max(by1));
    inter / (area_a + area_b - inter)
}

/// Index of the first maximum (Python `list.index(max(list))`).
fn first_max(values: impl Iterator<Item = f64>) -> Option<(usize, f64)> {
    let mut best: Option<(usize, f64)> = None;
    for (i, v) in values.enumerate() {
        if best.is_none_or(|(_, b)| v > b) {
            best = Some((i, v));
        }
    }
    best
}

/// The devkit's matching for one frame and class: pairs `(detection, ground truth)` indices
/// into `det` / `gt`.
pub fn match_pairs(
    gt: &[KittiObject],
    det: &[KittiObject],
    class: Class,
    iou_thresh: f64,
) -> Vec<(usize, usize)> {
    let cls = class.name().to_ascii_lowercase();
    let keep = |o: &KittiObject| {
        o.name.to_ascii_lowercase() == cls && o.height > MIN_OBJECT_HEIGHT && o.location[2] > 0.0
    };
    let gts: Vec<usize> = (0..gt.len()).filter(|&j| keep(&gt[j])).collect();
    let dets: Vec<usize> = (0..det.len()).filter(|&i| keep(&det[i])).collect();
    let iou = |i: usize, j: usize| devkit_iou(&det[dets[i]].bbox, &gt[gts[j]].bbox);
    let mut out = Vec::new();
    if gts.is_empty() {
        return out;
    }
    for i in 0..dets.len() {
        let Some((j, best)) = first_max((0..gts.len()).map(|j| iou(i, j))) else {
            continue;
        };
        if best > iou_thresh {
            let inv = first_max((0..dets.len()).map(|k| iou(k, j))).map(|(k, _)| k);
            if inv == Some(i) {
                out.push((dets[i], gts[j]));
            }
        }
    }
    out
}

/// The four bottom corners (camera frame) of `o` with heading `ry` on the ground plane
/// `denorm` (the devkit's `project_3d`, corners 0–3).
pub fn bottom_corners(o: &KittiObject, ry: f64, denorm: &[f64; 4]) -> [[f64; 3]; 4] {
    let (l, w) = (o.length, o.width);
    let xs = [l / 2.0, l / 2.0, -l / 2.0, -l / 2.0];
    let zs = [w / 2.0, -w / 2.0, -w / 2.0, w / 2.0];
    let (s, c) = ry.sin_cos();
    let (b, cz) = (denorm[1], denorm[2]);
    std::array::from_fn(|k| {
        let px = c * xs[k] + s * zs[k];
        let pz = -s * xs[k] + c * zs[k];
        // R2 = [[1,0,0],[0,-b,c],[0,-c,-b]] on (px, 0, pz).
        [
            px + o.location[0],
            cz * pz + o.location[1],
            -b * pz + o.location[2],
        ]
    })
}

/// The devkit's `compute_min_dist`: per axis the norm over the four corners, averaged over
/// the axes; minimised over the detection with its axes cyclically shifted (as the devkit's
/// `hstack` does; its third shift is the identity).
pub fn min_corner_distance(res: &[[f64; 3]; 4], gt: &[[f64; 3]; 4]) -> f64 {
    let dist = |shift: usize| {
        (0..3)
            .map(|axis| {
                (0..4)
                    .map(|k| (res[k][(axis + shift) % 3] - gt[k][axis]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .sum::<f64>()
            / 3.0
    };
    dist(0).min(dist(1)).min(dist(2))
}

/// The four similarity terms of one matched pair, each in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairSimilarity {
    /// Ground-centre similarity.
    pub acs: f64,
    /// Orientation similarity (devkit form).
    pub aos: f64,
    /// Area (l·w) similarity.
    pub aas: f64,
    /// Four-ground-point distance similarity (relative).
    pub agd: f64,
}

/// The devkit's `calc_relative_error_of_objects_Surver_ground` for one pair.
pub fn pair_similarity(res: &KittiObject, gt: &KittiObject, denorm: &[f64; 4]) -> PairSimilarity {
    let gt_corners = bottom_corners(gt, gt.rotation_y, denorm);
    let mut dist = min_corner_distance(&bottom_corners(res, res.rotation_y, denorm), &gt_corners);
    let mut ry = res.rotation_y;
    if (ry - gt.rotation_y).abs() > PI / 2.0 {
        ry += if ry >= 0.0 { PI } else { -PI };
    }
    dist = dist.min(min_corner_distance(
        &bottom_corners(res, ry, denorm),
        &gt_corners,
    ));
    let [gx, gy, gz] = gt.location;
    let [rx, ry_, rz] = res.location;
    let delta = ((gx - rx).powi(2) + (gy - ry_).powi(2) + (gz - rz).powi(2)).sqrt();
    let gt_norm = (gx * gx + gy * gy + gz * gz).sqrt();
    let rel_centre = (delta / gt_norm).min(1.0);
    let d = (gt.rotation_y - ry).abs();
    let delta_orientation = d.min(2.0 * PI - d);
    let cos_orientation = (1.0 + delta_orientation.cos()) / 2.0;
    let gt_area = gt.width * gt.length;
    let rel_area = if gt_area > 0.0 {
        ((gt_area - res.width * res.length).abs() / gt_area).min(1.0)
    } else {
        1.0
    };
    let ground_dist = (gx * gx + gz * gz).sqrt();
    let rel_bottom = (dist / (ground_dist + 1e-7)).min(1.0);
    PairSimilarity {
        acs: 1.0 - rel_centre,
        aos: (1.0 + cos_orientation) / 2.0,
        aas: 1.0 - rel_area,
        agd: 1.0 - rel_bottom,
    }
}

/// The similarity means of one class over all matched pairs (`compute_similarity`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Similarity {
    /// Number of matched pairs.
    pub matches: usize,
    /// Mean ACS.
    pub acs: f64,
    /// Mean AOS (devkit form).
    pub aos: f64,
    /// Mean AAS.
    pub aas: f64,
    /// Mean AGD (relative).
    pub agd: f64,
}

impl Similarity {
    /// S = (ACS + AOS + AAS + AGD) / 4 (the devkit's `Added` column), in [0, 1].
    pub fn mean(&self) -> f64 {
        (self.acs + self.aos + self.aas + self.agd) / 4.0
    }
}

/// Similarity of `class` over `frames`; `denorms[f]` is frame `f`'s ground plane (or
/// [`DEFAULT_DENORM`] for all when `None`). `None` without any matched pair (the devkit
/// returns without printing).
pub fn similarity(
    frames: &[Frame],
    denorms: Option<&[[f64; 4]]>,
    class: Class,
    iou_thresh: f64,
) -> Option<Similarity> {
    let mut sums = [0.0f64; 4];
    let mut n = 0usize;
    for (f, frame) in frames.iter().enumerate() {
        let denorm = denorms.and_then(|d| d.get(f)).unwrap_or(&DEFAULT_DENORM);
        for (i, j) in match_pairs(&frame.gt, &frame.pred, class, iou_thresh) {
            let p = pair_similarity(&frame.pred[i], &frame.gt[j], denorm);
            for (s, v) in sums.iter_mut().zip([p.acs, p.aos, p.aas, p.agd]) {
                *s += v;
            }
            n += 1;
        }
    }
    (n > 0).then(|| {
        let k = n as f64;
        Similarity {
            matches: n,
            acs: sums[0] / k,
            aos: sums[1] / k,
            aas: sums[2] / k,
            agd: sums[3] / k,
        }
    })
}

/// The Rope score in percent from an AP in percent and a similarity mean in [0, 1]:
/// `(W_AP·AP + W_SIMILARITY·100·S) / (W_AP + W_SIMILARITY)`.
pub fn rope_score(ap_percent: f64, similarity: f64) -> f64 {
    (W_AP * ap_percent + W_SIMILARITY * 100.0 * similarity) / (W_AP + W_SIMILARITY)
}

/// Where the ground planes of the AGD term came from.
#[derive(Debug, Clone, PartialEq)]
pub enum PlaneSource {
    /// One denorm per frame (files or a bag's calibration).
    PerFrame(String),
    /// [`DEFAULT_DENORM`] for every frame.
    Default,
}

/// The Rope3D evaluation: the KITTI curves of Car and Big Vehicle plus the similarities.
#[derive(Debug, Clone)]
pub struct Rope3dReport {
    /// AP curves of [`CLASSES`] (in that order).
    pub report: Report,
    /// Similarity per class of [`CLASSES`].
    pub similarity: Vec<Option<Similarity>>,
    /// Origin of the ground planes.
    pub planes: PlaneSource,
}

/// Evaluates the Rope3D protocol on frames already mapped with [`to_rope3d_frames`].
pub fn evaluate_rope3d(
    frames: &[Frame],
    denorms: Option<&[[f64; 4]]>,
    planes: PlaneSource,
) -> Rope3dReport {
    let report = Report::new(evaluate(frames, &CLASSES));
    let similarity = CLASSES
        .iter()
        .map(|&c| similarity(frames, denorms, c, SIMILARITY_IOU))
        .collect();
    Rope3dReport {
        report,
        similarity,
        planes,
    }
}

impl Rope3dReport {
    /// 3D AP|R40 in percent of class `c` (index into [`CLASSES`]); `overlap` Loose = IoU
    /// 0.5, Strict = 0.7.
    pub fn ap3d(&self, c: usize, difficulty: usize, overlap: Overlap) -> f64 {
        self.report
            .ap(
                Sampling::R40,
                ApKind::Metric(Metric::Box3d),
                c,
                difficulty,
                overlap,
            )
            .unwrap_or(f64::NAN)
    }

    /// The Rope score of class `c` at a difficulty (3D AP|R40 @0.5), `None` without matches.
    pub fn rope(&self, c: usize, difficulty: usize) -> Option<f64> {
        let s = self.similarity.get(c).copied().flatten()?;
        Some(rope_score(
            self.ap3d(c, difficulty, Overlap::Loose),
            s.mean(),
        ))
    }

    /// The JSON: the full KITTI report under `kitti`, and under `rope3d` per class the 3D
    /// AP|R40 at 0.5 / 0.7 and the Rope score per difficulty, the similarities, and the
    /// sources. A NaN AP or a missing similarity is `null`.
    pub fn to_json(&self) -> Value {
        let num = |v: f64| if v.is_finite() { json!(v) } else { Value::Null };
        let mut classes = Map::new();
        for (c, class) in CLASSES.iter().enumerate() {
            let mut per = Map::new();
            for (key, overlap) in [
                ("ap3d_R40_iou0.5", Overlap::Loose),
                ("ap3d_R40_iou0.7", Overlap::Strict),
            ] {
                let mut d = Map::new();
                for (k, diff) in DIFFICULTIES.iter().enumerate() {
                    d.insert((*diff).into(), num(self.ap3d(c, k, overlap)));
                }
                per.insert(key.into(), Value::Object(d));
            }
            let mut rope = Map::new();
            for (k, diff) in DIFFICULTIES.iter().enumerate() {
                rope.insert((*diff).into(), self.rope(c, k).map_or(Value::Null, num));
            }
            per.insert("rope_score".into(), Value::Object(rope));
            per.insert(
                "similarity".into(),
                match self.similarity[c] {
                    Some(s) => json!({
                        "matches": s.matches, "ACS": s.acs, "AOS": s.aos, "AAS": s.aas,
                        "AGD": s.agd, "S": s.mean(),
                    }),
                    None => Value::Null,
                },
            );
            classes.insert(class.name().into(), Value::Object(per));
        }
        let planes = match &self.planes {
            PlaneSource::PerFrame(s) => s.clone(),
            PlaneSource::Default => "default (camera y down; no denorm given)".into(),
        };
        json!({
            "kitti": self.report.to_json(),
            "rope3d": {
                "classes": Value::Object(classes),
                "weights": {"ap": W_AP, "similarity": W_SIMILARITY},
                "similarity_iou_2d": SIMILARITY_IOU,
                "ground_planes": planes,
                "similarity_source": SIMILARITY_SOURCE,
                "rope_score_source": ROPE_SCORE_STATUS,
                "rope_score_verified": false,
            }
        })
    }

    /// The printed Rope3D table, with the sources and the unverified status.
    pub fn format_table(&self) -> String {
        let mut out = String::from(
            "Rope3D protocol: 3D AP|R40 (classes per rope3d-dataset-tools convert_FineclsToCoarse.py)\n",
        );
        let _ = writeln!(
            out,
            "{:<12} {:<14} {:>9} {:>9} {:>9}",
            "class", "metric", "easy", "moderate", "hard"
        );
        for (c, class) in CLASSES.iter().enumerate() {
            for (name, overlap) in [("AP3D@0.5", Overlap::Loose), ("AP3D@0.7", Overlap::Strict)] {
                let _ = write!(out, "{:<12} {:<14}", class.name(), name);
                for d in 0..3 {
                    let _ = write!(out, " {:>9.4}", self.ap3d(c, d, overlap));
                }
                out.push('\n');
            }
            let _ = write!(out, "{:<12} {:<14}", class.name(), "Rope (AP@0.5)");
            for d in 0..3 {
                match self.rope(c, d) {
                    Some(v) => {
                        let _ = write!(out, " {v:>9.4}");
                    }
                    None => {
                        let _ = write!(out, " {:>9}", "-");
                    }
                }
            }
            out.push('\n');
        }
        let _ = writeln!(
            out,
            "Similarity (2D IoU > {SIMILARITY_IOU}, mutual best matches):"
        );
        let _ = writeln!(
            out,
            "{:<12} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7}",
            "class", "matches", "ACS", "AOS", "AAS", "AGD", "S"
        );
        for (c, class) in CLASSES.iter().enumerate() {
            match self.similarity[c] {
                Some(s) => {
                    let _ = writeln!(
                        out,
                        "{:<12} {:>7} {:>7.4} {:>7.4} {:>7.4} {:>7.4} {:>7.4}",
                        class.name(),
                        s.matches,
                        s.acs,
                        s.aos,
                        s.aas,
                        s.agd,
                        s.mean()
                    );
                }
                None => {
                    let _ = writeln!(
                        out,
                        "{:<12} {:>7} (no matched pair: no Rope score)",
                        class.name(),
                        0
                    );
                }
            }
        }
        let planes = match &self.planes {
            PlaneSource::PerFrame(s) => s.as_str(),
            PlaneSource::Default => "default (camera y down; pass --denorm DIR for Rope3D planes)",
        };
        let _ = writeln!(out, "Ground planes (AGD): {planes}");
        let _ = writeln!(out, "Similarity source: {SIMILARITY_SOURCE}");
        let _ = writeln!(out, "Rope score: {ROPE_SCORE_STATUS}");
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car(x: f64, ry: f64) -> KittiObject {
        KittiObject {
            name: "Car".into(),
            truncated: 0.0,
            occluded: 0.0,
            alpha: 0.0,
            bbox: [100.0, 100.0, 200.0, 300.0],
            height: 1.5,
            width: 1.8,
            length: 4.0,
            location: [x, 1.5, 20.0],
            rotation_y: ry,
            score: 0.9,
        }
    }

    #[test]
    fn class_mapping_follows_the_devkit() {
        for (fine, coarse) in [
            ("car", Some("Car")),
            ("Van", Some("Car")),
            ("bus", Some("Big_Vehicle")),
            ("truck", Some("Big_Vehicle")),
            ("big_vehicle", Some("Big_Vehicle")),
            ("cyclist", Some("Cyclist")),
            ("motorcyclist", Some("Cyclist")),
            ("tricyclist", Some("Cyclist")),
            ("pedestrian", Some("Pedestrian")),
            ("barrow", Some("Pedestrian")),
            ("trafficcone", None),
            ("unknown", None),
        ] {
            assert_eq!(coarse_class(fine), coarse, "{fine}");
        }
        assert_eq!(prediction_class("truck"), Some("Big_Vehicle"));
        assert_eq!(prediction_class("bus"), Some("Big_Vehicle"));
        assert_eq!(prediction_class("car"), Some("Car"));
        assert_eq!(prediction_class("trailer"), Some("Cyclist"));
        assert_eq!(prediction_class("traffic_cone"), None);
        assert_eq!(Class::parse("Big_Vehicle"), Some(Class::BigVehicle));
        // Mapped frames: van → Car, truck → Big_Vehicle, cone dropped, truncation zeroed.
        let mut van = car(0.0, 0.0);
        van.name = "van".into();
        van.truncated = 1.0;
        let mut truck = car(5.0, 0.0);
        truck.name = "truck".into();
        let mut cone = car(9.0, 0.0);
        cone.name = "trafficcone".into();
        let frames = to_rope3d_frames(&[Frame {
            id: "000000".into(),
            gt: vec![van, truck, cone.clone()],
            pred: vec![cone],
        }]);
        let names: Vec<&str> = frames[0].gt.iter().map(|o| o.name.as_str()).collect();
        assert_eq!(names, ["Car", "Big_Vehicle"]);
        assert_eq!(frames[0].gt[0].truncated, 0.0);
        assert!(frames[0].pred.is_empty());
    }

    #[test]
    fn rope_score_formula() {
        assert!((rope_score(60.0, 0.9) - 66.0).abs() < 1e-12);
        assert!((rope_score(100.0, 1.0) - 100.0).abs() < 1e-12);
        assert!((rope_score(0.0, 0.5) - 10.0).abs() < 1e-12);
    }

    #[test]
    fn similarity_of_a_shifted_box_by_hand() {
        // Detection 1 m to the right of the ground truth, same size and heading.
        let gt = car(0.0, 0.0);
        let det = car(1.0, 0.0);
        let p = pair_similarity(&det, &gt, &DEFAULT_DENORM);
        // ACS: |Δ| = 1 over |(0, 1.5, 20)| = √402.25.
        assert!(
            (p.acs - (1.0 - 1.0 / 402.25f64.sqrt())).abs() < 1e-12,
            "{p:?}"
        );
        assert_eq!(p.aos, 1.0);
        assert_eq!(p.aas, 1.0);
        // AGD: x differs by 1 at all four corners: (√4 + 0 + 0)/3 = 2/3, over √(0 + 400).
        assert!(
            (p.agd - (1.0 - (2.0 / 3.0) / (20.0 + 1e-7))).abs() < 1e-12,
            "{p:?}"
        );
    }

    #[test]
    fn orientation_term_keeps_the_devkit_quirks() {
        let gt = car(0.0, 0.0);
        // Δ = π/2 (not > π/2: no flip): cos term (1 + 0)/2, AOS = (1 + 0.5)/2.
        let p = pair_similarity(&car(0.0, std::f64::consts::FRAC_PI_2), &gt, &DEFAULT_DENORM);
        assert!((p.aos - 0.75).abs() < 1e-12, "{p:?}");
        // Δ = 2 > π/2: flipped by π, so the term uses |cos 2|: (3 + |cos 2|)/4.
        let p = pair_similarity(&car(0.0, 2.0), &gt, &DEFAULT_DENORM);
        assert!((p.aos - (3.0 - 2.0f64.cos()) / 4.0).abs() < 1e-12, "{p:?}");
        // A heading flipped by π scores as the same heading.
        let p = pair_similarity(&car(0.0, PI), &gt, &DEFAULT_DENORM);
        assert!(
            (p.aos - 1.0).abs() < 1e-12 && (p.agd - 1.0).abs() < 1e-9,
            "{p:?}"
        );
    }

    #[test]
    fn area_term_and_plane() {
        let gt = car(0.0, 0.0);
        let mut det = car(0.0, 0.0);
        det.length = 3.0; // area 5.4 vs 7.2: relative 0.25
        let p = pair_similarity(&det, &gt, &DEFAULT_DENORM);
        assert!((p.aas - 0.75).abs() < 1e-12, "{p:?}");
        // A tilted plane moves the corners but not the centre: with b = −cos θ, c = sin θ the
        // corner at local z = w/2 goes to (x, y + sin θ·w/2, z + cos θ·w/2).
        let t: f64 = 0.2;
        let denorm = [0.0, -t.cos(), t.sin(), 5.0];
        let c = bottom_corners(&gt, 0.0, &denorm);
        assert!((c[0][0] - 2.0).abs() < 1e-12);
        assert!((c[0][1] - (1.5 + t.sin() * 0.9)).abs() < 1e-12);
        assert!((c[0][2] - (20.0 + t.cos() * 0.9)).abs() < 1e-12);
    }

    #[test]
    fn matching_is_mutual_best_2d_iou() {
        let gt = [car(0.0, 0.0)];
        let mut near = car(0.0, 0.0);
        near.bbox = [100.0, 100.0, 200.0, 290.0]; // IoU 0.95
        let mut far = car(0.0, 0.0);
        far.bbox = [150.0, 100.0, 250.0, 300.0]; // IoU 1/3
        let mut short = car(0.0, 0.0);
        short.height = 0.9; // filtered (h ≤ 1 m)
        let pairs = match_pairs(&gt, &[far.clone(), near, short], Class::Car, 0.5);
        assert_eq!(pairs, [(1, 0)]);
        assert!(match_pairs(&gt, &[far], Class::Car, 0.5).is_empty());
        assert_eq!(
            devkit_iou(&[0.0, 0.0, 0.0, 1.0], &[0.0, 0.0, 1.0, 1.0]),
            -1.0
        );
    }
}
