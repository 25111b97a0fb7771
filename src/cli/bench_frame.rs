//! `bevheight bench frame`: the per-frame cost in front of the network — decoding a camera
//! message into RGB, the resize and crop to the network input, the normalisation — for a
//! 1920×1080 frame as `bgr8`, `rgb8` and JPEG, in one run (medians, 10th and 90th percentile).
//!
//! The frame is a generated roadside-like picture (smooth gradients, edges and texture, so the
//! JPEG has a camera-like size); the JPEG is written by the `image` crate at quality 90.

#![deny(missing_docs)]

use std::process::ExitCode;
use std::time::Instant;

use image::codecs::jpeg::JpegEncoder;
use image::{ExtendedColorType, RgbImage};

use super::demo::EMBEDDED_PRESET;
use super::stats::percentiles;
use crate::detector::preprocess::{normalise, resize_and_crop};
use crate::frame::{Frame, RawImage};
use crate::geometry::ImageTransform;
use crate::model::ModelConfig;

/// Arguments of `bench frame`.
#[derive(Debug, Clone, clap::Args)]
pub struct FrameBenchArgs {
    /// Frame width.
    #[arg(long, default_value_t = 1920)]
    pub width: u32,
    /// Frame height.
    #[arg(long, default_value_t = 1080)]
    pub height: u32,
    /// The preset whose network input the frame is resized to (default: the embedded model).
    #[arg(long, default_value = EMBEDDED_PRESET)]
    pub preset: String,
    /// Timed frames per case, after two warm-up frames.
    #[arg(long, default_value_t = 30)]
    pub iterations: usize,
}

/// One case's decoding of the prepared message into a frame.
type Decoder<'a> = Box<dyn Fn() -> Frame + 'a>;

/// A camera-like test picture: sky/road gradient, lane-like stripes and fine texture.
fn picture(width: u32, height: u32) -> RgbImage {
    RgbImage::from_fn(width, height, |x, y| {
        let (fx, fy) = (x as f32 / width as f32, y as f32 / height as f32);
        let stripe = if (x / 40 + y / 90) % 7 == 0 {
            90.0
        } else {
            0.0
        };
        let texture = ((x.wrapping_mul(2_654_435_761) ^ y.wrapping_mul(40_503)) >> 27) as f32;
        let base = 60.0 + 120.0 * fy + 30.0 * (fx * 9.0).sin();
        let v = |o: f32| (base + o + stripe + texture).clamp(0.0, 255.0) as u8;
        image::Rgb([v(10.0), v(0.0), v(-15.0)])
    })
}

/// Runs `bench frame`.
///
/// # Errors
/// An unknown preset, or a JPEG encoding failure.
pub fn run(args: &FrameBenchArgs) -> anyhow::Result<ExitCode> {
    let cfg = ModelConfig::preset(&args.preset)
        .ok_or_else(|| anyhow::anyhow!("unknown preset `{}`", args.preset))?;
    let (w, h) = (args.width, args.height);
    let (iw, ih) = (cfg.input.width as u32, cfg.input.height as u32);
    let ida = ImageTransform::official_test(w, h, iw, ih);
    let rgb = picture(w, h);
    let bgr: Vec<u8> = rgb
        .pixels()
        .flat_map(|p| [p.0[2], p.0[1], p.0[0]])
        .collect();
    let mut jpeg = Vec::new();
    JpegEncoder::new_with_quality(&mut jpeg, 90).encode(
        rgb.as_raw(),
        w,
        h,
        ExtendedColorType::Rgb8,
    )?;
    println!(
        "bench frame: {w}x{h} → {}x{} network input ({}), one thread of this process; \
         median / p10 / p90 ms over {} frames",
        iw, ih, args.preset, args.iterations
    );
    println!("JPEG: quality 90, {:.0} KiB\n", jpeg.len() as f64 / 1024.0);
    println!("| case | decode | resize + crop | normalise | total |");
    println!("|---|---:|---:|---:|---:|");
    let cases: [(&str, Decoder); 3] = [
        (
            "bgr8 raw",
            Box::new(|| {
                let raw = RawImage {
                    encoding: "bgr8",
                    width: w,
                    height: h,
                    step: 3 * w,
                    is_bigendian: false,
                    data: &bgr,
                };
                Frame::from_raw(0, "camera", &raw).expect("invariant: a valid bgr8 frame")
            }),
        ),
        (
            "rgb8 raw",
            Box::new(|| {
                let raw = RawImage {
                    encoding: "rgb8",
                    width: w,
                    height: h,
                    step: 3 * w,
                    is_bigendian: false,
                    data: rgb.as_raw(),
                };
                Frame::from_raw(0, "camera", &raw).expect("invariant: a valid rgb8 frame")
            }),
        ),
        (
            "JPEG",
            Box::new(|| {
                Frame::from_compressed(0, "camera", "jpeg", &jpeg).expect("invariant: a valid JPEG")
            }),
        ),
    ];
    for (name, decode) in &cases {
        let mut runs = Vec::with_capacity(args.iterations);
        for i in 0..args.iterations.max(1) + 2 {
            let t0 = Instant::now();
            let frame = decode();
            let t1 = Instant::now();
            let input = resize_and_crop(&frame.image, &ida);
            let t2 = Instant::now();
            let values = normalise(&input, &cfg.input);
            let t3 = Instant::now();
            std::hint::black_box(values);
            let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
            if i >= 2 {
                runs.push([ms(t0, t1), ms(t1, t2), ms(t2, t3), ms(t0, t3)]);
            }
        }
        print!("| {name} |");
        for k in 0..4 {
            let (median, p10, p90) = percentiles(runs.iter().map(|r| r[k]).collect());
            print!(" {median:.2} ({p10:.2}–{p90:.2}) |");
        }
        println!();
    }
    Ok(ExitCode::SUCCESS)
}
