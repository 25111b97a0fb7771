//! [`CalibrationStore`]: the validated calibration of one camera, its generation, and the
//! geometry snapshot rebuilt off the caller's path and swapped in atomically.
//!
//! Writers (CameraInfo, TF, parameter and file callbacks) validate, pick the effective
//! calibration by [`Precedence`], bump the generation and post a rebuild request; they never
//! build geometry. One worker thread builds; requests coalesce (a request not yet started is
//! replaced by a newer one, so the newest always wins) and each finished snapshot is published
//! with one atomic store. Readers call [`CalibrationStore::current`]: a lock-free load of an
//! `Arc<Geometry>` that never waits on a rebuild and never sees a half-built snapshot.
//! A node with several cameras holds one store per camera.

use std::collections::BTreeMap;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use arc_swap::ArcSwapOption;
use nalgebra::Isometry3;

use super::camera_info::{CameraInfoFields, intrinsics_differ, intrinsics_from_camera_info};
use super::pose_params::{ParamValue, PoseLimits, SetParametersResult, apply_pose_parameters};
use super::rejection::Rejection;
use super::source::{Precedence, Source};
use crate::calib::{
    self, Calibration, CalibrationFile, CameraPose, Extrinsics, Intrinsics, validate,
};
use crate::geometry::{Geometry, GeometryConfig};

/// Below these differences an extrinsics update is not a change (TF jitter, float noise).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChangeThreshold {
    /// Camera centre displacement, metres (default 1e-6).
    pub translation_m: f64,
    /// Rotation angle between the two orientations, radians (default 1e-6).
    pub rotation_rad: f64,
}

impl Default for ChangeThreshold {
    fn default() -> Self {
        Self {
            translation_m: 1e-6,
            rotation_rad: 1e-6,
        }
    }
}

impl ChangeThreshold {
    /// True when `a` and `b` differ by more than the threshold in position or orientation.
    pub fn is_change(&self, a: &Extrinsics, b: &Extrinsics) -> bool {
        let (ta, tb) = (a.camera_to_road.translation, b.camera_to_road.translation);
        let dt = (ta.vector - tb.vector).norm();
        let dr = a
            .camera_to_road
            .rotation
            .angle_to(&b.camera_to_road.rotation);
        dt > self.translation_m || dr > self.rotation_rad
    }
}

/// How a store is set up.
#[derive(Debug, Clone, PartialEq)]
pub struct StoreConfig {
    /// The model geometry snapshots are built for.
    pub geometry: GeometryConfig,
    /// Which source wins.
    pub precedence: Precedence,
    /// Range limits of the `camera.pose.*` parameters.
    pub pose_limits: PoseLimits,
    /// What counts as an extrinsics change.
    pub threshold: ChangeThreshold,
}

impl StoreConfig {
    /// Default precedence, limits and threshold for a model geometry.
    pub fn new(geometry: GeometryConfig) -> Self {
        Self {
            geometry,
            precedence: Precedence::default(),
            pose_limits: PoseLimits::default(),
            threshold: ChangeThreshold::default(),
        }
    }
}

/// What an accepted update did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Update {
    /// The effective calibration changed: a new generation, rebuilt in the background.
    Applied {
        /// The new generation.
        generation: u64,
    },
    /// The value equals (within the threshold) what this source already gave: nothing to do.
    Unchanged,
    /// Validated and kept for its source, but not in effect: a higher-precedence source wins
    /// (`by`), or the calibration is still incomplete (`by: None`).
    Stored {
        /// The source in effect for this part of the calibration, if any.
        by: Option<Source>,
    },
}

/// A snapshot of the store's state, for diagnostics.
#[derive(Debug, Clone, PartialEq)]
pub struct StoreStatus {
    /// The latest accepted generation (0 = none yet).
    pub generation: u64,
    /// The generation of the snapshot readers get now, if any.
    pub published_generation: Option<u64>,
    /// Source of the effective intrinsics.
    pub intrinsics_source: Option<Source>,
    /// Source of the effective extrinsics.
    pub extrinsics_source: Option<Source>,
    /// What the store still waits for before it can publish a snapshot.
    pub waiting_for: Vec<&'static str>,
    /// The last geometry build error (generation, message), if the last build failed.
    pub last_build_error: Option<(u64, String)>,
    /// Snapshots built so far.
    pub builds: u64,
    /// Rebuild requests replaced by a newer one before they started.
    pub coalesced: u64,
    /// Refused updates by cause.
    pub rejected: BTreeMap<&'static str, u64>,
}

#[derive(Debug, Clone, PartialEq)]
struct Effective {
    calibration: Calibration,
    intrinsics: Source,
    extrinsics: Source,
}

#[derive(Debug, Default)]
struct State {
    generation: u64,
    intrinsics: BTreeMap<Source, Intrinsics>,
    extrinsics: BTreeMap<Source, Extrinsics>,
    pose_params: Option<CameraPose>,
    effective: Option<Effective>,
    rejected: BTreeMap<&'static str, u64>,
}

struct Request {
    generation: u64,
    calibration: Calibration,
}

#[derive(Default)]
struct Queue {
    request: Option<Request>,
    shutdown: bool,
    coalesced: u64,
}

#[derive(Default)]
struct Progress {
    /// Highest generation the worker finished (built or failed).
    settled: u64,
    builds: u64,
    last_error: Option<(u64, String)>,
}

struct Shared {
    snapshot: ArcSwapOption<Geometry>,
    queue: Mutex<Queue>,
    wake: Condvar,
    progress: Mutex<Progress>,
    progressed: Condvar,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// The validated calibration of one camera and its current geometry snapshot.
pub struct CalibrationStore {
    config: StoreConfig,
    state: Mutex<State>,
    shared: Arc<Shared>,
    worker: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for CalibrationStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CalibrationStore")
            .field("status", &self.status())
            .finish()
    }
}

impl CalibrationStore {
    /// A store with no calibration yet and its rebuild worker thread.
    pub fn new(config: StoreConfig) -> std::io::Result<Self> {
        let shared = Arc::new(Shared {
            snapshot: ArcSwapOption::empty(),
            queue: Mutex::new(Queue::default()),
            wake: Condvar::new(),
            progress: Mutex::new(Progress::default()),
            progressed: Condvar::new(),
        });
        let worker = {
            let shared = Arc::clone(&shared);
            let geometry = config.geometry.clone();
            std::thread::Builder::new()
                .name("geometry-rebuild".into())
                .spawn(move || rebuild_worker(&shared, &geometry))?
        };
        Ok(Self {
            config,
            state: Mutex::new(State::default()),
            shared,
            worker: Some(worker),
        })
    }

    /// The configuration the store was made with.
    pub fn config(&self) -> &StoreConfig {
        &self.config
    }

    /// The current geometry snapshot (`None` until the first one is built). Lock-free: never
    /// waits on a rebuild; the snapshot is immutable and stays valid as long as it is held.
    pub fn current(&self) -> Option<Arc<Geometry>> {
        self.shared.snapshot.load_full()
    }

    /// The latest accepted generation (0 before the first complete calibration).
    pub fn generation(&self) -> u64 {
        lock(&self.state).generation
    }

    /// The effective calibration with the sources of its intrinsics and extrinsics.
    pub fn calibration(&self) -> Option<(Calibration, Source, Source)> {
        lock(&self.state)
            .effective
            .as_ref()
            .map(|e| (e.calibration.clone(), e.intrinsics, e.extrinsics))
    }

    /// The pose the `camera.pose.*` parameters hold, if they were ever set.
    pub fn pose_parameters(&self) -> Option<CameraPose> {
        lock(&self.state).pose_params
    }

    /// Waits until the worker has finished (built, or failed to build) `generation` or a newer
    /// one; false on timeout. For tests and orderly start-up, never for the frame path.
    pub fn wait_for_generation(&self, generation: u64, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        let mut progress = lock(&self.shared.progress);
        while progress.settled < generation {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            progress = self
                .shared
                .progressed
                .wait_timeout(progress, left)
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
        true
    }

    /// Intrinsics from a CameraInfo message ([`Source::CameraInfo`]). CameraInfo arrives with
    /// every frame: an unchanged K/D/size is [`Update::Unchanged`] and costs no rebuild.
    pub fn set_camera_info(&self, info: &CameraInfoFields<'_>) -> Result<Update, Rejection> {
        let mut state = lock(&self.state);
        let intrinsics = intrinsics_from_camera_info(info).map_err(|r| count(&mut state, r))?;
        self.put_intrinsics(&mut state, Source::CameraInfo, intrinsics)
    }

    /// Intrinsics from any intrinsics source, validated.
    pub fn set_intrinsics(
        &self,
        source: Source,
        intrinsics: Intrinsics,
    ) -> Result<Update, Rejection> {
        let mut state = lock(&self.state);
        check_intrinsics(source, &intrinsics).map_err(|r| count(&mut state, r))?;
        self.put_intrinsics(&mut state, source, intrinsics)
    }

    /// Extrinsics from any extrinsics source, validated (finite, camera above the reference
    /// plane; for [`Source::Parameters`] also the pose limits).
    pub fn set_extrinsics(
        &self,
        source: Source,
        extrinsics: Extrinsics,
    ) -> Result<Update, Rejection> {
        let mut state = lock(&self.state);
        self.check_extrinsics(source, &extrinsics)
            .map_err(|r| count(&mut state, r))?;
        if source == Source::Parameters {
            state.pose_params = Some(extrinsics.pose());
        }
        self.put_extrinsics(&mut state, source, extrinsics)
    }

    /// Extrinsics from a TF lookup `road_frame ← camera_optical_frame` ([`Source::Tf`]); the
    /// lookup's transform maps optical coordinates to road coordinates, i.e. `camera_to_road`.
    pub fn set_tf(&self, road_from_optical: Isometry3<f64>) -> Result<Update, Rejection> {
        self.set_extrinsics(
            Source::Tf,
            Extrinsics {
                camera_to_road: road_from_optical,
            },
        )
    }

    /// A calibration file: its intrinsics and, where it has them, extrinsics, in one update.
    pub fn set_file(&self, file: &CalibrationFile) -> Result<Update, Rejection> {
        let mut state = lock(&self.state);
        check_intrinsics(Source::File, &file.intrinsics).map_err(|r| count(&mut state, r))?;
        if let Some(e) = &file.extrinsics {
            self.check_extrinsics(Source::File, e)
                .map_err(|r| count(&mut state, r))?;
        }
        let before = state.effective.clone();
        let mut changed = state
            .intrinsics
            .get(&Source::File)
            .is_none_or(|old| intrinsics_differ(old, &file.intrinsics));
        state
            .intrinsics
            .insert(Source::File, file.intrinsics.clone());
        if let Some(e) = file.extrinsics {
            changed |= state
                .extrinsics
                .get(&Source::File)
                .is_none_or(|old| self.config.threshold.is_change(old, &e));
            state.extrinsics.insert(Source::File, e);
        }
        if !changed {
            return Ok(Update::Unchanged);
        }
        Ok(self.commit(&mut state, before, false))
    }

    /// Loads a calibration file (`calib::load`) and applies it as [`Source::File`].
    pub fn load_file(&self, path: &Path) -> Result<Update, Rejection> {
        match calib::load(path) {
            Ok(file) => self.set_file(&file),
            Err(e) => Err(count(
                &mut lock(&self.state),
                Rejection::new("calibration_file", e.to_string()),
            )),
        }
    }

    /// Forgets what one extrinsics source gave, so the next source in precedence takes over
    /// (e.g. to hand the pose back from the parameters to TF). Refused when no other source
    /// has extrinsics.
    pub fn clear_extrinsics(&self, source: Source) -> Result<Update, Rejection> {
        let mut state = lock(&self.state);
        if !state.extrinsics.contains_key(&source) {
            return Ok(Update::Unchanged);
        }
        let others = state
            .extrinsics
            .keys()
            .any(|s| *s != source && self.config.precedence.extrinsics_rank(*s).is_some());
        if !others {
            return Err(count(
                &mut state,
                Rejection::new(
                    "clear_last_extrinsics",
                    format!(
                        "cannot clear the {} extrinsics: no other source has a camera pose",
                        source.name()
                    ),
                ),
            ));
        }
        let before = state.effective.clone();
        state.extrinsics.remove(&source);
        if source == Source::Parameters {
            state.pose_params = None;
        }
        Ok(self.commit(&mut state, before, false))
    }

    /// Applies the `camera.pose.*` entries of a parameter set, all or none, as
    /// [`Source::Parameters`]; other names are ignored. A partial set starts from the pose the
    /// parameters hold, else from the effective extrinsics, else it must give all six.
    pub fn set_pose_parameters(&self, set: &[(&str, ParamValue)]) -> SetParametersResult {
        let mut state = lock(&self.state);
        let base = state.pose_params.or_else(|| {
            state
                .effective
                .as_ref()
                .map(|e| e.calibration.extrinsics.pose())
        });
        let pose = match apply_pose_parameters(base.as_ref(), set, &self.config.pose_limits) {
            Ok(Some(pose)) => pose,
            Ok(None) => return SetParametersResult::ok(),
            Err(reason) => {
                count(
                    &mut state,
                    Rejection::new("pose_parameters_invalid", reason.clone()),
                );
                return SetParametersResult::refused(reason);
            }
        };
        let extrinsics = Extrinsics::from_pose(&pose);
        if let Err(r) = self.check_extrinsics(Source::Parameters, &extrinsics) {
            let reason = r.reason.clone();
            count(&mut state, r);
            return SetParametersResult::refused(reason);
        }
        state.pose_params = Some(pose);
        match self.put_extrinsics(&mut state, Source::Parameters, extrinsics) {
            Ok(_) => SetParametersResult::ok(),
            Err(r) => SetParametersResult::refused(r.reason),
        }
    }

    /// The store's state for diagnostics.
    pub fn status(&self) -> StoreStatus {
        let state = lock(&self.state);
        let progress = lock(&self.shared.progress);
        let coalesced = lock(&self.shared.queue).coalesced;
        let published_generation = self.shared.snapshot.load().as_ref().map(|g| g.generation);
        let mut waiting_for = Vec::new();
        if !self.has_ranked(&state.intrinsics, Precedence::intrinsics_rank) {
            waiting_for.push("intrinsics (camera_info or a calibration file)");
        }
        if !self.has_ranked(&state.extrinsics, Precedence::extrinsics_rank) {
            waiting_for.push("extrinsics (tf road ← camera optical, camera.pose.* or a file)");
        }
        if waiting_for.is_empty() && published_generation.is_none() {
            waiting_for.push("the first geometry build");
        }
        StoreStatus {
            generation: state.generation,
            published_generation,
            intrinsics_source: state.effective.as_ref().map(|e| e.intrinsics),
            extrinsics_source: state.effective.as_ref().map(|e| e.extrinsics),
            waiting_for,
            last_build_error: progress.last_error.clone(),
            builds: progress.builds,
            coalesced,
            rejected: state.rejected.clone(),
        }
    }

    fn has_ranked<V>(
        &self,
        map: &BTreeMap<Source, V>,
        rank: fn(&Precedence, Source) -> Option<usize>,
    ) -> bool {
        map.keys()
            .any(|s| rank(&self.config.precedence, *s).is_some())
    }

    fn check_extrinsics(&self, source: Source, e: &Extrinsics) -> Result<(), Rejection> {
        if !source.gives_extrinsics() {
            return Err(Rejection::new(
                "wrong_source",
                format!("{} cannot give extrinsics", source.name()),
            ));
        }
        let t = e.camera_centre();
        let q = e.camera_to_road.rotation.coords;
        if t.iter().chain(q.iter()).any(|v| !v.is_finite()) {
            return Err(Rejection::new(
                "extrinsics_not_finite",
                format!(
                    "{} extrinsics are not finite (translation {t:?}, rotation {q:?})",
                    source.name()
                ),
            ));
        }
        validate::camera_height(Path::new(source.name()), "camera_to_road", &t)
            .map_err(|e| Rejection::new("extrinsics_below_plane", e.to_string()))?;
        if source == Source::Parameters {
            let problems = self.config.pose_limits.check(&e.pose());
            if !problems.is_empty() {
                return Err(Rejection::new("pose_out_of_range", problems.join("; ")));
            }
        }
        Ok(())
    }

    fn put_intrinsics(
        &self,
        state: &mut State,
        source: Source,
        intrinsics: Intrinsics,
    ) -> Result<Update, Rejection> {
        if state
            .intrinsics
            .get(&source)
            .is_some_and(|old| !intrinsics_differ(old, &intrinsics))
        {
            return Ok(Update::Unchanged);
        }
        let before = state.effective.clone();
        state.intrinsics.insert(source, intrinsics);
        Ok(self.commit(state, before, true))
    }

    fn put_extrinsics(
        &self,
        state: &mut State,
        source: Source,
        extrinsics: Extrinsics,
    ) -> Result<Update, Rejection> {
        if state
            .extrinsics
            .get(&source)
            .is_some_and(|old| !self.config.threshold.is_change(old, &extrinsics))
        {
            return Ok(Update::Unchanged);
        }
        let before = state.effective.clone();
        state.extrinsics.insert(source, extrinsics);
        Ok(self.commit(state, before, false))
    }

    /// Re-selects the effective calibration; on a change bumps the generation and posts the
    /// rebuild. Runs under the state lock, so requests are posted in generation order.
    fn commit(&self, state: &mut State, before: Option<Effective>, intrinsics: bool) -> Update {
        let prec = &self.config.precedence;
        let pick = |ranked: &[Source], present: &dyn Fn(Source) -> bool| {
            ranked.iter().copied().find(|s| present(*s))
        };
        let isrc = pick(&prec.intrinsics, &|s| state.intrinsics.contains_key(&s));
        let esrc = pick(&prec.extrinsics, &|s| state.extrinsics.contains_key(&s));
        let after = match (isrc, esrc) {
            (Some(i), Some(e)) => match (state.intrinsics.get(&i), state.extrinsics.get(&e)) {
                (Some(intr), Some(extr)) => Some(Effective {
                    calibration: Calibration {
                        intrinsics: intr.clone(),
                        extrinsics: *extr,
                    },
                    intrinsics: i,
                    extrinsics: e,
                }),
                _ => None,
            },
            _ => None,
        };
        if after.is_none() {
            return Update::Stored { by: None };
        }
        if after == before {
            return Update::Stored {
                by: if intrinsics { isrc } else { esrc },
            };
        }
        state.effective = after;
        state.generation += 1;
        if let Some(eff) = &state.effective {
            self.post(Request {
                generation: state.generation,
                calibration: eff.calibration.clone(),
            });
        }
        Update::Applied {
            generation: state.generation,
        }
    }

    fn post(&self, request: Request) {
        let mut queue = lock(&self.shared.queue);
        match &queue.request {
            Some(old) if old.generation >= request.generation => return,
            Some(_) => queue.coalesced += 1,
            None => {}
        }
        queue.request = Some(request);
        self.shared.wake.notify_one();
    }
}

impl Drop for CalibrationStore {
    fn drop(&mut self) {
        lock(&self.shared.queue).shutdown = true;
        self.shared.wake.notify_all();
        if let Some(worker) = self.worker.take() {
            // A panicking worker has already recorded nothing more to do; ignore its result.
            let _ = worker.join();
        }
    }
}

fn count(state: &mut State, r: Rejection) -> Rejection {
    *state.rejected.entry(r.cause).or_default() += 1;
    r
}

fn check_intrinsics(source: Source, intr: &Intrinsics) -> Result<(), Rejection> {
    if !source.gives_intrinsics() {
        return Err(Rejection::new(
            "wrong_source",
            format!("{} cannot give intrinsics", source.name()),
        ));
    }
    validate::intrinsics(Path::new(source.name()), intr)
        .map_err(|e| Rejection::new("intrinsics_invalid", e.to_string()))
}

fn rebuild_worker(shared: &Shared, config: &GeometryConfig) {
    loop {
        let request = {
            let mut queue = lock(&shared.queue);
            loop {
                if queue.shutdown {
                    return;
                }
                if let Some(r) = queue.request.take() {
                    break r;
                }
                queue = shared
                    .wake
                    .wait(queue)
                    .unwrap_or_else(PoisonError::into_inner);
            }
        };
        let built = catch_unwind(AssertUnwindSafe(|| {
            Geometry::build(&request.calibration, config, request.generation)
        }));
        let mut progress = lock(&shared.progress);
        match built {
            Ok(Ok(geometry)) => {
                let newer = shared
                    .snapshot
                    .load()
                    .as_ref()
                    .is_none_or(|g| g.generation < geometry.generation);
                if newer {
                    shared.snapshot.store(Some(Arc::new(geometry)));
                }
                progress.builds += 1;
                progress.last_error = None;
            }
            Ok(Err(e)) => progress.last_error = Some((request.generation, e.to_string())),
            Err(_) => {
                progress.last_error =
                    Some((request.generation, "geometry build panicked".to_owned()))
            }
        }
        progress.settled = progress.settled.max(request.generation);
        shared.progressed.notify_all();
    }
}
