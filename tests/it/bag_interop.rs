//! Interop with real ROS tooling: bags written by rosbags are read by us, bags we write are read
//! by rosbags and by the `mcap` Python package, and our CDR bytes equal rosbags' byte for byte.

use std::collections::BTreeMap;
use std::path::Path;

use bevheight::bag::{
    BagCompression, BagMessage, BagReader, BagWriter, McapCompression, ReadFilter, StorageFormat,
    WriterOptions,
};
use bevheight::msgs::{
    MessageType, cdr_to_json, diagnostic_msgs, json_to_cdr, sensor_msgs, tf2_msgs, vision_msgs,
};

use crate::py;

/// One message as rosbags wrote it (from `expected.json`).
struct Expected {
    topic: String,
    type_name: String,
    timestamp: u64,
    msg: serde_json::Value,
    cdr: Vec<u8>,
}

fn parse_expected(v: &serde_json::Value) -> Vec<Expected> {
    v.as_array()
        .expect("a list of messages")
        .iter()
        .map(|m| Expected {
            topic: m["topic"].as_str().expect("topic").to_string(),
            type_name: m["type"].as_str().expect("type").to_string(),
            timestamp: m["timestamp"].as_u64().expect("timestamp"),
            msg: m["msg"].clone(),
            cdr: py::unhex(m["cdr"].as_str().expect("cdr hex")),
        })
        .collect()
}

/// Writes the rosbags fixtures into a fresh temp dir.
fn fixtures() -> (tempfile::TempDir, Vec<Expected>) {
    let py = py::python();
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("fx");
    let res = py::run(
        &py,
        &[
            "write",
            out.to_str().expect("utf-8"),
            "--msg-dir",
            py::MSG_DIR,
        ],
    );
    let text = std::fs::read_to_string(out.join("expected.json")).expect("expected.json");
    let expected = parse_expected(&serde_json::from_str(&text).expect("json"));
    assert_eq!(res["messages"].as_u64(), Some(expected.len() as u64));
    assert!(expected.len() >= 16, "fixture covers every type");
    (dir, expected)
}

fn read_all(path: &Path) -> Vec<BagMessage> {
    let reader = BagReader::open(path).unwrap_or_else(|e| panic!("open {}: {e}", path.display()));
    let mut messages = reader.messages(&ReadFilter::default()).expect("messages");
    let all: Vec<BagMessage> = messages
        .by_ref()
        .collect::<Result<_, _>>()
        .unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    assert!(messages.warnings().is_empty(), "{:?}", messages.warnings());
    all
}

fn assert_matches_expected(label: &str, got: &[BagMessage], expected: &[Expected]) {
    assert_eq!(got.len(), expected.len(), "{label}: message count");
    for (i, (m, e)) in got.iter().zip(expected).enumerate() {
        assert_eq!(m.topic.name, e.topic, "{label} #{i}");
        assert_eq!(m.topic.type_name, e.type_name, "{label} #{i}");
        assert_eq!(m.log_time_ns, e.timestamp, "{label} #{i} {}", e.topic);
        assert_eq!(m.data, e.cdr, "{label} #{i} {}: raw CDR bytes", e.topic);
        let json = cdr_to_json(&m.topic.type_name, &m.data)
            .unwrap_or_else(|err| panic!("{label} #{i} {}: {err}", e.topic));
        if let Some(d) = py::json_diff(&e.topic, &json, &e.msg) {
            panic!("{label} #{i}: decoded message differs from rosbags': {d}");
        }
    }
}

#[test]
fn reads_bags_written_by_rosbags() {
    let (dir, expected) = fixtures();
    let fx = dir.path().join("fx");
    let mut counts: BTreeMap<&str, u64> = BTreeMap::new();
    for e in &expected {
        *counts.entry(e.topic.as_str()).or_default() += 1;
    }
    for rel in [
        "rosbags_mcap",
        "rosbags_mcap_zstd",
        "rosbags_sqlite3",
        "rosbags_sqlite3_file_zstd",
        "rosbags_sqlite3_message_zstd",
        "rosbags_mcap_file_zstd",
        "rosbags_mcap_message_zstd",
        // Written in a shuffled storage order: read in log-time order, like the others.
        "rosbags_mcap_jittered",
        "rosbags_sqlite3_jittered",
        "rosbags_mcap/rosbags_mcap.mcap",
        "rosbags_sqlite3/rosbags_sqlite3.db3",
        "lz4_summary.mcap",
        "zstd_no_summary.mcap",
    ] {
        let path = fx.join(rel);
        let reader = BagReader::open(&path).expect("open");
        let topics: BTreeMap<&str, Option<u64>> = reader
            .topics()
            .iter()
            .map(|t| (t.name.as_str(), t.message_count))
            .collect();
        let want: BTreeMap<&str, Option<u64>> =
            counts.iter().map(|(k, v)| (*k, Some(*v))).collect();
        assert_eq!(topics, want, "{rel}: topics and counts");
        for t in reader.topics() {
            let def = t.definition.as_deref().expect("bag stores the definition");
            assert!(!def.is_empty(), "{rel} {}", t.name);
        }
        assert_matches_expected(rel, &read_all(&path), &expected);
    }

    // Field-by-field checks of values the script wrote, through the typed API.
    let reader = BagReader::open(fx.join("rosbags_sqlite3")).expect("open");
    let images: Vec<(u64, sensor_msgs::Image)> = reader
        .read_topic::<sensor_msgs::Image>("/camera/image")
        .expect("topic")
        .collect::<Result<_, _>>()
        .expect("decode");
    assert_eq!(images.len(), 3);
    for (i, (t, img)) in images.iter().enumerate() {
        assert_eq!(*t, 1_700_000_000_000_000_000 + i as u64 * 100_000_000);
        assert_eq!((img.height, img.width, img.step), (3, 4, 12));
        assert_eq!(img.encoding, "bgr8");
        assert_eq!(img.header.frame_id, "camera_optical");
        assert_eq!(img.header.stamp.sec, 1_700_000_000 + i as i32);
        assert_eq!(img.header.stamp.nanosec, 1000 * i as u32 + 7);
        let want: Vec<u8> = (0..36).map(|k| ((k * 7 + 3 * i) % 256) as u8).collect();
        assert_eq!(img.data, want);
    }
    let infos: Vec<(u64, sensor_msgs::CameraInfo)> = reader
        .read_topic("/camera/camera_info")
        .expect("topic")
        .collect::<Result<_, _>>()
        .expect("decode");
    let info = &infos[2].1;
    assert_eq!((info.width, info.height), (1920, 1080));
    assert_eq!(info.distortion_model, "plumb_bob");
    assert_eq!(info.d, vec![-0.25, 0.125, 0.001, -0.002, 2.0]);
    assert_eq!(
        info.k,
        [2183.375, 0.0, 940.59, 0.0, 2329.297, 567.568, 0.0, 0.0, 1.0]
    );
    assert_eq!(info.p[6], 567.568);
    assert_eq!(info.p[10], 1.0);
    assert_eq!(
        (
            info.roi.x_offset,
            info.roi.y_offset,
            info.roi.height,
            info.roi.width
        ),
        (1, 2, 3, 4)
    );
    assert!(info.roi.do_rectify);
    let tf: Vec<(u64, tf2_msgs::TFMessage)> = reader
        .read_topic("/tf_static")
        .expect("topic")
        .collect::<Result<_, _>>()
        .expect("decode");
    let tf = &tf[0].1.transforms;
    assert_eq!(tf.len(), 2);
    assert_eq!(tf[0].header.frame_id, "world");
    assert_eq!(tf[0].child_frame_id, "virtual_lidar");
    assert_eq!(tf[0].transform.translation.y, -2.25);
    assert_eq!(tf[1].child_frame_id, "camera_optical");
    assert_eq!(tf[1].transform.translation.z, 6.5);
    let q = &tf[1].transform.rotation;
    assert_eq!((q.x, q.y, q.z, q.w), (-0.5, 0.5, -0.5, 0.5));
    let dets: Vec<(u64, vision_msgs::Detection3DArray)> = reader
        .read_topic("/detections")
        .expect("topic")
        .collect::<Result<_, _>>()
        .expect("decode");
    assert_eq!(dets.len(), 2);
    let second = &dets[1].1.detections;
    assert_eq!(second.len(), 2);
    assert_eq!(second[1].results[0].hypothesis.class_id, "Pedestrian");
    assert_eq!(second[1].results[0].hypothesis.score, 0.75);
    assert_eq!(second[1].id, "det-1-1");
    assert_eq!(second[1].bbox.center.position.y, -3.5);
    assert_eq!(
        (
            second[1].bbox.size.x,
            second[1].bbox.size.y,
            second[1].bbox.size.z
        ),
        (4.5, 1.8, 1.5)
    );
    let cov = &second[0].results[0].pose.covariance;
    assert!((cov[35] - 0.35).abs() < 1e-12 && cov[0] == 0.0, "{cov:?}");
    let labels: Vec<(u64, vision_msgs::LabelInfo)> = reader
        .read_topic("/label_info")
        .expect("topic")
        .collect::<Result<_, _>>()
        .expect("decode");
    assert_eq!(labels[0].1.threshold, 0.45f32);
    assert_eq!(labels[0].1.class_map[2].class_id, 65535);
    let diag: Vec<(u64, diagnostic_msgs::DiagnosticArray)> = reader
        .read_topic("/diagnostics")
        .expect("topic")
        .collect::<Result<_, _>>()
        .expect("decode");
    assert_eq!(
        diag[0].1.status[0].level,
        diagnostic_msgs::DiagnosticStatus::WARN
    );
    assert_eq!(diag[0].1.status[0].values[0].key, "processing_time_ms");
}

/// Our encoding of a message decoded from rosbags' bytes (exact: no decimal text involved).
fn reencode(e: &Expected) -> Vec<u8> {
    let value = cdr_to_json(&e.type_name, &e.cdr)
        .unwrap_or_else(|err| panic!("decode {}: {err}", e.type_name));
    json_to_cdr(&e.type_name, &value).unwrap_or_else(|err| panic!("encode {}: {err}", e.type_name))
}

#[test]
fn cdr_round_trip_reproduces_rosbags_bytes() {
    let (_dir, expected) = fixtures();
    let mut types = std::collections::BTreeSet::new();
    for e in &expected {
        assert_eq!(
            reencode(e),
            e.cdr,
            "{}: our CDR bytes differ from rosbags'",
            e.type_name
        );
        types.insert(e.type_name.as_str());
    }
    for needed in [
        "sensor_msgs/msg/Image",
        "sensor_msgs/msg/CompressedImage",
        "sensor_msgs/msg/CameraInfo",
        "tf2_msgs/msg/TFMessage",
        "vision_msgs/msg/Detection3DArray",
        "vision_msgs/msg/LabelInfo",
        "visualization_msgs/msg/MarkerArray",
        "diagnostic_msgs/msg/DiagnosticArray",
        "rosgraph_msgs/msg/Clock",
    ] {
        assert!(types.contains(needed), "fixture lacks {needed}");
    }
}

/// Which expected messages a filter case keeps.
type Keep = Box<dyn Fn(&Expected) -> bool>;

#[test]
fn filters_select_topics_types_and_times() {
    let (dir, expected) = fixtures();
    let start = expected[3].timestamp;
    let end = expected[expected.len() - 3].timestamp;
    for rel in ["rosbags_mcap", "rosbags_sqlite3", "zstd_no_summary.mcap"] {
        let reader = BagReader::open(dir.path().join("fx").join(rel)).expect("open");
        let cases: Vec<(ReadFilter, Keep)> = vec![
            (
                ReadFilter::default()
                    .topic("/camera/image")
                    .topic("/tf_static"),
                Box::new(|e| e.topic == "/camera/image" || e.topic == "/tf_static"),
            ),
            (
                ReadFilter::default().message_type("vision_msgs/msg/Detection3DArray"),
                Box::new(|e| e.type_name == "vision_msgs/msg/Detection3DArray"),
            ),
            (
                ReadFilter::default().time_range(Some(start), Some(end)),
                Box::new(move |e| e.timestamp >= start && e.timestamp < end),
            ),
        ];
        for (filter, keep) in cases {
            let got: Vec<(String, u64)> = reader
                .messages(&filter)
                .expect("messages")
                .map(|m| m.map(|m| (m.topic.name.clone(), m.log_time_ns)))
                .collect::<Result<_, _>>()
                .expect("read");
            let want: Vec<(String, u64)> = expected
                .iter()
                .filter(|e| keep(e))
                .map(|e| (e.topic.clone(), e.timestamp))
                .collect();
            assert!(!want.is_empty());
            assert_eq!(got, want, "{rel} {filter:?}");
        }
    }
}

fn write_expected(path: &Path, options: WriterOptions, expected: &[Expected]) {
    let mut writer = BagWriter::create(path, options).expect("create");
    let mut ids = BTreeMap::new();
    for e in expected {
        if !ids.contains_key(&e.topic) {
            let id = writer
                .add_topic_by_name(&e.topic, &e.type_name)
                .expect("add topic");
            ids.insert(e.topic.clone(), id);
        }
    }
    for e in expected {
        writer
            .write_raw(ids[&e.topic], e.timestamp, &reencode(e))
            .expect("write");
    }
    assert_eq!(writer.finish().expect("finish"), path);
}

#[test]
fn rosbags_and_mcap_read_bags_we_write() {
    let (dir, expected) = fixtures();
    let py = py::python();
    let cases = [
        (
            "ours_mcap_zstd",
            StorageFormat::Mcap,
            McapCompression::Zstd,
            "zstd",
        ),
        (
            "ours_mcap_lz4",
            StorageFormat::Mcap,
            McapCompression::Lz4,
            "lz4",
        ),
        (
            "ours_sqlite3",
            StorageFormat::Sqlite3,
            McapCompression::Zstd,
            "",
        ),
    ];
    // rosbag2's own compression too, both modes and storages (`--compression-mode`).
    let compressed = [
        (
            "ours_sqlite3_file",
            StorageFormat::Sqlite3,
            BagCompression::File,
        ),
        (
            "ours_sqlite3_message",
            StorageFormat::Sqlite3,
            BagCompression::Message,
        ),
        ("ours_mcap_file", StorageFormat::Mcap, BagCompression::File),
        (
            "ours_mcap_message",
            StorageFormat::Mcap,
            BagCompression::Message,
        ),
    ];
    let all_cases = cases
        .into_iter()
        .map(|(n, s, c, cc)| (n, s, c, cc, BagCompression::None))
        .chain(
            compressed
                .into_iter()
                .map(|(n, s, b)| (n, s, McapCompression::Zstd, "zstd", b)),
        );
    for (name, storage, compression, chunk_compression, bag_compression) in all_cases {
        let bag = dir.path().join(name);
        let options = WriterOptions {
            storage,
            compression,
            chunk_size_bytes: 4096, // several chunks
            bag_compression,
            ..WriterOptions::default()
        };
        write_expected(&bag, options, &expected);
        let digest = py::digest(&py, &bag);

        let read = digest["rosbags"].as_array().expect("messages");
        assert_eq!(read.len(), expected.len(), "{name}: rosbags message count");
        for (i, (r, e)) in read.iter().zip(&expected).enumerate() {
            assert_eq!(r["topic"], e.topic.as_str(), "{name} #{i}");
            assert_eq!(r["type"], e.type_name.as_str(), "{name} #{i}");
            assert_eq!(r["timestamp"].as_u64(), Some(e.timestamp), "{name} #{i}");
            assert_eq!(
                py::unhex(r["cdr"].as_str().expect("hex")),
                e.cdr,
                "{name} #{i}"
            );
            if let Some(d) = py::json_diff(&e.topic, &r["msg"], &e.msg) {
                panic!("{name} #{i}: rosbags decodes our bag differently: {d}");
            }
        }
        assert_eq!(
            digest["message_count"].as_u64(),
            Some(expected.len() as u64)
        );
        for (topic, t) in digest["topics"].as_object().expect("topics") {
            let type_name = t["type"].as_str().expect("type");
            let ours = MessageType::find(type_name).expect("generated type");
            assert_eq!(t["stored_hash"], ours.type_hash, "{name} {topic}");
            // rosbags re-derives the hash from the schema text we stored: both must agree.
            assert_eq!(t["computed_hash"], ours.type_hash, "{name} {topic}");
            assert_eq!(t["definition_format"], "MSG", "{name} {topic}");
        }

        if bag_compression != BagCompression::None {
            let meta = std::fs::read_to_string(bag.join("metadata.yaml")).expect("metadata");
            let mode = bag_compression.mode_name();
            assert!(
                meta.contains(&format!("compression_mode: {mode}"))
                    && meta.contains("compression_format: zstd"),
                "{name}: {meta}"
            );
            let plain = std::fs::read_dir(&bag)
                .unwrap()
                .filter_map(|e| e.ok()?.file_name().into_string().ok())
                .any(|f| f.ends_with(".mcap") || f.ends_with(".db3"));
            assert_eq!(
                plain,
                bag_compression == BagCompression::Message,
                "{name}: storage files as the mode says"
            );
        }
        // The mcap package reads the storage file itself: plain bags only.
        if storage == StorageFormat::Mcap && bag_compression == BagCompression::None {
            let m = &digest["mcap"];
            assert_eq!(m["profile"], "ros2", "{name}");
            assert_eq!(m["has_summary"], true, "{name}");
            assert!(m["chunk_indexes"].as_u64().expect("count") > 1, "{name}");
            assert_eq!(
                m["compressions"],
                serde_json::json!([chunk_compression]),
                "{name}"
            );
            assert_eq!(m["statistics_count"].as_u64(), Some(expected.len() as u64));
            assert_eq!(
                m["metadata"],
                serde_json::json!([{"name": "rosbag2", "keys": ["ros_distro", "serialized_metadata"]}]),
                "{name}"
            );
            let msgs = m["messages"].as_array().expect("messages");
            assert_eq!(msgs.len(), expected.len());
            for (r, e) in msgs.iter().zip(&expected) {
                assert_eq!(r["topic"], e.topic.as_str());
                assert_eq!(r["schema"], e.type_name.as_str());
                assert_eq!(r["schema_encoding"], "ros2msg");
                assert_eq!(r["message_encoding"], "cdr");
                assert_eq!(r["log_time"].as_u64(), Some(e.timestamp));
                assert_eq!(py::unhex(r["cdr"].as_str().expect("hex")), e.cdr);
            }
        }
        // And we read our own bag back the same way we read rosbags'.
        assert_matches_expected(name, &read_all(&bag), &expected);
    }
}

#[test]
fn type_hashes_and_layouts_match_rosbags() {
    let py = py::python();
    let types = py::run(&py, &["types", "--msg-dir", py::MSG_DIR]);
    let types = types.as_object().expect("map");
    let ours: Vec<&str> = bevheight::msgs::MESSAGE_TYPES
        .iter()
        .map(|t| t.name)
        .collect();
    let theirs: Vec<&str> = types.keys().map(String::as_str).collect();
    assert_eq!(ours, theirs, "rosbags parses exactly the types we generate");
    for t in bevheight::msgs::MESSAGE_TYPES {
        let r = &types[t.name];
        assert_eq!(r["hash"], t.type_hash, "{}: RIHS01 from msg/", t.name);
        if !r["jazzy_hash"].is_null() {
            // rosbags' built-in Jazzy store: same layout as real ROS 2 Jazzy.
            assert_eq!(
                r["jazzy_hash"], t.type_hash,
                "{}: differs from Jazzy",
                t.name
            );
        }
    }
}
