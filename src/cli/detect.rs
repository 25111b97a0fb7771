//! `bevheight detect IMAGE --calib FILE --model PRESET --weights FILE [--out DIR]`: boxes as
//! JSON on stdout; with `--out`, the image with the boxes projected on it, a BEV plot and the
//! JSON as files.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};

use super::model_args::{ModelArgs, load_detector};
use crate::calib::{self, Calibration};
use crate::detector::{Box3d, Detections, Detector};
use crate::frame::Frame;
use crate::viz::bev::{BevArea, draw_bev};
use crate::viz::overlay::draw_boxes;
use image::RgbImage;

/// Arguments of `bevheight detect`.
#[derive(Debug, Clone, clap::Args)]
pub struct DetectArgs {
    /// The camera image (JPEG, PNG, …), at the calibration's resolution.
    pub image: PathBuf,
    /// Calibration file with intrinsics and extrinsics (any supported format).
    #[arg(long)]
    pub calib: PathBuf,
    /// The network.
    #[command(flatten)]
    pub model: ModelArgs,
    /// Write `{stem}_boxes.png`, `{stem}_bev.png` and `{stem}_detections.json` here.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Runs the job.
///
/// # Errors
/// On an unreadable image or calibration, a size mismatch, or model loading failures.
pub fn run(args: &DetectArgs) -> Result<ExitCode> {
    let calibration = calib::load_complete(&args.calib)?;
    let image = image::open(&args.image)
        .with_context(|| format!("reading image {}", args.image.display()))?
        .to_rgb8();
    let detector = load_detector(&args.model)?;
    let geometry = detector.geometry(&calibration, 1)?;
    let frame = Frame {
        stamp_ns: 0,
        frame_id: args
            .image
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("image")
            .to_string(),
        image,
    };
    let detections: Detections = detector
        .detect(&frame, &geometry)
        .with_context(|| format!("detecting in {}", args.image.display()))?;
    let json = serde_json::to_string_pretty(&detections)?;
    println!("{json}");
    tracing::info!(
        boxes = detections.boxes.len(),
        total_ms = detections.timings.total_ms,
        "detected"
    );
    if let Some(out) = &args.out {
        let files = write_outputs(
            out,
            &frame.frame_id,
            &frame.image,
            &detections,
            &calibration,
            &detector,
            &[],
        )?;
        eprintln!(
            "wrote {}, {}, {}",
            files[0].display(),
            files[1].display(),
            files[2].display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Writes `{stem}_boxes.png` (the 3D boxes drawn on `image`), `{stem}_bev.png` (the boxes and
/// `ground_truth` from above, over the detector's BEV grid) and `{stem}_detections.json`
/// into `out` (created if needed); returns the three paths.
///
/// # Errors
/// An unwritable folder or file.
pub(crate) fn write_outputs(
    out: &Path,
    stem: &str,
    image: &RgbImage,
    detections: &Detections,
    calibration: &Calibration,
    detector: &Detector,
    ground_truth: &[Box3d],
) -> Result<[PathBuf; 3]> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let overlay = draw_boxes(image, &detections.boxes, calibration)
        .map_err(|e| anyhow::anyhow!("drawing boxes: {e}"))?;
    let boxes_png = out.join(format!("{stem}_boxes.png"));
    overlay
        .save(&boxes_png)
        .with_context(|| format!("writing {}", boxes_png.display()))?;
    let grid = &detector.config().grid;
    let area = BevArea {
        x: (grid.x[0], grid.x[1]),
        y: (grid.y[0], grid.y[1]),
    };
    let centre = calibration.extrinsics.camera_centre();
    let bev_png = out.join(format!("{stem}_bev.png"));
    draw_bev(
        &bev_png,
        area,
        &detections.boxes,
        ground_truth,
        Some((centre.x, centre.y)),
        6.0,
    )
    .map_err(|e| anyhow::anyhow!("writing {}: {e}", bev_png.display()))?;
    let json_path = out.join(format!("{stem}_detections.json"));
    std::fs::write(&json_path, serde_json::to_string_pretty(detections)? + "\n")
        .with_context(|| format!("writing {}", json_path.display()))?;
    Ok([boxes_png, bev_png, json_path])
}
