//! Calibration on the wire: `sensor_msgs/CameraInfo` → [`CameraInfoFields`], and
//! `tf2_msgs/TFMessage` ↔ [`StampedTransform`]s (in from `/tf`, out on `/tf_static`).

use super::time::{BadStamp, header, time_to_ns};
use crate::live::{CameraInfoFields, Roi, StampedTransform};
use crate::msgs::geometry_msgs::{Quaternion, Transform, TransformStamped, Vector3};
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

/// A `tf2_msgs/TFMessage` of these transforms (the inverse of [`tf_transforms`]).
pub fn tf_message(transforms: &[StampedTransform]) -> TFMessage {
    TFMessage {
        transforms: transforms
            .iter()
            .map(|t| {
                let ([x, y, z], [qx, qy, qz, qw]) = (t.translation, t.rotation);
                TransformStamped {
                    header: header(t.stamp_ns, &t.parent),
                    child_frame_id: t.child.clone(),
                    transform: Transform {
                        translation: Vector3 { x, y, z },
                        rotation: Quaternion {
                            x: qx,
                            y: qy,
                            z: qz,
                            w: qw,
                        },
                    },
                }
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transforms_go_out_as_they_come_in() {
        let t = StampedTransform {
            parent: "road".into(),
            child: "camera_optical".into(),
            stamp_ns: 1_700_000_000_123_456_789,
            translation: [0.35, -0.42, 6.1],
            rotation: [0.1, -0.2, 0.3, 0.927_361_849_549_570_3],
        };
        let back: Vec<StampedTransform> = tf_transforms(&tf_message(std::slice::from_ref(&t)))
            .into_iter()
            .map(Result::unwrap)
            .collect();
        assert_eq!(back, vec![t]);
    }
}
