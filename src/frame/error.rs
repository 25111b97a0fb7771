//! Why an image message could not be turned into a frame.

/// A defect of an image message: which field, what is wrong, how to fix it.
///
/// [`FrameError::cause`] is a short stable key (`snake_case`) for the diagnostics counters of
/// malformed inputs; the `Display` text is for the log.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// `encoding` names no supported pixel format.
    #[error(
        "field `encoding`: unsupported image encoding `{encoding}`; publish one of {supported} \
         (e.g. through image_proc / cv_bridge)"
    )]
    UnknownEncoding {
        /// The encoding as received.
        encoding: String,
        /// The supported encodings, comma separated.
        supported: &'static str,
    },
    /// `width` or `height` is zero.
    #[error("fields `width`/`height`: image size {width}×{height} must be positive")]
    ZeroSize {
        /// `width`.
        width: u32,
        /// `height`.
        height: u32,
    },
    /// The image is larger than the decoder accepts.
    #[error(
        "fields `width`/`height`: image size {width}×{height} exceeds the limit of {max}×{max} \
         pixels; check the publisher's size fields"
    )]
    TooLarge {
        /// `width`.
        width: u32,
        /// `height`.
        height: u32,
        /// Largest accepted side.
        max: u32,
    },
    /// `step` is smaller than one row of pixels.
    #[error(
        "field `step`: {step} bytes per row is less than width {width} × {bytes_per_pixel} \
         bytes per pixel = {min}; set step to at least {min} (rows may be padded, not cut)"
    )]
    StepTooSmall {
        /// `step`.
        step: u32,
        /// `width`.
        width: u32,
        /// Bytes per pixel of the encoding.
        bytes_per_pixel: u32,
        /// The smallest valid step.
        min: u64,
    },
    /// `data` holds fewer bytes than `step × height`.
    #[error(
        "field `data`: {len} bytes, but step {step} × height {height} needs {needed}; \
         the message is truncated or step/height are wrong"
    )]
    DataTooShort {
        /// `data.len()`.
        len: usize,
        /// `step × height`.
        needed: u64,
        /// `step`.
        step: u32,
        /// `height`.
        height: u32,
    },
    /// `data` is empty.
    #[error("field `data` is empty: the publisher sent no image bytes")]
    EmptyData,
    /// A compressed image's `format` names no supported codec.
    #[error(
        "field `format`: unsupported compressed format `{format}`; publish `jpeg` or `png` \
         (image_transport `compressed`, not `compressedDepth` or `theora`)"
    )]
    UnsupportedFormat {
        /// The format as received.
        format: String,
    },
    /// `format` says one codec, the bytes are another.
    #[error(
        "field `format` says `{format}` but `data` starts with a {detected} signature; fix the \
         publisher's format string"
    )]
    FormatMismatch {
        /// The format as received.
        format: String,
        /// The codec found in the data.
        detected: &'static str,
    },
    /// The compressed stream ends before its end marker.
    #[error(
        "field `data`: the {codec} stream is truncated ({len} bytes, no {marker} marker); the \
         message was cut in transport or by the publisher"
    )]
    Truncated {
        /// `jpeg` or `png`.
        codec: &'static str,
        /// `data.len()`.
        len: usize,
        /// The missing end marker.
        marker: &'static str,
    },
    /// The codec rejected the compressed stream.
    #[error("field `data`: corrupt {codec} stream: {message}")]
    Corrupt {
        /// `jpeg` or `png`.
        codec: &'static str,
        /// The codec's message.
        message: String,
    },
    /// The decoded image is not the size the calibration was made for.
    #[error(
        "image is {width}×{height} but the camera is calibrated for \
         {calib_width}×{calib_height}; publish the calibrated resolution or update camera_info"
    )]
    SizeMismatch {
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
        /// Calibrated width.
        calib_width: u32,
        /// Calibrated height.
        calib_height: u32,
    },
}

impl FrameError {
    /// Stable diagnostics key of the defect.
    pub fn cause(&self) -> &'static str {
        match self {
            Self::UnknownEncoding { .. } => "unknown_encoding",
            Self::ZeroSize { .. } => "zero_size",
            Self::TooLarge { .. } => "too_large",
            Self::StepTooSmall { .. } => "step_too_small",
            Self::DataTooShort { .. } => "data_too_short",
            Self::EmptyData => "empty_data",
            Self::UnsupportedFormat { .. } => "unsupported_format",
            Self::FormatMismatch { .. } => "format_mismatch",
            Self::Truncated { .. } => "truncated_compressed",
            Self::Corrupt { .. } => "corrupt_compressed",
            Self::SizeMismatch { .. } => "size_mismatch",
        }
    }
}
