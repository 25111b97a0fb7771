//! ROS 2 wire types, generated at build time from the `.msg` files in `msg/`.
//!
//! `msg/` is the single source of truth: `build.rs` parses every `msg/<package>/<Name>.msg` and
//! emits one module per package (`msgs::sensor_msgs::Image`, `msgs::vision_msgs::Detection3D`, …).
//! Each struct keeps the `.msg` field order (CDR is positional), derives `serde` so the same type
//! works with ros2-client (which serialises through CDR with serde) and with [`cdr`], implements
//! `Default` with the `.msg` default values (e.g. `Quaternion::w == 1.0`), carries the `.msg`
//! constants as associated consts, and implements [`RosMessage`], which gives its ROS type name,
//! its `ros2msg` schema text (as rosbag2 and MCAP store it) and its REP-2011 type hash.
//!
//! Mapping: `bool`→`bool`, `byte`/`char`/`uint8`→`u8`, `intN`/`uintN`→`iN`/`uN`, `float32/64`→
//! `f32/f64`, `string` and `string<=N`→`String`, `T[N]`→`[T; N]`, `T[]` and `T[<=N]`→`Vec<T>`.
//! Byte sequences (`uint8[]`, e.g. image data) serialise through `serde_bytes`, so a 6 MB frame
//! is one `memcpy`, with the same bytes as element-wise CDR. Bounds of bounded types are not
//! enforced on serialisation.
//!
//! What this module does not own: conversions to domain types (they live beside their users) and
//! QoS/topics (`ros`).

#![deny(missing_docs)]

pub mod cdr;

/// Static description of one generated message type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageType {
    /// ROS 2 type name, `pkg/msg/Name` (e.g. `sensor_msgs/msg/Image`).
    pub name: &'static str,
    /// The `ros2msg` schema text: the normalised definition, then for each dependency (depth-first,
    /// each once) a line of 80 `=`, `MSG: pkg/Name` and its definition. This is the encoding
    /// rosbag2 stores in MCAP schemas and the sqlite3 `message_definitions` table.
    pub definition: &'static str,
    /// REP-2011 type description hash, `RIHS01_<sha256 hex>`.
    pub type_hash: &'static str,
}

impl MessageType {
    /// The package, e.g. `sensor_msgs`.
    pub fn package(&self) -> &'static str {
        self.name.split('/').next().unwrap_or(self.name)
    }

    /// The bare type name, e.g. `Image`.
    pub fn short_name(&self) -> &'static str {
        self.name.rsplit('/').next().unwrap_or(self.name)
    }

    /// The name in ros2-client's form (for `Node::create_topic`).
    pub fn ros2_client_type(&self) -> ros2_client::MessageTypeName {
        ros2_client::MessageTypeName::new(self.package(), self.short_name())
    }

    /// Looks up a generated type by its ROS name. Accepts `pkg/msg/Name` and `pkg/Name`.
    pub fn find(name: &str) -> Option<&'static MessageType> {
        let full;
        let name = match name.split('/').collect::<Vec<_>>()[..] {
            [pkg, n] => {
                full = format!("{pkg}/msg/{n}");
                full.as_str()
            }
            _ => name,
        };
        MESSAGE_TYPES
            .binary_search_by(|t| t.name.cmp(name))
            .ok()
            .map(|i| &MESSAGE_TYPES[i])
    }
}

/// A ROS 2 message type generated from `msg/`.
pub trait RosMessage:
    serde::Serialize + serde::de::DeserializeOwned + Clone + std::fmt::Debug + Default
{
    /// Name, schema text and type hash of this type.
    const TYPE: MessageType;
}

/// Serde adapter for fixed-size arrays `T[N]` of any length (serde's own impls stop at 32, and
/// `float64[36]` covariances are longer). Serialises as a CDR array: elements only, no length.
pub mod fixed_array {
    use serde::de::{Error, SeqAccess, Visitor};
    use serde::ser::SerializeTuple;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    /// Serialises `[T; N]` as a tuple of `N` elements.
    pub fn serialize<S, T, const N: usize>(value: &[T; N], serializer: S) -> Result<S::Ok, S::Error>
    where
        S: Serializer,
        T: Serialize,
    {
        let mut tuple = serializer.serialize_tuple(N)?;
        for item in value {
            tuple.serialize_element(item)?;
        }
        tuple.end()
    }

    /// Deserialises `[T; N]` from a tuple of exactly `N` elements.
    pub fn deserialize<'de, D, T, const N: usize>(deserializer: D) -> Result<[T; N], D::Error>
    where
        D: Deserializer<'de>,
        T: Deserialize<'de>,
    {
        struct ArrayVisitor<T, const N: usize>(std::marker::PhantomData<T>);
        impl<'de, T: Deserialize<'de>, const N: usize> Visitor<'de> for ArrayVisitor<T, N> {
            type Value = [T; N];
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "an array of {N} elements")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<[T; N], A::Error> {
                let mut items = Vec::with_capacity(N);
                for i in 0..N {
                    match seq.next_element()? {
                        Some(v) => items.push(v),
                        None => return Err(A::Error::invalid_length(i, &self)),
                    }
                }
                items
                    .try_into()
                    .map_err(|_| A::Error::custom("invariant: exactly N elements were collected"))
            }
        }
        deserializer.deserialize_tuple(N, ArrayVisitor::<T, N>(std::marker::PhantomData))
    }
}

#[allow(clippy::all, clippy::pedantic)]
#[macro_use]
mod generated {
    use super::{MessageType, RosMessage};
    include!(concat!(env!("OUT_DIR"), "/ros_msgs.rs"));
}

pub use generated::*;

/// Why a run-time (by type name) conversion failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DynamicError {
    /// The type is not generated from `msg/`.
    #[error("unknown message type {0} (not in msg/)")]
    UnknownType(String),
    /// The CDR payload did not decode.
    #[error(transparent)]
    Cdr(#[from] cdr::CdrError),
    /// The JSON value does not have the type's fields.
    #[error("JSON is not a valid {type_name}: {source}")]
    Json {
        /// The ROS type name.
        type_name: String,
        /// The serde_json error.
        source: serde_json::Error,
    },
}

/// Decodes a CDR payload of the type named `type_name` (`pkg/msg/Name`) into JSON whose keys are
/// the `.msg` field names (byte arrays become arrays of numbers).
///
/// # Errors
/// [`DynamicError::UnknownType`] or [`DynamicError::Cdr`].
pub fn cdr_to_json(type_name: &str, payload: &[u8]) -> Result<serde_json::Value, DynamicError> {
    dispatch_message_type!(
        type_name,
        |T| {
            let msg: T = cdr::decode(payload)?;
            serde_json::to_value(&msg).map_err(|source| DynamicError::Json {
                type_name: type_name.to_string(),
                source,
            })
        },
        Err(DynamicError::UnknownType(type_name.to_string()))
    )
}

/// Encodes JSON (as produced by [`cdr_to_json`]) of the type named `type_name` as CDR.
///
/// # Errors
/// [`DynamicError::UnknownType`], [`DynamicError::Json`] or [`DynamicError::Cdr`].
pub fn json_to_cdr(type_name: &str, value: &serde_json::Value) -> Result<Vec<u8>, DynamicError> {
    dispatch_message_type!(
        type_name,
        |T| {
            let msg: T = <T as serde::Deserialize>::deserialize(value).map_err(|source| {
                DynamicError::Json {
                    type_name: type_name.to_string(),
                    source,
                }
            })?;
            Ok(cdr::encode(&msg)?)
        },
        Err(DynamicError::UnknownType(type_name.to_string()))
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn message_types_sorted_and_findable() {
        assert!(MESSAGE_TYPES.windows(2).all(|w| w[0].name < w[1].name));
        let image = MessageType::find("sensor_msgs/msg/Image").expect("Image generated");
        assert_eq!(image, &<sensor_msgs::Image as RosMessage>::TYPE);
        assert_eq!(MessageType::find("sensor_msgs/Image"), Some(image));
        assert_eq!(
            (image.package(), image.short_name()),
            ("sensor_msgs", "Image")
        );
        assert!(MessageType::find("sensor_msgs/msg/PointCloud2").is_none());
    }

    #[test]
    fn json_round_trip_by_type_name() {
        let info = sensor_msgs::CameraInfo {
            distortion_model: "plumb_bob".into(),
            d: vec![0.1, -0.2],
            k: [1.0, 0.0, 2.0, 0.0, 3.0, 4.0, 0.0, 0.0, 1.0],
            ..Default::default()
        };
        let bytes = cdr::encode(&info).expect("encode");
        let json = cdr_to_json("sensor_msgs/msg/CameraInfo", &bytes).expect("to json");
        assert_eq!(json["k"][4], 3.0);
        assert_eq!(
            json_to_cdr("sensor_msgs/msg/CameraInfo", &json).expect("to cdr"),
            bytes
        );
        assert!(matches!(
            cdr_to_json("sensor_msgs/msg/PointCloud2", &bytes),
            Err(DynamicError::UnknownType(_))
        ));
        let err = json_to_cdr("sensor_msgs/msg/Image", &serde_json::json!({"height": 1}))
            .expect_err("missing fields");
        assert!(err.to_string().contains("sensor_msgs/msg/Image"), "{err}");
    }

    #[test]
    fn defaults_follow_msg_file() {
        let q = geometry_msgs::Quaternion::default();
        assert_eq!((q.x, q.y, q.z, q.w), (0.0, 0.0, 0.0, 1.0));
        assert_eq!(
            geometry_msgs::PoseWithCovariance::default().covariance,
            [0.0; 36]
        );
    }

    #[test]
    fn constants_generated() {
        assert_eq!(diagnostic_msgs::DiagnosticStatus::WARN, 1u8);
        assert_eq!(visualization_msgs::Marker::DELETEALL, 3i32);
        assert_eq!(
            visualization_msgs::Marker::MODIFY,
            visualization_msgs::Marker::ADD
        );
    }

    #[test]
    fn schema_text_lists_dependencies_once() {
        let def = <sensor_msgs::CameraInfo as RosMessage>::TYPE.definition;
        assert!(def.starts_with("std_msgs/Header header\nuint32 height\n"));
        let sep = format!("{}\n", "=".repeat(80));
        let sections: Vec<&str> = def.split(sep.as_str()).collect();
        assert_eq!(
            sections.len(),
            4,
            "CameraInfo + Header + Time + RegionOfInterest: {def}"
        );
        assert!(sections[1].starts_with("MSG: std_msgs/Header\n"));
        assert!(sections[2].starts_with("MSG: builtin_interfaces/Time\n"));
        assert!(sections[3].starts_with("MSG: sensor_msgs/RegionOfInterest\n"));
        let marker = <visualization_msgs::MarkerArray as RosMessage>::TYPE.definition;
        assert_eq!(marker.matches("MSG: std_msgs/Header\n").count(), 1);
        assert_eq!(
            marker.matches("MSG: sensor_msgs/CompressedImage\n").count(),
            1
        );
    }
}
