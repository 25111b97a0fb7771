//! Our writer and reader agree with each other (no Python needed).

use std::path::Path;

use bevheight::bag::{
    BagReader, BagWriter, McapCompression, ReadFilter, StorageFormat, WriterOptions,
};
use bevheight::msgs::{builtin_interfaces, geometry_msgs, sensor_msgs, std_msgs, tf2_msgs};

pub fn image(i: u32, width: u32, height: u32) -> sensor_msgs::Image {
    sensor_msgs::Image {
        header: std_msgs::Header {
            stamp: builtin_interfaces::Time {
                sec: 100 + i as i32,
                nanosec: i,
            },
            frame_id: "cam".into(),
        },
        height,
        width,
        encoding: "bgr8".into(),
        is_bigendian: 0,
        step: width * 3,
        data: (0..(width * height * 3))
            .map(|k| (k.wrapping_mul(31) ^ i) as u8)
            .collect(),
    }
}

pub fn tf(i: u32) -> tf2_msgs::TFMessage {
    tf2_msgs::TFMessage {
        transforms: vec![geometry_msgs::TransformStamped {
            child_frame_id: format!("child{i}"),
            transform: geometry_msgs::Transform {
                translation: geometry_msgs::Vector3 {
                    x: f64::from(i),
                    y: 0.5,
                    z: -1.0,
                },
                rotation: geometry_msgs::Quaternion::default(),
            },
            ..Default::default()
        }],
    }
}

/// Writes `n` images (every message on its own chunk when `chunk_size_bytes` is small) and tfs.
pub fn write_bag(path: &Path, options: WriterOptions, n: u32, width: u32, height: u32) {
    let mut w = BagWriter::create(path, options).expect("create");
    let img = w.add_topic::<sensor_msgs::Image>("/image").expect("topic");
    let tfs = w.add_topic::<tf2_msgs::TFMessage>("/tf").expect("topic");
    for i in 0..n {
        let t = 1_000 + u64::from(i) * 10;
        w.write(img, t, &image(i, width, height)).expect("write");
        w.write(tfs, t + 5, &tf(i)).expect("write");
    }
    w.finish().expect("finish");
}

#[test]
fn round_trip_every_storage_and_compression() {
    let dir = tempfile::tempdir().expect("tempdir");
    for (name, storage, compression) in [
        ("zstd", StorageFormat::Mcap, McapCompression::Zstd),
        ("lz4", StorageFormat::Mcap, McapCompression::Lz4),
        ("plain", StorageFormat::Mcap, McapCompression::None),
        ("sqlite", StorageFormat::Sqlite3, McapCompression::Zstd),
    ] {
        let path = dir.path().join(name);
        let options = WriterOptions {
            storage,
            compression,
            chunk_size_bytes: 2048,
            sqlite_batch_messages: 3,
            ..WriterOptions::default()
        };
        write_bag(&path, options, 7, 16, 8);
        assert!(!dir.path().join(format!("{name}.partial")).exists());
        let reader = BagReader::open(&path).expect("open");
        assert_eq!(reader.storage(), storage);
        let meta = reader.metadata().expect("metadata.yaml");
        assert_eq!(meta.version, 9);
        assert_eq!(meta.message_count, 14);
        assert_eq!(meta.starting_time.nanoseconds_since_epoch, 1_000);
        assert_eq!(meta.duration.nanoseconds, 65);
        assert_eq!(
            reader.topic("/image").expect("topic").message_count,
            Some(7)
        );
        let images: Vec<(u64, sensor_msgs::Image)> = reader
            .read_topic("/image")
            .expect("topic")
            .collect::<Result<_, _>>()
            .expect("read");
        assert_eq!(images.len(), 7);
        for (i, (t, img)) in images.iter().enumerate() {
            assert_eq!(*t, 1_000 + i as u64 * 10, "{name}");
            assert_eq!(img, &image(i as u32, 16, 8), "{name}");
        }
        let all: Vec<_> = reader
            .messages(&ReadFilter::default())
            .expect("messages")
            .collect::<Result<Vec<_>, _>>()
            .expect("read");
        let order: Vec<&str> = all.iter().map(|m| m.topic.name.as_str()).collect();
        assert_eq!(&order[..4], ["/image", "/tf", "/image", "/tf"], "{name}");
        let tf3: tf2_msgs::TFMessage = all[7].decode().expect("decode");
        assert_eq!(tf3, tf(3));
        // The storage file alone (no metadata.yaml) reads the same.
        let file = reader.files()[0].clone();
        let single = BagReader::open(&file).expect("open file");
        assert_eq!(single.topics().len(), 2);
        assert_eq!(single.topic("/tf").expect("tf").message_count, Some(7));
        let n = single
            .messages(&ReadFilter::default())
            .expect("messages")
            .count();
        assert_eq!(n, 14, "{name}");
    }
}

#[test]
fn full_hd_images_stream_through_mcap_and_sqlite() {
    let dir = tempfile::tempdir().expect("tempdir");
    for storage in [StorageFormat::Mcap, StorageFormat::Sqlite3] {
        let path = dir.path().join(storage.identifier());
        write_bag(&path, WriterOptions::new(storage), 3, 1920, 1080);
        let reader = BagReader::open(&path).expect("open");
        let mut n = 0;
        for (i, item) in reader
            .read_topic::<sensor_msgs::Image>("/image")
            .expect("topic")
            .enumerate()
        {
            let (_, img) = item.expect("decode");
            assert_eq!(img.data.len(), 1920 * 1080 * 3);
            assert_eq!(img, image(i as u32, 1920, 1080));
            n += 1;
        }
        assert_eq!(n, 3);
    }
}
