//! The one ROS wire layer: every conversion between the generated messages ([`crate::msgs`]) and
//! the crate's domain types, used by the node, `replay`, `convert` and `eval bag` alike.
//!
//! - [`time`]: `builtin_interfaces/Time` ↔ nanoseconds (one rule for negative, overflowing and
//!   malformed stamps) and headers;
//! - [`boxes`]: road-frame boxes ↔ `vision_msgs/Detection3D(Array)`, and their
//!   `visualization_msgs/MarkerArray`;
//! - [`autoware`]: road-frame boxes → `autoware_perception_msgs/DetectedObjects`;
//! - [`image`]: `sensor_msgs/Image` / `CompressedImage` → [`Frame`](crate::frame::Frame);
//! - [`camera`]: `sensor_msgs/CameraInfo` → calibration fields, `tf2_msgs/TFMessage` ↔ stamped
//!   transforms;
//! - [`status`]: the node's `LabelInfo` and `/diagnostics`.

#![deny(missing_docs)]

pub mod autoware;
pub mod boxes;
pub mod camera;
pub mod image;
pub mod status;
pub mod time;

pub use autoware::objects_msg;
pub use boxes::{
    WireBox, WireError, detections_msg, from_detection, markers_msg, to_array, to_detection,
    to_markers,
};
pub use camera::{camera_info_fields, tf_message, tf_transforms};
pub use image::{compressed_to_frame, image_to_frame};
pub use status::{diagnostics_msg, label_info_msg};
pub use time::{BadStamp, header, time_from_ns, time_to_ns};
