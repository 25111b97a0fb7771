//! rosbag2 bags as replay, `eval bag` and `bench bag` open them ([`BagReader`]): MCAP files
//! (chunked with zstd, lz4 or no compression), sqlite3 files and their rows, and
//! `metadata.yaml`. Each case opens the bag, streams every message and decodes each payload
//! by its topic's type, as replay does.

use std::path::{Path, PathBuf};

use rusqlite::types::Value;

use crate::bag::{
    BagCompression, BagReader, BagWriter, McapCompression, ReadFilter, StorageFormat, WriterOptions,
};
use crate::fuzz::{InputKind, Outcome, Target, scratch_dir};
use crate::msgs::builtin_interfaces::Time;
use crate::msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use crate::msgs::std_msgs::Header;

/// Most messages a case may stream before it counts as a runaway reader.
const MAX_MESSAGES: usize = 100_000;

/// A record buffer and a decompressed chunk, each at most the MCAP record limit
/// ([`crate::bag::record_length_limit`]), plus the messages decoded from the input.
fn bag_bound(n: usize) -> usize {
    2 * crate::bag::record_length_limit(n as u64) + 64 * n
}

const BAG_BOUND: &str = "2 × max(64 MiB, 4 × input) (the MCAP record limit) + 64 × input";

/// Opens `path`, streams and decodes everything; the first error is the outcome.
fn read_all(path: &Path) -> Outcome {
    let reader = match BagReader::open(path) {
        Ok(r) => r,
        Err(e) => return Outcome::rejected("bag", &e),
    };
    let messages = match reader.messages(&ReadFilter::default()) {
        Ok(m) => m,
        Err(e) => return Outcome::rejected("bag", &e),
    };
    for (i, m) in messages.enumerate() {
        assert!(
            i < MAX_MESSAGES,
            "the reader yields more messages than the bag can hold"
        );
        match m {
            Ok(m) => {
                if let Ok(ty) = m.message_type() {
                    std::hint::black_box(crate::msgs::cdr_to_json(ty.name, &m.data).is_ok());
                }
            }
            Err(e) => return Outcome::rejected("bag", &e),
        }
    }
    Outcome::Accepted
}

fn header(stamp_ns: i64) -> Header {
    Header {
        stamp: Time {
            sec: (stamp_ns / 1_000_000_000) as i32,
            nanosec: (stamp_ns % 1_000_000_000) as u32,
        },
        frame_id: "camera_optical".into(),
    }
}

/// Writes a small camera bag (images, compressed images, camera_info) into `dir`.
fn write_bag(dir: &Path, options: WriterOptions) -> anyhow::Result<PathBuf> {
    let mut w = BagWriter::create(dir, options)?;
    let image = w.add_topic::<Image>("/camera/image")?;
    let jpeg = w.add_topic::<CompressedImage>("/camera/image/compressed")?;
    let info = w.add_topic::<CameraInfo>("/camera/camera_info")?;
    let mut jpeg_bytes = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg_bytes, 70).encode_image(
        &image::RgbImage::from_fn(8, 8, |x, y| image::Rgb([(x * 30) as u8, (y * 30) as u8, 9])),
    )?;
    for i in 0..3u64 {
        let t = 1_700_000_000_000_000_000 + i * 100_000_000;
        w.write(
            info,
            t,
            &CameraInfo {
                header: header(t as i64),
                width: 4,
                height: 3,
                distortion_model: "plumb_bob".into(),
                d: vec![0.0; 5],
                k: [2.0, 0.0, 2.0, 0.0, 2.0, 1.5, 0.0, 0.0, 1.0],
                ..Default::default()
            },
        )?;
        w.write(
            image,
            t + 1,
            &Image {
                header: header(t as i64),
                width: 4,
                height: 3,
                encoding: "bgr8".into(),
                step: 12,
                data: (0..36).map(|v| (v * 7 + i) as u8).collect(),
                ..Default::default()
            },
        )?;
        w.write(
            jpeg,
            t + 2,
            &CompressedImage {
                header: header(t as i64),
                format: "jpeg".into(),
                data: jpeg_bytes.clone(),
            },
        )?;
    }
    Ok(w.finish()?)
}

/// The storage file of a finished bag folder (its one `.mcap` / `.db3`).
fn storage_file(dir: &Path) -> anyhow::Result<PathBuf> {
    for entry in std::fs::read_dir(dir)? {
        let p = entry?.path();
        if p.file_name().is_some_and(|n| n != "metadata.yaml") {
            return Ok(p);
        }
    }
    anyhow::bail!("no storage file in {}", dir.display())
}

fn file_target(
    name: &'static str,
    about: &'static str,
    seeds: Vec<Vec<u8>>,
    file_name: &'static str,
) -> anyhow::Result<Target> {
    let dir = scratch_dir()?;
    let path = dir.path().join(file_name);
    Ok(Target {
        name,
        about,
        seeds,
        kind: InputKind::Binary,
        focus: None,
        alloc_bound: bag_bound,
        alloc_bound_text: BAG_BOUND,
        run: Box::new(move |bytes| {
            let _keep = &dir;
            if let Err(e) = std::fs::write(&path, bytes) {
                return Outcome::Rejected(format!("io/{}", e.kind()));
            }
            read_all(&path)
        }),
    })
}

/// Seed bags of one storage, written by [`BagWriter`] into `work`.
fn seed_bags(work: &Path, storage: StorageFormat) -> anyhow::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let variants: Vec<WriterOptions> = match storage {
        StorageFormat::Mcap => [
            McapCompression::Zstd,
            McapCompression::Lz4,
            McapCompression::None,
        ]
        .into_iter()
        .map(|c| WriterOptions {
            compression: c,
            chunk_size_bytes: 512,
            ..WriterOptions::new(storage)
        })
        .chain([WriterOptions::new(storage).with_bag_compression(BagCompression::Message)])
        .collect(),
        StorageFormat::Sqlite3 => vec![
            WriterOptions::new(storage),
            WriterOptions::new(storage).with_bag_compression(BagCompression::Message),
        ],
    };
    for (i, options) in variants.into_iter().enumerate() {
        let dir = work.join(format!("{}_{i}", storage.identifier()));
        write_bag(&dir, options)?;
        out.push(dir);
    }
    Ok(out)
}

/// A bare `.mcap` file (summary, chunk indexes, chunks, records), opened without metadata.
pub fn mcap() -> anyhow::Result<Target> {
    let work = scratch_dir()?;
    let seeds = seed_bags(work.path(), StorageFormat::Mcap)?
        .iter()
        .take(3)
        .map(|d| std::fs::read(storage_file(d)?).map_err(anyhow::Error::from))
        .collect::<anyhow::Result<Vec<_>>>()?;
    file_target(
        "bag.mcap",
        "MCAP file: header, chunks (zstd / lz4 / none), indexes, summary; every message decoded",
        seeds,
        "case.mcap",
    )
}

/// A bare `.db3` file, byte-mutated (sqlite's own format and the rosbag2 tables).
pub fn sqlite3_file() -> anyhow::Result<Target> {
    let work = scratch_dir()?;
    let seeds = seed_bags(work.path(), StorageFormat::Sqlite3)?
        .iter()
        .take(1)
        .map(|d| std::fs::read(storage_file(d)?).map_err(anyhow::Error::from))
        .collect::<anyhow::Result<Vec<_>>>()?;
    file_target(
        "bag.sqlite3_file",
        "sqlite3 .db3 file bytes (pages, schema, rosbag2 tables); every message decoded",
        seeds,
        "case.db3",
    )
}

/// `metadata.yaml` of a bag folder whose storage files are valid (MCAP and sqlite3, plain and
/// message-compressed).
pub fn metadata_yaml() -> anyhow::Result<Target> {
    let work = scratch_dir()?;
    let case_dir = work.path().join("case");
    std::fs::create_dir_all(&case_dir)?;
    let mut seeds = Vec::new();
    for storage in [StorageFormat::Mcap, StorageFormat::Sqlite3] {
        for dir in seed_bags(work.path(), storage)? {
            let file = storage_file(&dir)?;
            let name = file.file_name().map(PathBuf::from).unwrap_or_default();
            std::fs::copy(&file, case_dir.join(name))?;
            seeds.push(std::fs::read(dir.join("metadata.yaml"))?);
        }
    }
    let meta = case_dir.join("metadata.yaml");
    Ok(Target {
        name: "bag.metadata_yaml",
        about: "rosbag2 metadata.yaml (storage, files, topics, QoS, compression) of a bag folder",
        seeds,
        kind: InputKind::Text,
        focus: None,
        alloc_bound: bag_bound,
        alloc_bound_text: BAG_BOUND,
        run: Box::new(move |bytes| {
            let _keep = &work;
            if let Err(e) = std::fs::write(&meta, bytes) {
                return Outcome::Rejected(format!("io/{}", e.kind()));
            }
            read_all(&case_dir)
        }),
    })
}

/// The rows of a rosbag2 sqlite3 file, read leniently from fuzz bytes (see [`Rows::parse`]).
#[derive(Debug, Clone, Default, PartialEq)]
struct Rows {
    /// Bit 0: `schema` table; bit 1: `message_definitions`; bit 2: `type_description_hash`
    /// column (Jazzy); bit 3: `metadata` table; bits 4–7: `schema_version`.
    layout: u8,
    topics: Vec<[Value; 6]>,
    messages: Vec<[Value; 4]>,
}

/// A lenient byte reader: what runs out reads as empty / zero.
struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn take(&mut self, n: usize) -> &[u8] {
        let n = n.min(self.0.len());
        let (a, b) = self.0.split_at(n);
        self.0 = b;
        a
    }
    fn u8(&mut self) -> u8 {
        self.take(1).first().copied().unwrap_or(0)
    }
    fn u16(&mut self) -> u16 {
        let b = self.take(2);
        u16::from_le_bytes([
            b.first().copied().unwrap_or(0),
            b.get(1).copied().unwrap_or(0),
        ])
    }
    fn i64(&mut self) -> i64 {
        let mut a = [0u8; 8];
        let b = self.take(8);
        a[..b.len()].copy_from_slice(b);
        i64::from_le_bytes(a)
    }
    /// A value: tag byte (0 integer, 1 text, 2 blob, 3 null, 4 real) then its bytes.
    fn value(&mut self) -> Value {
        match self.u8() % 5 {
            0 => Value::Integer(self.i64()),
            1 => {
                let n = self.u16() as usize;
                let b = self.take(n);
                match std::str::from_utf8(b) {
                    Ok(s) => Value::Text(s.to_owned()),
                    Err(_) => Value::Blob(b.to_vec()),
                }
            }
            2 => {
                let n = self.u16() as usize;
                Value::Blob(self.take(n).to_vec())
            }
            3 => Value::Null,
            _ => Value::Real(f64::from_bits(self.i64() as u64)),
        }
    }
}

fn put_value(out: &mut Vec<u8>, v: &Value) {
    match v {
        Value::Integer(i) => {
            out.push(0);
            out.extend_from_slice(&i.to_le_bytes());
        }
        Value::Text(s) => {
            out.push(1);
            out.extend_from_slice(&(s.len() as u16).to_le_bytes());
            out.extend_from_slice(s.as_bytes());
        }
        Value::Blob(b) => {
            out.push(2);
            out.extend_from_slice(&(b.len() as u16).to_le_bytes());
            out.extend_from_slice(b);
        }
        Value::Null => out.push(3),
        Value::Real(r) => {
            out.push(4);
            out.extend_from_slice(&r.to_bits().to_le_bytes());
        }
    }
}

impl Rows {
    fn parse(bytes: &[u8]) -> Self {
        let mut b = Bytes(bytes);
        let layout = b.u8();
        let topics = (0..b.u8() % 16)
            .map(|_| std::array::from_fn(|_| b.value()))
            .collect();
        let messages = (0..b.u16() % 512)
            .map(|_| std::array::from_fn(|_| b.value()))
            .collect();
        Self {
            layout,
            topics,
            messages,
        }
    }

    fn to_bytes(&self) -> Vec<u8> {
        let mut out = vec![self.layout, self.topics.len() as u8];
        for t in &self.topics {
            t.iter().for_each(|v| put_value(&mut out, v));
        }
        out.extend_from_slice(&(self.messages.len() as u16).to_le_bytes());
        for m in &self.messages {
            m.iter().for_each(|v| put_value(&mut out, v));
        }
        out
    }

    /// Reads a seed's rows back from a valid `.db3` (Jazzy layout).
    fn from_db(path: &Path) -> anyhow::Result<Self> {
        let conn = rusqlite::Connection::open(path)?;
        let topics = conn
            .prepare(
                "SELECT id, name, type, serialization_format, offered_qos_profiles, \
                 type_description_hash FROM topics ORDER BY id",
            )?
            .query_map([], |r| {
                Ok([
                    r.get(0)?,
                    r.get(1)?,
                    r.get(2)?,
                    r.get(3)?,
                    r.get(4)?,
                    r.get(5)?,
                ])
            })?
            .collect::<rusqlite::Result<Vec<[Value; 6]>>>()?;
        let messages = conn
            .prepare("SELECT id, topic_id, timestamp, data FROM messages ORDER BY id")?
            .query_map([], |r| Ok([r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?]))?
            .collect::<rusqlite::Result<Vec<[Value; 4]>>>()?;
        Ok(Self {
            layout: 0x4f,
            topics,
            messages,
        })
    }

    /// Writes the rows as a rosbag2 `.db3` at `path` (replacing it).
    fn write(&self, path: &Path) -> rusqlite::Result<()> {
        let _ = std::fs::remove_file(path);
        let mut conn = rusqlite::Connection::open(path)?;
        conn.execute_batch("PRAGMA journal_mode=OFF; PRAGMA synchronous=OFF;")?;
        let tx = conn.transaction()?;
        let hash_col = if self.layout & 4 != 0 {
            ", type_description_hash TEXT NOT NULL"
        } else {
            ""
        };
        tx.execute_batch(&format!(
            "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL, \
             serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL{hash_col});
             CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, \
             timestamp INTEGER NOT NULL, data BLOB NOT NULL);
             CREATE INDEX timestamp_idx ON messages (timestamp ASC);"
        ))?;
        if self.layout & 1 != 0 {
            tx.execute_batch(&format!(
                "CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);
                 INSERT INTO schema VALUES ({}, 'jazzy');",
                self.layout >> 4
            ))?;
        }
        if self.layout & 2 != 0 {
            tx.execute_batch(
                "CREATE TABLE message_definitions(id INTEGER PRIMARY KEY, topic_type TEXT NOT NULL, \
                 encoding TEXT NOT NULL, encoded_message_definition TEXT NOT NULL, \
                 type_description_hash TEXT NOT NULL);",
            )?;
        }
        if self.layout & 8 != 0 {
            tx.execute_batch(
                "CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL, \
                 metadata TEXT NOT NULL);",
            )?;
        }
        // Rows that violate the schema (NOT NULL, duplicate ids) are skipped, as they could
        // not be in a real file either.
        let insert_topic = if self.layout & 4 != 0 {
            "INSERT INTO topics VALUES (?1, ?2, ?3, ?4, ?5, ?6)"
        } else {
            "INSERT INTO topics VALUES (?1, ?2, ?3, ?4, ?5)"
        };
        for t in &self.topics {
            let n = if self.layout & 4 != 0 { 6 } else { 5 };
            let _ = tx.execute(insert_topic, rusqlite::params_from_iter(t[..n].iter()));
        }
        for m in &self.messages {
            let _ = tx.execute(
                "INSERT INTO messages VALUES (?1, ?2, ?3, ?4)",
                rusqlite::params_from_iter(m.iter()),
            );
        }
        tx.commit()
    }
}

/// The rows of a rosbag2 sqlite3 file: topic names, types, serialization formats and QoS
/// strings, message ids, topic ids, timestamps and payloads, with any SQLite value type in any
/// column (SQLite's typing is per value), and the optional tables present or not.
pub fn sqlite3_rows() -> anyhow::Result<Target> {
    let work = scratch_dir()?;
    let seeds = seed_bags(work.path(), StorageFormat::Sqlite3)?
        .iter()
        .take(1)
        .map(|d| Ok(Rows::from_db(&storage_file(d)?)?.to_bytes()))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let path = work.path().join("rows.db3");
    Ok(Target {
        name: "bag.sqlite3_rows",
        about: "rosbag2 sqlite3 rows and tables (values of any type in any column); every message decoded",
        seeds,
        kind: InputKind::Binary,
        focus: None,
        alloc_bound: bag_bound,
        alloc_bound_text: BAG_BOUND,
        run: Box::new(move |bytes| {
            let _keep = &work;
            let rows = Rows::parse(bytes);
            if let Err(e) = rows.write(&path) {
                return Outcome::Rejected(format!(
                    "input/unwritable: {}",
                    super::super::variant(&e)
                ));
            }
            read_all(&path)
        }),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_round_trip_through_bytes() {
        let rows = Rows {
            layout: 0x4f,
            topics: vec![[
                Value::Integer(1),
                Value::Text("/a".into()),
                Value::Text("sensor_msgs/msg/Image".into()),
                Value::Text("cdr".into()),
                Value::Text(String::new()),
                Value::Blob(vec![0xff, 0xfe]),
            ]],
            messages: vec![[
                Value::Integer(1),
                Value::Integer(1),
                Value::Real(1.5),
                Value::Null,
            ]],
        };
        assert_eq!(Rows::parse(&rows.to_bytes()), rows);
    }
}
