//! The ROS 2 node on ros2-client: subscriptions, publishers, parameter services, the
//! inference thread and shutdown.
//!
//! Threads: a tokio runtime runs the ros2-client spinner (discovery, parameter services), one
//! task per subscription (check, hand to the camera's slot) and the diagnostics
//! timer. One inference thread serves every camera's newest frame with the one loaded model;
//! each frame takes the camera's geometry snapshot current when it starts and keeps it to the
//! end. Rebuilds run on each store's own worker thread.

use std::collections::BTreeMap;
use std::net::{IpAddr, Ipv4Addr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context as _, anyhow};
use futures::StreamExt;
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::qos::Durability;
use ros2_client::{
    Context, Name, Node, NodeName, NodeOptions, ParameterValue, Publisher, QosProfile, Subscription,
};
use tracing::{error, info, warn};

use super::args::remap;
use super::camera::{Camera, Pending, Wake, lock, now_ns};
use super::config::{CameraConfig, NodeConfig};
use super::params::ParamMap;
use super::qos::qos;
use super::step::DetectStep;
use crate::live::pose_params::POSE_NAMES;
use crate::live::{
    CalibrationStore, DiagnosticReport, Level, ParamValue, Rejection, StoreConfig, TfBuffer,
};
use crate::msgs::RosMessage;
use crate::msgs::diagnostic_msgs::DiagnosticArray;
use crate::msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use crate::msgs::std_msgs::Float64;
use crate::msgs::tf2_msgs::TFMessage;
use crate::msgs::vision_msgs::{Detection3DArray, LabelInfo};
use crate::msgs::visualization_msgs::MarkerArray;
use crate::wire::{self, BadStamp};

/// Where and as whom the node runs.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeIdentity {
    /// Node name.
    pub name: String,
    /// Node namespace (`/` or `/a/b`).
    pub namespace: String,
    /// DDS domain (`ROS_DOMAIN_ID`).
    pub domain_id: u16,
    /// Discovery and traffic on 127.0.0.1 only (`ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST` or
    /// `ROS_LOCALHOST_ONLY=1`).
    pub localhost_only: bool,
    /// Topic remaps `from → to`.
    pub remaps: BTreeMap<String, String>,
}

impl NodeIdentity {
    /// Fully qualified node name.
    pub fn fqn(&self) -> String {
        if self.namespace == "/" {
            format!("/{}", self.name)
        } else {
            format!("{}/{}", self.namespace, self.name)
        }
    }
}

/// `ROS_DOMAIN_ID` (default 0) and the localhost-only setting from the environment.
pub fn domain_from_env() -> anyhow::Result<(u16, bool)> {
    let domain = match std::env::var("ROS_DOMAIN_ID") {
        Ok(s) if !s.trim().is_empty() => s
            .trim()
            .parse::<u16>()
            .ok()
            .filter(|d| *d <= 232)
            .ok_or_else(|| {
                anyhow!(
                    "ROS_DOMAIN_ID={s:?} must be an integer 0..=232 (e.g. export ROS_DOMAIN_ID=7)"
                )
            })?,
        _ => 0,
    };
    let range = std::env::var("ROS_AUTOMATIC_DISCOVERY_RANGE").unwrap_or_default();
    let localhost = range.eq_ignore_ascii_case("LOCALHOST")
        || std::env::var("ROS_LOCALHOST_ONLY").is_ok_and(|v| v.trim() == "1");
    Ok((domain, localhost))
}

/// Refusal counters of the inputs the cameras share (`/tf`, `/tf_static`, parameter sets).
#[derive(Debug, Default)]
struct SharedInputs {
    refused: BTreeMap<&'static str, u64>,
    last_refusal_ns: Option<i64>,
    transforms: u64,
}

impl SharedInputs {
    fn refuse(&mut self, cause: &'static str) {
        *self.refused.entry(cause).or_default() += 1;
        self.last_refusal_ns = Some(now_ns());
    }

    fn report(&self, now: i64) -> DiagnosticReport {
        let mut values = vec![(
            "transforms_received".to_owned(),
            self.transforms.to_string(),
        )];
        values.extend(
            self.refused
                .iter()
                .map(|(k, v)| (format!("malformed.{k}"), v.to_string())),
        );
        let recent = self
            .last_refusal_ns
            .is_some_and(|t| now - t < 5_000_000_000);
        let (level, message) = if recent {
            (
                Level::Warn,
                "refused transforms or parameters in the last 5 s".to_owned(),
            )
        } else {
            (Level::Ok, "ok".to_owned())
        };
        DiagnosticReport {
            level,
            message,
            values,
        }
    }
}

struct Pubs {
    detections: Publisher<Detection3DArray>,
    markers: Publisher<MarkerArray>,
    label_info: Publisher<LabelInfo>,
    stages: BTreeMap<String, Publisher<Float64>>,
    latency: Publisher<Float64>,
}

struct Wiring<'a> {
    node: &'a mut Node,
    identity: &'a NodeIdentity,
}

impl Wiring<'_> {
    /// The topic's fully resolved name (remapped, then put under the node namespace when
    /// relative). Resolved here: ros2-client 0.12.1 would give `rt//image` for a relative name
    /// in the root namespace.
    fn name(&self, topic: &str) -> anyhow::Result<Name> {
        let full = self.absolute(topic);
        Name::parse(&full).map_err(|e| anyhow!("topic name {full:?}: {e:?}"))
    }

    fn subscription<M: RosMessage + ros2_client::Message + 'static>(
        &mut self,
        topic: &str,
        q: QosProfile,
    ) -> anyhow::Result<Subscription<M>> {
        let name = self.name(topic)?;
        let t = self
            .node
            .create_topic(&name, M::TYPE.ros2_client_type(), &q)
            .with_context(|| format!("topic {name}"))?;
        self.node
            .create_subscription(&t, Some(q))
            .with_context(|| format!("subscription {name}"))
    }

    fn publisher<M: RosMessage + ros2_client::Message>(
        &mut self,
        topic: &str,
        q: QosProfile,
    ) -> anyhow::Result<Publisher<M>> {
        let name = self.name(topic)?;
        let t = self
            .node
            .create_topic(&name, M::TYPE.ros2_client_type(), &q)
            .with_context(|| format!("topic {name}"))?;
        self.node
            .create_publisher(&t, Some(q))
            .with_context(|| format!("publisher {name}"))
    }

    /// The DDS-level absolute name of a relative topic of this node.
    fn absolute(&self, topic: &str) -> String {
        let mapped = remap(&self.identity.remaps, topic);
        if mapped.starts_with('/') {
            mapped
        } else if self.identity.namespace == "/" {
            format!("/{mapped}")
        } else {
            format!("{}/{mapped}", self.identity.namespace)
        }
    }
}

fn to_param(v: &ParameterValue) -> ParamValue {
    match v {
        ParameterValue::NotSet => ParamValue::NotSet,
        ParameterValue::Boolean(b) => ParamValue::Bool(*b),
        ParameterValue::Integer(i) => ParamValue::Integer(*i),
        ParameterValue::Double(d) => ParamValue::Double(*d),
        ParameterValue::String(s) => ParamValue::String(s.clone()),
        ParameterValue::ByteArray(b) => ParamValue::ByteArray(b.clone()),
        ParameterValue::BooleanArray(b) => ParamValue::BoolArray(b.clone()),
        ParameterValue::IntegerArray(i) => ParamValue::IntegerArray(i.clone()),
        ParameterValue::DoubleArray(d) => ParamValue::DoubleArray(d.clone()),
        ParameterValue::StringArray(s) => ParamValue::StringArray(s.clone()),
    }
}

fn from_param(v: &ParamValue) -> ParameterValue {
    match v {
        ParamValue::NotSet => ParameterValue::NotSet,
        ParamValue::Bool(b) => ParameterValue::Boolean(*b),
        ParamValue::Integer(i) => ParameterValue::Integer(*i),
        ParamValue::Double(d) => ParameterValue::Double(*d),
        ParamValue::String(s) => ParameterValue::String(s.clone()),
        ParamValue::ByteArray(b) => ParameterValue::ByteArray(b.clone()),
        ParamValue::BoolArray(b) => ParameterValue::BooleanArray(b.clone()),
        ParamValue::IntegerArray(i) => ParameterValue::IntegerArray(i.clone()),
        ParamValue::DoubleArray(d) => ParameterValue::DoubleArray(d.clone()),
        ParamValue::StringArray(s) => ParameterValue::StringArray(s.clone()),
    }
}

/// ros2-client's parameter validator callback.
type Validator = Box<dyn Fn(&str, &ParameterValue) -> Result<(), String> + Send + Sync>;

/// The parameter validator: `camera.pose.*` sets go to the camera's store (refused with its
/// reason, the old calibration staying in force); everything else is fixed at start.
fn validator(
    cameras: Vec<(CameraConfig, Arc<CalibrationStore>)>,
    started: Arc<AtomicBool>,
    tf_diag: Arc<Mutex<SharedInputs>>,
) -> Validator {
    Box::new(move |name, value| {
        if !started.load(Ordering::SeqCst) {
            return Ok(()); // start-up values were applied (and validated) already
        }
        for (cam, store) in &cameras {
            for pose in POSE_NAMES {
                if name == cam.param(pose) {
                    let r = store.set_pose_parameters(&[(pose, to_param(value))]);
                    return if r.successful {
                        info!("{}: {name} = {value:?} accepted", cam.label());
                        Ok(())
                    } else {
                        warn!("{}: {name} = {value:?} refused: {}", cam.label(), r.reason);
                        lock(&tf_diag).refuse("parameter_refused");
                        Err(r.reason)
                    };
                }
            }
        }
        Err(format!(
            "parameter {name} is fixed while the node runs (only camera.pose.* is dynamic); \
             restart the node with the new value"
        ))
    })
}

/// Runs the node until SIGINT/SIGTERM. `step` is the loaded detector.
pub fn run(
    identity: NodeIdentity,
    params: ParamMap,
    config: NodeConfig,
    step: Box<dyn DetectStep>,
) -> anyhow::Result<()> {
    let geometry = step.geometry_config();
    let classes = step.class_names();
    let wake = Arc::new(Wake::default());
    let max_age = config.max_frame_age_s.map(|s| (s * 1e9) as i64);

    // Calibration stores first: file and start-up pose, validated before DDS starts.
    let mut cameras = Vec::new();
    for cam in &config.cameras {
        let store = Arc::new(
            CalibrationStore::new(StoreConfig {
                precedence: cam.precedence.clone(),
                ..StoreConfig::new(geometry.clone())
            })
            .context("start the geometry rebuild thread")?,
        );
        if let Some(file) = &cam.calibration_file {
            store.load_file(file).map_err(|r| {
                anyhow!(
                    "{}: calibration file {}: {}",
                    cam.label(),
                    file.display(),
                    r.reason
                )
            })?;
        }
        if !cam.initial_pose.is_empty() {
            let set: Vec<(&str, ParamValue)> = cam
                .initial_pose
                .iter()
                .map(|(n, v)| (n.as_str(), v.clone()))
                .collect();
            let r = store.set_pose_parameters(&set);
            if !r.successful {
                return Err(anyhow!("{}: camera.pose: {}", cam.label(), r.reason));
            }
        }
        cameras.push(Arc::new(Camera::new(
            cam.clone(),
            store,
            max_age,
            Arc::clone(&wake),
        )));
    }

    let participant = {
        let mut b = DomainParticipantBuilder::new(identity.domain_id);
        if identity.localhost_only {
            b = b.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]);
        }
        b.build().context("create the DDS participant")?
    };
    let context = Context::from_domain_participant(participant).context("ROS 2 context")?;

    let started = Arc::new(AtomicBool::new(false));
    let tf_diag = Arc::new(Mutex::new(SharedInputs::default()));
    let mut options = NodeOptions::new()
        .enable_rosout(true)
        .start_parameter_services(true)
        .parameter_validator(validator(
            cameras
                .iter()
                .map(|c| (c.config.clone(), Arc::clone(&c.store)))
                .collect(),
            Arc::clone(&started),
            Arc::clone(&tf_diag),
        ));
    let mut declared = params.clone();
    // Every setting is a parameter, so `ros2 param get/list` show the values in force.
    for (name, value) in [
        (
            "model.preset",
            ParamValue::String(config.preset.display().to_string()),
        ),
        ("road_frame", ParamValue::String(config.road_frame.clone())),
        (
            "score_threshold",
            ParamValue::Double(f64::from(config.detection.score_threshold)),
        ),
        (
            "diagnostics_period_s",
            ParamValue::Double(config.diagnostics_period_s),
        ),
        (
            "max_frame_age_s",
            ParamValue::Double(config.max_frame_age_s.unwrap_or(0.0)),
        ),
        (
            "calibration_sync_timeout_s",
            ParamValue::Double(config.calibration_sync_timeout_s),
        ),
        (
            "image_reliability",
            ParamValue::String(
                if config.image_reliable {
                    "reliable"
                } else {
                    "best_effort"
                }
                .into(),
            ),
        ),
    ] {
        declared.entry(name.to_owned()).or_insert(value);
    }
    for cam in &cameras {
        for pose in POSE_NAMES {
            declared
                .entry(cam.config.param(pose))
                .or_insert(ParamValue::NotSet);
        }
    }
    for (name, value) in &declared {
        options = options.declare_parameter(name, from_param(value));
    }
    let node_name = NodeName::new(&identity.namespace, &identity.name).map_err(|e| {
        anyhow!(
            "node name {:?} in {:?}: {e:?}",
            identity.name,
            identity.namespace
        )
    })?;
    let mut node = context
        .new_node(node_name, options)
        .map_err(|e| anyhow!("create node {}: {e}", identity.fqn()))?;
    started.store(true, Ordering::SeqCst);

    let reliable = |depth| qos(true, Durability::Volatile, depth);
    let sensor = |reliable_reader: bool| qos(reliable_reader, Durability::Volatile, 1);
    let mut w = Wiring {
        node: &mut node,
        identity: &identity,
    };
    let tf_sub: Subscription<TFMessage> = w.subscription("/tf", reliable(100))?;
    let tf_static_sub: Subscription<TFMessage> =
        w.subscription("/tf_static", qos(true, Durability::TransientLocal, 100))?;
    let diag_pub: Publisher<DiagnosticArray> = w.publisher("/diagnostics", reliable(10))?;
    let stage_names = step.stage_names();
    let mut subs = Vec::new();
    let mut pubs = Vec::new();
    let mut image_topics = Vec::new();
    for cam in &cameras {
        let c = &cam.config;
        let image: Subscription<Image> =
            w.subscription(&c.topic("image"), sensor(config.image_reliable))?;
        let compressed: Subscription<CompressedImage> =
            w.subscription(&c.topic("image/compressed"), sensor(config.image_reliable))?;
        let info: Subscription<CameraInfo> =
            w.subscription(&c.topic("camera_info"), sensor(false))?;
        image_topics.push((
            w.absolute(&c.topic("image")),
            w.absolute(&c.topic("image/compressed")),
        ));
        let mut stages = BTreeMap::new();
        for s in &stage_names {
            stages.insert(
                s.clone(),
                w.publisher(
                    &c.topic(&format!("debug/processing_time/{s}_ms")),
                    reliable(1),
                )?,
            );
        }
        pubs.push(Pubs {
            detections: w.publisher(&c.topic("detections"), reliable(10))?,
            markers: w.publisher(&c.topic("markers"), reliable(1))?,
            label_info: w.publisher(
                &c.topic("label_info"),
                qos(true, Durability::TransientLocal, 1),
            )?,
            stages,
            latency: w.publisher(&c.topic("debug/pipeline_latency_ms"), reliable(1))?,
        });
        subs.push((image, compressed, info));
    }
    for p in &pubs {
        if let Err(e) = p.label_info.publish(wire::label_info_msg(
            &config.road_frame,
            &classes,
            config.detection.score_threshold,
        )) {
            warn!("label_info: {e:?}");
        }
    }

    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("bevheight-dds")
        .enable_all()
        .build()
        .context("tokio runtime")?;
    let spinner = node.spinner().map_err(|e| anyhow!("spinner: {e:?}"))?;
    runtime.spawn(async move {
        if let Err(e) = spinner.spin().await {
            error!("spinner stopped: {e:?}");
        }
    });
    let node = Arc::new(node);
    let tf = Arc::new(Mutex::new(TfBuffer::new(10_000_000_000, 200_000_000)));
    let road_frame: Arc<str> = Arc::from(config.road_frame.as_str());

    for (is_static, sub) in [(false, tf_sub), (true, tf_static_sub)] {
        let (tf, cams, diag, road) = (
            Arc::clone(&tf),
            cameras.clone(),
            Arc::clone(&tf_diag),
            Arc::clone(&road_frame),
        );
        runtime.spawn(async move {
            let stream = sub.async_stream();
            futures::pin_mut!(stream);
            while let Some(r) = stream.next().await {
                let Ok((msg, _)) = r else { continue };
                let mut buffer = lock(&tf);
                lock(&diag).transforms += msg.transforms.len() as u64;
                for t in wire::tf_transforms(&msg) {
                    let res = t
                        .map_err(|e| Rejection::new(BadStamp::CAUSE, format!("tf: {e}")))
                        .and_then(|t| {
                            buffer
                                .set_transform(&t, is_static)
                                .map_err(|e| Rejection::new(e.cause(), e.to_string()))
                        });
                    if let Err(r) = res {
                        warn!("tf: {}", r.reason);
                        lock(&diag).refuse(r.cause);
                    }
                }
                for cam in &cams {
                    cam.update_from_tf(&buffer, &road, 0);
                }
            }
        });
    }
    for (cam, (image, compressed, info)) in cameras.iter().zip(subs) {
        let (c, t, r) = (Arc::clone(cam), Arc::clone(&tf), Arc::clone(&road_frame));
        runtime.spawn(async move {
            let stream = image.async_stream();
            futures::pin_mut!(stream);
            while let Some(m) = stream.next().await {
                match m {
                    Ok((msg, _)) => c.on_image(msg, &t, &r),
                    Err(e) => c.refuse(&Rejection::new("image_undecodable", format!("{e:?}"))),
                }
            }
        });
        let (c, t, r) = (Arc::clone(cam), Arc::clone(&tf), Arc::clone(&road_frame));
        runtime.spawn(async move {
            let stream = compressed.async_stream();
            futures::pin_mut!(stream);
            while let Some(m) = stream.next().await {
                match m {
                    Ok((msg, _)) => c.on_compressed(msg, &t, &r),
                    Err(e) => c.refuse(&Rejection::new("compressed_undecodable", format!("{e:?}"))),
                }
            }
        });
        let c = Arc::clone(cam);
        runtime.spawn(async move {
            let stream = info.async_stream();
            futures::pin_mut!(stream);
            while let Some(m) = stream.next().await {
                match m {
                    Ok((msg, _)) => c.on_camera_info(&msg),
                    Err(e) => {
                        c.refuse(&Rejection::new("camera_info_undecodable", format!("{e:?}")))
                    }
                }
            }
        });
    }

    let shutdown = Arc::new(AtomicBool::new(false));
    let pubs = Arc::new(pubs);
    let inference = {
        let (cams, pubs, node, shutdown, wake) = (
            cameras.clone(),
            Arc::clone(&pubs),
            Arc::clone(&node),
            Arc::clone(&shutdown),
            Arc::clone(&wake),
        );
        let road = config.road_frame.clone();
        let sync = SyncInputs {
            tf: Arc::clone(&tf),
            timeout: Duration::from_secs_f64(config.calibration_sync_timeout_s),
        };
        std::thread::Builder::new()
            .name("bevheight-inference".into())
            .spawn(move || {
                inference_loop(&cams, &pubs, &node, step, &road, &sync, &shutdown, &wake);
            })
            .context("start the inference thread")?
    };

    let fqn = identity.fqn();
    info!(
        "{fqn}: running on ROS domain {}{} with {} camera(s)",
        identity.domain_id,
        if identity.localhost_only {
            " (localhost only)"
        } else {
            ""
        },
        cameras.len()
    );
    let period = Duration::from_secs_f64(config.diagnostics_period_s);
    let image_reliable = config.image_reliable;
    runtime.block_on(async {
        let mut tick = tokio::time::interval(period);
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
            .context("SIGTERM handler")?;
        loop {
            tokio::select! {
                _ = tick.tick() => {
                    let now = now_ns();
                    let mut reports = Vec::new();
                    for (cam, topics) in cameras.iter().zip(&image_topics) {
                        if image_reliable {
                            check_qos(&node, cam, topics);
                        }
                        reports.push((format!("{fqn}: {}", cam.config.label()), cam.report(now)));
                    }
                    reports.push((format!("{fqn}: tf and parameters"), lock(&tf_diag).report(now)));
                    if let Err(e) = diag_pub.publish(wire::diagnostics_msg(now, &fqn, &reports)) {
                        warn!("diagnostics: {e:?}");
                    }
                }
                _ = tokio::signal::ctrl_c() => { info!("{fqn}: SIGINT, shutting down"); break; }
                _ = term.recv() => { info!("{fqn}: SIGTERM, shutting down"); break; }
            }
        }
        anyhow::Ok(())
    })?;

    shutdown.store(true, Ordering::SeqCst);
    for cam in &cameras {
        cam.slot.close();
    }
    wake.notify();
    if inference.join().is_err() {
        error!("the inference thread panicked");
    }
    // Dropping the node stops its spinner; the runtime must still be running then.
    drop(node);
    runtime.shutdown_timeout(Duration::from_secs(2));
    info!("{fqn}: stopped");
    Ok(())
}

/// Flags a reliable image reader that sees publishers it cannot match (best-effort ones).
fn check_qos(node: &Node, cam: &Camera, (raw, compressed): &(String, String)) {
    for topic in [raw, compressed] {
        let discovered = node.publisher_count(topic);
        let detail = (discovered > 0).then(|| {
            format!(
                "{discovered} publisher(s) on {topic}; this reader is RELIABLE and does not match \
                 BEST_EFFORT publishers: set image_reliability: best_effort"
            )
        });
        // Matched publishers deliver frames; only report while nothing arrives.
        let receiving = lock(&cam.diagnostics).input_rate_hz(now_ns()) > 0.0;
        lock(&cam.diagnostics).set_qos_mismatch(topic, detail.filter(|_| !receiving));
    }
}

/// What the inference loop needs to pair frames with their calibration.
struct SyncInputs {
    tf: Arc<Mutex<TfBuffer>>,
    /// How long a frame waits for the `camera_info` and TF of its stamp.
    timeout: Duration,
}

/// A frame taken from its slot, waiting for the calibration of its stamp.
struct Held {
    stamp: i64,
    pending: Pending,
    since: Instant,
}

#[allow(clippy::too_many_arguments)]
fn inference_loop(
    cams: &[Arc<Camera>],
    pubs: &[Pubs],
    node: &Node,
    mut step: Box<dyn DetectStep>,
    road_frame: &str,
    sync: &SyncInputs,
    shutdown: &AtomicBool,
    wake: &Wake,
) {
    let mut seen = 0;
    let mut next = 0;
    let mut held: Vec<Option<Held>> = cams.iter().map(|_| None).collect();
    while !shutdown.load(Ordering::SeqCst) {
        let mut worked = false;
        let mut waiting = false;
        for k in 0..cams.len() {
            let i = (next + k) % cams.len();
            let (cam, pubs) = (&cams[i], &pubs[i]);
            let frame_in = match (cam.slot.try_take(now_ns()), held[i].take()) {
                (Some((stamp, pending)), older) => {
                    if older.is_some() {
                        lock(&cam.diagnostics).record_drop("superseded_waiting_for_calibration");
                    }
                    Held {
                        stamp,
                        pending,
                        since: Instant::now(),
                    }
                }
                (None, Some(h)) => h,
                (None, None) => continue,
            };
            let geometry = match cam.calibration_for(frame_in.stamp, &sync.tf, road_frame) {
                Ok(geometry) => geometry,
                Err(_) if frame_in.since.elapsed() < sync.timeout => {
                    held[i] = Some(frame_in);
                    waiting = true;
                    continue;
                }
                Err(missing) => match cam.store.current() {
                    Some(geometry) => {
                        lock(&cam.diagnostics).record_calibration_not_at_stamp(missing.name());
                        geometry
                    }
                    None => {
                        lock(&cam.diagnostics).record_drop("waiting_for_calibration");
                        continue;
                    }
                },
            };
            let Held { stamp, pending, .. } = frame_in;
            worked = true;
            next = i + 1;
            let frame = match pending.decode() {
                Ok(frame) => frame,
                Err(r) => {
                    cam.refuse(&r);
                    continue;
                }
            };
            let intr = &geometry.calibration.intrinsics;
            if let Err(e) = frame.check_size(intr.width, intr.height) {
                cam.refuse(&Rejection::new(e.cause(), e.to_string()));
                continue;
            }
            let t0 = Instant::now();
            let out = match step.detect(&frame, &geometry) {
                Ok(out) => out,
                Err(e) => {
                    error!("{}: detection failed: {e}", cam.config.label());
                    lock(&cam.diagnostics).record_drop("detector_error");
                    continue;
                }
            };
            let boxes = out.boxes;
            if let Err(e) = pubs
                .detections
                .publish(wire::detections_msg(stamp, road_frame, &boxes))
            {
                warn!("{}: detections: {e:?}", cam.config.label());
            }
            if pubs.markers.get_subscription_count(node) > 0
                && let Err(e) = pubs
                    .markers
                    .publish(wire::markers_msg(stamp, road_frame, &boxes))
            {
                warn!("{}: markers: {e:?}", cam.config.label());
            }
            for (stage, ms) in &out.stages_ms {
                if let Some(p) = pubs.stages.get(stage) {
                    let _ = p.publish(Float64 { data: *ms });
                }
            }
            let now = now_ns();
            let latency = now - stamp;
            let _ = pubs.latency.publish(Float64 {
                data: latency as f64 / 1e6,
            });
            tracing::debug!(
                "{}: {} boxes, generation {}, {:.1} ms",
                cam.config.label(),
                boxes.len(),
                geometry.generation,
                t0.elapsed().as_secs_f64() * 1e3
            );
            cam.record_output(stamp, geometry.generation, latency);
        }
        if !worked {
            let poll = if waiting { 2 } else { 100 };
            seen = wake.wait(seen, Duration::from_millis(poll));
        }
    }
}
