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
//! | `image_transport` | `raw` | the image stream each camera subscribes to: `raw` (`image`), `compressed` (`image/compressed`) or `both` |
//! | `use_sim_time` | `false` | run on `/clock` (latency, frame age, diagnostics stamps) |
//! | `output_format` | `vision_msgs` | `vision_msgs` (`detections`), `autoware` (`objects`: `autoware_perception_msgs/DetectedObjects`) or `both` |
//! | `publish_camera_tf` | `true` | the cameras' poses from parameters or a file on `/tf_static` |
//! | `cameras` | `[]` | names of several cameras; empty = one camera, unprefixed |
//! | `[<cam>.]camera_frame` | `""` | camera optical frame for TF; empty = the image's `frame_id` |
//! | `[<cam>.]calibration.file` | `""` | calibration file (any `calib` format) |
//! | `[<cam>.]calibration.precedence.intrinsics` | `[camera_info, file]` | first present wins |
//! | `[<cam>.]calibration.precedence.extrinsics` | `[parameters, tf, file]` | first present wins |
//! | `[<cam>.]camera.pose.{x,y,z,roll,pitch,yaw}` | — | camera pose (m, deg), dynamic |
//! | `[<cam>.]health.{min,max}_rate_hz` | `0` | expected input rate bounds (0 = none); WARN outside them ± `health.rate_tolerance` (0.1) |
//! | `[<cam>.]health.stall_periods` | `10` | ERROR when frames arrive but nothing is published for this many expected periods (at least `health.stall_min_s`, 2 s) |
//!
//! Topics of a camera (relative, so they follow the namespace and `-r` remaps): `image`,
//! `image/compressed`, `camera_info`, `detections`, `label_info`, `markers`,
//! `debug/processing_time/<stage>_ms`, `debug/pipeline_latency_ms`; with several cameras each is
//! prefixed by `<cam>/`. `/tf`, `/tf_static`, `/diagnostics` are shared.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::params::{ParamMap, ParamsError};
use crate::live::pose_params::POSE_NAMES;
use crate::live::{HealthConfig, ParamValue, Precedence};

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
    /// What its health check expects (`health.*`).
    pub health: HealthConfig,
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
    /// The image readers' reliability.
    pub image_reliability: ImageReliability,
    /// Which image stream each camera subscribes to.
    pub image_transport: ImageTransport,
    /// Run on `/clock` (`use_sim_time`) instead of the wall clock.
    pub use_sim_time: bool,
    /// Broadcast the cameras' own poses (from parameters or a file) on `/tf_static`.
    pub publish_camera_tf: bool,
    /// What each camera publishes its boxes as.
    pub output_format: OutputFormat,
    /// The cameras.
    pub cameras: Vec<CameraConfig>,
}

/// How the image readers match publishers (`image_reliability`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImageReliability {
    /// Best effort: matches every publisher (the sensor-data default).
    #[default]
    BestEffort,
    /// Reliable: matches only reliable publishers.
    Reliable,
}

impl ImageReliability {
    /// True for [`ImageReliability::Reliable`].
    pub fn is_reliable(self) -> bool {
        self == Self::Reliable
    }

    /// The parameter's value.
    pub fn name(self) -> &'static str {
        match self {
            Self::BestEffort => "best_effort",
            Self::Reliable => "reliable",
        }
    }
}

/// Which image stream a camera subscribes to (`image_transport`), as image_transport's
/// subscriber parameter: a driver that publishes both streams then sends only the one chosen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImageTransport {
    /// `image` (`sensor_msgs/Image`).
    #[default]
    Raw,
    /// `image/compressed` (`sensor_msgs/CompressedImage`).
    Compressed,
    /// Both streams (tests, or two publishers of one camera).
    Both,
}

impl ImageTransport {
    /// True when `image` is subscribed.
    pub fn raw(self) -> bool {
        self != Self::Compressed
    }

    /// True when `image/compressed` is subscribed.
    pub fn compressed(self) -> bool {
        self != Self::Raw
    }

    /// The parameter's value.
    pub fn name(self) -> &'static str {
        match self {
            Self::Raw => "raw",
            Self::Compressed => "compressed",
            Self::Both => "both",
        }
    }
}

/// What each camera publishes its boxes as (`output_format`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OutputFormat {
    /// `vision_msgs/Detection3DArray` on `detections`.
    #[default]
    VisionMsgs,
    /// `autoware_perception_msgs/DetectedObjects` on `objects`.
    Autoware,
    /// Both.
    Both,
}

impl OutputFormat {
    /// True when `detections` is published.
    pub fn vision_msgs(self) -> bool {
        self != Self::Autoware
    }

    /// True when `objects` is published.
    pub fn autoware(self) -> bool {
        self != Self::VisionMsgs
    }

    /// The parameter's value.
    pub fn name(self) -> &'static str {
        match self {
            Self::VisionMsgs => "vision_msgs",
            Self::Autoware => "autoware",
            Self::Both => "both",
        }
    }
}

/// The parameter tree as serde reads it: every field has the default of
/// [`super::param_spec::PARAMS`]; the camera keys are read by [`CameraParams`].
#[derive(Debug, Deserialize)]
#[serde(default)]
struct Params {
    model: ModelParams,
    road_frame: String,
    score_threshold: f64,
    diagnostics_period_s: f64,
    max_frame_age_s: f64,
    calibration_sync_timeout_s: f64,
    image_reliability: ImageReliability,
    image_transport: ImageTransport,
    use_sim_time: bool,
    publish_camera_tf: bool,
    output_format: OutputFormat,
    cameras: Vec<String>,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            model: ModelParams::default(),
            road_frame: "road".into(),
            score_threshold: 0.3,
            diagnostics_period_s: 1.0,
            max_frame_age_s: 0.0,
            calibration_sync_timeout_s: 0.2,
            image_reliability: ImageReliability::default(),
            image_transport: ImageTransport::default(),
            use_sim_time: false,
            publish_camera_tf: true,
            output_format: OutputFormat::default(),
            cameras: Vec::new(),
        }
    }
}

/// `model.*`.
#[derive(Debug, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct ModelParams {
    preset: String,
    weights: String,
    random_weights: bool,
    #[serde(deserialize_with = "from_text")]
    backend: crate::detector::Backend,
    #[serde(deserialize_with = "from_texts")]
    test_views: Vec<crate::detector::TestView>,
}

impl Default for ModelParams {
    fn default() -> Self {
        Self {
            preset: DEFAULT_PRESET.into(),
            weights: String::new(),
            random_weights: false,
            backend: crate::detector::Backend::Flex,
            test_views: Vec::new(),
        }
    }
}

/// One camera's keys (`camera_frame`, `calibration.*`, `camera.pose.*`), at the top level for
/// the single camera or under each name of `cameras`.
#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct CameraParams {
    camera_frame: String,
    calibration: CalibrationParams,
    camera: PoseParams,
    health: HealthParams,
}

/// `health.*`: the expected input rate and the stall limit (see [`HealthConfig`]).
#[derive(Debug, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct HealthParams {
    min_rate_hz: f64,
    max_rate_hz: f64,
    rate_tolerance: f64,
    stall_periods: f64,
    stall_min_s: f64,
}

impl Default for HealthParams {
    fn default() -> Self {
        let d = HealthConfig::default();
        Self {
            min_rate_hz: d.min_rate_hz,
            max_rate_hz: d.max_rate_hz,
            rate_tolerance: d.rate_tolerance,
            stall_periods: d.stall_periods,
            stall_min_s: d.stall_min_s,
        }
    }
}

/// `calibration.*`.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct CalibrationParams {
    file: String,
    precedence: PrecedenceParams,
}

/// `calibration.precedence.*`: source names, first present wins.
#[derive(Debug, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct PrecedenceParams {
    intrinsics: Vec<String>,
    extrinsics: Vec<String>,
}

impl Default for PrecedenceParams {
    fn default() -> Self {
        let names = |v: &[crate::live::Source]| v.iter().map(|s| s.name().to_owned()).collect();
        let d = Precedence::default();
        Self {
            intrinsics: names(&d.intrinsics),
            extrinsics: names(&d.extrinsics),
        }
    }
}

/// `camera.pose.*`: all six or none.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct PoseParams {
    pose: PoseValues,
}

/// The six pose values (metres, degrees).
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct PoseValues {
    x: Option<f64>,
    y: Option<f64>,
    z: Option<f64>,
    roll: Option<f64>,
    pitch: Option<f64>,
    yaw: Option<f64>,
}

impl PoseValues {
    /// `(camera.pose.<name>, value)` for the values given, in [`POSE_NAMES`] order.
    fn given(&self) -> Vec<(String, ParamValue)> {
        let values = [self.x, self.y, self.z, self.roll, self.pitch, self.yaw];
        POSE_NAMES
            .iter()
            .zip(values)
            .filter_map(|(n, v)| v.map(|v| ((*n).to_owned(), ParamValue::Double(v))))
            .collect()
    }
}

/// A value parsed from its text form (`FromStr`), its error kept.
fn from_text<'de, D, T>(d: D) -> Result<T, D::Error>
where
    D: serde::Deserializer<'de>,
    T: std::str::FromStr,
    T::Err: std::fmt::Display,
{
    let text = String::deserialize(d)?;
    text.parse()
        .map_err(|e| serde::de::Error::custom(format!("{text:?}: {e}")))
}

/// A list of values parsed from their text forms.
fn from_texts<'de, D, T>(d: D) -> Result<Vec<T>, D::Error>
where
    D: serde::Deserializer<'de>,
    T: std::str::FromStr,
    T::Err: std::fmt::Display,
{
    Vec::<String>::deserialize(d)?
        .iter()
        .map(|t| t.parse().map_err(serde::de::Error::custom))
        .collect()
}

/// The flat parameters as the nested tree of the parameter file (`a.b: v` → `a: {b: v}`).
fn tree(p: &ParamMap) -> serde_yaml::Value {
    use serde_yaml::{Mapping, Value};
    fn value(v: &ParamValue) -> Option<Value> {
        Some(match v {
            ParamValue::NotSet => return None,
            ParamValue::Bool(b) => Value::Bool(*b),
            ParamValue::Integer(i) => Value::from(*i),
            ParamValue::Double(d) => Value::from(*d),
            ParamValue::String(s) => Value::String(s.clone()),
            ParamValue::ByteArray(b) => b.iter().map(|x| Value::from(*x)).collect(),
            ParamValue::BoolArray(b) => b.iter().map(|x| Value::Bool(*x)).collect(),
            ParamValue::IntegerArray(i) => i.iter().map(|x| Value::from(*x)).collect(),
            ParamValue::DoubleArray(d) => d.iter().map(|x| Value::from(*x)).collect(),
            ParamValue::StringArray(s) => s.iter().map(|x| Value::String(x.clone())).collect(),
        })
    }
    let mut root = Mapping::new();
    for (name, v) in p {
        let Some(v) = value(v) else { continue };
        let mut parts: Vec<&str> = name.split('.').collect();
        let last = parts.pop().unwrap_or_default();
        let mut map = &mut root;
        for part in parts {
            let entry = map
                .entry(Value::String(part.to_owned()))
                .or_insert_with(|| Value::Mapping(Mapping::new()));
            if !entry.is_mapping() {
                *entry = Value::Mapping(Mapping::new());
            }
            map = entry
                .as_mapping_mut()
                .expect("invariant: made a mapping just above");
        }
        map.insert(Value::String(last.to_owned()), v);
    }
    Value::Mapping(root)
}

/// Deserialises `T` from `tree`, errors naming the parameter (`model.test_views[0]`).
fn read<T: serde::de::DeserializeOwned>(
    tree: serde_yaml::Value,
    prefix: &str,
) -> Result<T, ParamsError> {
    serde_path_to_error::deserialize(tree).map_err(|e| {
        let path = e.path().to_string();
        let name = match (prefix.is_empty(), path.as_str()) {
            (true, _) => path.clone(),
            (false, ".") => prefix.to_owned(),
            (false, _) => format!("{prefix}.{path}"),
        };
        ParamsError::Value {
            name,
            reason: e.into_inner().to_string(),
        }
    })
}

/// Checks every number against its declared range ([`super::param_spec::PARAMS`]).
fn check_ranges(p: &ParamMap, cameras: &[String]) -> Result<(), ParamsError> {
    for (name, v) in p {
        let (Some((spec, _)), Some(x)) = (super::param_spec::lookup(name, cameras), v.as_f64())
        else {
            continue;
        };
        if let Some((lower, upper)) = spec.range
            && !(x.is_finite() && (lower..=upper).contains(&x))
        {
            return Err(ParamsError::Value {
                name: name.clone(),
                reason: format!("{x} is not in [{lower}, {upper}]"),
            });
        }
    }
    Ok(())
}

impl NodeConfig {
    /// Reads the configuration from the node's parameters: unknown names refused with the
    /// closest valid one, every value deserialised into its type, numbers checked against
    /// their declared ranges.
    ///
    /// # Errors
    /// [`ParamsError`] naming the parameter and what is wrong.
    pub fn from_params(p: &ParamMap) -> Result<Self, ParamsError> {
        let bad = |name: &str, reason: String| ParamsError::Value {
            name: name.to_owned(),
            reason,
        };
        let listed = match p.get("cameras") {
            Some(ParamValue::StringArray(names)) => names.clone(),
            _ => Vec::new(),
        };
        super::param_spec::check_known(p, &listed)?;
        check_ranges(p, &listed)?;
        let mut tree = tree(p);
        let params: Params = read(tree.clone(), "")?;
        let names = if params.cameras.is_empty() {
            vec![String::new()]
        } else {
            params.cameras.clone()
        };
        let mut cameras = Vec::new();
        for name in names {
            if !name.is_empty() && !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                return Err(bad(
                    "cameras",
                    format!("camera name {name:?} must be letters, digits or _"),
                ));
            }
            let block = if name.is_empty() {
                tree.clone()
            } else {
                tree.as_mapping_mut()
                    .and_then(|m| m.remove(name.as_str()))
                    .unwrap_or(serde_yaml::Value::Null)
            };
            let block = if block.is_null() {
                serde_yaml::Value::Mapping(serde_yaml::Mapping::new())
            } else {
                block
            };
            let c: CameraParams = read(block, &name)?;
            let mut cam = CameraConfig {
                name,
                camera_frame: (!c.camera_frame.is_empty()).then_some(c.camera_frame),
                calibration_file: opt_path(c.calibration.file),
                precedence: Precedence::default(),
                initial_pose: c.camera.pose.given(),
                health: HealthConfig {
                    min_rate_hz: c.health.min_rate_hz,
                    max_rate_hz: c.health.max_rate_hz,
                    rate_tolerance: c.health.rate_tolerance,
                    stall_periods: c.health.stall_periods,
                    stall_min_s: c.health.stall_min_s,
                },
            };
            let h = &cam.health;
            if h.max_rate_hz > 0.0 && h.min_rate_hz > h.max_rate_hz {
                return Err(bad(
                    &cam.param("health.min_rate_hz"),
                    format!(
                        "{} Hz is above health.max_rate_hz {} Hz; give min <= max (0 = no bound)",
                        h.min_rate_hz, h.max_rate_hz
                    ),
                ));
            }
            let order = &c.calibration.precedence;
            let pi: Vec<&str> = order.intrinsics.iter().map(String::as_str).collect();
            let pe: Vec<&str> = order.extrinsics.iter().map(String::as_str).collect();
            cam.precedence = Precedence::from_names(&pi, &pe)
                .map_err(|r| bad(&cam.param("calibration.precedence"), r.reason))?;
            if !cam.initial_pose.is_empty() && cam.initial_pose.len() != POSE_NAMES.len() {
                let missing: Vec<String> = POSE_NAMES
                    .iter()
                    .filter(|n| !cam.initial_pose.iter().any(|(m, _)| m == *n))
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
            cameras.push(cam);
        }
        let m = params.model;
        Ok(Self {
            preset: PathBuf::from(m.preset),
            weights: opt_path(m.weights),
            random_weights: m.random_weights,
            backend: m.backend,
            detection: crate::detector::DetectionSettings::new(
                params.score_threshold as f32,
                m.test_views,
            ),
            road_frame: params.road_frame,
            diagnostics_period_s: params.diagnostics_period_s,
            max_frame_age_s: (params.max_frame_age_s > 0.0).then_some(params.max_frame_age_s),
            calibration_sync_timeout_s: params.calibration_sync_timeout_s,
            image_reliability: params.image_reliability,
            image_transport: params.image_transport,
            use_sim_time: params.use_sim_time,
            publish_camera_tf: params.publish_camera_tf,
            output_format: params.output_format,
            cameras,
        })
    }
}

fn opt_path(s: String) -> Option<PathBuf> {
    (!s.trim().is_empty()).then(|| PathBuf::from(s))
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
    fn values_of_the_wrong_type_or_range_are_named() {
        let read = |text: &str| {
            let p = parse_params_yaml(text, "/n").unwrap();
            NodeConfig::from_params(&p).unwrap_err().to_string()
        };
        let e = read("/**: {ros__parameters: {score_threshold: high}}");
        assert!(
            e.contains("score_threshold") && e.contains("invalid type"),
            "{e}"
        );
        let e = read("/**: {ros__parameters: {score_threshold: 1.5}}");
        assert!(e.contains("score_threshold: 1.5 is not in [0, 1]"), "{e}");
        let e = read("/**: {ros__parameters: {model: {backend: gpu}}}");
        assert!(e.contains("model.backend") && e.contains("gpu"), "{e}");
        let e = read("/**: {ros__parameters: {image_reliability: fast}}");
        assert!(
            e.contains("image_reliability") && e.contains("best_effort"),
            "{e}"
        );
        let e = read("/**: {ros__parameters: {cameras: [a], a: {camera_frame: 3}}}");
        assert!(e.contains("a.camera_frame"), "{e}");
        let p = parse_params_yaml(
            "/**: {ros__parameters: {image_reliability: reliable}}",
            "/n",
        )
        .unwrap();
        let c = NodeConfig::from_params(&p).unwrap();
        assert_eq!(c.image_reliability, ImageReliability::Reliable);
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
