//! The ROS 2 node on ros2-client, in parts:
//! - [`endpoints`]: every subscription and publisher, created once with the remaps;
//! - [`ingest`]: one tokio task per subscription (check, hand to the camera's slot or store);
//! - [`inference`]: one thread serving every camera's newest frame with the one loaded model;
//! - [`publish`]: one frame's detections, markers, stage times and latency;
//! - [`diagnostics`]: the `/diagnostics` timer, which also waits for SIGINT / SIGTERM;
//! - [`parameters`]: the declared parameters, the run-time validator, the pose mirror;
//! - [`param_server`]: the parameter services (with descriptors) and `/parameter_events`;
//! - [`tf_out`]: the cameras' own poses (parameters, file) on `/tf_static`.
//!
//! One [`Shutdown`] stops them: the signal ends the diagnostics loop, the shutdown closes every
//! camera's slot and wakes the inference thread, which finishes its frame and returns. The
//! ros2-client spinner (discovery, parameter services) runs on the same runtime; each
//! calibration store rebuilds on its own worker thread.

mod diagnostics;
mod endpoints;
mod inference;
mod ingest;
mod param_server;
mod parameters;
mod publish;
mod tf_out;

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{Context as _, anyhow};
use ros2_client::{Context, NodeName};
use tracing::{error, info, warn};

use super::camera::{self, Camera, Wake};
use super::clock::NodeClock;
use super::config::NodeConfig;
use super::params::ParamMap;
use super::step::{DetectStep, Fault, FaultInjected};
use crate::geometry::GeometryConfig;
use crate::live::{CalibrationStore, ParamValue, StoreConfig, TfBuffer};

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
    /// SROS2: unsecured, or the enclave the participant runs with.
    pub security: crate::ros::security::DdsSecurity,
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

/// The one shutdown signal of the node's parts.
#[derive(Clone)]
pub(super) struct Shutdown {
    flag: Arc<AtomicBool>,
    cameras: Vec<Arc<Camera>>,
    /// Wakes the inference thread (new frames, or the shutdown).
    pub(super) wake: Arc<Wake>,
    /// Why the node must stop with an error (a panicked inference thread).
    failure: Arc<Mutex<Option<String>>>,
    /// Wakes the diagnostics loop on a failure.
    failed: Arc<tokio::sync::Notify>,
}

impl Shutdown {
    /// A signal over these cameras' slots.
    fn new(cameras: Vec<Arc<Camera>>, wake: Arc<Wake>) -> Self {
        Self {
            flag: Arc::new(AtomicBool::new(false)),
            cameras,
            wake,
            failure: Arc::new(Mutex::new(None)),
            failed: Arc::new(tokio::sync::Notify::new()),
        }
    }

    /// A part failed for good: the node publishes an ERROR status and exits non-zero, so that a
    /// supervisor restarts it.
    pub(super) fn fail(&self, why: String) {
        camera::lock(&self.failure).get_or_insert(why);
        self.failed.notify_one();
    }

    /// Waits for [`fail`](Self::fail); its reason.
    pub(super) async fn failure(&self) -> String {
        loop {
            if let Some(why) = camera::lock(&self.failure).clone() {
                return why;
            }
            self.failed.notified().await;
        }
    }

    /// Stops every part: the flag, every slot closed, the inference thread woken.
    fn trigger(&self) {
        self.flag.store(true, Ordering::SeqCst);
        for cam in &self.cameras {
            cam.slot.close();
        }
        self.wake.notify();
    }

    /// True once [`trigger`](Self::trigger)ed.
    pub(super) fn is_set(&self) -> bool {
        self.flag.load(Ordering::SeqCst)
    }
}

/// The cameras with their calibration stores: file and start-up pose, validated before DDS
/// starts.
fn build_cameras(
    config: &NodeConfig,
    geometry: &GeometryConfig,
    wake: &Arc<Wake>,
    clock: &Arc<NodeClock>,
) -> anyhow::Result<Vec<Arc<Camera>>> {
    let max_age = config.max_frame_age_s.map(|s| (s * 1e9) as i64);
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
        let camera = Camera::new(
            cam.clone(),
            store,
            max_age,
            Arc::clone(wake),
            Arc::clone(clock),
        );
        {
            let mut d = camera::lock(&camera.diagnostics);
            d.set_health(cam.health);
            let transport = config.image_transport;
            let topics: Vec<String> = [
                ("image", transport.raw()),
                ("image/compressed", transport.compressed()),
            ]
            .into_iter()
            .filter(|(_, on)| *on)
            .map(|(t, _)| cam.topic(t))
            .collect();
            d.set_transport(vec![
                ("image_transport".to_owned(), transport.name().to_owned()),
                ("image_topics".to_owned(), topics.join(", ")),
            ]);
        }
        cameras.push(Arc::new(camera));
    }
    Ok(cameras)
}

/// The ROS 2 context on the identity's domain (loopback only when asked).
fn dds_context(identity: &NodeIdentity) -> anyhow::Result<Context> {
    use crate::ros::security::DdsSecurity;
    match &identity.security {
        DdsSecurity::Off => {}
        DdsSecurity::Unsecured { reason } => warn!("{reason}"),
        secured => info!("SROS2: {}", secured.describe()),
    }
    let participant = crate::ros::security::participant(
        identity.domain_id,
        identity.localhost_only,
        &identity.security,
    )
    .map_err(|e| anyhow!(e))?;
    Context::from_domain_participant(participant).context("ROS 2 context")
}

/// Runs the node until SIGINT/SIGTERM. `step` is the loaded detector.
pub fn run(
    identity: NodeIdentity,
    params: ParamMap,
    config: NodeConfig,
    step: Box<dyn DetectStep>,
) -> anyhow::Result<()> {
    let step: Box<dyn DetectStep> = match std::env::var("BEVHEIGHT_FAULT_INJECT") {
        Ok(v) if !v.trim().is_empty() => {
            let fault: Fault = v.parse().map_err(|e: String| anyhow!(e))?;
            tracing::warn!("fault injected into the inference path: {fault:?}");
            Box::new(FaultInjected::new(step, fault))
        }
        _ => step,
    };
    let classes = step.class_names();
    let wake = Arc::new(Wake::default());
    let clock = Arc::new(NodeClock::for_sim_time(config.use_sim_time));
    let cameras = build_cameras(&config, &step.geometry_config(), &wake, &clock)?;
    let context = dds_context(&identity)?;

    let shared_inputs = Arc::new(Mutex::new(diagnostics::SharedInputs::new(Arc::clone(
        &clock,
    ))));
    let options = parameters::node_options();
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
    let fqn = identity.fqn();
    let param_services = param_server::Services::create(&mut node, &fqn)?;
    let param_events = param_server::events_publisher(&mut node)?;

    let endpoints =
        endpoints::Endpoints::create(&mut node, &identity, &cameras, &step.stage_names(), &config)?;
    let threshold = config.detection.score_threshold;
    for out in &endpoints.outputs {
        out.publish_label_info(&config.road_frame, &classes, threshold);
    }

    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("bevheight-dds")
        .enable_all()
        .build()
        .context("tokio runtime")?;
    let signals = {
        let _in_runtime = runtime.enter();
        diagnostics::StopSignals::install()?
    };
    let spinner = node.spinner().map_err(|e| anyhow!("spinner: {e:?}"))?;
    runtime.spawn(async move {
        if let Err(e) = spinner.spin().await {
            error!("spinner stopped: {e:?}");
        }
    });
    let node = Arc::new(node);
    let tf = Arc::new(Mutex::new(TfBuffer::new(10_000_000_000, 200_000_000)));
    let road_frame: Arc<str> = Arc::from(config.road_frame.as_str());
    let endpoints::Endpoints {
        inputs,
        outputs,
        diagnostics: diagnostics_publisher,
        rosout,
        tf_static_out,
        image_topics,
    } = endpoints;
    super::rosout::attach(
        rosout,
        super::rosout::logger_name(&identity.namespace, &identity.name),
        Arc::clone(&clock),
    );
    ingest::spawn(
        &runtime,
        inputs,
        &cameras,
        &tf,
        &shared_inputs,
        &road_frame,
        &clock,
    );

    let shutdown = Shutdown::new(cameras.clone(), Arc::clone(&wake));
    let param_server = Arc::new(param_server::ParamServer::new(
        parameters::declared(&params, &config, &cameras),
        parameters::validator(&cameras, Arc::clone(&shared_inputs)),
        param_events,
        fqn.clone(),
        config
            .cameras
            .iter()
            .map(|c| c.name.clone())
            .filter(|n| !n.is_empty())
            .collect(),
        Arc::clone(&clock),
    ));
    runtime.spawn(Arc::clone(&param_server).serve(param_services));
    runtime.spawn(parameters::mirror_poses(
        param_server,
        cameras.clone(),
        shutdown.clone(),
    ));
    if let Some(publisher) = tf_static_out {
        let broadcaster = tf_out::TfBroadcaster {
            publisher,
            cameras: cameras.clone(),
            road_frame: config.road_frame.clone(),
            clock: Arc::clone(&clock),
        };
        runtime.spawn(broadcaster.run(shutdown.clone()));
    }
    let sync = inference::SyncInputs {
        tf: Arc::clone(&tf),
        timeout: Duration::from_secs_f64(config.calibration_sync_timeout_s),
    };
    let inference = inference::spawn(
        cameras.clone(),
        outputs,
        Arc::clone(&node),
        step,
        config.road_frame.clone(),
        sync,
        shutdown.clone(),
    )?;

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
    let diagnostics = diagnostics::DiagnosticsLoop {
        fqn: fqn.clone(),
        publisher: diagnostics_publisher,
        cameras: cameras.iter().cloned().zip(image_topics).collect(),
        shared_inputs,
        image_reliable: config.image_reliability.is_reliable(),
        period: Duration::from_secs_f64(config.diagnostics_period_s),
        clock: Arc::clone(&clock),
        shutdown: shutdown.clone(),
    };
    let ended = runtime.block_on(diagnostics.run_until_signal(&node, signals));

    shutdown.trigger();
    if inference.join().is_err() {
        error!("the inference thread panicked");
    }
    super::rosout::detach();
    // Dropping the node stops its spinner; the runtime must still be running then.
    drop(node);
    runtime.shutdown_timeout(Duration::from_secs(2));
    ended?;
    info!("{fqn}: stopped");
    Ok(())
}
