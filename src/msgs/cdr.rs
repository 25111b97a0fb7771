//! CDR encoding of ROS 2 messages, as on the DDS wire and in rosbag2.
//!
//! A serialised message is the 4-byte encapsulation header followed by the plain-CDR body:
//! `00 01 00 00` for little-endian (`CDR_LE`, what every ROS 2 RMW writes), `00 00 00 00` for
//! big-endian (`CDR_BE`, accepted on read). Alignment of multi-byte primitives is relative to the
//! first byte *after* the header. The body codec is the `cdr-encoding` crate (the one RustDDS and
//! ros2-client use); its output is checked byte for byte against `rosbags` in the test suite, so
//! bags, the node and peers all agree on one encoding.

use byteorder::{BigEndian, LittleEndian};
use serde::Serialize;
use serde::de::DeserializeOwned;

/// Encapsulation header of little-endian plain CDR (`CDR_LE`).
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Largest end padding a ROS 2 writer appends after the last member (to a 4-byte boundary).
const MAX_END_PADDING: usize = 3;

/// Why a CDR payload could not be encoded or decoded.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CdrError {
    /// The payload is shorter than the 4-byte encapsulation header.
    #[error("CDR payload of {len} bytes is shorter than the 4-byte encapsulation header")]
    MissingHeader {
        /// Payload length in bytes.
        len: usize,
    },
    /// The encapsulation header is not plain CDR (little- or big-endian).
    #[error(
        "unsupported CDR encapsulation {:02x} {:02x} (expected 00 01 for CDR_LE or 00 00 for CDR_BE)",
        .header[0], .header[1]
    )]
    Encapsulation {
        /// The first two header bytes (representation identifier).
        header: [u8; 2],
    },
    /// The body ended before the message did.
    #[error("CDR payload too short for {type_name}: {len} bytes end before the message does")]
    TooShort {
        /// Rust type being decoded.
        type_name: &'static str,
        /// Payload length in bytes, header included.
        len: usize,
    },
    /// More bytes follow the message than end padding allows: most likely the wrong type.
    #[error(
        "CDR payload for {type_name} has {extra} unread bytes after the message (of {len}); wrong message type?"
    )]
    TrailingBytes {
        /// Rust type being decoded.
        type_name: &'static str,
        /// Bytes left over.
        extra: usize,
        /// Payload length in bytes, header included.
        len: usize,
    },
    /// Any other decode failure (bad UTF-8, bad bool, …).
    #[error("CDR decode of {type_name} failed: {source}")]
    Decode {
        /// Rust type being decoded.
        type_name: &'static str,
        /// The codec's error.
        source: cdr_encoding::Error,
    },
    /// Encoding failed (only possible for types serde cannot express in CDR).
    #[error("CDR encode of {type_name} failed: {source}")]
    Encode {
        /// Rust type being encoded.
        type_name: &'static str,
        /// The codec's error.
        source: cdr_encoding::Error,
    },
}

/// Serialises `msg` as little-endian CDR with the `00 01 00 00` header.
///
/// # Errors
/// [`CdrError::Encode`] only for types that are not CDR-expressible (never for generated types).
pub fn encode<T: Serialize>(msg: &T) -> Result<Vec<u8>, CdrError> {
    let mut buf = Vec::new();
    encode_into(msg, &mut buf)?;
    Ok(buf)
}

/// Like [`encode`], but appends into `buf` after clearing it, reusing its allocation.
///
/// # Errors
/// As [`encode`].
pub fn encode_into<T: Serialize>(msg: &T, buf: &mut Vec<u8>) -> Result<(), CdrError> {
    buf.clear();
    buf.extend_from_slice(&CDR_LE_HEADER);
    cdr_encoding::to_writer::<T, LittleEndian, _>(&mut *buf, msg).map_err(|source| {
        CdrError::Encode {
            type_name: std::any::type_name::<T>(),
            source,
        }
    })
}

/// Deserialises a CDR payload (header included) into `T`.
///
/// # Errors
/// [`CdrError::MissingHeader`], [`CdrError::Encapsulation`], [`CdrError::TooShort`],
/// [`CdrError::TrailingBytes`] or [`CdrError::Decode`], each naming the type.
pub fn decode<T: DeserializeOwned>(payload: &[u8]) -> Result<T, CdrError> {
    let type_name = std::any::type_name::<T>();
    let len = payload.len();
    if len < CDR_LE_HEADER.len() {
        return Err(CdrError::MissingHeader { len });
    }
    let body = &payload[CDR_LE_HEADER.len()..];
    let result = match [payload[0], payload[1]] {
        [0x00, 0x01] => cdr_encoding::from_bytes::<T, LittleEndian>(body),
        [0x00, 0x00] => cdr_encoding::from_bytes::<T, BigEndian>(body),
        header => return Err(CdrError::Encapsulation { header }),
    };
    let (value, used) = result.map_err(|source| match source {
        cdr_encoding::Error::Eof => CdrError::TooShort { type_name, len },
        source => CdrError::Decode { type_name, source },
    })?;
    let extra = body.len() - used;
    if extra > MAX_END_PADDING {
        return Err(CdrError::TrailingBytes {
            type_name,
            extra,
            len,
        });
    }
    Ok(value)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::{builtin_interfaces, geometry_msgs, sensor_msgs, std_msgs};

    fn header() -> std_msgs::Header {
        std_msgs::Header {
            stamp: builtin_interfaces::Time {
                sec: 1_700_000_000,
                nanosec: 123_456_789,
            },
            frame_id: "cam".into(),
        }
    }

    #[test]
    fn header_bytes_follow_cdr_layout() {
        let bytes = encode(&header()).expect("encode");
        let mut want = vec![0, 1, 0, 0];
        want.extend_from_slice(&1_700_000_000i32.to_le_bytes());
        want.extend_from_slice(&123_456_789u32.to_le_bytes());
        want.extend_from_slice(&4u32.to_le_bytes()); // "cam" + NUL
        want.extend_from_slice(b"cam\0");
        assert_eq!(bytes, want);
        assert_eq!(
            decode::<std_msgs::Header>(&bytes).expect("decode"),
            header()
        );
    }

    #[test]
    fn alignment_is_relative_to_after_header() {
        let t = geometry_msgs::TransformStamped {
            header: std_msgs::Header {
                stamp: builtin_interfaces::Time::default(),
                frame_id: "abc".into(),
            },
            child_frame_id: String::new(),
            transform: geometry_msgs::Transform {
                translation: geometry_msgs::Vector3 {
                    x: 1.5,
                    y: 0.0,
                    z: 0.0,
                },
                rotation: geometry_msgs::Quaternion::default(),
            },
        };
        let bytes = encode(&t).expect("encode");
        // body: time 0..8, len 8..12, "abc\0" 12..16, len 16..20, "\0" 20..21, pad to 24, x 24..32.
        assert_eq!(&bytes[4 + 24..4 + 32], &1.5f64.to_le_bytes());
        assert_eq!(
            decode::<geometry_msgs::TransformStamped>(&bytes).expect("decode"),
            t
        );
    }

    #[test]
    fn image_bytes_fast_path_matches_element_wise() {
        #[derive(serde::Serialize)]
        struct ElementWise {
            header: std_msgs::Header,
            height: u32,
            width: u32,
            encoding: String,
            is_bigendian: u8,
            step: u32,
            data: Vec<u8>, // serialised as a sequence of u8, one element at a time
        }
        let data: Vec<u8> = (0..(7 * 5 * 3)).map(|i| (i * 37 % 251) as u8).collect();
        let img = sensor_msgs::Image {
            header: header(),
            height: 5,
            width: 7,
            encoding: "bgr8".into(),
            is_bigendian: 0,
            step: 21,
            data: data.clone(),
        };
        let slow = ElementWise {
            header: header(),
            height: 5,
            width: 7,
            encoding: "bgr8".into(),
            is_bigendian: 0,
            step: 21,
            data,
        };
        let fast_bytes = encode(&img).expect("encode");
        assert_eq!(fast_bytes, encode(&slow).expect("encode"));
        assert_eq!(
            decode::<sensor_msgs::Image>(&fast_bytes).expect("decode"),
            img
        );
    }

    #[test]
    fn full_hd_image_round_trip() {
        let img = sensor_msgs::Image {
            height: 1080,
            width: 1920,
            encoding: "bgr8".into(),
            step: 1920 * 3,
            data: vec![7u8; 1920 * 1080 * 3],
            ..Default::default()
        };
        let bytes = encode(&img).expect("encode");
        // body: stamp 0..8, frame_id 8..13, pad, height/width 16..24, "bgr8" 24..33,
        // is_bigendian 33, pad, step 36..40, data length 40..44, data from 44.
        assert_eq!(bytes.len(), 4 + 44 + 1920 * 1080 * 3);
        assert_eq!(decode::<sensor_msgs::Image>(&bytes).expect("decode"), img);
    }

    #[test]
    fn bad_payloads_are_named_errors() {
        let good = encode(&header()).expect("encode");
        assert!(matches!(
            decode::<std_msgs::Header>(&good[..2]),
            Err(CdrError::MissingHeader { len: 2 })
        ));
        let mut wrong = good.clone();
        wrong[1] = 0x07;
        let err = decode::<std_msgs::Header>(&wrong).expect_err("bad header");
        assert!(
            matches!(err, CdrError::Encapsulation { header: [0, 7] }),
            "{err}"
        );
        let err = decode::<std_msgs::Header>(&good[..good.len() - 3]).expect_err("short");
        assert!(matches!(err, CdrError::TooShort { .. }), "{err}");
        assert!(err.to_string().contains("Header"), "{err}");
        let mut long = good.clone();
        long.extend_from_slice(&[0; 8]);
        let err = decode::<std_msgs::Header>(&long).expect_err("trailing");
        assert!(
            matches!(err, CdrError::TrailingBytes { extra: 8, .. }),
            "{err}"
        );
    }

    #[test]
    fn big_endian_payload_decodes() {
        let mut be = vec![0, 0, 0, 0];
        be.extend_from_slice(&5i32.to_be_bytes());
        be.extend_from_slice(&6u32.to_be_bytes());
        let t: builtin_interfaces::Time = decode(&be).expect("decode");
        assert_eq!((t.sec, t.nanosec), (5, 6));
    }
}
