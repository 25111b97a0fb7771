//! Conversions between the generated ROS messages and the node's domain types.
//!
//! Inputs refuse defects with a [`Rejection`] whose `cause` is the diagnostics counter key.
//! Box convention on the wire: `bbox.center.position` = geometric centre in the road frame,
//! `bbox.size` = (length, width, height), orientation = yaw as a quaternion about +z; each
//! detection has one hypothesis with the class name as `class_id` and the score.

use crate::frame::{Frame, RawImage, stamp_ns};
use crate::live::{CameraInfoFields, DiagnosticReport, Rejection, Roi, StampedTransform};
use crate::msgs::builtin_interfaces::{Duration as RosDuration, Time};
use crate::msgs::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
use crate::msgs::geometry_msgs::{Point, Pose, PoseWithCovariance, Quaternion, Vector3};
use crate::msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use crate::msgs::std_msgs::{ColorRGBA, Header};
use crate::msgs::tf2_msgs::TFMessage;
use crate::msgs::vision_msgs::{
    BoundingBox3D, Detection3D, Detection3DArray, LabelInfo, ObjectHypothesis,
    ObjectHypothesisWithPose, VisionClass,
};
use crate::msgs::visualization_msgs::{Marker, MarkerArray};

use super::step::OutputBox;

/// A `builtin_interfaces/Time` from nanoseconds since the epoch.
pub fn time(ns: i64) -> Time {
    Time {
        sec: ns.div_euclid(1_000_000_000) as i32,
        nanosec: ns.rem_euclid(1_000_000_000) as u32,
    }
}

fn header_stamp(header: &Header, topic: &str) -> Result<i64, Rejection> {
    stamp_ns(header.stamp.sec, header.stamp.nanosec).ok_or_else(|| {
        Rejection::new(
            "bad_stamp",
            format!(
                "{topic}: header.stamp.nanosec {} must be < 1e9",
                header.stamp.nanosec
            ),
        )
    })
}

fn frame_rejection(topic: &str, e: &crate::frame::FrameError) -> Rejection {
    Rejection::new(e.cause(), format!("{topic}: {e}"))
}

/// A frame from a `sensor_msgs/Image`.
pub fn image_to_frame(msg: &Image) -> Result<Frame, Rejection> {
    let stamp = header_stamp(&msg.header, "image")?;
    let raw = RawImage {
        encoding: &msg.encoding,
        width: msg.width,
        height: msg.height,
        step: msg.step,
        is_bigendian: msg.is_bigendian != 0,
        data: &msg.data,
    };
    Frame::from_raw(stamp, msg.header.frame_id.clone(), &raw)
        .map_err(|e| frame_rejection("image", &e))
}

/// A frame from a `sensor_msgs/CompressedImage`.
pub fn compressed_to_frame(msg: &CompressedImage) -> Result<Frame, Rejection> {
    let stamp = header_stamp(&msg.header, "image/compressed")?;
    Frame::from_compressed(stamp, msg.header.frame_id.clone(), &msg.format, &msg.data)
        .map_err(|e| frame_rejection("image/compressed", &e))
}

/// The calibration fields of a `sensor_msgs/CameraInfo`.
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
pub fn tf_transforms(msg: &TFMessage) -> Vec<Result<StampedTransform, Rejection>> {
    msg.transforms
        .iter()
        .map(|t| {
            let stamp = header_stamp(&t.header, "tf")?;
            let (tr, q) = (&t.transform.translation, &t.transform.rotation);
            Ok(StampedTransform {
                parent: t.header.frame_id.clone(),
                child: t.child_frame_id.clone(),
                stamp_ns: stamp,
                translation: [tr.x, tr.y, tr.z],
                rotation: [q.x, q.y, q.z, q.w],
            })
        })
        .collect()
}

fn yaw_quaternion(yaw: f64) -> Quaternion {
    let h = yaw / 2.0;
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: h.sin(),
        w: h.cos(),
    }
}

fn box_pose(b: &OutputBox) -> Pose {
    Pose {
        position: Point {
            x: b.centre[0],
            y: b.centre[1],
            z: b.centre[2],
        },
        orientation: yaw_quaternion(b.yaw),
    }
}

/// The `detections` message for one frame.
pub fn detections_msg(stamp_ns: i64, frame_id: &str, boxes: &[OutputBox]) -> Detection3DArray {
    let header = Header {
        stamp: time(stamp_ns),
        frame_id: frame_id.to_owned(),
    };
    Detection3DArray {
        header: header.clone(),
        detections: boxes
            .iter()
            .enumerate()
            .map(|(i, b)| Detection3D {
                header: header.clone(),
                results: vec![ObjectHypothesisWithPose {
                    hypothesis: ObjectHypothesis {
                        class_id: b.class.clone(),
                        score: f64::from(b.score),
                    },
                    pose: PoseWithCovariance {
                        pose: box_pose(b),
                        ..Default::default()
                    },
                }],
                bbox: BoundingBox3D {
                    center: box_pose(b),
                    size: Vector3 {
                        x: b.size[0],
                        y: b.size[1],
                        z: b.size[2],
                    },
                },
                id: i.to_string(),
            })
            .collect(),
    }
}

/// `label_info`: class id = index in `classes`.
pub fn label_info_msg(frame_id: &str, classes: &[String], threshold: f32) -> LabelInfo {
    LabelInfo {
        header: Header {
            stamp: time(0),
            frame_id: frame_id.to_owned(),
        },
        class_map: classes
            .iter()
            .enumerate()
            .map(|(i, c)| VisionClass {
                class_id: u16::try_from(i).unwrap_or(u16::MAX),
                class_name: c.clone(),
            })
            .collect(),
        threshold,
    }
}

fn class_colour(class: &str) -> ColorRGBA {
    let (r, g, b) = match class {
        "Car" => (0.1, 0.6, 1.0),
        "Pedestrian" => (1.0, 0.3, 0.2),
        "Cyclist" => (1.0, 0.8, 0.1),
        _ => (0.6, 0.9, 0.4),
    };
    ColorRGBA { r, g, b, a: 0.8 }
}

/// `markers`: a DELETEALL, then per box a cube, a heading arrow and a label text.
pub fn markers_msg(stamp_ns: i64, frame_id: &str, boxes: &[OutputBox]) -> MarkerArray {
    let header = Header {
        stamp: time(stamp_ns),
        frame_id: frame_id.to_owned(),
    };
    let mut markers = vec![Marker {
        header: header.clone(),
        action: Marker::DELETEALL,
        ..Default::default()
    }];
    let lifetime = RosDuration { sec: 0, nanosec: 0 };
    for (i, b) in boxes.iter().enumerate() {
        let id = i32::try_from(i).unwrap_or(i32::MAX / 3) * 3;
        let colour = class_colour(&b.class);
        let pose = box_pose(b);
        markers.push(Marker {
            header: header.clone(),
            ns: "boxes".into(),
            id,
            r#type: Marker::CUBE,
            action: Marker::ADD,
            pose: pose.clone(),
            scale: Vector3 {
                x: b.size[0],
                y: b.size[1],
                z: b.size[2],
            },
            color: ColorRGBA { a: 0.4, ..colour },
            lifetime: lifetime.clone(),
            ..Default::default()
        });
        markers.push(Marker {
            header: header.clone(),
            ns: "heading".into(),
            id: id + 1,
            r#type: Marker::ARROW,
            action: Marker::ADD,
            pose: pose.clone(),
            scale: Vector3 {
                x: b.size[0] * 0.5 + 0.5,
                y: 0.2,
                z: 0.2,
            },
            color: colour.clone(),
            lifetime: lifetime.clone(),
            ..Default::default()
        });
        let mut text_pose = pose;
        text_pose.position.z += b.size[2] * 0.5 + 0.5;
        markers.push(Marker {
            header: header.clone(),
            ns: "labels".into(),
            id: id + 2,
            r#type: Marker::TEXT_VIEW_FACING,
            action: Marker::ADD,
            pose: text_pose,
            scale: Vector3 {
                x: 0.0,
                y: 0.0,
                z: 0.8,
            },
            color: ColorRGBA {
                r: 1.0,
                g: 1.0,
                b: 1.0,
                a: 1.0,
            },
            text: format!("{} {:.2}", b.class, b.score),
            lifetime: lifetime.clone(),
            ..Default::default()
        });
    }
    MarkerArray { markers }
}

/// `/diagnostics`: one status per `(name, report)`.
pub fn diagnostics_msg(
    now_ns: i64,
    hardware_id: &str,
    reports: &[(String, DiagnosticReport)],
) -> DiagnosticArray {
    DiagnosticArray {
        header: Header {
            stamp: time(now_ns),
            frame_id: String::new(),
        },
        status: reports
            .iter()
            .map(|(name, r)| DiagnosticStatus {
                level: r.level as u8,
                name: name.clone(),
                message: r.message.clone(),
                hardware_id: hardware_id.to_owned(),
                values: r
                    .values
                    .iter()
                    .map(|(k, v)| KeyValue {
                        key: k.clone(),
                        value: v.clone(),
                    })
                    .collect(),
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_split_into_sec_and_nanosec() {
        let t = time(1_700_000_000_123_456_789);
        assert_eq!((t.sec, t.nanosec), (1_700_000_000, 123_456_789));
        let t = time(-1);
        assert_eq!((t.sec, t.nanosec), (-1, 999_999_999));
    }

    #[test]
    fn detections_carry_geometric_centre_size_and_yaw() {
        let b = OutputBox {
            class: "Car".into(),
            score: 0.75,
            centre: [20.0, -3.0, 0.8],
            size: [4.5, 1.9, 1.6],
            yaw: std::f64::consts::FRAC_PI_2,
        };
        let m = detections_msg(5_000_000_007, "road", std::slice::from_ref(&b));
        assert_eq!((m.header.stamp.sec, m.header.stamp.nanosec), (5, 7));
        let d = &m.detections[0];
        assert_eq!(d.bbox.center.position.x, 20.0);
        assert_eq!(d.bbox.size.x, 4.5);
        let q = &d.bbox.center.orientation;
        let yaw = 2.0 * q.z.atan2(q.w);
        assert!((yaw - b.yaw).abs() < 1e-12);
        assert_eq!(d.results[0].hypothesis.class_id, "Car");
        assert!((d.results[0].hypothesis.score - 0.75).abs() < 1e-7);
        let mk = markers_msg(0, "road", &[b]);
        assert_eq!(mk.markers[0].action, Marker::DELETEALL);
        assert_eq!(mk.markers.len(), 4);
    }

    #[test]
    fn bad_stamps_are_refused_with_their_cause() {
        let mut img = Image::default();
        img.header.stamp.nanosec = 1_000_000_000;
        assert_eq!(image_to_frame(&img).unwrap_err().cause, "bad_stamp");
        let mut img = Image {
            encoding: "yuv422".into(),
            width: 2,
            height: 2,
            step: 4,
            data: vec![0; 8],
            ..Default::default()
        };
        assert_eq!(image_to_frame(&img).unwrap_err().cause, "unknown_encoding");
        img.encoding = "rgb8".into();
        assert_eq!(image_to_frame(&img).unwrap_err().cause, "step_too_small");
    }
}
