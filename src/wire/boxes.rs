//! Road-frame 3D boxes on the wire: `vision_msgs/Detection3DArray` (and `MarkerArray` for
//! viewers), in the convention of DESIGN §4.
//!
//! One box is one `Detection3D`:
//! - `bbox.center.position` = the **geometric** centre in the road frame (x forward, y left,
//!   z up), `bbox.center.orientation` = yaw about +z as a quaternion;
//! - `bbox.size` = (length, width, height) — length along the heading;
//! - one `results[0]`: `hypothesis.class_id` = class name, `hypothesis.score` = score, and
//!   `pose.pose` = the same pose as `bbox.center` (zero covariance);
//! - `id`: free text (detections carry their index in the frame, the converters' ground truth
//!   `{frame id}/{object index}`).
//!
//! Headers carry the image stamp and the road frame id.

use super::time::header;
use crate::detector::Box3d;
use crate::msgs::builtin_interfaces::Duration;
use crate::msgs::geometry_msgs::{Point, Pose, PoseWithCovariance, Quaternion, Vector3};
use crate::msgs::std_msgs::{ColorRGBA, Header};
use crate::msgs::vision_msgs::{
    BoundingBox3D, Detection3D, Detection3DArray, ObjectHypothesis, ObjectHypothesisWithPose,
};
use crate::msgs::visualization_msgs::{Marker, MarkerArray};

/// A road-frame box as it travels in a `Detection3D`.
#[derive(Debug, Clone, PartialEq)]
pub struct WireBox {
    /// `Detection3D.id`.
    pub id: String,
    /// Class name (`results[0].hypothesis.class_id`).
    pub class: String,
    /// Score (`results[0].hypothesis.score`).
    pub score: f64,
    /// Geometric centre in the road frame, metres.
    pub centre: [f64; 3],
    /// (length, width, height), metres.
    pub size: [f64; 3],
    /// Heading about +z, radians (0 = length along +x, counter-clockwise).
    pub yaw: f64,
}

/// Why a `Detection3D` is not a box of this convention.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum WireError {
    /// No `results` entry: no class and no score.
    #[error("detection {id:?} has no results[] entry (class and score are required)")]
    NoHypothesis {
        /// The detection id.
        id: String,
    },
    /// A number is NaN or infinite.
    #[error("detection {id:?}: {field} is not finite")]
    NotFinite {
        /// The detection id.
        id: String,
        /// The field.
        field: &'static str,
    },
    /// The orientation is not a rotation about +z alone.
    #[error(
        "detection {id:?}: bbox.center.orientation ({x}, {y}, {z}, {w}) is not a rotation \
         about +z (x and y must be 0): boxes are yaw-only in the road frame"
    )]
    NotYawOnly {
        /// The detection id.
        id: String,
        /// Quaternion x.
        x: f64,
        /// Quaternion y.
        y: f64,
        /// Quaternion z.
        z: f64,
        /// Quaternion w.
        w: f64,
    },
}

pub(super) fn yaw_pose(centre: [f64; 3], yaw: f64) -> Pose {
    let (s, c) = (yaw / 2.0).sin_cos();
    Pose {
        position: Point {
            x: centre[0],
            y: centre[1],
            z: centre[2],
        },
        orientation: Quaternion {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        },
    }
}

/// One box as a `Detection3D` with `header`.
pub fn to_detection(b: &WireBox, header: &Header) -> Detection3D {
    let pose = yaw_pose(b.centre, b.yaw);
    Detection3D {
        header: header.clone(),
        results: vec![ObjectHypothesisWithPose {
            hypothesis: ObjectHypothesis {
                class_id: b.class.clone(),
                score: b.score,
            },
            pose: PoseWithCovariance {
                pose: pose.clone(),
                ..Default::default()
            },
        }],
        bbox: BoundingBox3D {
            center: pose,
            size: Vector3 {
                x: b.size[0],
                y: b.size[1],
                z: b.size[2],
            },
        },
        id: b.id.clone(),
    }
}

/// The boxes of one image as a `Detection3DArray` (every detection shares `header`).
pub fn to_array(boxes: &[WireBox], stamp_ns: i64, frame_id: &str) -> Detection3DArray {
    let h = header(stamp_ns, frame_id);
    Detection3DArray {
        detections: boxes.iter().map(|b| to_detection(b, &h)).collect(),
        header: h,
    }
}

/// Reads a `Detection3D` back (the best-scoring `results` entry gives class and score).
///
/// # Errors
/// [`WireError`] for a detection without results, non-finite numbers or a tilted box.
pub fn from_detection(d: &Detection3D) -> Result<WireBox, WireError> {
    let best = d
        .results
        .iter()
        .max_by(|a, b| a.hypothesis.score.total_cmp(&b.hypothesis.score))
        .ok_or_else(|| WireError::NoHypothesis { id: d.id.clone() })?;
    let p = &d.bbox.center.position;
    let q = &d.bbox.center.orientation;
    let s = &d.bbox.size;
    let not_finite = |field| WireError::NotFinite {
        id: d.id.clone(),
        field,
    };
    if ![p.x, p.y, p.z].iter().all(|v| v.is_finite()) {
        return Err(not_finite("bbox.center.position"));
    }
    if ![q.x, q.y, q.z, q.w].iter().all(|v| v.is_finite()) {
        return Err(not_finite("bbox.center.orientation"));
    }
    if ![s.x, s.y, s.z].iter().all(|v| v.is_finite()) {
        return Err(not_finite("bbox.size"));
    }
    let norm = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
    if norm == 0.0 || q.x.abs() / norm > 1e-6 || q.y.abs() / norm > 1e-6 {
        return Err(WireError::NotYawOnly {
            id: d.id.clone(),
            x: q.x,
            y: q.y,
            z: q.z,
            w: q.w,
        });
    }
    Ok(WireBox {
        id: d.id.clone(),
        class: best.hypothesis.class_id.clone(),
        score: best.hypothesis.score,
        centre: [p.x, p.y, p.z],
        size: [s.x, s.y, s.z],
        yaw: 2.0 * q.z.atan2(q.w),
    })
}

/// One detector box as it travels, with its `Detection3D.id`.
pub fn wire_box(b: &Box3d, id: String) -> WireBox {
    WireBox {
        id,
        class: b.class.clone(),
        score: f64::from(b.score),
        centre: b.centre,
        size: b.size,
        yaw: b.yaw,
    }
}

/// The detector boxes of one image, ids = their index in the frame.
fn wire_boxes(boxes: &[Box3d]) -> Vec<WireBox> {
    boxes
        .iter()
        .enumerate()
        .map(|(i, b)| wire_box(b, i.to_string()))
        .collect()
}

/// The `detections` message of one image (the node's and `replay`'s output).
pub fn detections_msg(stamp_ns: i64, frame_id: &str, boxes: &[Box3d]) -> Detection3DArray {
    to_array(&wire_boxes(boxes), stamp_ns, frame_id)
}

/// The `markers` message of one image ([`to_markers`]).
pub fn markers_msg(stamp_ns: i64, frame_id: &str, boxes: &[Box3d]) -> MarkerArray {
    to_markers(&wire_boxes(boxes), stamp_ns, frame_id)
}

/// The marker colour of a class (vehicles, pedestrians, two-wheelers, the rest).
fn class_colour(class: &str) -> ColorRGBA {
    let (r, g, b) = match class.to_ascii_lowercase().as_str() {
        "car" | "van" | "truck" | "bus" | "construction_vehicle" | "trailer" => (0.1, 0.6, 1.0),
        "pedestrian" => (1.0, 0.3, 0.2),
        "cyclist" | "bicycle" | "motorcycle" | "tricyclist" => (1.0, 0.8, 0.1),
        _ => (0.6, 0.9, 0.4),
    };
    ColorRGBA { r, g, b, a: 0.8 }
}

/// Markers for the boxes of one image: a `DELETEALL` first (a viewer drops the previous
/// frame's boxes), then per box a cube (`boxes`), a heading arrow (`heading`) and a label with
/// class and score (`labels`), coloured by class.
pub fn to_markers(boxes: &[WireBox], stamp_ns: i64, frame_id: &str) -> MarkerArray {
    let h = header(stamp_ns, frame_id);
    let mut markers = vec![Marker {
        header: h.clone(),
        action: Marker::DELETEALL,
        ..Default::default()
    }];
    let lifetime = Duration::default();
    for (i, b) in boxes.iter().enumerate() {
        let id = i32::try_from(i).unwrap_or(i32::MAX / 3) * 3;
        let colour = class_colour(&b.class);
        let pose = yaw_pose(b.centre, b.yaw);
        markers.push(Marker {
            header: h.clone(),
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
            header: h.clone(),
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
            header: h.clone(),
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

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> WireBox {
        WireBox {
            id: "000001/3".into(),
            class: "car".into(),
            score: 0.875,
            centre: [40.0, -2.5, 0.75],
            size: [4.4, 1.8, 1.5],
            yaw: -2.9,
        }
    }

    #[test]
    fn box_round_trips_through_detection() {
        let b = sample();
        let d = to_detection(&b, &header(5, "road"));
        let back = from_detection(&d).unwrap();
        assert!((back.yaw - b.yaw).abs() < 1e-12, "{}", back.yaw);
        assert_eq!(WireBox { yaw: b.yaw, ..back }, b);
        assert_eq!(d.bbox.size.x, 4.4);
        assert_eq!(d.results[0].pose.pose, d.bbox.center);
    }

    #[test]
    fn bad_detections_are_named() {
        let mut d = to_detection(&sample(), &header(0, "road"));
        d.bbox.center.orientation.x = 0.3;
        let e = from_detection(&d).unwrap_err();
        assert!(e.to_string().contains("000001/3"), "{e}");
        d.bbox.center.orientation.x = 0.0;
        d.bbox.size.y = f64::NAN;
        assert!(matches!(
            from_detection(&d),
            Err(WireError::NotFinite {
                field: "bbox.size",
                ..
            })
        ));
        d.results.clear();
        assert!(matches!(
            from_detection(&d),
            Err(WireError::NoHypothesis { .. })
        ));
    }

    #[test]
    fn markers_start_with_delete_all_then_cube_arrow_label_per_box() {
        let m = to_markers(&[sample()], 3, "road");
        assert_eq!(m.markers.len(), 4);
        assert_eq!(m.markers[0].action, Marker::DELETEALL);
        assert_eq!(m.markers[1].r#type, Marker::CUBE);
        assert_eq!(m.markers[1].scale.z, 1.5);
        assert_eq!(m.markers[2].r#type, Marker::ARROW);
        assert_eq!(m.markers[3].text, "car 0.88");
    }

    #[test]
    fn detector_boxes_carry_geometric_centre_size_yaw_and_index() {
        let b = Box3d {
            class: "Car".into(),
            score: 0.75,
            centre: [20.0, -3.0, 0.8],
            size: [4.5, 1.9, 1.6],
            yaw: std::f64::consts::FRAC_PI_2,
        };
        let m = detections_msg(5_000_000_007, "road", std::slice::from_ref(&b));
        assert_eq!((m.header.stamp.sec, m.header.stamp.nanosec), (5, 7));
        let d = &m.detections[0];
        assert_eq!(d.id, "0");
        assert_eq!(d.bbox.center.position.x, 20.0);
        assert_eq!(d.bbox.size.x, 4.5);
        let back = from_detection(d).unwrap();
        assert!((back.yaw - b.yaw).abs() < 1e-12);
        assert_eq!(back.class, "Car");
        assert!((back.score - 0.75).abs() < 1e-7);
        assert_eq!(markers_msg(0, "road", &[b]).markers.len(), 4);
    }
}
