//! Bad bags: every case is a named error or a warning, never a panic or a silent success.

use std::path::{Path, PathBuf};

use bevheight::bag::{
    BagCompression, BagError, BagReader, BagWriter, McapCompression, ReadFilter, StorageFormat,
    TopicSpec, WriterOptions,
};
use bevheight::msgs::cdr::CdrError;
use bevheight::msgs::{MessageType, RosMessage, sensor_msgs, tf2_msgs};

use crate::bag_roundtrip::{image, tf, write_bag};

fn one_message_per_chunk() -> WriterOptions {
    WriterOptions {
        storage: StorageFormat::Mcap,
        compression: McapCompression::Zstd,
        chunk_size_bytes: 1,
        ..WriterOptions::default()
    }
}

fn storage_file(bag: &Path) -> PathBuf {
    BagReader::open(bag).expect("open").files()[0].clone()
}

#[test]
fn truncated_mcap_yields_complete_chunks_and_warns() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bag = dir.path().join("bag");
    write_bag(&bag, one_message_per_chunk(), 6, 16, 8);
    let file = storage_file(&bag);
    let bytes = std::fs::read(&file).expect("read");
    let summary = mcap::Summary::read(&bytes)
        .expect("summary")
        .expect("has summary");
    // Chunks holding messages (the writer may put schemas and channels in a chunk of their own).
    let chunks: Vec<_> = summary
        .chunk_indexes
        .iter()
        .filter(|c| !c.message_index_offsets.is_empty())
        .collect();
    assert_eq!(chunks.len(), 12, "one message per chunk");
    for cut_chunk in [1usize, 5, 11] {
        let c = &chunks[cut_chunk];
        let cut = (c.chunk_start_offset + c.chunk_length / 2) as usize;
        let complete = chunks
            .iter()
            .filter(|c| (c.chunk_start_offset + c.chunk_length) as usize <= cut)
            .count();
        let cut_file = dir.path().join(format!("cut{cut_chunk}.mcap"));
        std::fs::write(&cut_file, &bytes[..cut]).expect("write");
        // Open both as a single file (topics by scan) and as the bag directory.
        let reader = BagReader::open(&cut_file).expect("a truncated file still opens");
        let mut messages = reader.messages(&ReadFilter::default()).expect("messages");
        let got: Vec<_> = messages
            .by_ref()
            .collect::<Result<Vec<_>, _>>()
            .expect("no error, just a warning");
        assert_eq!(got.len(), complete, "cut in chunk {cut_chunk}");
        for (k, m) in got.iter().enumerate() {
            let i = (k / 2) as u32;
            if k % 2 == 0 {
                assert_eq!(
                    m.decode::<sensor_msgs::Image>().expect("image"),
                    image(i, 16, 8)
                );
            } else {
                assert_eq!(m.decode::<tf2_msgs::TFMessage>().expect("tf"), tf(i));
            }
        }
        let warnings = messages.warnings();
        assert_eq!(warnings.len(), 1, "{warnings:?}");
        assert!(warnings[0].contains("truncated"), "{}", warnings[0]);
        assert!(
            warnings[0].contains(&format!("cut{cut_chunk}.mcap")),
            "{}",
            warnings[0]
        );
        assert!(
            warnings[0].contains(&format!("{complete} messages")),
            "{}",
            warnings[0]
        );
    }
    // The same cut inside a bag directory whose metadata.yaml still lists the file.
    std::fs::write(
        &file,
        &bytes[..(chunks[7].chunk_start_offset + 10) as usize],
    )
    .expect("cut");
    let reader = BagReader::open(&bag).expect("open dir");
    let mut messages = reader.messages(&ReadFilter::default()).expect("messages");
    assert_eq!(messages.by_ref().filter(|m| m.is_ok()).count(), 7);
    assert_eq!(messages.warnings().len(), 1);
}

#[test]
fn corrupt_sqlite_is_a_named_error() {
    let dir = tempfile::tempdir().expect("tempdir");
    let junk = dir.path().join("junk.db3");
    std::fs::write(
        &junk,
        b"this is certainly not an sqlite database, just text",
    )
    .expect("write");
    let err = BagReader::open(&junk).expect_err("junk");
    assert!(matches!(err, BagError::Sqlite { .. }), "{err}");
    assert!(err.to_string().contains("junk.db3"), "{err}");

    // A real bag whose pages were overwritten after the header.
    let bag = dir.path().join("bag");
    write_bag(&bag, WriterOptions::new(StorageFormat::Sqlite3), 4, 16, 8);
    let file = storage_file(&bag);
    let mut bytes = std::fs::read(&file).expect("read");
    for b in &mut bytes[100..] {
        *b = 0xA5;
    }
    std::fs::write(&file, &bytes).expect("write");
    let err = match BagReader::open(&bag) {
        Err(e) => e,
        Ok(r) => match r.messages(&ReadFilter::default()) {
            Err(e) => e,
            Ok(mut m) => m
                .find_map(Result::err)
                .expect("corrupt pages must surface as an error"),
        },
    };
    assert!(
        matches!(err, BagError::Sqlite { .. } | BagError::SqliteSchema { .. }),
        "{err}"
    );
    assert!(err.to_string().contains(".db3"), "{err}");

    // A valid SQLite file that is not a rosbag2 database.
    let other = dir.path().join("other.db3");
    let conn = rusqlite::Connection::open(&other).expect("sqlite");
    conn.execute_batch("CREATE TABLE stuff(x INTEGER); INSERT INTO stuff VALUES (1);")
        .expect("sql");
    drop(conn);
    let err = BagReader::open(&other).expect_err("not rosbag2");
    assert!(matches!(err, BagError::SqliteSchema { .. }), "{err}");
    assert!(err.to_string().contains("topics"), "{err}");
}

#[test]
fn unknown_message_type_is_named() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bag = dir.path().join("bag");
    let mut w = BagWriter::create(&bag, WriterOptions::default()).expect("create");
    let err = w
        .add_topic_by_name("/points", "sensor_msgs/msg/PointCloud2")
        .expect_err("not generated");
    assert!(matches!(err, BagError::UnknownType { .. }), "{err}");
    assert!(
        err.to_string().contains("sensor_msgs/msg/PointCloud2"),
        "{err}"
    );
    assert!(err.to_string().contains("/points"), "{err}");
    // A foreign type can still be recorded with an explicit definition …
    let spec = TopicSpec {
        name: "/foreign".into(),
        type_name: "acme_msgs/msg/Widget".into(),
        definition: "uint8 size\n".into(),
        type_description_hash: String::new(),
        offered_qos_profiles: serde_yaml::Value::Sequence(vec![]),
    };
    let id = w.add_topic_spec(spec).expect("explicit spec");
    w.write_raw(id, 5, &[0, 1, 0, 0, 9]).expect("write");
    w.finish().expect("finish");
    // … and reading it back says what it is when asked for a generated type.
    let reader = BagReader::open(&bag).expect("open");
    let m = reader
        .messages(&ReadFilter::default())
        .expect("messages")
        .next()
        .expect("one")
        .expect("ok");
    let err = m.message_type().expect_err("unknown");
    assert!(err.to_string().contains("acme_msgs/msg/Widget"), "{err}");
    let err = m.decode::<sensor_msgs::Image>().expect_err("mismatch");
    assert!(matches!(err, BagError::TypeMismatch { .. }), "{err}");
    assert_eq!(
        reader
            .topic("/foreign")
            .and_then(|t| t.definition.clone())
            .as_deref(),
        Some("uint8 size\n")
    );
}

#[test]
fn empty_bags_and_empty_files() {
    let dir = tempfile::tempdir().expect("tempdir");
    for ext in ["mcap", "db3"] {
        let empty = dir.path().join(format!("empty.{ext}"));
        std::fs::write(&empty, b"").expect("write");
        let err = BagReader::open(&empty).expect_err("0 bytes");
        assert!(matches!(err, BagError::EmptyFile { .. }), "{err}");
        assert!(err.to_string().contains(&format!("empty.{ext}")), "{err}");
    }
    for storage in [StorageFormat::Mcap, StorageFormat::Sqlite3] {
        let bag = dir.path().join(format!("nothing_{}", storage.identifier()));
        BagWriter::create(&bag, WriterOptions::new(storage))
            .expect("create")
            .finish()
            .expect("finish");
        let reader = BagReader::open(&bag).expect("an empty bag is a valid bag");
        assert!(reader.topics().is_empty());
        assert_eq!(
            reader.messages(&ReadFilter::default()).expect("ok").count(),
            0
        );
        let err = reader
            .messages(&ReadFilter::default().topic("/image"))
            .expect_err("no such topic");
        assert!(matches!(err, BagError::TopicNotFound { .. }), "{err}");
    }
}

#[test]
fn missing_or_broken_metadata_yaml() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bag = dir.path().join("bag");
    write_bag(&bag, WriterOptions::default(), 2, 4, 4);
    let file = storage_file(&bag);
    let meta = bag.join("metadata.yaml");
    let text = std::fs::read_to_string(&meta).expect("read");

    std::fs::remove_file(&meta).expect("rm");
    let err = BagReader::open(&bag).expect_err("no metadata");
    assert!(matches!(err, BagError::MissingMetadata { .. }), "{err}");
    assert!(err.to_string().contains("metadata.yaml"), "{err}");
    // The hint in the error works: the storage file alone opens.
    assert_eq!(BagReader::open(&file).expect("file").topics().len(), 2);

    std::fs::write(&meta, "rosbag2_bagfile_information: [not, a, map").expect("write");
    let err = BagReader::open(&bag).expect_err("bad yaml");
    assert!(matches!(err, BagError::Metadata { .. }), "{err}");
    assert!(err.to_string().contains("metadata.yaml"), "{err}");

    std::fs::write(
        &meta,
        text.replace("storage_identifier: mcap", "storage_identifier: mongo"),
    )
    .expect("write");
    let err = BagReader::open(&bag).expect_err("bad storage");
    assert!(matches!(err, BagError::Unsupported { .. }), "{err}");
    assert!(err.to_string().contains("mongo"), "{err}");

    let listed = file
        .file_name()
        .and_then(|n| n.to_str())
        .expect("name")
        .to_string();
    std::fs::write(&meta, text.replace(&listed, "gone_0.mcap")).expect("write");
    let err = BagReader::open(&bag).expect_err("missing file");
    assert!(matches!(err, BagError::Io { .. }), "{err}");
    assert!(err.to_string().contains("gone_0.mcap"), "{err}");

    let notes = dir.path().join("notes.txt");
    std::fs::write(&notes, "hello").expect("write");
    assert!(matches!(
        BagReader::open(&notes),
        Err(BagError::NotABag { .. })
    ));
}

#[test]
fn topic_not_present_and_type_mismatch() {
    let dir = tempfile::tempdir().expect("tempdir");
    for storage in [StorageFormat::Mcap, StorageFormat::Sqlite3] {
        let bag = dir.path().join(storage.identifier());
        write_bag(&bag, WriterOptions::new(storage), 2, 4, 4);
        let reader = BagReader::open(&bag).expect("open");
        let err = reader
            .messages(&ReadFilter::default().topic("/camera_info"))
            .expect_err("absent");
        let text = err.to_string();
        assert!(matches!(err, BagError::TopicNotFound { .. }), "{text}");
        assert!(
            text.contains("/camera_info") && text.contains("/image, /tf"),
            "{text}"
        );
        let err = reader
            .read_topic::<sensor_msgs::CameraInfo>("/image")
            .err()
            .expect("wrong type");
        assert!(matches!(err, BagError::TypeMismatch { .. }), "{err}");
        assert!(err.to_string().contains("sensor_msgs/msg/Image"), "{err}");
    }
}

#[test]
fn short_payload_and_wrong_encapsulation_name_topic_and_time() {
    let dir = tempfile::tempdir().expect("tempdir");
    for storage in [StorageFormat::Mcap, StorageFormat::Sqlite3] {
        let bag = dir.path().join(storage.identifier());
        let mut w = BagWriter::create(&bag, WriterOptions::new(storage)).expect("create");
        let id = w.add_topic::<sensor_msgs::Image>("/image").expect("topic");
        let good = bevheight::msgs::cdr::encode(&image(0, 4, 4)).expect("encode");
        w.write_raw(id, 10, &good).expect("write");
        w.write_raw(id, 20, &good[..good.len() - 9]).expect("write");
        let mut xcdr2 = good.clone();
        xcdr2[1] = 0x07; // XCDR2 little-endian: not what ROS 2 writes
        w.write_raw(id, 30, &xcdr2).expect("write");
        w.write_raw(id, 40, &good[..3]).expect("write");
        w.finish().expect("finish");

        let reader = BagReader::open(&bag).expect("open");
        let results: Vec<_> = reader
            .read_topic::<sensor_msgs::Image>("/image")
            .expect("topic")
            .collect();
        assert_eq!(results.len(), 4);
        assert_eq!(results[0].as_ref().expect("good").1, image(0, 4, 4));
        let errs: Vec<&BagError> = results[1..]
            .iter()
            .map(|r| r.as_ref().expect_err("bad"))
            .collect();
        for (err, t) in errs.iter().zip([20, 30, 40]) {
            let text = err.to_string();
            assert!(
                text.contains("/image") && text.contains(&format!("at {t} ns")),
                "{text}"
            );
        }
        assert!(
            matches!(
                errs[0],
                BagError::Cdr {
                    source: CdrError::TooShort { .. },
                    ..
                }
            ),
            "{}",
            errs[0]
        );
        assert!(
            matches!(
                errs[1],
                BagError::Cdr {
                    source: CdrError::Encapsulation { header: [0, 7] },
                    ..
                }
            ),
            "{}",
            errs[1]
        );
        assert!(
            matches!(
                errs[2],
                BagError::Cdr {
                    source: CdrError::MissingHeader { len: 3 },
                    ..
                }
            ),
            "{}",
            errs[2]
        );
    }
}

#[test]
fn unfinished_writer_leaves_no_bag_at_the_final_path() {
    let dir = tempfile::tempdir().expect("tempdir");
    for storage in [StorageFormat::Mcap, StorageFormat::Sqlite3] {
        let bag = dir.path().join(storage.identifier());
        let partial = dir.path().join(format!("{}.partial", storage.identifier()));
        {
            let options = WriterOptions {
                sqlite_batch_messages: 2,
                ..one_message_per_chunk()
            };
            let options = WriterOptions { storage, ..options };
            let mut w = BagWriter::create(&bag, options).expect("create");
            let id = w.add_topic::<sensor_msgs::Image>("/image").expect("topic");
            for i in 0..5 {
                w.write(id, u64::from(i), &image(i, 4, 4)).expect("write");
            }
            // Dropped here without finish().
        }
        assert!(!bag.exists(), "no bag may appear at the final path");
        assert!(partial.is_dir());
        assert!(matches!(
            BagReader::open(&partial),
            Err(BagError::MissingMetadata { .. })
        ));
        assert!(matches!(
            BagWriter::create(&bag, WriterOptions::new(storage)),
            Err(BagError::AlreadyExists { .. })
        ));
        // What reached the disk is recoverable from the storage file.
        let file = partial.join(format!(
            "{}_0.{}",
            storage.identifier(),
            storage.extension()
        ));
        let reader = BagReader::open(&file).expect("partial storage file opens");
        let got: Vec<(u64, sensor_msgs::Image)> = reader
            .read_topic("/image")
            .expect("topic")
            .collect::<Result<_, _>>()
            .expect("read");
        // MCAP: every chunk; sqlite3: every committed batch of 2.
        let want = if storage == StorageFormat::Mcap { 5 } else { 4 };
        assert_eq!(got.len(), want, "{storage:?}");
        for (i, (_, img)) in got.iter().enumerate() {
            assert_eq!(img, &image(i as u32, 4, 4));
        }
    }
}

#[test]
fn writer_rejects_duplicates_and_existing_paths() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bag = dir.path().join("bag");
    std::fs::create_dir(&bag).expect("mkdir");
    assert!(matches!(
        BagWriter::create(&bag, WriterOptions::default()),
        Err(BagError::AlreadyExists { .. })
    ));
    let mut w = BagWriter::create(dir.path().join("b2"), WriterOptions::default()).expect("create");
    let id = w.add_topic::<sensor_msgs::Image>("/image").expect("topic");
    assert!(matches!(
        w.add_topic::<tf2_msgs::TFMessage>("/image"),
        Err(BagError::DuplicateTopic { .. })
    ));
    let err = w.write(id, 1, &tf(0)).expect_err("wrong type");
    assert!(matches!(err, BagError::TypeMismatch { .. }), "{err}");
    assert_eq!(
        <sensor_msgs::Image as RosMessage>::TYPE,
        *MessageType::find("sensor_msgs/Image").expect("short name")
    );
    w.finish().expect("finish");
}

#[test]
fn truncated_inside_a_large_chunk_keeps_earlier_chunks() {
    let dir = tempfile::tempdir().expect("tempdir");
    for compression in [
        McapCompression::Zstd,
        McapCompression::Lz4,
        McapCompression::None,
    ] {
        let bag = dir.path().join(format!("{compression:?}"));
        let options = WriterOptions {
            compression,
            chunk_size_bytes: 8 * 1024, // ~5 image+tf pairs of 16×8 px per chunk
            ..WriterOptions::default()
        };
        write_bag(&bag, options, 40, 16, 8);
        let file = storage_file(&bag);
        let bytes = std::fs::read(&file).expect("read");
        let summary = mcap::Summary::read(&bytes)
            .expect("summary")
            .expect("has summary");
        let chunks: Vec<_> = summary
            .chunk_indexes
            .iter()
            .filter(|c| !c.message_index_offsets.is_empty())
            .collect();
        assert!(
            chunks.len() >= 4,
            "{compression:?}: {} chunks",
            chunks.len()
        );
        // Cut half-way through the second chunk of messages.
        let cut_at = chunks[1];
        let cut = (cut_at.chunk_start_offset + cut_at.chunk_length / 2) as usize;
        let cut_file = dir.path().join(format!("{compression:?}.mcap"));
        std::fs::write(&cut_file, &bytes[..cut]).expect("write");
        let reader = BagReader::open(&cut_file).expect("open");
        let mut messages = reader.messages(&ReadFilter::default()).expect("messages");
        let got = messages
            .by_ref()
            .collect::<Result<Vec<_>, _>>()
            .expect("no error");
        let in_complete_chunks = count_in_chunk(&bytes, chunks[0]);
        let in_cut_chunk = count_in_chunk(&bytes, cut_at);
        assert!(
            in_complete_chunks >= 10 && in_cut_chunk >= 10,
            "{compression:?}"
        );
        // Recovery is per chunk: all of every complete chunk; the cut chunk's prefix may be lost.
        assert!(
            got.len() >= in_complete_chunks && got.len() < in_complete_chunks + in_cut_chunk,
            "{compression:?}: read {}, {in_complete_chunks} in complete chunks",
            got.len()
        );
        for (k, m) in got.iter().enumerate() {
            if k % 2 == 0 {
                let img = m.decode::<sensor_msgs::Image>().expect("image");
                assert_eq!(img, image((k / 2) as u32, 16, 8));
            }
        }
        assert_eq!(messages.warnings().len(), 1);
    }
}

/// Messages in one chunk, from its message index records.
fn count_in_chunk(bytes: &[u8], chunk: &mcap::records::ChunkIndex) -> usize {
    let start = chunk.chunk_start_offset + chunk.chunk_length;
    let end = start + chunk.message_index_length;
    mcap::read::LinearReader::sans_magic(&bytes[start as usize..end as usize])
        .map(|r| match r.expect("message index") {
            mcap::records::Record::MessageIndex(i) => i.records.len(),
            _ => 0,
        })
        .sum()
}

/// Reads every message until the first error: the messages, and the error.
fn read_until_error(bag: &Path) -> (usize, Option<BagError>) {
    let reader = BagReader::open(bag).expect("open");
    let mut n = 0;
    for m in reader.messages(&ReadFilter::default()).expect("messages") {
        match m {
            Ok(_) => n += 1,
            Err(e) => return (n, Some(e)),
        }
    }
    (n, None)
}

#[test]
fn a_corrupt_message_mode_payload_is_named_after_the_messages_before_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bag = dir.path().join("bag");
    let options =
        WriterOptions::new(StorageFormat::Sqlite3).with_bag_compression(BagCompression::Message);
    write_bag(&bag, options, 5, 16, 8);
    assert_eq!(read_until_error(&bag).0, 10, "the intact bag reads whole");
    // The fourth message (ordered by time) gets bytes that are no zstd frame.
    let db = storage_file(&bag);
    let conn = rusqlite::Connection::open(&db).expect("sqlite");
    conn.execute(
        "UPDATE messages SET data = x'00010203' WHERE id = \
         (SELECT id FROM messages ORDER BY timestamp, id LIMIT 1 OFFSET 3)",
        [],
    )
    .expect("corrupt one payload");
    drop(conn);
    let (n, e) = read_until_error(&bag);
    assert_eq!(n, 3, "the three messages before it are delivered");
    let e = e.expect("a named error");
    let text = e.to_string();
    assert!(
        matches!(e, BagError::Decompress { .. }) && text.contains("message-mode payload of /tf"),
        "{text}"
    );
}

#[test]
fn a_corrupt_file_mode_zstd_stream_keeps_the_messages_before_the_damage() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bag = dir.path().join("bag");
    let options = WriterOptions {
        chunk_size_bytes: 1,
        ..one_message_per_chunk()
    }
    .with_bag_compression(BagCompression::File);
    // Incompressible images (an LCG's bytes), so that the zstd stream has several blocks of
    // 128 KiB and the damage falls in the last one: the blocks before it still decode.
    let mut w = BagWriter::create(&bag, options).expect("create");
    let topic = w.add_topic::<sensor_msgs::Image>("/image").expect("topic");
    let mut state = 0x1234_5678_u32;
    for i in 0..40u64 {
        let data: Vec<u8> = (0..64 * 48 * 3)
            .map(|_| {
                state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (state >> 24) as u8
            })
            .collect();
        let msg = sensor_msgs::Image {
            width: 64,
            height: 48,
            encoding: "rgb8".into(),
            step: 64 * 3,
            data,
            ..Default::default()
        };
        w.write(topic, 1_000 + i, &msg).expect("write");
    }
    w.finish().expect("finish");
    assert_eq!(read_until_error(&bag).0, 40);
    let packed = std::fs::read_dir(&bag)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_string_lossy().ends_with(".mcap.zstd"))
        .expect("a file-mode storage file");
    let mut bytes = std::fs::read(&packed).expect("read");
    let at = bytes.len() * 9 / 10;
    for b in &mut bytes[at..at + 64] {
        *b ^= 0x5a;
    }
    std::fs::write(&packed, &bytes).expect("write");
    let (n, e) = read_until_error(&bag);
    assert!(n > 0, "the messages before the error are delivered: {n}");
    let text = e.expect("a named error").to_string();
    assert!(
        text.contains("corrupt zstd data (file-mode storage file)") && text.contains(".mcap.zstd"),
        "{text}"
    );
}
