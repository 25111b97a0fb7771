//! KITTI-style 3D detection evaluation that reproduces the official DAIR-V2X-I / BEVHeight
//! evaluator (`evaluators/kitti_utils/eval.py`): AP|R40 and AP|R11 for 2D, BEV and 3D boxes
//! and AOS, at the strict and loose min-overlap sets.
//!
//! - [`bag`]: detection bags against bags made by `bevheight convert`.
//! - [`dair`]: DAIR-V2X-I labels and road-frame detections converted as the official scripts
//!   (the label files themselves are read by [`crate::data::labels`]).
//! - [`frames`]: pairs the prediction folder with the ground-truth folder.
//! - [`iou`]: 2D, rotated BEV and 3D overlaps (exact polygon clipping, `f64`).
//! - [`kitti`]: the official matching, statistics and precision curves.
//! - [`report`]: AP numbers, the JSON and the printed tables.
//! - [`plot`]: precision–recall PNGs.
//! - [`rope3d`]: the Rope3D protocol (Car / Big Vehicle, AP at IoU 0.5 / 0.7, Rope score).
//!
//! It reproduces the official numbers (checked against the golden `results.json` to within
//! 1e-6 AP). Where it departs from the official code, it does so only for input the official
//! code crashes on or silently guesses about:
//! - Overlaps are exact `f64` (the official rotated IoU is `float32`), and two identical
//!   boxes give IoU 1 (the official kernel can give 0).
//! - A prediction line must carry a score (16 fields); every line must have 15 or 16 fields
//!   and finite numbers; blank lines are skipped. Errors name the file, line and field.
//! - A ground-truth frame with no object does not stop the AOS check ([`kitti::aos_is_computed`]).
//! - A NaN AP (0/0 precision, as numpy would give) is written as JSON `null`.

#![deny(missing_docs)]

pub mod bag;
pub mod dair;
pub mod error;
pub mod frames;
pub mod iou;
pub mod kitti;
pub mod plot;
pub mod report;
pub mod rope3d;

pub use crate::data::labels::kitti::{KittiObject, LabelKind};
pub use dair::{RoadBox, evaluate_dair};
pub use error::{EvalError, Result};
pub use frames::{Frame, load_frames};
pub use kitti::{Class, Evaluation, Metric, Overlap, evaluate};
pub use report::{Report, Sampling};

/// Loads `gt_dir` / `pred_dir` and evaluates `classes` (the whole official `kitti_eval`).
pub fn evaluate_dirs(
    gt_dir: &std::path::Path,
    pred_dir: &std::path::Path,
    classes: &[Class],
) -> Result<Report> {
    if classes.is_empty() {
        return Err(EvalError::NoClasses);
    }
    let frames = load_frames(gt_dir, pred_dir)?;
    Ok(Report::new(evaluate(&frames, classes)))
}
