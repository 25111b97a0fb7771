//! A bird's-eye plot of boxes over the BEV grid: x forward is up the picture, y left is left.
//! Grid lines every 10 m, the camera as a white dot, each box's footprint and heading line.

use std::path::Path;

use plotters::prelude::*;

use super::{box_corners, class_colour};
use crate::detector::Box3d;

/// The plotted road area: `x` (forward) and `y` (left) ranges in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BevArea {
    /// Forward range `[min, max)`.
    pub x: (f64, f64),
    /// Lateral range `[min, max)`.
    pub y: (f64, f64),
}

/// Draws the boxes (and the ground truth in white outline, if given) into a PNG of
/// `pixels_per_metre` resolution.
///
/// # Errors
/// If the file cannot be written.
pub fn draw_bev(
    path: &Path,
    area: BevArea,
    boxes: &[Box3d],
    ground_truth: &[Box3d],
    camera_xy: Option<(f64, f64)>,
    pixels_per_metre: f64,
) -> Result<(), String> {
    let w = ((area.y.1 - area.y.0) * pixels_per_metre).ceil().max(1.0) as u32;
    let h = ((area.x.1 - area.x.0) * pixels_per_metre).ceil().max(1.0) as u32;
    let to_px = |x: f64, y: f64| -> (i32, i32) {
        let col = (area.y.1 - y) * pixels_per_metre;
        let row = (area.x.1 - x) * pixels_per_metre;
        (col.clamp(-1e5, 1e5) as i32, row.clamp(-1e5, 1e5) as i32)
    };
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    let e = |e: &dyn std::fmt::Display| e.to_string();
    root.fill(&RGBColor(20, 20, 28)).map_err(|x| e(&x))?;
    let grid = RGBColor(60, 60, 70);
    let mut v = (area.x.0 / 10.0).ceil() * 10.0;
    while v < area.x.1 {
        root.draw(&PathElement::new(
            vec![to_px(v, area.y.0), to_px(v, area.y.1)],
            grid,
        ))
        .map_err(|x| e(&x))?;
        v += 10.0;
    }
    let mut v = (area.y.0 / 10.0).ceil() * 10.0;
    while v < area.y.1 {
        root.draw(&PathElement::new(
            vec![to_px(area.x.0, v), to_px(area.x.1, v)],
            grid,
        ))
        .map_err(|x| e(&x))?;
        v += 10.0;
    }
    let footprint = |b: &Box3d, colour: RGBColor, width: u32| -> Result<(), String> {
        let c = box_corners(b);
        let mut pts: Vec<(i32, i32)> = c[..4].iter().map(|p| to_px(p[0], p[1])).collect();
        pts.push(pts[0]);
        root.draw(&PathElement::new(pts, colour.stroke_width(width)))
            .map_err(|x| e(&x))?;
        let front = ((c[0][0] + c[3][0]) / 2.0, (c[0][1] + c[3][1]) / 2.0);
        root.draw(&PathElement::new(
            vec![to_px(b.centre[0], b.centre[1]), to_px(front.0, front.1)],
            colour.stroke_width(width),
        ))
        .map_err(|x| e(&x))
    };
    for b in ground_truth {
        footprint(b, WHITE, 1)?;
    }
    for b in boxes {
        footprint(b, class_colour(&b.class), 2)?;
    }
    if let Some((x, y)) = camera_xy {
        root.draw(&Circle::new(to_px(x, y), 4, WHITE.filled()))
            .map_err(|x| e(&x))?;
    }
    root.present().map_err(|x| e(&x))
}
