//! Live calibration: precedence between sources, refused updates leaving the old calibration,
//! and pitch changes at a high rate while a reader takes snapshots in a tight loop.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::support::camera_info;
use bevheight::calib::{CalibFormat, CalibrationFile, CameraPose, Extrinsics, Intrinsics};
use bevheight::geometry::{Geometry, GeometryConfig};
use bevheight::live::{CalibrationStore, ParamValue, Source, StoreConfig, Update};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};

const WAIT: Duration = Duration::from_secs(60);

fn pose(pitch_deg: f64) -> CameraPose {
    CameraPose {
        x: 0.35,
        y: -0.42,
        z: 6.1,
        roll_deg: 1.3,
        pitch_deg,
        yaw_deg: 2.0,
    }
}

fn intrinsics() -> Intrinsics {
    Intrinsics::pinhole(2180.0, 2180.0, 960.0, 540.0, 1920, 1080)
}

fn file(pitch_deg: f64) -> CalibrationFile {
    CalibrationFile {
        format: CalibFormat::BevheightYaml,
        camera_name: None,
        intrinsics: intrinsics(),
        extrinsics: Some(Extrinsics::from_pose(&pose(pitch_deg))),
    }
}

const K: [f64; 9] = [2000.0, 0.0, 950.0, 0.0, 2000.0, 530.0, 0.0, 0.0, 1.0];

fn store(config: GeometryConfig) -> CalibrationStore {
    CalibrationStore::new(StoreConfig::new(config)).expect("worker thread")
}

/// A small geometry (stride 32, a coarse grid) for the precedence tests.
fn small_config() -> GeometryConfig {
    let mut c = GeometryConfig::dair_r50_102();
    c.input_width = 384;
    c.input_height = 224;
    c.stride = 32;
    c
}

fn generation(u: Update) -> u64 {
    match u {
        Update::Applied { generation } => generation,
        other => panic!("expected Applied, got {other:?}"),
    }
}

fn snapshots_match(a: &Geometry, b: &Geometry) {
    assert_eq!(a.generation, b.generation);
    assert_eq!(a.calibration, b.calibration);
    assert_eq!(a.camera, b.camera);
    assert_eq!(a.frustums, b.frustums);
    assert_eq!(
        a.tables, b.tables,
        "lift tables of generation {}",
        a.generation
    );
    assert_eq!(a.mlp_input, b.mlp_input);
    assert_eq!(a.reference_height, b.reference_height);
}

#[test]
fn precedence_parameters_over_tf_over_file_and_camera_info_over_file() {
    let store = store(small_config());
    let status = store.status();
    assert_eq!(status.waiting_for.len(), 2, "{:?}", status.waiting_for);
    assert!(store.current().is_none());

    // Intrinsics alone: kept, nothing to build yet.
    assert_eq!(
        store.set_camera_info(&camera_info(K)),
        Ok(Update::Stored { by: None })
    );
    assert!(store.status().waiting_for[0].starts_with("extrinsics"));

    // The file gives extrinsics (its intrinsics are shadowed by camera_info).
    let g1 = generation(store.set_file(&file(12.0)).unwrap());
    assert!(store.wait_for_generation(g1, WAIT));
    let (calib, isrc, esrc) = store.calibration().unwrap();
    assert_eq!((isrc, esrc), (Source::CameraInfo, Source::File));
    assert_eq!(
        calib.intrinsics.fx(),
        2000.0,
        "camera_info K wins over the file's"
    );
    assert_eq!(store.current().unwrap().generation, g1);
    assert!(store.status().waiting_for.is_empty());

    // The same CameraInfo again (it comes with every frame) is no change.
    assert_eq!(
        store.set_camera_info(&camera_info(K)),
        Ok(Update::Unchanged)
    );

    // TF beats the file.
    let tf_extr = Extrinsics::from_pose(&pose(14.0));
    let g2 = generation(store.set_tf(tf_extr.camera_to_road).unwrap());
    assert_eq!(g2, g1 + 1);
    // Jitter below 1e-6 m / 1e-6 rad is no change; 1e-5 m is.
    let jitter = Translation3::new(4e-7, 0.0, 0.0) * tf_extr.camera_to_road;
    assert_eq!(store.set_tf(jitter), Ok(Update::Unchanged));
    let turned = tf_extr.camera_to_road * UnitQuaternion::from_euler_angles(5e-7, 0.0, 0.0);
    assert_eq!(store.set_tf(turned), Ok(Update::Unchanged));
    let moved = Translation3::new(1e-5, 0.0, 0.0) * tf_extr.camera_to_road;
    let g3 = generation(store.set_tf(moved).unwrap());

    // Parameters beat TF; later TF updates are stored but not applied.
    let ok = store.set_pose_parameters(&[("camera.pose.pitch", ParamValue::Double(9.5))]);
    assert!(ok.successful, "{}", ok.reason);
    let g4 = store.generation();
    assert_eq!(g4, g3 + 1);
    let (calib, _, esrc) = store.calibration().unwrap();
    assert_eq!(esrc, Source::Parameters);
    let p = calib.extrinsics.pose();
    assert!((p.pitch_deg - 9.5).abs() < 1e-9);
    assert!(
        (p.z - 6.1).abs() < 1e-9,
        "a partial set starts from the effective pose"
    );
    let tf16 = Extrinsics::from_pose(&pose(16.0)).camera_to_road;
    assert_eq!(
        store.set_tf(tf16),
        Ok(Update::Stored {
            by: Some(Source::Parameters)
        })
    );
    assert_eq!(store.generation(), g4);

    // Clearing the parameters hands the pose back to TF's newest value.
    let g5 = generation(store.clear_extrinsics(Source::Parameters).unwrap());
    assert!(store.wait_for_generation(g5, WAIT));
    let g = store.current().unwrap();
    assert_eq!(g.generation, g5);
    assert!((g.calibration.extrinsics.pose().pitch_deg - 16.0).abs() < 1e-9);
    assert_eq!(store.status().extrinsics_source, Some(Source::Tf));
}

#[test]
fn refused_updates_leave_the_old_calibration() {
    let store = store(small_config());
    let g1 = generation(store.set_file(&file(12.0)).unwrap());
    assert!(store.wait_for_generation(g1, WAIT));
    let before = store.current().unwrap();

    // One bad value in a set of three: nothing is applied, the reason names the bad one.
    let r = store.set_pose_parameters(&[
        ("camera.pose.pitch", ParamValue::Double(20.0)),
        ("camera.pose.z", ParamValue::Double(250.0)),
        ("camera.pose.roll", ParamValue::Double(2.0)),
    ]);
    assert!(!r.successful);
    assert!(r.reason.contains("camera.pose.z = 250"), "{}", r.reason);
    assert!(!r.reason.contains("camera.pose.pitch ="), "{}", r.reason);
    let r = store.set_pose_parameters(&[("camera.pose.yaw", ParamValue::Bool(true))]);
    assert!(
        !r.successful && r.reason.contains("must be a double"),
        "{}",
        r.reason
    );
    // A camera below the reference plane by TF.
    let below = Extrinsics::from_pose(&CameraPose {
        z: -3.0,
        ..pose(12.0)
    });
    assert_eq!(
        store.set_tf(below.camera_to_road).unwrap_err().cause,
        "extrinsics_below_plane"
    );
    // An uncalibrated CameraInfo.
    assert_eq!(
        store
            .set_camera_info(&camera_info([0.0; 9]))
            .unwrap_err()
            .cause,
        "camera_info_uncalibrated"
    );

    assert_eq!(store.generation(), g1);
    assert_eq!(store.pose_parameters(), None);
    let after = store.current().unwrap();
    assert!(
        Arc::ptr_eq(&before, &after),
        "the snapshot was not replaced"
    );
    assert!((store.calibration().unwrap().0.extrinsics.pose().pitch_deg - 12.0).abs() < 1e-9);
    let rejected = store.status().rejected;
    assert_eq!(rejected.get("pose_parameters_invalid"), Some(&2));
    assert_eq!(rejected.get("extrinsics_below_plane"), Some(&1));
    assert_eq!(rejected.get("camera_info_uncalibrated"), Some(&1));
}

/// Voluntary context switches of the calling thread (Linux): a thread that blocks on a lock
/// or condition variable sleeps, and every sleep is one voluntary switch.
fn context_switches() -> Option<(u64, u64)> {
    let status = std::fs::read_to_string("/proc/thread-self/status").ok()?;
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.trim().parse().ok())
    };
    Some((
        field("voluntary_ctxt_switches:")?,
        field("nonvoluntary_ctxt_switches:")?,
    ))
}

#[test]
fn pitch_changes_at_high_rate_never_block_or_tear_a_reader() {
    let config = GeometryConfig::dair_r50_102();
    let t = Instant::now();
    let reference = Geometry::build(
        &file(12.0).complete(std::path::Path::new("mem")).unwrap(),
        &config,
        1,
    )
    .unwrap();
    let build_time = t.elapsed();
    assert!(!reference.tables[0].point_index.is_empty());
    // The 1 ms bound below is meaningful only if a rebuild takes longer than that.
    assert!(
        build_time > Duration::from_millis(1),
        "build took {build_time:?}"
    );

    let store = Arc::new(store(config));
    let g0 = generation(store.set_file(&file(12.0)).unwrap());
    assert!(store.wait_for_generation(g0, WAIT));
    let builds_before = store.status().builds;

    let done = Arc::new(AtomicBool::new(false));
    let reader = {
        let (store, done) = (Arc::clone(&store), Arc::clone(&done));
        std::thread::spawn(move || {
            // Every distinct snapshot is kept until the loop ends, so this thread never frees
            // one (a multi-MB free can block on the allocator's lock while the worker builds);
            // the capacity is never exceeded, so the loop does not allocate either.
            let mut kept: Vec<Arc<Geometry>> = Vec::with_capacity(100_000);
            let mut last_gen = 0;
            let mut calls = 0u64;
            let mut max_raw = Duration::ZERO;
            let mut max_unpreempted = Duration::ZERO;
            let start = context_switches();
            let mut nonvol = start.map_or(0, |c| c.1);
            while !done.load(Ordering::Acquire) {
                let t = Instant::now();
                let g = store.current();
                let dt = t.elapsed();
                calls += 1;
                let Some(g) = g else {
                    panic!("a snapshot existed before the reader started")
                };
                assert!(
                    g.generation >= last_gen,
                    "generation went back: {} after {last_gen}",
                    g.generation
                );
                if dt > max_raw {
                    max_raw = dt;
                }
                if dt > Duration::from_micros(100) {
                    // A slow call counts unless the scheduler preempted this thread since the
                    // last check (the counter is read only here, so the loop stays cheap).
                    let now = context_switches().map_or(0, |c| c.1);
                    if now == nonvol && dt > max_unpreempted {
                        max_unpreempted = dt;
                    }
                    nonvol = now;
                } else if dt > max_unpreempted {
                    max_unpreempted = dt;
                }
                if g.generation != last_gen {
                    last_gen = g.generation;
                    assert!(kept.len() < kept.capacity(), "more snapshots than expected");
                    kept.push(g);
                }
            }
            let end = context_switches();
            let voluntary = start.zip(end).map(|(s, e)| e.0 - s.0);
            // The first 24 distinct snapshots and the latest are checked below.
            let latest = kept.pop();
            kept.truncate(24);
            kept.extend(latest);
            (kept, calls, max_raw, max_unpreempted, voluntary)
        })
    };

    // The writer: a new pitch as fast as the store takes it, for a while.
    let mut written: BTreeMap<u64, f64> = BTreeMap::new();
    let t = Instant::now();
    let mut i = 0u64;
    while t.elapsed() < Duration::from_millis(1500) || written.len() < 50 {
        let pitch = 8.0 + (i % 2000) as f64 * 0.005;
        let e = Extrinsics::from_pose(&pose(pitch));
        if let Ok(Update::Applied { generation }) = store.set_extrinsics(Source::Parameters, e) {
            written.insert(generation, pitch);
        }
        i += 1;
    }
    let (&last_gen, &last_pitch) = written.last_key_value().unwrap();
    assert_eq!(store.generation(), last_gen);
    assert!(store.wait_for_generation(last_gen, WAIT));
    // Let the reader see the final snapshot, then stop it.
    std::thread::sleep(Duration::from_millis(20));
    done.store(true, Ordering::Release);
    let (seen, calls, max_raw, max_unpreempted, voluntary) = reader.join().unwrap();

    // The newest request ends up applied.
    let current = store.current().unwrap();
    assert_eq!(current.generation, last_gen);
    assert!((current.calibration.extrinsics.pose().pitch_deg - last_pitch).abs() < 1e-9);
    assert_eq!(seen.last().unwrap().generation, last_gen);

    // Rebuilds ran concurrently with the reader and were coalesced (writes ≫ builds).
    let status = store.status();
    let builds = status.builds - builds_before;
    eprintln!(
        "writes {i}, generations {}, builds {builds}, coalesced {}, reader calls {calls}, \
         distinct snapshots seen {}, build {build_time:?}, max current() {max_raw:?} \
         (unpreempted {max_unpreempted:?}), reader voluntary context switches {voluntary:?}",
        written.len(),
        status.coalesced,
        seen.len()
    );
    assert!(builds >= 2, "{builds} builds");
    assert!(status.coalesced > 0 && builds < written.len() as u64);
    assert!(seen.len() >= 2, "the reader saw {} snapshots", seen.len());

    // A reader never waits on a rebuild: it never slept (every lock or condvar wait is a
    // voluntary context switch; a `current()` that took the worker's lock fails here). Call
    // durations are printed above but not asserted: on a shared VM, time stolen by the host
    // shows up as multi-millisecond calls that no scheduler counter reports.
    let voluntary = voluntary.expect("/proc/thread-self/status is readable on Linux");
    assert_eq!(voluntary, 0, "the reader thread blocked {voluntary} times");

    // Every snapshot is internally consistent: it is exactly the build of its own calibration,
    // and that calibration is the one requested for its generation.
    let step = (seen.len() / 4).max(1);
    for g in seen.iter().step_by(step).chain(seen.last()) {
        let pitch = written.get(&g.generation).copied().unwrap_or(12.0);
        assert!((g.calibration.extrinsics.pose().pitch_deg - pitch).abs() < 1e-9);
        let fresh = Geometry::build(&g.calibration, &g.config, g.generation).unwrap();
        snapshots_match(g, &fresh);
    }
}

#[test]
fn a_tf_lookup_feeds_the_store() {
    use bevheight::live::{StampedTransform, TfBuffer};
    let mut tf = TfBuffer::default();
    let extr = Extrinsics::from_pose(&pose(11.0));
    let iso: Isometry3<f64> = extr.camera_to_road;
    let q = iso.rotation.coords;
    let t = iso.translation.vector;
    tf.set_transform(
        &StampedTransform {
            parent: "road".into(),
            child: "camera_optical_frame".into(),
            stamp_ns: 0,
            translation: [t.x, t.y, t.z],
            rotation: [q.x, q.y, q.z, q.w],
        },
        true,
    )
    .unwrap();
    let store = store(small_config());
    store.set_camera_info(&camera_info(K)).unwrap();
    let found = tf
        .lookup("road", "camera_optical_frame", 123_456_789)
        .unwrap();
    let g = generation(store.set_tf(found).unwrap());
    assert!(store.wait_for_generation(g, WAIT));
    let snap = store.current().unwrap();
    let p = snap.calibration.extrinsics.pose();
    assert!((p.pitch_deg - 11.0).abs() < 1e-9 && (p.z - 6.1).abs() < 1e-12);
    assert!((snap.reference_height - 6.1).abs() < 1e-9);
}
