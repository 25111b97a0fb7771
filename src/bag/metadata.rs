//! rosbag2 `metadata.yaml`: the bag directory's table of contents.
//!
//! Writing follows rosbag2 Jazzy (version 9: `offered_qos_profiles` as a YAML list,
//! `type_description_hash`, `ros_distro`). Reading accepts versions 1–9: fields added later are
//! optional, and `offered_qos_profiles` may be the old YAML-in-a-string or the v9 list.

use serde::{Deserialize, Serialize};

/// Metadata version written by [`crate::bag::BagWriter`] (rosbag2 Jazzy).
pub const METADATA_VERSION: u32 = 9;

/// File name of the metadata file inside a bag directory.
pub const METADATA_FILE: &str = "metadata.yaml";

/// Top level of `metadata.yaml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetadataFile {
    /// The one top-level key rosbag2 writes.
    pub rosbag2_bagfile_information: BagMetadata,
}

/// `rosbag2_bagfile_information`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BagMetadata {
    /// Metadata format version (1–9).
    pub version: u32,
    /// Storage plugin: `mcap` or `sqlite3`.
    pub storage_identifier: String,
    /// Bag duration.
    #[serde(default)]
    pub duration: Duration,
    /// Time of the first message.
    #[serde(default)]
    pub starting_time: StartingTime,
    /// Total number of messages.
    #[serde(default)]
    pub message_count: u64,
    /// Topics and their message counts.
    #[serde(default)]
    pub topics_with_message_count: Vec<TopicWithCount>,
    /// `zstd` or empty.
    #[serde(default)]
    pub compression_format: String,
    /// `file`, `message` or empty.
    #[serde(default)]
    pub compression_mode: String,
    /// Storage files relative to the bag directory, in read order.
    #[serde(default)]
    pub relative_file_paths: Vec<String>,
    /// Per-file statistics (version ≥ 5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub files: Option<Vec<FileInfo>>,
    /// Free-form key/value pairs (version ≥ 6); `~` when empty.
    #[serde(default)]
    pub custom_data: Option<std::collections::BTreeMap<String, String>>,
    /// ROS distribution that wrote the bag (version ≥ 8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ros_distro: Option<String>,
}

/// `{nanoseconds: N}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Duration {
    /// Duration in nanoseconds.
    pub nanoseconds: u64,
}

/// `{nanoseconds_since_epoch: N}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct StartingTime {
    /// Nanoseconds since the Unix epoch.
    pub nanoseconds_since_epoch: u64,
}

/// One entry of `topics_with_message_count`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TopicWithCount {
    /// The topic.
    pub topic_metadata: TopicMetadata,
    /// Messages recorded on it.
    #[serde(default)]
    pub message_count: u64,
}

/// `topic_metadata`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TopicMetadata {
    /// Topic name, e.g. `/camera/image`.
    pub name: String,
    /// ROS type, e.g. `sensor_msgs/msg/Image`.
    #[serde(rename = "type")]
    pub type_name: String,
    /// Always `cdr` for ROS 2 bags.
    #[serde(default = "default_serialization")]
    pub serialization_format: String,
    /// QoS profiles: a YAML string (v4–v8) or a list (v9). Kept as YAML.
    #[serde(default = "empty_qos")]
    pub offered_qos_profiles: serde_yaml::Value,
    /// `RIHS01_…` (version ≥ 9 writes it; may be empty).
    #[serde(default)]
    pub type_description_hash: String,
}

/// One entry of `files`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FileInfo {
    /// File name relative to the bag directory.
    pub path: String,
    /// Time of its first message.
    pub starting_time: StartingTime,
    /// Its duration.
    pub duration: Duration,
    /// Messages in it.
    pub message_count: u64,
}

fn default_serialization() -> String {
    "cdr".to_string()
}

fn empty_qos() -> serde_yaml::Value {
    serde_yaml::Value::Sequence(Vec::new())
}

/// QoS profiles as the YAML text rosbag2 stores in storage files (sqlite `topics` table, MCAP
/// channel metadata): a string value is returned as is, a list is serialised.
pub fn qos_to_string(qos: &serde_yaml::Value) -> String {
    match qos {
        serde_yaml::Value::String(s) => s.clone(),
        serde_yaml::Value::Null => String::new(),
        other => serde_yaml::to_string(other)
            .map(|s| s.trim_end().to_string())
            .unwrap_or_default(),
    }
}

/// Parses the QoS text of a storage file into the v9 list form (empty list if blank or bad).
pub fn qos_from_string(text: &str) -> serde_yaml::Value {
    if text.trim().is_empty() {
        return empty_qos();
    }
    match serde_yaml::from_str::<serde_yaml::Value>(text) {
        Ok(v @ serde_yaml::Value::Sequence(_)) => v,
        _ => serde_yaml::Value::String(text.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_v5_string_qos_and_v9_list_qos() {
        let v5 = r#"
rosbag2_bagfile_information:
  version: 5
  storage_identifier: sqlite3
  relative_file_paths: [a_0.db3]
  duration: {nanoseconds: 10}
  starting_time: {nanoseconds_since_epoch: 5}
  message_count: 1
  topics_with_message_count:
    - message_count: 1
      topic_metadata:
        name: /x
        type: std_msgs/msg/Header
        serialization_format: cdr
        offered_qos_profiles: "- history: 3\n  depth: 0\n"
  compression_format: ""
  compression_mode: ""
"#;
        let m: MetadataFile = serde_yaml::from_str(v5).expect("v5 parses");
        let t = &m.rosbag2_bagfile_information.topics_with_message_count[0].topic_metadata;
        assert!(matches!(
            t.offered_qos_profiles,
            serde_yaml::Value::String(_)
        ));
        assert!(qos_to_string(&t.offered_qos_profiles).starts_with("- history: 3"));
        let list = qos_from_string("- history: keep_last\n  depth: 1\n");
        assert!(list.is_sequence());
        assert_eq!(qos_from_string(""), empty_qos());
    }
}
