//! The Python side of the interop tests: the interpreter, and `scripts/make_bag_fixtures.py`
//! (rosbags + mcap).
//!
//! The interpreter is `BEVHEIGHT_PYTHON` when set, else the repository's own `.venv`, which the
//! README's test command (`scripts/test.sh`) fills from `tests/py/requirements.txt`. A missing
//! interpreter or package fails the test with the fix: no interop test skips itself.

use std::collections::HashMap;
use std::path::Path;
use std::process::Command;
use std::sync::Mutex;

/// Path of the fixture script in this repository.
pub const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/make_bag_fixtures.py");
/// The `msg/` folder the types are generated from.
pub const MSG_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/msg");
/// The repository's virtual environment, made by `scripts/test.sh`.
const VENV_PYTHON: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/.venv/bin/python");
/// How to get the packages, for the failure messages.
const FIX: &str = "run the README's test command `scripts/test.sh`, which installs \
                   tests/py/requirements.txt into .venv, or set BEVHEIGHT_PYTHON to an \
                   interpreter that has them";

/// The interpreter the interop tests run.
///
/// # Panics
/// When neither `BEVHEIGHT_PYTHON` nor `.venv` exists.
pub fn interpreter() -> String {
    if let Ok(py) = std::env::var("BEVHEIGHT_PYTHON") {
        return py;
    }
    assert!(
        Path::new(VENV_PYTHON).exists(),
        "no Python for the interop tests ({VENV_PYTHON} is missing): {FIX}"
    );
    VENV_PYTHON.to_string()
}

/// The interpreter after checking once per run that it imports `modules`.
///
/// # Panics
/// When it cannot, naming the interpreter, the modules and the fix.
pub fn with_modules(modules: &'static str) -> String {
    static CHECKED: Mutex<Option<HashMap<&'static str, Result<(), String>>>> = Mutex::new(None);
    let py = interpreter();
    let mut checked = CHECKED
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let result = checked
        .get_or_insert_with(HashMap::new)
        .entry(modules)
        .or_insert_with(|| {
            match Command::new(&py)
                .args(["-c", &format!("import {modules}")])
                .output()
            {
                Ok(o) if o.status.success() => Ok(()),
                Ok(o) => Err(String::from_utf8_lossy(&o.stderr).trim().to_string()),
                Err(e) => Err(e.to_string()),
            }
        });
    if let Err(why) = result {
        panic!("`{py}` cannot import {modules} ({why}): {FIX}");
    }
    py
}

/// The interpreter with rosbags, mcap and numpy (the bag fixture script).
pub fn python() -> String {
    with_modules("rosbags, mcap, numpy")
}

/// The interpreter with rclpy, the message packages and Cyclone DDS (the ROS 2 peers).
pub fn rclpy() -> String {
    with_modules(
        "rclpy, cyclonedds, numpy, sensor_msgs.msg, diagnostic_msgs.msg, visualization_msgs.msg, \
         rcl_interfaces.srv, rosgraph_msgs.msg",
    )
}

/// Runs the fixture script with `args` and parses its JSON output.
///
/// # Panics
/// If the script fails or prints something that is not JSON.
pub fn run(py: &str, args: &[&str]) -> serde_json::Value {
    let out = Command::new(py)
        .arg(SCRIPT)
        .args(args)
        .output()
        .expect("spawn python");
    assert!(
        out.status.success(),
        "make_bag_fixtures.py {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "make_bag_fixtures.py {args:?}: bad JSON ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

/// Runs `digest` on a bag.
pub fn digest(py: &str, bag: &Path) -> serde_json::Value {
    run(py, &["digest", bag.to_str().expect("utf-8 path")])
}

/// First difference between two JSON values, as `path: left != right`.
///
/// Integers compare exactly; floats to within 2 ulp, because serde_json's default (non
/// `float_roundtrip`) parser may round a decimal from Python's `json` 1 ulp off. Exact bit-level
/// agreement is checked separately on the CDR bytes.
pub fn json_diff(path: &str, a: &serde_json::Value, b: &serde_json::Value) -> Option<String> {
    use serde_json::Value;
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let same = match (x.as_u64(), y.as_u64(), x.as_i64(), y.as_i64()) {
                (Some(p), Some(q), _, _) => p == q,
                (_, _, Some(p), Some(q)) => p == q,
                _ => match (x.as_f64(), y.as_f64()) {
                    (Some(p), Some(q)) => {
                        (p - q).abs() <= 2.0 * f64::EPSILON * p.abs().max(q.abs())
                    }
                    _ => false,
                },
            };
            (!same).then(|| format!("{path}: {x} != {y}"))
        }
        (Value::Array(x), Value::Array(y)) => {
            if x.len() != y.len() {
                return Some(format!("{path}: length {} != {}", x.len(), y.len()));
            }
            x.iter()
                .zip(y)
                .enumerate()
                .find_map(|(i, (p, q))| json_diff(&format!("{path}[{i}]"), p, q))
        }
        (Value::Object(x), Value::Object(y)) => {
            let mut kx: Vec<_> = x.keys().collect();
            let mut ky: Vec<_> = y.keys().collect();
            kx.sort();
            ky.sort();
            if kx != ky {
                return Some(format!("{path}: keys {kx:?} != {ky:?}"));
            }
            x.iter()
                .find_map(|(k, v)| json_diff(&format!("{path}.{k}"), v, &y[k]))
        }
        _ => (a != b).then(|| format!("{path}: {a} != {b}")),
    }
}

/// Decodes a hex string.
pub fn unhex(s: &str) -> Vec<u8> {
    assert!(s.len().is_multiple_of(2), "odd hex length");
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).expect("hex digit"))
        .collect()
}
