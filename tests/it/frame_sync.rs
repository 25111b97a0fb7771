//! A frame runs with the calibration of its own stamp: the node's camera waits for the
//! `camera_info` and TF stamped like the image, whichever arrives first, and keeps the right
//! ones when the next frame's calibration comes in before the frame is run.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use bevheight::calib::{CameraPose, Extrinsics};
use bevheight::geometry::{Geometry, GeometryConfig};
use bevheight::live::{CalibrationStore, Precedence, StampedTransform, StoreConfig, TfBuffer};
use bevheight::msgs::builtin_interfaces::Time;
use bevheight::msgs::sensor_msgs::{CameraInfo, Image};
use bevheight::msgs::std_msgs::Header;
use bevheight::ros::camera::{Camera, Missing, Wake};
use bevheight::ros::config::CameraConfig;

const ROAD: &str = "road";
const OPTICAL: &str = "cam_optical";
const MS: i64 = 1_000_000;
const T0: i64 = 1_700_000_000_000_000_000;

fn header(stamp_ns: i64) -> Header {
    Header {
        stamp: Time {
            sec: (stamp_ns / 1_000_000_000) as i32,
            nanosec: (stamp_ns % 1_000_000_000) as u32,
        },
        frame_id: OPTICAL.into(),
    }
}

fn image(stamp_ns: i64) -> Image {
    Image {
        header: header(stamp_ns),
        height: 2,
        width: 2,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: 6,
        data: vec![0; 12],
    }
}

/// A camera_info of 1920×1080 with focal length `f`.
fn info(stamp_ns: i64, f: f64) -> CameraInfo {
    CameraInfo {
        header: header(stamp_ns),
        width: 1920,
        height: 1080,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [f, 0.0, 960.0, 0.0, f, 540.0, 0.0, 0.0, 1.0],
        ..CameraInfo::default()
    }
}

/// A camera 6 m up, pitched `pitch_deg`.
fn extrinsics(pitch_deg: f64) -> Extrinsics {
    Extrinsics::from_pose(&CameraPose {
        x: 0.0,
        y: 0.0,
        z: 6.0,
        roll_deg: 0.0,
        pitch_deg,
        yaw_deg: 0.0,
    })
}

/// The road ← optical transform of [`extrinsics`].
fn tf(stamp_ns: i64, pitch_deg: f64) -> StampedTransform {
    let e = extrinsics(pitch_deg);
    let (t, q) = (e.camera_to_road.translation, e.camera_to_road.rotation);
    StampedTransform {
        parent: ROAD.into(),
        child: OPTICAL.into(),
        stamp_ns,
        translation: [t.x, t.y, t.z],
        rotation: [q.i, q.j, q.k, q.w],
    }
}

fn camera() -> Camera {
    let mut geometry = GeometryConfig::dair_r50_102();
    geometry.input_width = 384;
    geometry.input_height = 224;
    geometry.stride = 32;
    let store = CalibrationStore::new(StoreConfig::new(geometry)).expect("store worker");
    let config = CameraConfig {
        name: String::new(),
        camera_frame: None,
        calibration_file: None,
        precedence: Precedence::default(),
        initial_pose: Vec::new(),
        health: bevheight::live::HealthConfig::default(),
    };
    Camera::new(
        config,
        Arc::new(store),
        None,
        Arc::new(Wake::default()),
        Arc::new(bevheight::ros::clock::NodeClock::wall()),
    )
}

/// What the node's TF callback does: into the buffer, then the store at the latest time.
fn on_tf(cam: &Camera, buffer: &Mutex<TfBuffer>, t: StampedTransform) {
    let mut b = buffer.lock().unwrap();
    b.set_transform(&t, false).unwrap();
    cam.update_from_tf(&b, ROAD, 0);
}

/// Polls [`Camera::calibration_for`] through the store's off-thread rebuild.
fn geometry_for(cam: &Camera, stamp: i64, buffer: &Mutex<TfBuffer>) -> Arc<Geometry> {
    let until = Instant::now() + Duration::from_secs(60);
    loop {
        match cam.calibration_for(stamp, buffer, ROAD) {
            Ok(g) => return g,
            Err(Missing::Rebuild) if Instant::now() < until => {
                std::thread::sleep(Duration::from_millis(2));
            }
            Err(other) => panic!("frame {stamp}: still missing {other:?}"),
        }
    }
}

/// The snapshot's focal length and the angle (degrees) between its camera rotation and that
/// of [`extrinsics`]`(pitch_deg)`.
fn focal_and_pitch_error(g: &Geometry, pitch_deg: f64) -> (f64, f64) {
    let want = extrinsics(pitch_deg).camera_to_road.rotation;
    let got = g.calibration.extrinsics.camera_to_road.rotation;
    (
        g.calibration.intrinsics.fx(),
        got.angle_to(&want).to_degrees(),
    )
}

#[test]
fn a_frame_waits_for_and_runs_with_the_calibration_of_its_stamp() {
    let cam = camera();
    let buffer = Mutex::new(TfBuffer::new(10_000_000_000, 200 * MS));
    let (s1, s2, s3) = (T0, T0 + 100 * MS, T0 + 200 * MS);

    // Frame 1: the image comes first, with nothing else known.
    cam.on_image(image(s1), &buffer, ROAD);
    assert_eq!(
        cam.calibration_for(s1, &buffer, ROAD).unwrap_err(),
        Missing::Calibration
    );
    cam.on_camera_info(&info(s1, 2000.0));
    on_tf(&cam, &buffer, tf(s1, 10.0));
    let g1 = geometry_for(&cam, s1, &buffer);
    let (f, off) = focal_and_pitch_error(&g1, 10.0);
    assert_eq!(f, 2000.0);
    assert!(off < 1e-6, "{off}° from frame 1's TF");

    // Frame 2: its image is in; its camera_info and TF are not.
    cam.on_image(image(s2), &buffer, ROAD);
    assert_eq!(
        cam.calibration_for(s2, &buffer, ROAD).unwrap_err(),
        Missing::CameraInfo,
        "camera_info stamps follow the images, so frame 2 waits for its own"
    );
    cam.on_camera_info(&info(s2, 2100.0));
    assert_eq!(
        cam.calibration_for(s2, &buffer, ROAD).unwrap_err(),
        Missing::Tf,
        "TF has not reached frame 2's stamp"
    );
    // Frame 3's calibration comes in before frame 2 runs, and TF of frame 2 only then.
    cam.on_camera_info(&info(s3, 2200.0));
    on_tf(&cam, &buffer, tf(s3, 12.0));
    on_tf(&cam, &buffer, tf(s2, 11.0));
    let g2 = geometry_for(&cam, s2, &buffer);
    let (f, off) = focal_and_pitch_error(&g2, 11.0);
    assert_eq!(
        f, 2100.0,
        "frame 2 runs with its own intrinsics, not frame 3's"
    );
    assert!(off < 1e-6, "{off}° from frame 2's TF");

    cam.on_image(image(s3), &buffer, ROAD);
    let (f, off) = focal_and_pitch_error(&geometry_for(&cam, s3, &buffer), 12.0);
    assert_eq!(f, 2200.0);
    assert!(off < 1e-6, "{off}° from frame 3's TF");
}

#[test]
fn a_latched_camera_info_and_static_tf_never_hold_a_frame() {
    let cam = camera();
    let buffer = Mutex::new(TfBuffer::new(10_000_000_000, 200 * MS));
    // Published once, stamped 0 (a latched camera_info and a static transform).
    cam.on_camera_info(&info(0, 2000.0));
    {
        let mut b = buffer.lock().unwrap();
        b.set_transform(&tf(0, 10.0), true).unwrap();
    }
    for k in 0..3 {
        let stamp = T0 + k * 100 * MS;
        cam.on_image(image(stamp), &buffer, ROAD);
        let (f, off) = focal_and_pitch_error(&geometry_for(&cam, stamp, &buffer), 10.0);
        assert_eq!(f, 2000.0);
        assert!(off < 1e-6);
    }
}
