//! Errors of the evaluation module: every variant names the file (and line/field) at fault.

use std::path::PathBuf;

/// Everything that can go wrong while loading labels, evaluating or writing results.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A file or folder could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The path that failed.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A folder argument does not exist or is not a folder.
    #[error("{path}: not a folder")]
    NotADirectory {
        /// The path given.
        path: PathBuf,
    },
    /// The prediction folder holds no `NNNNNN.txt` file.
    #[error("{path}: no prediction files named NNNNNN.txt")]
    NoFrames {
        /// The prediction folder.
        path: PathBuf,
    },
    /// A prediction file has no ground-truth file of the same name.
    #[error("{pred}: no ground-truth counterpart ({gt} does not exist)")]
    MissingGroundTruth {
        /// The prediction file.
        pred: PathBuf,
        /// The ground-truth file that was looked for.
        gt: PathBuf,
    },
    /// A label or calibration file could not be read.
    #[error(transparent)]
    Label(#[from] crate::data::labels::LabelError),
    /// A class name that the official evaluator does not know.
    #[error("unknown class {0:?} (expected Car, Pedestrian, Cyclist, Bus or Big_Vehicle)")]
    UnknownClass(String),
    /// The class list is empty.
    #[error("no class to evaluate")]
    NoClasses,
    /// Drawing a precision–recall plot failed.
    #[error("plot {path}: {message}")]
    Plot {
        /// The PNG being drawn.
        path: PathBuf,
        /// What the plotting backend reported.
        message: String,
    },
    /// A DAIR calibration file is invalid.
    #[error(transparent)]
    Calib(#[from] crate::calib::error::CalibError),
    /// A bag could not be read.
    #[error(transparent)]
    Bag(#[from] crate::bag::BagError),
    /// A converted bag's ground-truth side channel could not be read.
    #[error(transparent)]
    Sidecar(#[from] crate::data::sidecar::SidecarError),
    /// A bag's messages do not fit the evaluation (unknown stamps, missing objects, …).
    #[error("{path}: {message}")]
    BagContent {
        /// The bag.
        path: PathBuf,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// A detection message does not follow the box convention.
    #[error("{path}: message at {stamp_ns} ns: {source}")]
    Wire {
        /// The bag.
        path: PathBuf,
        /// The message's header stamp.
        stamp_ns: i64,
        /// What is wrong.
        #[source]
        source: crate::wire::WireError,
    },
    /// Writing the JSON failed.
    #[error("{path}: {source}")]
    Json {
        /// The JSON path.
        path: PathBuf,
        /// The serialisation error.
        #[source]
        source: serde_json::Error,
    },
}

/// Shorthand result type of the evaluation module.
pub type Result<T> = std::result::Result<T, EvalError>;
