//! rosbag2 read/write: MCAP (`mcap` crate) and sqlite3 (`rusqlite`), CDR from [`crate::msgs`].
//!
//! # Reading
//! [`BagReader::open`] takes a bag directory (with `metadata.yaml`) or a single `.mcap` / `.db3`
//! file. [`BagReader::messages`] streams messages in storage order (MCAP: file order, which is
//! record order; sqlite3: by timestamp), one file after the other, never loading the bag into
//! memory: MCAP is read chunk by chunk, sqlite3 in small keyset-paginated batches. A
//! [`ReadFilter`] selects topics, types and a `[start, end)` time window (pushed into SQL for
//! sqlite3). A truncated MCAP (a recorder that crashed, a copy cut short) yields every message
//! of its complete chunks (and unchunked records) and then ends with a warning (in
//! [`Messages::warnings`] and `tracing`) instead of an error; the messages of the one chunk that
//! was cut are lost, so the loss is bounded by the writer's chunk size (1 MiB by default).
//! Everything else that is wrong is a [`BagError`] naming the file and what.
//!
//! Order: MCAP files are read in file order (= arrival order for rosbag2 and our writer), not
//! re-sorted by log time through the index as rosbag2's reader does; sqlite3 in timestamp order.
//!
//! # Writing
//! [`BagWriter::create`] writes rosbag2 Jazzy bags: a directory with `metadata.yaml` (version 9)
//! and one storage file — MCAP (profile `ros2`, zstd or lz4 chunks, message indexes, summary,
//! `ros2msg` schemas, a `rosbag2` metadata record) or sqlite3 (the Jazzy `schema`, `metadata`,
//! `topics`, `message_definitions` and `messages` tables).
//!
//! ## A writer that is never finished
//! The bag is built under `<path>.partial/` and renamed to `<path>` only by
//! [`BagWriter::finish`], after `metadata.yaml` is written and the data is synced. A writer that
//! is dropped without `finish` (or a process that dies) therefore never leaves a bag at `<path>`
//! that looks complete; dropping it logs a warning naming the partial directory. What the partial
//! directory holds is still recoverable: MCAP chunks are self-contained, so [`BagReader`] opened on
//! the `.mcap` file reads every message of every chunk that reached the disk; sqlite3 commits in
//! batches (WAL), so the `.db3` holds every committed batch.

#![deny(missing_docs)]

mod mcap;
pub use mcap::record_length_limit;
pub mod metadata;
mod sqlite3;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::msgs::cdr::CdrError;
use crate::msgs::{MessageType, RosMessage};
use metadata::{BagMetadata, METADATA_FILE, MetadataFile};

/// Storage plugin of a bag.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum StorageFormat {
    /// MCAP (`.mcap`), rosbag2's default since Iron.
    Mcap,
    /// SQLite 3 (`.db3`).
    Sqlite3,
}

impl StorageFormat {
    /// The rosbag2 `storage_identifier`.
    pub fn identifier(self) -> &'static str {
        match self {
            Self::Mcap => "mcap",
            Self::Sqlite3 => "sqlite3",
        }
    }

    /// File extension of its storage files, without the dot.
    pub fn extension(self) -> &'static str {
        match self {
            Self::Mcap => "mcap",
            Self::Sqlite3 => "db3",
        }
    }
}

/// MCAP chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum McapCompression {
    /// Zstandard (rosbag2's default).
    #[default]
    Zstd,
    /// LZ4 frames.
    Lz4,
    /// Uncompressed chunks.
    None,
}

/// Everything that can go wrong reading or writing a bag.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BagError {
    /// A file-system operation failed.
    #[error("{path}: {source}")]
    Io {
        /// File or directory concerned.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A directory without `metadata.yaml` was opened as a bag.
    #[error(
        "{dir} has no metadata.yaml: not a rosbag2 directory, or a bag that was never closed (open its .mcap/.db3 file directly to recover it)"
    )]
    MissingMetadata {
        /// The directory.
        dir: PathBuf,
    },
    /// `metadata.yaml` could not be parsed.
    #[error("{path}: invalid rosbag2 metadata: {source}")]
    Metadata {
        /// The metadata file.
        path: PathBuf,
        /// The YAML error.
        source: serde_yaml::Error,
    },
    /// The bag uses a storage plugin or compression this reader does not support.
    #[error("{path}: unsupported {what}")]
    Unsupported {
        /// Bag or file concerned.
        path: PathBuf,
        /// What is unsupported.
        what: String,
    },
    /// A zstd frame of a compressed bag (a whole file in file mode, one payload in message
    /// mode) does not decompress; what came before it was delivered.
    #[error("{path}: corrupt zstd data ({what}): {reason}")]
    Decompress {
        /// The storage file.
        path: PathBuf,
        /// Where: the file, or the topic and log time of the message.
        what: String,
        /// The decoder's error.
        reason: String,
    },
    /// A file that is neither MCAP nor SQLite (by extension and magic bytes).
    #[error("{path}: not a bag file (expected .mcap or .db3 with MCAP or SQLite magic)")]
    NotABag {
        /// The file.
        path: PathBuf,
    },
    /// A storage file of zero bytes.
    #[error("{path}: storage file is empty (0 bytes)")]
    EmptyFile {
        /// The file.
        path: PathBuf,
    },
    /// The MCAP library reported a corrupt file.
    #[error("{path}: corrupt MCAP: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The MCAP error.
        source: ::mcap::McapError,
    },
    /// SQLite reported an error (corrupt file, locked, …).
    #[error("{path}: sqlite3: {source}")]
    Sqlite {
        /// The file.
        path: PathBuf,
        /// The SQLite error.
        source: rusqlite::Error,
    },
    /// The sqlite3 file lacks the rosbag2 tables or columns.
    #[error("{path}: not a rosbag2 sqlite3 database: {reason}")]
    SqliteSchema {
        /// The file.
        path: PathBuf,
        /// What is missing.
        reason: String,
    },
    /// A filter named a topic the bag does not have.
    #[error("topic {topic} is not in {path} (topics: {available})")]
    TopicNotFound {
        /// The topic asked for.
        topic: String,
        /// The bag.
        path: PathBuf,
        /// Comma-separated topics the bag has.
        available: String,
    },
    /// A type name that is not generated from `msg/`.
    #[error("unknown message type {type_name} (not in msg/){}", topic_suffix(.topic))]
    UnknownType {
        /// The ROS type name.
        type_name: String,
        /// The topic it was seen on, if any.
        topic: Option<String>,
    },
    /// A message was decoded as a type other than its topic's.
    #[error("topic {topic} carries {actual}, not {expected}")]
    TypeMismatch {
        /// The topic.
        topic: String,
        /// The type asked for.
        expected: String,
        /// The topic's type.
        actual: String,
    },
    /// A message's CDR payload did not decode.
    #[error("message on {topic} at {log_time_ns} ns: {source}")]
    Cdr {
        /// The topic.
        topic: String,
        /// Its log time.
        log_time_ns: u64,
        /// The decode error.
        source: CdrError,
    },
    /// The target of [`BagWriter::create`] (or its `.partial` twin) already exists.
    #[error("{path} already exists; rosbag2 bags are never overwritten")]
    AlreadyExists {
        /// The path.
        path: PathBuf,
    },
    /// A topic was added twice to a writer.
    #[error("topic {topic} was already added to this bag")]
    DuplicateTopic {
        /// The topic.
        topic: String,
    },
    /// A timestamp outside what rosbag2 stores (sqlite3 uses signed 64-bit nanoseconds).
    #[error("{path}: timestamp {value} out of range")]
    Timestamp {
        /// The file.
        path: PathBuf,
        /// The offending value.
        value: i128,
    },
}

fn topic_suffix(topic: &Option<String>) -> String {
    topic
        .as_ref()
        .map(|t| format!(" on topic {t}"))
        .unwrap_or_default()
}

/// Result alias of this module.
pub type Result<T, E = BagError> = std::result::Result<T, E>;

/// One topic (a rosbag2 connection).
#[derive(Debug, Clone, PartialEq)]
pub struct TopicInfo {
    /// Topic name.
    pub name: String,
    /// ROS type name, `pkg/msg/Name`.
    pub type_name: String,
    /// Serialisation format (`cdr`).
    pub serialization_format: String,
    /// Offered QoS profiles as YAML text (as stored in the storage file).
    pub offered_qos_profiles: String,
    /// `RIHS01_…` type hash, empty if the bag has none.
    pub type_description_hash: String,
    /// Schema text stored in the bag for the type, if any.
    pub definition: Option<String>,
    /// Number of messages, when the bag says (metadata, summary or count query).
    pub message_count: Option<u64>,
}

/// One message as stored: topic, times and the CDR payload.
#[derive(Debug, Clone, PartialEq)]
pub struct BagMessage {
    /// Its topic.
    pub topic: Arc<TopicInfo>,
    /// Receive (log) time, nanoseconds since the epoch: rosbag2's `timestamp`.
    pub log_time_ns: u64,
    /// Publish time (MCAP), equal to `log_time_ns` for sqlite3.
    pub publish_time_ns: u64,
    /// Serialised payload with its 4-byte encapsulation header.
    pub data: Vec<u8>,
}

impl BagMessage {
    /// Decodes the payload as `T`.
    ///
    /// # Errors
    /// [`BagError::TypeMismatch`] if the topic carries another type, [`BagError::Cdr`] if the
    /// payload does not decode.
    pub fn decode<T: RosMessage>(&self) -> Result<T> {
        if self.topic.type_name != T::TYPE.name {
            return Err(BagError::TypeMismatch {
                topic: self.topic.name.clone(),
                expected: T::TYPE.name.to_string(),
                actual: self.topic.type_name.clone(),
            });
        }
        crate::msgs::cdr::decode(&self.data).map_err(|source| BagError::Cdr {
            topic: self.topic.name.clone(),
            log_time_ns: self.log_time_ns,
            source,
        })
    }

    /// The generated type of this message's topic.
    ///
    /// # Errors
    /// [`BagError::UnknownType`] if the type is not generated from `msg/`.
    pub fn message_type(&self) -> Result<&'static MessageType> {
        MessageType::find(&self.topic.type_name).ok_or_else(|| BagError::UnknownType {
            type_name: self.topic.type_name.clone(),
            topic: Some(self.topic.name.clone()),
        })
    }
}

/// Which messages to read. The default reads everything.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReadFilter {
    /// Topics to read; empty means all. Each must exist in the bag.
    pub topics: Vec<String>,
    /// Types to read (`pkg/msg/Name`); empty means all.
    pub types: Vec<String>,
    /// Inclusive lower bound on log time, ns.
    pub start_ns: Option<u64>,
    /// Exclusive upper bound on log time, ns.
    pub end_ns: Option<u64>,
}

impl ReadFilter {
    /// Reads only `topic` (may be called repeatedly).
    pub fn topic(mut self, topic: impl Into<String>) -> Self {
        self.topics.push(topic.into());
        self
    }

    /// Reads only type `type_name` (may be called repeatedly).
    pub fn message_type(mut self, type_name: impl Into<String>) -> Self {
        self.types.push(type_name.into());
        self
    }

    /// Reads messages with `start_ns <= log_time < end_ns`.
    pub fn time_range(mut self, start_ns: Option<u64>, end_ns: Option<u64>) -> Self {
        self.start_ns = start_ns;
        self.end_ns = end_ns;
        self
    }

    fn accepts_topic(&self, t: &TopicInfo) -> bool {
        (self.topics.is_empty() || self.topics.contains(&t.name))
            && (self.types.is_empty() || self.types.contains(&t.type_name))
    }

    fn accepts_time(&self, t: u64) -> bool {
        self.start_ns.is_none_or(|s| t >= s) && self.end_ns.is_none_or(|e| t < e)
    }
}

/// rosbag2's bag compression (`compression_mode` of `metadata.yaml`; the format is zstd).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum BagCompression {
    /// Plain storage files.
    #[default]
    None,
    /// Each storage file is one zstd stream (`bag_0.mcap.zstd`, `bag_0.db3.zstd`).
    File,
    /// Each message payload is one zstd frame inside plain storage files.
    Message,
}

impl BagCompression {
    /// The `compression_mode` value rosbag2 writes (`""`, `FILE`, `MESSAGE`).
    pub fn mode_name(self) -> &'static str {
        match self {
            Self::None => "",
            Self::File => "FILE",
            Self::Message => "MESSAGE",
        }
    }

    /// Reads `compression_mode` / `compression_format` (any case; only zstd is supported).
    fn from_metadata(mode: &str, format: &str) -> std::result::Result<Self, String> {
        let compression = match mode.to_ascii_lowercase().as_str() {
            "" | "none" => return Ok(Self::None),
            "file" => Self::File,
            "message" => Self::Message,
            other => return Err(format!("compression_mode `{other}` (file or message)")),
        };
        if format.eq_ignore_ascii_case("zstd") {
            Ok(compression)
        } else {
            Err(format!(
                "compression_format `{format}` (only zstd, as rosbag2 ships); decompress with \
                 `ros2 bag convert` first"
            ))
        }
    }
}

/// A file-mode storage file whose zstd stream did not decompress whole.
#[derive(Debug, Clone)]
struct FileDamage {
    path: PathBuf,
    reason: String,
}

impl FileDamage {
    /// The error streaming reports after the file's messages.
    fn error(&self) -> BagError {
        BagError::Decompress {
            path: self.path.clone(),
            what: "file-mode storage file".into(),
            reason: self.reason.clone(),
        }
    }
}

/// Decompresses a file-mode storage file into `dir`, keeping what decodes before a corrupt
/// frame: the plain file's path and the damage, if any.
fn decompress_file(path: &Path, dir: &Path) -> Result<(PathBuf, Option<FileDamage>)> {
    let io_err = |p: &Path| {
        let p = p.to_path_buf();
        move |source| BagError::Io { path: p, source }
    };
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .map(|n| n.strip_suffix(".zstd").unwrap_or(n).to_owned())
        .unwrap_or_else(|| "storage".to_owned());
    let out_path = dir.join(name);
    let input = std::fs::File::open(path).map_err(io_err(path))?;
    let mut out = std::fs::File::create(&out_path).map_err(io_err(&out_path))?;
    let mut decoder = zstd::stream::read::Decoder::new(input).map_err(io_err(path))?;
    let error = match std::io::copy(&mut decoder, &mut out) {
        Ok(_) => None,
        Err(e) => Some(FileDamage {
            path: path.to_path_buf(),
            reason: e.to_string(),
        }),
    };
    Ok((out_path, error))
}

/// A rosbag2 bag opened for reading.
#[derive(Debug)]
pub struct BagReader {
    path: PathBuf,
    storage: StorageFormat,
    files: Vec<PathBuf>,
    topics: Vec<Arc<TopicInfo>>,
    metadata: Option<BagMetadata>,
    compression: BagCompression,
    /// File mode: the decompressed storage files live here while the reader does.
    scratch: Option<Arc<tempfile::TempDir>>,
    /// File mode: per storage file, the error that cut its decompression short.
    file_errors: Vec<Option<FileDamage>>,
}

impl BagReader {
    /// Opens a bag directory (reads `metadata.yaml`) or a single `.mcap` / `.db3` file (reads its
    /// summary or tables).
    ///
    /// # Errors
    /// [`BagError::MissingMetadata`], [`BagError::Metadata`], [`BagError::Unsupported`],
    /// [`BagError::NotABag`], [`BagError::EmptyFile`], [`BagError::Io`] and the storage errors.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let meta = std::fs::metadata(&path).map_err(|source| BagError::Io {
            path: path.clone(),
            source,
        })?;
        if meta.is_dir() {
            Self::open_dir(path)
        } else {
            Self::open_file(path)
        }
    }

    fn open_dir(dir: PathBuf) -> Result<Self> {
        let meta_path = dir.join(METADATA_FILE);
        if !meta_path.is_file() {
            return Err(BagError::MissingMetadata { dir });
        }
        let text = std::fs::read_to_string(&meta_path).map_err(|source| BagError::Io {
            path: meta_path.clone(),
            source,
        })?;
        let file: MetadataFile =
            serde_yaml::from_str(&text).map_err(|source| BagError::Metadata {
                path: meta_path.clone(),
                source,
            })?;
        let info = file.rosbag2_bagfile_information;
        let storage = match info.storage_identifier.as_str() {
            "mcap" => StorageFormat::Mcap,
            "sqlite3" => StorageFormat::Sqlite3,
            other => {
                return Err(BagError::Unsupported {
                    path: dir,
                    what: format!("storage_identifier `{other}`"),
                });
            }
        };
        let compression =
            BagCompression::from_metadata(&info.compression_mode, &info.compression_format)
                .map_err(|what| BagError::Unsupported {
                    path: dir.clone(),
                    what,
                })?;
        let mut files: Vec<PathBuf> = info
            .relative_file_paths
            .iter()
            .map(|f| dir.join(f))
            .collect();
        for f in &files {
            if !f.is_file() {
                return Err(BagError::Io {
                    path: f.clone(),
                    source: std::io::Error::new(
                        std::io::ErrorKind::NotFound,
                        "storage file listed in metadata.yaml is missing",
                    ),
                });
            }
        }
        let mut scratch = None;
        let mut file_errors = vec![None; files.len()];
        if compression == BagCompression::File {
            let tmp = tempfile::tempdir().map_err(|source| BagError::Io {
                path: std::env::temp_dir(),
                source,
            })?;
            for (f, error) in files.iter_mut().zip(&mut file_errors) {
                let (plain, e) = decompress_file(f, tmp.path())?;
                *f = plain;
                *error = e;
            }
            scratch = Some(Arc::new(tmp));
        }
        // Definitions are not in metadata.yaml: take them from the first storage file.
        let definitions: HashMap<String, String> = match files.first() {
            Some(first) => storage_topics(storage, first)?
                .into_iter()
                .filter_map(|t| t.definition.map(|d| (t.type_name, d)))
                .collect(),
            None => HashMap::new(),
        };
        let topics = info
            .topics_with_message_count
            .iter()
            .map(|t| {
                let m = &t.topic_metadata;
                Arc::new(TopicInfo {
                    name: m.name.clone(),
                    type_name: m.type_name.clone(),
                    serialization_format: m.serialization_format.clone(),
                    offered_qos_profiles: metadata::qos_to_string(&m.offered_qos_profiles),
                    type_description_hash: m.type_description_hash.clone(),
                    definition: definitions.get(&m.type_name).cloned(),
                    message_count: Some(t.message_count),
                })
            })
            .collect();
        Ok(Self {
            path: dir,
            storage,
            files,
            topics,
            metadata: Some(info),
            compression,
            scratch,
            file_errors,
        })
    }

    fn open_file(path: PathBuf) -> Result<Self> {
        let storage = sniff_storage(&path)?;
        let topics = storage_topics(storage, &path)?
            .into_iter()
            .map(Arc::new)
            .collect();
        Ok(Self {
            files: vec![path.clone()],
            path,
            storage,
            topics,
            metadata: None,
            compression: BagCompression::None,
            scratch: None,
            file_errors: vec![None],
        })
    }

    /// The path this bag was opened from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Storage format of its files.
    pub fn storage(&self) -> StorageFormat {
        self.storage
    }

    /// Storage files, in read order.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// Its topics.
    pub fn topics(&self) -> &[Arc<TopicInfo>] {
        &self.topics
    }

    /// The topic named `name`.
    pub fn topic(&self, name: &str) -> Option<&Arc<TopicInfo>> {
        self.topics.iter().find(|t| t.name == name)
    }

    /// The bag's rosbag2 compression.
    pub fn compression(&self) -> BagCompression {
        self.compression
    }

    /// Parsed `metadata.yaml`, when opened as a directory.
    pub fn metadata(&self) -> Option<&BagMetadata> {
        self.metadata.as_ref()
    }

    /// Streams the messages `filter` selects.
    ///
    /// # Errors
    /// [`BagError::TopicNotFound`] if the filter names a topic the bag does not have; errors of
    /// opening the first storage file. Errors met while streaming come as `Err` items.
    pub fn messages(&self, filter: &ReadFilter) -> Result<Messages> {
        for topic in &filter.topics {
            if self.topic(topic).is_none() {
                return Err(BagError::TopicNotFound {
                    topic: topic.clone(),
                    path: self.path.clone(),
                    available: self
                        .topics
                        .iter()
                        .map(|t| t.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", "),
                });
            }
        }
        Ok(Messages {
            storage: self.storage,
            files: self.files.clone(),
            next_file: 0,
            current: None,
            filter: filter.clone(),
            known: self
                .topics
                .iter()
                .map(|t| (t.name.clone(), t.clone()))
                .collect(),
            warnings: Vec::new(),
            done: false,
            compression: self.compression,
            _scratch: self.scratch.clone(),
            file_errors: self.file_errors.clone(),
            pending_error: None,
        })
    }

    /// Streams and decodes every message of `topic` as `T`.
    ///
    /// # Errors
    /// [`BagError::TopicNotFound`], or [`BagError::TypeMismatch`] if the topic is not a `T`.
    pub fn read_topic<T: RosMessage>(
        &self,
        topic: &str,
    ) -> Result<impl Iterator<Item = Result<(u64, T)>> + use<T>> {
        let messages = self.messages(&ReadFilter::default().topic(topic))?;
        if let Some(t) = self.topic(topic)
            && t.type_name != T::TYPE.name
        {
            return Err(BagError::TypeMismatch {
                topic: topic.to_string(),
                expected: T::TYPE.name.to_string(),
                actual: t.type_name.clone(),
            });
        }
        Ok(messages.map(|m| m.and_then(|m| Ok((m.log_time_ns, m.decode::<T>()?)))))
    }
}

/// Reads the topic table of one storage file.
fn storage_topics(storage: StorageFormat, path: &Path) -> Result<Vec<TopicInfo>> {
    match storage {
        StorageFormat::Mcap => mcap::read_topics(path),
        StorageFormat::Sqlite3 => sqlite3::read_topics(path),
    }
}

/// Storage format of a single file, by magic bytes, then extension.
fn sniff_storage(path: &Path) -> Result<StorageFormat> {
    use std::io::Read;
    let io_err = |source| BagError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::fs::File::open(path).map_err(io_err)?;
    let mut head = [0u8; 16];
    let mut n = 0;
    while n < head.len() {
        let r = f.read(&mut head[n..]).map_err(io_err)?;
        if r == 0 {
            break;
        }
        n += r;
    }
    if n == 0 {
        return Err(BagError::EmptyFile {
            path: path.to_path_buf(),
        });
    }
    if head[..n].starts_with(::mcap::MAGIC) {
        return Ok(StorageFormat::Mcap);
    }
    if head[..n].starts_with(b"SQLite format 3\0") {
        return Ok(StorageFormat::Sqlite3);
    }
    match path.extension().and_then(|e| e.to_str()) {
        // Let the storage reader say precisely what is wrong with it.
        Some("mcap") => Ok(StorageFormat::Mcap),
        Some("db3") => Ok(StorageFormat::Sqlite3),
        _ => Err(BagError::NotABag {
            path: path.to_path_buf(),
        }),
    }
}

/// One storage file being streamed.
enum FileStream {
    Mcap(Box<mcap::McapMessages>),
    Sqlite(Box<sqlite3::SqliteMessages>),
}

/// What a storage stream yields: a message, or the end of a truncated file.
pub(crate) enum StreamItem {
    Message(BagMessage),
    Truncated(String),
}

/// Streaming iterator over a bag's messages; see [`BagReader::messages`].
pub struct Messages {
    storage: StorageFormat,
    files: Vec<PathBuf>,
    next_file: usize,
    current: Option<FileStream>,
    filter: ReadFilter,
    known: HashMap<String, Arc<TopicInfo>>,
    warnings: Vec<String>,
    done: bool,
    compression: BagCompression,
    /// Keeps file mode's decompressed files alive while streaming.
    _scratch: Option<Arc<tempfile::TempDir>>,
    file_errors: Vec<Option<FileDamage>>,
    /// The decompression error of the file being streamed, given after its messages.
    pending_error: Option<FileDamage>,
}

impl std::fmt::Debug for Messages {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Messages")
            .field("storage", &self.storage)
            .field("files", &self.files)
            .field("next_file", &self.next_file)
            .field("filter", &self.filter)
            .field("warnings", &self.warnings)
            .finish_non_exhaustive()
    }
}

impl Messages {
    /// Warnings met so far (e.g. a truncated MCAP file), in order.
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    fn open_next(&mut self) -> Option<Result<()>> {
        let path = self.files.get(self.next_file)?.clone();
        self.pending_error = self.file_errors.get(self.next_file).cloned().flatten();
        self.next_file += 1;
        let stream = match self.storage {
            StorageFormat::Mcap => mcap::McapMessages::open(&path, self.known.clone())
                .map(|m| FileStream::Mcap(Box::new(m))),
            StorageFormat::Sqlite3 => sqlite3::SqliteMessages::open(&path, &self.filter)
                .map(|m| FileStream::Sqlite(Box::new(m))),
        };
        Some(stream.map(|s| self.current = Some(s)))
    }
}

impl Iterator for Messages {
    type Item = Result<BagMessage>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if self.done {
                return None;
            }
            let Some(current) = self.current.as_mut() else {
                match self.open_next() {
                    None => {
                        self.done = true;
                        return None;
                    }
                    Some(Err(e)) => {
                        self.done = true;
                        return Some(Err(e));
                    }
                    Some(Ok(())) => continue,
                }
            };
            let item = match current {
                FileStream::Mcap(s) => s.next(),
                FileStream::Sqlite(s) => s.next(),
            };
            match item {
                None => {
                    self.current = None;
                    if let Some(e) = self.pending_error.take() {
                        self.done = true;
                        return Some(Err(e.error()));
                    }
                }
                Some(Err(e)) => {
                    self.done = true;
                    // A file cut short by a corrupt frame: its own error says why.
                    if let Some(d) = self.pending_error.take() {
                        return Some(Err(d.error()));
                    }
                    return Some(Err(e));
                }
                Some(Ok(StreamItem::Truncated(warning))) => {
                    self.current = None;
                    // Cut short by a corrupt zstd frame (file mode): that is the error.
                    if let Some(e) = self.pending_error.take() {
                        self.done = true;
                        return Some(Err(e.error()));
                    }
                    tracing::warn!("{warning}");
                    self.warnings.push(warning);
                }
                Some(Ok(StreamItem::Message(mut m))) => {
                    if self.filter.accepts_topic(&m.topic)
                        && self.filter.accepts_time(m.log_time_ns)
                    {
                        if self.compression == BagCompression::Message {
                            match zstd::decode_all(m.data.as_slice()) {
                                Ok(plain) => m.data = plain,
                                Err(e) => {
                                    self.done = true;
                                    return Some(Err(BagError::Decompress {
                                        path: self.files[self.next_file - 1].clone(),
                                        what: format!(
                                            "message-mode payload of {} at log time {} ns",
                                            m.topic.name, m.log_time_ns
                                        ),
                                        reason: e.to_string(),
                                    }));
                                }
                            }
                        }
                        return Some(Ok(m));
                    }
                }
            }
        }
    }
}

/// How a topic is declared to a [`BagWriter`] when its type is not generated from `msg/` (e.g.
/// when copying a foreign bag).
#[derive(Debug, Clone, PartialEq)]
pub struct TopicSpec {
    /// Topic name.
    pub name: String,
    /// ROS type name, `pkg/msg/Name`.
    pub type_name: String,
    /// `ros2msg` schema text.
    pub definition: String,
    /// `RIHS01_…` type hash (may be empty).
    pub type_description_hash: String,
    /// Offered QoS profiles, v9 YAML list (may be an empty sequence).
    pub offered_qos_profiles: serde_yaml::Value,
}

impl TopicSpec {
    /// The spec of a topic carrying a type generated from `msg/`, with no QoS profiles.
    pub fn for_type(name: impl Into<String>, ty: &MessageType) -> Self {
        Self {
            name: name.into(),
            type_name: ty.name.to_string(),
            definition: ty.definition.to_string(),
            type_description_hash: ty.type_hash.to_string(),
            offered_qos_profiles: serde_yaml::Value::Sequence(Vec::new()),
        }
    }
}

/// Handle of a topic added to a [`BagWriter`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TopicId(usize);

/// Options of a [`BagWriter`].
#[derive(Debug, Clone, PartialEq)]
pub struct WriterOptions {
    /// Storage plugin.
    pub storage: StorageFormat,
    /// MCAP chunk compression.
    pub compression: McapCompression,
    /// Target uncompressed MCAP chunk size, bytes.
    pub chunk_size_bytes: u64,
    /// Messages per sqlite3 transaction.
    pub sqlite_batch_messages: usize,
    /// rosbag2's own compression (`ros2 bag record --compression-mode`, zstd): the storage
    /// file compressed when the bag is finished, or every payload.
    pub bag_compression: BagCompression,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            storage: StorageFormat::Mcap,
            compression: McapCompression::Zstd,
            chunk_size_bytes: 1024 * 1024,
            sqlite_batch_messages: 256,
            bag_compression: BagCompression::None,
        }
    }
}

impl WriterOptions {
    /// Default options for `storage`.
    pub fn new(storage: StorageFormat) -> Self {
        Self {
            storage,
            ..Self::default()
        }
    }

    /// These options with rosbag2's `compression`.
    pub fn with_bag_compression(self, bag_compression: BagCompression) -> Self {
        Self {
            bag_compression,
            ..self
        }
    }
}

enum StorageWriter {
    Mcap(Box<mcap::McapStorageWriter>),
    Sqlite(sqlite3::SqliteStorageWriter),
}

struct WriterTopic {
    spec: TopicSpec,
    count: u64,
}

/// Writes a rosbag2 bag; see the module docs for what happens when it is not finished.
pub struct BagWriter {
    final_path: PathBuf,
    partial_path: PathBuf,
    file_name: String,
    storage: Option<StorageWriter>,
    format: StorageFormat,
    topics: Vec<WriterTopic>,
    min_time: Option<u64>,
    max_time: u64,
    scratch: Vec<u8>,
    bag_compression: BagCompression,
}

/// The zstd level rosbag2's compressor uses by default.
const ZSTD_LEVEL: i32 = 1;

impl BagWriter {
    /// Starts a bag at `path` (a directory that must not exist yet).
    ///
    /// # Errors
    /// [`BagError::AlreadyExists`], [`BagError::Io`], storage errors.
    pub fn create(path: impl AsRef<Path>, options: WriterOptions) -> Result<Self> {
        let final_path = path.as_ref().to_path_buf();
        let dir_name = final_path
            .file_name()
            .and_then(|n| n.to_str())
            .ok_or_else(|| BagError::Io {
                path: final_path.clone(),
                source: std::io::Error::new(
                    std::io::ErrorKind::InvalidInput,
                    "bag path needs a UTF-8 final component",
                ),
            })?
            .to_string();
        let mut partial = final_path.clone().into_os_string();
        partial.push(".partial");
        let partial_path = PathBuf::from(partial);
        for p in [&final_path, &partial_path] {
            if p.exists() {
                return Err(BagError::AlreadyExists { path: p.clone() });
            }
        }
        std::fs::create_dir_all(&partial_path).map_err(|source| BagError::Io {
            path: partial_path.clone(),
            source,
        })?;
        let file_name = format!("{dir_name}_0.{}", options.storage.extension());
        let file_path = partial_path.join(&file_name);
        let storage = match options.storage {
            StorageFormat::Mcap => StorageWriter::Mcap(Box::new(mcap::McapStorageWriter::create(
                &file_path, &options,
            )?)),
            StorageFormat::Sqlite3 => {
                StorageWriter::Sqlite(sqlite3::SqliteStorageWriter::create(&file_path, &options)?)
            }
        };
        Ok(Self {
            final_path,
            partial_path,
            file_name,
            storage: Some(storage),
            format: options.storage,
            topics: Vec::new(),
            min_time: None,
            max_time: 0,
            scratch: Vec::new(),
            bag_compression: options.bag_compression,
        })
    }

    /// Adds a topic carrying the generated type `T`.
    ///
    /// # Errors
    /// [`BagError::DuplicateTopic`], storage errors.
    pub fn add_topic<T: RosMessage>(&mut self, name: &str) -> Result<TopicId> {
        self.add_topic_spec(TopicSpec::for_type(name, &T::TYPE))
    }

    /// Adds a topic by ROS type name, which must be generated from `msg/`.
    ///
    /// # Errors
    /// [`BagError::UnknownType`], [`BagError::DuplicateTopic`], storage errors.
    pub fn add_topic_by_name(&mut self, name: &str, type_name: &str) -> Result<TopicId> {
        let ty = MessageType::find(type_name).ok_or_else(|| BagError::UnknownType {
            type_name: type_name.to_string(),
            topic: Some(name.to_string()),
        })?;
        self.add_topic_spec(TopicSpec::for_type(name, ty))
    }

    /// Adds a topic with an explicit definition (any type, e.g. copied from another bag).
    ///
    /// # Errors
    /// [`BagError::DuplicateTopic`], storage errors.
    pub fn add_topic_spec(&mut self, spec: TopicSpec) -> Result<TopicId> {
        if self.topics.iter().any(|t| t.spec.name == spec.name) {
            return Err(BagError::DuplicateTopic { topic: spec.name });
        }
        let id = TopicId(self.topics.len());
        match self.storage_mut() {
            StorageWriter::Mcap(w) => w.add_topic(id.0, &spec)?,
            StorageWriter::Sqlite(w) => w.add_topic(id.0, &spec)?,
        }
        self.topics.push(WriterTopic { spec, count: 0 });
        Ok(id)
    }

    /// Writes an already serialised CDR payload (header included).
    ///
    /// # Errors
    /// Storage errors; [`BagError::Timestamp`] for sqlite3 times beyond `i64::MAX`.
    ///
    /// # Panics
    /// If `topic` did not come from this writer.
    pub fn write_raw(&mut self, topic: TopicId, log_time_ns: u64, data: &[u8]) -> Result<()> {
        assert!(
            topic.0 < self.topics.len(),
            "TopicId from another BagWriter"
        );
        let compressed;
        let data = if self.bag_compression == BagCompression::Message {
            compressed = zstd::encode_all(data, ZSTD_LEVEL).map_err(|source| BagError::Io {
                path: self.partial_path.clone(),
                source,
            })?;
            compressed.as_slice()
        } else {
            data
        };
        match self.storage_mut() {
            StorageWriter::Mcap(w) => w.write(topic.0, log_time_ns, data)?,
            StorageWriter::Sqlite(w) => w.write(topic.0, log_time_ns, data)?,
        }
        self.topics[topic.0].count += 1;
        self.min_time = Some(self.min_time.map_or(log_time_ns, |m| m.min(log_time_ns)));
        self.max_time = self.max_time.max(log_time_ns);
        Ok(())
    }

    /// Serialises `msg` as CDR and writes it.
    ///
    /// # Errors
    /// [`BagError::TypeMismatch`] if the topic carries another type; as [`Self::write_raw`].
    ///
    /// # Panics
    /// If `topic` did not come from this writer.
    pub fn write<T: RosMessage>(
        &mut self,
        topic: TopicId,
        log_time_ns: u64,
        msg: &T,
    ) -> Result<()> {
        let spec = &self.topics[topic.0].spec;
        if spec.type_name != T::TYPE.name {
            return Err(BagError::TypeMismatch {
                topic: spec.name.clone(),
                expected: spec.type_name.clone(),
                actual: T::TYPE.name.to_string(),
            });
        }
        let mut buf = std::mem::take(&mut self.scratch);
        crate::msgs::cdr::encode_into(msg, &mut buf).map_err(|source| BagError::Cdr {
            topic: spec.name.clone(),
            log_time_ns,
            source,
        })?;
        let result = self.write_raw(topic, log_time_ns, &buf);
        self.scratch = buf;
        result
    }

    fn storage_mut(&mut self) -> &mut StorageWriter {
        self.storage
            .as_mut()
            .expect("invariant: storage is only taken by finish(self)")
    }

    fn bag_metadata(&self) -> BagMetadata {
        use metadata::{Duration, FileInfo, StartingTime, TopicMetadata, TopicWithCount};
        let start = self.min_time.unwrap_or(0);
        let duration = Duration {
            nanoseconds: self.max_time.saturating_sub(start),
        };
        let starting_time = StartingTime {
            nanoseconds_since_epoch: start,
        };
        let count: u64 = self.topics.iter().map(|t| t.count).sum();
        BagMetadata {
            version: metadata::METADATA_VERSION,
            storage_identifier: self.format.identifier().to_string(),
            duration,
            starting_time,
            message_count: count,
            topics_with_message_count: self
                .topics
                .iter()
                .map(|t| TopicWithCount {
                    topic_metadata: TopicMetadata {
                        name: t.spec.name.clone(),
                        type_name: t.spec.type_name.clone(),
                        serialization_format: "cdr".to_string(),
                        offered_qos_profiles: t.spec.offered_qos_profiles.clone(),
                        type_description_hash: t.spec.type_description_hash.clone(),
                    },
                    message_count: t.count,
                })
                .collect(),
            compression_format: if self.bag_compression == BagCompression::None {
                String::new()
            } else {
                "zstd".to_string()
            },
            compression_mode: self.bag_compression.mode_name().to_string(),
            relative_file_paths: vec![self.stored_file_name()],
            files: Some(vec![FileInfo {
                path: self.stored_file_name(),
                starting_time,
                duration,
                message_count: count,
            }]),
            custom_data: None,
            ros_distro: Some("jazzy".to_string()),
        }
    }

    /// The storage file's name as listed in `metadata.yaml` (`.zstd` in file mode).
    fn stored_file_name(&self) -> String {
        if self.bag_compression == BagCompression::File {
            format!("{}.zstd", self.file_name)
        } else {
            self.file_name.clone()
        }
    }

    /// File mode: the finished storage file compressed into `<name>.zstd`, the plain one removed.
    fn compress_storage_file(&self) -> Result<()> {
        let plain = self.partial_path.join(&self.file_name);
        let packed = self.partial_path.join(self.stored_file_name());
        let io_err = |path: &Path| {
            let path = path.to_path_buf();
            move |source| BagError::Io { path, source }
        };
        let mut input = std::fs::File::open(&plain).map_err(io_err(&plain))?;
        let out = std::fs::File::create(&packed).map_err(io_err(&packed))?;
        let mut encoder =
            zstd::stream::write::Encoder::new(out, ZSTD_LEVEL).map_err(io_err(&packed))?;
        // A content checksum, so that a damaged file is a zstd error, not silently wrong bytes.
        encoder.include_checksum(true).map_err(io_err(&packed))?;
        std::io::copy(&mut input, &mut encoder).map_err(io_err(&packed))?;
        encoder
            .finish()
            .and_then(|f| f.sync_all())
            .map_err(io_err(&packed))?;
        std::fs::remove_file(&plain).map_err(io_err(&plain))
    }

    /// Closes the storage file, writes `metadata.yaml` and moves the bag to its final path.
    ///
    /// # Errors
    /// Storage and I/O errors; on error the partial directory is left for inspection.
    pub fn finish(mut self) -> Result<PathBuf> {
        let info = self.bag_metadata();
        let inner_yaml = serde_yaml::to_string(&info).map_err(|source| BagError::Metadata {
            path: self.partial_path.join(METADATA_FILE),
            source,
        })?;
        match self.storage.take() {
            Some(StorageWriter::Mcap(w)) => w.finish(&inner_yaml)?,
            Some(StorageWriter::Sqlite(w)) => w.finish(&inner_yaml)?,
            None => {}
        }
        if self.bag_compression == BagCompression::File {
            self.compress_storage_file()?;
        }
        let meta_path = self.partial_path.join(METADATA_FILE);
        let file = MetadataFile {
            rosbag2_bagfile_information: info,
        };
        let yaml = serde_yaml::to_string(&file).map_err(|source| BagError::Metadata {
            path: meta_path.clone(),
            source,
        })?;
        write_synced(&meta_path, yaml.as_bytes())?;
        std::fs::rename(&self.partial_path, &self.final_path).map_err(|source| BagError::Io {
            path: self.final_path.clone(),
            source,
        })?;
        Ok(self.final_path.clone())
    }
}

impl Drop for BagWriter {
    fn drop(&mut self) {
        if self.storage.is_some() {
            tracing::warn!(
                "bag writer for {} dropped without finish(): bag left incomplete at {}",
                self.final_path.display(),
                self.partial_path.display()
            );
        }
    }
}

fn write_synced(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let io_err = |source| BagError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::fs::File::create(path).map_err(io_err)?;
    f.write_all(bytes).map_err(io_err)?;
    f.sync_all().map_err(io_err)
}
