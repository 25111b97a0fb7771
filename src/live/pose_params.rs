//! The `camera.pose.{x,y,z,roll,pitch,yaw}` parameters: types, range limits, atomic sets.
//!
//! Units: metres for `x`, `y`, `z`; degrees for `roll`, `pitch`, `yaw`, in the convention of
//! [`crate::calib::CameraPose`] (body frame in the road frame, `R = Rz(yaw)·Ry(pitch)·Rx(roll)`,
//! positive pitch looks down). A set of several parameters is validated as a whole and applied
//! all or none.

use crate::calib::CameraPose;

/// Prefix of the camera pose parameters.
pub const POSE_PREFIX: &str = "camera.pose.";

/// The six pose parameter names, in order.
pub const POSE_NAMES: [&str; 6] = [
    "camera.pose.x",
    "camera.pose.y",
    "camera.pose.z",
    "camera.pose.roll",
    "camera.pose.pitch",
    "camera.pose.yaw",
];

/// A parameter value as `rcl_interfaces/ParameterValue` carries it.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamValue {
    /// `PARAMETER_NOT_SET` (an undeclare request).
    NotSet,
    /// `PARAMETER_BOOL`.
    Bool(bool),
    /// `PARAMETER_INTEGER`.
    Integer(i64),
    /// `PARAMETER_DOUBLE`.
    Double(f64),
    /// `PARAMETER_STRING`.
    String(String),
    /// `PARAMETER_BYTE_ARRAY`.
    ByteArray(Vec<u8>),
    /// `PARAMETER_BOOL_ARRAY`.
    BoolArray(Vec<bool>),
    /// `PARAMETER_INTEGER_ARRAY`.
    IntegerArray(Vec<i64>),
    /// `PARAMETER_DOUBLE_ARRAY`.
    DoubleArray(Vec<f64>),
    /// `PARAMETER_STRING_ARRAY`.
    StringArray(Vec<String>),
}

impl ParamValue {
    /// The ROS type name (`double`, `integer`, …).
    pub fn type_name(&self) -> &'static str {
        match self {
            Self::NotSet => "not set",
            Self::Bool(_) => "bool",
            Self::Integer(_) => "integer",
            Self::Double(_) => "double",
            Self::String(_) => "string",
            Self::ByteArray(_) => "byte array",
            Self::BoolArray(_) => "bool array",
            Self::IntegerArray(_) => "integer array",
            Self::DoubleArray(_) => "double array",
            Self::StringArray(_) => "string array",
        }
    }

    /// The value as a double: doubles, and integers (so `ros2 param set … pitch 12` works).
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Self::Double(v) => Some(*v),
            Self::Integer(v) => Some(*v as f64),
            _ => None,
        }
    }
}

/// `rcl_interfaces/SetParametersResult`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SetParametersResult {
    /// True when the whole set was applied.
    pub successful: bool,
    /// Why not, when it was refused (empty on success).
    pub reason: String,
}

impl SetParametersResult {
    /// A success.
    pub fn ok() -> Self {
        Self {
            successful: true,
            reason: String::new(),
        }
    }

    /// A refusal with a reason.
    pub fn refused(reason: impl Into<String>) -> Self {
        Self {
            successful: false,
            reason: reason.into(),
        }
    }
}

/// An inclusive/exclusive range limit of one pose component.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    /// Lower bound.
    pub min: f64,
    /// True when `min` itself is refused.
    pub min_exclusive: bool,
    /// Upper bound (inclusive).
    pub max: f64,
}

impl Range {
    const fn closed(min: f64, max: f64) -> Self {
        Self {
            min,
            min_exclusive: false,
            max,
        }
    }

    /// True when `v` is finite and inside the range.
    pub fn contains(&self, v: f64) -> bool {
        v.is_finite()
            && v <= self.max
            && if self.min_exclusive {
                v > self.min
            } else {
                v >= self.min
            }
    }

    fn describe(&self) -> String {
        let open = if self.min_exclusive { "(" } else { "[" };
        format!("{open}{}, {}]", self.min, self.max)
    }
}

/// Range limits of the pose parameters.
///
/// Defaults (a roadside camera on a pole or gantry looking at the road):
/// - `x`, `y` ∈ [−1000, 1000] m;
/// - `z` ∈ (0.05, 100] m — above the reference plane (height lifting needs it), below any mast;
/// - `roll` ∈ [−45, 45]°;
/// - `pitch` ∈ [−10, 90]° — from slightly above the horizon to straight down;
/// - `yaw` ∈ [−180, 180]°.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseLimits {
    /// x, metres.
    pub x: Range,
    /// y, metres.
    pub y: Range,
    /// z (height), metres.
    pub z: Range,
    /// roll, degrees.
    pub roll: Range,
    /// pitch, degrees (positive looks down).
    pub pitch: Range,
    /// yaw, degrees.
    pub yaw: Range,
}

impl Default for PoseLimits {
    fn default() -> Self {
        Self {
            x: Range::closed(-1000.0, 1000.0),
            y: Range::closed(-1000.0, 1000.0),
            z: Range {
                min: 0.05,
                min_exclusive: true,
                max: 100.0,
            },
            roll: Range::closed(-45.0, 45.0),
            pitch: Range::closed(-10.0, 90.0),
            yaw: Range::closed(-180.0, 180.0),
        }
    }
}

impl PoseLimits {
    /// The range and unit of a pose component by index (x, y, z, roll, pitch, yaw).
    fn component(&self, i: usize) -> (Range, &'static str) {
        match i {
            0 => (self.x, "m"),
            1 => (self.y, "m"),
            2 => (self.z, "m"),
            3 => (self.roll, "°"),
            4 => (self.pitch, "°"),
            _ => (self.yaw, "°"),
        }
    }

    /// Every out-of-range component of a whole pose, as reasons.
    pub fn check(&self, pose: &CameraPose) -> Vec<String> {
        to_array(pose)
            .iter()
            .enumerate()
            .filter_map(|(i, v)| {
                let (range, unit) = self.component(i);
                (!range.contains(*v)).then(|| {
                    format!(
                        "{} = {v} is outside {} {unit}",
                        POSE_NAMES[i],
                        range.describe()
                    )
                })
            })
            .collect()
    }
}

fn to_array(p: &CameraPose) -> [f64; 6] {
    [p.x, p.y, p.z, p.roll_deg, p.pitch_deg, p.yaw_deg]
}

fn from_array(a: [f64; 6]) -> CameraPose {
    CameraPose {
        x: a[0],
        y: a[1],
        z: a[2],
        roll_deg: a[3],
        pitch_deg: a[4],
        yaw_deg: a[5],
    }
}

/// True when the name is one of ours (`camera.pose.*`).
pub fn is_pose_parameter(name: &str) -> bool {
    name.starts_with(POSE_PREFIX)
}

/// Applies the `camera.pose.*` entries of a parameter set to `base`, all or none.
///
/// Entries whose names do not start with `camera.pose.` are ignored (other handlers own them;
/// the node validates every handler before committing any). Returns `Ok(None)` when the set has
/// no pose entries. `base` is the pose the parameters currently hold; without one, a set must
/// give all six. Refuses — listing every problem in one reason — unknown `camera.pose.*` names,
/// non-numeric types, unset requests and values outside `limits`.
pub fn apply_pose_parameters(
    base: Option<&CameraPose>,
    set: &[(&str, ParamValue)],
    limits: &PoseLimits,
) -> Result<Option<CameraPose>, String> {
    let mut values: [Option<f64>; 6] = match base {
        Some(b) => to_array(b).map(Some),
        None => [None; 6],
    };
    let mut problems = Vec::new();
    let mut any = false;
    for (name, value) in set {
        if !is_pose_parameter(name) {
            continue;
        }
        any = true;
        let Some(i) = POSE_NAMES.iter().position(|n| n == name) else {
            problems.push(format!(
                "unknown parameter `{name}` (the pose parameters are {})",
                POSE_NAMES.join(", ")
            ));
            continue;
        };
        match value.as_f64() {
            Some(v) => {
                let (range, unit) = limits.component(i);
                if range.contains(v) {
                    values[i] = Some(v);
                } else {
                    problems.push(format!(
                        "{name} = {v} is outside {} {unit}",
                        range.describe()
                    ));
                }
            }
            None if *value == ParamValue::NotSet => {
                problems.push(format!("{name} cannot be unset"));
            }
            None => problems.push(format!(
                "{name} must be a double (got {})",
                value.type_name()
            )),
        }
    }
    if !any {
        return Ok(None);
    }
    if problems.is_empty() {
        let missing: Vec<&str> = (0..6)
            .filter(|i| values[*i].is_none())
            .map(|i| POSE_NAMES[i])
            .collect();
        if !missing.is_empty() {
            problems.push(format!(
                "no camera pose is known yet: set all six pose parameters at once (missing {})",
                missing.join(", ")
            ));
        }
    }
    if !problems.is_empty() {
        return Err(format!(
            "camera pose parameters refused, none applied: {}",
            problems.join("; ")
        ));
    }
    Ok(Some(from_array(values.map(|v| v.unwrap_or(0.0)))))
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: CameraPose = CameraPose {
        x: 0.0,
        y: 0.0,
        z: 6.0,
        roll_deg: 0.0,
        pitch_deg: 12.0,
        yaw_deg: 0.0,
    };

    #[test]
    fn a_partial_set_changes_only_what_it_names() {
        let set = [
            ("camera.pose.pitch", ParamValue::Double(14.5)),
            ("camera.pose.z", ParamValue::Integer(7)),
            ("score_threshold", ParamValue::Double(0.3)),
        ];
        let pose = apply_pose_parameters(Some(&BASE), &set, &PoseLimits::default())
            .unwrap()
            .unwrap();
        assert_eq!((pose.pitch_deg, pose.z, pose.roll_deg), (14.5, 7.0, 0.0));
        let none = [("score_threshold", ParamValue::Double(0.3))];
        assert_eq!(
            apply_pose_parameters(Some(&BASE), &none, &PoseLimits::default()),
            Ok(None)
        );
    }

    #[test]
    fn every_problem_is_named_and_nothing_applies() {
        let set = [
            ("camera.pose.pitch", ParamValue::Double(95.0)),
            ("camera.pose.z", ParamValue::Double(0.05)),
            ("camera.pose.roll", ParamValue::String("1".into())),
            ("camera.pose.yawn", ParamValue::Double(1.0)),
            ("camera.pose.x", ParamValue::Double(f64::NAN)),
            ("camera.pose.y", ParamValue::NotSet),
        ];
        let err = apply_pose_parameters(Some(&BASE), &set, &PoseLimits::default()).unwrap_err();
        for needle in [
            "camera.pose.pitch = 95 is outside [-10, 90]",
            "camera.pose.z = 0.05 is outside (0.05, 100]",
            "camera.pose.roll must be a double (got string)",
            "unknown parameter `camera.pose.yawn`",
            "camera.pose.x = NaN",
            "camera.pose.y cannot be unset",
        ] {
            assert!(err.contains(needle), "{needle} not in {err}");
        }
    }

    #[test]
    fn without_a_base_all_six_are_needed() {
        let limits = PoseLimits::default();
        let one = [("camera.pose.pitch", ParamValue::Double(10.0))];
        let err = apply_pose_parameters(None, &one, &limits).unwrap_err();
        assert!(err.contains("missing camera.pose.x"), "{err}");
        let all: Vec<(&str, ParamValue)> = POSE_NAMES
            .iter()
            .zip([1.0, 2.0, 5.0, 0.5, 20.0, -30.0])
            .map(|(n, v)| (*n, ParamValue::Double(v)))
            .collect();
        let pose = apply_pose_parameters(None, &all, &limits).unwrap().unwrap();
        assert_eq!(to_array(&pose), [1.0, 2.0, 5.0, 0.5, 20.0, -30.0]);
        assert!(limits.check(&pose).is_empty());
    }
}
