//! The ROS-agnostic core of the node: live calibration, TF, parameters, backpressure and
//! diagnostics. Nothing here speaks DDS; the `ros` layer feeds message fields in and turns the
//! results into messages.
//!
//! | file | job |
//! |---|---|
//! | [`source`] | calibration sources and their precedence |
//! | [`camera_info`] | intrinsics from `sensor_msgs/CameraInfo` fields, validated |
//! | [`pose_params`] | the `camera.pose.*` parameters: types, ranges, atomic sets |
//! | [`store`] | [`CalibrationStore`]: validated calibration, generations, off-path rebuilds |
//! | [`tf`] | [`TfBuffer`]: static and dynamic transforms, chained interpolated lookup |
//! | [`slot`] | [`LatestSlot`]: newest frame wins, drops counted by cause |
//! | [`diagnostics`] | [`Diagnostics`]: rates, drops, malformed inputs, latency, calibration state |

#![deny(missing_docs)]

pub mod camera_info;
pub mod diagnostics;
pub mod pose_params;
pub mod rejection;
pub mod slot;
pub mod source;
pub mod store;
pub mod tf;

pub use camera_info::{CameraInfoFields, Roi, intrinsics_from_camera_info};
pub use diagnostics::{DiagnosticReport, Diagnostics, HealthConfig, Level};
pub use pose_params::{ParamValue, PoseLimits, SetParametersResult};
pub use rejection::Rejection;
pub use slot::{DropCause, DropCounts, LatestSlot, Taken};
pub use source::{Precedence, Source};
pub use store::{CalibrationStore, ChangeThreshold, StoreConfig, StoreStatus, Update};
pub use tf::{StampedTransform, TfBuffer, TfError};
