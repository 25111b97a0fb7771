//! Inference: one thread serves every camera's newest frame with the one loaded model; each
//! frame takes the camera's geometry snapshot current when it starts and keeps it to the end.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use ros2_client::Node;
use tracing::error;

use super::Shutdown;
use super::publish::CameraOutputs;
use crate::live::{Rejection, TfBuffer};
use crate::ros::camera::{Camera, Pending, lock};
use crate::ros::step::DetectStep;

/// What the inference loop needs to pair frames with their calibration.
pub(super) struct SyncInputs {
    /// The shared TF buffer.
    pub tf: Arc<Mutex<TfBuffer>>,
    /// How long a frame waits for the `camera_info` and TF of its stamp.
    pub timeout: Duration,
}

/// A frame taken from its slot, waiting for the calibration of its stamp.
struct Held {
    stamp: i64,
    pending: Pending,
    since: Instant,
}

/// Starts the inference thread: it serves every camera's newest frame until `shutdown`. A panic
/// in it is caught and handed to [`Shutdown::fail`], so the node reports it and exits non-zero.
///
/// # Errors
/// When the thread cannot start.
pub(super) fn spawn(
    cams: Vec<Arc<Camera>>,
    outputs: Vec<CameraOutputs>,
    node: Arc<Node>,
    step: Box<dyn DetectStep>,
    road_frame: String,
    sync: SyncInputs,
    shutdown: Shutdown,
) -> anyhow::Result<std::thread::JoinHandle<()>> {
    std::thread::Builder::new()
        .name("bevheight-inference".into())
        .spawn(move || {
            let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                inference_loop(&cams, &outputs, &node, step, &road_frame, &sync, &shutdown);
            }));
            if let Err(payload) = ran {
                let what = payload
                    .downcast_ref::<&str>()
                    .map(|s| (*s).to_owned())
                    .or_else(|| payload.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "a panic without a message".to_owned());
                let message = format!("the inference thread panicked: {what}");
                error!("{message}");
                shutdown.fail(message);
            }
        })
        .context("start the inference thread")
}

/// Round-robin over the cameras: take the newest frame, pair it with the calibration of its
/// stamp (waiting up to the sync timeout), detect, publish.
fn inference_loop(
    cams: &[Arc<Camera>],
    outputs: &[CameraOutputs],
    node: &Node,
    mut step: Box<dyn DetectStep>,
    road_frame: &str,
    sync: &SyncInputs,
    shutdown: &Shutdown,
) {
    let mut seen = 0;
    let mut next = 0;
    let mut held: Vec<Option<Held>> = cams.iter().map(|_| None).collect();
    while !shutdown.is_set() {
        let mut worked = false;
        let mut waiting = false;
        for k in 0..cams.len() {
            let i = (next + k) % cams.len();
            let (cam, out_pubs) = (&cams[i], &outputs[i]);
            let frame_in = match (cam.slot.try_take(cam.clock.now_ns()), held[i].take()) {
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
                    lock(&cam.diagnostics).record_detector_error(cam.clock.now_ns(), e);
                    continue;
                }
            };
            let latency = out_pubs.publish(node, &cam.clock, road_frame, stamp, &out);
            tracing::debug!(
                "{}: {} boxes, generation {}, {:.1} ms",
                cam.config.label(),
                out.boxes.len(),
                geometry.generation,
                t0.elapsed().as_secs_f64() * 1e3
            );
            cam.record_output(stamp, geometry.generation, latency);
        }
        if !worked {
            let poll = if waiting { 2 } else { 100 };
            seen = shutdown.wake.wait(seen, Duration::from_millis(poll));
        }
    }
}
