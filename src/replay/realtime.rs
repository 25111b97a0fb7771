//! `replay --realtime`: a bag played over DDS at its recorded pace (scaled by a rate), with a
//! `/clock` published from the bag's time line, into whatever node runs on the domain — and
//! that node's output recorded into a new bag, each message logged at the simulated time it
//! arrived (as `ros2 bag record --use-sim-time` would).
//!
//! Unlike the offline [`super::run::replay`], nothing here runs a model: the node does, with
//! its own QoS, frame dropping (newest wins) and latency. A frame the node drops under load is
//! missing from the output, and an evaluation of the output counts it as missed: this mode
//! measures the deployed system, the offline one the model.
//!
//! Every topic whose type is generated from `msg/` is published, decoded from the bag's CDR
//! and re-published through ros2-client; other types are skipped and reported.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, OnceLock, mpsc};
use std::time::{Duration, Instant};

use futures::StreamExt;
use ros2_client::qos::Durability;
use ros2_client::{
    Context, Name, Node, NodeName, NodeOptions, Publisher, QosProfile, Subscription,
};
use tracing::{info, warn};

use crate::bag::{
    BagError, BagReader, BagWriter, ReadFilter, StorageFormat, TopicSpec, WriterOptions,
};
use crate::msgs::diagnostic_msgs::DiagnosticArray;
use crate::msgs::rosgraph_msgs::Clock;
use crate::msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use crate::msgs::std_msgs::Float64;
use crate::msgs::tf2_msgs::TFMessage;
use crate::msgs::vision_msgs::{Detection3DArray, LabelInfo};
use crate::msgs::visualization_msgs::MarkerArray;
use crate::msgs::{MessageType, RosMessage, cdr};
use crate::ros::qos::qos;

/// Everything that can stop a realtime replay.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RealtimeError {
    /// Reading the input or writing the output bag failed.
    #[error(transparent)]
    Bag(#[from] BagError),
    /// DDS could not be set up (participant, node, topic, publisher or subscription).
    #[error("DDS: {0}")]
    Dds(String),
    /// A flag is malformed.
    #[error("{flag}: {message}")]
    Flag {
        /// The flag.
        flag: &'static str,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// No node answered within the wait: nothing subscribes to the bag's images, or nothing
    /// publishes a topic to record.
    #[error(
        "after {waited_s:.0} s on ROS_DOMAIN_ID={domain}: {missing}; start the node first \
         (same ROS_DOMAIN_ID and discovery range), check its topic names and remaps, or raise \
         --wait-for-node"
    )]
    NoNode {
        /// Seconds waited.
        waited_s: f64,
        /// The DDS domain.
        domain: u16,
        /// What was not seen, topic by topic.
        missing: String,
    },
}

/// Where the player joins DDS.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DdsTarget {
    /// `ROS_DOMAIN_ID`.
    pub domain_id: u16,
    /// Discovery and traffic on 127.0.0.1 only.
    pub localhost_only: bool,
    /// SROS2: unsecured, or the player's enclave.
    pub security: crate::ros::security::DdsSecurity,
}

/// One topic to record: its absolute name and its type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordTopic {
    /// Absolute topic name, e.g. `/camera/detections`.
    pub name: String,
    /// Its message type (one generated from `msg/`).
    pub message_type: &'static MessageType,
}

impl RecordTopic {
    /// Parses `--record`: `TOPIC` or `TOPIC=pkg/msg/Type`. Without a type, the topic's last
    /// name decides: `detections` → `vision_msgs/msg/Detection3DArray`, `markers` →
    /// `visualization_msgs/msg/MarkerArray`, `diagnostics` → `diagnostic_msgs/msg/DiagnosticArray`,
    /// `label_info` → `vision_msgs/msg/LabelInfo`, `*_ms` → `std_msgs/msg/Float64`.
    ///
    /// # Errors
    /// A relative name, an unknown type, or no type for a topic the rule does not cover.
    pub fn parse(text: &str) -> Result<Self, String> {
        let (name, ty) = match text.split_once('=') {
            Some((n, t)) => (n.trim(), Some(t.trim())),
            None => (text.trim(), None),
        };
        if !name.starts_with('/') || name.len() < 2 {
            return Err(format!(
                "{text:?}: the topic must be absolute, e.g. /camera/detections"
            ));
        }
        let message_type = match ty {
            Some(t) => MessageType::find(t).ok_or_else(|| {
                format!("{text:?}: unknown message type {t:?} (one of msg/: e.g. vision_msgs/msg/Detection3DArray)")
            })?,
            None => {
                let last = name.rsplit('/').next().unwrap_or(name);
                match last {
                    "detections" => &Detection3DArray::TYPE,
                    "markers" => &MarkerArray::TYPE,
                    "diagnostics" => &DiagnosticArray::TYPE,
                    "label_info" => &LabelInfo::TYPE,
                    l if l.ends_with("_ms") => &Float64::TYPE,
                    _ => {
                        return Err(format!(
                            "{text:?}: say the type, e.g. {name}=vision_msgs/msg/Detection3DArray"
                        ));
                    }
                }
            }
        };
        if !supported(message_type.name) {
            return Err(format!(
                "{text:?}: {} cannot be recorded (the types of msg/ with a header or a \
                 single value: Detection3DArray, MarkerArray, DiagnosticArray, LabelInfo, \
                 Float64, Image, CompressedImage, CameraInfo, TFMessage, Clock)",
                message_type.name
            ));
        }
        Ok(Self {
            name: name.to_owned(),
            message_type,
        })
    }
}

/// Options of [`play_realtime`].
#[derive(Debug, Clone)]
pub struct RealtimeOptions {
    /// Playback speed: 1 = as recorded, 0.5 = half speed.
    pub rate: f64,
    /// `/clock` publication rate in Hz; 0 = no `/clock`.
    pub clock_hz: f64,
    /// The topics to record.
    pub record: Vec<RecordTopic>,
    /// How long to wait for the node (a subscriber on an image topic and a publisher on every
    /// recorded topic) before playing.
    pub wait_for_node: Duration,
    /// How long to wait after the node's topics are matched before the first message: a
    /// best-effort subscription (`camera_info`) loses what arrives before the node has
    /// matched the player's writer, which the player cannot see.
    pub delay: Duration,
    /// After the last message, stop once the first recorded topic (the primary output) was
    /// quiet this long (at most 30 s more: periodic topics like `/diagnostics` never are).
    pub drain: Duration,
    /// Stop playing after this many images.
    pub limit: Option<usize>,
    /// Set from outside (SIGINT / SIGTERM) to stop playing; what was recorded is finished as a
    /// valid bag.
    pub stop: Option<Arc<AtomicBool>>,
    /// Output storage plugin.
    pub storage: StorageFormat,
    /// rosbag2 compression of the output bag (zstd, file or message mode).
    pub bag_compression: crate::bag::BagCompression,
    /// The DDS domain.
    pub dds: DdsTarget,
}

/// What a realtime replay did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RealtimeSummary {
    /// The output bag.
    pub output: PathBuf,
    /// Messages published per input topic.
    pub published: BTreeMap<String, u64>,
    /// Messages recorded per output topic.
    pub recorded: BTreeMap<String, u64>,
    /// Input topics not played (`topic`, `type`): their type is not generated from `msg/`.
    pub skipped_topics: Vec<(String, String)>,
    /// Input messages that did not decode as their topic's type (not published).
    pub undecodable: u64,
    /// Images published.
    pub images: u64,
    /// Wall time of the playback, seconds (waiting for the node and draining excluded).
    pub playback_s: f64,
    /// Stopped by [`RealtimeOptions::stop`] before the end of the bag.
    pub interrupted: bool,
}

/// Runs `$body` with `$t` the generated type named `$name` (one of the types the player
/// publishes and records), giving `Some(body)`, or `None` for any other name.
macro_rules! with_supported_type {
    ($name:expr, $t:ident => $body:expr) => {
        with_supported_type!(@each $name, $t, $body; Image, CompressedImage, CameraInfo,
            TFMessage, Detection3DArray, MarkerArray, DiagnosticArray, LabelInfo, Float64, Clock)
    };
    (@each $name:expr, $t:ident, $body:expr; $($ty:ident),*) => {{
        let name: &str = $name;
        $(if name == <$ty>::TYPE.name {
            type $t = $ty;
            Some($body)
        } else)* {
            None
        }
    }};
}

/// Whether the player can publish and record the type `name`.
/// The longest [`settle`] waits for the rest of the node's topics once its images are matched.
const SETTLE: Duration = Duration::from_secs(10);

fn supported(name: &str) -> bool {
    with_supported_type!(name, T => T::TYPE.name).is_some()
}

fn is_image(type_name: &str) -> bool {
    type_name == Image::TYPE.name || type_name == CompressedImage::TYPE.name
}

/// The QoS the player offers on `topic`: `/tf_static` latched (reliable, transient local, every
/// message kept), everything else reliable and volatile, as rosbag2's player does for topics
/// recorded with those profiles.
fn offered_qos(topic: &str, message_count: Option<u64>) -> QosProfile {
    if topic == "/tf_static" {
        let depth = message_count.unwrap_or(1).clamp(1, 1000) as usize;
        qos(true, Durability::TransientLocal, depth)
    } else {
        qos(true, Durability::Volatile, 10)
    }
}

fn dds_err(what: impl std::fmt::Display) -> impl FnOnce(ros2_client::CreateError) -> RealtimeError {
    move |e| RealtimeError::Dds(format!("{what}: {e:?}"))
}

/// One played topic: decodes the bag's CDR and publishes it.
trait Outlet: Send + Sync {
    /// Publishes one message given as CDR bytes.
    fn publish(&self, payload: &[u8]) -> Result<(), String>;
    /// Matched subscriptions.
    fn matched(&self, node: &Node) -> usize;
}

struct TypedOutlet<M: ros2_client::Message> {
    publisher: Publisher<M>,
}

impl<M> Outlet for TypedOutlet<M>
where
    M: RosMessage + ros2_client::Message + Send + Sync + 'static,
{
    fn publish(&self, payload: &[u8]) -> Result<(), String> {
        let msg: M = cdr::decode(payload).map_err(|e| e.to_string())?;
        self.publisher.publish(msg).map_err(|e| format!("{e:?}"))
    }

    fn matched(&self, node: &Node) -> usize {
        self.publisher.get_subscription_count(node)
    }
}

fn topic_name(name: &str) -> Result<Name, RealtimeError> {
    Name::parse(name).map_err(|e| RealtimeError::Dds(format!("topic name {name:?}: {e:?}")))
}

fn typed_outlet<M>(
    node: &mut Node,
    name: &str,
    q: &QosProfile,
) -> Result<Box<dyn Outlet>, RealtimeError>
where
    M: RosMessage + ros2_client::Message + Send + Sync + 'static,
{
    let topic = node
        .create_topic(&topic_name(name)?, M::TYPE.ros2_client_type(), q)
        .map_err(dds_err(format!("topic {name}")))?;
    let publisher = node
        .create_publisher::<M>(&topic, Some(q.clone()))
        .map_err(dds_err(format!("publisher {name}")))?;
    Ok(Box::new(TypedOutlet { publisher }))
}

/// The outlet for a bag topic, or `None` when its type is not generated from `msg/`.
fn outlet(
    node: &mut Node,
    name: &str,
    type_name: &str,
    q: &QosProfile,
) -> Option<Result<Box<dyn Outlet>, RealtimeError>> {
    let ty = MessageType::find(type_name)?;
    with_supported_type!(ty.name, T => typed_outlet::<T>(node, name, q))
}

/// The simulated time line: the bag's first log time when playback starts, advancing at
/// `rate` times the wall clock.
struct SimClock {
    start: OnceLock<Instant>,
    origin_ns: i64,
    rate: f64,
}

impl SimClock {
    fn now_ns(&self) -> i64 {
        match self.start.get() {
            Some(t0) => self.origin_ns + (t0.elapsed().as_secs_f64() * self.rate * 1e9) as i64,
            None => self.origin_ns,
        }
    }
}

/// One message the recorder received.
struct Received {
    topic: usize,
    log_time_ns: u64,
    payload: Vec<u8>,
}

/// Shared receive counters: all messages, and when the first recorded topic (the primary
/// output, e.g. the detections) last delivered, for draining.
#[derive(Default)]
struct Arrivals {
    total: AtomicU64,
    primary_last_ms: AtomicU64,
}

/// How many writers a recorder's subscription has matched (asked of the player's node).
type MatchedWriters = Box<dyn Fn(&Node) -> usize + Send + Sync>;

fn spawn_recorder<M>(
    node: &mut Node,
    runtime: &tokio::runtime::Runtime,
    topic: (usize, &str),
    tx: mpsc::Sender<Received>,
    clock: Arc<SimClock>,
    arrivals: Arc<Arrivals>,
    epoch: Instant,
) -> Result<MatchedWriters, RealtimeError>
where
    M: RosMessage + ros2_client::Message + Send + Sync + 'static,
{
    let (index, name) = topic;
    let q = qos(true, Durability::Volatile, 100);
    let t = node
        .create_topic(&topic_name(name)?, M::TYPE.ros2_client_type(), &q)
        .map_err(dds_err(format!("topic {name}")))?;
    let sub: Arc<Subscription<M>> = Arc::new(
        node.create_subscription(&t, Some(q))
            .map_err(dds_err(format!("subscription {name}")))?,
    );
    let asked = Arc::clone(&sub);
    let name = name.to_owned();
    runtime.spawn(async move {
        let stream = sub.async_stream();
        futures::pin_mut!(stream);
        let mut buf = Vec::new();
        while let Some(r) = stream.next().await {
            let msg = match r {
                Ok((msg, _)) => msg,
                Err(e) => {
                    warn!("record {name}: undecodable sample: {e:?}");
                    continue;
                }
            };
            if let Err(e) = cdr::encode_into(&msg, &mut buf) {
                warn!("record {name}: {e}");
                continue;
            }
            let log_time_ns = clock.now_ns().max(0) as u64;
            arrivals.total.fetch_add(1, Ordering::SeqCst);
            if index == 0 {
                arrivals
                    .primary_last_ms
                    .store(epoch.elapsed().as_millis() as u64, Ordering::SeqCst);
            }
            let received = Received {
                topic: index,
                log_time_ns,
                payload: buf.clone(),
            };
            if tx.send(received).is_err() {
                break;
            }
        }
    });
    Ok(Box::new(move |node: &Node| asked.get_publisher_count(node)))
}

#[allow(clippy::too_many_arguments)]
fn recorder(
    node: &mut Node,
    runtime: &tokio::runtime::Runtime,
    index: usize,
    topic: &RecordTopic,
    tx: mpsc::Sender<Received>,
    clock: Arc<SimClock>,
    arrivals: Arc<Arrivals>,
    epoch: Instant,
) -> Result<MatchedWriters, RealtimeError> {
    let args = (index, topic.name.as_str());
    with_supported_type!(topic.message_type.name, T => {
        spawn_recorder::<T>(node, runtime, args, tx, clock, arrivals, epoch)
    })
    .unwrap_or_else(|| {
        Err(RealtimeError::Flag {
            flag: "--record",
            message: format!(
                "{}: type {} cannot be recorded",
                topic.name, topic.message_type.name
            ),
        })
    })
}

/// Plays `input` over DDS into the running node and records `options.record` into the new
/// bag `output`. `progress` is called with the number of images published.
///
/// # Errors
/// [`RealtimeError`]. When playback fails after it started, the output bag is still
/// finished with what arrived; when no node answered, no output bag is left; when writing
/// fails, the bag is left unfinished (`<output>.partial`).
pub fn play_realtime(
    input: &Path,
    output: &Path,
    options: &RealtimeOptions,
    mut progress: impl FnMut(u64),
) -> Result<RealtimeSummary, RealtimeError> {
    if !(options.rate.is_finite() && options.rate > 0.0) {
        return Err(RealtimeError::Flag {
            flag: "--rate",
            message: format!(
                "{} must be a positive number (1 = as recorded)",
                options.rate
            ),
        });
    }
    if !(options.clock_hz.is_finite() && options.clock_hz >= 0.0) {
        return Err(RealtimeError::Flag {
            flag: "--clock",
            message: format!("{} Hz must be 0 (off) or positive", options.clock_hz),
        });
    }
    if options.record.is_empty() {
        return Err(RealtimeError::Flag {
            flag: "--record",
            message: "name at least one topic to record, e.g. --record /detections".into(),
        });
    }
    let reader = BagReader::open(input)?;
    let origin_ns = reader
        .messages(&ReadFilter::default())?
        .next()
        .transpose()?
        .map_or(0, |m| m.log_time_ns as i64);

    let mut writer = BagWriter::create(
        output,
        WriterOptions::new(options.storage).with_bag_compression(options.bag_compression),
    )?;
    let mut topic_ids = Vec::new();
    for t in &options.record {
        topic_ids.push(writer.add_topic_spec(TopicSpec::for_type(&t.name, t.message_type))?);
    }

    let participant = crate::ros::security::participant(
        options.dds.domain_id,
        options.dds.localhost_only,
        &options.dds.security,
    )
    .map_err(RealtimeError::Dds)?;
    let context = Context::from_domain_participant(participant)
        .map_err(|e| RealtimeError::Dds(format!("context: {e:?}")))?;
    let node_name = NodeName::new("/", "bevheight_player")
        .map_err(|e| RealtimeError::Dds(format!("node name: {e:?}")))?;
    let mut node = context
        .new_node(node_name, NodeOptions::new().enable_rosout(false))
        .map_err(|e| RealtimeError::Dds(format!("node: {e}")))?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("bevheight-player")
        .enable_all()
        .build()
        .map_err(|e| RealtimeError::Dds(format!("tokio runtime: {e}")))?;

    let mut summary = RealtimeSummary::default();
    let mut outlets: BTreeMap<String, Box<dyn Outlet>> = BTreeMap::new();
    for t in reader.topics() {
        let q = offered_qos(&t.name, t.message_count);
        match outlet(&mut node, &t.name, &t.type_name, &q) {
            Some(o) => {
                outlets.insert(t.name.clone(), o?);
            }
            None => {
                warn!(
                    "{}: type {} is not in msg/; not played",
                    t.name, t.type_name
                );
                summary
                    .skipped_topics
                    .push((t.name.clone(), t.type_name.clone()));
            }
        }
    }
    let clock_pub: Option<Publisher<Clock>> = if options.clock_hz > 0.0 {
        let q = qos(false, Durability::Volatile, 1);
        let t = node
            .create_topic(&topic_name("/clock")?, Clock::TYPE.ros2_client_type(), &q)
            .map_err(dds_err("topic /clock"))?;
        Some(
            node.create_publisher(&t, Some(q))
                .map_err(dds_err("publisher /clock"))?,
        )
    } else {
        None
    };

    let clock = Arc::new(SimClock {
        start: OnceLock::new(),
        origin_ns,
        rate: options.rate,
    });
    let arrivals = Arc::new(Arrivals::default());
    let epoch = Instant::now();
    let (tx, rx) = mpsc::channel::<Received>();
    let mut recorders = Vec::new();
    for (i, t) in options.record.iter().enumerate() {
        let matched = recorder(
            &mut node,
            &runtime,
            i,
            t,
            tx.clone(),
            Arc::clone(&clock),
            Arc::clone(&arrivals),
            epoch,
        )?;
        recorders.push((t.name.clone(), matched));
    }
    drop(tx);
    let spinner = node
        .spinner()
        .map_err(|e| RealtimeError::Dds(format!("spinner: {e:?}")))?;
    runtime.spawn(async move {
        if let Err(e) = spinner.spin().await {
            warn!("player spinner stopped: {e:?}");
        }
    });

    // The writer thread owns the bag from here on; it returns it for finishing.
    let record_names: Vec<String> = options.record.iter().map(|t| t.name.clone()).collect();
    let writing = std::thread::Builder::new()
        .name("bevheight-recorder".into())
        .spawn(move || -> Result<(BagWriter, Vec<u64>), BagError> {
            let mut counts = vec![0u64; topic_ids.len()];
            for r in rx {
                writer.write_raw(topic_ids[r.topic], r.log_time_ns, &r.payload)?;
                counts[r.topic] += 1;
            }
            Ok((writer, counts))
        })
        .map_err(|e| RealtimeError::Dds(format!("recorder thread: {e}")))?;

    let played = wait_then_play(
        &reader,
        &node,
        &outlets,
        &recorders,
        &clock,
        &arrivals,
        epoch,
        options,
        &mut summary,
        &mut progress,
        clock_pub,
    );

    // Stop the subscriptions (their senders go with them), then finish the bag.
    drop(outlets);
    drop(node);
    runtime.shutdown_timeout(Duration::from_secs(2));
    let (writer, counts) = writing
        .join()
        .map_err(|_| RealtimeError::Dds("the recorder thread panicked".into()))??;
    summary.output = writer.finish()?;
    summary.recorded = record_names.into_iter().zip(counts).collect();
    if matches!(played, Err(RealtimeError::NoNode { .. })) {
        // Nothing was played: leave no empty bag in the way of the next try.
        let _ = std::fs::remove_dir_all(&summary.output);
    }
    played?;
    Ok(summary)
}

/// Waits for the node, plays the bag at its pace, then drains the node's output.
#[allow(clippy::too_many_arguments)]
fn wait_then_play(
    reader: &BagReader,
    node: &Node,
    outlets: &BTreeMap<String, Box<dyn Outlet>>,
    recorders: &[(String, MatchedWriters)],
    clock: &Arc<SimClock>,
    arrivals: &Arrivals,
    epoch: Instant,
    options: &RealtimeOptions,
    summary: &mut RealtimeSummary,
    progress: &mut impl FnMut(u64),
    clock_pub: Option<Publisher<Clock>>,
) -> Result<(), RealtimeError> {
    let image_topics: Vec<&str> = reader
        .topics()
        .iter()
        .filter(|t| is_image(&t.type_name) && outlets.contains_key(&t.name))
        .map(|t| t.name.as_str())
        .collect();
    let deadline = Instant::now() + options.wait_for_node;
    loop {
        let mut missing = Vec::new();
        if !image_topics.is_empty() && !image_topics.iter().any(|t| outlets[*t].matched(node) > 0) {
            missing.push(format!("no subscriber on {}", image_topics.join(" or ")));
        }
        for t in &options.record {
            if node.publisher_count(&t.name) == 0 {
                missing.push(format!("no publisher on {}", t.name));
            }
        }
        if missing.is_empty() {
            break;
        }
        if Instant::now() >= deadline {
            return Err(RealtimeError::NoNode {
                waited_s: options.wait_for_node.as_secs_f64(),
                domain: options.dds.domain_id,
                missing: missing.join("; "),
            });
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    settle(node, outlets, recorders, deadline);
    std::thread::sleep(options.delay);

    let stop_clock = Arc::new(AtomicBool::new(false));
    let t0 = Instant::now();
    let _ = clock.start.set(t0);
    let ticker = clock_pub.map(|p| {
        let (clock, stop) = (Arc::clone(clock), Arc::clone(&stop_clock));
        let period = Duration::from_secs_f64(1.0 / options.clock_hz);
        std::thread::spawn(move || {
            while !stop.load(Ordering::SeqCst) {
                let _ = p.publish(Clock {
                    clock: crate::wire::time_from_ns(clock.now_ns()),
                });
                std::thread::sleep(period);
            }
        })
    });

    let result = play(reader, outlets, clock, options, summary, progress);
    summary.playback_s = t0.elapsed().as_secs_f64();
    if result.is_ok() {
        let end_ms = epoch.elapsed().as_millis() as u64;
        let drain_ms = options.drain.as_millis() as u64;
        // A node that keeps publishing (another source) cannot hold the recorder forever.
        let cap = Instant::now() + options.drain + Duration::from_secs(30);
        loop {
            let last = arrivals.primary_last_ms.load(Ordering::SeqCst).max(end_ms);
            let stopped = options
                .stop
                .as_ref()
                .is_some_and(|s| s.load(Ordering::SeqCst));
            if stopped
                || epoch.elapsed().as_millis() as u64 >= last + drain_ms
                || Instant::now() >= cap
            {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    stop_clock.store(true, Ordering::SeqCst);
    if let Some(t) = ticker {
        let _ = t.join();
    }
    info!(
        received = arrivals.total.load(Ordering::SeqCst),
        images = summary.images,
        "realtime replay done"
    );
    result
}

/// The node's subscriptions are discovered one by one: once its image subscription is matched,
/// waits (at most [`SETTLE`], and not past `deadline`) until every played topic that something
/// subscribes to and every recorded topic is matched too, so that the first frame's
/// `camera_info` and `/tf` are not published into a subscription that is still being matched.
fn settle(
    node: &Node,
    outlets: &BTreeMap<String, Box<dyn Outlet>>,
    recorders: &[(String, MatchedWriters)],
    deadline: Instant,
) {
    let until = deadline.min(Instant::now() + SETTLE);
    loop {
        let mut unmatched: Vec<&str> = outlets
            .iter()
            .filter(|(name, o)| node.subscription_count(name) > 0 && o.matched(node) == 0)
            .map(|(name, _)| name.as_str())
            .collect();
        unmatched.extend(
            recorders
                .iter()
                .filter(|(_, matched)| matched(node) == 0)
                .map(|(name, _)| name.as_str()),
        );
        if unmatched.is_empty() {
            return;
        }
        if Instant::now() >= until {
            warn!(
                "not matched after {} s, playing anyway: {}",
                SETTLE.as_secs(),
                unmatched.join(", ")
            );
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn play(
    reader: &BagReader,
    outlets: &BTreeMap<String, Box<dyn Outlet>>,
    clock: &SimClock,
    options: &RealtimeOptions,
    summary: &mut RealtimeSummary,
    progress: &mut impl FnMut(u64),
) -> Result<(), RealtimeError> {
    let t0 = *clock.start.get().expect("the clock starts before playback");
    let stopped = || {
        options
            .stop
            .as_ref()
            .is_some_and(|s| s.load(Ordering::SeqCst))
    };
    for m in reader.messages(&ReadFilter::default())? {
        let m = m?;
        if stopped() {
            warn!("interrupted: recording stops, the bag is finished up to here");
            summary.interrupted = true;
            break;
        }
        let Some(outlet) = outlets.get(&m.topic.name) else {
            continue;
        };
        let image = is_image(&m.topic.type_name);
        if image && options.limit.is_some_and(|l| summary.images >= l as u64) {
            break;
        }
        let offset_ns = (m.log_time_ns as i64 - clock.origin_ns).max(0) as f64 / options.rate;
        let due = t0 + Duration::from_nanos(offset_ns as u64);
        // Sleep in slices, so that an interrupt is seen while waiting for a late message.
        while !stopped() {
            let now = Instant::now();
            if due <= now {
                break;
            }
            std::thread::sleep((due - now).min(Duration::from_millis(50)));
        }
        if stopped() {
            warn!("interrupted: recording stops, the bag is finished up to here");
            summary.interrupted = true;
            break;
        }
        if let Err(e) = outlet.publish(&m.data) {
            warn!(
                "{} at {} ns: {e}; not published",
                m.topic.name, m.log_time_ns
            );
            summary.undecodable += 1;
            continue;
        }
        *summary.published.entry(m.topic.name.clone()).or_default() += 1;
        if image {
            summary.images += 1;
            progress(summary.images);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn record_topics_take_their_type_from_the_name_or_the_flag() {
        let d = RecordTopic::parse("/camera/detections").unwrap();
        assert_eq!(d.message_type.name, "vision_msgs/msg/Detection3DArray");
        let m = RecordTopic::parse("/markers").unwrap();
        assert_eq!(m.message_type.name, "visualization_msgs/msg/MarkerArray");
        let t = RecordTopic::parse("/x/debug/pipeline_latency_ms").unwrap();
        assert_eq!(t.message_type.name, "std_msgs/msg/Float64");
        let e = RecordTopic::parse("/out=vision_msgs/Detection3DArray").unwrap();
        assert_eq!(e.name, "/out");
        assert_eq!(e.message_type.name, "vision_msgs/msg/Detection3DArray");
        for (bad, says) in [
            ("detections", "absolute"),
            ("/boxes", "say the type"),
            ("/boxes=foo_msgs/msg/Bar", "unknown message type"),
            (
                "/roi=sensor_msgs/msg/RegionOfInterest",
                "cannot be recorded",
            ),
        ] {
            let err = RecordTopic::parse(bad).unwrap_err();
            assert!(err.contains(says), "{bad}: {err}");
        }
    }

    #[test]
    fn the_sim_clock_starts_at_the_bag_and_runs_at_the_rate() {
        let clock = SimClock {
            start: OnceLock::new(),
            origin_ns: 1_700_000_000_000_000_000,
            rate: 0.5,
        };
        assert_eq!(clock.now_ns(), clock.origin_ns);
        clock
            .start
            .set(Instant::now() - Duration::from_secs(2))
            .unwrap();
        let dt = clock.now_ns() - clock.origin_ns;
        assert!((1_000_000_000..1_100_000_000).contains(&dt), "{dt}");
    }

    #[test]
    fn tf_static_is_offered_latched_with_every_message_kept() {
        let q = offered_qos("/tf_static", Some(3));
        assert_eq!(q.durability, Durability::TransientLocal);
        assert_eq!(q.history, ros2_client::qos::History::KeepLast { depth: 3 });
        assert_eq!(
            offered_qos("/camera/image", Some(3)).durability,
            Durability::Volatile
        );
    }
}
