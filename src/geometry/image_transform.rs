//! The image augmentation ("ida") transform: how network-input pixels relate to the
//! original image after resize and crop. `u_in = scale_x·u + offset_x`.

use nalgebra::Matrix4;
use serde::{Deserialize, Serialize};

/// An axis-aligned resize-and-crop from the original image to the network input.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImageTransform {
    /// Horizontal scale (input px per original px).
    pub scale_x: f64,
    /// Vertical scale.
    pub scale_y: f64,
    /// Horizontal offset after scaling (minus the crop origin).
    pub offset_x: f64,
    /// Vertical offset after scaling.
    pub offset_y: f64,
    /// Resized image width before the crop (PIL `resize_dims`).
    pub resized_width: u32,
    /// Resized image height before the crop.
    pub resized_height: u32,
    /// Network input width.
    pub input_width: u32,
    /// Network input height.
    pub input_height: u32,
}

impl ImageTransform {
    /// The official test-time transform (`sample_ida_augmentation` with `is_train = False` and
    /// `bot_pct_lim = (0, 0)`): one resize `max(H_in/H, W_in/W)`, then a bottom-aligned,
    /// horizontally centred crop to the input size.
    pub fn official_test(width: u32, height: u32, input_width: u32, input_height: u32) -> Self {
        let resize = (input_height as f64 / height as f64).max(input_width as f64 / width as f64);
        let resized_width = (width as f64 * resize) as u32;
        let resized_height = (height as f64 * resize) as u32;
        let crop_h = resized_height as i64 - input_height as i64;
        let crop_w = ((resized_width as i64 - input_width as i64).max(0)) / 2;
        Self {
            scale_x: resize,
            scale_y: resize,
            offset_x: -(crop_w as f64),
            offset_y: -(crop_h as f64),
            resized_width,
            resized_height,
            input_width,
            input_height,
        }
    }

    /// The identity transform for an image already at the input size.
    pub fn identity(width: u32, height: u32) -> Self {
        Self {
            scale_x: 1.0,
            scale_y: 1.0,
            offset_x: 0.0,
            offset_y: 0.0,
            resized_width: width,
            resized_height: height,
            input_width: width,
            input_height: height,
        }
    }

    /// A transform from an official 4×4 `ida_mat` (scale on the diagonal, offsets in column 3).
    pub fn from_matrix(m: &Matrix4<f64>, input_width: u32, input_height: u32) -> Self {
        Self {
            scale_x: m[(0, 0)],
            scale_y: m[(1, 1)],
            offset_x: m[(0, 3)],
            offset_y: m[(1, 3)],
            resized_width: input_width,
            resized_height: input_height,
            input_width,
            input_height,
        }
    }

    /// Maps an input pixel back to the original image (`ida⁻¹`).
    pub fn to_original(&self, u: f64, v: f64) -> (f64, f64) {
        (
            (u - self.offset_x) / self.scale_x,
            (v - self.offset_y) / self.scale_y,
        )
    }

    /// Maps an original pixel to the network input (`ida`).
    pub fn to_input(&self, u: f64, v: f64) -> (f64, f64) {
        (
            self.scale_x * u + self.offset_x,
            self.scale_y * v + self.offset_y,
        )
    }

    /// The official 4×4 `ida_mat`.
    pub fn matrix(&self) -> Matrix4<f64> {
        Matrix4::new(
            self.scale_x,
            0.0,
            0.0,
            self.offset_x, //
            0.0,
            self.scale_y,
            0.0,
            self.offset_y, //
            0.0,
            0.0,
            1.0,
            0.0, //
            0.0,
            0.0,
            0.0,
            1.0,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn official_dair_resize_is_point_eight_without_crop() {
        let t = ImageTransform::official_test(1920, 1080, 1536, 864);
        assert_eq!((t.scale_x, t.offset_x, t.offset_y), (0.8, 0.0, 0.0));
        assert_eq!((t.resized_width, t.resized_height), (1536, 864));
        let g = ImageTransform::official_test(1920, 1080, 512, 288);
        assert!((g.scale_x - 0.266_666_666).abs() < 1e-8);
        assert_eq!((g.offset_x, g.offset_y), (0.0, 0.0));
        let (u, v) = g.to_original(511.0, 287.0);
        let (u2, v2) = g.to_input(u, v);
        assert!((u2 - 511.0).abs() < 1e-9 && (v2 - 287.0).abs() < 1e-9);
    }

    #[test]
    fn aspect_mismatch_crops_bottom_and_centre() {
        // 4:3 image into a 16:9 input: scaled by width, cropped at the top (bottom kept).
        let t = ImageTransform::official_test(1280, 960, 1536, 864);
        assert_eq!(t.scale_x, 1.2);
        assert_eq!((t.resized_width, t.resized_height), (1536, 1152));
        assert_eq!((t.offset_x, t.offset_y), (0.0, -288.0));
    }
}
