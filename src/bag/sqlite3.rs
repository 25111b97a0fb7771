//! sqlite3 storage (`.db3`): streaming reader and a writer with rosbag2 Jazzy's schema.
//!
//! Reading supports rosbag2 schema versions 1–4 (no `schema` table, `topics` with or without
//! `offered_qos_profiles`/`type_description_hash`, optional `message_definitions`). Messages are
//! fetched in keyset-paginated batches (`ORDER BY timestamp, id`), so memory stays bounded and no
//! statement outlives a batch. Writing creates schema version 4, batches inserts in WAL
//! transactions, and on finish checkpoints into a single self-contained `.db3` file (readers
//! that open it `immutable`, like rosbags, see everything).

use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rusqlite::{Connection, OpenFlags, params};

use super::{
    BagError, BagMessage, ReadFilter, Result, StreamItem, TopicInfo, TopicSpec, WriterOptions,
};

/// Rows fetched per batch when streaming.
const BATCH_ROWS: usize = 32;
/// Stop a batch early once it holds this many payload bytes.
const BATCH_BYTES: usize = 32 << 20;

/// rosbag2 Jazzy's sqlite3 schema (schema_version 4).
const CREATE_SCHEMA: &str = "
CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);
CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL, metadata TEXT NOT NULL);
CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL, serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL, type_description_hash TEXT NOT NULL);
CREATE TABLE message_definitions(id INTEGER PRIMARY KEY, topic_type TEXT NOT NULL, encoding TEXT NOT NULL, encoded_message_definition TEXT NOT NULL, type_description_hash TEXT NOT NULL);
CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, timestamp INTEGER NOT NULL, data BLOB NOT NULL);
CREATE INDEX timestamp_idx ON messages (timestamp ASC);
INSERT INTO schema(schema_version, ros_distro) VALUES (4, 'jazzy');
";

fn sql_err(path: &Path) -> impl Fn(rusqlite::Error) -> BagError + '_ {
    move |source| BagError::Sqlite {
        path: path.to_path_buf(),
        source,
    }
}

fn open_read_only(path: &Path) -> Result<Connection> {
    let len = std::fs::metadata(path)
        .map_err(|source| BagError::Io {
            path: path.to_path_buf(),
            source,
        })?
        .len();
    if len == 0 {
        return Err(BagError::EmptyFile {
            path: path.to_path_buf(),
        });
    }
    let conn = Connection::open_with_flags(
        path,
        OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
    )
    .map_err(sql_err(path))?;
    // Touch the schema now so a corrupt file fails here, with its name.
    let tables: Vec<String> = conn
        .prepare("SELECT name FROM sqlite_master WHERE type = 'table'")
        .and_then(|mut s| {
            s.query_map([], |r| r.get::<_, String>(0))?
                .collect::<rusqlite::Result<Vec<_>>>()
        })
        .map_err(sql_err(path))?;
    for needed in ["topics", "messages"] {
        if !tables.iter().any(|t| t == needed) {
            return Err(BagError::SqliteSchema {
                path: path.to_path_buf(),
                reason: format!(
                    "table `{needed}` is missing (tables: {})",
                    tables.join(", ")
                ),
            });
        }
    }
    Ok(conn)
}

fn columns(conn: &Connection, path: &Path, table: &str) -> Result<Vec<String>> {
    conn.prepare(&format!("PRAGMA table_info({table})"))
        .and_then(|mut s| {
            s.query_map([], |r| r.get::<_, String>(1))?
                .collect::<rusqlite::Result<Vec<_>>>()
        })
        .map_err(sql_err(path))
}

/// Reads the topics table (with message counts and, where stored, definitions).
pub(super) fn read_topics(path: &Path) -> Result<Vec<TopicInfo>> {
    let conn = open_read_only(path)?;
    read_topics_from(&conn, path).map(|v| v.into_iter().map(|(_, t)| t).collect())
}

fn read_topics_from(conn: &Connection, path: &Path) -> Result<Vec<(i64, TopicInfo)>> {
    let cols = columns(conn, path, "topics")?;
    for needed in ["id", "name", "type", "serialization_format"] {
        if !cols.iter().any(|c| c == needed) {
            return Err(BagError::SqliteSchema {
                path: path.to_path_buf(),
                reason: format!("table `topics` has no column `{needed}`"),
            });
        }
    }
    let col = |c: &str| {
        if cols.iter().any(|x| x == c) {
            c.to_string()
        } else {
            "''".to_string()
        }
    };
    let sql = format!(
        "SELECT id, name, type, serialization_format, {}, {}, \
         (SELECT count(*) FROM messages WHERE messages.topic_id = topics.id) \
         FROM topics ORDER BY id",
        col("offered_qos_profiles"),
        col("type_description_hash")
    );
    let mut topics: Vec<(i64, TopicInfo)> = conn
        .prepare(&sql)
        .and_then(|mut s| {
            s.query_map([], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    TopicInfo {
                        name: r.get(1)?,
                        type_name: r.get(2)?,
                        serialization_format: r.get(3)?,
                        offered_qos_profiles: r.get(4)?,
                        type_description_hash: r.get(5)?,
                        definition: None,
                        message_count: Some(r.get::<_, i64>(6)?.max(0) as u64),
                    },
                ))
            })?
            .collect::<rusqlite::Result<Vec<_>>>()
        })
        .map_err(sql_err(path))?;
    let has_defs: bool = conn
        .query_row(
            "SELECT count(*) FROM sqlite_master WHERE type = 'table' AND name = 'message_definitions'",
            [],
            |r| r.get::<_, i64>(0),
        )
        .map_err(sql_err(path))?
        > 0;
    if has_defs {
        let defs: HashMap<String, String> = conn
            .prepare("SELECT topic_type, encoded_message_definition FROM message_definitions")
            .and_then(|mut s| {
                s.query_map([], |r| Ok((r.get(0)?, r.get(1)?)))?
                    .collect::<rusqlite::Result<HashMap<_, _>>>()
            })
            .map_err(sql_err(path))?;
        for (_, t) in &mut topics {
            t.definition = defs.get(&t.type_name).cloned();
        }
    }
    Ok(topics)
}

/// Streams one `.db3` file in timestamp order, filter pushed into SQL.
pub(super) struct SqliteMessages {
    path: PathBuf,
    conn: Connection,
    topics: HashMap<i64, Arc<TopicInfo>>,
    sql: String,
    start: i64,
    end: i64,
    /// Keyset cursor: last (timestamp, id) returned.
    cursor: (i64, i64),
    buffer: VecDeque<BagMessage>,
    exhausted: bool,
}

impl SqliteMessages {
    pub(super) fn open(path: &Path, filter: &ReadFilter) -> Result<Self> {
        let conn = open_read_only(path)?;
        let topics: HashMap<i64, Arc<TopicInfo>> = read_topics_from(&conn, path)?
            .into_iter()
            .filter(|(_, t)| filter.accepts_topic(t))
            .map(|(id, t)| (id, Arc::new(t)))
            .collect();
        let mut ids: Vec<i64> = topics.keys().copied().collect();
        ids.sort_unstable();
        let id_list = if ids.is_empty() {
            "NULL".to_string()
        } else {
            ids.iter().map(i64::to_string).collect::<Vec<_>>().join(",")
        };
        let sql = format!(
            "SELECT id, topic_id, timestamp, data FROM messages \
             WHERE topic_id IN ({id_list}) AND timestamp >= ?1 AND timestamp < ?2 \
             AND (timestamp > ?3 OR (timestamp = ?3 AND id > ?4)) \
             ORDER BY timestamp, id LIMIT {BATCH_ROWS}"
        );
        let clamp = |v: u64| i64::try_from(v).unwrap_or(i64::MAX);
        let start = filter.start_ns.map_or(i64::MIN, clamp);
        let end = filter.end_ns.map_or(i64::MAX, clamp);
        Ok(Self {
            path: path.to_path_buf(),
            conn,
            topics,
            sql,
            start,
            end,
            cursor: (i64::MIN, i64::MIN),
            buffer: VecDeque::new(),
            exhausted: false,
        })
    }

    fn fetch(&mut self) -> Result<()> {
        let mut stmt = self
            .conn
            .prepare_cached(&self.sql)
            .map_err(sql_err(&self.path))?;
        let mut rows = stmt
            .query(params![self.start, self.end, self.cursor.0, self.cursor.1])
            .map_err(sql_err(&self.path))?;
        let mut n = 0;
        let mut bytes = 0;
        while let Some(row) = rows.next().map_err(sql_err(&self.path))? {
            let id: i64 = row.get(0).map_err(sql_err(&self.path))?;
            let topic_id: i64 = row.get(1).map_err(sql_err(&self.path))?;
            let ts: i64 = row.get(2).map_err(sql_err(&self.path))?;
            let data: Vec<u8> = row.get(3).map_err(sql_err(&self.path))?;
            self.cursor = (ts, id);
            n += 1;
            bytes += data.len();
            let time = u64::try_from(ts).map_err(|_| BagError::Timestamp {
                path: self.path.clone(),
                value: ts.into(),
            })?;
            let topic = self
                .topics
                .get(&topic_id)
                .expect("invariant: the query selects only known topic ids")
                .clone();
            self.buffer.push_back(BagMessage {
                topic,
                log_time_ns: time,
                publish_time_ns: time,
                data,
            });
            if bytes >= BATCH_BYTES {
                break;
            }
        }
        if n == 0 {
            self.exhausted = true;
        }
        Ok(())
    }
}

impl Iterator for SqliteMessages {
    type Item = Result<StreamItem>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.buffer.is_empty()
            && !self.exhausted
            && let Err(e) = self.fetch()
        {
            self.exhausted = true;
            return Some(Err(e));
        }
        self.buffer.pop_front().map(|m| Ok(StreamItem::Message(m)))
    }
}

/// Writes one rosbag2 `.db3` file.
pub(super) struct SqliteStorageWriter {
    path: PathBuf,
    conn: Connection,
    batch: usize,
    pending: usize,
    /// Topic row id per writer topic index.
    topic_ids: Vec<i64>,
    types: Vec<String>,
}

impl SqliteStorageWriter {
    pub(super) fn create(path: &Path, options: &WriterOptions) -> Result<Self> {
        if path.exists() {
            return Err(BagError::AlreadyExists {
                path: path.to_path_buf(),
            });
        }
        let conn = Connection::open(path).map_err(sql_err(path))?;
        // rosbag2's "resilient" preset: WAL, synchronous=NORMAL.
        conn.execute_batch("PRAGMA journal_mode=WAL; PRAGMA synchronous=NORMAL;")
            .map_err(sql_err(path))?;
        conn.execute_batch(CREATE_SCHEMA).map_err(sql_err(path))?;
        conn.execute_batch("BEGIN").map_err(sql_err(path))?;
        Ok(Self {
            path: path.to_path_buf(),
            conn,
            batch: options.sqlite_batch_messages.max(1),
            pending: 0,
            topic_ids: Vec::new(),
            types: Vec::new(),
        })
    }

    pub(super) fn add_topic(&mut self, index: usize, spec: &TopicSpec) -> Result<()> {
        debug_assert_eq!(index, self.topic_ids.len());
        let path = self.path.clone();
        if !self.types.contains(&spec.type_name) {
            self.conn
                .execute(
                    "INSERT INTO message_definitions (topic_type, encoding, encoded_message_definition, type_description_hash) VALUES (?1, 'ros2msg', ?2, ?3)",
                    params![spec.type_name, spec.definition, spec.type_description_hash],
                )
                .map_err(sql_err(&path))?;
            self.types.push(spec.type_name.clone());
        }
        self.conn
            .execute(
                "INSERT INTO topics (name, type, serialization_format, offered_qos_profiles, type_description_hash) VALUES (?1, ?2, 'cdr', ?3, ?4)",
                params![
                    spec.name,
                    spec.type_name,
                    super::metadata::qos_to_string(&spec.offered_qos_profiles),
                    spec.type_description_hash
                ],
            )
            .map_err(sql_err(&path))?;
        self.topic_ids.push(self.conn.last_insert_rowid());
        Ok(())
    }

    pub(super) fn write(&mut self, index: usize, log_time_ns: u64, data: &[u8]) -> Result<()> {
        let ts = i64::try_from(log_time_ns).map_err(|_| BagError::Timestamp {
            path: self.path.clone(),
            value: log_time_ns.into(),
        })?;
        self.conn
            .prepare_cached("INSERT INTO messages (topic_id, timestamp, data) VALUES (?1, ?2, ?3)")
            .and_then(|mut s| s.execute(params![self.topic_ids[index], ts, data]))
            .map_err(sql_err(&self.path))?;
        self.pending += 1;
        if self.pending >= self.batch {
            self.conn
                .execute_batch("COMMIT; BEGIN")
                .map_err(sql_err(&self.path))?;
            self.pending = 0;
        }
        Ok(())
    }

    pub(super) fn finish(self, metadata_yaml: &str) -> Result<()> {
        let path = self.path.clone();
        self.conn
            .execute(
                "INSERT INTO metadata (metadata_version, metadata) VALUES (?1, ?2)",
                params![super::metadata::METADATA_VERSION, metadata_yaml],
            )
            .map_err(sql_err(&path))?;
        self.conn.execute_batch("COMMIT").map_err(sql_err(&path))?;
        // Fold the WAL back so the .db3 alone is the whole bag.
        self.conn
            .query_row("PRAGMA journal_mode=DELETE", [], |_| Ok(()))
            .map_err(sql_err(&path))?;
        self.conn.close().map_err(|(_, e)| sql_err(&path)(e))
    }
}
