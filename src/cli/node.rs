//! `bevheight node`: resolve parameters, load the detector, run the ROS 2 node.

use std::process::ExitCode;

use crate::ros::{self, NodeArgs};

/// Runs `bevheight node` until SIGINT/SIGTERM.
pub fn run(args: &NodeArgs) -> anyhow::Result<ExitCode> {
    if args.print_param_schema {
        let schema = ros::param_spec::json_schema();
        println!("{}", serde_json::to_string_pretty(&schema)?);
        return Ok(ExitCode::SUCCESS);
    }
    let resolved = ros::resolve(args)?;
    if let Some(level) = resolved.log_level {
        super::set_log_level(level);
    }
    let step = ros::detector_step::load(&resolved.config)?;
    ros::node::run(resolved.identity, resolved.params, resolved.config, step)?;
    Ok(ExitCode::SUCCESS)
}
