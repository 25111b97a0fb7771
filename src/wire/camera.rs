//! Calibration inputs on the wire: `sensor_msgs/CameraInfo` → [`CameraInfoFields`] and
//! `tf2_msgs/TFMessage` → [`StampedTransform`]s.

use super::time::{BadStamp, time_to_ns};
use crate::live::{CameraInfoFields, Roi, StampedTransform};
use crate::msgs::sensor_msgs::CameraInfo;
use crate::msgs::tf2_msgs::TFMessage;

/// The calibration fields of a `sensor_msgs/CameraInfo` (checked by
/// [`crate::live::intrinsics_from_camera_info`]).
pub fn camera_info_fields(msg: &CameraInfo) -> CameraInfoFields<'_> {
    CameraInfoFields {
        width: msg.width,
        height: msg.height,
        distortion_model: &msg.distortion_model,
        d: &msg.d,
        k: msg.k,
        binning_x: msg.binning_x,
        binning_y: msg.binning_y,
        roi: Roi {
            x_offset: msg.roi.x_offset,
            y_offset: msg.roi.y_offset,
            height: msg.roi.height,
            width: msg.roi.width,
            do_rectify: msg.roi.do_rectify,
        },
    }
}

/// The transforms of a `tf2_msgs/TFMessage`; a bad stamp refuses that transform only.
pub fn tf_transforms(msg: &TFMessage) -> Vec<Result<StampedTransform, BadStamp>> {
    msg.transforms
        .iter()
        .map(|t| {
            let stamp_ns = time_to_ns(&t.header.stamp)?;
            let (tr, q) = (&t.transform.translation, &t.transform.rotation);
            Ok(StampedTransform {
                parent: t.header.frame_id.clone(),
                child: t.child_frame_id.clone(),
                stamp_ns,
                translation: [tr.x, tr.y, tr.z],
                rotation: [q.x, q.y, q.z, q.w],
            })
        })
        .collect()
}
