//! Why a calibration update was refused.

/// A refused update: a stable diagnostics key and a reason for the log and the caller.
///
/// For parameter sets the reason is what `rcl_interfaces/SetParametersResult.reason` carries.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{reason}")]
pub struct Rejection {
    /// Stable `snake_case` key, used as a counter name.
    pub cause: &'static str,
    /// What is wrong and how to fix it.
    pub reason: String,
}

impl Rejection {
    /// A rejection with a cause key and a reason.
    pub fn new(cause: &'static str, reason: impl Into<String>) -> Self {
        Self {
            cause,
            reason: reason.into(),
        }
    }
}
