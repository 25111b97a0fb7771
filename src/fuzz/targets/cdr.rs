//! CDR payloads of every message the node, replay and `eval bag` read, each decoded twice —
//! by [`crate::msgs::cdr::decode`] (bags, replay) and by RustDDS's `CDRDeserializerAdapter`
//! (what ros2-client subscriptions and services run) — and, where both succeed, checked to
//! agree; then passed through the conversion that follows in the node.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use ros2_client::dds::rustdds::no_key::DeserializerAdapter;
use ros2_client::dds::rustdds::{CDRDeserializerAdapter, RepresentationIdentifier};
use ros2_client::parameters::raw;
use ros2_client::rcl_interfaces as rcl;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::calib::{CameraPose, Extrinsics};
use crate::fuzz::{InputKind, Outcome, Target};
use crate::live::{PoseLimits, TfBuffer};
use crate::msgs::builtin_interfaces::Time;
use crate::msgs::cdr;
use crate::msgs::geometry_msgs::{Quaternion, Transform, TransformStamped, Vector3 as Vec3Msg};
use crate::msgs::rosgraph_msgs::Clock;
use crate::msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use crate::msgs::std_msgs::Header;
use crate::msgs::tf2_msgs::TFMessage;
use crate::wire;

/// Bound of a decode: the serde sequence pre-allocation cap (1 MiB per sequence, a few
/// nested) plus a constant multiple of the input.
fn decode_bound(n: usize) -> usize {
    (16 << 20) + 64 * n
}

/// Bound of a compressed frame: the decoder's allocation limit (a 16384² RGBA image, checked
/// from the header before any pixel is decoded) plus the RGB frame of that size.
fn compressed_bound(n: usize) -> usize {
    let side = crate::frame::raw::MAX_SIDE as usize;
    7 * side * side + decode_bound(n)
}

fn header(stamp_ns: i64, frame: &str) -> Header {
    wire::header(stamp_ns, frame)
}

/// Decodes with both codecs; the node path's value (RustDDS) if it decodes, else the bag
/// path's; a disagreement between two successful decodes is a panic (a finding).
fn decode_both<M: Serialize + DeserializeOwned>(bytes: &[u8]) -> Result<M, Outcome> {
    let ours = cdr::decode::<M>(bytes);
    let dds = if bytes.len() < 4 {
        None
    } else {
        match RepresentationIdentifier::from_bytes(&bytes[..2]) {
            Ok(rep)
                if rep == RepresentationIdentifier::CDR_LE
                    || rep == RepresentationIdentifier::CDR_BE =>
            {
                Some(CDRDeserializerAdapter::<M>::from_bytes(&bytes[4..], rep))
            }
            _ => None,
        }
    };
    match (ours, dds) {
        (Ok(a), Some(Ok(b))) => {
            let (ea, eb) = (cdr::encode(&a), cdr::encode(&b));
            assert!(
                matches!((&ea, &eb), (Ok(x), Ok(y)) if x == y),
                "the bag codec and RustDDS decode the same payload differently"
            );
            Ok(b)
        }
        (_, Some(Ok(b))) => Ok(b),
        (Ok(a), _) => Ok(a),
        (Err(e), _) => Err(Outcome::rejected("cdr", &e)),
    }
}

fn target<M: Serialize + DeserializeOwned + 'static>(
    name: &'static str,
    about: &'static str,
    seeds: Vec<M>,
    alloc_bound: fn(usize) -> usize,
    alloc_bound_text: &'static str,
    check: fn(M) -> Outcome,
) -> Target {
    Target {
        name,
        about,
        seeds: seeds
            .iter()
            .map(|m| cdr::encode(m).expect("invariant: generated types encode"))
            .collect(),
        kind: InputKind::Binary,
        focus: None,
        alloc_bound,
        alloc_bound_text,
        run: Box::new(move |bytes| match decode_both::<M>(bytes) {
            Ok(m) => check(m),
            Err(outcome) => outcome,
        }),
    }
}

const DECODE_BOUND: &str = "16 MiB + 64 × input";

/// `sensor_msgs/Image` → frame.
pub fn image() -> Target {
    let raw = |encoding: &str, w: u32, h: u32, bpp: u32, pad: u32| Image {
        header: header(1_700_000_000_123_456_789, "camera_optical"),
        height: h,
        width: w,
        encoding: encoding.into(),
        is_bigendian: 0,
        step: w * bpp + pad,
        data: (0..(w * bpp + pad) * h).map(|i| (i * 37) as u8).collect(),
    };
    let mut be = raw("mono16", 3, 2, 2, 0);
    be.is_bigendian = 1;
    target(
        "cdr.image",
        "sensor_msgs/Image → Frame (every raw encoding, step, size checks)",
        vec![
            raw("bgr8", 4, 3, 3, 0),
            raw("rgb8", 5, 2, 3, 1),
            raw("mono8", 7, 3, 1, 0),
            raw("bgra8", 2, 2, 4, 0),
            be,
            raw("rgba8", 3, 3, 4, 2),
        ],
        decode_bound,
        DECODE_BOUND,
        |m| match wire::image_to_frame(&m) {
            Ok(_) => Outcome::Accepted,
            Err(e) => Outcome::Rejected(format!("frame/{}", e.cause())),
        },
    )
}

fn tiny_rgb(w: u32, h: u32) -> image::RgbImage {
    image::RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([(x * 16) as u8, (y * 16) as u8, 128])
    })
}

/// `sensor_msgs/CompressedImage` → frame (JPEG and PNG decoding).
pub fn compressed_image() -> Target {
    let rgb = tiny_rgb(16, 12);
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 80)
        .encode_image(&rgb)
        .expect("invariant: a small image encodes");
    let mut png = Vec::new();
    image::DynamicImage::ImageRgb8(tiny_rgb(8, 6))
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .expect("invariant: a small image encodes");
    let mut png16 = Vec::new();
    image::DynamicImage::ImageLuma16(image::ImageBuffer::from_fn(5, 4, |x, y| {
        image::Luma([(x * 4000 + y) as u16])
    }))
    .write_to(
        &mut std::io::Cursor::new(&mut png16),
        image::ImageFormat::Png,
    )
    .expect("invariant: a small image encodes");
    let msg = |format: &str, data: &[u8]| CompressedImage {
        header: header(1_700_000_000_000_000_001, "camera_optical"),
        format: format.into(),
        data: data.to_vec(),
    };
    target(
        "cdr.compressed_image",
        "sensor_msgs/CompressedImage → Frame (format field, JPEG and PNG decoders)",
        vec![
            msg("jpeg", &jpeg),
            msg("bgr8; jpeg compressed bgr8", &jpeg),
            msg("png", &png),
            msg("", &png16),
        ],
        compressed_bound,
        "7 × 16384² (the decoder limit and its RGB frame) + 16 MiB + 64 × input",
        |m| match wire::compressed_to_frame(&m) {
            Ok(_) => Outcome::Accepted,
            Err(e) => Outcome::Rejected(format!("frame/{}", e.cause())),
        },
    )
}

/// `sensor_msgs/CameraInfo` → intrinsics.
pub fn camera_info() -> Target {
    let info = |model: &str, d: Vec<f64>| CameraInfo {
        header: header(1_700_000_000_000_000_000, "camera_optical"),
        height: 1080,
        width: 1920,
        distortion_model: model.into(),
        d,
        k: [2183.4, 0.0, 940.6, 0.0, 2329.0, 567.6, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            2183.4, 0.0, 940.6, 0.0, 0.0, 2329.0, 567.6, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        ..Default::default()
    };
    target(
        "cdr.camera_info",
        "sensor_msgs/CameraInfo → intrinsics (K, distortion, binning / ROI checks)",
        vec![
            info("plumb_bob", vec![-0.1, 0.01, 0.0, 0.0, 0.0]),
            info("rational_polynomial", vec![0.0; 8]),
            info("", vec![]),
        ],
        decode_bound,
        DECODE_BOUND,
        |m| match crate::live::intrinsics_from_camera_info(&wire::camera_info_fields(&m)) {
            Ok(_) => Outcome::Accepted,
            Err(r) => Outcome::Rejected(format!("camera_info/{}", r.cause)),
        },
    )
}

fn transform(parent: &str, child: &str, stamp_ns: i64, iso: &Isometry3<f64>) -> TransformStamped {
    let t = iso.translation.vector;
    let q = iso.rotation.coords;
    TransformStamped {
        header: header(stamp_ns, parent),
        child_frame_id: child.into(),
        transform: Transform {
            translation: Vec3Msg {
                x: t.x,
                y: t.y,
                z: t.z,
            },
            rotation: Quaternion {
                x: q.x,
                y: q.y,
                z: q.z,
                w: q.w,
            },
        },
    }
}

/// `tf2_msgs/TFMessage` → TF buffer → the camera's extrinsics.
pub fn tf_message() -> Target {
    let camera = Extrinsics::from_pose(&CameraPose {
        x: 0.0,
        y: 0.0,
        z: 6.0,
        roll_deg: 0.0,
        pitch_deg: 12.0,
        yaw_deg: 0.0,
    })
    .camera_to_road;
    let mount = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 5.5),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.2, 0.0)),
    );
    let seeds = vec![
        TFMessage {
            transforms: vec![transform("road", "camera_optical", 0, &camera)],
        },
        TFMessage {
            transforms: vec![
                transform("road", "pole", 1_700_000_000_000_000_000, &mount),
                transform(
                    "pole",
                    "camera_optical",
                    1_700_000_000_000_000_000,
                    &(mount.inverse() * camera),
                ),
            ],
        },
    ];
    target(
        "cdr.tf_message",
        "tf2_msgs/TFMessage → TF buffer (static and dynamic) → road ← camera lookup → pose",
        seeds,
        decode_bound,
        DECODE_BOUND,
        |m| {
            let mut buffer = TfBuffer::new(10_000_000_000, 100_000_000);
            for (i, t) in wire::tf_transforms(&m).into_iter().enumerate() {
                let t = match t {
                    Ok(t) => t,
                    Err(e) => return Outcome::rejected("stamp", &e),
                };
                if let Err(e) = buffer.set_transform(&t, i % 2 == 0) {
                    return Outcome::Rejected(format!("tf/{}", e.cause()));
                }
            }
            match buffer.lookup("road", "camera_optical", 0) {
                Ok(iso) => {
                    let e = Extrinsics {
                        camera_to_road: iso,
                    };
                    std::hint::black_box((e.pose(), e.camera_height()));
                    Outcome::Accepted
                }
                Err(e) => Outcome::Rejected(format!("tf/{}", e.cause())),
            }
        },
    )
}

/// `rosgraph_msgs/Clock` → nanoseconds.
pub fn clock() -> Target {
    target(
        "cdr.clock",
        "rosgraph_msgs/Clock → sim time",
        vec![Clock {
            clock: Time {
                sec: 1_700_000_000,
                nanosec: 5,
            },
        }],
        decode_bound,
        DECODE_BOUND,
        |m| match wire::time_to_ns(&m.clock) {
            Ok(_) => Outcome::Accepted,
            Err(e) => Outcome::rejected("stamp", &e),
        },
    )
}

/// `vision_msgs/Detection3DArray` (bags `eval bag` scores) → boxes.
pub fn detection_array() -> Target {
    let boxes = [
        crate::detector::Box3d {
            class: "car".into(),
            score: 0.9,
            centre: [10.0, 2.0, 0.8],
            size: [4.2, 1.8, 1.5],
            yaw: 0.3,
        },
        crate::detector::Box3d {
            class: "pedestrian".into(),
            score: 0.4,
            centre: [25.0, -4.0, 0.9],
            size: [0.8, 0.7, 1.7],
            yaw: -1.2,
        },
    ];
    target(
        "cdr.detection3d_array",
        "vision_msgs/Detection3DArray → boxes (eval bag, replay outputs)",
        vec![wire::detections_msg(
            1_700_000_000_000_000_000,
            "road",
            &boxes,
        )],
        decode_bound,
        DECODE_BOUND,
        |m| {
            if let Err(e) = wire::time_to_ns(&m.header.stamp) {
                return Outcome::rejected("stamp", &e);
            }
            for d in &m.detections {
                if let Err(e) = wire::boxes::from_detection(d) {
                    return Outcome::rejected("wire", &e);
                }
            }
            Outcome::Accepted
        },
    )
}

/// `rcl_interfaces/SetParameters` requests → parameter values → the pose check.
pub fn set_parameters() -> Target {
    let double = |name: &str, v: f64| raw::Parameter {
        name: name.into(),
        value: raw::ParameterValue {
            ptype: raw::ParameterType::DOUBLE,
            boolean_value: false,
            int_value: 0,
            double_value: v,
            string_value: String::new(),
            byte_array: vec![],
            bool_array: vec![],
            int_array: vec![],
            double_array: vec![],
            string_array: vec![],
        },
    };
    let mut string = double("score_threshold", 0.0);
    string.value.ptype = raw::ParameterType::STRING;
    string.value.string_value = "0.3".into();
    let seeds = vec![
        rcl::SetParametersRequest {
            parameter: vec![double("camera.pose.pitch", 12.5)],
        },
        rcl::SetParametersRequest {
            parameter: vec![
                double("camera.pose.z", 6.2),
                double("camera.pose.yaw", -3.0),
                string,
            ],
        },
    ];
    target(
        "cdr.set_parameters",
        "rcl_interfaces/SetParameters request → parameter values → camera.pose.* check",
        seeds,
        decode_bound,
        DECODE_BOUND,
        |m: rcl::SetParametersRequest| {
            let values: Vec<(String, crate::live::ParamValue)> = m
                .parameter
                .into_iter()
                .map(|p| {
                    let v = ros2_client::ParameterValue::from(p.value);
                    (p.name, crate::ros::params::from_ros_value(&v))
                })
                .collect();
            let set: Vec<(&str, crate::live::ParamValue)> = values
                .iter()
                .map(|(n, v)| (n.as_str(), v.clone()))
                .collect();
            let base = CameraPose {
                x: 0.0,
                y: 0.0,
                z: 6.0,
                roll_deg: 0.0,
                pitch_deg: 12.0,
                yaw_deg: 0.0,
            };
            match crate::live::pose_params::apply_pose_parameters(
                Some(&base),
                &set,
                &PoseLimits::default(),
            ) {
                Ok(_) => Outcome::Accepted,
                Err(_) => Outcome::Rejected("pose/refused".into()),
            }
        },
    )
}
