//! The evaluator against the official BEVHeight (DAIR-V2X-I) evaluator's numbers in
//! `tests/fixtures/kitti_eval/results.json`: every number of both sets must agree to 0.01 AP.

use std::path::{Path, PathBuf};

use bevheight::eval::{Class, evaluate_dirs};
use serde_json::Value;

fn golden_dir() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/kitti_eval"
    ))
}

/// Walks every numeric leaf of `golden`, looks up the same path in `ours` and records
/// `(path, golden, ours)`. Missing or non-numeric counterparts are collected as errors.
fn compare(
    golden: &Value,
    ours: &Value,
    path: &str,
    diffs: &mut Vec<(String, f64, f64)>,
    errors: &mut Vec<String>,
) {
    match golden {
        Value::Object(map) => {
            for (key, g) in map {
                let sub = format!("{path}/{key}");
                match ours.get(key) {
                    Some(o) => compare(g, o, &sub, diffs, errors),
                    None => errors.push(format!("{sub}: missing in our output")),
                }
            }
        }
        Value::Number(n) => {
            let g = n.as_f64().expect("golden number");
            match ours.as_f64() {
                Some(o) => diffs.push((path.to_string(), g, o)),
                None => errors.push(format!("{path}: golden {g}, ours {ours}")),
            }
        }
        other => errors.push(format!("{path}: unexpected golden value {other}")),
    }
}

#[test]
fn every_golden_number_within_0_01_ap() {
    let dir = golden_dir();
    let results = dir.join("results.json");
    let text = std::fs::read_to_string(&results).unwrap_or_else(|e| {
        panic!(
            "{}: {e} (the golden data is expected in tests/fixtures/kitti_eval)",
            results.display()
        )
    });
    let golden: Value = serde_json::from_str(&text).expect("results.json parses");
    let sets = golden["sets"].as_object().expect("results.json has `sets`");
    assert!(
        sets.len() >= 2,
        "expected both golden sets, found {}",
        sets.len()
    );
    let mut worst_overall = (String::new(), 0.0f64);
    for (name, golden_set) in sets {
        let set_dir: &Path = &dir.join(name);
        let report = evaluate_dirs(&set_dir.join("gt"), &set_dir.join("pred"), &Class::DAIR)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        let ours = report.to_json();
        let mut diffs = Vec::new();
        let mut errors = Vec::new();
        compare(golden_set, &ours, name, &mut diffs, &mut errors);
        assert!(errors.is_empty(), "{name}: {errors:#?}");
        // 2 samplings × (4 kinds × 3 classes × 3 difficulties × 2 overlaps + 9 overall).
        assert!(
            diffs.len() >= 162,
            "{name}: only {} numbers compared",
            diffs.len()
        );
        let bad: Vec<_> = diffs
            .iter()
            .filter(|(_, g, o)| (g - o).abs() > 0.01)
            .collect();
        let worst = diffs
            .iter()
            .map(|(p, g, o)| (p.clone(), (g - o).abs()))
            .fold((String::new(), 0.0), |m, d| if d.1 > m.1 { d } else { m });
        println!(
            "{name}: {} numbers compared, worst |diff| = {:.3e} at {}",
            diffs.len(),
            worst.1,
            worst.0
        );
        if worst.1 >= worst_overall.1 {
            worst_overall = worst;
        }
        assert!(
            bad.is_empty(),
            "{name}: {} numbers off by > 0.01: {bad:#?}",
            bad.len()
        );
    }
    println!(
        "worst |diff| over all sets = {:.3e} at {}",
        worst_overall.1, worst_overall.0
    );
}
