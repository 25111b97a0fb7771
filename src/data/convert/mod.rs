//! Dataset → rosbag2 converters (`bevheight convert dair-v2x-i | rope3d`).
//!
//! A dataset reader ([`dair`], [`rope3d`]) yields [`DatasetFrame`]s; [`write_bag`] writes them,
//! in the order given, with deterministic stamps `start_ns + index · period_ns` (10 Hz from
//! 1 700 000 000 s by default). Per frame, all at that stamp and in this order:
//! 1. `/tf_static` (`tf2_msgs/TFMessage`, road ← camera optical) — for the first frame and
//!    again whenever the extrinsics change (DAIR-V2X-I has one calibration file per frame);
//! 2. `/camera/camera_info` (`sensor_msgs/CameraInfo`: `k`, `d` as in the dataset, `r` = I,
//!    `p` = [K | 0], the image's own size);
//! 3. `/camera/image/compressed` (`sensor_msgs/CompressedImage`): the image file's bytes as
//!    stored (never re-encoded), `format` `jpeg` or `png`;
//! 4. `/ground_truth` (`vision_msgs/Detection3DArray`, road frame, score 1, class = the
//!    nuScenes training class where the type has one, else the type in lower case), ids
//!    `{frame id}/{object index}`.
//!
//! The evaluation attributes (type, truncation, occlusion, 2D box, raw calibration, stamps)
//! go to the JSON side channel [`crate::data::sidecar`], written into the bag directory after
//! the bag is complete.

#![deny(missing_docs)]

pub mod dair;
pub mod rope3d;

use std::path::{Path, PathBuf};

use crate::bag::{BagError, BagWriter, StorageFormat, WriterOptions};
use crate::calib::{CalibError, Calibration};
use crate::data::labels::LabelError;
use crate::data::sidecar::{
    BagTopics, CAMERA_FRAME, GroundTruthSidecar, ROAD_FRAME, RawCalib, SIDECAR_FORMAT,
    SidecarError, SidecarFrame, SidecarObject,
};
use crate::msgs::geometry_msgs::{Quaternion, Transform, TransformStamped, Vector3};
use crate::msgs::sensor_msgs::{CameraInfo, CompressedImage};
use crate::msgs::tf2_msgs::TFMessage;
use crate::msgs::vision_msgs::Detection3DArray;
use crate::wire::{self, WireBox};

/// Everything that can go wrong converting a dataset.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConvertError {
    /// A file or folder could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The dataset folder does not have the expected layout.
    #[error("{path}: {message}")]
    Layout {
        /// The path at fault.
        path: PathBuf,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// An image file is not a readable JPEG / PNG.
    #[error("{path}: not a readable JPEG/PNG image: {message}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// The decoder's message.
        message: String,
    },
    /// A calibration file is invalid.
    #[error(transparent)]
    Calib(#[from] CalibError),
    /// A label file is invalid.
    #[error(transparent)]
    Label(#[from] LabelError),
    /// Writing the bag failed.
    #[error(transparent)]
    Bag(#[from] BagError),
    /// Writing the sidecar failed.
    #[error(transparent)]
    Sidecar(#[from] SidecarError),
}

/// Result alias of the converters.
pub type Result<T, E = ConvertError> = std::result::Result<T, E>;

/// One ground-truth object of a dataset frame, in the road frame.
#[derive(Debug, Clone, PartialEq)]
pub struct GtObject {
    /// Dataset type as annotated.
    pub type_name: String,
    /// Truncation state.
    pub truncated_state: f64,
    /// Occlusion state.
    pub occluded_state: f64,
    /// Annotated 2D box `[xmin, ymin, xmax, ymax]`.
    pub box_2d: [f64; 4],
    /// Geometric centre, road frame.
    pub centre: [f64; 3],
    /// (length, width, height).
    pub size: [f64; 3],
    /// Yaw about road +z.
    pub yaw: f64,
}

/// One frame read from a dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetFrame {
    /// Frame id (`000123`).
    pub id: String,
    /// Image file.
    pub image_path: PathBuf,
    /// Image path relative to the dataset root (for the sidecar).
    pub image_rel: String,
    /// Validated calibration (intrinsics at the image's size).
    pub calibration: Calibration,
    /// Distortion model name and coefficients as in the dataset (`plumb_bob` + 5, or none).
    pub distortion: (String, Vec<f64>),
    /// The raw calibration numbers.
    pub raw: RawCalib,
    /// Ground truth.
    pub objects: Vec<GtObject>,
}

/// Options of [`write_bag`].
#[derive(Debug, Clone, PartialEq)]
pub struct ConvertOptions {
    /// Storage plugin of the bag.
    pub storage: StorageFormat,
    /// rosbag2 compression of the output bag (zstd, file or message mode).
    pub bag_compression: crate::bag::BagCompression,
    /// Stamp of frame 0, ns since the epoch.
    pub start_ns: i64,
    /// Stamp step between frames, ns.
    pub period_ns: i64,
    /// Topic names.
    pub topics: BagTopics,
    /// Road frame id.
    pub road_frame: String,
    /// Camera optical frame id.
    pub camera_frame: String,
}

impl Default for ConvertOptions {
    fn default() -> Self {
        Self {
            storage: StorageFormat::Mcap,
            bag_compression: crate::bag::BagCompression::None,
            start_ns: 1_700_000_000_000_000_000,
            period_ns: 100_000_000,
            topics: BagTopics::default(),
            road_frame: ROAD_FRAME.into(),
            camera_frame: CAMERA_FRAME.into(),
        }
    }
}

/// What [`write_bag`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvertSummary {
    /// The bag directory.
    pub bag: PathBuf,
    /// The sidecar file.
    pub sidecar: PathBuf,
    /// Frames written.
    pub frames: usize,
    /// Ground-truth objects written.
    pub objects: usize,
    /// `/tf_static` messages written (1 + number of extrinsic changes).
    pub tf_messages: usize,
}

/// The nuScenes class the ground-truth topic names a dataset type by: the training class
/// where the type has one ([`crate::data::labels::dair::nuscenes_class_of_dair`]), else the type in
/// lower case.
pub fn wire_class(type_name: &str) -> String {
    crate::data::labels::dair::nuscenes_class_of_dair(type_name)
        .map(str::to_string)
        .unwrap_or_else(|| type_name.to_lowercase())
}

/// The JPEG/PNG `format` string and the pixel size of an image file (header only).
pub fn probe_image(path: &Path) -> Result<(&'static str, u32, u32)> {
    let err = |message: String| ConvertError::Image {
        path: path.to_path_buf(),
        message,
    };
    let reader = image::ImageReader::open(path)
        .map_err(|source| ConvertError::Io {
            path: path.to_path_buf(),
            source,
        })?
        .with_guessed_format()
        .map_err(|e| err(e.to_string()))?;
    let format = match reader.format() {
        Some(image::ImageFormat::Jpeg) => "jpeg",
        Some(image::ImageFormat::Png) => "png",
        other => return Err(err(format!("format {other:?}; expected JPEG or PNG"))),
    };
    let (w, h) = reader.into_dimensions().map_err(|e| err(e.to_string()))?;
    Ok((format, w, h))
}

fn camera_info(frame: &DatasetFrame, stamp_ns: i64, camera_frame: &str) -> CameraInfo {
    let i = &frame.calibration.intrinsics;
    let k: [f64; 9] = std::array::from_fn(|n| i.k[(n / 3, n % 3)]);
    let p: [f64; 12] = std::array::from_fn(|n| {
        let (r, c) = (n / 4, n % 4);
        if c < 3 { i.k[(r, c)] } else { 0.0 }
    });
    CameraInfo {
        header: wire::header(stamp_ns, camera_frame),
        height: i.height,
        width: i.width,
        distortion_model: frame.distortion.0.clone(),
        d: frame.distortion.1.clone(),
        k,
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p,
        ..Default::default()
    }
}

fn tf_message(calib: &Calibration, stamp_ns: i64, road: &str, camera: &str) -> TFMessage {
    let iso = calib.extrinsics.camera_to_road;
    let (t, q) = (iso.translation.vector, iso.rotation.coords);
    TFMessage {
        transforms: vec![TransformStamped {
            header: wire::header(stamp_ns, road),
            child_frame_id: camera.to_string(),
            transform: Transform {
                translation: Vector3 {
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
        }],
    }
}

fn ground_truth(frame: &DatasetFrame, stamp_ns: i64, road: &str) -> Detection3DArray {
    let boxes: Vec<WireBox> = frame
        .objects
        .iter()
        .enumerate()
        .map(|(i, o)| WireBox {
            id: format!("{}/{i}", frame.id),
            class: wire_class(&o.type_name),
            score: 1.0,
            centre: o.centre,
            size: o.size,
            yaw: o.yaw,
        })
        .collect();
    wire::to_array(&boxes, stamp_ns, road)
}

/// Writes `frames` as a bag at `out` (which must not exist) plus its sidecar; `dataset` and
/// `source` are recorded in the sidecar. `on_frame` is called after each frame (progress).
///
/// # Errors
/// The first error of a frame, of the bag writer or of the sidecar; the bag is then left
/// unfinished (as `<out>.partial`).
pub fn write_bag(
    frames: impl IntoIterator<Item = Result<DatasetFrame>>,
    out: &Path,
    options: &ConvertOptions,
    dataset: &str,
    source: &Path,
    mut on_frame: impl FnMut(&DatasetFrame),
) -> Result<ConvertSummary> {
    let mut writer = BagWriter::create(
        out,
        WriterOptions::new(options.storage).with_bag_compression(options.bag_compression),
    )?;
    let t = &options.topics;
    let tf_topic = writer.add_topic::<TFMessage>(&t.tf_static)?;
    let info_topic = writer.add_topic::<CameraInfo>(&t.camera_info)?;
    let image_topic = writer.add_topic::<CompressedImage>(&t.image)?;
    let gt_topic = writer.add_topic::<Detection3DArray>(&t.ground_truth)?;
    let mut sidecar_frames = Vec::new();
    let mut last_extrinsics = None;
    let (mut objects, mut tf_messages) = (0usize, 0usize);
    for (index, frame) in frames.into_iter().enumerate() {
        let frame = frame?;
        let stamp_ns = options.start_ns + options.period_ns * index as i64;
        let log_ns = u64::try_from(stamp_ns).map_err(|_| ConvertError::Layout {
            path: out.to_path_buf(),
            message: format!("stamp {stamp_ns} ns is negative; use a later --start-ns"),
        })?;
        if last_extrinsics != Some(frame.calibration.extrinsics) {
            let msg = tf_message(
                &frame.calibration,
                stamp_ns,
                &options.road_frame,
                &options.camera_frame,
            );
            writer.write(tf_topic, log_ns, &msg)?;
            tf_messages += 1;
            last_extrinsics = Some(frame.calibration.extrinsics);
        }
        writer.write(
            info_topic,
            log_ns,
            &camera_info(&frame, stamp_ns, &options.camera_frame),
        )?;
        let (format, width, height) = probe_image(&frame.image_path)?;
        let data = std::fs::read(&frame.image_path).map_err(|source| ConvertError::Io {
            path: frame.image_path.clone(),
            source,
        })?;
        let image = CompressedImage {
            header: wire::header(stamp_ns, &options.camera_frame),
            format: format.to_string(),
            data,
        };
        writer.write(image_topic, log_ns, &image)?;
        writer.write(
            gt_topic,
            log_ns,
            &ground_truth(&frame, stamp_ns, &options.road_frame),
        )?;
        objects += frame.objects.len();
        sidecar_frames.push(SidecarFrame {
            index,
            id: frame.id.clone(),
            stamp_ns,
            image: frame.image_rel.clone(),
            width,
            height,
            calib: frame.raw,
            objects: frame
                .objects
                .iter()
                .enumerate()
                .map(|(i, o)| SidecarObject {
                    id: format!("{}/{i}", frame.id),
                    type_name: o.type_name.clone(),
                    truncated_state: o.truncated_state,
                    occluded_state: o.occluded_state,
                    box_2d: o.box_2d,
                })
                .collect(),
        });
        on_frame(&frame);
    }
    if sidecar_frames.is_empty() {
        return Err(ConvertError::Layout {
            path: source.to_path_buf(),
            message: "no frame to convert".into(),
        });
    }
    let bag = writer.finish()?;
    let sidecar = GroundTruthSidecar {
        format: SIDECAR_FORMAT.into(),
        dataset: dataset.into(),
        source: std::fs::canonicalize(source).unwrap_or_else(|_| source.to_path_buf()),
        topics: options.topics.clone(),
        road_frame: options.road_frame.clone(),
        camera_frame: options.camera_frame.clone(),
        frames: sidecar_frames,
    };
    let frames = sidecar.frames.len();
    let sidecar = sidecar.write(&bag)?;
    Ok(ConvertSummary {
        bag,
        sidecar,
        frames,
        objects,
        tf_messages,
    })
}

/// Sorts frame ids: numeric ids by value first, then the others as text.
pub fn sort_ids(ids: &mut [String]) {
    ids.sort_by_cached_key(|s| {
        let n = s.parse::<u64>();
        (n.is_err(), n.unwrap_or(0), s.clone())
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_sort_numerically() {
        let mut ids = vec![
            "10".to_string(),
            "9".into(),
            "000002".into(),
            "000001".into(),
        ];
        sort_ids(&mut ids);
        assert_eq!(ids, ["000001", "000002", "9", "10"]);
        assert_eq!(wire_class("Van"), "car");
        assert_eq!(wire_class("Trafficcone"), "trafficcone");
    }
}
