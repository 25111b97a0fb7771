//! Diagnostics: the refusal counters of the shared inputs (`/tf`, `/tf_static`, parameter
//! sets), the QoS-mismatch check of reliable image readers, and the `/diagnostics` timer that
//! also waits for SIGINT / SIGTERM.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::Context as _;
use ros2_client::{Node, Publisher};
use tracing::{info, warn};

use super::Shutdown;
use super::endpoints::ImageTopics;
use crate::live::{DiagnosticReport, Level};
use crate::msgs::diagnostic_msgs::DiagnosticArray;
use crate::ros::camera::{Camera, lock};
use crate::ros::clock::NodeClock;
use crate::wire;

/// Refusal counters of the inputs the cameras share (`/tf`, `/tf_static`, parameter sets).
#[derive(Debug)]
pub(super) struct SharedInputs {
    refused: BTreeMap<&'static str, u64>,
    last_refusal_ns: Option<i64>,
    transforms: u64,
    clock: Arc<NodeClock>,
}

impl SharedInputs {
    /// No counts yet; refusals are timed on `clock`.
    pub(super) fn new(clock: Arc<NodeClock>) -> Self {
        Self {
            refused: BTreeMap::new(),
            last_refusal_ns: None,
            transforms: 0,
            clock,
        }
    }

    /// Counts received transforms.
    pub(super) fn count_transforms(&mut self, n: usize) {
        self.transforms += n as u64;
    }

    /// Counts a refused input under its cause.
    pub(super) fn refuse(&mut self, cause: &'static str) {
        *self.refused.entry(cause).or_default() += 1;
        self.last_refusal_ns = Some(self.clock.now_ns());
    }

    /// The status of the shared inputs: WARN for 5 s after a refusal.
    pub(super) fn report(&self, now: i64) -> DiagnosticReport {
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

/// SIGINT and SIGTERM, listened to from before the node announces itself: a signal that comes
/// as soon as "running" is logged is not lost between handler install and listener.
pub(super) struct StopSignals {
    interrupt: tokio::signal::unix::Signal,
    terminate: tokio::signal::unix::Signal,
}

impl StopSignals {
    /// Installs both handlers (inside a tokio runtime).
    ///
    /// # Errors
    /// When a handler cannot be installed.
    pub(super) fn install() -> anyhow::Result<Self> {
        use tokio::signal::unix::{SignalKind, signal};
        Ok(Self {
            interrupt: signal(SignalKind::interrupt()).context("SIGINT handler")?,
            terminate: signal(SignalKind::terminate()).context("SIGTERM handler")?,
        })
    }
}

/// The process's memory, on every status: bytes live on the heap (what the program holds)
/// and the resident size (what the kernel charges), MiB; their gap is allocator slack.
fn process_values() -> Vec<(String, String)> {
    let mib = |b: f64| format!("{:.1}", b / f64::from(1 << 20));
    let mut values = Vec::new();
    if crate::heap::installed() {
        values.push((
            "process.heap_live_mib".to_owned(),
            mib(crate::heap::live_bytes() as f64),
        ));
    }
    let rss_kib = std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmRSS:"))
                .and_then(|v| v.split_whitespace().next()?.parse::<f64>().ok())
        });
    if let Some(kib) = rss_kib {
        values.push(("process.rss_mib".to_owned(), mib(kib * 1024.0)));
    }
    values
}

/// How often freed heap pages are handed back to the kernel.
const TRIM_PERIOD: Duration = Duration::from_secs(10);

/// Hands whole free pages inside the heap back to the kernel (glibc `malloc_trim`).
///
/// The binary keeps freed memory instead of returning it after every frame
/// (`cli::retain_freed_memory`, a measured speed-up of the network), so the free pages of the
/// ingest, rebuild and inference threads' arenas stay resident. Trimming every few seconds
/// returns them at the cost of a few page faults per period (`bench soak`, minute 1: 153.6 →
/// 137.7 MiB resident). Elsewhere a no-op.
fn release_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only releases free memory; it is thread-safe.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// What the `/diagnostics` timer reports on.
pub(super) struct DiagnosticsLoop {
    /// The node's fully qualified name (status names and hardware id).
    pub fqn: String,
    /// Publishes `/diagnostics`.
    pub publisher: Publisher<DiagnosticArray>,
    /// The cameras, with their image topics.
    pub cameras: Vec<(Arc<Camera>, ImageTopics)>,
    /// The shared inputs' counters.
    pub shared_inputs: Arc<Mutex<SharedInputs>>,
    /// Reliable image readers (then publishers they cannot match are flagged).
    pub image_reliable: bool,
    /// The timer period.
    pub period: Duration,
    /// The node's clock (status stamps and windows).
    pub clock: Arc<NodeClock>,
    /// Ends the loop with an error when a part fails for good.
    pub shutdown: Shutdown,
}

impl DiagnosticsLoop {
    /// Publishes `/diagnostics` every period until SIGINT or SIGTERM, or until a part fails
    /// ([`Shutdown::fail`]): then one last status, ERROR with the reason, and the error.
    ///
    /// # Errors
    /// When a part failed.
    pub(super) async fn run_until_signal(
        self,
        node: &Node,
        mut signals: StopSignals,
    ) -> anyhow::Result<()> {
        let fqn = &self.fqn;
        let mut tick = tokio::time::interval(self.period);
        let mut trim = tokio::time::interval(TRIM_PERIOD);
        loop {
            tokio::select! {
                _ = tick.tick() => self.publish(node),
                _ = trim.tick() => release_freed_memory(),
                _ = signals.interrupt.recv() => { info!("{fqn}: SIGINT, shutting down"); break; }
                _ = signals.terminate.recv() => { info!("{fqn}: SIGTERM, shutting down"); break; }
                why = self.shutdown.failure() => {
                    self.publish_failure(&why);
                    // Give the reliable writer a moment to deliver the last status.
                    tokio::time::sleep(Duration::from_millis(500)).await;
                    return Err(anyhow::anyhow!("{why}; exiting so that a supervisor restarts the node"));
                }
            }
        }
        Ok(())
    }

    /// The last status of a failed node: every camera ERROR with the reason.
    fn publish_failure(&self, why: &str) {
        let now = self.clock.now_ns();
        let fqn = &self.fqn;
        let reports: Vec<(String, DiagnosticReport)> = self
            .cameras
            .iter()
            .map(|(cam, _)| {
                let mut r = cam.report(now);
                r.level = Level::Error;
                r.message = why.to_owned();
                (format!("{fqn}: {}", cam.config.label()), r)
            })
            .collect();
        if let Err(e) = self
            .publisher
            .publish(wire::diagnostics_msg(now, fqn, &reports))
        {
            warn!("diagnostics: {e:?}");
        }
    }

    /// One `/diagnostics` message: a status per camera, one for the shared inputs.
    fn publish(&self, node: &Node) {
        let now = self.clock.now_ns();
        let fqn = &self.fqn;
        let mut reports = Vec::new();
        for (cam, topics) in &self.cameras {
            if self.image_reliable {
                check_qos(node, cam, topics);
            }
            check_transport(node, cam, topics);
            reports.push((format!("{fqn}: {}", cam.config.label()), cam.report(now)));
        }
        let shared = lock(&self.shared_inputs).report(now);
        reports.push((format!("{fqn}: tf and parameters"), shared));
        let process = process_values();
        for (_, r) in &mut reports {
            r.values.extend(process.iter().cloned());
        }
        if let Err(e) = self
            .publisher
            .publish(wire::diagnostics_msg(now, fqn, &reports))
        {
            warn!("diagnostics: {e:?}");
        }
    }
}

/// Flags an image topic with publishers that the chosen `image_transport` does not subscribe
/// to, while nothing arrives on the subscribed one (the camera publishes the other stream).
fn check_transport(node: &Node, cam: &Camera, topics: &ImageTopics) {
    let receiving = lock(&cam.diagnostics).input_rate_hz(cam.clock.now_ns()) > 0.0;
    for (topic, subscribed) in topics.each() {
        if subscribed {
            continue;
        }
        let publishers = node.publisher_count(topic);
        let detail = (publishers > 0 && !receiving).then(|| {
            let other = if topic == topics.raw {
                "raw"
            } else {
                "compressed"
            };
            format!(
                "{publishers} publisher(s) on {topic}, which image_transport: {} does not \
                 subscribe; set image_transport: {other}",
                topics.transport.name()
            )
        });
        lock(&cam.diagnostics).set_unsubscribed_publishers(topic, detail);
    }
}

/// Flags a reliable image reader that sees publishers it cannot match (best-effort ones).
fn check_qos(node: &Node, cam: &Camera, topics: &ImageTopics) {
    for (topic, subscribed) in topics.each() {
        if !subscribed {
            continue;
        }
        let discovered = node.publisher_count(topic);
        let detail = (discovered > 0).then(|| {
            format!(
                "{discovered} publisher(s) on {topic}; this reader is RELIABLE and does not match \
                 BEST_EFFORT publishers: set image_reliability: best_effort"
            )
        });
        // Matched publishers deliver frames; only report while nothing arrives.
        let receiving = lock(&cam.diagnostics).input_rate_hz(cam.clock.now_ns()) > 0.0;
        lock(&cam.diagnostics).set_qos_mismatch(topic, detail.filter(|_| !receiving));
    }
}
