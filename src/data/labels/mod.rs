//! Dataset label readers: KITTI-format text labels (Rope3D, the official evaluator's files)
//! and DAIR-V2X-I JSON labels with their calibration. Used by `convert`, training and the
//! evaluator alike, so they sit with the data rather than with any one user.

#![deny(missing_docs)]

pub mod dair;
pub mod error;
pub mod kitti;

pub use error::LabelError;
