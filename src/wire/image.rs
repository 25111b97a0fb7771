//! Image messages → [`Frame`]: `sensor_msgs/Image` (raw encodings) and
//! `sensor_msgs/CompressedImage` (JPEG / PNG), stamp and `frame_id` from the header.

use super::time::{BadStamp, time_to_ns};
use crate::frame::{Frame, FrameError, RawImage};
use crate::msgs::sensor_msgs::{CompressedImage, Image};

/// Why an image message is not a frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImageMessageError {
    /// The header stamp is malformed.
    #[error(transparent)]
    Stamp(#[from] BadStamp),
    /// The pixels do not decode.
    #[error("image at {stamp_ns} ns: {source}")]
    Frame {
        /// The header stamp.
        stamp_ns: i64,
        /// The decoder's error.
        source: FrameError,
    },
}

impl ImageMessageError {
    /// The diagnostics counter key of the defect (`bad_stamp`, or the frame error's).
    pub fn cause(&self) -> &'static str {
        match self {
            Self::Stamp(_) => BadStamp::CAUSE,
            Self::Frame { source, .. } => source.cause(),
        }
    }
}

/// A frame from a `sensor_msgs/Image`.
///
/// # Errors
/// [`ImageMessageError`] naming the field at fault.
pub fn image_to_frame(msg: &Image) -> Result<Frame, ImageMessageError> {
    let stamp_ns = time_to_ns(&msg.header.stamp)?;
    let raw = RawImage {
        encoding: &msg.encoding,
        width: msg.width,
        height: msg.height,
        step: msg.step,
        is_bigendian: msg.is_bigendian != 0,
        data: &msg.data,
    };
    Frame::from_raw(stamp_ns, msg.header.frame_id.clone(), &raw)
        .map_err(|source| ImageMessageError::Frame { stamp_ns, source })
}

/// A frame from a `sensor_msgs/CompressedImage`.
///
/// # Errors
/// [`ImageMessageError`] naming the field at fault.
pub fn compressed_to_frame(msg: &CompressedImage) -> Result<Frame, ImageMessageError> {
    let stamp_ns = time_to_ns(&msg.header.stamp)?;
    Frame::from_compressed(
        stamp_ns,
        msg.header.frame_id.clone(),
        &msg.format,
        &msg.data,
    )
    .map_err(|source| ImageMessageError::Frame { stamp_ns, source })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_stamps_and_bad_pixels_are_refused_with_their_cause() {
        let mut img = Image::default();
        img.header.stamp.nanosec = 1_000_000_000;
        assert_eq!(image_to_frame(&img).unwrap_err().cause(), "bad_stamp");
        let mut img = Image {
            encoding: "yuv422".into(),
            width: 2,
            height: 2,
            step: 4,
            data: vec![0; 8],
            ..Default::default()
        };
        assert_eq!(
            image_to_frame(&img).unwrap_err().cause(),
            "unknown_encoding"
        );
        img.encoding = "rgb8".into();
        assert_eq!(image_to_frame(&img).unwrap_err().cause(), "step_too_small");
    }
}
