//! Boxes → `autoware_perception_msgs/DetectedObjects`, the detection output Autoware's
//! perception stack (tracking, fusion) consumes: one object per box with its class mapped to
//! Autoware's labels, the score as existence and class probability, the pose with its yaw
//! (orientation available: CenterPoint regresses the full heading) and a bounding-box shape.

use super::boxes::yaw_pose;
use super::time::header;
use crate::detector::Box3d;
use crate::msgs::autoware_perception_msgs::{
    DetectedObject, DetectedObjectKinematics, DetectedObjects, ObjectClassification, Shape,
};
use crate::msgs::geometry_msgs::{PoseWithCovariance, Vector3};

/// Autoware's `ObjectClassification` label of one of our class names (KITTI / DAIR-V2X /
/// nuScenes spellings, any case); `UNKNOWN` for the rest (traffic cones, barrows, …).
pub fn autoware_label(class: &str) -> u8 {
    match class.to_ascii_lowercase().as_str() {
        "car" | "van" => ObjectClassification::CAR,
        "truck" | "construction_vehicle" => ObjectClassification::TRUCK,
        "bus" => ObjectClassification::BUS,
        "trailer" => ObjectClassification::TRAILER,
        "motorcycle" | "motorcyclist" => ObjectClassification::MOTORCYCLE,
        "bicycle" | "cyclist" => ObjectClassification::BICYCLE,
        "pedestrian" => ObjectClassification::PEDESTRIAN,
        _ => ObjectClassification::UNKNOWN,
    }
}

/// One box as an Autoware object.
fn object(b: &Box3d) -> DetectedObject {
    DetectedObject {
        existence_probability: b.score,
        classification: vec![ObjectClassification {
            label: autoware_label(&b.class),
            probability: b.score,
        }],
        kinematics: DetectedObjectKinematics {
            pose_with_covariance: PoseWithCovariance {
                pose: yaw_pose(b.centre, b.yaw),
                ..Default::default()
            },
            has_position_covariance: false,
            orientation_availability: DetectedObjectKinematics::AVAILABLE,
            has_twist: false,
            has_twist_covariance: false,
            ..Default::default()
        },
        shape: Shape {
            r#type: Shape::BOUNDING_BOX,
            dimensions: Vector3 {
                x: b.size[0],
                y: b.size[1],
                z: b.size[2],
            },
            ..Default::default()
        },
    }
}

/// The `objects` message of one image: stamped like the image, in `frame_id` (the road frame).
pub fn objects_msg(stamp_ns: i64, frame_id: &str, boxes: &[Box3d]) -> DetectedObjects {
    DetectedObjects {
        header: header(stamp_ns, frame_id),
        objects: boxes.iter().map(object).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classes_map_to_autoware_labels_and_boxes_keep_their_geometry() {
        assert_eq!(autoware_label("Car"), ObjectClassification::CAR);
        assert_eq!(autoware_label("Cyclist"), ObjectClassification::BICYCLE);
        assert_eq!(
            autoware_label("pedestrian"),
            ObjectClassification::PEDESTRIAN
        );
        assert_eq!(autoware_label("Trafficcone"), ObjectClassification::UNKNOWN);
        let b = Box3d {
            class: "Truck".into(),
            score: 0.75,
            centre: [20.0, -3.0, 1.5],
            size: [8.0, 2.5, 3.0],
            yaw: 0.5,
        };
        let m = objects_msg(1_000_000_123, "road", std::slice::from_ref(&b));
        assert_eq!(m.header.frame_id, "road");
        assert_eq!((m.header.stamp.sec, m.header.stamp.nanosec), (1, 123));
        let o = &m.objects[0];
        assert_eq!(o.existence_probability, 0.75);
        assert_eq!(o.classification[0].label, ObjectClassification::TRUCK);
        let p = &o.kinematics.pose_with_covariance.pose;
        assert_eq!([p.position.x, p.position.y, p.position.z], b.centre);
        assert!((2.0 * p.orientation.z.atan2(p.orientation.w) - 0.5).abs() < 1e-12);
        assert_eq!(
            [
                o.shape.dimensions.x,
                o.shape.dimensions.y,
                o.shape.dimensions.z
            ],
            b.size
        );
        assert_eq!(o.shape.r#type, Shape::BOUNDING_BOX);
    }
}
