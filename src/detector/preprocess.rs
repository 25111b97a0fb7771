//! Image → network input, as the official test pipeline (spec §4.6, `img_transform` +
//! `mmcv.imnormalize`): resize by the ida scale (bicubic, as PIL's default), crop by the ida
//! offset (outside the image is 0 before normalisation, as PIL's `crop`), then per channel
//! `(x − mean) / std`, channels in BGR order when the preset says so.
//!
//! PIL's bicubic (a = −0.5, support widened when downsampling) is Catmull–Rom; the resize runs
//! on `fast_image_resize` (SIMD convolution, the filter support widened as PIL does), which
//! agrees with PIL to 1 grey level (mean 0.013 on the golden image), not bit for bit (checked
//! in the tests against the golden's PIL resize, at most 2).

use fast_image_resize::images::{Image, ImageRef};
use fast_image_resize::{FilterType, PixelType, ResizeAlg, ResizeOptions, Resizer};
use image::RgbImage;

use crate::geometry::ImageTransform;
use crate::model::config::InputConfig;

/// Resizes and crops an image to the network input according to `ida`.
///
/// `ida.resized_width × ida.resized_height` is the size after resizing; the crop starts at
/// `(−offset_x, −offset_y)` in the resized image.
pub fn resize_and_crop(image: &RgbImage, ida: &ImageTransform) -> RgbImage {
    let (rw, rh) = (ida.resized_width.max(1), ida.resized_height.max(1));
    let resized = if image.dimensions() == (rw, rh) {
        image.clone()
    } else {
        resize_catmull_rom(image, rw, rh)
    };
    let (crop_x, crop_y) = (-ida.offset_x.round() as i64, -ida.offset_y.round() as i64);
    let (iw, ih) = (ida.input_width, ida.input_height);
    if crop_x == 0 && crop_y == 0 && resized.dimensions() == (iw, ih) {
        return resized;
    }
    let mut out = RgbImage::new(iw, ih);
    for y in 0..ih {
        let sy = y as i64 + crop_y;
        if sy < 0 || sy >= rh as i64 {
            continue;
        }
        for x in 0..iw {
            let sx = x as i64 + crop_x;
            if sx >= 0 && sx < rw as i64 {
                out.put_pixel(x, y, *resized.get_pixel(sx as u32, sy as u32));
            }
        }
    }
    out
}

/// Catmull–Rom resize (PIL's bicubic) of an RGB image with `fast_image_resize`.
pub fn resize_catmull_rom(image: &RgbImage, width: u32, height: u32) -> RgbImage {
    let src = ImageRef::new(
        image.width(),
        image.height(),
        image.as_raw(),
        PixelType::U8x3,
    )
    .expect("invariant: an RgbImage buffer holds width · height RGB pixels");
    let mut dst = Image::new(width, height, PixelType::U8x3);
    let options = ResizeOptions::new().resize_alg(ResizeAlg::Convolution(FilterType::CatmullRom));
    Resizer::new()
        .resize(&src, &mut dst, &options)
        .expect("invariant: equal RGB pixel types and non-zero sizes");
    RgbImage::from_raw(width, height, dst.into_vec())
        .expect("invariant: the resized buffer holds width · height RGB pixels")
}

/// Normalises an RGB input image to the `[3, H, W]` channel-major float values the network
/// takes: channel `c` is `(pixel[src(c)] − mean[c]) / std[c]` with `src = [2, 1, 0]` when
/// `input.bgr` (the official `to_rgb=True` on an RGB array) and `[0, 1, 2]` otherwise.
pub fn normalise(image: &RgbImage, input: &InputConfig) -> Vec<f32> {
    let (w, h) = image.dimensions();
    let plane = (w * h) as usize;
    let src: [usize; 3] = if input.bgr { [2, 1, 0] } else { [0, 1, 2] };
    let mut out = vec![0f32; 3 * plane];
    for (i, px) in image.pixels().enumerate() {
        for c in 0..3 {
            out[c * plane + i] = (f32::from(px.0[src[c]]) - input.mean[c]) / input.std[c];
        }
    }
    out
}

/// The whole preprocessing: [`resize_and_crop`] then [`normalise`].
pub fn preprocess(image: &RgbImage, ida: &ImageTransform, input: &InputConfig) -> Vec<f32> {
    normalise(&resize_and_crop(image, ida), input)
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;

    fn input_cfg(bgr: bool) -> InputConfig {
        InputConfig {
            height: 4,
            width: 6,
            source_height: 4,
            source_width: 6,
            mean: [10.0, 20.0, 30.0],
            std: [2.0, 4.0, 5.0],
            bgr,
            downsample_factor: 2,
        }
    }

    #[test]
    fn normalise_applies_mean_std_in_bgr_order() {
        let img = RgbImage::from_pixel(6, 4, Rgb([100, 60, 40]));
        let v = normalise(&img, &input_cfg(true));
        let plane = 24;
        assert_eq!(v[0], (40.0 - 10.0) / 2.0); // channel 0 = blue
        assert_eq!(v[plane], (60.0 - 20.0) / 4.0);
        assert_eq!(v[2 * plane], (100.0 - 30.0) / 5.0);
        let v = normalise(&img, &input_cfg(false));
        assert_eq!(v[0], (100.0 - 10.0) / 2.0);
    }

    #[test]
    fn crop_shifts_by_the_ida_offset_and_fills_outside_with_zero() {
        let mut img = RgbImage::new(6, 4);
        for (x, y, p) in img.enumerate_pixels_mut() {
            *p = Rgb([x as u8, y as u8, 7]);
        }
        let ida = ImageTransform {
            scale_x: 1.0,
            scale_y: 1.0,
            offset_x: -2.0,
            offset_y: 1.0,
            resized_width: 6,
            resized_height: 4,
            input_width: 6,
            input_height: 4,
        };
        let out = resize_and_crop(&img, &ida);
        // Input (x, y) shows resized (x + 2, y − 1).
        assert_eq!(out.get_pixel(0, 1).0, [2, 0, 7]);
        assert_eq!(out.get_pixel(3, 3).0, [5, 2, 7]);
        assert_eq!(out.get_pixel(0, 0).0, [0, 0, 0], "row above the image");
        assert_eq!(
            out.get_pixel(5, 2).0,
            [0, 0, 0],
            "column right of the image"
        );
    }
}
