//! The node's configuration, read from its parameters (declared in
//! [`super::param_spec::PARAMS`]; an unknown name is refused with the closest valid one).
//!
//! | parameter | default | meaning |
//! |---|---|---|
//! | `model.preset` | `bevheight_golden_small` | shipped preset name or preset YAML |
//! | `model.weights` | `""` | `.bpk` package, official `.safetensors` or `.ckpt` |
//! | `model.random_weights` | `false` | run without weights (tests only) |
//! | `model.backend` | `flex` | compute backend (`flex` CPU; `wgpu`/`cuda` when built in) |
//! | `model.test_views` | `[]` | extra test-time passes averaged with each frame's (`flip`, `shift=DX,DY`, `flip+shift=…`; see `eval model --test-view`) |
//! | `road_frame` | `road` | the frame boxes are published in; TF lookups `road_frame ← camera` |
//! | `score_threshold` | `0.3` | boxes below are not published |
//! | `diagnostics_period_s` | `1.0` | `/diagnostics` period |
//! | `max_frame_age_s` | `0.0` | frames older than this when inference is free are dropped (`stale`); 0 = never |
//! | `calibration_sync_timeout_s` | `0.2` | how long a frame waits for the `camera_info` and TF of its stamp; then it runs with the newest calibration and is counted; 0 = never wait |
//! | `image_reliability` | `best_effort` | the image readers' reliability; a best-effort reader matches every publisher |
//! | `cameras` | `[]` | names of several cameras; empty = one camera, unprefixed |
//! | `[<cam>.]camera_frame` | `""` | camera optical frame for TF; empty = the image's `frame_id` |
//! | `[<cam>.]calibration.file` | `""` | calibration file (any `calib` format) |
//! | `[<cam>.]calibration.precedence.intrinsics` | `[camera_info, file]` | first present wins |
//! | `[<cam>.]calibration.precedence.extrinsics` | `[parameters, tf, file]` | first present wins |
//! | `[<cam>.]camera.pose.{x,y,z,roll,pitch,yaw}` | — | camera pose (m, deg), dynamic |
//!
//! Topics of a camera (relative, so they follow the namespace and `-r` remaps): `image`,
//! `image/compressed`, `camera_info`, `detections`, `label_info`, `markers`,
//! `debug/processing_time/<stage>_ms`, `debug/pipeline_latency_ms`; with several cameras each is
//! prefixed by `<cam>/`. `/tf`, `/tf_static`, `/diagnostics` are shared.

use std::path::PathBuf;

use super::params::{ParamMap, ParamRead, ParamsError};
use crate::live::pose_params::POSE_NAMES;
use crate::live::{ParamValue, Precedence};

/// Default model preset: a shipped preset name (or a preset YAML path).
pub const DEFAULT_PRESET: &str = "bevheight_golden_small";

/// One camera's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraConfig {
    /// The camera's name (`""` for the single unprefixed camera).
    pub name: String,
    /// Camera optical frame for TF lookups; `None` = the image header's `frame_id`.
    pub camera_frame: Option<String>,
    /// Calibration file loaded at start.
    pub calibration_file: Option<PathBuf>,
    /// Source precedence.
    pub precedence: Precedence,
    /// The `camera.pose.*` values given at start (all six or none).
    pub initial_pose: Vec<(String, ParamValue)>,
}

impl CameraConfig {
    /// Parameter name of this camera: `name` or `<cam>.name`.
    pub fn param(&self, name: &str) -> String {
        prefixed(&self.name, '.', name)
    }

    /// Topic name of this camera: `topic` or `<cam>/topic`.
    pub fn topic(&self, topic: &str) -> String {
        prefixed(&self.name, '/', topic)
    }

    /// Label used in diagnostics and logs.
    pub fn label(&self) -> &str {
        if self.name.is_empty() {
            "camera"
        } else {
            &self.name
        }
    }
}

fn prefixed(prefix: &str, sep: char, name: &str) -> String {
    if prefix.is_empty() {
        name.to_owned()
    } else {
        format!("{prefix}{sep}{name}")
    }
}

/// The whole node's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeConfig {
    /// Model preset YAML.
    pub preset: PathBuf,
    /// Weights file, if any.
    pub weights: Option<PathBuf>,
    /// Run without weights on purpose.
    pub random_weights: bool,
    /// Compute backend.
    pub backend: crate::detector::Backend,
    /// What the detector publishes (`score_threshold`) and its test-time passes
    /// (`model.test_views`): the settings every detection path shares.
    pub detection: crate::detector::DetectionSettings,
    /// Output / road frame.
    pub road_frame: String,
    /// Diagnostics period, seconds.
    pub diagnostics_period_s: f64,
    /// Frames older than this (seconds) are dropped when inference is free; `None` = never.
    pub max_frame_age_s: Option<f64>,
    /// How long a frame waits for the `camera_info` and TF of its stamp, seconds.
    pub calibration_sync_timeout_s: f64,
    /// True for a reliable image reader (matches only reliable publishers).
    pub image_reliable: bool,
    /// The cameras.
    pub cameras: Vec<CameraConfig>,
}

fn opt_path(s: String) -> Option<PathBuf> {
    (!s.trim().is_empty()).then(|| PathBuf::from(s))
}

impl NodeConfig {
    /// Reads the configuration from the node's parameters.
    pub fn from_params(p: &ParamMap) -> Result<Self, ParamsError> {
        let bad = |name: &str, reason: String| ParamsError::Value {
            name: name.to_owned(),
            reason,
        };
        let names = p.strings_or("cameras", &[])?;
        super::param_spec::check_known(p, &names)?;
        let names = if names.is_empty() {
            vec![String::new()]
        } else {
            names
        };
        let mut cameras = Vec::new();
        for name in names {
            if !name.is_empty() && !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                return Err(bad(
                    "cameras",
                    format!("camera name {name:?} must be letters, digits or _"),
                ));
            }
            let mut cam = CameraConfig {
                name,
                camera_frame: None,
                calibration_file: None,
                precedence: Precedence::default(),
                initial_pose: Vec::new(),
            };
            let frame = p.str_or(&cam.param("camera_frame"), "")?;
            cam.camera_frame = (!frame.is_empty()).then_some(frame);
            cam.calibration_file = opt_path(p.str_or(&cam.param("calibration.file"), "")?);
            let default = Precedence::default();
            let names = |v: &[crate::live::Source]| v.iter().map(|s| s.name()).collect::<Vec<_>>();
            let (di, de) = (names(&default.intrinsics), names(&default.extrinsics));
            let pi = p.strings_or(&cam.param("calibration.precedence.intrinsics"), &di)?;
            let pe = p.strings_or(&cam.param("calibration.precedence.extrinsics"), &de)?;
            let pi: Vec<&str> = pi.iter().map(String::as_str).collect();
            let pe: Vec<&str> = pe.iter().map(String::as_str).collect();
            cam.precedence = Precedence::from_names(&pi, &pe)
                .map_err(|r| bad(&cam.param("calibration.precedence"), r.reason))?;
            let pose: Vec<(String, ParamValue)> = POSE_NAMES
                .iter()
                .filter_map(|n| p.get(&cam.param(n)).map(|v| ((*n).to_owned(), v.clone())))
                .collect();
            if !pose.is_empty() && pose.len() != POSE_NAMES.len() {
                let missing: Vec<String> = POSE_NAMES
                    .iter()
                    .filter(|n| !pose.iter().any(|(m, _)| m == *n))
                    .map(|n| cam.param(n))
                    .collect();
                return Err(bad(
                    &cam.param("camera.pose"),
                    format!(
                        "give all six pose values or none; missing {}",
                        missing.join(", ")
                    ),
                ));
            }
            cam.initial_pose = pose;
            cameras.push(cam);
        }
        let reliability = p.str_or("image_reliability", "best_effort")?;
        let image_reliable = match reliability.as_str() {
            "best_effort" => false,
            "reliable" => true,
            other => {
                return Err(bad(
                    "image_reliability",
                    format!("{other:?}: use best_effort or reliable"),
                ));
            }
        };
        let backend = p.str_or("model.backend", "flex")?;
        let test_views = p
            .strings_or("model.test_views", &[])?
            .iter()
            .map(|v| v.parse().map_err(|e: String| bad("model.test_views", e)))
            .collect::<Result<Vec<_>, _>>()?;
        let score = p.f64_or("score_threshold", 0.3)?;
        if !(0.0..=1.0).contains(&score) {
            return Err(bad("score_threshold", format!("{score} is not in [0, 1]")));
        }
        let period = p.f64_or("diagnostics_period_s", 1.0)?;
        if !(period.is_finite() && period > 0.0) {
            return Err(bad("diagnostics_period_s", format!("{period} must be > 0")));
        }
        let age = p.f64_or("max_frame_age_s", 0.0)?;
        if !(age.is_finite() && age >= 0.0) {
            return Err(bad("max_frame_age_s", format!("{age} must be ≥ 0")));
        }
        let sync = p.f64_or("calibration_sync_timeout_s", 0.2)?;
        if !(sync.is_finite() && (0.0..=10.0).contains(&sync)) {
            return Err(bad(
                "calibration_sync_timeout_s",
                format!("{sync} must be in [0, 10] seconds"),
            ));
        }
        Ok(Self {
            preset: PathBuf::from(p.str_or("model.preset", DEFAULT_PRESET)?),
            weights: opt_path(p.str_or("model.weights", "")?),
            random_weights: p.bool_or("model.random_weights", false)?,
            backend: backend
                .parse()
                .map_err(|e| bad("model.backend", format!("{backend:?}: {e}")))?,
            detection: crate::detector::DetectionSettings::new(score as f32, test_views),
            road_frame: p.str_or("road_frame", "road")?,
            diagnostics_period_s: period,
            max_frame_age_s: (age > 0.0).then_some(age),
            calibration_sync_timeout_s: sync,
            image_reliable,
            cameras,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::params::parse_params_yaml;

    #[test]
    fn test_views_are_read_and_a_bad_one_is_named() {
        let p = parse_params_yaml(
            "/**: {ros__parameters: {model: {test_views: [flip, 'shift=0,-8']}}}",
            "/bevheight",
        )
        .unwrap();
        let c = NodeConfig::from_params(&p).unwrap();
        assert_eq!(
            c.detection.test_views,
            vec![
                crate::detector::TestView::FLIP,
                crate::detector::TestView {
                    mirror: false,
                    shift: [0, -8]
                }
            ]
        );
        let p = parse_params_yaml(
            "/**: {ros__parameters: {model: {test_views: [turn]}}}",
            "/bevheight",
        )
        .unwrap();
        let err = NodeConfig::from_params(&p).unwrap_err().to_string();
        assert!(
            err.contains("model.test_views") && err.contains("`flip`"),
            "{err}"
        );
        let p = parse_params_yaml("/**: {ros__parameters: {}}", "/bevheight").unwrap();
        assert!(
            NodeConfig::from_params(&p)
                .unwrap()
                .detection
                .test_views
                .is_empty()
        );
    }

    #[test]
    fn single_camera_defaults_and_pose() {
        let p = parse_params_yaml(
            "/**: {ros__parameters: {camera: {pose: {x: 0, y: 0, z: 6.0, roll: 0, pitch: 12.0, yaw: 0}}}}",
            "/bevheight",
        )
        .unwrap();
        let c = NodeConfig::from_params(&p).unwrap();
        assert_eq!(c.road_frame, "road");
        assert_eq!(c.cameras.len(), 1);
        assert_eq!(c.cameras[0].topic("image"), "image");
        assert_eq!(c.cameras[0].initial_pose.len(), 6);
    }

    #[test]
    fn several_cameras_are_prefixed_and_partial_pose_refused() {
        let p = parse_params_yaml(
            "/**: {ros__parameters: {cameras: [north, south], north: {camera_frame: n_optical}}}",
            "/bevheight",
        )
        .unwrap();
        let c = NodeConfig::from_params(&p).unwrap();
        assert_eq!(
            c.cameras[0].topic("image/compressed"),
            "north/image/compressed"
        );
        assert_eq!(c.cameras[0].param("camera.pose.x"), "north.camera.pose.x");
        assert_eq!(c.cameras[0].camera_frame.as_deref(), Some("n_optical"));
        assert_eq!(c.cameras[1].camera_frame, None);
        let p = parse_params_yaml(
            "/**: {ros__parameters: {camera: {pose: {pitch: 12.0}}}}",
            "/bevheight",
        )
        .unwrap();
        let e = NodeConfig::from_params(&p).unwrap_err().to_string();
        assert!(e.contains("missing camera.pose.x"), "{e}");
        let p =
            parse_params_yaml("/**: {ros__parameters: {image_reliability: fast}}", "/n").unwrap();
        assert!(NodeConfig::from_params(&p).is_err());
    }

    #[test]
    fn the_shipped_sample_parameter_files_are_valid() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/config");
        let one = crate::ros::params::load_params_file(
            std::path::Path::new(&format!("{dir}/bevheight.param.yaml")),
            "/bevheight",
        )
        .unwrap();
        let c = NodeConfig::from_params(&one).unwrap();
        assert_eq!(c.cameras.len(), 1);
        assert!(c.cameras[0].calibration_file.is_some());
        // It runs on a fresh clone: its model is the embedded one.
        let step = crate::ros::detector_step::load(&c).expect("the sample's model loads");
        assert!(step.class_names().len() > 1);
        let four = crate::ros::params::load_params_file(
            std::path::Path::new(&format!("{dir}/bevheight_4cam.param.yaml")),
            "/intersection/bevheight",
        )
        .unwrap();
        let c = NodeConfig::from_params(&four).unwrap();
        let names: Vec<&str> = c.cameras.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["north", "east", "south", "west"]);
        assert_eq!(
            c.cameras[2].camera_frame.as_deref(),
            Some("south_camera_optical")
        );
    }
}
