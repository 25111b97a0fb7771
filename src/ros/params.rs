//! Node parameters from a ROS 2 parameter file and `--ros-args` overrides.
//!
//! The file has the layout `ros2 run … --ros-args --params-file` reads:
//!
//! ```yaml
//! /**:                     # or /<namespace>/<node>, or <node>
//!   ros__parameters:
//!     road_frame: road
//!     camera:
//!       pose: {x: 0.0, y: 0.0, z: 6.0, roll: 0.0, pitch: 12.0, yaw: 0.0}
//! ```
//!
//! Nested maps flatten to dotted names (`camera.pose.pitch`). Entries for every node (`/**`)
//! apply first, then entries naming this node (by bare name or fully qualified name), so the
//! more specific block wins, as in rcl. `-p name:=value` overrides come last; values parse as
//! YAML scalars (`12` is an integer, `12.0` a double, `[1, 2]` an array), like rcl.

use std::collections::BTreeMap;
use std::path::Path;

use crate::live::ParamValue;

/// Why a parameter file or override could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ParamsError {
    /// The file could not be read.
    #[error("cannot read parameter file {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not YAML, or not the `/**: ros__parameters:` layout.
    #[error("parameter file {path}: {reason}")]
    Layout {
        /// The file.
        path: String,
        /// What is wrong and how to fix it.
        reason: String,
    },
    /// A value has a type ROS parameters cannot hold.
    #[error("parameter {name}: {reason}")]
    Value {
        /// The dotted parameter name.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// A parameter the node does not know (misspelled, or for a camera not in `cameras`).
    #[error(
        "unknown parameter {name}: did you mean {closest}? (every parameter: config/bevheight.schema.json)"
    )]
    Unknown {
        /// The name as given.
        name: String,
        /// The valid name closest to it.
        closest: String,
    },
    /// A `-p` override is not `name:=value`.
    #[error("parameter override {arg:?} must be name:=value (e.g. -p road_frame:=road)")]
    Override {
        /// The argument as given.
        arg: String,
    },
}

/// Flat parameter set: dotted name → value.
pub type ParamMap = BTreeMap<String, ParamValue>;

/// Reads a parameter file for node `node_fqn` (e.g. `/bevheight`, `/site/cam0`).
pub fn load_params_file(path: &Path, node_fqn: &str) -> Result<ParamMap, ParamsError> {
    let text = std::fs::read_to_string(path).map_err(|source| ParamsError::Read {
        path: path.display().to_string(),
        source,
    })?;
    parse_params_yaml(&text, node_fqn).map_err(|e| match e {
        ParamsError::Layout { reason, .. } => ParamsError::Layout {
            path: path.display().to_string(),
            reason,
        },
        other => other,
    })
}

/// Parses parameter-file text for node `node_fqn`.
pub fn parse_params_yaml(text: &str, node_fqn: &str) -> Result<ParamMap, ParamsError> {
    let layout = |reason: String| ParamsError::Layout {
        path: "<text>".into(),
        reason,
    };
    let doc: serde_yaml::Value =
        serde_yaml::from_str(text).map_err(|e| layout(format!("not YAML: {e}")))?;
    let serde_yaml::Value::Mapping(top) = doc else {
        return Err(layout(
            "the top level must map node names (e.g. `/**:`) to `ros__parameters:`".into(),
        ));
    };
    let base = node_fqn.rsplit('/').next().unwrap_or(node_fqn);
    // Wildcards first, then the node's own block, so the specific one wins.
    let mut blocks: Vec<(u8, &serde_yaml::Value)> = Vec::new();
    for (key, value) in &top {
        let Some(key) = key.as_str() else {
            return Err(layout(format!("node key {key:?} is not a string")));
        };
        let rank = match key {
            "/**" | "**" => 0,
            k if k == node_fqn || k == base || k.trim_start_matches('/') == base => 1,
            _ => continue,
        };
        blocks.push((rank, value));
    }
    blocks.sort_by_key(|(rank, _)| *rank);
    let mut out = ParamMap::new();
    for (_, block) in blocks {
        let params = block.get("ros__parameters").ok_or_else(|| {
            layout("each node block needs a `ros__parameters:` map under it".into())
        })?;
        let serde_yaml::Value::Mapping(map) = params else {
            return Err(layout("`ros__parameters` must be a map".into()));
        };
        flatten("", map, &mut out)?;
    }
    Ok(out)
}

fn flatten(prefix: &str, map: &serde_yaml::Mapping, out: &mut ParamMap) -> Result<(), ParamsError> {
    for (key, value) in map {
        let key = match key {
            serde_yaml::Value::String(s) => s.clone(),
            other => serde_yaml::to_string(other)
                .unwrap_or_default()
                .trim()
                .to_owned(),
        };
        let name = if prefix.is_empty() {
            key
        } else {
            format!("{prefix}.{key}")
        };
        match value {
            serde_yaml::Value::Mapping(inner) => flatten(&name, inner, out)?,
            v => {
                let value = yaml_to_param(&name, v)?;
                out.insert(name, value);
            }
        }
    }
    Ok(())
}

/// Converts one YAML value to a parameter value (scalars and homogeneous arrays).
pub fn yaml_to_param(name: &str, value: &serde_yaml::Value) -> Result<ParamValue, ParamsError> {
    use serde_yaml::Value as Y;
    let bad = |reason: &str| ParamsError::Value {
        name: name.to_owned(),
        reason: reason.to_owned(),
    };
    Ok(match value {
        Y::Null => ParamValue::NotSet,
        Y::Bool(b) => ParamValue::Bool(*b),
        Y::Number(n) if n.is_i64() => ParamValue::Integer(n.as_i64().unwrap_or_default()),
        Y::Number(n) => ParamValue::Double(
            n.as_f64()
                .ok_or_else(|| bad("number out of range for a double"))?,
        ),
        Y::String(s) => ParamValue::String(s.clone()),
        Y::Sequence(items) if items.is_empty() => ParamValue::StringArray(Vec::new()),
        Y::Sequence(items) => {
            if items.iter().all(Y::is_bool) {
                ParamValue::BoolArray(items.iter().filter_map(Y::as_bool).collect())
            } else if items.iter().all(Y::is_i64) {
                ParamValue::IntegerArray(items.iter().filter_map(Y::as_i64).collect())
            } else if items.iter().all(Y::is_number) {
                ParamValue::DoubleArray(items.iter().filter_map(Y::as_f64).collect())
            } else if items.iter().all(Y::is_string) {
                ParamValue::StringArray(
                    items
                        .iter()
                        .filter_map(|s| s.as_str().map(str::to_owned))
                        .collect(),
                )
            } else {
                return Err(bad(
                    "arrays must hold one type: all bools, all integers, all numbers or all strings",
                ));
            }
        }
        Y::Mapping(_) => return Err(bad("a map cannot be a parameter value")),
        Y::Tagged(t) => return yaml_to_param(name, &t.value),
    })
}

/// Parses a `-p name:=value` override.
pub fn parse_override(arg: &str) -> Result<(String, ParamValue), ParamsError> {
    let (name, value) = arg
        .split_once(":=")
        .filter(|(n, _)| !n.trim().is_empty())
        .ok_or_else(|| ParamsError::Override {
            arg: arg.to_owned(),
        })?;
    let yaml: serde_yaml::Value =
        serde_yaml::from_str(value).unwrap_or_else(|_| serde_yaml::Value::String(value.to_owned()));
    Ok((name.trim().to_owned(), yaml_to_param(name, &yaml)?))
}

/// A ros2-client parameter value (as a set request carries it) as the node's [`ParamValue`].
pub fn from_ros_value(v: &ros2_client::ParameterValue) -> ParamValue {
    use ros2_client::ParameterValue;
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

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = "
/**:
  ros__parameters:
    output_frame: road
    score_threshold: 0.3
    camera:
      pose: {x: 0.0, y: 0.5, z: 6, pitch: 12.0}
/site/cam0:
  ros__parameters:
    output_frame: site
other_node:
  ros__parameters:
    output_frame: nope
";

    #[test]
    fn wildcard_then_own_block_flattened() {
        let p = parse_params_yaml(FILE, "/site/cam0").unwrap();
        assert_eq!(p["output_frame"], ParamValue::String("site".into()));
        assert_eq!(p["camera.pose.z"], ParamValue::Integer(6));
        assert_eq!(p["camera.pose.pitch"], ParamValue::Double(12.0));
        let q = parse_params_yaml(FILE, "/bevheight").unwrap();
        assert_eq!(q["output_frame"], ParamValue::String("road".into()));
        assert_eq!(q["camera.pose.z"].as_f64(), Some(6.0));
    }

    #[test]
    fn layout_errors_name_the_fix() {
        let e = parse_params_yaml("/**: {output_frame: x}", "/n").unwrap_err();
        assert!(e.to_string().contains("ros__parameters"), "{e}");
        let e = parse_params_yaml("/**: {ros__parameters: {a: [1, x]}}", "/n").unwrap_err();
        assert!(e.to_string().contains("parameter a"), "{e}");
    }

    #[test]
    fn overrides_parse_as_yaml_scalars() {
        assert_eq!(
            parse_override("camera.pose.pitch:=12").unwrap(),
            ("camera.pose.pitch".into(), ParamValue::Integer(12))
        );
        assert_eq!(
            parse_override("output_frame:=road").unwrap().1,
            ParamValue::String("road".into())
        );
        assert_eq!(
            parse_override("classes:=[Car, Cyclist]").unwrap().1,
            ParamValue::StringArray(vec!["Car".into(), "Cyclist".into()])
        );
        assert!(parse_override("nothing").is_err());
    }
}
