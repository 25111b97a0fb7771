//! The parameter schema (`config/bevheight.schema.json`): it is what the node declares
//! (`bevheight node --print-param-schema`), every sample parameter file passes it under the
//! reference validator (Python `jsonschema`), a misspelled or mistyped file fails it, and the
//! node refuses a misspelled key naming the closest valid one.

use std::path::Path;
use std::process::Command;

use serde_json::Value;

const SCHEMA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/config/bevheight.schema.json");

/// Validates each file against the schema; prints one JSON line `{file: error or null}`.
const VALIDATE: &str = r#"
import json, sys, yaml, jsonschema
schema = json.load(open(sys.argv[1]))
jsonschema.Draft7Validator.check_schema(schema)
out = {}
for path in sys.argv[2:]:
    try:
        jsonschema.validate(yaml.safe_load(open(path)), schema, cls=jsonschema.Draft7Validator)
        out[path] = None
    except jsonschema.ValidationError as e:
        out[path] = e.message
print(json.dumps(out))
"#;

fn validate(files: &[&Path]) -> serde_json::Map<String, Value> {
    let py = crate::py::with_modules("jsonschema, yaml");
    let out = Command::new(py)
        .args(["-c", VALIDATE, SCHEMA])
        .args(files)
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let Value::Object(map) = serde_json::from_slice(&out.stdout).expect("json") else {
        panic!("not an object")
    };
    map
}

#[test]
fn the_committed_schema_is_what_the_node_declares() {
    let out = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args(["node", "--print-param-schema"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let printed: Value = serde_json::from_slice(&out.stdout).unwrap();
    let committed: Value = serde_json::from_str(&std::fs::read_to_string(SCHEMA).unwrap()).unwrap();
    assert!(
        printed == committed,
        "config/bevheight.schema.json is stale: run `bevheight node --print-param-schema > \
         config/bevheight.schema.json`"
    );
}

#[test]
fn every_sample_parameter_file_passes_the_schema_and_typos_do_not() {
    let dir = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/config"));
    let samples: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().ends_with(".param.yaml"))
        .collect();
    assert!(samples.len() >= 2, "{samples:?}");
    let tmp = tempfile::tempdir().unwrap();
    let typo = tmp.path().join("typo.param.yaml");
    std::fs::write(&typo, "/**:\n  ros__parameters:\n    score_treshold: 0.3\n").unwrap();
    let wrong_type = tmp.path().join("wrong_type.param.yaml");
    std::fs::write(
        &wrong_type,
        "/**:\n  ros__parameters:\n    score_threshold: high\n",
    )
    .unwrap();
    let out_of_range = tmp.path().join("range.param.yaml");
    std::fs::write(
        &out_of_range,
        "/**:\n  ros__parameters:\n    score_threshold: 1.5\n",
    )
    .unwrap();
    let bad_camera = tmp.path().join("camera.param.yaml");
    std::fs::write(
        &bad_camera,
        "/**:\n  ros__parameters:\n    cameras: [north]\n    north: {camera_frmae: x}\n",
    )
    .unwrap();
    let mut files: Vec<&Path> = samples.iter().map(|p| p.as_path()).collect();
    files.extend([
        typo.as_path(),
        wrong_type.as_path(),
        out_of_range.as_path(),
        bad_camera.as_path(),
    ]);
    let result = validate(&files);
    for sample in &samples {
        let key = sample.to_string_lossy().into_owned();
        assert_eq!(result[&key], Value::Null, "{key}: {}", result[&key]);
    }
    for bad in [&typo, &wrong_type, &out_of_range, &bad_camera] {
        let key = bad.to_string_lossy().into_owned();
        assert!(result[&key].is_string(), "{key} passed the schema");
    }
}

#[test]
fn the_node_refuses_a_misspelled_key_and_names_the_closest() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("typo.yaml");
    std::fs::write(
        &file,
        "/**:\n  ros__parameters:\n    model: {preset: bevheight_synth_tiny_640, weights: x.bpk}\n    \
         diagnostic_period_s: 1.0\n",
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args(["node", "--params-file"])
        .arg(&file)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("unknown parameter diagnostic_period_s")
            && err.contains("did you mean diagnostics_period_s"),
        "{err}"
    );
}
