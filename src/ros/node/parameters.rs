//! The node's ROS parameters: every setting declared (so `ros2 param get/list` show the values
//! in force), the validator of run-time sets (`camera.pose.*` goes through the camera's
//! calibration store; everything else is fixed at start) and the mirror that keeps
//! `camera.pose.*` reading the pose in effect. [`super::param_server`] serves them.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use ros2_client::{NodeOptions, ParameterValue};
use tracing::{info, warn};

use super::Shutdown;
use super::diagnostics::SharedInputs;
use super::param_server::{ParamServer, Validator};
use crate::calib::CameraPose;
use crate::live::pose_params::POSE_NAMES;
use crate::live::{CalibrationStore, ParamValue, Source};
use crate::ros::camera::{Camera, lock};
use crate::ros::config::{CameraConfig, NodeConfig};
use crate::ros::param_spec;
use crate::ros::params::ParamMap;

/// The node options: no rosout writer and no parameter services of ros2-client's (the node
/// has its own, [`super::endpoints`] and [`super::param_server`]).
pub(super) fn node_options() -> NodeOptions {
    NodeOptions::new()
        .enable_rosout(false)
        .start_parameter_services(false)
}

/// Every parameter with the value in force (the pose parameters unset until a pose is known).
pub(super) fn declared(
    params: &ParamMap,
    config: &NodeConfig,
    cameras: &[Arc<Camera>],
) -> BTreeMap<String, ParameterValue> {
    let mut declared = params.clone();
    // Every setting is a parameter, so `ros2 param get/list` show the values in force.
    for (name, value) in [
        (
            "model.preset",
            ParamValue::String(config.preset.display().to_string()),
        ),
        ("road_frame", ParamValue::String(config.road_frame.clone())),
        (
            "score_threshold",
            ParamValue::Double(f64::from(config.detection.score_threshold)),
        ),
        (
            "diagnostics_period_s",
            ParamValue::Double(config.diagnostics_period_s),
        ),
        (
            "max_frame_age_s",
            ParamValue::Double(config.max_frame_age_s.unwrap_or(0.0)),
        ),
        (
            "calibration_sync_timeout_s",
            ParamValue::Double(config.calibration_sync_timeout_s),
        ),
        (
            "image_reliability",
            ParamValue::String(config.image_reliability.name().into()),
        ),
        ("use_sim_time", ParamValue::Bool(config.use_sim_time)),
        (
            "output_format",
            ParamValue::String(config.output_format.name().into()),
        ),
        (
            "publish_camera_tf",
            ParamValue::Bool(config.publish_camera_tf),
        ),
        (
            "image_transport",
            ParamValue::String(config.image_transport.name().into()),
        ),
    ] {
        declared.entry(name.to_owned()).or_insert(value);
    }
    for cam in cameras {
        for pose in POSE_NAMES {
            declared
                .entry(cam.config.param(pose))
                .or_insert(ParamValue::NotSet);
        }
    }
    // Every other declared parameter at its default (the value in force when not given).
    let cameras: Vec<String> = config
        .cameras
        .iter()
        .map(|c| c.name.clone())
        .filter(|n| !n.is_empty())
        .collect();
    for name in param_spec::valid_names(&cameras) {
        if declared.contains_key(&name) {
            continue;
        }
        let default = param_spec::lookup(&name, &cameras)
            .and_then(|(spec, _)| spec.default)
            .and_then(|json| serde_json::from_str::<serde_json::Value>(json).ok())
            .and_then(|v| param_from_json(&v));
        if let Some(v) = default {
            declared.insert(name, v);
        }
    }
    declared
        .iter()
        .map(|(name, value)| (name.clone(), from_param(value)))
        .collect()
}

/// The pose a camera's `camera.pose.*` read: the values set when the pose comes from
/// parameters, else the pose of the calibration in effect (TF or the file).
fn effective_pose(cam: &Camera) -> Option<CameraPose> {
    if cam.store.status().extrinsics_source == Some(Source::Parameters)
        && let Some(pose) = cam.store.pose_parameters()
    {
        return Some(pose);
    }
    cam.store.current().map(|g| g.calibration.extrinsics.pose())
}

/// How often the pose parameters are brought up to the pose in effect.
const MIRROR_PERIOD: std::time::Duration = std::time::Duration::from_millis(100);

/// Keeps every camera's `camera.pose.*` at the pose in effect, whatever its source, until
/// `shutdown`.
pub(super) async fn mirror_poses(
    server: Arc<ParamServer>,
    cameras: Vec<Arc<Camera>>,
    shutdown: Shutdown,
) {
    let mut tick = tokio::time::interval(MIRROR_PERIOD);
    while !shutdown.is_set() {
        tick.tick().await;
        let mut values = Vec::new();
        for cam in &cameras {
            let Some(p) = effective_pose(cam) else {
                continue;
            };
            let v = [p.x, p.y, p.z, p.roll_deg, p.pitch_deg, p.yaw_deg];
            for (name, x) in POSE_NAMES.iter().zip(v) {
                values.push((cam.config.param(name), ParameterValue::Double(x)));
            }
        }
        server.mirror(&values);
    }
}

/// A declared default (JSON) as a parameter value.
fn param_from_json(v: &serde_json::Value) -> Option<ParamValue> {
    use serde_json::Value;
    Some(match v {
        Value::Bool(b) => ParamValue::Bool(*b),
        Value::Number(n) => ParamValue::Double(n.as_f64()?),
        Value::String(s) => ParamValue::String(s.clone()),
        Value::Array(items) => ParamValue::StringArray(
            items
                .iter()
                .map(|i| i.as_str().map(str::to_owned))
                .collect::<Option<_>>()?,
        ),
        _ => return None,
    })
}

fn from_param(v: &ParamValue) -> ParameterValue {
    match v {
        ParamValue::NotSet => ParameterValue::NotSet,
        ParamValue::Bool(b) => ParameterValue::Boolean(*b),
        ParamValue::Integer(i) => ParameterValue::Integer(*i),
        ParamValue::Double(d) => ParameterValue::Double(*d),
        ParamValue::String(s) => ParameterValue::String(s.clone()),
        ParamValue::ByteArray(b) => ParameterValue::ByteArray(b.clone()),
        ParamValue::BoolArray(b) => ParameterValue::BooleanArray(b.clone()),
        ParamValue::IntegerArray(i) => ParameterValue::IntegerArray(i.clone()),
        ParamValue::DoubleArray(d) => ParameterValue::DoubleArray(d.clone()),
        ParamValue::StringArray(s) => ParameterValue::StringArray(s.clone()),
    }
}

/// The parameter validator: `camera.pose.*` sets go to the camera's store (refused with its
/// reason, the old calibration staying in force); everything else is fixed at start.
pub(super) fn validator(
    cameras: &[Arc<Camera>],
    shared_inputs: Arc<Mutex<SharedInputs>>,
) -> Validator {
    let cameras: Vec<(CameraConfig, Arc<CalibrationStore>)> = cameras
        .iter()
        .map(|c| (c.config.clone(), Arc::clone(&c.store)))
        .collect();
    Box::new(move |name, value| {
        for (cam, store) in &cameras {
            for pose in POSE_NAMES {
                if name == cam.param(pose) {
                    let r = store
                        .set_pose_parameters(&[(pose, crate::ros::params::from_ros_value(value))]);
                    return if r.successful {
                        info!("{}: {name} = {value:?} accepted", cam.label());
                        Ok(())
                    } else {
                        warn!("{}: {name} = {value:?} refused: {}", cam.label(), r.reason);
                        lock(&shared_inputs).refuse("parameter_refused");
                        Err(r.reason)
                    };
                }
            }
        }
        Err(format!(
            "parameter {name} is fixed while the node runs (only camera.pose.* is dynamic); \
             restart the node with the new value"
        ))
    })
}
