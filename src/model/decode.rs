//! CenterPoint box decoding and circle NMS on host memory.
//!
//! mmdet3d v0.18.1 `CenterPointBBoxCoder.decode` + `CenterHead.get_bboxes` (nms_type
//! `circle`) + `circle_nms`:
//!
//! 1. score = σ(heatmap), dims = exp(dim);
//! 2. top-`max_num` per class over H·W, then top-`max_num` over all class candidates;
//! 3. `x = (col + reg₀)·osf·vx + x₀`, `y = (row + reg₁)·osf·vy + y₀`, yaw = atan2(sin, cos);
//! 4. keep score > threshold (strict) and centre inside `post_center_range` (inclusive);
//! 5. greedy circle NMS by score with squared distance ≤ `min_radius[task]`, keep ≤ `post_max`;
//! 6. merge tasks in order, global label = task offset + class, z → bottom (z − h/2).
//!
//! Ties: both top-K steps and the NMS order are stable, the lower flat index first (torch's
//! CPU order on exact ties is unspecified; exact float ties are not expected from real maps).

use super::config::DecodeConfig;

/// Host copy of one task's raw head maps for one image (channel-major `c·H·W + row·W + col`).
#[derive(Debug, Clone)]
pub struct TaskMaps {
    /// Map height (rows, y).
    pub height: usize,
    /// Map width (columns, x).
    pub width: usize,
    /// Classes of the task.
    pub num_classes: usize,
    /// Heatmap logits `[num_classes, H, W]`.
    pub heatmap: Vec<f32>,
    /// `[2, H, W]`.
    pub reg: Vec<f32>,
    /// `[1, H, W]`.
    pub z: Vec<f32>,
    /// log dims `[3, H, W]`.
    pub dim: Vec<f32>,
    /// (sin, cos) `[2, H, W]`.
    pub rot: Vec<f32>,
    /// `[2, H, W]`.
    pub vel: Vec<f32>,
}

/// One decoded box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// `[x, y, z, d0, d1, d2, yaw, vx, vy]`: z is the centre before [`decode`]'s merge and the
    /// bottom after it; dims are the network's (w, l, h) order.
    pub bbox: [f32; 9],
    /// Sigmoid score.
    pub score: f32,
    /// Class label: task-local from [`decode_task`], global from [`decode`].
    pub label: usize,
    /// Task index.
    pub task: usize,
    /// Length of the raw heading vector `(sin, cos)` the yaw is the angle of: below 1 the yaw
    /// is ill-conditioned (a map error `ε` turns it by up to `ε / heading_norm` rad).
    pub heading_norm: f32,
}

/// Logistic sigmoid in f32.
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Indices of the `k` largest values, sorted descending; ties keep the lower index first.
pub fn top_k(values: &[f32], k: usize) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..values.len()).collect();
    // Stable sort by descending value: equal values keep ascending index order.
    idx.sort_by(|&a, &b| values[b].total_cmp(&values[a]));
    idx.truncate(k);
    idx
}

/// Decodes one task before NMS: top-K, box regression, score and range filters.
///
/// Returned boxes are in descending score order with task-local labels and centre z.
pub fn decode_task(maps: &TaskMaps, cfg: &DecodeConfig, task: usize) -> Vec<Detection> {
    let hw = maps.height * maps.width;
    let k = cfg.max_num;
    // Step 1: top-K per class. Candidates are (score, class, pixel).
    let mut cand_scores = Vec::new();
    let mut cand = Vec::new();
    for cls in 0..maps.num_classes {
        let scores: Vec<f32> = maps.heatmap[cls * hw..(cls + 1) * hw]
            .iter()
            .map(|&x| sigmoid(x))
            .collect();
        for pixel in top_k(&scores, k) {
            cand_scores.push(scores[pixel]);
            cand.push((cls, pixel));
        }
    }
    // Step 2: top-K over all class candidates, in class-major order.
    let osf = cfg.out_size_factor as f32;
    let [pcr_lo, pcr_hi] = [&cfg.post_center_range[..3], &cfg.post_center_range[3..]];
    top_k(&cand_scores, k)
        .into_iter()
        .filter_map(|c| {
            let (cls, pixel) = cand[c];
            let score = cand_scores[c];
            let at = |map: &[f32], ch: usize| map[ch * hw + pixel];
            let xs = (pixel % maps.width) as f32 + at(&maps.reg, 0);
            let ys = (pixel / maps.width) as f32 + at(&maps.reg, 1);
            let x = xs * osf * cfg.voxel_size[0] + cfg.pc_range[0];
            let y = ys * osf * cfg.voxel_size[1] + cfg.pc_range[1];
            let bbox = [
                x,
                y,
                at(&maps.z, 0),
                at(&maps.dim, 0).exp(),
                at(&maps.dim, 1).exp(),
                at(&maps.dim, 2).exp(),
                at(&maps.rot, 0).atan2(at(&maps.rot, 1)),
                at(&maps.vel, 0),
                at(&maps.vel, 1),
            ];
            let inside = (0..3).all(|i| bbox[i] >= pcr_lo[i] && bbox[i] <= pcr_hi[i]);
            (score > cfg.score_threshold && inside).then_some(Detection {
                bbox,
                score,
                label: cls,
                task,
                heading_norm: at(&maps.rot, 0).hypot(at(&maps.rot, 1)),
            })
        })
        .collect()
}

/// Greedy circle NMS (mmdet3d `circle_nms`): returns kept indices into `dets`, best first.
///
/// Box j is suppressed by a kept box i when `(xi − xj)² + (yi − yj)² ≤ thresh` (m²).
pub fn circle_nms(dets: &[Detection], thresh: f32, post_max: usize) -> Vec<usize> {
    let scores: Vec<f32> = dets.iter().map(|d| d.score).collect();
    let order = top_k(&scores, dets.len());
    let mut suppressed = vec![false; dets.len()];
    let mut keep = Vec::new();
    for (oi, &i) in order.iter().enumerate() {
        if suppressed[i] {
            continue;
        }
        keep.push(i);
        for &j in &order[oi + 1..] {
            if suppressed[j] {
                continue;
            }
            let dx = dets[i].bbox[0] - dets[j].bbox[0];
            let dy = dets[i].bbox[1] - dets[j].bbox[1];
            if dx * dx + dy * dy <= thresh {
                suppressed[j] = true;
            }
        }
    }
    keep.truncate(post_max);
    keep
}

/// Full decode of one image: per task [`decode_task`] and [`circle_nms`], then the merge
/// (global labels, bottom-centre z), tasks in order.
///
/// # Panics
/// If `cfg.min_radius` has fewer entries than `tasks`.
pub fn decode(tasks: &[TaskMaps], cfg: &DecodeConfig) -> Vec<Detection> {
    let mut out = Vec::new();
    let mut offset = 0;
    for (t, maps) in tasks.iter().enumerate() {
        let dets = decode_task(maps, cfg, t);
        for i in circle_nms(&dets, cfg.min_radius[t], cfg.post_max_size) {
            let mut d = dets[i];
            d.label += offset;
            d.bbox[2] -= d.bbox[5] * 0.5;
            out.push(d);
        }
        offset += maps.num_classes;
    }
    out
}

#[cfg(test)]
pub(crate) mod test_maps {
    //! Hand-made 16×16 head maps for the decoding and view-averaging tests.

    use super::TaskMaps;
    use crate::model::config::DecodeConfig;

    /// The official decoding settings over a grid starting at `y_min` (0.2 m voxels, head
    /// stride 4: 0.8 m per map cell).
    pub(crate) fn decode_config(y_min: f32) -> DecodeConfig {
        DecodeConfig {
            max_num: 500,
            score_threshold: 0.1,
            post_center_range: [0.0, -61.2, -10.0, 122.4, 61.2, 10.0],
            out_size_factor: 4,
            voxel_size: [0.2, 0.2],
            pc_range: [0.0, y_min],
            min_radius: vec![4.0, 0.175],
            post_max_size: 83,
        }
    }

    /// Map rows.
    pub(crate) const H: usize = 16;
    /// Map columns.
    pub(crate) const W: usize = 16;

    /// Empty maps: every heatmap logit −10 (score 4.5e−5), dims log 1 = 0, rot (0, 1).
    pub(crate) fn maps(num_classes: usize) -> TaskMaps {
        let hw = H * W;
        let mut rot = vec![0.0; 2 * hw];
        rot[hw..].fill(1.0);
        TaskMaps {
            height: H,
            width: W,
            num_classes,
            heatmap: vec![-10.0; num_classes * hw],
            reg: vec![0.0; 2 * hw],
            z: vec![0.0; hw],
            dim: vec![0.0; 3 * hw],
            rot,
            vel: vec![0.0; 2 * hw],
        }
    }

    /// Sets channel `ch` at (`row`, `col`) of a `[C, H, W]` map.
    pub(crate) fn set(m: &mut [f32], ch: usize, row: usize, col: usize, v: f32) {
        m[ch * H * W + row * W + col] = v;
    }
}

#[cfg(test)]
mod tests {
    use super::test_maps::{H, W, decode_config, maps, set};
    use super::*;

    fn cfg() -> DecodeConfig {
        decode_config(-51.2)
    }

    #[test]
    fn decode_known_peak_gives_known_box() {
        let mut m = maps(1);
        let (row, col) = (5, 7);
        set(&mut m.heatmap, 0, row, col, 2.0);
        set(&mut m.reg, 0, row, col, 0.25);
        set(&mut m.reg, 1, row, col, 0.5);
        set(&mut m.z, 0, row, col, -1.0);
        for (c, v) in [1.8f32, 4.2, 1.5].iter().enumerate() {
            set(&mut m.dim, c, row, col, v.ln());
        }
        set(&mut m.rot, 0, row, col, 1.0);
        set(&mut m.rot, 1, row, col, 0.0);
        set(&mut m.vel, 0, row, col, 0.3);
        let dets = decode(&[m], &cfg());
        assert_eq!(dets.len(), 1);
        let d = dets[0];
        let want_x = (7.25f32) * 0.8;
        let want_y = 5.5f32 * 0.8 - 51.2;
        assert!(
            (d.bbox[0] - want_x).abs() < 1e-5 && (d.bbox[1] - want_y).abs() < 1e-5,
            "{d:?}"
        );
        assert!(
            (d.bbox[2] - (-1.0 - 0.75)).abs() < 1e-5,
            "z is the bottom: {d:?}"
        );
        assert!((d.bbox[3] - 1.8).abs() < 1e-5 && (d.bbox[4] - 4.2).abs() < 1e-5);
        assert!((d.bbox[6] - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
        assert!((d.bbox[7] - 0.3).abs() < 1e-7);
        assert!((d.score - sigmoid(2.0)).abs() < 1e-7);
        assert_eq!((d.label, d.task), (0, 0));
    }

    #[test]
    fn circle_nms_suppresses_within_radius_only() {
        // Task 0 has radius² 4 m²: cells 1 apart are 0.8 m apart (0.64 ≤ 4) → suppressed;
        // cells 4 apart are 3.2 m (10.24 > 4) → kept.
        let mut m = maps(1);
        set(&mut m.heatmap, 0, 4, 4, 3.0);
        set(&mut m.heatmap, 0, 4, 5, 2.0); // within radius of the stronger peak
        set(&mut m.heatmap, 0, 4, 8, 1.0); // outside
        let dets = decode(&[m], &cfg());
        let cols: Vec<f32> = dets.iter().map(|d| d.bbox[0] / 0.8).collect();
        assert_eq!(dets.len(), 2, "{dets:?}");
        assert!((cols[0] - 4.0).abs() < 1e-4 && (cols[1] - 8.0).abs() < 1e-4);
    }

    #[test]
    fn circle_nms_boundary_is_inclusive_squared_distance() {
        let det = |x: f32, score: f32| Detection {
            bbox: [x, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0],
            score,
            label: 0,
            task: 0,
            heading_norm: 1.0,
        };
        // Distance exactly 2 m → squared 4 → suppressed at thresh 4 (≤), kept at thresh 3.99.
        let dets = [det(0.0, 0.9), det(2.0, 0.8)];
        assert_eq!(circle_nms(&dets, 4.0, 83), vec![0]);
        assert_eq!(circle_nms(&dets, 3.99, 83), vec![0, 1]);
        // A radius of 2 m (not squared) would be wrong: 1.5 m apart survives thresh 2 m².
        let dets = [det(0.0, 0.9), det(1.5, 0.8)];
        assert_eq!(circle_nms(&dets, 2.0, 83), vec![0, 1]);
        assert_eq!(circle_nms(&dets, 2.0, 1), vec![0], "post_max truncates");
    }

    #[test]
    fn top_k_is_descending_and_stable_on_ties() {
        let v = [0.5, 0.9, 0.5, 0.1, 0.9];
        assert_eq!(top_k(&v, 3), vec![1, 4, 0]);
        assert_eq!(top_k(&v, 10), vec![1, 4, 0, 2, 3]);
    }

    #[test]
    fn top_k_limits_candidates_before_threshold() {
        // 20 peaks, max_num 5: only the 5 best survive even though all pass the threshold.
        let mut m = maps(1);
        for i in 0..20 {
            set(&mut m.heatmap, 0, i % H, (3 * i) % W, 1.0 + i as f32 * 0.01);
        }
        let mut c = cfg();
        c.max_num = 5;
        let dets = decode_task(&m, &c, 0);
        assert_eq!(dets.len(), 5);
        assert!(dets.windows(2).all(|w| w[0].score >= w[1].score));
        assert!((dets[0].score - sigmoid(1.19)).abs() < 1e-6);
    }

    #[test]
    fn score_threshold_is_strict_and_range_inclusive() {
        let mut m = maps(2);
        // logit 0 → 0.5; logit ln(1/9) → exactly 0.1 in exact arithmetic; check strictness with
        // a score just below and just above instead of relying on rounding.
        set(&mut m.heatmap, 0, 1, 1, -2.2); // σ = 0.0998 < 0.1 → dropped
        set(&mut m.heatmap, 1, 2, 2, -2.19); // σ = 0.1007 > 0.1 → kept, label 1
        // Centre exactly on the x_min range edge (x = 0) is inside; z above z_max is outside.
        set(&mut m.heatmap, 0, 3, 0, 1.0);
        set(&mut m.heatmap, 0, 6, 9, 1.0);
        set(&mut m.z, 0, 6, 9, 10.5);
        let dets = decode_task(&m, &cfg(), 0);
        let got: Vec<(usize, f32)> = dets.iter().map(|d| (d.label, d.bbox[0])).collect();
        assert_eq!(got.len(), 2, "{got:?}");
        assert_eq!(got[0], (0, 0.0), "x = 0 on the inclusive boundary");
        assert_eq!(got[1].0, 1);
    }

    #[test]
    fn merge_offsets_labels_by_task() {
        let mut a = maps(1);
        set(&mut a.heatmap, 0, 2, 2, 1.0);
        let mut b = maps(2);
        set(&mut b.heatmap, 1, 9, 9, 1.0);
        let dets = decode(&[a, b], &cfg());
        let labels: Vec<(usize, usize)> = dets.iter().map(|d| (d.task, d.label)).collect();
        assert_eq!(labels, vec![(0, 0), (1, 2)]);
    }
}
