//! Decoding the payload of a `sensor_msgs/CompressedImage` (JPEG or PNG) into 8-bit RGB.

use std::io::Cursor;
use std::panic::{AssertUnwindSafe, catch_unwind};

use image::codecs::jpeg::JpegDecoder;
use image::codecs::png::PngDecoder;
use image::{DynamicImage, ImageDecoder, ImageError, Limits, RgbImage};

use super::error::FrameError;
use super::raw::{MAX_SIDE, check_size};

/// Largest decoder allocation accepted, bytes (a 16384² RGBA image).
const MAX_ALLOC: u64 = 4 * (MAX_SIDE as u64) * (MAX_SIDE as u64);

const JPEG_SIGNATURE: &[u8] = &[0xff, 0xd8, 0xff];
const PNG_SIGNATURE: &[u8] = &[0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];

/// A supported codec of `sensor_msgs/CompressedImage`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CompressedFormat {
    /// JPEG (baseline or progressive).
    Jpeg,
    /// PNG (8- or 16-bit, grey, RGB, with or without alpha).
    Png,
}

impl CompressedFormat {
    /// Parses a `format` field as ROS publishers write it.
    ///
    /// Accepted: `jpeg`, `jpg`, `png` and the image_transport form
    /// `<encoding>; <codec> compressed <encoding>` (e.g. `bgr8; jpeg compressed bgr8`). The
    /// codec decides; the pixel encoding is irrelevant because the JPEG/PNG stream itself is in
    /// true colour order (OpenCV writes BGR input as a proper RGB file). An empty `format` is
    /// detected from the data's signature. `compressedDepth` streams are refused (depth images
    /// are not camera frames).
    pub fn parse(format: &str, data: &[u8]) -> Result<Self, FrameError> {
        let f = format.trim().to_ascii_lowercase();
        let unsupported = || FrameError::UnsupportedFormat {
            format: format.to_owned(),
        };
        if f.contains("compresseddepth") {
            return Err(unsupported());
        }
        let codec = f.rsplit(';').next().unwrap_or("");
        if codec.contains("jpeg") || codec.contains("jpg") {
            Ok(Self::Jpeg)
        } else if codec.contains("png") {
            Ok(Self::Png)
        } else if f.is_empty() {
            Self::detect(data).ok_or_else(unsupported)
        } else {
            Err(unsupported())
        }
    }

    /// The codec whose signature starts `data`, if any.
    pub fn detect(data: &[u8]) -> Option<Self> {
        if data.starts_with(JPEG_SIGNATURE) {
            Some(Self::Jpeg)
        } else if data.starts_with(PNG_SIGNATURE) {
            Some(Self::Png)
        } else {
            None
        }
    }

    /// Lower-case codec name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Jpeg => "jpeg",
            Self::Png => "png",
        }
    }
}

/// Decodes a `sensor_msgs/CompressedImage` (`format`, `data`) into an 8-bit RGB image.
///
/// Checks, in order: the format string, empty data, the codec signature against the format,
/// the end marker (JPEG `EOI`, PNG `IEND`: a stream cut short is [`FrameError::Truncated`]
/// rather than a half-grey image), the header size against [`MAX_SIDE`] before any pixel
/// allocation, then decodes. A panic inside the codec is caught and reported as
/// [`FrameError::Corrupt`].
pub fn decode_compressed(format: &str, data: &[u8]) -> Result<RgbImage, FrameError> {
    let codec = CompressedFormat::parse(format, data)?;
    if data.is_empty() {
        return Err(FrameError::EmptyData);
    }
    match CompressedFormat::detect(data) {
        Some(found) if found == codec => {}
        Some(found) => {
            return Err(FrameError::FormatMismatch {
                format: format.to_owned(),
                detected: found.name(),
            });
        }
        None => {
            return Err(FrameError::Corrupt {
                codec: codec.name(),
                message: format!("no {} signature at the start of the data", codec.name()),
            });
        }
    }
    check_end_marker(codec, data)?;
    let corrupt = |e: ImageError| FrameError::Corrupt {
        codec: codec.name(),
        message: e.to_string(),
    };
    let decoded = catch_unwind(AssertUnwindSafe(|| match codec {
        CompressedFormat::Jpeg => JpegDecoder::new(Cursor::new(data))
            .map_err(corrupt)
            .and_then(|d| finish(d, corrupt)),
        CompressedFormat::Png => PngDecoder::new(Cursor::new(data))
            .map_err(corrupt)
            .and_then(|d| finish(d, corrupt)),
    }));
    decoded.unwrap_or_else(|_| {
        Err(FrameError::Corrupt {
            codec: codec.name(),
            message: "the decoder panicked on this stream".into(),
        })
    })
}

fn finish(
    mut decoder: impl ImageDecoder,
    corrupt: impl Fn(ImageError) -> FrameError,
) -> Result<RgbImage, FrameError> {
    let (width, height) = decoder.dimensions();
    check_size(width, height)?;
    let mut limits = Limits::default();
    limits.max_image_width = Some(MAX_SIDE);
    limits.max_image_height = Some(MAX_SIDE);
    limits.max_alloc = Some(MAX_ALLOC);
    decoder.set_limits(limits).map_err(&corrupt)?;
    let image = DynamicImage::from_decoder(decoder).map_err(&corrupt)?;
    Ok(image.into_rgb8())
}

fn check_end_marker(codec: CompressedFormat, data: &[u8]) -> Result<(), FrameError> {
    let (ok, marker) = match codec {
        // Some cameras pad the stream with zero bytes after EOI.
        CompressedFormat::Jpeg => {
            let end = data.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1);
            (data[..end].ends_with(&[0xff, 0xd9]), "EOI (FF D9)")
        }
        CompressedFormat::Png => (data.windows(4).rev().any(|w| w == b"IEND"), "IEND"),
    };
    if ok {
        Ok(())
    } else {
        Err(FrameError::Truncated {
            codec: codec.name(),
            len: data.len(),
            marker,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn format_strings_as_publishers_write_them() {
        let parse = |f: &str| CompressedFormat::parse(f, &[]);
        assert_eq!(parse("jpeg"), Ok(CompressedFormat::Jpeg));
        assert_eq!(parse("JPG"), Ok(CompressedFormat::Jpeg));
        assert_eq!(parse("png"), Ok(CompressedFormat::Png));
        assert_eq!(
            parse("bgr8; jpeg compressed bgr8"),
            Ok(CompressedFormat::Jpeg)
        );
        assert_eq!(
            parse("rgb8; png compressed rgb8"),
            Ok(CompressedFormat::Png)
        );
        assert_eq!(
            parse("mono8; jpeg compressed mono8"),
            Ok(CompressedFormat::Jpeg)
        );
        for bad in ["16UC1; compressedDepth png", "theora", "webp", ""] {
            assert_eq!(
                parse(bad).map_err(|e| e.cause()),
                Err("unsupported_format"),
                "{bad}"
            );
        }
    }

    #[test]
    fn empty_format_is_detected_from_the_signature() {
        assert_eq!(
            CompressedFormat::parse("", PNG_SIGNATURE),
            Ok(CompressedFormat::Png)
        );
        assert_eq!(
            CompressedFormat::parse(" ", &[0xff, 0xd8, 0xff, 0xe0]),
            Ok(CompressedFormat::Jpeg)
        );
    }
}
