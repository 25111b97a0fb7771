//! Decoding the pixel buffer of a `sensor_msgs/Image` into 8-bit RGB.

use image::RgbImage;

use super::error::FrameError;

/// Largest accepted image side, pixels (raw and compressed).
pub const MAX_SIDE: u32 = 16_384;

/// The supported `encoding` strings, for error messages.
const SUPPORTED: &str = "rgb8, bgr8, rgba8, bgra8, mono8, mono16";

/// A supported raw pixel encoding (names as in ROS `sensor_msgs/image_encodings.hpp`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RawEncoding {
    /// `rgb8`: 3 bytes R, G, B.
    Rgb8,
    /// `bgr8`: 3 bytes B, G, R (the OpenCV order).
    Bgr8,
    /// `rgba8`: 4 bytes, alpha dropped.
    Rgba8,
    /// `bgra8`: 4 bytes, alpha dropped.
    Bgra8,
    /// `mono8`: 1 byte grey, replicated to R = G = B.
    Mono8,
    /// `mono16`: 2 bytes grey in the byte order of `is_bigendian`; the high byte is kept.
    Mono16,
}

impl RawEncoding {
    /// Parses an `encoding` field (ASCII case and surrounding blanks ignored).
    pub fn parse(encoding: &str) -> Result<Self, FrameError> {
        let e = encoding.trim().to_ascii_lowercase();
        Ok(match e.as_str() {
            "rgb8" => Self::Rgb8,
            "bgr8" => Self::Bgr8,
            "rgba8" => Self::Rgba8,
            "bgra8" => Self::Bgra8,
            "mono8" => Self::Mono8,
            "mono16" => Self::Mono16,
            _ => {
                return Err(FrameError::UnknownEncoding {
                    encoding: encoding.to_owned(),
                    supported: SUPPORTED,
                });
            }
        })
    }

    /// Bytes per pixel.
    pub fn bytes_per_pixel(self) -> u32 {
        match self {
            Self::Mono8 => 1,
            Self::Mono16 => 2,
            Self::Rgb8 | Self::Bgr8 => 3,
            Self::Rgba8 | Self::Bgra8 => 4,
        }
    }
}

/// Checks an image size against zero and [`MAX_SIDE`].
pub(crate) fn check_size(width: u32, height: u32) -> Result<(), FrameError> {
    if width == 0 || height == 0 {
        return Err(FrameError::ZeroSize { width, height });
    }
    if width > MAX_SIDE || height > MAX_SIDE {
        return Err(FrameError::TooLarge {
            width,
            height,
            max: MAX_SIDE,
        });
    }
    Ok(())
}

/// Decodes the fields of a `sensor_msgs/Image` into a tightly packed 8-bit RGB image.
///
/// `step` may exceed `width × bytes per pixel` (row padding is skipped); `data` must hold at
/// least `step × height` bytes (extra bytes are ignored). `is_bigendian` only matters for
/// `mono16`, whose high byte becomes the grey level.
pub fn decode_raw(
    encoding: &str,
    width: u32,
    height: u32,
    step: u32,
    is_bigendian: bool,
    data: &[u8],
) -> Result<RgbImage, FrameError> {
    let enc = RawEncoding::parse(encoding)?;
    check_size(width, height)?;
    let bpp = enc.bytes_per_pixel();
    let row_bytes = u64::from(width) * u64::from(bpp);
    if u64::from(step) < row_bytes {
        return Err(FrameError::StepTooSmall {
            step,
            width,
            bytes_per_pixel: bpp,
            min: row_bytes,
        });
    }
    if data.is_empty() {
        return Err(FrameError::EmptyData);
    }
    let needed = u64::from(step) * u64::from(height);
    if (data.len() as u64) < needed {
        return Err(FrameError::DataTooShort {
            len: data.len(),
            needed,
            step,
            height,
        });
    }
    // All sizes are now bounded by MAX_SIDE and data.len(), so usize arithmetic cannot overflow.
    let (step, row_bytes) = (step as usize, row_bytes as usize);
    let mut image = RgbImage::new(width, height);
    let out: &mut [u8] = &mut image;
    let rows = data
        .chunks(step)
        .zip(out.chunks_exact_mut(width as usize * 3));
    for (src, dst) in rows {
        convert_row(enc, is_bigendian, &src[..row_bytes], dst);
    }
    Ok(image)
}

fn convert_row(enc: RawEncoding, big_endian: bool, src: &[u8], dst: &mut [u8]) {
    let px = dst.chunks_exact_mut(3);
    match enc {
        RawEncoding::Rgb8 => dst.copy_from_slice(src),
        RawEncoding::Bgr8 => {
            // Element assignments (no per-pixel slice copy): this swap is the whole cost of a
            // bgr8 frame, 2 M pixels at 1080p.
            for (d, s) in px.zip(src.chunks_exact(3)) {
                d[0] = s[2];
                d[1] = s[1];
                d[2] = s[0];
            }
        }
        RawEncoding::Rgba8 => {
            for (d, s) in px.zip(src.chunks_exact(4)) {
                d.copy_from_slice(&s[..3]);
            }
        }
        RawEncoding::Bgra8 => {
            for (d, s) in px.zip(src.chunks_exact(4)) {
                d.copy_from_slice(&[s[2], s[1], s[0]]);
            }
        }
        RawEncoding::Mono8 => {
            for (d, &g) in px.zip(src) {
                d.fill(g);
            }
        }
        RawEncoding::Mono16 => {
            let high = usize::from(!big_endian);
            for (d, s) in px.zip(src.chunks_exact(2)) {
                d.fill(s[high]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn bgr8_with_padding_swaps_channels_and_skips_padding() {
        // 2×2, step 8 (6 pixel bytes + 2 padding bytes per row).
        let data = [
            1, 2, 3, 4, 5, 6, 99, 99, //
            7, 8, 9, 10, 11, 12, 99, 99,
        ];
        let img = decode_raw("bgr8", 2, 2, 8, false, &data).unwrap();
        assert_eq!(img.get_pixel(0, 0).0, [3, 2, 1]);
        assert_eq!(img.get_pixel(1, 0).0, [6, 5, 4]);
        assert_eq!(img.get_pixel(1, 1).0, [12, 11, 10]);
    }

    #[test]
    fn mono16_keeps_the_high_byte_in_either_order() {
        let le = decode_raw("mono16", 2, 1, 4, false, &[0x34, 0x12, 0xff, 0xab]).unwrap();
        assert_eq!(le.get_pixel(0, 0).0, [0x12; 3]);
        assert_eq!(le.get_pixel(1, 0).0, [0xab; 3]);
        let be = decode_raw("mono16", 2, 1, 4, true, &[0x12, 0x34, 0xab, 0xff]).unwrap();
        assert_eq!(be, le);
    }

    #[test]
    fn rgba_and_bgra_drop_alpha() {
        let rgba = decode_raw("rgba8", 1, 1, 4, false, &[10, 20, 30, 255]).unwrap();
        let bgra = decode_raw("bgra8", 1, 1, 4, false, &[30, 20, 10, 0]).unwrap();
        assert_eq!(rgba.get_pixel(0, 0).0, [10, 20, 30]);
        assert_eq!(bgra, rgba);
    }

    #[test]
    fn last_row_must_be_complete_to_step() {
        // step·height = 16 bytes; 14 bytes hold every pixel but not the last row's padding:
        // ROS requires data.len() == step·height, so it is refused.
        let err = decode_raw("rgb8", 2, 2, 8, false, &[0; 14]).unwrap_err();
        assert_eq!(err.cause(), "data_too_short");
        assert!(err.to_string().contains("needs 16"), "{err}");
    }

    #[test]
    fn oversized_headers_are_refused_before_allocating() {
        let err = decode_raw("rgb8", MAX_SIDE + 1, 1, u32::MAX, false, &[0; 4]).unwrap_err();
        assert_eq!(err.cause(), "too_large");
        let err = decode_raw("rgb8", u32::MAX, u32::MAX, u32::MAX, false, &[1]).unwrap_err();
        assert_eq!(err.cause(), "too_large");
    }

    proptest! {
        #[test]
        fn random_fields_never_panic(
            enc in prop::sample::select(vec!["rgb8", "bgr8", "mono8", "mono16", "rgba8", "x"]),
            width in 0u32..40,
            height in 0u32..40,
            step in 0u32..200,
            big in any::<bool>(),
            data in prop::collection::vec(any::<u8>(), 0..2000),
        ) {
            match decode_raw(enc, width, height, step, big, &data) {
                Ok(img) => prop_assert_eq!((img.width(), img.height()), (width, height)),
                Err(e) => prop_assert!(!e.cause().is_empty()),
            }
        }
    }
}
