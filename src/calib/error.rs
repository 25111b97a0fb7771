//! Calibration errors that name the file, the field and the problem.

use std::path::PathBuf;

/// Why a calibration could not be loaded or was rejected.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The file that failed.
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid YAML / JSON / text of the expected layout.
    #[error("{file}: cannot parse: {message}")]
    Parse {
        /// The file that failed.
        file: PathBuf,
        /// Parser message (line/column where known).
        message: String,
    },
    /// A required field is absent.
    #[error("{file}: missing field `{field}`: {hint}")]
    Missing {
        /// The file that failed.
        file: PathBuf,
        /// Dotted name of the field.
        field: String,
        /// What to add.
        hint: String,
    },
    /// A field is present but its value is unusable.
    #[error("{file}: field `{field}`: {problem}")]
    Invalid {
        /// The file that failed.
        file: PathBuf,
        /// Dotted name of the field.
        field: String,
        /// What is wrong and how to fix it.
        problem: String,
    },
    /// The file's format could not be recognised.
    #[error("{file}: unknown calibration format: {hint}")]
    UnknownFormat {
        /// The file that failed.
        file: PathBuf,
        /// Which formats are accepted.
        hint: String,
    },
}

impl CalibError {
    /// Shorthand for [`CalibError::Invalid`].
    pub fn invalid(
        file: impl Into<PathBuf>,
        field: impl Into<String>,
        problem: impl Into<String>,
    ) -> Self {
        Self::Invalid {
            file: file.into(),
            field: field.into(),
            problem: problem.into(),
        }
    }

    /// Shorthand for [`CalibError::Missing`].
    pub fn missing(
        file: impl Into<PathBuf>,
        field: impl Into<String>,
        hint: impl Into<String>,
    ) -> Self {
        Self::Missing {
            file: file.into(),
            field: field.into(),
            hint: hint.into(),
        }
    }

    /// Re-labels an error produced for an in-memory source with the real file name.
    pub fn with_file(self, file: impl Into<PathBuf>) -> Self {
        let file = file.into();
        match self {
            Self::Io { source, .. } => Self::Io { file, source },
            Self::Parse { message, .. } => Self::Parse { file, message },
            Self::Missing { field, hint, .. } => Self::Missing { file, field, hint },
            Self::Invalid { field, problem, .. } => Self::Invalid {
                file,
                field,
                problem,
            },
            Self::UnknownFormat { hint, .. } => Self::UnknownFormat { file, hint },
        }
    }
}
