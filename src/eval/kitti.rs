//! The official KITTI / DAIR-V2X-I matching, statistics and AP
//! (BEVHeight `evaluators/kitti_utils/eval.py`, a copy of `kitti-object-eval-python`).
//!
//! Each function mirrors one official function and keeps its quirks:
//! - [`clean_data`]: difficulty rules; `Van` is "ignore" for Car and `Person_sitting` for
//!   Pedestrian; a detection lower than the minimum height is ignored whatever its class;
//!   `DontCare` boxes are collected (used for 2D only).
//! - [`compute_statistics`]: the first pass (`compute_fp = false`) matches each GT to the
//!   highest-scoring detection above the overlap threshold and records its score; the second
//!   pass (`compute_fp = true`, once per score threshold) matches to the highest overlap and
//!   counts TP / FP / FN and the orientation similarity.
//! - [`get_thresholds`]: up to 41 score thresholds at evenly spaced recall.
//! - [`eval_curve`] (`eval_class`): precision / recall / AOS curves with the running maximum from the right.
//! - [`map_r40`] and [`map_r11`]: `get_mAP_R40` and `get_mAP`.

use super::frames::Frame;
use super::iou::{bev_iou, image_iou, image_overlap_over_first, iou_3d};
use crate::data::labels::kitti::KittiObject;

/// Number of recall sample points of the official curves.
pub const N_SAMPLE_PTS: usize = 41;

/// Minimum 2D box height (px) per difficulty.
pub const MIN_HEIGHT: [f64; 3] = [40.0, 25.0, 25.0];
/// Maximum occlusion state per difficulty.
pub const MAX_OCCLUSION: [f64; 3] = [0.0, 1.0, 2.0];
/// Maximum truncation per difficulty.
pub const MAX_TRUNCATION: [f64; 3] = [0.15, 0.3, 0.5];

/// Overlap metric (the official `metric` integer).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Metric {
    /// 2D image boxes (`metric = 0`).
    Bbox,
    /// Rotated bird's-eye-view boxes (`metric = 1`).
    Bev,
    /// Camera-frame 3D boxes (`metric = 2`).
    Box3d,
}

impl Metric {
    /// All metrics in official order.
    pub const ALL: [Metric; 3] = [Metric::Bbox, Metric::Bev, Metric::Box3d];

    /// Row index in the min-overlap tables.
    pub fn index(self) -> usize {
        match self {
            Metric::Bbox => 0,
            Metric::Bev => 1,
            Metric::Box3d => 2,
        }
    }

    /// Key used in the JSON (`bbox`, `bev`, `3d`).
    pub fn key(self) -> &'static str {
        match self {
            Metric::Bbox => "bbox",
            Metric::Bev => "bev",
            Metric::Box3d => "3d",
        }
    }

    /// Overlap of a detection with a ground-truth object.
    pub fn overlap(self, det: &KittiObject, gt: &KittiObject) -> f64 {
        match self {
            Metric::Bbox => image_iou(&det.bbox, &gt.bbox),
            Metric::Bev => bev_iou(det, gt),
            Metric::Box3d => iou_3d(det, gt),
        }
    }
}

/// An evaluated class (`CLASS_NAMES` of `clean_data`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Class {
    /// `Car` (with `Van` as "ignore").
    Car,
    /// `Pedestrian` (with `Person_sitting` as "ignore").
    Pedestrian,
    /// `Cyclist`.
    Cyclist,
    /// `Bus` (Rope3D's big vehicle).
    Bus,
    /// `Big_Vehicle`: Rope3D's coarse class for bus and truck
    /// (rope3d-dataset-tools `convert_FineclsToCoarse.py`; see [`super::rope3d`]).
    /// Overlaps as `Bus` (column 3: 0.7 strict, 0.5 loose for BEV / 3D).
    BigVehicle,
}

impl Class {
    /// The three DAIR-V2X-I classes, in official order.
    pub const DAIR: [Class; 3] = [Class::Car, Class::Pedestrian, Class::Cyclist];

    /// Parses a class name (case-insensitive).
    pub fn parse(name: &str) -> Option<Class> {
        match name.trim().to_ascii_lowercase().as_str() {
            "car" => Some(Class::Car),
            "pedestrian" => Some(Class::Pedestrian),
            "cyclist" => Some(Class::Cyclist),
            "bus" => Some(Class::Bus),
            "big_vehicle" | "big vehicle" | "bigvehicle" | "big-vehicle" => Some(Class::BigVehicle),
            _ => None,
        }
    }

    /// Name as the official evaluator prints it.
    pub fn name(self) -> &'static str {
        match self {
            Class::Car => "Car",
            Class::Pedestrian => "Pedestrian",
            Class::Cyclist => "Cyclist",
            Class::Bus => "Bus",
            Class::BigVehicle => "Big_Vehicle",
        }
    }

    /// Column in the official min-overlap tables.
    fn column(self) -> usize {
        match self {
            Class::Car => 0,
            Class::Pedestrian => 1,
            Class::Cyclist => 2,
            Class::Bus | Class::BigVehicle => 3,
        }
    }

    /// The ground-truth name counted as "ignore" (neither TP nor FN) for this class.
    fn neighbour(self) -> Option<&'static str> {
        match self {
            Class::Car => Some("van"),
            Class::Pedestrian => Some("person_sitting"),
            _ => None,
        }
    }
}

/// The two official min-overlap sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Overlap {
    /// IoU 0.7 / 0.5 / 0.5 (Car / Ped / Cyc) for every metric.
    Strict,
    /// 2D as strict; bev and 3d at 0.5 / 0.25 / 0.25 (the BEVHeight paper setting).
    Loose,
}

impl Overlap {
    /// Both sets in official order.
    pub const ALL: [Overlap; 2] = [Overlap::Strict, Overlap::Loose];

    /// Key used in the JSON.
    pub fn key(self) -> &'static str {
        match self {
            Overlap::Strict => "strict",
            Overlap::Loose => "loose",
        }
    }

    /// The min overlap for a metric and class (`kitti_eval`'s `overlap_0_7` / `overlap_0_5`,
    /// columns Car, Pedestrian, Cyclist, Bus).
    pub fn min_overlap(self, metric: Metric, class: Class) -> f64 {
        const STRICT: [[f64; 4]; 3] = [[0.7, 0.5, 0.5, 0.7]; 3];
        const LOOSE: [[f64; 4]; 3] = [
            [0.7, 0.5, 0.5, 0.7],
            [0.5, 0.25, 0.25, 0.5],
            [0.5, 0.25, 0.25, 0.5],
        ];
        let table = match self {
            Overlap::Strict => &STRICT,
            Overlap::Loose => &LOOSE,
        };
        table[metric.index()][class.column()]
    }
}

/// Difficulty names, in order (easy, moderate, hard).
pub const DIFFICULTIES: [&str; 3] = ["easy", "moderate", "hard"];

/// Ground-truth state for one class and difficulty (`ignored_gt`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GtState {
    /// Counted (0).
    Valid,
    /// Matched detections are neither TP nor FP; unmatched it is no FN (1).
    Ignored,
    /// Another class: skipped (−1).
    Other,
}

/// Detection state for one class and difficulty (`ignored_dt`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DetState {
    /// Of the class and tall enough (0).
    Valid,
    /// Lower than the minimum height, whatever its class (1).
    Ignored,
    /// Another class (−1).
    Other,
}

/// Output of [`clean_data`] for one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Cleaned {
    /// Number of valid ground-truth objects.
    pub num_valid_gt: usize,
    /// State of each ground-truth object.
    pub gt: Vec<GtState>,
    /// State of each detection.
    pub det: Vec<DetState>,
    /// 2D boxes of the `DontCare` ground-truth entries.
    pub dontcare: Vec<[f64; 4]>,
}

/// The official `clean_data` for one frame, class and difficulty (0 easy, 1 moderate,
/// 2 hard; any other value panics).
pub fn clean_data(
    gt: &[KittiObject],
    det: &[KittiObject],
    class: Class,
    difficulty: usize,
) -> Cleaned {
    let cls = class.name().to_ascii_lowercase();
    let mut out = Cleaned {
        num_valid_gt: 0,
        gt: Vec::with_capacity(gt.len()),
        det: Vec::with_capacity(det.len()),
        dontcare: Vec::new(),
    };
    for g in gt {
        let name = g.name.to_ascii_lowercase();
        let valid_class = if name == cls {
            1
        } else if class.neighbour() == Some(name.as_str()) {
            0
        } else {
            -1
        };
        let ignore = g.occluded > MAX_OCCLUSION[difficulty]
            || g.truncated > MAX_TRUNCATION[difficulty]
            || g.bbox_height() <= MIN_HEIGHT[difficulty];
        let state = if valid_class == 1 && !ignore {
            out.num_valid_gt += 1;
            GtState::Valid
        } else if valid_class == 0 || (ignore && valid_class == 1) {
            GtState::Ignored
        } else {
            GtState::Other
        };
        out.gt.push(state);
        if g.name == "DontCare" {
            out.dontcare.push(g.bbox);
        }
    }
    for d in det {
        let height = d.bbox_height().abs();
        let state = if height < MIN_HEIGHT[difficulty] {
            DetState::Ignored
        } else if d.name.to_ascii_lowercase() == cls {
            DetState::Valid
        } else {
            DetState::Other
        };
        out.det.push(state);
    }
    out
}

/// Overlaps of one frame, `[detection][ground truth]`.
#[derive(Debug, Clone, PartialEq)]
pub struct OverlapMatrix {
    n_gt: usize,
    data: Vec<f64>,
}

impl OverlapMatrix {
    /// Computes every detection × ground-truth overlap of a frame.
    pub fn new(metric: Metric, det: &[KittiObject], gt: &[KittiObject]) -> Self {
        let mut data = Vec::with_capacity(det.len() * gt.len());
        for d in det {
            for g in gt {
                data.push(metric.overlap(d, g));
            }
        }
        Self {
            n_gt: gt.len(),
            data,
        }
    }

    /// Overlap of detection `det` with ground truth `gt`.
    pub fn get(&self, det: usize, gt: usize) -> f64 {
        self.data[det * self.n_gt + gt]
    }
}

/// Counts of [`compute_statistics`].
#[derive(Debug, Clone, PartialEq)]
pub struct Statistics {
    /// True positives.
    pub tp: u64,
    /// False positives (0 in the first pass).
    pub fp: u64,
    /// False negatives.
    pub fn_: u64,
    /// Sum of `(1 + cos Δα) / 2` over TPs; `None` when neither TP nor FP (official −1) or AOS
    /// was not asked for.
    pub similarity: Option<f64>,
    /// Scores of the TP detections, in ground-truth order.
    pub thresholds: Vec<f64>,
}

/// The inputs of [`compute_statistics`] that do not change with the score threshold.
#[derive(Debug, Clone, Copy)]
pub struct FrameInput<'a> {
    /// Overlaps `[det][gt]`.
    pub overlaps: &'a OverlapMatrix,
    /// Ground-truth objects (for alpha).
    pub gt: &'a [KittiObject],
    /// Detections (bbox, alpha, score).
    pub det: &'a [KittiObject],
    /// Output of [`clean_data`].
    pub cleaned: &'a Cleaned,
}

/// The official `compute_statistics_jit` for one frame.
///
/// With `compute_fp = false` (first pass) every GT takes the highest-scoring free detection
/// with overlap > `min_overlap`; the returned thresholds are the scores of the TPs. With
/// `compute_fp = true` detections scoring below `thresh` are dropped, a GT takes the free
/// valid detection of highest overlap (or, failing that, the first ignored one), and FPs,
/// DontCare removals (2D only) and the orientation similarity are counted.
pub fn compute_statistics(
    input: FrameInput<'_>,
    metric: Metric,
    min_overlap: f64,
    thresh: f64,
    compute_fp: bool,
    compute_aos: bool,
) -> Statistics {
    let FrameInput {
        overlaps,
        gt,
        det,
        cleaned,
    } = input;
    let ignored_gt = &cleaned.gt;
    let ignored_det = &cleaned.det;
    let det_size = det.len();
    let mut assigned = vec![false; det_size];
    let below_thresh: Vec<bool> = det.iter().map(|d| compute_fp && d.score < thresh).collect();
    const NO_DETECTION: f64 = -10_000_000.0;
    let (mut tp, mut fp, mut fn_) = (0u64, 0u64, 0u64);
    let mut thresholds = Vec::new();
    let mut deltas = Vec::new();
    for (i, g) in gt.iter().enumerate() {
        if ignored_gt[i] == GtState::Other {
            continue;
        }
        let mut det_idx: Option<usize> = None;
        let mut valid_detection = NO_DETECTION;
        let mut max_overlap = 0.0;
        let mut assigned_ignored_det = false;
        for j in 0..det_size {
            if ignored_det[j] == DetState::Other || assigned[j] || below_thresh[j] {
                continue;
            }
            let overlap = overlaps.get(j, i);
            let score = det[j].score;
            if !compute_fp && overlap > min_overlap && score > valid_detection {
                det_idx = Some(j);
                valid_detection = score;
            } else if compute_fp
                && overlap > min_overlap
                && (overlap > max_overlap || assigned_ignored_det)
                && ignored_det[j] == DetState::Valid
            {
                max_overlap = overlap;
                det_idx = Some(j);
                valid_detection = 1.0;
                assigned_ignored_det = false;
            } else if compute_fp
                && overlap > min_overlap
                && valid_detection == NO_DETECTION
                && ignored_det[j] == DetState::Ignored
            {
                det_idx = Some(j);
                valid_detection = 1.0;
                assigned_ignored_det = true;
            }
        }
        match det_idx {
            None => {
                if ignored_gt[i] == GtState::Valid {
                    fn_ += 1;
                }
            }
            Some(j) if ignored_gt[i] == GtState::Ignored || ignored_det[j] == DetState::Ignored => {
                assigned[j] = true;
            }
            Some(j) => {
                tp += 1;
                thresholds.push(det[j].score);
                if compute_aos {
                    deltas.push(g.alpha - det[j].alpha);
                }
                assigned[j] = true;
            }
        }
    }
    let mut similarity = None;
    if compute_fp {
        for j in 0..det_size {
            if !(assigned[j] || ignored_det[j] != DetState::Valid || below_thresh[j]) {
                fp += 1;
            }
        }
        let mut nstuff = 0u64;
        if metric == Metric::Bbox {
            for dc in &cleaned.dontcare {
                for j in 0..det_size {
                    if assigned[j] || ignored_det[j] != DetState::Valid || below_thresh[j] {
                        continue;
                    }
                    if image_overlap_over_first(&det[j].bbox, dc) > min_overlap {
                        assigned[j] = true;
                        nstuff += 1;
                    }
                }
            }
        }
        fp = fp.saturating_sub(nstuff);
        if compute_aos && (tp > 0 || fp > 0) {
            similarity = Some(deltas.iter().map(|d| (1.0 + d.cos()) / 2.0).sum());
        }
    }
    Statistics {
        tp,
        fp,
        fn_,
        similarity,
        thresholds,
    }
}

/// The official `get_thresholds`: from the TP scores of the first pass, pick up to 41 score
/// thresholds at evenly spaced recall (`num_gt` valid ground-truth objects).
pub fn get_thresholds(scores: &[f64], num_gt: usize) -> Vec<f64> {
    let mut sorted = scores.to_vec();
    sorted.sort_by(|a, b| b.total_cmp(a));
    let n = sorted.len();
    let num_gt = num_gt as f64;
    let mut current_recall = 0.0f64;
    let mut out = Vec::new();
    for (i, &score) in sorted.iter().enumerate() {
        let l_recall = (i + 1) as f64 / num_gt;
        let r_recall = if i < n - 1 {
            (i + 2) as f64 / num_gt
        } else {
            l_recall
        };
        if (r_recall - current_recall) < (current_recall - l_recall) && i < n - 1 {
            continue;
        }
        out.push(score);
        current_recall += 1.0 / (N_SAMPLE_PTS as f64 - 1.0);
    }
    out
}

/// Precision, recall and (optionally) orientation curves of one class, difficulty and
/// min overlap, after the official running maximum from the right.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    /// Score thresholds actually used (at most 41); entries past them are 0.
    pub thresholds: Vec<f64>,
    /// Precision at each of the 41 sample points.
    pub precision: [f64; N_SAMPLE_PTS],
    /// Recall at each of the 41 sample points after the official running maximum (so it is
    /// constant; kept for fidelity, unused by the AP).
    pub recall: [f64; N_SAMPLE_PTS],
    /// Recall at each threshold before the running maximum (for precision–recall plots).
    pub raw_recall: [f64; N_SAMPLE_PTS],
    /// Orientation similarity (AOS numerator over TP+FP) when computed.
    pub aos: Option<[f64; N_SAMPLE_PTS]>,
    /// Number of valid ground-truth objects.
    pub num_valid_gt: usize,
}

/// `np.max` of a slice: NaN propagates (unlike `f64::max`).
fn np_max(values: &[f64]) -> f64 {
    values.iter().copied().fold(f64::NEG_INFINITY, |m, v| {
        if m.is_nan() || v.is_nan() {
            f64::NAN
        } else {
            m.max(v)
        }
    })
}

/// Replaces every entry by the maximum of itself and everything to its right (first `n`).
fn running_max_from_right(values: &mut [f64; N_SAMPLE_PTS], n: usize) {
    for i in 0..n {
        values[i] = np_max(&values[i..]);
    }
}

/// The official `eval_class` for one metric, class, difficulty and min overlap over all
/// frames (`overlaps[f]` are the frame overlaps of `metric`).
pub fn eval_curve(
    frames: &[Frame],
    overlaps: &[OverlapMatrix],
    metric: Metric,
    class: Class,
    difficulty: usize,
    min_overlap: f64,
    compute_aos: bool,
) -> Curve {
    let cleaned: Vec<Cleaned> = frames
        .iter()
        .map(|f| clean_data(&f.gt, &f.pred, class, difficulty))
        .collect();
    let num_valid_gt: usize = cleaned.iter().map(|c| c.num_valid_gt).sum();
    let cleaned_ref = &cleaned;
    let input = move |k: usize| FrameInput {
        overlaps: &overlaps[k],
        gt: &frames[k].gt,
        det: &frames[k].pred,
        cleaned: &cleaned_ref[k],
    };
    // First pass: TP scores by highest score.
    let mut scores = Vec::new();
    for k in 0..frames.len() {
        let s = compute_statistics(input(k), metric, min_overlap, 0.0, false, false);
        scores.extend(s.thresholds);
    }
    let thresholds = get_thresholds(&scores, num_valid_gt);
    // Second pass (`fused_compute_statistics`): counts per threshold by highest overlap.
    let mut pr = vec![[0.0f64; 4]; thresholds.len()];
    for k in 0..frames.len() {
        for (t, &thresh) in thresholds.iter().enumerate() {
            let s = compute_statistics(input(k), metric, min_overlap, thresh, true, compute_aos);
            pr[t][0] += s.tp as f64;
            pr[t][1] += s.fp as f64;
            pr[t][2] += s.fn_ as f64;
            if let Some(sim) = s.similarity {
                pr[t][3] += sim;
            }
        }
    }
    let mut precision = [0.0; N_SAMPLE_PTS];
    let mut recall = [0.0; N_SAMPLE_PTS];
    let mut aos = [0.0; N_SAMPLE_PTS];
    let n = thresholds.len().min(N_SAMPLE_PTS);
    for (i, counts) in pr.iter().take(n).enumerate() {
        let [tp, fp, fn_, sim] = *counts;
        recall[i] = tp / (tp + fn_);
        precision[i] = tp / (tp + fp);
        aos[i] = sim / (tp + fp);
    }
    let raw_recall = recall;
    running_max_from_right(&mut precision, n);
    running_max_from_right(&mut recall, n);
    running_max_from_right(&mut aos, n);
    Curve {
        thresholds,
        precision,
        recall,
        raw_recall,
        aos: compute_aos.then_some(aos),
        num_valid_gt,
    }
}

/// `get_mAP_R40`: mean of the 40 sample points after the first, in percent.
pub fn map_r40(prec: &[f64; N_SAMPLE_PTS]) -> f64 {
    let mut sums = 0.0;
    for p in &prec[1..] {
        sums += p;
    }
    sums / 40.0 * 100.0
}

/// `get_mAP` (11-point): mean of sample points 0, 4, …, 40, in percent.
pub fn map_r11(prec: &[f64; N_SAMPLE_PTS]) -> f64 {
    let mut sums = 0.0;
    for p in prec.iter().step_by(4) {
        sums += p;
    }
    sums / 11.0 * 100.0
}

/// The official AOS switch of `kitti_eval`: some prediction frame has a detection, and the
/// first alpha of some ground-truth frame (scanned in order) is not −10. The official code
/// raises on an empty ground-truth frame here; this one skips it.
pub fn aos_is_computed(frames: &[Frame]) -> bool {
    let pred_alpha = frames.iter().any(|f| !f.pred.is_empty());
    let valid_alpha_gt = frames
        .iter()
        .filter_map(|f| f.gt.first())
        .any(|g| g.alpha != -10.0);
    pred_alpha && valid_alpha_gt
}

/// Curves of every evaluated combination.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// Number of frames evaluated.
    pub num_frames: usize,
    /// The classes, in the order asked for.
    pub classes: Vec<Class>,
    /// Whether AOS was computed (see [`aos_is_computed`]).
    pub has_aos: bool,
    /// `curves[metric][class][difficulty][overlap]`, indices as in [`Metric::ALL`],
    /// `classes`, [`DIFFICULTIES`] and [`Overlap::ALL`].
    pub curves: Vec<Vec<[[Curve; 2]; 3]>>,
}

impl Evaluation {
    /// The curve of one combination.
    pub fn curve(
        &self,
        metric: Metric,
        class: usize,
        difficulty: usize,
        overlap: Overlap,
    ) -> &Curve {
        let k = match overlap {
            Overlap::Strict => 0,
            Overlap::Loose => 1,
        };
        &self.curves[metric.index()][class][difficulty][k]
    }
}

/// Runs the official `kitti_eval` curves (bbox with AOS, bev, 3d; both overlap sets) over
/// `frames`, which must be in the prediction folder's sorted order.
pub fn evaluate(frames: &[Frame], classes: &[Class]) -> Evaluation {
    let has_aos = aos_is_computed(frames);
    let mut curves = Vec::with_capacity(3);
    for metric in Metric::ALL {
        let overlaps: Vec<OverlapMatrix> = frames
            .iter()
            .map(|f| OverlapMatrix::new(metric, &f.pred, &f.gt))
            .collect();
        let aos = has_aos && metric == Metric::Bbox;
        let per_class: Vec<[[Curve; 2]; 3]> = classes
            .iter()
            .map(|&class| {
                std::array::from_fn(|d| {
                    Overlap::ALL.map(|o| {
                        let min = o.min_overlap(metric, class);
                        eval_curve(frames, &overlaps, metric, class, d, min, aos)
                    })
                })
            })
            .collect();
        curves.push(per_class);
    }
    Evaluation {
        num_frames: frames.len(),
        classes: classes.to_vec(),
        has_aos,
        curves,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obj(name: &str, bbox: [f64; 4], x: f64, score: f64) -> KittiObject {
        KittiObject {
            name: name.into(),
            truncated: 0.0,
            occluded: 0.0,
            alpha: 0.0,
            bbox,
            height: 1.5,
            width: 1.8,
            length: 4.0,
            location: [x, 1.5, 20.0],
            rotation_y: 0.0,
            score,
        }
    }

    #[test]
    fn thresholds_one_gt_one_tp() {
        assert_eq!(get_thresholds(&[0.9], 1), vec![0.9]);
        assert!(get_thresholds(&[], 0).is_empty());
        // 40 GTs all found: every score is a threshold.
        let scores: Vec<f64> = (0..40).map(|i| i as f64 / 40.0).collect();
        assert_eq!(get_thresholds(&scores, 40).len(), 40);
        // 80 GTs, 80 TPs: every other score, plus the last.
        let scores: Vec<f64> = (0..80).map(|i| i as f64 / 80.0).collect();
        let t = get_thresholds(&scores, 80);
        assert!(t.len() <= N_SAMPLE_PTS, "{}", t.len());
        assert_eq!(t[0], 79.0 / 80.0);
    }

    #[test]
    fn difficulty_and_ignore_rules() {
        let mut van = obj("Van", [0., 0., 10., 100.], 0., 0.);
        van.occluded = 0.0;
        let mut tall = obj("Car", [0., 0., 10., 100.], 0., 0.);
        tall.occluded = 1.0;
        let short = obj("Car", [0., 0., 10., 40.], 0., 0.); // height 40: not > 40
        let dc = obj("DontCare", [5., 5., 50., 50.], 0., 0.);
        let ped = obj("Pedestrian", [0., 0., 10., 100.], 0., 0.);
        let gt = [van, tall, short, dc, ped];
        let det = [
            obj("Car", [0., 0., 10., 39.], 0., 0.9),
            obj("car", [0., 0., 10., 60.], 0., 0.8),
            obj("Pedestrian", [0., 0., 10., 60.], 0., 0.7),
            obj("Pedestrian", [0., 0., 10., 30.], 0., 0.7),
        ];
        let easy = clean_data(&gt, &det, Class::Car, 0);
        use DetState as D;
        use GtState as G;
        assert_eq!(
            easy.gt,
            [G::Ignored, G::Ignored, G::Ignored, G::Other, G::Other]
        );
        assert_eq!(easy.num_valid_gt, 0);
        assert_eq!(easy.det, [D::Ignored, D::Valid, D::Other, D::Ignored]);
        assert_eq!(easy.dontcare, vec![[5., 5., 50., 50.]]);
        let moderate = clean_data(&gt, &det, Class::Car, 1);
        assert_eq!(moderate.gt[..3], [G::Ignored, G::Valid, G::Valid]);
        assert_eq!(moderate.num_valid_gt, 2);
        // At 25 px the 39 px Car counts and the 30 px Pedestrian is another class.
        assert_eq!(moderate.det, [D::Valid, D::Valid, D::Other, D::Other]);
    }

    #[test]
    fn two_pass_matching() {
        // One GT, two detections overlapping it: 0.9 with lower IoU, 0.8 with higher.
        let gt = [obj("Car", [0., 0., 100., 100.], 0.0, 0.0)];
        let det = [
            obj("Car", [0., 0., 100., 80.], 0.0, 0.9),
            obj("Car", [0., 0., 100., 95.], 0.0, 0.8),
        ];
        let ov = OverlapMatrix::new(Metric::Bbox, &det, &gt);
        let cleaned = clean_data(&gt, &det, Class::Car, 0);
        let input = FrameInput {
            overlaps: &ov,
            gt: &gt,
            det: &det,
            cleaned: &cleaned,
        };
        let first = compute_statistics(input, Metric::Bbox, 0.7, 0.0, false, false);
        assert_eq!(first.thresholds, vec![0.9]);
        assert_eq!((first.tp, first.fp, first.fn_), (1, 0, 0));
        let second = compute_statistics(input, Metric::Bbox, 0.7, 0.9, true, false);
        // At threshold 0.9 only the first detection is left.
        assert_eq!((second.tp, second.fp, second.fn_), (1, 0, 0));
        let second = compute_statistics(input, Metric::Bbox, 0.7, 0.5, true, true);
        // Both are left; the GT takes the higher overlap, the other one is an FP.
        assert_eq!((second.tp, second.fp, second.fn_), (1, 1, 0));
        assert_eq!(second.similarity, Some(1.0));
    }

    #[test]
    fn dontcare_removes_fp_in_2d_only() {
        let gt = [obj("DontCare", [0., 0., 100., 100.], 0.0, 0.0)];
        let det = [obj("Car", [10., 10., 90., 90.], 0.0, 0.9)];
        let cleaned = clean_data(&gt, &det, Class::Car, 0);
        for (metric, fp) in [(Metric::Bbox, 0), (Metric::Bev, 1)] {
            let ov = OverlapMatrix::new(metric, &det, &gt);
            let input = FrameInput {
                overlaps: &ov,
                gt: &gt,
                det: &det,
                cleaned: &cleaned,
            };
            let s = compute_statistics(input, metric, 0.7, 0.5, true, false);
            assert_eq!(s.fp, fp, "{metric:?}");
        }
    }

    #[test]
    fn ap_functions() {
        let mut prec = [0.0; N_SAMPLE_PTS];
        prec[0] = 1.0;
        assert_eq!(map_r40(&prec), 0.0);
        assert!((map_r11(&prec) - 100.0 / 11.0).abs() < 1e-12);
        let ones = [1.0; N_SAMPLE_PTS];
        assert!((map_r40(&ones) - 100.0).abs() < 1e-12);
        assert!((map_r11(&ones) - 100.0).abs() < 1e-12);
    }

    #[test]
    fn np_max_propagates_nan() {
        assert!(np_max(&[1.0, f64::NAN, 0.0]).is_nan());
        assert_eq!(np_max(&[0.2, 0.5, 0.1]), 0.5);
    }
}
