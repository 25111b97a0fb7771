//! CenterPoint training targets, as mmdet3d v0.18.1 `CenterHead.get_targets_single` (BEVHeight
//! `BEVHeightHead` and BEVDepth `BEVDepthHead` use it unchanged).
//!
//! Per task and per ground-truth box `[x, y, z, d0, d1, d2, yaw, vx, vy]` (centre z; dims in the
//! network's `(w, l, h)` order, spec §4.4), in head-map cells of `osf · voxel_size` metres:
//!
//! ```text
//! w_c, l_c   = d0 / vx / osf, d1 / vy / osf            skip the box unless both > 0
//! radius     = max(min_radius, int(gaussian_radius((l_c, w_c), min_overlap)))
//! centre     = ((x − pc_x) / vx / osf, (y − pc_y) / vy / osf)   (f32)
//! centre_int = centre as i32 (truncation)              skip unless inside the map
//! heatmap[cls] = max(heatmap[cls], gaussian(centre_int, radius))   σ = (2r + 1) / 6
//! ind        = y_int · W + x_int
//! anno_box   = [cx − x_int, cy − y_int, z, ln d0, ln d1, ln d2, sin yaw, cos yaw, vx, vy]
//! ```
//! Boxes of one task are visited class by class (all boxes of the task's first class, then the
//! second), and only the first `max_objs` of them can be targets, as in the official loop.

use super::TrainError;
use super::height_labels::HeightRule;
use crate::model::ModelConfig;

/// The official CenterPoint `code_weights` of the 10 regression channels.
pub const OFFICIAL_CODE_WEIGHTS: [f32; 10] = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5, 0.5];

/// Target-assignment parameters (the official `train_cfg` of the head).
#[derive(Debug, Clone, PartialEq)]
pub struct TargetConfig {
    /// Head-map width (cells along x, `grid_size[0] / out_size_factor`).
    pub width: usize,
    /// Head-map height (cells along y).
    pub height: usize,
    /// `[vx, vy]` voxel size, metres.
    pub voxel_size: [f32; 2],
    /// Voxels per head-map cell.
    pub out_size_factor: usize,
    /// `[x_min, y_min]` of the point-cloud range, metres.
    pub pc_range: [f32; 2],
    /// `gaussian_overlap` (0.1 in BEVHeight).
    pub gaussian_overlap: f32,
    /// `min_radius` in cells (2 in BEVHeight).
    pub min_radius: i32,
    /// `max_objs · dense_reg` (500 in BEVHeight).
    pub max_objs: usize,
    /// Regression weights of `[reg(2), z, dim(3), rot(2), vel(2)]`.
    pub code_weights: [f32; 10],
    /// Class names of every task, in heatmap channel order.
    pub tasks: Vec<Vec<String>>,
    /// Weight of the height loss (the height distribution against each frame's
    /// `height/{id}.png`, see [`height_labels`](super::height_labels)); `None`: no height loss,
    /// as the official DAIR-V2X-I recipe (which has no LiDAR heights).
    pub height_loss: Option<f32>,
    /// Which height each feature cell is trained towards.
    pub height_rule: HeightRule,
}

impl TargetConfig {
    /// The official targets for a model: map size and metres per cell from the BEV grid, which
    /// must agree with the decoder's `out_size_factor · voxel_size` and `pc_range` (the official
    /// `train_cfg` and `bbox_coder` share these values).
    ///
    /// # Errors
    /// [`TrainError::Config`] naming the decoder field that disagrees with the grid.
    pub fn from_model(cfg: &ModelConfig) -> Result<Self, TrainError> {
        let d = &cfg.decode;
        let osf = d.out_size_factor as f64;
        for (axis, grid, vs, lo) in [
            ("x", &cfg.grid.x, d.voxel_size[0], d.pc_range[0]),
            ("y", &cfg.grid.y, d.voxel_size[1], d.pc_range[1]),
        ] {
            let cell = f64::from(vs) * osf;
            if (cell - grid[2]).abs() > 1e-4 {
                return Err(TrainError::Config(format!(
                    "decode.out_size_factor × decode.voxel_size ({cell} m along {axis}) must \
                     equal the BEV grid step {} m: the head map is the BEV grid",
                    grid[2]
                )));
            }
            let official = crate::geometry::Axis::new(grid[0], grid[1], grid[2]).cells();
            let epsilon = ((grid[1] - grid[0]) / grid[2] + 1e-6).floor() as usize;
            if official != epsilon {
                return Err(TrainError::Config(format!(
                    "grid.{axis} {grid:?}: (hi − lo) / step is {} in f64, which the official \
                     int() truncates to {official} cells; pick bounds that divide exactly",
                    (grid[1] - grid[0]) / grid[2]
                )));
            }
            if (f64::from(lo) - grid[0]).abs() > 1e-4 {
                return Err(TrainError::Config(format!(
                    "decode.pc_range {axis} = {lo} must equal the grid's lower bound {}",
                    grid[0]
                )));
            }
        }
        Ok(Self {
            width: cfg.grid.nx(),
            height: cfg.grid.ny(),
            voxel_size: d.voxel_size,
            out_size_factor: d.out_size_factor,
            pc_range: d.pc_range,
            gaussian_overlap: 0.1,
            min_radius: 2,
            max_objs: 500,
            code_weights: OFFICIAL_CODE_WEIGHTS,
            tasks: cfg
                .head
                .tasks
                .iter()
                .map(|t| t.class_names.clone())
                .collect(),
            height_loss: None,
            height_rule: HeightRule::Lowest,
        })
    }

    /// `(task, channel)` of a class name, or `None` when no task detects it.
    pub fn slot_of(&self, class: &str) -> Option<(usize, usize)> {
        self.tasks
            .iter()
            .enumerate()
            .find_map(|(t, names)| names.iter().position(|n| n == class).map(|c| (t, c)))
    }
}

/// One ground-truth box in the road (virtual-LiDAR) frame, as the head is trained on it.
#[derive(Debug, Clone, PartialEq)]
pub struct GtBox {
    /// nuScenes-style class name (`car`, `truck`, …).
    pub class: String,
    /// `[x, y, z_centre, w, l, h, yaw, vx, vy]`: the network's `(w, l, h)` dim order.
    pub bbox: [f32; 9],
}

impl GtBox {
    /// A box from its geometric centre, true length/width/height and yaw (DAIR label fields).
    pub fn new(class: &str, centre: [f64; 3], l: f64, w: f64, h: f64, yaw: f64) -> Self {
        let f = |v: f64| v as f32;
        Self {
            class: class.to_string(),
            bbox: [
                f(centre[0]),
                f(centre[1]),
                f(centre[2]),
                f(w),
                f(l),
                f(h),
                f(yaw),
                0.0,
                0.0,
            ],
        }
    }
}

/// The targets of one task for one image.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskTargets {
    /// Classes of the task (heatmap channels).
    pub num_classes: usize,
    /// Gaussian heatmap `[num_classes, H, W]`, channel-major.
    pub heatmap: Vec<f32>,
    /// Flat cell `y · W + x` of every assigned box (the official `ind` where `mask` is 1).
    pub ind: Vec<usize>,
    /// Regression target of every assigned box (the official `anno_box` rows where `mask` is 1).
    pub anno: Vec<[f32; 10]>,
}

/// mmdet3d `gaussian_radius((height, width), min_overlap)`: the smallest of the three CornerNet
/// radii (each root divided by 2, as the mmdet3d code has it).
pub fn gaussian_radius(height: f32, width: f32, min_overlap: f32) -> f32 {
    let (a1, b1) = (1.0f32, height + width);
    let c1 = width * height * (1.0 - min_overlap) / (1.0 + min_overlap);
    let r1 = (b1 + (b1 * b1 - 4.0 * a1 * c1).sqrt()) / 2.0;
    let (a2, b2) = (4.0f32, 2.0 * (height + width));
    let c2 = (1.0 - min_overlap) * width * height;
    let r2 = (b2 + (b2 * b2 - 4.0 * a2 * c2).sqrt()) / 2.0;
    let (a3, b3) = (4.0 * min_overlap, -2.0 * min_overlap * (height + width));
    let c3 = (min_overlap - 1.0) * width * height;
    let r3 = (b3 + (b3 * b3 - 4.0 * a3 * c3).sqrt()) / 2.0;
    r1.min(r2).min(r3)
}

/// mmdet3d `gaussian_2d((d, d), sigma = d / 6)` with `d = 2r + 1`, row-major `d × d`: values
/// below `f64::EPSILON · max` are zeroed.
pub fn gaussian_2d(radius: usize) -> Vec<f64> {
    let d = 2 * radius + 1;
    let sigma = d as f64 / 6.0;
    let m = radius as f64;
    let mut g: Vec<f64> = (0..d * d)
        .map(|i| {
            let (y, x) = ((i / d) as f64 - m, (i % d) as f64 - m);
            (-(x * x + y * y) / (2.0 * sigma * sigma)).exp()
        })
        .collect();
    let max = g.iter().copied().fold(0.0, f64::max);
    for v in &mut g {
        if *v < f64::EPSILON * max {
            *v = 0.0;
        }
    }
    g
}

/// mmdet3d `draw_heatmap_gaussian`: element-wise max of a radius-`r` gaussian centred on cell
/// `(x, y)` into one `height × width` channel, clipped at the map edges.
pub fn draw_heatmap_gaussian(
    channel: &mut [f32],
    width: usize,
    height: usize,
    (x, y): (usize, usize),
    radius: usize,
) {
    let g = gaussian_2d(radius);
    let d = 2 * radius + 1;
    let (left, right) = (x.min(radius), (width - x).min(radius + 1));
    let (top, bottom) = (y.min(radius), (height - y).min(radius + 1));
    for dy in 0..top + bottom {
        let (row, grow) = (y - top + dy, radius - top + dy);
        for dx in 0..left + right {
            let (col, gcol) = (x - left + dx, radius - left + dx);
            let v = g[grow * d + gcol] as f32;
            let cell = &mut channel[row * width + col];
            if v > *cell {
                *cell = v;
            }
        }
    }
}

/// Builds the targets of every task for one image.
pub fn build_targets(boxes: &[GtBox], cfg: &TargetConfig) -> Vec<TaskTargets> {
    let (w, h) = (cfg.width, cfg.height);
    let osf = cfg.out_size_factor as f32;
    cfg.tasks
        .iter()
        .enumerate()
        .map(|(t, names)| {
            let mut out = TaskTargets {
                num_classes: names.len(),
                heatmap: vec![0.0; names.len() * w * h],
                ind: Vec::new(),
                anno: Vec::new(),
            };
            // The official task split: class by class, in the task's channel order.
            let task_boxes = names.iter().enumerate().flat_map(|(c, name)| {
                boxes
                    .iter()
                    .filter(move |b| &b.class == name)
                    .map(move |b| (c, b))
            });
            for (c, b) in task_boxes.take(cfg.max_objs) {
                debug_assert_eq!(cfg.slot_of(&b.class).map(|s| s.0), Some(t));
                let [x, y, z, d0, d1, d2, yaw, vx, vy] = b.bbox;
                let width_c = d0 / cfg.voxel_size[0] / osf;
                let length_c = d1 / cfg.voxel_size[1] / osf;
                if !(width_c > 0.0 && length_c > 0.0) {
                    continue;
                }
                let radius = gaussian_radius(length_c, width_c, cfg.gaussian_overlap) as i32;
                let radius = radius.max(cfg.min_radius) as usize;
                let cx = (x - cfg.pc_range[0]) / cfg.voxel_size[0] / osf;
                let cy = (y - cfg.pc_range[1]) / cfg.voxel_size[1] / osf;
                if !(cx.is_finite() && cy.is_finite()) {
                    continue;
                }
                // torch `.to(int32)` truncates toward zero.
                let (xi, yi) = (cx as i64, cy as i64);
                if !(0..w as i64).contains(&xi) || !(0..h as i64).contains(&yi) {
                    continue;
                }
                let (xi, yi) = (xi as usize, yi as usize);
                let channel = &mut out.heatmap[c * w * h..(c + 1) * w * h];
                draw_heatmap_gaussian(channel, w, h, (xi, yi), radius);
                out.ind.push(yi * w + xi);
                out.anno.push([
                    cx - xi as f32,
                    cy - yi as f32,
                    z,
                    d0.ln(),
                    d1.ln(),
                    d2.ln(),
                    yaw.sin(),
                    yaw.cos(),
                    vx,
                    vy,
                ]);
            }
            out
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::decode::{TaskMaps, decode_task};

    /// The official R50 DAIR setup: 128×128 cells of 0.8 m, x from 0, y from −51.2.
    fn cfg() -> TargetConfig {
        TargetConfig::from_model(&ModelConfig::r50_dair_v2x_102()).expect("official targets")
    }

    #[test]
    fn official_preset_gives_the_official_train_cfg() {
        let c = cfg();
        assert_eq!((c.width, c.height, c.out_size_factor), (128, 128, 4));
        assert_eq!(c.voxel_size, [0.2, 0.2]);
        assert_eq!(c.pc_range, [0.0, -51.2]);
        assert_eq!(c.slot_of("car"), Some((0, 0)));
        assert_eq!(c.slot_of("bicycle"), Some((4, 1)));
        assert_eq!(c.slot_of("pedestrian"), Some((5, 0)));
        assert_eq!(c.slot_of("van"), None);
    }

    #[test]
    fn gaussian_radius_matches_a_hand_computed_value() {
        // A 1.8 × 4.5 m car: w_c = 1.8 / 0.8 = 2.25, l_c = 4.5 / 0.8 = 5.625, overlap 0.1.
        // r1 = (7.875 + √(7.875² − 4·12.65625·0.9/1.1)) / 2 = (7.875 + √20.5938) / 2 = 6.2066
        // r2 = (15.75 + √(15.75² − 16·0.9·12.65625)) / 2 = (15.75 + √65.8125) / 2 = 11.9313
        // r3 = (−1.575 + √(1.575² + 1.6·0.9·12.65625)) / 2 = (−1.575 + √20.7056) / 2 = 1.4876
        let r = gaussian_radius(5.625, 2.25, 0.1);
        assert!((r - 1.4876).abs() < 1e-3, "{r}");
        // int(1.4876) = 1 → the minimum radius 2 applies.
        let mut c = cfg();
        let b = GtBox::new("car", [20.0, 0.0, -1.0], 4.5, 1.8, 1.5, 0.0);
        let t = &build_targets(&[b], &c)[0];
        let nonzero = t.heatmap.iter().filter(|&&v| v > 0.0).count();
        assert_eq!(nonzero, 25, "radius 2 → a 5×5 blob");
        // A bus 12 × 2.5 m: w_c 3.125, l_c 15 → r3 = (−3.625 + √(13.1406 + 67.5)) / 2 = 2.6775.
        let r = gaussian_radius(15.0, 3.125, 0.1);
        assert!((r - 2.6775).abs() < 1e-3, "{r}");
        c.min_radius = 0;
        let b = GtBox::new("car", [20.0, 0.0, -1.0], 12.0, 2.5, 3.0, 0.0);
        let t = &build_targets(&[b], &c)[0];
        let nonzero = t.heatmap.iter().filter(|&&v| v > 0.0).count();
        assert_eq!(nonzero, 25, "int(2.678) = 2 → 5×5");
    }

    #[test]
    fn box_gives_peak_one_at_its_cell_and_gaussian_falloff() {
        let c = cfg();
        // x = 40.5 m → 50.625 cells → column 50; y = −10.1 → (41.1 / 0.8) = 51.375 → row 51.
        let b = GtBox::new("pedestrian", [40.5, -10.1, -1.2], 0.6, 0.6, 1.7, 0.3);
        let tasks = build_targets(&[b], &c);
        let t = &tasks[5];
        let (w, h) = (c.width, c.height);
        let hm = &t.heatmap[..w * h]; // channel 0 = pedestrian
        let peak = hm
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .expect("map");
        assert_eq!(peak.0, 51 * w + 50);
        assert_eq!(*peak.1, 1.0);
        assert_eq!(hm.iter().filter(|&&v| v == 1.0).count(), 1);
        // Neighbour one cell right: exp(−1 / (2σ²)), σ = 5/6 for r = 2.
        let sigma = 5.0f64 / 6.0;
        let want = (-1.0 / (2.0 * sigma * sigma)).exp() as f32;
        assert!((hm[51 * w + 51] - want).abs() < 1e-6);
        assert_eq!(hm[51 * w + 53], 0.0, "outside the radius");
        assert!(
            t.heatmap[w * h..].iter().all(|&v| v == 0.0),
            "traffic cone empty"
        );
        assert_eq!(t.ind, vec![51 * w + 50]);
        assert!(tasks[..5].iter().all(|t| t.ind.is_empty()));
    }

    #[test]
    fn out_of_range_boxes_and_untrained_classes_are_skipped() {
        let c = cfg();
        let boxes = [
            GtBox::new("car", [-0.5, 0.0, -1.0], 4.0, 1.8, 1.5, 0.0), // x_int = 0 (truncation)
            GtBox::new("car", [-0.9, 0.0, -1.0], 4.0, 1.8, 1.5, 0.0), // −1.125 → −1: outside
            GtBox::new("car", [110.0, 0.0, -1.0], 4.0, 1.8, 1.5, 0.0),
            GtBox::new("van", [10.0, 0.0, -1.0], 4.0, 1.8, 1.5, 0.0),
            GtBox::new("car", [10.0, 0.0, -1.0], 0.0, 1.8, 1.5, 0.0), // zero length
        ];
        let t = &build_targets(&boxes, &c)[0];
        assert_eq!(
            t.ind,
            vec![64 * c.width],
            "only the box at x −0.5 m (column 0)"
        );
        let mut few = c.clone();
        few.max_objs = 1;
        let t = &build_targets(&vec![boxes[0].clone(); 3], &few)[0];
        assert_eq!(t.ind.len(), 1, "max_objs");
    }

    #[test]
    fn regression_targets_decode_back_to_the_box() {
        let c = cfg();
        let model = ModelConfig::r50_dair_v2x_102();
        let b = GtBox::new("truck", [57.31, 13.77, -0.42], 8.2, 2.6, 3.1, -2.4);
        let tasks = build_targets(std::slice::from_ref(&b), &c);
        let t = &tasks[1];
        assert_eq!(t.anno.len(), 1);
        let (w, h) = (c.width, c.height);
        let hw = w * h;
        // Write the targets into head maps as a perfect network would, then decode them.
        let (ind, a) = (t.ind[0], t.anno[0]);
        let mut maps = TaskMaps {
            height: h,
            width: w,
            num_classes: 2,
            heatmap: t.heatmap.iter().map(|&p| logit(p)).collect(),
            reg: vec![0.0; 2 * hw],
            z: vec![0.0; hw],
            dim: vec![0.0; 3 * hw],
            rot: vec![0.0; 2 * hw],
            vel: vec![0.0; 2 * hw],
        };
        maps.reg[ind] = a[0];
        maps.reg[hw + ind] = a[1];
        maps.z[ind] = a[2];
        for k in 0..3 {
            maps.dim[k * hw + ind] = a[3 + k];
        }
        maps.rot[ind] = a[6];
        maps.rot[hw + ind] = a[7];
        maps.vel[ind] = a[8];
        maps.vel[hw + ind] = a[9];
        let dets = decode_task(&maps, &model.decode, 1);
        let best = dets.first().expect("a detection");
        assert_eq!(best.label, 0, "truck is channel 0 of task 1");
        for (i, (got, want)) in best.bbox.iter().zip(b.bbox.iter()).enumerate() {
            assert!((got - want).abs() < 1e-4, "field {i}: {got} vs {want}");
        }
    }

    fn logit(p: f32) -> f32 {
        let p = p.clamp(1e-6, 1.0 - 1e-6);
        (p / (1.0 - p)).ln()
    }

    #[test]
    fn decoder_and_grid_mismatch_is_a_named_error() {
        let mut m = ModelConfig::r50_dair_v2x_102();
        m.decode.voxel_size = [0.1, 0.1];
        let e = TargetConfig::from_model(&m).expect_err("mismatch");
        assert!(e.to_string().contains("decode.out_size_factor"), "{e}");
        // 76.8 / 0.8 = 95.999… in f64: the official truncation gives 95 cells, not 96.
        let mut m = ModelConfig::preset("bevheight_synth_tiny").expect("tiny");
        assert!(TargetConfig::from_model(&m).is_ok());
        m.grid.x = [0.0, 76.8, 0.8];
        m.decode.voxel_size[0] = 0.2;
        let e = TargetConfig::from_model(&m).expect_err("inexact grid");
        assert!(e.to_string().contains("truncates to 95"), "{e}");
    }
}
