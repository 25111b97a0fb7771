//! The ROS 2 layer: `bevheight node` on ros2-client (RustDDS, Jazzy).
//!
//! | file | job |
//! |---|---|
//! | [`args`] | `bevheight node` flags and the `--ros-args` subset (`-r`, `-p`, `--params-file`) |
//! | [`params`] | ROS 2 parameter files (`/**: ros__parameters:`) and `-p` overrides |
//! | [`config`] | the node's configuration from its parameters (table of every parameter) |
//! | [`param_spec`] | every parameter declared once (type, default, range, dynamic), its JSON schema |
//! | [`qos`] | the QoS profiles of the endpoints |
//! | [`security`] | SROS2: `ROS_SECURITY_*` and `--enclave`, the (secured) DDS participant |
//! | [`rosout`] | the `tracing` layer that publishes our log records on `/rosout` |
//! | [`step`] | [`DetectStep`]: the node's boundary to the detector |
//! | [`camera`] | one camera's store, slot, diagnostics and input handlers |
//! | [`clock`] | the node's clock: wall, or `/clock` with `use_sim_time` |
//! | [`node`] | DDS wiring, inference thread, diagnostics timer, shutdown |
//!
//! Calibration precedence (per camera, configurable): intrinsics `camera_info` > `file`;
//! extrinsics `parameters` (`camera.pose.*`) > `tf` (`road_frame ← camera optical frame` at the
//! image stamp) > `file`. Every source keeps its own latest validated value.
//!
//! Everything the node publishes is small (boxes, markers, diagnostics, timings): RustDDS
//! samples beyond ~64 KB reach default Fast DDS reliable readers poorly (see README).

#![deny(missing_docs)]

pub mod args;
pub mod camera;
pub mod clock;
pub mod config;
pub mod detector_step;
pub mod info_history;
pub mod node;
pub mod param_spec;
pub mod params;
pub mod qos;
pub mod rosout;
pub mod security;
pub mod step;

pub use args::NodeArgs;
pub use step::{DetectStep, StepOutput};

use anyhow::{Context as _, anyhow};

use self::args::parse_ros_args;
use self::config::NodeConfig;
use self::node::{NodeIdentity, domain_from_env};
use self::params::{ParamMap, load_params_file, parse_override};

/// Everything `bevheight node` resolves before the model loads.
#[derive(Debug, Clone)]
pub struct Resolved {
    /// Name, namespace, domain, remaps.
    pub identity: NodeIdentity,
    /// The parameters (file(s) then overrides).
    pub params: ParamMap,
    /// The configuration read from them.
    pub config: NodeConfig,
    /// `--ros-args --log-level`, if given.
    pub log_level: Option<tracing::Level>,
}

/// Resolves the node's identity, parameters and configuration from its arguments and the
/// environment (`ROS_DOMAIN_ID`, `ROS_AUTOMATIC_DISCOVERY_RANGE`, `ROS_LOCALHOST_ONLY`,
/// `ROS_SECURITY_*`).
pub fn resolve(args: &NodeArgs) -> anyhow::Result<Resolved> {
    let ros = parse_ros_args(&args.ros_args).map_err(|e| anyhow!(e))?;
    let name = ros
        .node_name
        .clone()
        .or_else(|| args.name.clone())
        .unwrap_or_else(|| "bevheight".into());
    let mut namespace = ros
        .namespace
        .clone()
        .or_else(|| args.namespace.clone())
        .unwrap_or_else(|| "/".into());
    if !namespace.starts_with('/') {
        namespace.insert(0, '/');
    }
    if namespace.len() > 1 && namespace.ends_with('/') {
        namespace.pop();
    }
    let (domain_id, localhost_only) = domain_from_env()?;
    let security =
        security::DdsSecurity::from_env(ros.enclave.as_deref()).map_err(|e| anyhow!(e))?;
    let identity = NodeIdentity {
        name,
        namespace,
        domain_id,
        localhost_only,
        remaps: ros.remaps.clone(),
        security,
    };
    let fqn = identity.fqn();
    let mut params = ParamMap::new();
    for file in args.params_files.iter().chain(&ros.params_files) {
        params.extend(load_params_file(file, &fqn)?);
    }
    for p in &ros.params {
        let (k, v) = parse_override(p)?;
        params.insert(k, v);
    }
    let config = NodeConfig::from_params(&params).context("node parameters")?;
    Ok(Resolved {
        identity,
        params,
        config,
        log_level: ros.log_level,
    })
}
