//! The node's ROS parameters: every setting declared (so `ros2 param get/list` show the values
//! in force) and the validator of run-time sets (`camera.pose.*` goes through the camera's
//! calibration store; everything else is fixed at start).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use ros2_client::{NodeOptions, ParameterValue};
use tracing::{info, warn};

use super::diagnostics::SharedInputs;
use crate::live::pose_params::POSE_NAMES;
use crate::live::{CalibrationStore, ParamValue};
use crate::ros::camera::{Camera, lock};
use crate::ros::config::{CameraConfig, NodeConfig};
use crate::ros::params::ParamMap;

/// The node options: the parameter services, every parameter declared with the value
/// in force, and the run-time validator.
pub(super) fn node_options(
    params: &ParamMap,
    config: &NodeConfig,
    cameras: &[Arc<Camera>],
    started: &Arc<AtomicBool>,
    shared_inputs: &Arc<Mutex<SharedInputs>>,
) -> NodeOptions {
    let mut options = NodeOptions::new()
        // Our own /rosout writer (`super::endpoints`) publishes the log records.
        .enable_rosout(false)
        .start_parameter_services(true)
        .parameter_validator(validator(
            cameras
                .iter()
                .map(|c| (c.config.clone(), Arc::clone(&c.store)))
                .collect(),
            Arc::clone(started),
            Arc::clone(shared_inputs),
        ));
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
    for (name, value) in &declared {
        options = options.declare_parameter(name, from_param(value));
    }
    options
}

fn to_param(v: &ParameterValue) -> ParamValue {
    match v {
        ParameterValue::NotSet => ParamValue::NotSet,
        ParameterValue::Boolean(b) => ParamValue::Bool(*b),
        ParameterValue::Integer(i) => ParamValue::Integer(*i),
        ParameterValue::Double(d) => ParamValue::Double(*d),
        ParameterValue::String(s) => ParamValue::String(s.clone()),
        ParameterValue::ByteArray(b) => ParamValue::ByteArray(b.clone()),
        ParameterValue::BooleanArray(b) => ParamValue::BoolArray(b.clone()),
        ParameterValue::IntegerArray(i) => ParamValue::IntegerArray(i.clone()),
        ParameterValue::DoubleArray(d) => ParamValue::DoubleArray(d.clone()),
        ParameterValue::StringArray(s) => ParamValue::StringArray(s.clone()),
    }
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

/// ros2-client's parameter validator callback.
type Validator = Box<dyn Fn(&str, &ParameterValue) -> Result<(), String> + Send + Sync>;

/// The parameter validator: `camera.pose.*` sets go to the camera's store (refused with its
/// reason, the old calibration staying in force); everything else is fixed at start.
fn validator(
    cameras: Vec<(CameraConfig, Arc<CalibrationStore>)>,
    started: Arc<AtomicBool>,
    shared_inputs: Arc<Mutex<SharedInputs>>,
) -> Validator {
    Box::new(move |name, value| {
        if !started.load(Ordering::SeqCst) {
            return Ok(()); // start-up values were applied (and validated) already
        }
        for (cam, store) in &cameras {
            for pose in POSE_NAMES {
                if name == cam.param(pose) {
                    let r = store.set_pose_parameters(&[(pose, to_param(value))]);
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
