//! The ground-truth side channel of a converted bag: `bevheight_ground_truth.json` inside the
//! bag directory (beside `metadata.yaml`; rosbag2 tools ignore files they do not list).
//!
//! The `/ground_truth` topic carries each object's geometry (`Detection3D`, see
//! [`crate::wire`]); this file carries, per frame, what the evaluator needs beyond the
//! geometry and what no ROS message has a field for:
//! - the frame id (`000123`), its image path in the dataset, and the stamp the bag uses for
//!   the frame (image, camera_info and ground truth all carry it);
//! - the raw calibration the official evaluator projects with (`cam_K`, and the road →
//!   camera `rotation` and `translation` exactly as in the dataset file, not re-orthonormalised
//!   — `/tf_static` can only carry a proper rotation);
//! - per object, keyed by its `Detection3D.id`: the original dataset `type` (`Van`,
//!   `Trafficcone`, …), `truncated_state`, `occluded_state` and the annotated `2d_box`
//!   `[xmin, ymin, xmax, ymax]`.
//!
//! ```json
//! {"format": "bevheight-ground-truth/1", "dataset": "dair-v2x-i", "source": "/data/dair",
//!  "topics": {"image": "/camera/image/compressed", …}, "road_frame": "road", …,
//!  "frames": [{"index": 0, "id": "000000", "stamp_ns": 1700000000000000000,
//!              "image": "image/000000.jpg", "width": 1920, "height": 1080,
//!              "calib": {"cam_K": [9], "rotation": [9], "translation": [3]},
//!              "objects": [{"id": "000000/0", "type": "Car", "truncated_state": 0,
//!                           "occluded_state": 1, "2d_box": [10, 20, 110, 90]}]}]}
//! ```

#![deny(missing_docs)]

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// File name of the sidecar inside a bag directory.
pub const SIDECAR_FILE: &str = "bevheight_ground_truth.json";

/// Value of [`GroundTruthSidecar::format`].
pub const SIDECAR_FORMAT: &str = "bevheight-ground-truth/1";

/// Topic and frame names of a converted bag.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct BagTopics {
    /// `sensor_msgs/CompressedImage` topic.
    pub image: String,
    /// `sensor_msgs/CameraInfo` topic.
    pub camera_info: String,
    /// `tf2_msgs/TFMessage` static transforms (road ← camera).
    pub tf_static: String,
    /// `vision_msgs/Detection3DArray` ground truth.
    pub ground_truth: String,
}

impl Default for BagTopics {
    fn default() -> Self {
        Self {
            image: "/camera/image/compressed".into(),
            camera_info: "/camera/camera_info".into(),
            tf_static: "/tf_static".into(),
            ground_truth: "/ground_truth".into(),
        }
    }
}

/// Default road frame id.
pub const ROAD_FRAME: &str = "road";
/// Default camera optical frame id.
pub const CAMERA_FRAME: &str = "camera_optical";

/// The raw calibration of one frame, as the official evaluator uses it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RawCalib {
    /// Camera matrix, row-major.
    #[serde(rename = "cam_K")]
    pub cam_k: [f64; 9],
    /// Road → camera rotation, row-major (p_cam = R·p_road + t).
    pub rotation: [f64; 9],
    /// Road → camera translation.
    pub translation: [f64; 3],
}

/// The evaluation attributes of one ground-truth object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SidecarObject {
    /// Its `Detection3D.id` on the ground-truth topic.
    pub id: String,
    /// Dataset type as annotated (`Car`, `Van`, `Trafficcone`, …).
    #[serde(rename = "type")]
    pub type_name: String,
    /// `truncated_state` (DAIR 0/1/2; Rope3D as annotated).
    pub truncated_state: f64,
    /// `occluded_state` (0/1/2).
    pub occluded_state: f64,
    /// Annotated 2D box `[xmin, ymin, xmax, ymax]`, pixels.
    #[serde(rename = "2d_box")]
    pub box_2d: [f64; 4],
}

/// One frame of the sidecar.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SidecarFrame {
    /// 0-based position in the bag.
    pub index: usize,
    /// Dataset frame id (`000123`).
    pub id: String,
    /// Stamp of the frame's messages, ns since the epoch.
    pub stamp_ns: i64,
    /// Image path relative to the dataset root.
    pub image: String,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Raw calibration.
    pub calib: RawCalib,
    /// Objects, in label-file order.
    pub objects: Vec<SidecarObject>,
}

/// The whole sidecar.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundTruthSidecar {
    /// [`SIDECAR_FORMAT`].
    pub format: String,
    /// `dair-v2x-i` or `rope3d`.
    pub dataset: String,
    /// The dataset root converted.
    pub source: PathBuf,
    /// Topic names.
    pub topics: BagTopics,
    /// Road frame id.
    pub road_frame: String,
    /// Camera optical frame id.
    pub camera_frame: String,
    /// Frames, in bag order (increasing stamps).
    pub frames: Vec<SidecarFrame>,
}

/// Why a sidecar could not be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SidecarError {
    /// The bag has no sidecar.
    #[error(
        "{path} does not exist: {bag} is not a bag made by `bevheight convert` (the ground-truth \
         attributes live in that file)"
    )]
    Missing {
        /// The sidecar path looked for.
        path: PathBuf,
        /// The bag.
        bag: PathBuf,
    },
    /// Reading or writing failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Not valid sidecar JSON.
    #[error("{path}: not a bevheight ground-truth sidecar: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The JSON error.
        source: serde_json::Error,
    },
    /// Another format version.
    #[error("{path}: format {found:?}, expected {SIDECAR_FORMAT:?}")]
    Format {
        /// The file.
        path: PathBuf,
        /// The format found.
        found: String,
    },
}

impl GroundTruthSidecar {
    /// The sidecar path of the bag directory `bag`.
    pub fn path_in(bag: &Path) -> PathBuf {
        bag.join(SIDECAR_FILE)
    }

    /// Reads the sidecar of the bag directory `bag`.
    ///
    /// # Errors
    /// [`SidecarError`].
    pub fn read(bag: &Path) -> Result<Self, SidecarError> {
        let path = Self::path_in(bag);
        if !path.is_file() {
            return Err(SidecarError::Missing {
                path,
                bag: bag.to_path_buf(),
            });
        }
        let text = std::fs::read_to_string(&path).map_err(|source| SidecarError::Io {
            path: path.clone(),
            source,
        })?;
        let s: Self = serde_json::from_str(&text).map_err(|source| SidecarError::Json {
            path: path.clone(),
            source,
        })?;
        if s.format != SIDECAR_FORMAT {
            return Err(SidecarError::Format {
                path,
                found: s.format,
            });
        }
        Ok(s)
    }

    /// Writes the sidecar into the bag directory `bag` (synced).
    ///
    /// # Errors
    /// [`SidecarError::Io`] / [`SidecarError::Json`].
    pub fn write(&self, bag: &Path) -> Result<PathBuf, SidecarError> {
        use std::io::Write;
        let path = Self::path_in(bag);
        let text = serde_json::to_string_pretty(self).map_err(|source| SidecarError::Json {
            path: path.clone(),
            source,
        })?;
        let io = |source| SidecarError::Io {
            path: path.clone(),
            source,
        };
        let mut f = std::fs::File::create(&path).map_err(io)?;
        f.write_all(text.as_bytes()).map_err(io)?;
        f.write_all(b"\n").map_err(io)?;
        f.sync_all().map_err(io)?;
        Ok(path)
    }

    /// The frame with stamp `stamp_ns`.
    pub fn frame_at(&self, stamp_ns: i64) -> Option<&SidecarFrame> {
        self.frames
            .binary_search_by_key(&stamp_ns, |f| f.stamp_ns)
            .ok()
            .map(|i| &self.frames[i])
    }
}
