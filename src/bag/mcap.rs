//! MCAP storage: streaming reader (log-time order through the chunk indexes, or a linear scan of a
//! file without a summary) and rosbag2-compatible writer over the `mcap` crate.
//!
//! rosbag2 conventions (rosbag2_storage_mcap, Jazzy): header profile `ros2`; one schema per type,
//! named `pkg/msg/Name`, encoding `ros2msg`, data = schema text; one channel per topic, message
//! encoding `cdr`, metadata `offered_qos_profiles` (YAML) and `topic_type_hash`; a metadata record
//! `rosbag2` whose `serialized_metadata` is the bag's metadata YAML.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::{MessageHeader, Record};
use mcap::sans_io::LinearReaderOptions;
use mcap::{McapError, WriteOptions};

use super::{
    BagError, BagMessage, McapCompression, Result, StreamItem, TopicInfo, TopicSpec, WriterOptions,
};

/// Bytes of the footer record (opcode, length, summary_start, summary_offset_start, crc).
const FOOTER_RECORD_LEN: u64 = 1 + 8 + 8 + 8 + 4;
/// Channel metadata key of the QoS profiles.
const QOS_KEY: &str = "offered_qos_profiles";
/// Channel metadata key of the type hash.
const HASH_KEY: &str = "topic_type_hash";

fn mcap_err(path: &Path) -> impl Fn(McapError) -> BagError + '_ {
    move |source| BagError::Mcap {
        path: path.to_path_buf(),
        source,
    }
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> BagError + '_ {
    move |source| BagError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Whether an MCAP error means "the file stops early" (as opposed to corrupt content).
fn is_truncation(e: &McapError) -> bool {
    match e {
        McapError::UnexpectedEof | McapError::UnexpectedEoc | McapError::BadFooter => true,
        McapError::Io(io) => io.kind() == std::io::ErrorKind::UnexpectedEof,
        _ => false,
    }
}

fn topic_from_channel(channel: &mcap::Channel<'_>, count: Option<u64>) -> TopicInfo {
    TopicInfo {
        name: channel.topic.clone(),
        type_name: channel
            .schema
            .as_ref()
            .map(|s| s.name.clone())
            .unwrap_or_default(),
        serialization_format: channel.message_encoding.clone(),
        offered_qos_profiles: channel.metadata.get(QOS_KEY).cloned().unwrap_or_default(),
        type_description_hash: channel.metadata.get(HASH_KEY).cloned().unwrap_or_default(),
        definition: channel
            .schema
            .as_ref()
            .map(|s| String::from_utf8_lossy(&s.data).into_owned()),
        message_count: count,
    }
}

/// Reads the topics of an MCAP file: from its summary when it has one, else by a streaming scan.
pub(super) fn read_topics(path: &Path) -> Result<Vec<TopicInfo>> {
    let len = std::fs::metadata(path).map_err(io_err(path))?.len();
    if len == 0 {
        return Err(BagError::EmptyFile {
            path: path.to_path_buf(),
        });
    }
    if let Some(topics) = topics_from_summary(path, len)? {
        return Ok(topics);
    }
    scan_topics(path)
}

/// Parses the summary section, if the file ends in a footer that points at one.
fn topics_from_summary(path: &Path, len: u64) -> Result<Option<Vec<TopicInfo>>> {
    let magic_len = mcap::MAGIC.len() as u64;
    if len < magic_len * 2 + FOOTER_RECORD_LEN {
        return Ok(None);
    }
    let mut f = File::open(path).map_err(io_err(path))?;
    let footer_at = len - magic_len - FOOTER_RECORD_LEN;
    f.seek(SeekFrom::Start(footer_at)).map_err(io_err(path))?;
    let mut tail = vec![0u8; (FOOTER_RECORD_LEN + magic_len) as usize];
    f.read_exact(&mut tail).map_err(io_err(path))?;
    if &tail[FOOTER_RECORD_LEN as usize..] != mcap::MAGIC || tail[0] != mcap::records::op::FOOTER {
        return Ok(None); // No footer: truncated or still being written.
    }
    let summary_start = u64::from_le_bytes(tail[9..17].try_into().expect("8 bytes"));
    if summary_start == 0 || summary_start >= footer_at {
        return Ok(None);
    }
    f.seek(SeekFrom::Start(summary_start))
        .map_err(io_err(path))?;
    let mut summary = vec![0u8; (footer_at - summary_start) as usize];
    f.read_exact(&mut summary).map_err(io_err(path))?;
    let mut schemas: HashMap<u16, Arc<mcap::Schema<'static>>> = HashMap::new();
    let mut channels: Vec<mcap::records::Channel> = Vec::new();
    let mut counts: Option<BTreeMap<u16, u64>> = None;
    for record in mcap::read::LinearReader::sans_magic(&summary) {
        match record.map_err(mcap_err(path))? {
            Record::Schema { header, data } => {
                schemas.insert(
                    header.id,
                    Arc::new(mcap::Schema {
                        id: header.id,
                        name: header.name,
                        encoding: header.encoding,
                        data: std::borrow::Cow::Owned(data.into_owned()),
                    }),
                );
            }
            Record::Channel(c) => channels.push(c),
            Record::Statistics(s) => counts = Some(s.channel_message_counts),
            _ => {}
        }
    }
    if channels.is_empty() && counts.is_none() {
        return Ok(None); // A summary without repeated channels: scan instead.
    }
    let topics = channels
        .into_iter()
        .map(|c| {
            let channel = mcap::Channel {
                id: c.id,
                topic: c.topic,
                schema: schemas.get(&c.schema_id).cloned(),
                message_encoding: c.message_encoding,
                metadata: c.metadata,
            };
            let count = counts.as_ref().map(|m| m.get(&c.id).copied().unwrap_or(0));
            topic_from_channel(&channel, count)
        })
        .collect();
    Ok(Some(merge_same_topic(topics)))
}

/// rosbag2 has one connection per topic; several MCAP channels of one topic and type are merged.
fn merge_same_topic(topics: Vec<TopicInfo>) -> Vec<TopicInfo> {
    let mut out: Vec<TopicInfo> = Vec::new();
    for t in topics {
        match out
            .iter_mut()
            .find(|o| o.name == t.name && o.type_name == t.type_name)
        {
            Some(o) => {
                o.message_count = match (o.message_count, t.message_count) {
                    (Some(a), Some(b)) => Some(a + b),
                    _ => None,
                }
            }
            None => out.push(t),
        }
    }
    out
}

/// The longest record (or decompressed chunk) accepted in a file of `file_len` bytes: four
/// times the file, at least 64 MiB. The `mcap` readers allocate a record's declared length
/// before reading it, so without a limit a few corrupt bytes make a 10 KB file ask for
/// gigabytes (found by `bench fuzz --target bag.mcap`). A chunk may decompress to more than
/// its file holds, hence the factor; a real chunk is about 1 MiB, one raw 4K frame 25 MB.
pub fn record_length_limit(file_len: u64) -> usize {
    usize::try_from(file_len.saturating_mul(4))
        .unwrap_or(usize::MAX)
        .max(64 << 20)
}

/// Reads the whole file once to list channels and count messages.
fn scan_topics(path: &Path) -> Result<Vec<TopicInfo>> {
    let file = File::open(path).map_err(io_err(path))?;
    let len = file.metadata().map_err(io_err(path))?.len();
    let mut reader = mcap::io::MessageReader::new_with_options(
        BufReader::with_capacity(1 << 20, file),
        LinearReaderOptions::default().with_record_length_limit(record_length_limit(len)),
    );
    let mut channels: Vec<(Arc<mcap::Channel<'static>>, u64)> = Vec::new();
    for message in reader.by_ref() {
        match message {
            Ok(m) => match channels.iter_mut().find(|(c, _)| c.id == m.channel.id) {
                Some((_, n)) => *n += 1,
                None => channels.push((m.channel.clone(), 1)),
            },
            Err(e) if is_truncation(&e) => break,
            Err(e) => return Err(mcap_err(path)(e)),
        }
    }
    let topics = channels
        .iter()
        .map(|(c, n)| topic_from_channel(c, Some(*n)))
        .collect();
    Ok(merge_same_topic(topics))
}

/// Streams the messages of one MCAP file in file order.
/// The summary of a complete MCAP file (footer, summary section, chunk indexes), read with seeks
/// only; `None` for a file without one (truncated, or written without a summary).
fn read_summary(path: &Path) -> Result<Option<mcap::Summary>> {
    use mcap::sans_io::summary_reader::SummaryReaderOptions;
    use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader};
    let mut file = File::open(path).map_err(io_err(path))?;
    let len = file.metadata().map_err(io_err(path))?.len();
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(len)
            .with_record_length_limit(record_length_limit(len)),
    );
    while let Some(event) = reader.next_event() {
        match event {
            Ok(SummaryReadEvent::ReadRequest(need)) => {
                let n = file.read(reader.insert(need)).map_err(io_err(path))?;
                reader.notify_read(n);
            }
            Ok(SummaryReadEvent::SeekRequest(to)) => {
                let at = file.seek(to).map_err(io_err(path))?;
                reader.notify_seeked(at);
            }
            Err(_) => return Ok(None),
        }
    }
    Ok(reader.finish())
}

/// Where messages come from: in log-time order through the chunk indexes (a complete file, as
/// rosbag2's MCAP plugin reads it), else in storage order by a linear scan (a file without a
/// summary, e.g. truncated, whose complete chunks are still recovered).
enum Source {
    Indexed {
        file: BufReader<File>,
        summary: Box<mcap::Summary>,
        reader: Box<mcap::sans_io::indexed_reader::IndexedReader>,
        buffer: Vec<u8>,
    },
    Linear(Box<mcap::io::MessageReader<BufReader<File>>>),
}

/// Streams one MCAP file's messages in log-time order (ties in file order).
pub(super) struct McapMessages {
    path: PathBuf,
    source: Source,
    known: HashMap<String, Arc<TopicInfo>>,
    by_channel: HashMap<u16, Arc<TopicInfo>>,
    yielded: u64,
    done: bool,
}

impl McapMessages {
    pub(super) fn open(path: &Path, known: HashMap<String, Arc<TopicInfo>>) -> Result<Self> {
        let len = std::fs::metadata(path).map_err(io_err(path))?.len();
        if len == 0 {
            return Err(BagError::EmptyFile {
                path: path.to_path_buf(),
            });
        }
        let indexed = match read_summary(path)? {
            Some(summary) if !summary.chunk_indexes.is_empty() => {
                use mcap::sans_io::indexed_reader::{
                    IndexedReader, IndexedReaderOptions, ReadOrder,
                };
                let options = IndexedReaderOptions::new()
                    .with_order(ReadOrder::LogTime)
                    .with_record_length_limit(record_length_limit(len));
                IndexedReader::new_with_options(&summary, options)
                    .ok()
                    .map(|reader| (summary, reader))
            }
            _ => None,
        };
        let file = File::open(path).map_err(io_err(path))?;
        let source = match indexed {
            Some((summary, reader)) => Source::Indexed {
                file: BufReader::with_capacity(1 << 20, file),
                summary: Box::new(summary),
                reader: Box::new(reader),
                buffer: Vec::new(),
            },
            None => {
                let options = LinearReaderOptions::default()
                    .with_validate_chunk_crcs(true)
                    .with_record_length_limit(record_length_limit(len));
                Source::Linear(Box::new(mcap::io::MessageReader::new_with_options(
                    BufReader::with_capacity(1 << 20, file),
                    options,
                )))
            }
        };
        Ok(Self {
            path: path.to_path_buf(),
            source,
            known,
            by_channel: HashMap::new(),
            yielded: 0,
            done: false,
        })
    }

    fn topic_for(&mut self, channel: &Arc<mcap::Channel<'static>>) -> Arc<TopicInfo> {
        if let Some(t) = self.by_channel.get(&channel.id) {
            return t.clone();
        }
        let fresh = topic_from_channel(channel, None);
        let topic = match self.known.get(&channel.topic) {
            Some(k) if k.type_name == fresh.type_name => k.clone(),
            _ => Arc::new(fresh),
        };
        self.by_channel.insert(channel.id, topic.clone());
        topic
    }

    /// The next message of the indexed source: `(channel, log time, publish time, data)`.
    #[allow(clippy::type_complexity)]
    fn next_indexed(
        &mut self,
    ) -> Option<std::result::Result<(Arc<mcap::Channel<'static>>, u64, u64, Vec<u8>), McapError>>
    {
        use mcap::sans_io::indexed_reader::IndexedReadEvent;
        let Source::Indexed {
            file,
            summary,
            reader,
            buffer,
        } = &mut self.source
        else {
            return None;
        };
        loop {
            match reader.next_event()? {
                Err(e) => return Some(Err(e)),
                Ok(IndexedReadEvent::ReadChunkRequest { offset, length }) => {
                    buffer.resize(length, 0);
                    let read = file
                        .seek(SeekFrom::Start(offset))
                        .and_then(|_| file.read_exact(buffer));
                    if let Err(e) = read {
                        return Some(Err(McapError::Io(e)));
                    }
                    if let Err(e) = reader.insert_chunk_record_data(offset, buffer) {
                        return Some(Err(e));
                    }
                }
                Ok(IndexedReadEvent::Message { header, data }) => {
                    let Some(channel) = summary.channels.get(&header.channel_id).cloned() else {
                        return Some(Err(McapError::UnknownChannel(
                            header.sequence,
                            header.channel_id,
                        )));
                    };
                    return Some(Ok((
                        channel,
                        header.log_time,
                        header.publish_time,
                        data.to_vec(),
                    )));
                }
            }
        }
    }
}

impl Iterator for McapMessages {
    type Item = Result<StreamItem>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let next = match &mut self.source {
            Source::Linear(reader) => reader.next().map(|r| {
                r.map(|m| {
                    (
                        m.channel.clone(),
                        m.log_time,
                        m.publish_time,
                        m.data.into_owned(),
                    )
                })
            }),
            Source::Indexed { .. } => self.next_indexed(),
        };
        match next {
            None => {
                self.done = true;
                None
            }
            Some(Ok((channel, log_time_ns, publish_time_ns, data))) => {
                self.yielded += 1;
                let topic = self.topic_for(&channel);
                Some(Ok(StreamItem::Message(BagMessage {
                    topic,
                    log_time_ns,
                    publish_time_ns,
                    data,
                })))
            }
            Some(Err(e)) if is_truncation(&e) => {
                self.done = true;
                Some(Ok(StreamItem::Truncated(format!(
                    "{}: MCAP file is truncated ({e}); read the {} messages before the cut",
                    self.path.display(),
                    self.yielded
                ))))
            }
            Some(Err(e)) => {
                self.done = true;
                Some(Err(mcap_err(&self.path)(e)))
            }
        }
    }
}

/// Writes one rosbag2 MCAP file.
pub(super) struct McapStorageWriter {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    /// Channel id per writer topic index.
    channels: Vec<u16>,
    /// Schema id per type name.
    schemas: HashMap<String, u16>,
    /// Per-channel sequence numbers.
    sequences: Vec<u32>,
}

impl McapStorageWriter {
    pub(super) fn create(path: &Path, options: &WriterOptions) -> Result<Self> {
        let file = File::create_new(path).map_err(io_err(path))?;
        let compression = match options.compression {
            McapCompression::Zstd => Some(mcap::Compression::Zstd),
            McapCompression::Lz4 => Some(mcap::Compression::Lz4),
            McapCompression::None => None,
        };
        let writer = WriteOptions::new()
            .profile("ros2")
            .library(concat!(
                "bevheight-",
                env!("CARGO_PKG_VERSION"),
                " (mcap-rust)"
            ))
            .compression(compression)
            .chunk_size(Some(options.chunk_size_bytes))
            .use_chunks(true)
            .emit_message_indexes(true)
            .emit_chunk_indexes(true)
            .emit_statistics(true)
            .emit_summary_offsets(true)
            .repeat_channels(true)
            .repeat_schemas(true)
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(mcap_err(path))?;
        Ok(Self {
            path: path.to_path_buf(),
            writer,
            channels: Vec::new(),
            schemas: HashMap::new(),
            sequences: Vec::new(),
        })
    }

    pub(super) fn add_topic(&mut self, index: usize, spec: &TopicSpec) -> Result<()> {
        debug_assert_eq!(index, self.channels.len());
        let schema_id = match self.schemas.get(&spec.type_name) {
            Some(id) => *id,
            None => {
                let id = self
                    .writer
                    .add_schema(&spec.type_name, "ros2msg", spec.definition.as_bytes())
                    .map_err(mcap_err(&self.path))?;
                self.schemas.insert(spec.type_name.clone(), id);
                id
            }
        };
        let mut metadata = BTreeMap::new();
        metadata.insert(
            QOS_KEY.to_string(),
            super::metadata::qos_to_string(&spec.offered_qos_profiles),
        );
        metadata.insert(HASH_KEY.to_string(), spec.type_description_hash.clone());
        let channel = self
            .writer
            .add_channel(schema_id, &spec.name, "cdr", &metadata)
            .map_err(mcap_err(&self.path))?;
        self.channels.push(channel);
        self.sequences.push(0);
        Ok(())
    }

    pub(super) fn write(&mut self, index: usize, log_time_ns: u64, data: &[u8]) -> Result<()> {
        self.sequences[index] = self.sequences[index].wrapping_add(1);
        let header = MessageHeader {
            channel_id: self.channels[index],
            sequence: self.sequences[index],
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(mcap_err(&self.path))
    }

    pub(super) fn finish(mut self, metadata_yaml: &str) -> Result<()> {
        let mut meta = BTreeMap::new();
        meta.insert("serialized_metadata".to_string(), metadata_yaml.to_string());
        meta.insert("ros_distro".to_string(), "jazzy".to_string());
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: "rosbag2".to_string(),
                metadata: meta,
            })
            .map_err(mcap_err(&self.path))?;
        self.writer.finish().map_err(mcap_err(&self.path))?;
        let buffered = self.writer.into_inner();
        let file = buffered
            .into_inner()
            .map_err(|e| io_err(&self.path)(e.into_error()))?;
        file.sync_all().map_err(io_err(&self.path))
    }
}
