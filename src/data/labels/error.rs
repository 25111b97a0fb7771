//! Errors of the dataset label readers: every variant names the file (and line, object or
//! field) at fault.

use std::path::PathBuf;

/// Why a label or calibration file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum LabelError {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The path that failed.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A label line has the wrong number of fields.
    #[error("{path}:{line}: expected {expected} fields, found {found}")]
    FieldCount {
        /// The label file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What was expected, in words (e.g. "15 or 16").
        expected: &'static str,
        /// How many whitespace-separated fields the line has.
        found: usize,
    },
    /// A field of a label line is not a valid (finite) number.
    #[error(
        "{path}:{line}: field `{field}` (column {column}): cannot parse {value:?} as a finite number"
    )]
    BadField {
        /// The label file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// KITTI name of the field (e.g. `rotation_y`).
        field: &'static str,
        /// 1-based column number.
        column: usize,
        /// The text found there.
        value: String,
    },
    /// A JSON file (DAIR label or calibration, or a prediction file) is not valid JSON.
    #[error("{path}: {source}")]
    JsonParse {
        /// The JSON file.
        path: PathBuf,
        /// The parse error (with line and column).
        #[source]
        source: serde_json::Error,
    },
    /// A field of a DAIR label / calibration / prediction file is missing or invalid.
    #[error("{path}{}: field `{field}`: {message}", object_label(*.object))]
    DairField {
        /// The file.
        path: PathBuf,
        /// 0-based index of the object in its list, where the field belongs to one.
        object: Option<usize>,
        /// Dotted field name (e.g. `3d_dimensions.w`).
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A DAIR calibration file is invalid.
    #[error(transparent)]
    Calib(#[from] crate::calib::error::CalibError),
}

fn object_label(object: Option<usize>) -> String {
    object.map_or_else(String::new, |i| format!(": object {i}"))
}

/// Shorthand result type of the label readers.
pub type Result<T> = std::result::Result<T, LabelError>;
