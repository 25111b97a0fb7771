//! Training BEVHeight in burn: CenterPoint targets, the CenterHead loss, AdamW with warm-up +
//! cosine learning rate, global-norm gradient clipping, checkpoints and resume.
//!
//! The recipe is the official one (spec §1.10, §7) where it applies to a single CPU process:
//! targets and losses as `BEVHeightHead`, AdamW, gradient clipping at norm 5 (Lightning's
//! `gradient_clip_val`, a global norm), fp32. Every frame has its own calibration: a batch runs
//! the image backbone and HeightNet batched, then pools each image through its own lift table.
//!
//! ```text
//! let cfg = ModelConfig::preset("bevheight_synth_tiny").unwrap();
//! let report = train::train(&cfg, Path::new("synth/"), &TrainOptions::default())?;
//! ```

#![deny(missing_docs)]

pub mod average;
pub mod checkpoint;
pub mod clip;
pub mod dataset;
pub mod ema;
pub mod height_labels;
pub mod loss;
pub mod preprocess;
pub mod schedule;
pub mod targets;
pub mod trainer;

use std::path::PathBuf;

pub use dataset::{Sample, Split};
pub use loss::{HeadLoss, center_head_loss};
pub use schedule::LrSchedule;
pub use targets::{GtBox, TargetConfig, TaskTargets, build_targets};
pub use trainer::{
    FreezePart, StepLog, TrainOptions, TrainReport, forward_batch, freeze_parts, train,
};

/// Why training could not start or go on.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The model configuration cannot be trained as given.
    #[error("training config: {0}")]
    Config(String),
    /// A data file is missing or malformed.
    #[error("{}: {message}", path.display())]
    Data {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// A checkpoint or weights file could not be read or written.
    #[error("checkpoint {}: {message}", path.display())]
    Checkpoint {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}
