//! KITTI-style 3D detection evaluation that reproduces the official DAIR-V2X-I / BEVHeight
//! evaluator (`evaluators/kitti_utils/eval.py`): AP|R40 and AP|R11 for 2D, BEV and 3D boxes
//! and AOS, at the strict and loose min-overlap sets.
//!
//! - [`label`]: KITTI label / prediction text files.
//! - [`frames`]: pairs the prediction folder with the ground-truth folder.
//! - [`iou`]: 2D, rotated BEV and 3D overlaps (exact polygon clipping, `f64`).

pub mod error;
pub mod frames;
pub mod iou;
pub mod label;

pub use error::{EvalError, Result};
pub use frames::{Frame, load_frames};
pub use label::{KittiObject, LabelKind};

