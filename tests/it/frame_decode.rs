//! Frames from real encoders (the `image` crate's JPEG and PNG writers) and from raw buffers
//! with padded rows, compared pixel by pixel; random bytes never panic the decoders.

use bevheight::frame::{Frame, RawImage, decode_compressed, decode_raw};
use image::codecs::jpeg::JpegEncoder;
use image::codecs::png::PngEncoder;
use image::{ExtendedColorType, ImageEncoder, Rgb, RgbImage};
use proptest::prelude::*;

/// A smooth test card (JPEG-friendly) with a distinct value in every channel.
fn card(w: u32, h: u32) -> RgbImage {
    RgbImage::from_fn(w, h, |x, y| {
        Rgb([
            (x * 255 / w.max(1)) as u8,
            (y * 255 / h.max(1)) as u8,
            ((x + y) * 127 / (w + h)) as u8 + 60,
        ])
    })
}

fn png_bytes(img: &RgbImage) -> Vec<u8> {
    let mut out = Vec::new();
    PngEncoder::new(&mut out)
        .write_image(img, img.width(), img.height(), ExtendedColorType::Rgb8)
        .unwrap();
    out
}

fn jpeg_bytes(img: &RgbImage, quality: u8) -> Vec<u8> {
    let mut out = Vec::new();
    JpegEncoder::new_with_quality(&mut out, quality)
        .write_image(img, img.width(), img.height(), ExtendedColorType::Rgb8)
        .unwrap();
    out
}

/// Mean absolute per-channel difference.
fn mean_abs_diff(a: &RgbImage, b: &RgbImage) -> f64 {
    assert_eq!(a.dimensions(), b.dimensions());
    let sum: u64 = a
        .as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(&p, &q)| u64::from(p.abs_diff(q)))
        .sum();
    sum as f64 / a.as_raw().len() as f64
}

/// Packs an RGB image into a raw message buffer with `pad` bytes after every row.
fn pack(
    img: &RgbImage,
    bytes_per_pixel: usize,
    pad: usize,
    px: impl Fn(&Rgb<u8>) -> Vec<u8>,
) -> (u32, Vec<u8>) {
    let step = img.width() as usize * bytes_per_pixel + pad;
    let mut data = Vec::with_capacity(step * img.height() as usize);
    for row in img.rows() {
        for p in row {
            data.extend(px(p));
        }
        data.extend(std::iter::repeat_n(0xEE, pad));
    }
    (step as u32, data)
}

#[test]
fn png_from_the_image_encoder_decodes_pixel_exact() {
    let img = card(97, 61);
    let bytes = png_bytes(&img);
    for format in ["png", "rgb8; png compressed rgb8", ""] {
        assert_eq!(
            decode_compressed(format, &bytes).unwrap(),
            img,
            "{format:?}"
        );
    }
    let frame = Frame::from_compressed(42, "cam_optical", "png", &bytes).unwrap();
    assert_eq!(
        (frame.stamp_ns, frame.frame_id.as_str()),
        (42, "cam_optical")
    );
    assert_eq!(frame.image, img);
}

#[test]
fn jpeg_from_the_image_encoder_decodes_close_to_the_source() {
    let img = card(160, 90);
    let bytes = jpeg_bytes(&img, 95);
    for format in [
        "jpeg",
        "bgr8; jpeg compressed bgr8",
        "rgb8; jpeg compressed bgr8",
    ] {
        let out = decode_compressed(format, &bytes).unwrap();
        let diff = mean_abs_diff(&out, &img);
        assert!(diff < 2.0, "{format}: mean |Δ| = {diff}");
    }
    // A different image must not decode to the same pixels: the comparison is not vacuous.
    let other = RgbImage::from_fn(160, 90, |x, y| Rgb([255 - (x as u8), y as u8, 0]));
    let out = decode_compressed("jpeg", &jpeg_bytes(&other, 95)).unwrap();
    assert!(mean_abs_diff(&out, &img) > 20.0);
}

#[test]
fn grey_jpeg_and_png_become_grey_rgb() {
    let grey = image::GrayImage::from_fn(40, 30, |x, y| image::Luma([(x * 5 + y) as u8]));
    let mut png = Vec::new();
    PngEncoder::new(&mut png)
        .write_image(&grey, 40, 30, ExtendedColorType::L8)
        .unwrap();
    let out = decode_compressed("mono8; png compressed mono8", &png).unwrap();
    for (x, y, p) in out.enumerate_pixels() {
        assert_eq!(p.0, [grey.get_pixel(x, y).0[0]; 3]);
    }
}

#[test]
fn raw_rgb8_bgr8_mono8_with_padded_step_are_pixel_exact() {
    let img = card(33, 17);
    for pad in [0, 1, 13] {
        let (step, rgb) = pack(&img, 3, pad, |p| p.0.to_vec());
        assert_eq!(decode_raw("rgb8", 33, 17, step, false, &rgb).unwrap(), img);

        let (step, bgr) = pack(&img, 3, pad, |p| vec![p.0[2], p.0[1], p.0[0]]);
        assert_eq!(decode_raw("bgr8", 33, 17, step, false, &bgr).unwrap(), img);

        let (step, bgra) = pack(&img, 4, pad, |p| vec![p.0[2], p.0[1], p.0[0], 7]);
        assert_eq!(
            decode_raw("bgra8", 33, 17, step, false, &bgra).unwrap(),
            img
        );

        let (step, mono) = pack(&img, 1, pad, |p| vec![p.0[1]]);
        let out = decode_raw("mono8", 33, 17, step, false, &mono).unwrap();
        for (x, y, p) in out.enumerate_pixels() {
            assert_eq!(p.0, [img.get_pixel(x, y).0[1]; 3]);
        }
    }
    // Reading bgr8 data as rgb8 gives a different image: the channel order really is applied.
    let (step, bgr) = pack(&img, 3, 0, |p| vec![p.0[2], p.0[1], p.0[0]]);
    assert_ne!(decode_raw("rgb8", 33, 17, step, false, &bgr).unwrap(), img);
}

#[test]
fn frame_from_raw_keeps_the_header() {
    let img = card(8, 4);
    let (step, data) = pack(&img, 3, 2, |p| p.0.to_vec());
    let raw = RawImage {
        encoding: "rgb8",
        width: 8,
        height: 4,
        step,
        is_bigendian: false,
        data: &data,
    };
    let frame = Frame::from_raw(1_700_000_000_123_456_789, "roadside_cam", &raw).unwrap();
    assert_eq!(frame.stamp_ns, 1_700_000_000_123_456_789);
    assert_eq!(frame.frame_id, "roadside_cam");
    assert_eq!(frame.image, img);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Random bytes behind every format string, and random mutations of real streams.
    #[test]
    fn compressed_decoder_never_panics(
        format in prop::sample::select(vec!["jpeg", "png", "", "bgr8; jpeg compressed bgr8", "tiff"]),
        noise in prop::collection::vec(any::<u8>(), 0..600),
        cut in 0usize..2000,
        flips in prop::collection::vec((0usize..2000, any::<u8>()), 0..8),
    ) {
        let _ = decode_compressed(format, &noise);
        let img = card(24, 16);
        for mut stream in [jpeg_bytes(&img, 80), png_bytes(&img)] {
            for &(at, v) in &flips {
                let n = stream.len();
                stream[at % n] ^= v;
            }
            let n = stream.len();
            stream.truncate(cut % (n + 1));
            match decode_compressed(format, &stream) {
                Ok(out) => prop_assert_eq!(out.dimensions().0 > 0, true),
                Err(e) => prop_assert!(!e.cause().is_empty() && !e.to_string().is_empty()),
            }
        }
    }
}
