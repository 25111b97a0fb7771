//! Network boxes → road-frame boxes with true dimensions.
//!
//! The official decoder (spec §1.10, §4.4) emits `[x, y, z_bottom, w, l, h, yaw, vx, vy]`:
//! the dims are in the **(w, l, h)** order of its training targets and z is the bottom. A
//! [`Box3d`] holds the geometric centre and `(l, w, h)` with `l` along the heading, which is
//! what `vision_msgs/BoundingBox3D` and every consumer want.

use serde::{Deserialize, Serialize};

use crate::model::Detection;

/// One detected object in the road frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Box3d {
    /// Class name (one of the preset's task class names).
    pub class: String,
    /// Score in (0, 1).
    pub score: f32,
    /// Geometric centre `(x, y, z)` in metres, road frame (x forward, y left, z up).
    pub centre: [f64; 3],
    /// `(l, w, h)` in metres: length along the heading, width across, height up.
    pub size: [f64; 3],
    /// Heading about +z in radians (0 = length along +x, counter-clockwise).
    pub yaw: f64,
}

impl Box3d {
    /// Converts one decoded network box; `class_names` is the preset's global class list.
    pub fn from_detection(det: &Detection, class_names: &[String]) -> Self {
        let b = det.bbox.map(f64::from);
        let (w, l, h) = (b[3], b[4], b[5]);
        Self {
            class: class_names
                .get(det.label)
                .cloned()
                .unwrap_or_else(|| format!("class_{}", det.label)),
            score: det.score,
            centre: [b[0], b[1], b[2] + h / 2.0],
            size: [l, w, h],
            yaw: b[6],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn network_wlh_and_bottom_z_become_lwh_and_centre() {
        let det = Detection {
            bbox: [10.0, -2.0, -1.5, 1.8, 4.5, 1.6, 0.25, 0.0, 0.0],
            score: 0.9,
            label: 0,
            task: 0,
            heading_norm: 1.0,
        };
        let b = Box3d::from_detection(&det, &["car".to_string()]);
        assert_eq!(b.class, "car");
        assert_eq!(b.size, [4.5, f64::from(1.8f32), f64::from(1.6f32)]);
        assert!((b.centre[2] - (-1.5 + 0.8)).abs() < 1e-6);
    }
}
