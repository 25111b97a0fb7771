//! Running `scripts/make_bag_fixtures.py` (rosbags + mcap) from tests.
//!
//! Python tests need `python3` with `pip install rosbags mcap` (override the interpreter with
//! `BEVHEIGHT_PYTHON`). Without them a test prints why and returns, except when the `CI`
//! environment variable is set: then it fails, so CI never skips the interop checks silently.

use std::path::Path;
use std::process::Command;

/// Path of the fixture script in this repository.
pub const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/make_bag_fixtures.py");
/// The `msg/` folder the types are generated from.
pub const MSG_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/msg");

fn interpreter() -> String {
    std::env::var("BEVHEIGHT_PYTHON").unwrap_or_else(|_| "python3".to_string())
}

/// The Python interpreter if it has rosbags and mcap; `None` (test skipped) outside CI.
///
/// # Panics
/// When `CI` is set and the interpreter or the packages are missing.
pub fn python() -> Option<String> {
    let py = interpreter();
    let ok = Command::new(&py)
        .args(["-c", "import rosbags, mcap, numpy"])
        .output()
        .is_ok_and(|o| o.status.success());
    if ok {
        return Some(py);
    }
    let why = format!("`{py}` with rosbags and mcap is not available (pip install rosbags mcap)");
    if std::env::var_os("CI").is_some() {
        panic!("CI is set, so the rosbags interop tests must run: {why}");
    }
    eprintln!("SKIPPED (not CI): {why}");
    None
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
