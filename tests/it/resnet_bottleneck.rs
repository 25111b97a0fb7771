//! Bottleneck ResNet-50/101 (and a strided/dilated variant) against PyTorch/torchvision.
//!
//! The golden covers only BasicBlock. These fixtures (`tests/fixtures/resnet/`, written by
//! `scripts/make_resnet_fixtures.py`, PyTorch not needed here) hold torchvision-keyed random
//! weights with randomised BatchNorm running statistics, a seeded input and the float64
//! PyTorch outputs of the stem and of every stage. Each fixture's `ResNetConfig` is read from
//! `manifest.json`; the weights go through [`weights::load_resnet_safetensors`], the strict
//! loader with the official key remaps.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use bevheight::model::config::ResNetConfig;
use bevheight::model::resnet::ResNet;
use bevheight::model::weights::{self, KeyProblem, WeightsError};
use burn::tensor::{Device, Tensor, TensorData};
use safetensors::{Dtype, SafeTensors};

/// Bound on `max |ours − torch| / max |torch|` per output (float32 vs a float64 reference).
const REL_TOL: f32 = 1e-4;

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/resnet");

fn fixture(name: &str) -> PathBuf {
    Path::new(FIXTURES).join(name)
}

struct Fixture {
    name: String,
    config: ResNetConfig,
    weights: PathBuf,
    outputs: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
}

fn read_f32s(path: &Path) -> BTreeMap<String, (Vec<usize>, Vec<f32>)> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let st = SafeTensors::deserialize(&bytes).expect("fixture safetensors");
    st.tensors()
        .into_iter()
        .map(|(name, view)| {
            assert_eq!(view.dtype(), Dtype::F32, "{name}");
            let values = view
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            (name, (view.shape().to_vec(), values))
        })
        .collect()
}

fn fixtures() -> Vec<Fixture> {
    let text = std::fs::read_to_string(fixture("manifest.json")).expect("manifest.json");
    let manifest: serde_json::Value = serde_json::from_str(&text).expect("manifest JSON");
    manifest["fixtures"]
        .as_array()
        .expect("fixtures list")
        .iter()
        .map(|f| Fixture {
            name: f["name"].as_str().expect("name").to_string(),
            config: serde_json::from_value(f["config"].clone()).expect("ResNetConfig"),
            weights: fixture(f["weights"].as_str().expect("weights")),
            outputs: read_f32s(&fixture(f["outputs"].as_str().expect("outputs"))),
        })
        .collect()
}

fn load(f: &Fixture, device: &Device) -> ResNet {
    let mut net = ResNet::new(&f.config, device);
    let report = weights::load_resnet_safetensors(&mut net, &f.weights)
        .unwrap_or_else(|e| panic!("{}: {e}", f.name));
    assert!(
        report
            .ignored
            .iter()
            .all(|k| k.ends_with(".num_batches_tracked")),
        "{}: only BN counters are ignored: {:?}",
        f.name,
        report.ignored
    );
    net
}

/// `(max |Δ|, max |ref|)` of one output.
fn diff(got: &Tensor<4>, want: &(Vec<usize>, Vec<f32>)) -> (f32, f32) {
    assert_eq!(got.dims().to_vec(), want.0, "shape");
    let got = got.to_data().try_to_vec::<f32>().expect("f32");
    let max_ref = want.1.iter().fold(0f32, |m, v| m.max(v.abs()));
    let max_abs = got.iter().zip(&want.1).fold(0f32, |m, (g, w)| {
        m.max(if (g - w).is_nan() {
            f32::INFINITY
        } else {
            (g - w).abs()
        })
    });
    (max_abs, max_ref)
}

#[test]
fn bottleneck_stages_match_pytorch() {
    let device = Device::flex();
    let all = fixtures();
    let names: Vec<&str> = all.iter().map(|f| f.name.as_str()).collect();
    assert!(
        names.contains(&"r50_w8") && names.contains(&"r101_w4"),
        "R50 and R101 fixtures present: {names:?}"
    );
    println!(
        "{:<16} {:<8} {:<18} {:>10} {:>9} {:>10}",
        "fixture", "output", "shape", "max|Δ|", "max|ref|", "rel"
    );
    let mut failures = Vec::new();
    for f in &all {
        assert!(
            f.config
                .arch()
                .is_some_and(|a| a.0 == bevheight::model::config::BlockKind::Bottleneck),
            "{}: a Bottleneck depth",
            f.name
        );
        let net = load(f, &device);
        let (shape, values) = &f.outputs["input"];
        let x: Tensor<4> =
            Tensor::from_data(TensorData::new(values.clone(), shape.clone()), &device);
        let mut got = vec![("stem".to_string(), net.stem(x.clone()))];
        let stages = net.forward(x);
        assert_eq!(stages.len(), f.config.out_indices.len(), "{}", f.name);
        for (&i, t) in f.config.out_indices.iter().zip(stages) {
            got.push((format!("layer{}", i + 1), t));
        }
        for (name, t) in &got {
            let want = &f.outputs[name];
            let (max_abs, max_ref) = diff(t, want);
            let rel = max_abs / max_ref;
            println!(
                "{:<16} {:<8} {:<18} {:>10.3e} {:>9.3} {:>10.3e}",
                f.name,
                name,
                format!("{:?}", want.0),
                max_abs,
                max_ref,
                rel
            );
            // A zero reference would make the ratio meaningless: the fixtures are O(1).
            assert!(max_ref > 0.1, "{} {name}: degenerate reference", f.name);
            if rel.is_nan() || rel > REL_TOL {
                failures.push(format!("{} {name}: rel {rel:.3e} > {REL_TOL:e}", f.name));
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

#[test]
fn resnet_weights_for_another_depth_or_width_are_named_errors() {
    let device = Device::flex();
    let all = fixtures();
    let r50 = all.iter().find(|f| f.name == "r50_w8").expect("r50_w8");
    // R50 weights into an R101 network: the extra layer3 blocks are missing.
    let mut r101 = ResNet::new(
        &ResNetConfig {
            depth: 101,
            ..r50.config.clone()
        },
        &device,
    );
    match weights::load_resnet_safetensors(&mut r101, &r50.weights) {
        Err(WeightsError::Keys { problems, .. }) => {
            assert!(
                problems.iter().any(|p| matches!(p,
                    KeyProblem::Missing { path, .. } if path.starts_with("layer3.22.conv1"))),
                "{problems:?}"
            );
            assert!(
                problems.iter().all(
                    |p| matches!(p, KeyProblem::Missing { path, .. } if path.starts_with("layer3."))
                ),
                "only layer3 blocks 6..22 are missing: {problems:?}"
            );
        }
        other => panic!("expected key problems, got {other:?}"),
    }
    // Base width 16 instead of 8: the stem conv names its key and both shapes.
    let mut wide = ResNet::new(
        &ResNetConfig {
            base_channels: 16,
            ..r50.config.clone()
        },
        &device,
    );
    let err = weights::load_resnet_safetensors(&mut wide, &r50.weights)
        .expect_err("wrong width must fail");
    let text = err.to_string();
    assert!(
        text.contains("conv1.weight")
            && text.contains("[8, 3, 7, 7]")
            && text.contains("[16, 3, 7, 7]"),
        "{text}"
    );
}
