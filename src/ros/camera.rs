//! One camera of the node: its calibration store, newest-wins slot, diagnostics and the
//! handlers its subscriptions call. Handlers run on the DDS executor threads: they check the
//! header, update TF extrinsics and put the message, still encoded, in the slot. The inference
//! thread decodes only the frame it takes, so a frame replaced by a newer one costs no decode
//! (1080p JPEG decoding is tens of milliseconds) and no decode backlog can form.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use tracing::{debug, info};

use super::clock::NodeClock;
use super::config::CameraConfig;
use super::info_history::InfoHistory;
use crate::frame::Frame;
use crate::geometry::Geometry;
use crate::live::{
    CalibrationStore, DiagnosticReport, Diagnostics, LatestSlot, Rejection, TfBuffer, Update,
};
use crate::msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use crate::msgs::std_msgs::Header;
use crate::wire::{self, image::ImageMessageError};

/// How many `(stamp, generation)` pairs of recent outputs diagnostics reports.
pub const RECENT_OUTPUTS: usize = 64;

pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Wakes the inference thread when any camera's slot gets a frame.
#[derive(Debug, Default)]
pub struct Wake {
    count: Mutex<u64>,
    cond: std::sync::Condvar,
}

impl Wake {
    /// Signals that a frame is waiting.
    pub fn notify(&self) {
        *lock(&self.count) += 1;
        self.cond.notify_one();
    }

    /// Waits until notified after `seen` or `timeout`; returns the new count.
    pub fn wait(&self, seen: u64, timeout: std::time::Duration) -> u64 {
        let guard = lock(&self.count);
        let (guard, _) = self
            .cond
            .wait_timeout_while(guard, timeout, |c| *c == seen)
            .unwrap_or_else(PoisonError::into_inner);
        *guard
    }
}

/// An image message waiting in the slot, not decoded yet.
#[derive(Debug)]
pub enum Pending {
    /// A `sensor_msgs/Image`.
    Raw(Image),
    /// A `sensor_msgs/CompressedImage`.
    Compressed(CompressedImage),
}

impl Pending {
    /// Decodes it into a frame; defects are refused with their cause.
    pub fn decode(&self) -> Result<Frame, Rejection> {
        match self {
            Self::Raw(m) => wire::image_to_frame(m).map_err(|e| rejection("image", &e)),
            Self::Compressed(m) => {
                wire::compressed_to_frame(m).map_err(|e| rejection("image/compressed", &e))
            }
        }
    }
}

/// An image message's defect as a refusal counted under its cause.
fn rejection(topic: &str, e: &ImageMessageError) -> Rejection {
    Rejection::new(e.cause(), format!("{topic}: {e}"))
}

/// Runtime state of one camera.
pub struct Camera {
    /// Its configuration.
    pub config: CameraConfig,
    /// Its calibration.
    pub store: Arc<CalibrationStore>,
    /// Newest frame waiting for inference.
    pub slot: LatestSlot<Pending>,
    /// Its health counters.
    pub diagnostics: Mutex<Diagnostics>,
    /// `(stamp_ns, generation)` of recent outputs, newest last.
    pub recent: Mutex<VecDeque<(i64, u64)>>,
    /// The optical frame used for TF: configured, else learned from the first image.
    pub camera_frame: Mutex<Option<String>>,
    /// Recent ingest latencies (header stamp → message in the node), nanoseconds.
    ingest: Mutex<VecDeque<i64>>,
    /// Recent `camera_info` by stamp, for pairing frames with their intrinsics.
    infos: Mutex<InfoHistory>,
    wake: Arc<Wake>,
    /// The node's clock (wall, or `/clock` with `use_sim_time`).
    pub clock: Arc<NodeClock>,
}

/// What a frame still waits for before it can run with the calibration of its stamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Missing {
    /// The `camera_info` of its stamp (the camera's intrinsics follow its images).
    CameraInfo,
    /// TF up to its stamp on the `road_frame ← camera` chain.
    Tf,
    /// A complete calibration at all.
    Calibration,
    /// The store's geometry rebuild for the frame's calibration.
    Rebuild,
}

impl Missing {
    /// The diagnostics key.
    pub fn name(self) -> &'static str {
        match self {
            Self::CameraInfo => "camera_info",
            Self::Tf => "tf",
            Self::Calibration => "calibration",
            Self::Rebuild => "rebuild",
        }
    }
}

impl Camera {
    /// A camera with its store, an empty slot (frames older than `max_age_ns` when taken are
    /// dropped as stale), fresh diagnostics and the node's clock.
    pub fn new(
        config: CameraConfig,
        store: Arc<CalibrationStore>,
        max_age_ns: Option<i64>,
        wake: Arc<Wake>,
        clock: Arc<NodeClock>,
    ) -> Self {
        let camera_frame = Mutex::new(config.camera_frame.clone());
        Self {
            config,
            store,
            slot: LatestSlot::new(max_age_ns),
            diagnostics: Mutex::new(Diagnostics::new(5_000_000_000, 200)),
            recent: Mutex::new(VecDeque::new()),
            camera_frame,
            ingest: Mutex::new(VecDeque::new()),
            infos: Mutex::new(InfoHistory::default()),
            wake,
            clock,
        }
    }

    /// Counts a refused input (and logs it at debug level: refusals can come at frame rate).
    pub fn refuse(&self, r: &Rejection) {
        debug!("{}: refused input: {}", self.config.label(), r.reason);
        lock(&self.diagnostics).record_malformed(r.cause, self.clock.now_ns());
    }

    /// `image` callback.
    pub fn on_image(&self, msg: Image, tf: &Mutex<TfBuffer>, road_frame: &str) {
        let header = msg.header.clone();
        self.offer(&header, "image", Pending::Raw(msg), tf, road_frame);
    }

    /// `image/compressed` callback.
    pub fn on_compressed(&self, msg: CompressedImage, tf: &Mutex<TfBuffer>, road_frame: &str) {
        let header = msg.header.clone();
        self.offer(
            &header,
            "image/compressed",
            Pending::Compressed(msg),
            tf,
            road_frame,
        );
    }

    /// `camera_info` callback: kept by stamp; into the store now unless its stamps follow the
    /// images' (then [`Self::calibration_for`] applies the one of each frame's stamp).
    pub fn on_camera_info(&self, msg: &CameraInfo) {
        let follows = match wire::time_to_ns(&msg.header.stamp) {
            Ok(stamp) => lock(&self.infos).on_info(stamp, msg.clone()),
            Err(_) => false,
        };
        if !follows {
            self.apply_camera_info(msg);
        }
        self.wake.notify();
    }

    fn apply_camera_info(&self, msg: &CameraInfo) {
        match self.store.set_camera_info(&wire::camera_info_fields(msg)) {
            Ok(Update::Applied { generation }) => {
                info!(
                    "{}: camera_info → calibration generation {generation}",
                    self.config.label()
                );
            }
            Ok(_) => {}
            Err(r) => self.refuse(&r),
        }
    }

    /// Puts the calibration of a frame of stamp `stamp_ns` into the store (the `camera_info`
    /// of its stamp when they follow the images, TF at its stamp) and returns the geometry, or
    /// what has not arrived yet. The TF lock is held while the store is updated and its
    /// effective calibration read; a TF message that moves the store afterwards is caught by
    /// comparing the snapshot's calibration with the one read.
    ///
    /// # Errors
    /// [`Missing`]: the caller waits a little, then runs with the store as it is.
    pub fn calibration_for(
        &self,
        stamp_ns: i64,
        tf: &Mutex<TfBuffer>,
        road_frame: &str,
    ) -> Result<Arc<Geometry>, Missing> {
        let tf = lock(tf);
        let (info, info_reached) = {
            let infos = lock(&self.infos);
            (infos.for_frame(stamp_ns).cloned(), infos.reaches(stamp_ns))
        };
        if let Some(info) = &info {
            self.apply_camera_info(info);
        }
        let camera = lock(&self.camera_frame).clone();
        let tf_reached = camera.is_none_or(|camera| {
            match tf.latest_time(road_frame, &camera, stamp_ns) {
                Ok(Some(latest)) => latest >= stamp_ns,
                Ok(None) => true,
                // Not in TF (yet): extrinsics may come from parameters or a file.
                Err(_) => true,
            }
        });
        self.update_from_tf(&tf, road_frame, stamp_ns);
        let wanted = self.store.calibration();
        drop(tf);
        if !info_reached {
            return Err(Missing::CameraInfo);
        }
        if !tf_reached {
            return Err(Missing::Tf);
        }
        let Some((wanted, _, _)) = wanted else {
            return Err(Missing::Calibration);
        };
        // The store rebuilds off this thread: wait for the snapshot of this calibration.
        match self.store.current() {
            Some(geometry) if geometry.calibration == wanted => Ok(geometry),
            _ => Err(Missing::Rebuild),
        }
    }

    /// Looks up `road_frame ← camera frame` at `stamp_ns` (0 = latest) and offers it to the
    /// store. Silent while TF does not know the frames yet (the store reports what it waits
    /// for); refusals are counted.
    pub fn update_from_tf(&self, tf: &TfBuffer, road_frame: &str, stamp_ns: i64) {
        let Some(camera) = lock(&self.camera_frame).clone() else {
            return;
        };
        if !(tf.has_frame(road_frame) && tf.has_frame(&camera)) {
            return;
        }
        match tf.lookup(road_frame, &camera, stamp_ns) {
            Ok(iso) => match self.store.set_tf(iso) {
                Ok(Update::Applied { generation }) => info!(
                    "{}: tf {road_frame} ← {camera} → calibration generation {generation}",
                    self.config.label()
                ),
                Ok(_) => {}
                Err(r) => self.refuse(&r),
            },
            Err(e) => debug!("{}: tf lookup: {e}", self.config.label()),
        }
    }

    fn offer(
        &self,
        header: &Header,
        topic: &str,
        pending: Pending,
        tf: &Mutex<TfBuffer>,
        road_frame: &str,
    ) {
        let now = self.clock.now_ns();
        lock(&self.diagnostics).record_input(now);
        let Ok(stamp) = wire::time_to_ns(&header.stamp) else {
            self.refuse(&Rejection::new(
                "bad_stamp",
                format!(
                    "{topic}: header.stamp.nanosec {} must be < 1e9",
                    header.stamp.nanosec
                ),
            ));
            return;
        };
        {
            let mut known = lock(&self.camera_frame);
            if known.is_none() && !header.frame_id.is_empty() {
                info!(
                    "{}: camera frame {:?} (from the image header)",
                    self.config.label(),
                    header.frame_id
                );
                *known = Some(header.frame_id.clone());
            }
        }
        self.update_from_tf(&lock(tf), road_frame, stamp);
        lock(&self.infos).on_image(stamp);
        if self.clock.has_time() {
            let mut ingest = lock(&self.ingest);
            ingest.push_back(now - stamp);
            while ingest.len() > 200 {
                ingest.pop_front();
            }
        }
        // A superseded or out-of-order frame is counted by the slot itself.
        let _ = self.slot.put(stamp, pending);
        self.wake.notify();
    }

    /// Records one published output (its latency `None` while a simulated clock has no time).
    pub fn record_output(&self, stamp_ns: i64, generation: u64, latency_ns: Option<i64>) {
        lock(&self.diagnostics).record_output(self.clock.now_ns(), latency_ns);
        let mut recent = lock(&self.recent);
        recent.push_back((stamp_ns, generation));
        while recent.len() > RECENT_OUTPUTS {
            recent.pop_front();
        }
    }

    /// The diagnostics report now, with slot drops, calibration state and recent outputs.
    pub fn report(&self, now_ns: i64) -> DiagnosticReport {
        let mut d = lock(&self.diagnostics);
        for (cause, n) in self.slot.drops().pairs() {
            if n > 0 {
                d.set_drops(cause, n);
            }
        }
        d.set_calibration(self.store.status());
        d.set_clock(self.clock.name(), self.clock.has_time());
        let mut report = d.report(now_ns);
        drop(d);
        let mut ingest: Vec<i64> = lock(&self.ingest).iter().copied().collect();
        ingest.sort_unstable();
        for (key, q) in [
            ("ingest_latency_p50_ms", 0.5),
            ("ingest_latency_p95_ms", 0.95),
        ] {
            let v = if ingest.is_empty() {
                "n/a".to_owned()
            } else {
                let i = ((ingest.len() - 1) as f64 * q).round() as usize;
                format!("{:.1}", ingest[i] as f64 / 1e6)
            };
            report.values.push((key.into(), v));
        }
        let recent = lock(&self.recent);
        let pairs: Vec<String> = recent.iter().map(|(s, g)| format!("{s}:{g}")).collect();
        report
            .values
            .push(("recent_outputs".into(), pairs.join(",")));
        if let Some((s, g)) = recent.back() {
            report
                .values
                .push(("last_output_stamp_ns".into(), s.to_string()));
            report
                .values
                .push(("last_output_generation".into(), g.to_string()));
        }
        report
    }
}
