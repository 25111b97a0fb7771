//! `bevheight node` command line: our flags plus the cheap part of `--ros-args`.
//!
//! Understood after `--ros-args`: `-r/--remap from:=to` (topic remaps and the special
//! `__node:=name`, `__ns:=/namespace`), `-p/--param name:=value`, `--params-file FILE`,
//! `--log-level LEVEL`, `-e/--enclave NAME`. Anything else there is refused with a message
//! naming it.

use std::collections::BTreeMap;
use std::path::PathBuf;

/// Arguments of `bevheight node`.
#[derive(Debug, Clone, clap::Args)]
pub struct NodeArgs {
    /// ROS 2 parameter file (`/**: ros__parameters:` layout); may be repeated, later wins.
    #[arg(long = "params-file")]
    pub params_files: Vec<PathBuf>,
    /// Node name (default `bevheight`; `--ros-args -r __node:=NAME` also works).
    #[arg(long)]
    pub name: Option<String>,
    /// Node namespace (default `/`; `--ros-args -r __ns:=/NS` also works).
    #[arg(long)]
    pub namespace: Option<String>,
    /// Print the JSON schema of the parameter file (every parameter, its type, default, range
    /// and meaning) and exit; `config/bevheight.schema.json` is this output.
    #[arg(long)]
    pub print_param_schema: bool,
    /// `--ros-args …` and everything after it.
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    pub ros_args: Vec<String>,
}

/// The parsed `--ros-args` part.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RosArgs {
    /// Topic remaps `from → to` (names as written, relative or absolute).
    pub remaps: BTreeMap<String, String>,
    /// `-p name:=value` overrides in order.
    pub params: Vec<String>,
    /// `--params-file` files in order.
    pub params_files: Vec<PathBuf>,
    /// `__node:=` remap.
    pub node_name: Option<String>,
    /// `__ns:=` remap.
    pub namespace: Option<String>,
    /// `--log-level LEVEL` (or `NAME:=LEVEL` for this node's name).
    pub log_level: Option<tracing::Level>,
    /// `--enclave NAME` / `-e NAME`: the SROS2 enclave ([`crate::ros::security`]).
    pub enclave: Option<String>,
}

/// A ROS log level name (`debug`, `info`, `warn`, `error`, `fatal`; any case).
fn log_level(text: &str) -> Result<tracing::Level, String> {
    let level = text.rsplit_once(":=").map_or(text, |(_, l)| l);
    match level.to_ascii_lowercase().as_str() {
        "debug" => Ok(tracing::Level::DEBUG),
        "info" => Ok(tracing::Level::INFO),
        "warn" | "warning" => Ok(tracing::Level::WARN),
        "error" | "fatal" => Ok(tracing::Level::ERROR),
        other => Err(format!(
            "--log-level {other:?}: use debug, info, warn, error or fatal"
        )),
    }
}

/// Parses the trailing arguments (`--ros-args -r a:=b -p n:=v …`).
pub fn parse_ros_args(args: &[String]) -> Result<RosArgs, String> {
    let mut out = RosArgs::default();
    let mut it = args.iter().peekable();
    while let Some(arg) = it.next() {
        let mut value = |flag: &str| {
            it.next()
                .cloned()
                .ok_or_else(|| format!("{flag} needs a value after it"))
        };
        match arg.as_str() {
            "--ros-args" | "--" => {}
            "-r" | "--remap" => {
                let v = value(arg)?;
                let (from, to) = v
                    .split_once(":=")
                    .ok_or_else(|| format!("remap {v:?} must be from:=to"))?;
                match from {
                    "__node" | "__name" => out.node_name = Some(to.to_owned()),
                    "__ns" => out.namespace = Some(to.to_owned()),
                    _ => {
                        out.remaps.insert(from.to_owned(), to.to_owned());
                    }
                }
            }
            "-p" | "--param" => out.params.push(value(arg)?),
            "--params-file" => out.params_files.push(PathBuf::from(value(arg)?)),
            "--log-level" => out.log_level = Some(log_level(&value(arg)?)?),
            "-e" | "--enclave" => out.enclave = Some(value(arg)?),
            other => {
                return Err(format!(
                    "unsupported argument {other:?}: after --ros-args use -r from:=to, \
                     -p name:=value, --params-file FILE, --log-level LEVEL or --enclave NAME"
                ));
            }
        }
    }
    Ok(out)
}

/// Applies remaps to a topic name as written in the node (`image`, `/tf`); a remap may be
/// given with or without the namespace-relative form.
pub fn remap(remaps: &BTreeMap<String, String>, name: &str) -> String {
    remaps
        .get(name)
        .or_else(|| remaps.get(&format!("~/{name}")))
        .cloned()
        .unwrap_or_else(|| name.to_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(v: &[&str]) -> Vec<String> {
        v.iter().map(|x| (*x).to_owned()).collect()
    }

    #[test]
    fn ros_args_remaps_params_and_node_names() {
        let a = parse_ros_args(&s(&[
            "--ros-args",
            "-r",
            "image:=/cam/image_raw",
            "-r",
            "__node:=det",
            "-r",
            "__ns:=/site",
            "-p",
            "road_frame:=map",
            "--params-file",
            "x.yaml",
        ]))
        .unwrap();
        assert_eq!(remap(&a.remaps, "image"), "/cam/image_raw");
        assert_eq!(remap(&a.remaps, "camera_info"), "camera_info");
        assert_eq!(a.node_name.as_deref(), Some("det"));
        assert_eq!(a.namespace.as_deref(), Some("/site"));
        assert_eq!(a.params, s(&["road_frame:=map"]));
        assert_eq!(a.params_files, vec![PathBuf::from("x.yaml")]);
        assert_eq!(a.log_level, None);
        let l = parse_ros_args(&s(&["--ros-args", "--log-level", "WARN"])).unwrap();
        assert_eq!(l.log_level, Some(tracing::Level::WARN));
        let l = parse_ros_args(&s(&["--ros-args", "--log-level", "bevheight:=debug"])).unwrap();
        assert_eq!(l.log_level, Some(tracing::Level::DEBUG));
        let e = parse_ros_args(&s(&["--ros-args", "--log-level", "loud"])).unwrap_err();
        assert!(e.contains("loud") && e.contains("debug"), "{e}");
        let e = parse_ros_args(&s(&["--ros-args", "--enclave", "/site/cam1"])).unwrap();
        assert_eq!(e.enclave.as_deref(), Some("/site/cam1"));
        let e = parse_ros_args(&s(&["--ros-args", "-e", "/x"])).unwrap();
        assert_eq!(e.enclave.as_deref(), Some("/x"));
        let e = parse_ros_args(&s(&["--ros-args", "--security", "x"])).unwrap_err();
        assert!(
            e.contains("--security") && e.contains("--enclave NAME"),
            "{e}"
        );
        assert!(
            parse_ros_args(&s(&["-r"]))
                .unwrap_err()
                .contains("needs a value")
        );
    }
}
