//! Image preprocessing as the official dataset does it (spec §4.5): resize to the ida's resized
//! size (bicubic, PIL's default filter), crop to the network input, then `mmcv.imnormalize`
//! with the preset's mean/std, in B, G, R channel order when `input.bgr` is set.

use image::RgbImage;
use image::imageops::{FilterType, crop_imm, resize};

use crate::geometry::ImageTransform;
use crate::model::config::InputConfig;

/// Resizes and crops `img` by `ida` and normalises it: CHW `f32`, `3 × input_height ×
/// input_width`, channel 0 = blue when `input.bgr`.
///
/// # Panics
/// If `ida`'s crop falls outside its resized image (not the case for
/// [`ImageTransform::official_test`]).
pub fn preprocess(img: &RgbImage, ida: &ImageTransform, input: &InputConfig) -> Vec<f32> {
    let (rw, rh) = (ida.resized_width, ida.resized_height);
    let resized = if img.dimensions() == (rw, rh) {
        img.clone()
    } else {
        // PIL `Image.resize` defaults to bicubic (a = −0.5, i.e. Catmull-Rom), antialiased.
        resize(img, rw, rh, FilterType::CatmullRom)
    };
    let (x0, y0) = ((-ida.offset_x) as u32, (-ida.offset_y) as u32);
    let (w, h) = (ida.input_width, ida.input_height);
    assert!(
        x0 + w <= rw && y0 + h <= rh,
        "invariant: the ida crop lies inside the resized image"
    );
    let cropped = crop_imm(&resized, x0, y0, w, h).to_image();
    let order: [usize; 3] = if input.bgr { [2, 1, 0] } else { [0, 1, 2] };
    let plane = (w * h) as usize;
    let mut out = vec![0f32; 3 * plane];
    for (i, px) in cropped.pixels().enumerate() {
        for (c, &src) in order.iter().enumerate() {
            out[c * plane + i] = (f32::from(px.0[src]) - input.mean[c]) / input.std[c];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ModelConfig;

    #[test]
    fn normalisation_is_bgr_with_official_mean_and_std() {
        let input = ModelConfig::golden_small().input;
        // An image already at the input size: no resize, no crop.
        let (w, h) = (input.width as u32, input.height as u32);
        let img = RgbImage::from_pixel(w, h, image::Rgb([200, 100, 50]));
        let out = preprocess(&img, &ImageTransform::identity(w, h), &input);
        let plane = (w * h) as usize;
        // Channel 0 is blue: (50 − 123.675) / 58.395.
        assert!((out[0] - (50.0 - 123.675) / 58.395).abs() < 1e-6);
        assert!((out[plane] - (100.0 - 116.28) / 57.12).abs() < 1e-6);
        assert!((out[2 * plane + 7] - (200.0 - 103.53) / 57.375).abs() < 1e-6);
    }

    #[test]
    fn official_ida_crops_the_bottom_of_the_resized_image() {
        let mut input = ModelConfig::golden_small().input;
        input.bgr = false;
        input.mean = [0.0; 3];
        input.std = [1.0; 3];
        // 64×48 → input 32×16: resize max(16/48, 32/64) = 0.5 → 32×24, crop the bottom 16 rows.
        let mut img = RgbImage::new(64, 48);
        for (_, y, p) in img.enumerate_pixels_mut() {
            *p = image::Rgb([if y < 8 { 255 } else { 0 }, 0, 0]);
        }
        let ida = ImageTransform::official_test(64, 48, 32, 16);
        assert_eq!((ida.resized_width, ida.resized_height), (32, 24));
        assert_eq!(ida.offset_y, -8.0);
        let out = preprocess(&img, &ida, &input);
        // The white band (source rows 0–7 → resized rows 0–3) is cropped away: the crop starts at
        // resized row 8 (source rows 16–17), beyond the bicubic support of the band's edge.
        assert_eq!(out.len(), 3 * 32 * 16);
        assert!(
            out[0].abs() < 1.0,
            "top row of the crop is black: {}",
            out[0]
        );
        assert!(out[32 * 15].abs() < 1.0, "bottom row is black");
    }
}
