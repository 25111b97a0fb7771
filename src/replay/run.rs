//! The replay loop: one pass over the input bag in storage order. `/tf_static` and `/tf`
//! feed a [`TfBuffer`], the camera_info topic gives the intrinsics, and every image is
//! detected with the calibration current at its stamp (the geometry is rebuilt only when the
//! calibration — or, under a perturbation, the perturbed calibration — changes). Images that
//! arrive before both a camera_info and a road ← camera transform are skipped and counted.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::bag::{
    BagError, BagReader, BagWriter, ReadFilter, StorageFormat, TopicId, TopicSpec, WriterOptions,
};
use crate::calib::Calibration;
use crate::detector::{Detector, DetectorError};
use crate::frame::Frame;
use crate::geometry::perturb::perturb_view;
use crate::live::{TfBuffer, intrinsics_from_camera_info};
use crate::msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use crate::msgs::tf2_msgs::TFMessage;
use crate::msgs::vision_msgs::Detection3DArray;
use crate::msgs::visualization_msgs::MarkerArray;
use crate::msgs::{MessageType, RosMessage};
use crate::wire::{self, image::ImageMessageError};

use super::perturb::PerturbSpec;
use super::record::{ReplayFrame, ReplayRecord};

/// Everything that can stop a replay.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayError {
    /// Reading the input or writing the output bag failed.
    #[error(transparent)]
    Bag(#[from] BagError),
    /// The input bag has no usable image or camera_info topic, or several.
    #[error("{path}: {message}")]
    Topics {
        /// The input bag.
        path: PathBuf,
        /// What is missing or ambiguous, and the flag that fixes it.
        message: String,
    },
    /// An image did not decode.
    #[error("{topic}: {source}")]
    Frame {
        /// The image topic.
        topic: String,
        /// The stamp or decoder error.
        source: ImageMessageError,
    },
    /// The detector failed (geometry or inference).
    #[error("detector at {stamp_ns} ns: {source}")]
    Detector {
        /// The image stamp.
        stamp_ns: i64,
        /// The detector's error.
        source: DetectorError,
    },
    /// Writing the replay record failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// Options of [`replay`].
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    /// Image topic (`sensor_msgs/Image` or `CompressedImage`); `None`: the bag's only one.
    pub image_topic: Option<String>,
    /// CameraInfo topic; `None`: the bag's only one.
    pub camera_info_topic: Option<String>,
    /// Road frame id (the tf target and the detections' frame).
    pub road_frame: String,
    /// Also copy every input message to the output bag.
    pub copy_inputs: bool,
    /// Also write cube markers.
    pub markers: bool,
    /// Robustness-protocol perturbation.
    pub perturb: PerturbSpec,
    /// Set from outside (SIGINT / SIGTERM) to stop after the frame in progress; the bag is then
    /// finished as usual, so it is valid up to there.
    pub stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    /// Output storage plugin.
    pub storage: StorageFormat,
    /// rosbag2 compression of the output bag (zstd, file or message mode).
    pub bag_compression: crate::bag::BagCompression,
    /// Detection topic.
    pub detections_topic: String,
    /// Marker topic.
    pub markers_topic: String,
    /// Stop after this many images (`None`: all).
    pub limit: Option<usize>,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        Self {
            image_topic: None,
            camera_info_topic: None,
            road_frame: crate::data::sidecar::ROAD_FRAME.into(),
            copy_inputs: false,
            markers: true,
            perturb: PerturbSpec::None,
            storage: StorageFormat::Mcap,
            bag_compression: crate::bag::BagCompression::None,
            stop: None,
            detections_topic: crate::eval::bag::DETECTIONS_TOPIC.into(),
            markers_topic: "/markers".into(),
            limit: None,
        }
    }
}

/// Picks the topic of one of `types`: the one named, or the bag's only one.
fn pick_topic(
    reader: &BagReader,
    named: Option<&str>,
    types: &[&str],
    what: &str,
    flag: &str,
) -> Result<String, ReplayError> {
    let err = |message: String| ReplayError::Topics {
        path: reader.path().to_path_buf(),
        message,
    };
    if let Some(name) = named {
        let t = reader
            .topic(name)
            .ok_or_else(|| err(format!("has no topic {name} ({flag})")))?;
        if !types.contains(&t.type_name.as_str()) {
            return Err(err(format!(
                "topic {name} carries {}, not {}",
                t.type_name,
                types.join(" or ")
            )));
        }
        return Ok(name.to_string());
    }
    let found: Vec<&str> = reader
        .topics()
        .iter()
        .filter(|t| types.contains(&t.type_name.as_str()))
        .map(|t| t.name.as_str())
        .collect();
    match found.as_slice() {
        [one] => Ok((*one).to_string()),
        [] => Err(err(format!("has no {what} topic ({})", types.join(", ")))),
        many => Err(err(format!(
            "has several {what} topics ({}); choose one with {flag}",
            many.join(", ")
        ))),
    }
}

fn copy_spec(t: &crate::bag::TopicInfo) -> TopicSpec {
    let definition = t
        .definition
        .clone()
        .or_else(|| MessageType::find(&t.type_name).map(|m| m.definition.to_string()))
        .unwrap_or_default();
    let qos = serde_yaml::from_str(&t.offered_qos_profiles)
        .ok()
        .filter(|v: &serde_yaml::Value| v.is_sequence())
        .unwrap_or_else(|| serde_yaml::Value::Sequence(Vec::new()));
    TopicSpec {
        name: t.name.clone(),
        type_name: t.type_name.clone(),
        definition,
        type_description_hash: t.type_description_hash.clone(),
        offered_qos_profiles: qos,
    }
}

fn intrinsics_of(info: &CameraInfo) -> Result<crate::calib::Intrinsics, String> {
    intrinsics_from_camera_info(&wire::camera_info_fields(info)).map_err(|r| r.to_string())
}

/// Runs `detector` on every image of `input` and writes the detections to the new bag
/// `output` (plus its [`ReplayRecord`]). `progress` is called with the number of images done.
///
/// # Errors
/// [`ReplayError`]; the output is then left unfinished (`<output>.partial`).
pub fn replay(
    input: &Path,
    output: &Path,
    detector: &Detector,
    model: &str,
    options: &ReplayOptions,
    mut progress: impl FnMut(u64),
) -> Result<ReplayRecord, ReplayError> {
    let started = Instant::now();
    let reader = BagReader::open(input)?;
    let image_topic = pick_topic(
        &reader,
        options.image_topic.as_deref(),
        &[type_name::<Image>(), type_name::<CompressedImage>()],
        "image",
        "--image-topic",
    )?;
    let info_topic = pick_topic(
        &reader,
        options.camera_info_topic.as_deref(),
        &[type_name::<CameraInfo>()],
        "camera_info",
        "--camera-info-topic",
    )?;
    let mut writer = BagWriter::create(
        output,
        WriterOptions::new(options.storage).with_bag_compression(options.bag_compression),
    )?;
    let mut copies: std::collections::HashMap<String, TopicId> = Default::default();
    if options.copy_inputs {
        for t in reader.topics() {
            copies.insert(t.name.clone(), writer.add_topic_spec(copy_spec(t))?);
        }
    }
    let det_topic = writer.add_topic::<Detection3DArray>(&options.detections_topic)?;
    let marker_topic = if options.markers {
        Some(writer.add_topic::<MarkerArray>(&options.markers_topic)?)
    } else {
        None
    };
    let mut tf = TfBuffer::default();
    let mut info: Option<CameraInfo> = None;
    let mut current: Option<(Calibration, crate::geometry::Geometry)> = None;
    let mut generation = 0u64;
    let mut frames = Vec::new();
    let mut skipped = 0usize;
    let mut index = 0u64;
    for msg in reader.messages(&ReadFilter::default())? {
        if options.limit.is_some_and(|n| frames.len() >= n) {
            break;
        }
        if options
            .stop
            .as_ref()
            .is_some_and(|s| s.load(std::sync::atomic::Ordering::SeqCst))
        {
            tracing::warn!(
                "interrupted after {} frames: finishing the bag up to here",
                frames.len()
            );
            break;
        }
        let msg = msg?;
        if let Some(id) = copies.get(&msg.topic.name) {
            writer.write_raw(*id, msg.log_time_ns, &msg.data)?;
        }
        let topic = msg.topic.name.as_str();
        if msg.topic.type_name == type_name::<TFMessage>() {
            let is_static = topic == "/tf_static" || topic.ends_with("/tf_static");
            for t in wire::tf_transforms(&msg.decode::<TFMessage>()?) {
                let st = match t {
                    Ok(st) => st,
                    Err(e) => {
                        tracing::warn!("{topic}: transform ignored: {e}");
                        continue;
                    }
                };
                if let Err(e) = tf.set_transform(&st, is_static) {
                    tracing::warn!("{topic}: transform ignored: {e}");
                }
            }
            continue;
        }
        if topic == info_topic {
            info = Some(msg.decode::<CameraInfo>()?);
            continue;
        }
        if topic != image_topic {
            continue;
        }
        let frame = decode_image(&msg)?;
        let stamp_ns = frame.stamp_ns;
        let calib = match calibration_at(&tf, info.as_ref(), &options.road_frame, &frame) {
            Ok(c) => c,
            Err(why) => {
                if skipped == 0 {
                    tracing::warn!("image at {stamp_ns} ns skipped: {why}");
                }
                skipped += 1;
                continue;
            }
        };
        let p = options.perturb.for_frame(index);
        let (frame, calib) = if options.perturb.is_clean() {
            (frame, calib)
        } else {
            let (image, extrinsics) =
                perturb_view(&frame.image, &calib.intrinsics, &calib.extrinsics, &p);
            (
                Frame { image, ..frame },
                Calibration {
                    intrinsics: calib.intrinsics,
                    extrinsics,
                },
            )
        };
        let mut geometry_ms = 0.0;
        if current.as_ref().is_none_or(|(c, _)| *c != calib) {
            generation += 1;
            let t0 = Instant::now();
            let geometry = detector
                .geometry(&calib, generation)
                .map_err(|source| ReplayError::Detector { stamp_ns, source })?;
            detector
                .prepare(&geometry)
                .map_err(|source| ReplayError::Detector { stamp_ns, source })?;
            geometry_ms = t0.elapsed().as_secs_f64() * 1e3;
            current = Some((calib, geometry));
        }
        let (_, geometry) = current.as_ref().expect("invariant: set just above");
        let detections = detector
            .detect(&frame, geometry)
            .map_err(|source| ReplayError::Detector { stamp_ns, source })?;
        writer.write(
            det_topic,
            msg.log_time_ns,
            &wire::detections_msg(stamp_ns, &options.road_frame, &detections.boxes),
        )?;
        if let Some(t) = marker_topic {
            writer.write(
                t,
                msg.log_time_ns,
                &wire::markers_msg(stamp_ns, &options.road_frame, &detections.boxes),
            )?;
        }
        frames.push(ReplayFrame {
            stamp_ns,
            roll_deg: p.roll_deg,
            pitch_deg: p.pitch_deg,
            yaw_deg: p.yaw_deg,
            generation,
            boxes: detections.boxes.len(),
            geometry_ms,
            detect_ms: detections.timings.total_ms,
        });
        index += 1;
        progress(index);
    }
    if skipped > 0 {
        tracing::warn!(skipped, "images skipped before a calibration was known");
    }
    let bag = writer.finish()?;
    let record = ReplayRecord {
        input: input.to_path_buf(),
        image_topic,
        model: model.to_string(),
        perturbation: options.perturb.describe(),
        frames,
        skipped_without_calibration: skipped,
        seconds: started.elapsed().as_secs_f64(),
    };
    record.write(&bag).map_err(|source| ReplayError::Io {
        path: bag.join(super::RECORD_FILE),
        source,
    })?;
    Ok(record)
}

/// Decodes an image message (`sensor_msgs/CompressedImage` or `Image`).
fn decode_image(msg: &crate::bag::BagMessage) -> Result<Frame, ReplayError> {
    let frame = if msg.topic.type_name == type_name::<CompressedImage>() {
        wire::compressed_to_frame(&msg.decode::<CompressedImage>()?)
    } else {
        wire::image_to_frame(&msg.decode::<Image>()?)
    };
    frame.map_err(|source| ReplayError::Frame {
        topic: msg.topic.name.clone(),
        source,
    })
}

fn type_name<T: RosMessage>() -> &'static str {
    T::TYPE.name
}

/// The calibration of `frame`: the last camera_info, and road ← `frame.frame_id` from tf.
fn calibration_at(
    tf: &TfBuffer,
    info: Option<&CameraInfo>,
    road_frame: &str,
    frame: &Frame,
) -> Result<Calibration, String> {
    let info = info.ok_or("no camera_info yet")?;
    let intrinsics = intrinsics_of(info)?;
    let iso = tf
        .lookup(road_frame, &frame.frame_id, frame.stamp_ns)
        .map_err(|e| e.to_string())?;
    Ok(Calibration {
        intrinsics,
        extrinsics: crate::calib::Extrinsics {
            camera_to_road: iso,
        },
    })
}
