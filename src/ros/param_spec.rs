//! Every parameter the node reads, declared once: name, type, default, unit and meaning, range,
//! whether it may change at run time, whether each camera has its own.
//!
//! The table drives the refusal of unknown parameters ([`check_known`]: a misspelled key is
//! named with the closest valid one) and the JSON schema of the parameter file
//! ([`json_schema`], committed as `config/bevheight.schema.json`, as Autoware ships one per
//! node).

use serde_json::{Map, Value, json};

use super::params::{ParamMap, ParamsError};

/// The type of a parameter's value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamKind {
    /// `true` / `false`.
    Bool,
    /// A floating-point number (an integer is accepted too).
    Double,
    /// Text.
    String,
    /// A list of texts.
    StringArray,
}

/// One parameter of the node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamSpec {
    /// Dotted name (`model.preset`); for a per-camera parameter, the name after `<cam>.`.
    pub name: &'static str,
    /// Value type.
    pub kind: ParamKind,
    /// Default as JSON text (`"0.3"`, `"\"road\""`), `None` when there is none.
    pub default: Option<&'static str>,
    /// What it does, with its unit.
    pub description: &'static str,
    /// Inclusive numeric bounds.
    pub range: Option<(f64, f64)>,
    /// The allowed values of a text parameter.
    pub choices: &'static [&'static str],
    /// May change while the node runs (`ros2 param set`).
    pub dynamic: bool,
    /// Each camera of `cameras` has its own (`<cam>.name`).
    pub per_camera: bool,
}

const fn spec(name: &'static str, kind: ParamKind, description: &'static str) -> ParamSpec {
    ParamSpec {
        name,
        kind,
        default: None,
        description,
        range: None,
        choices: &[],
        dynamic: false,
        per_camera: false,
    }
}

impl ParamSpec {
    const fn default(mut self, json: &'static str) -> Self {
        self.default = Some(json);
        self
    }
    const fn range(mut self, lower: f64, upper: f64) -> Self {
        self.range = Some((lower, upper));
        self
    }
    const fn choices(mut self, values: &'static [&'static str]) -> Self {
        self.choices = values;
        self
    }
    const fn camera(mut self) -> Self {
        self.per_camera = true;
        self
    }
    const fn dynamic(mut self) -> Self {
        self.dynamic = true;
        self
    }
}

use ParamKind::{Bool, Double, String as Text, StringArray};

/// Every parameter of the node.
pub const PARAMS: &[ParamSpec] = &[
    spec(
        "model.preset",
        Text,
        "model preset: a shipped name or a preset YAML path",
    )
    .default("\"bevheight_golden_small\""),
    spec(
        "model.weights",
        Text,
        "weights: a .bpk package (bevheight import), an official .safetensors or a .ckpt; \
         empty = none",
    )
    .default("\"\""),
    spec(
        "model.random_weights",
        Bool,
        "run without weights on purpose (tests only)",
    )
    .default("false"),
    spec(
        "model.backend",
        Text,
        "compute backend: flex (CPU); wgpu / cuda when built in",
    )
    .default("\"flex\"")
    .choices(&["flex", "wgpu", "cuda"]),
    spec(
        "model.test_views",
        StringArray,
        "extra test-time passes averaged with each frame's: flip, shift=DX,DY (input pixels) or \
         flip+shift=DX,DY; one network pass each",
    )
    .default("[]"),
    spec(
        "road_frame",
        Text,
        "frame the boxes are published in; TF lookups road_frame ← camera",
    )
    .default("\"road\""),
    spec(
        "score_threshold",
        Double,
        "boxes scoring below are not published (score, 0–1)",
    )
    .default("0.3")
    .range(0.0, 1.0),
    spec(
        "diagnostics_period_s",
        Double,
        "period of /diagnostics, seconds",
    )
    .default("1.0")
    .range(0.001, 3600.0),
    spec(
        "max_frame_age_s",
        Double,
        "frames older than this when inference is free are dropped, seconds; 0 = never",
    )
    .default("0.0")
    .range(0.0, 3600.0),
    spec(
        "calibration_sync_timeout_s",
        Double,
        "how long a frame waits for the camera_info and TF of its stamp, seconds; then it runs \
         with the newest calibration; 0 = never wait",
    )
    .default("0.2")
    .range(0.0, 10.0),
    spec(
        "image_reliability",
        Text,
        "reliability of the image readers: best_effort matches every publisher, reliable only \
         reliable ones",
    )
    .default("\"best_effort\"")
    .choices(&["best_effort", "reliable"]),
    spec(
        "image_transport",
        Text,
        "which image stream each camera subscribes to: raw (image), compressed \
         (image/compressed) or both; as image_transport's subscriber parameter",
    )
    .default("\"raw\"")
    .choices(&["raw", "compressed", "both"]),
    spec(
        "cameras",
        StringArray,
        "names of several cameras (letters, digits, _); empty = one camera, unprefixed",
    )
    .default("[]"),
    spec(
        "use_sim_time",
        Bool,
        "run on /clock (rosgraph_msgs/Clock, e.g. from a replayed bag) instead of the wall \
         clock: latency, frame age and diagnostics stamps follow it",
    )
    .default("false"),
    spec(
        "output_format",
        Text,
        "what each camera publishes: vision_msgs (vision_msgs/Detection3DArray on detections), \
         autoware (autoware_perception_msgs/DetectedObjects on objects) or both",
    )
    .default("\"vision_msgs\"")
    .choices(&["vision_msgs", "autoware", "both"]),
    spec(
        "publish_camera_tf",
        Bool,
        "broadcast each camera's pose on /tf_static (road_frame ← camera_frame) while it comes \
         from parameters or a calibration file; never a pose that came from TF",
    )
    .default("true"),
    spec(
        "camera_frame",
        Text,
        "camera optical frame for TF; empty = the image's frame_id",
    )
    .default("\"\"")
    .camera(),
    spec(
        "calibration.file",
        Text,
        "start-up calibration file (any calib format); empty = none",
    )
    .default("\"\"")
    .camera(),
    spec(
        "calibration.precedence.intrinsics",
        StringArray,
        "sources of the intrinsics, first present wins (camera_info, file)",
    )
    .default("[\"camera_info\", \"file\"]")
    .camera(),
    spec(
        "calibration.precedence.extrinsics",
        StringArray,
        "sources of the pose, first present wins (parameters, tf, file)",
    )
    .default("[\"parameters\", \"tf\", \"file\"]")
    .camera(),
    spec(
        "health.min_rate_hz",
        Double,
        "lowest expected input rate, Hz (WARN below it, less the tolerance); 0 = no bound",
    )
    .default("0.0")
    .range(0.0, 1000.0)
    .camera(),
    spec(
        "health.max_rate_hz",
        Double,
        "highest expected input rate, Hz (WARN above it, plus the tolerance); 0 = no bound",
    )
    .default("0.0")
    .range(0.0, 1000.0)
    .camera(),
    spec(
        "health.rate_tolerance",
        Double,
        "fraction the input rate may pass a bound before WARN (0.1 = 10 %)",
    )
    .default("0.1")
    .range(0.0, 1.0)
    .camera(),
    spec(
        "health.stall_periods",
        Double,
        "ERROR when frames arrive but nothing is published for this many expected periods \
         (the longest of the input period, the recent latency and 1 / min_rate_hz)",
    )
    .default("10.0")
    .range(1.0, 1000.0)
    .camera(),
    spec(
        "health.stall_min_s",
        Double,
        "the stall ERROR never comes sooner than this, seconds (the first frames load the model)",
    )
    .default("2.0")
    .range(0.0, 3600.0)
    .camera(),
    spec(
        "camera.pose.x",
        Double,
        "camera position x in the road frame, metres",
    )
    .camera()
    .dynamic(),
    spec(
        "camera.pose.y",
        Double,
        "camera position y in the road frame, metres",
    )
    .camera()
    .dynamic(),
    spec(
        "camera.pose.z",
        Double,
        "camera height above the road plane, metres",
    )
    .camera()
    .dynamic(),
    spec("camera.pose.roll", Double, "camera roll, degrees")
        .camera()
        .dynamic(),
    spec(
        "camera.pose.pitch",
        Double,
        "camera pitch, degrees; positive looks down",
    )
    .camera()
    .dynamic(),
    spec(
        "camera.pose.yaw",
        Double,
        "camera yaw about the road's +z, degrees",
    )
    .camera()
    .dynamic(),
];

/// The spec of a full parameter name (`score_threshold`, `north.camera.pose.z`) for these
/// cameras, with the camera's name for a per-camera one.
pub fn lookup<'a>(name: &'a str, cameras: &[String]) -> Option<(&'static ParamSpec, &'a str)> {
    let (camera, rest) = match name.split_once('.') {
        Some((cam, rest)) if cameras.iter().any(|c| c == cam) => (cam, rest),
        _ => ("", name),
    };
    PARAMS
        .iter()
        .find(|s| s.name == rest && (camera.is_empty() || s.per_camera))
        .map(|s| (s, camera))
}

/// Every valid full name for these cameras (per-camera names prefixed when `cameras` is set).
pub fn valid_names(cameras: &[String]) -> Vec<String> {
    let mut out = Vec::new();
    for s in PARAMS {
        if s.per_camera && !cameras.is_empty() {
            out.extend(cameras.iter().map(|c| format!("{c}.{}", s.name)));
        } else {
            out.push(s.name.to_string());
        }
    }
    out
}

/// Refuses a parameter the node does not know, naming it and the closest valid name.
///
/// # Errors
/// [`ParamsError::Unknown`] for the first unknown name.
pub fn check_known(params: &ParamMap, cameras: &[String]) -> Result<(), ParamsError> {
    let valid = valid_names(cameras);
    for name in params.keys() {
        if !valid.iter().any(|v| v == name) {
            let closest = valid
                .iter()
                .min_by(|a, b| {
                    strsim::damerau_levenshtein(name, a).cmp(&strsim::damerau_levenshtein(name, b))
                })
                .cloned()
                .unwrap_or_default();
            return Err(ParamsError::Unknown {
                name: name.clone(),
                closest,
            });
        }
    }
    Ok(())
}

/// The JSON schema (draft-07) of a parameter file of this node: `/**` (or any node name) →
/// `ros__parameters` → the parameters, nested by their dotted names; per-camera blocks under
/// any other key (each camera's name). Unknown keys are refused (`additionalProperties`).
pub fn json_schema() -> Value {
    let mut node = Map::new();
    let mut camera = Map::new();
    for s in PARAMS {
        insert(&mut node, s.name, property(s));
        if s.per_camera {
            insert(&mut camera, s.name, property(s));
        }
    }
    // A camera block is any other key (JSON Schema applies `properties` and
    // `patternProperties` together, so the pattern leaves the node's own names out).
    let own: Vec<String> = node.keys().map(|k| regex_escape(k)).collect();
    let camera_key = format!("^(?!({})$)[A-Za-z0-9_]+$", own.join("|"));
    let mut node = close(Value::Object(node));
    node["patternProperties"] = json!({ camera_key: {"$ref": "#/definitions/camera"} });
    json!({
        "$schema": "http://json-schema.org/draft-07/schema#",
        "title": "Parameters for the bevheight node",
        "description": "Generated from src/ros/param_spec.rs (bevheight node --print-param-schema).",
        "type": "object",
        "definitions": {
            "bevheight": node,
            "camera": close(Value::Object(camera)),
        },
        "additionalProperties": {
            "type": "object",
            "properties": {
                "ros__parameters": {"$ref": "#/definitions/bevheight"}
            },
            "required": ["ros__parameters"],
            "additionalProperties": false
        }
    })
}

/// `name` with the regex metacharacters it could hold escaped (names are `[A-Za-z0-9_]`).
fn regex_escape(name: &str) -> String {
    name.chars()
        .flat_map(|c| {
            let escape = !(c.is_ascii_alphanumeric() || c == '_');
            escape.then_some('\\').into_iter().chain(std::iter::once(c))
        })
        .collect()
}

/// The schema of one parameter's value.
fn property(s: &ParamSpec) -> Value {
    let mut p = match s.kind {
        Bool => json!({"type": "boolean"}),
        Double => json!({"type": "number"}),
        Text => json!({"type": "string"}),
        StringArray => json!({"type": "array", "items": {"type": "string"}}),
    };
    let mut description = s.description.to_string();
    if s.dynamic {
        description.push_str(" (may change at run time)");
    }
    p["description"] = Value::String(description);
    if let Some(default) = s.default {
        p["default"] = serde_json::from_str(default).expect("invariant: defaults are JSON");
    }
    if let Some((lower, upper)) = s.range {
        p["minimum"] = json!(lower);
        p["maximum"] = json!(upper);
    }
    if !s.choices.is_empty() {
        p["enum"] = json!(s.choices);
    }
    p
}

/// Puts `value` at the dotted `name` inside nested `properties` maps.
fn insert(map: &mut Map<String, Value>, name: &str, value: Value) {
    match name.split_once('.') {
        None => {
            map.insert(name.to_string(), value);
        }
        Some((head, rest)) => {
            let child = map
                .entry(head.to_string())
                .or_insert_with(|| Value::Object(Map::new()));
            let Value::Object(child) = child else {
                unreachable!("invariant: no parameter is both a value and a group")
            };
            insert(child, rest, value);
        }
    }
}

/// Turns a nested map of properties into `{"type": "object", "properties": …,
/// "additionalProperties": false}` at every level.
fn close(tree: Value) -> Value {
    let Value::Object(map) = tree else {
        return tree;
    };
    if map.get("type").is_some_and(Value::is_string) {
        return Value::Object(map);
    }
    let properties: Map<String, Value> = map.into_iter().map(|(k, v)| (k, close(v))).collect();
    json!({"type": "object", "properties": properties, "additionalProperties": false})
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::live::ParamValue;

    #[test]
    fn a_misspelled_key_is_named_with_the_closest_valid_one() {
        let mut p = ParamMap::new();
        p.insert("score_treshold".into(), ParamValue::Double(0.3));
        let err = check_known(&p, &[]).unwrap_err().to_string();
        assert!(
            err.contains("score_treshold") && err.contains("score_threshold"),
            "{err}"
        );
        let cams = ["north".to_string()];
        let mut p = ParamMap::new();
        p.insert("north.camera.pose.pich".into(), ParamValue::Double(1.0));
        let err = check_known(&p, &cams).unwrap_err().to_string();
        assert!(err.contains("north.camera.pose.pitch"), "{err}");
        let mut p = ParamMap::new();
        p.insert("north.camera_frame".into(), ParamValue::String("n".into()));
        p.insert("score_threshold".into(), ParamValue::Double(0.3));
        assert!(check_known(&p, &cams).is_ok());
        assert!(
            check_known(&p, &[]).is_err(),
            "a camera block without cameras: [north]"
        );
    }

    #[test]
    fn the_schema_nests_dotted_names_and_refuses_unknown_keys() {
        let s = json_schema();
        let node = &s["definitions"]["bevheight"];
        assert_eq!(node["additionalProperties"], false);
        let threshold = &node["properties"]["score_threshold"];
        assert_eq!(threshold["maximum"], 1.0);
        assert_eq!(threshold["default"], 0.3);
        let pitch = &s["definitions"]["camera"]["properties"]["camera"]["properties"]["pose"]["properties"]
            ["pitch"];
        assert_eq!(pitch["type"], "number");
        assert_eq!(
            node["properties"]["image_reliability"]["enum"],
            json!(["best_effort", "reliable"])
        );
    }
}
