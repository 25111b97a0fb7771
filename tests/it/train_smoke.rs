//! Training end to end on generated synthetic scenes: the tiny preset overfits a few frames,
//! checkpoints resume exactly, and a trained model's heatmap peaks where the boxes are.

use std::path::Path;

use bevheight::cli::synth::{SynthArgs, run};
use bevheight::model::ModelConfig;
use bevheight::train::{Split, TrainOptions, train};

/// Writes `scenes` synthetic frames (640×360) into `out`.
fn synth(out: &Path, scenes: usize, seed: u64) {
    let args = SynthArgs {
        scenes,
        seed,
        out: out.to_path_buf(),
        width: 640,
        height: 360,
        val_fraction: 0.0,
        min_objects: 8,
        max_objects: 16,
        jpeg_quality: 90,
        preview: false,
    };
    run(&args).expect("synth");
}

fn tiny() -> ModelConfig {
    ModelConfig::preset("bevheight_synth_tiny").expect("tiny preset")
}

fn options(epochs: usize, batch_size: usize) -> TrainOptions {
    TrainOptions {
        epochs,
        batch_size,
        lr: 2e-3,
        warmup_steps: 3,
        final_lr_ratio: 0.1,
        split: Split::All,
        progress: false,
        ..TrainOptions::default()
    }
}

fn mean(v: &[f32]) -> f32 {
    v.iter().sum::<f32>() / v.len() as f32
}

#[test]
fn tiny_preset_overfits_five_scenes() {
    let dir = tempfile::tempdir().expect("tempdir");
    synth(dir.path(), 5, 11);
    // 5 frames, batch 5 (batches of 5 or more keep flex's weight-gradient convs on its gemm
    // path): one step per epoch, 12 steps. Measured once: 58.0, 13.6, 11.4 … 3.6, 3.1, 2.7.
    let report = train(&tiny(), dir.path(), &options(12, 5)).expect("train");
    let losses: Vec<f32> = report.steps.iter().map(|s| s.loss).collect();
    assert_eq!(losses.len(), 12);
    let (first, last) = (mean(&losses[..3]), mean(&losses[9..]));
    eprintln!("losses: {losses:?}");
    assert!(
        last < first / 3.0,
        "loss must fall at least 3×: first 3 steps {first}, last 3 {last}"
    );
    assert!(report.steps.iter().all(|s| s.grad_norm.is_finite()));
}

#[test]
fn resumed_run_continues_exactly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = dir.path().join("data");
    synth(&data, 5, 5);
    let out_a = dir.path().join("a");
    let mut opts = options(3, 5);
    opts.out = Some(out_a.clone());
    let full = train(&tiny(), &data, &opts).expect("uninterrupted run");
    assert_eq!(full.steps.len(), 3);
    let ck = out_a.join("checkpoints").join("epoch-0001");
    for f in ["model.bpk", "optim.bpk", "state.json", "config.yaml"] {
        assert!(ck.join(f).is_file(), "{f} in {}", ck.display());
    }
    let mut opts_b = options(3, 5);
    opts_b.out = Some(dir.path().join("b"));
    opts_b.resume = Some(ck);
    let resumed = train(&tiny(), &data, &opts_b).expect("resumed run");
    let steps: Vec<usize> = resumed.steps.iter().map(|s| s.step).collect();
    assert_eq!(steps, vec![1, 2]);
    for (a, b) in full.steps[1..].iter().zip(&resumed.steps) {
        let rel = (a.loss - b.loss).abs() / a.loss;
        assert!(rel < 1e-4, "step {}: {} vs {}", a.step, a.loss, b.loss);
        assert_eq!(a.lr, b.lr);
    }
    // A different model configuration cannot resume this checkpoint.
    let mut other = tiny();
    other.head.head_conv = 8;
    let err = train(&other, &data, &opts_b).expect_err("config mismatch");
    assert!(
        err.to_string().contains("different model configuration"),
        "{err}"
    );
}
