//! 3D boxes projected onto the camera image (pinhole K, distortion ignored: detections live
//! in the undistorted model space the network was trained in).

use image::RgbImage;
use nalgebra::{Point3, Vector3};
use plotters::prelude::*;

use super::{box_corners, class_colour};
use crate::calib::Calibration;
use crate::detector::Box3d;

/// The 12 edges of a box whose 8 corners are the bottom face in cyclic order, then the top
/// face in the same order (as [`box_corners`] and the synthetic scenes' labels).
pub const BOX_EDGES: [(usize, usize); 12] = [
    (0, 1),
    (1, 2),
    (2, 3),
    (3, 0),
    (4, 5),
    (5, 6),
    (6, 7),
    (7, 4),
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 7),
];

/// Nearest distance in front of the camera at which an edge end is still drawn, metres.
const NEAR: f64 = 0.1;

/// The image with every box drawn (edges, and a cross on the front face).
///
/// # Errors
/// Only if plotters fails to draw into the buffer.
pub fn draw_boxes(
    image: &RgbImage,
    boxes: &[Box3d],
    calibration: &Calibration,
) -> Result<RgbImage, String> {
    let (w, h) = image.dimensions();
    let mut buf = image.clone().into_raw();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let road_to_cam = calibration.extrinsics.camera_to_road.inverse();
        let k = &calibration.intrinsics.k;
        let project = |p: &[f64; 3]| -> Option<(f64, f64)> {
            let q = road_to_cam * Point3::new(p[0], p[1], p[2]);
            (q.z > NEAR).then(|| {
                let v: Vector3<f64> = k * q.coords;
                (v.x / v.z, v.y / v.z)
            })
        };
        for b in boxes {
            let colour = class_colour(&b.class);
            let corners = box_corners(b);
            let px: Vec<Option<(f64, f64)>> = corners.iter().map(project).collect();
            let mut lines: Vec<((f64, f64), (f64, f64))> = BOX_EDGES
                .iter()
                .filter_map(|&(a, c)| Some((px[a]?, px[c]?)))
                .collect();
            for (a, c) in [(0, 7), (3, 4)] {
                if let (Some(p), Some(q)) = (px[a], px[c]) {
                    lines.push((p, q));
                }
            }
            for (p, q) in lines {
                let to_i =
                    |(x, y): (f64, f64)| (x.clamp(-1e5, 1e5) as i32, y.clamp(-1e5, 1e5) as i32);
                root.draw(&PathElement::new(
                    vec![to_i(p), to_i(q)],
                    colour.stroke_width(2),
                ))
                .map_err(|e| e.to_string())?;
            }
        }
        root.present().map_err(|e| e.to_string())?;
    }
    RgbImage::from_raw(w, h, buf).ok_or_else(|| "image buffer size changed".to_string())
}
