//! Precision–recall curves as PNG files (plotters bitmap backend).
//!
//! The crate's plotters build has no font feature, so the plots carry no text: the file name
//! says what is drawn (`{bbox|bev|3d}_{Class}_{strict|loose}.png`), the axes are recall (x)
//! and precision (y), both from 0 to 1 with grid lines every 0.1, and the colours are
//! easy = green, moderate = blue, hard = red. Each curve is the official interpolated
//! precision against the recall at each score threshold.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::error::{EvalError, Result};
use super::kitti::{Curve, Evaluation, Metric, Overlap};

/// Curve colours for easy, moderate and hard.
pub const DIFFICULTY_COLOURS: [RGBColor; 3] = [
    RGBColor(0, 150, 0),
    RGBColor(0, 70, 220),
    RGBColor(220, 0, 0),
];

/// Points `(recall, precision)` of a curve, one per score threshold.
pub fn curve_points(curve: &Curve) -> Vec<(f64, f64)> {
    let n = curve.thresholds.len().min(curve.precision.len());
    (0..n)
        .map(|i| (curve.raw_recall[i], curve.precision[i]))
        .filter(|(r, p)| r.is_finite() && p.is_finite())
        .collect()
}

/// Draws one PNG with up to three curves (easy, moderate, hard).
pub fn draw_pr_png(path: &Path, curves: [&Curve; 3]) -> Result<()> {
    let err = |e: &dyn std::fmt::Display| EvalError::Plot {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let root = BitMapBackend::new(path, (640, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .margin(24)
        .build_cartesian_2d(0.0f64..1.0f64, 0.0f64..1.0f64)
        .map_err(|e| err(&e))?;
    let grey = RGBColor(220, 220, 220);
    for k in 1..10 {
        let v = k as f64 / 10.0;
        chart
            .draw_series(LineSeries::new([(v, 0.0), (v, 1.0)], grey))
            .map_err(|e| err(&e))?;
        chart
            .draw_series(LineSeries::new([(0.0, v), (1.0, v)], grey))
            .map_err(|e| err(&e))?;
    }
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(0.0, 0.0), (1.0, 1.0)],
            BLACK.stroke_width(1),
        )))
        .map_err(|e| err(&e))?;
    for (curve, colour) in curves.iter().zip(DIFFICULTY_COLOURS) {
        let pts = curve_points(curve);
        if pts.is_empty() {
            continue;
        }
        chart
            .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
            .map_err(|e| err(&e))?;
        chart
            .draw_series(pts.into_iter().map(|p| Circle::new(p, 3, colour.filled())))
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// Writes every precision–recall plot of an evaluation into `dir` (created if needed) and
/// returns the files written.
pub fn write_pr_plots(evaluation: &Evaluation, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|source| EvalError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut written = Vec::new();
    for metric in Metric::ALL {
        for (c, class) in evaluation.classes.iter().enumerate() {
            for overlap in Overlap::ALL {
                let path = dir.join(format!(
                    "{}_{}_{}.png",
                    metric.key(),
                    class.name(),
                    overlap.key()
                ));
                let curves: [&Curve; 3] =
                    std::array::from_fn(|d| evaluation.curve(metric, c, d, overlap));
                draw_pr_png(&path, curves)?;
                written.push(path);
            }
        }
    }
    Ok(written)
}
