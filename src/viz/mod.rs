//! Pictures of detections: 3D boxes projected onto the camera image, and a bird's-eye plot.
//!
//! The crate's plotters build has no font feature, so neither picture carries text: classes
//! are told apart by colour ([`class_colour`]) and the heading by a line from the box centre to
//! the middle of its front face.

#![deny(missing_docs)]

pub mod bev;
pub mod overlay;

use plotters::style::RGBColor;

/// The colour of a class name (vehicles warm, vulnerable road users cool, the rest grey).
pub fn class_colour(class: &str) -> RGBColor {
    match class {
        "car" => RGBColor(255, 60, 40),
        "truck" | "construction_vehicle" | "van" => RGBColor(255, 160, 0),
        "bus" | "trailer" => RGBColor(230, 0, 200),
        "pedestrian" => RGBColor(0, 200, 255),
        "bicycle" | "motorcycle" => RGBColor(60, 255, 60),
        _ => RGBColor(200, 200, 200),
    }
}

/// The 8 corners of a box in the road frame: bottom face first (counter-clockwise from the
/// front-left), then the top face in the same order; the front is along +heading.
pub fn box_corners(b: &crate::detector::Box3d) -> [[f64; 3]; 8] {
    let [l, w, h] = b.size;
    let (s, c) = b.yaw.sin_cos();
    let [cx, cy, cz] = b.centre;
    let local = [
        (l / 2.0, w / 2.0),
        (-l / 2.0, w / 2.0),
        (-l / 2.0, -w / 2.0),
        (l / 2.0, -w / 2.0),
    ];
    let mut out = [[0.0; 3]; 8];
    for (i, (x, y)) in local.iter().enumerate() {
        let (rx, ry) = (c * x - s * y + cx, s * x + c * y + cy);
        out[i] = [rx, ry, cz - h / 2.0];
        out[i + 4] = [rx, ry, cz + h / 2.0];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detector::Box3d;

    #[test]
    fn corners_span_the_box_and_the_front_is_along_the_heading() {
        let b = Box3d {
            class: "car".into(),
            score: 1.0,
            centre: [10.0, 2.0, 1.0],
            size: [4.0, 2.0, 2.0],
            yaw: std::f64::consts::FRAC_PI_2,
        };
        let c = box_corners(&b);
        // Heading +y: the front corners have y = 2 + 2.
        assert!((c[0][1] - 4.0).abs() < 1e-9 && (c[3][1] - 4.0).abs() < 1e-9);
        assert!((c[1][1] - 0.0).abs() < 1e-9);
        assert_eq!((c[0][2], c[4][2]), (0.0, 2.0));
    }
}
