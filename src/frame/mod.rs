//! Frames: decoded camera images with their stamp and frame id.
//!
//! The decoders work on the raw fields of `sensor_msgs/Image` ([`decode_raw`]) and
//! `sensor_msgs/CompressedImage` ([`decode_compressed`]), so they depend on no generated message
//! type. Every defect is a typed [`FrameError`] naming the field and the fix, with a stable
//! [`FrameError::cause`] used as a diagnostics counter key; no input makes them panic.

#![deny(missing_docs)]

pub mod compressed;
pub mod error;
pub mod raw;

pub use compressed::{CompressedFormat, decode_compressed};
pub use error::FrameError;
pub use raw::{RawEncoding, decode_raw};

use image::RgbImage;

/// One camera image, decoded to 8-bit RGB, with the header it came with.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Header stamp in nanoseconds since the epoch (`sec·10⁹ + nanosec`).
    pub stamp_ns: i64,
    /// Header `frame_id`: the camera optical frame the image was taken in.
    pub frame_id: String,
    /// The pixels, 8-bit RGB, row-major, tightly packed.
    pub image: RgbImage,
}

impl Frame {
    /// A frame from the fields of a `sensor_msgs/Image`.
    pub fn from_raw(
        stamp_ns: i64,
        frame_id: impl Into<String>,
        raw: &RawImage<'_>,
    ) -> Result<Self, FrameError> {
        Ok(Self {
            stamp_ns,
            frame_id: frame_id.into(),
            image: decode_raw(
                raw.encoding,
                raw.width,
                raw.height,
                raw.step,
                raw.is_bigendian,
                raw.data,
            )?,
        })
    }

    /// A frame from the fields of a `sensor_msgs/CompressedImage`.
    pub fn from_compressed(
        stamp_ns: i64,
        frame_id: impl Into<String>,
        format: &str,
        data: &[u8],
    ) -> Result<Self, FrameError> {
        Ok(Self {
            stamp_ns,
            frame_id: frame_id.into(),
            image: decode_compressed(format, data)?,
        })
    }

    /// Image width in pixels.
    pub fn width(&self) -> u32 {
        self.image.width()
    }

    /// Image height in pixels.
    pub fn height(&self) -> u32 {
        self.image.height()
    }

    /// Checks that the image has the size the calibration was made for.
    pub fn check_size(&self, width: u32, height: u32) -> Result<(), FrameError> {
        if self.width() == width && self.height() == height {
            Ok(())
        } else {
            Err(FrameError::SizeMismatch {
                width: self.width(),
                height: self.height(),
                calib_width: width,
                calib_height: height,
            })
        }
    }
}

/// The fields of a `sensor_msgs/Image` that the decoder reads, borrowed from the message.
#[derive(Debug, Clone, Copy)]
pub struct RawImage<'a> {
    /// `encoding`, e.g. `rgb8`, `bgr8`, `mono8`.
    pub encoding: &'a str,
    /// `width` in pixels.
    pub width: u32,
    /// `height` in pixels.
    pub height: u32,
    /// `step`: bytes per row, ≥ width × bytes per pixel.
    pub step: u32,
    /// `is_bigendian != 0`: byte order of multi-byte pixels.
    pub is_bigendian: bool,
    /// `data`: at least `step × height` bytes.
    pub data: &'a [u8],
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn size_check_names_both_sizes() {
        let frame = Frame {
            stamp_ns: 0,
            frame_id: "cam".into(),
            image: RgbImage::new(4, 2),
        };
        assert!(frame.check_size(4, 2).is_ok());
        let err = frame.check_size(1920, 1080).unwrap_err();
        assert_eq!(err.cause(), "size_mismatch");
        assert!(err.to_string().contains("1920×1080"), "{err}");
    }
}
