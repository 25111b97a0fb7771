//! Training end to end on generated synthetic scenes: the tiny preset (and its BEVHeight++
//! sibling, two lifts per frame) overfits a few frames, checkpoints resume exactly, frozen parts
//! keep their weights, and a trained model's heatmap peaks where the boxes are.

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
    opts.ema = Some(0.9);
    let full = train(&tiny(), &data, &opts).expect("uninterrupted run");
    assert_eq!(full.steps.len(), 3);
    let ck = out_a.join("checkpoints").join("epoch-0001");
    for f in [
        "model.bpk",
        "optim.bpk",
        "state.json",
        "config.yaml",
        "ema/model.bpk",
        "ema/config.yaml",
    ] {
        assert!(ck.join(f).is_file(), "{f} in {}", ck.display());
    }
    // The interrupted run's log (all three steps) is where the resumed run writes.
    let out_b = dir.path().join("b");
    std::fs::create_dir_all(&out_b).unwrap();
    std::fs::copy(out_a.join("loss.csv"), out_b.join("loss.csv")).unwrap();
    let mut opts_b = options(3, 5);
    opts_b.out = Some(out_b.clone());
    opts_b.resume = Some(ck);
    opts_b.ema = Some(0.9);
    let resumed = train(&tiny(), &data, &opts_b).expect("resumed run");
    let steps: Vec<usize> = resumed.steps.iter().map(|s| s.step).collect();
    assert_eq!(steps, vec![1, 2]);
    // Cut back to the checkpoint, then continued: every step logged once, in order.
    let log = std::fs::read_to_string(out_b.join("loss.csv")).unwrap();
    let logged: Vec<&str> = log
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    assert_eq!(logged, ["0", "1", "2"], "{log}");
    for (a, b) in full.steps[1..].iter().zip(&resumed.steps) {
        let rel = (a.loss - b.loss).abs() / a.loss;
        assert!(rel < 1e-4, "step {}: {} vs {}", a.step, a.loss, b.loss);
        assert_eq!(a.lr, b.lr);
    }
    // The moving average resumes too: after step 3 it is the same with and without the break,
    // and it is not the raw weights (the decay ramp gives steps 2 and 3 the weights 9/11, 3/4).
    let device = burn::tensor::Device::flex();
    let last = |out: &Path, part: &str| {
        let dir = out.join("checkpoints").join("epoch-0003").join(part);
        floats(
            &bevheight::train::checkpoint::load_model(&dir, &device)
                .expect("load")
                .0,
        )
    };
    let (ema_a, ema_b, raw_a) = (last(&out_a, "ema"), last(&out_b, "ema"), last(&out_a, ""));
    assert_eq!(ema_a.len(), raw_a.len());
    let resume_gap = max_abs_diff(&ema_a, &ema_b);
    // The raw weights, batch-norm statistics included, resume exactly: a checkpoint saves the
    // statistics with the last step's update folded in.
    let raw_gap = max_abs_diff(&raw_a, &last(&out_b, ""));
    assert!(raw_gap < 1e-3, "resumed weights off by {raw_gap}");
    let from_raw = max_abs_diff(&ema_a, &raw_a);
    assert!(
        resume_gap < from_raw / 100.0,
        "resumed average off by {resume_gap}, against {from_raw} from the raw weights"
    );
    // A different model configuration cannot resume this checkpoint.
    let mut other = tiny();
    other.head.head_conv = 8;
    let err = train(&other, &data, &opts_b).expect_err("config mismatch");
    assert!(
        err.to_string().contains("different model configuration"),
        "{err}"
    );
}

#[test]
fn resumed_run_keeps_the_batch_norm_statistics() {
    // Without --ema nothing else folds the last step's pending statistics update in before the
    // checkpoint is written (without the fix this measured the resumed weights off by 282).
    let dir = tempfile::tempdir().expect("tempdir");
    let data = dir.path().join("data");
    synth(&data, 5, 6);
    let out_a = dir.path().join("a");
    let mut opts = options(2, 5);
    opts.out = Some(out_a.clone());
    train(&tiny(), &data, &opts).expect("uninterrupted run");
    let out_b = dir.path().join("b");
    let mut opts_b = options(2, 5);
    opts_b.out = Some(out_b.clone());
    opts_b.resume = Some(out_a.join("checkpoints").join("epoch-0001"));
    train(&tiny(), &data, &opts_b).expect("resumed run");
    let device = burn::tensor::Device::flex();
    let weights = |out: &Path| {
        let ck = out.join("checkpoints").join("epoch-0002");
        floats(
            &bevheight::train::checkpoint::load_model(&ck, &device)
                .expect("load")
                .0,
        )
    };
    let gap = max_abs_diff(&weights(&out_a), &weights(&out_b));
    assert!(gap < 1e-3, "resumed weights off by {gap}");
}

#[test]
fn streamed_frames_train_like_held_ones() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = dir.path().join("data");
    synth(&data, 5, 9);
    // Fixed starting weights: burn's device RNG is shared with the tests running beside this one.
    let mut first = options(1, 5);
    first.out = Some(dir.path().join("init"));
    train(&tiny(), &data, &first).expect("initial run");
    let init = dir.path().join("init/checkpoints/epoch-0001/model.bpk");
    // Batches of 2 over 5 frames (the last one short), with the augmentation drawing per slot.
    let run = |stream: bool| {
        let mut opts = options(1, 2);
        opts.init = Some(init.clone());
        opts.augment = true;
        opts.stream = stream;
        train(&tiny(), &data, &opts).expect("run")
    };
    let (held, streamed) = (run(false), run(true));
    assert_eq!(held.num_samples, 5);
    assert_eq!(streamed.num_samples, 5);
    assert_eq!(held.steps.len(), 3);
    assert_eq!(streamed.steps.len(), 3);
    for (a, b) in held.steps.iter().zip(&streamed.steps) {
        let rel = (a.loss - b.loss).abs() / a.loss;
        assert!(
            rel < 1e-5,
            "step {}: held {} vs streamed {}",
            a.step,
            a.loss,
            b.loss
        );
        assert_eq!(a.lr, b.lr);
    }
    // A frame that turns bad after listing is named when its batch comes up.
    let bad = data
        .join("label/camera")
        .read_dir()
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    std::fs::write(&bad, "not json").unwrap();
    let mut opts = options(1, 2);
    opts.stream = true;
    let err = train(&tiny(), &data, &opts).expect_err("bad label");
    let id = bad.file_stem().unwrap().to_string_lossy().to_string();
    assert!(err.to_string().contains(&id), "{err}");
}

#[test]
fn augmentation_draws_follow_the_official_distributions() {
    use bevheight::train::dataset::augmentation_draw;
    let draws: Vec<_> = (0..4000).map(|s| augmentation_draw(3, s, s % 5)).collect();
    assert_eq!(
        draws,
        (0..4000)
            .map(|s| augmentation_draw(3, s, s % 5))
            .collect::<Vec<_>>()
    );
    let kept: Vec<_> = draws.iter().flatten().collect();
    let frac = kept.len() as f64 / draws.len() as f64;
    assert!((0.46..0.54).contains(&frac), "augmented fraction {frac}");
    let sd = |f: &dyn Fn(&bevheight::geometry::perturb::OfficialAugmentation) -> f64| {
        let v: Vec<f64> = kept.iter().map(|a| f(a)).collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (
            m,
            (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt(),
        )
    };
    let (m_roll, sd_roll) = sd(&|a| a.roll_deg);
    let (m_pitch, sd_pitch) = sd(&|a| a.pitch_deg);
    let (m_ratio, sd_ratio) = sd(&|a| a.ratio);
    assert!(
        m_roll.abs() < 0.15 && (1.85..2.15).contains(&sd_roll),
        "roll {m_roll} {sd_roll}"
    );
    assert!(
        m_pitch.abs() < 0.05 && (0.62..0.72).contains(&sd_pitch),
        "pitch {m_pitch} {sd_pitch}"
    );
    assert!(
        (m_ratio - 1.0).abs() < 0.015 && (0.18..0.22).contains(&sd_ratio),
        "ratio {m_ratio} {sd_ratio}"
    );
    assert!(kept.iter().all(|a| (0.4..=1.6).contains(&a.ratio)));
}

#[test]
fn augmented_samples_keep_targets_and_rebuild_the_camera() {
    use bevheight::geometry::perturb::OfficialAugmentation;
    use bevheight::train::TargetConfig;
    use bevheight::train::dataset::{augment, load_sample, load_sample_keep_raw};
    let dir = tempfile::tempdir().expect("tempdir");
    synth(dir.path(), 1, 21);
    let cfg = tiny();
    let tcfg = TargetConfig::from_model(&cfg).expect("targets");
    let device = burn::tensor::Device::flex();
    let plain = load_sample(dir.path(), "000000", &cfg, &tcfg, &device).expect("sample");
    assert!(plain.raw.is_none());
    let aug = OfficialAugmentation {
        ratio: 1.1,
        roll_deg: 2.0,
        pitch_deg: -0.5,
    };
    let err = augment(&plain, &aug, &cfg, &device).expect_err("no raw image");
    assert!(err.to_string().contains("raw image"), "{err}");
    let sample = load_sample_keep_raw(dir.path(), "000000", &cfg, &tcfg, &device).expect("raw");
    assert_eq!(sample.image, plain.image);
    // The identity draw changes nothing.
    let identity = OfficialAugmentation {
        ratio: 1.0,
        roll_deg: 0.0,
        pitch_deg: 0.0,
    };
    let same = augment(&sample, &identity, &cfg, &device).expect("identity");
    assert_eq!(same.mlp_input, sample.mlp_input);
    let max_diff = same
        .image
        .iter()
        .zip(&sample.image)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(
        max_diff < 1e-5,
        "identity warp changed the image by {max_diff}"
    );
    // A real draw: new camera (MLP input: focal and rotation), new image, same targets.
    let moved = augment(&sample, &aug, &cfg, &device).expect("augmented");
    assert_eq!(moved.boxes, sample.boxes);
    assert_eq!(moved.targets, sample.targets);
    let fx_ratio = moved.mlp_input[0] / sample.mlp_input[0];
    assert!((fx_ratio - 1.1).abs() < 1e-4, "fx scaled by {fx_ratio}");
    assert_ne!(moved.mlp_input[2..], sample.mlp_input[2..]);
    let changed = moved
        .image
        .iter()
        .zip(&sample.image)
        .filter(|(a, b)| (*a - *b).abs() > 0.05)
        .count();
    assert!(
        changed > sample.image.len() / 4,
        "the warp changed only {changed} of {} values",
        sample.image.len()
    );
}

#[test]
fn mirrored_samples_flip_the_image_the_boxes_and_the_targets() {
    use bevheight::train::TargetConfig;
    use bevheight::train::dataset::{flip_draw, load_sample, load_sample_keep_raw, mirror_sample};
    let dir = tempfile::tempdir().expect("tempdir");
    synth(dir.path(), 1, 23);
    // At 640×352 the input is the image's bottom rows at scale 1, so its flip is exact.
    let cfg = ModelConfig::preset("bevheight_synth_tiny_640").expect("640 preset");
    let tcfg = TargetConfig::from_model(&cfg).expect("targets");
    let device = burn::tensor::Device::flex();
    let plain = load_sample(dir.path(), "000000", &cfg, &tcfg, &device).expect("sample");
    let err = mirror_sample(&plain, &cfg, &tcfg, &device).expect_err("no raw image");
    assert!(err.to_string().contains("raw image"), "{err}");
    let sample = load_sample_keep_raw(dir.path(), "000000", &cfg, &tcfg, &device).expect("raw");
    let mirrored = mirror_sample(&sample, &cfg, &tcfg, &device).expect("mirrored");
    // The network input is the flipped input.
    let (h, w) = (cfg.input.height, cfg.input.width);
    let mut diff = 0.0f64;
    for c in 0..3 {
        for row in 0..h {
            for col in 0..w {
                let a = sample.image[(c * h + row) * w + col];
                let b = mirrored.image[(c * h + row) * w + (w - 1 - col)];
                diff += f64::from((a - b).abs());
            }
        }
    }
    let mean = diff / sample.image.len() as f64;
    assert!(mean < 1e-6, "mean |Δ| against the flipped input {mean}");
    // Boxes at (x, −y) with yaw −yaw; the car heatmap is the original with its rows reversed.
    assert!(!sample.boxes.is_empty());
    for (a, b) in sample.boxes.iter().zip(&mirrored.boxes) {
        assert_eq!(
            (b.bbox[0], b.bbox[1], b.bbox[6]),
            (a.bbox[0], -a.bbox[1], -a.bbox[6])
        );
    }
    let (real, seen) = (&sample.targets[0].heatmap, &mirrored.targets[0].heatmap);
    let side = ((real.len() / sample.targets[0].num_classes) as f64).sqrt() as usize;
    let cells = real.len();
    let same = (0..cells)
        .filter(|&i| {
            let (plane, row, col) = (i / (side * side), (i / side) % side, i % side);
            let j = plane * side * side + (side - 1 - row) * side + col;
            (real[i] - seen[j]).abs() < 1e-6
        })
        .count();
    assert!(real.contains(&1.0), "the scene has car peaks");
    assert!(
        same * 1000 >= cells * 995,
        "{same} of {cells} heatmap cells mirror"
    );
    assert_ne!(mirrored.mlp_input, sample.mlp_input);
    // Twice mirrored is the sample again.
    let back = mirror_sample(&mirrored, &cfg, &tcfg, &device).expect("back");
    assert_eq!(back.targets, sample.targets);
    // Half the draws flip.
    let flips = (0..4000).filter(|&s| flip_draw(5, s, s % 5)).count();
    assert!((1850..2150).contains(&flips), "{flips} of 4000 flipped");
}

#[test]
fn training_with_flips_runs_and_refuses_a_grid_off_centre() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = dir.path().join("data");
    synth(&data, 3, 25);
    let mut opts = options(1, 3);
    opts.flip = true;
    let report = train(&tiny(), &data, &opts).expect("flip run");
    assert!(report.steps.iter().all(|s| s.loss.is_finite()));
    let mut off = tiny();
    off.grid.y = [-30.0, 46.8, 1.2];
    let err = train(&off, &data, &opts).expect_err("off-centre grid");
    assert!(
        err.to_string().contains("--flip") && err.to_string().contains("grid.y"),
        "{err}"
    );
}

#[test]
fn bevheight_plus_samples_carry_both_lifts_and_overfit_five_scenes() {
    use bevheight::train::TargetConfig;
    use bevheight::train::dataset::{augment, load_sample, load_sample_keep_raw};
    let dir = tempfile::tempdir().expect("tempdir");
    synth(dir.path(), 5, 11);
    let cfg = ModelConfig::preset("bevheight_plus_synth_tiny").expect("plus preset");
    assert_eq!(cfg.lift_bins(), vec![44, 16]);
    // One pooling index per lift ([depth, height]), also after the augmentation; the
    // single-lift model keeps one.
    let tcfg = TargetConfig::from_model(&cfg).expect("targets");
    let device = burn::tensor::Device::flex();
    let s = load_sample(dir.path(), "000000", &cfg, &tcfg, &device).expect("sample");
    assert_eq!(s.pools.len(), 2);
    let raw = load_sample_keep_raw(dir.path(), "000000", &cfg, &tcfg, &device).expect("raw");
    let aug = bevheight::geometry::perturb::OfficialAugmentation {
        ratio: 1.1,
        roll_deg: 1.0,
        pitch_deg: 0.3,
    };
    assert_eq!(
        augment(&raw, &aug, &cfg, &device).expect("aug").pools.len(),
        2
    );
    let ttcfg = TargetConfig::from_model(&tiny()).expect("targets");
    let one = load_sample(dir.path(), "000000", &tiny(), &ttcfg, &device).expect("sample");
    assert_eq!(one.pools.len(), 1);

    // 5 frames, batch 5, 12 steps, as the single-lift overfit test. Measured once: 14.9, 10.2,
    // 7.6 … 1.84, 1.61, 1.44.
    let report = train(&cfg, dir.path(), &options(12, 5)).expect("train");
    let losses: Vec<f32> = report.steps.iter().map(|s| s.loss).collect();
    eprintln!("bevheight++ losses: {losses:?}");
    assert_eq!(losses.len(), 12);
    let (first, last) = (mean(&losses[..3]), mean(&losses[9..]));
    assert!(
        last < first / 2.0,
        "loss must fall at least 2×: first 3 steps {first}, last 3 {last}"
    );
    assert!(report.steps.iter().all(|s| s.grad_norm.is_finite()));
}

/// The largest element-wise difference of two equally long float lists.
fn max_abs_diff(x: &[f32], y: &[f32]) -> f32 {
    x.iter()
        .zip(y)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max)
}

/// Every float of `m` (parameters and BatchNorm running statistics), in visiting order.
fn floats<M: burn::module::Module>(m: &M) -> Vec<f32> {
    use burn::module::{ModuleVisitor, Param};
    use burn::tensor::Tensor;
    struct Collect(Vec<f32>);
    impl ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let v = param.val().into_data().try_into_vec::<f32>().expect("f32");
            self.0.extend(v);
        }
    }
    let mut c = Collect(Vec::new());
    m.visit(&mut c);
    c.0
}

#[test]
fn frozen_parts_keep_their_weights_bit_identical() {
    use bevheight::train::FreezePart;
    use bevheight::train::trainer::initial_model;
    let dir = tempfile::tempdir().expect("tempdir");
    synth(dir.path(), 5, 13);
    let cfg = tiny();
    let mut opts = options(2, 5);
    opts.freeze = vec![FreezePart::DepthBranch, FreezePart::ImageBackbone];
    let start = initial_model(&cfg, &opts, &burn::tensor::Device::flex().autodiff()).expect("m0");
    // Two steps: the second would catch a part that the first step unfroze.
    let report = train(&cfg, dir.path(), &opts).expect("train");
    assert_eq!(report.steps.len(), 2);
    let m = &report.model;
    assert!(floats(&start.backbone.height_net) == floats(&m.backbone.height_net));
    assert!(floats(&start.backbone.img_backbone) == floats(&m.backbone.img_backbone));
    assert!(floats(&start.backbone.img_neck) == floats(&m.backbone.img_neck));
    let (h0, h1) = (floats(&start.head), floats(&m.head));
    let moved = h0.iter().zip(&h1).filter(|(a, b)| a != b).count();
    assert!(
        moved > h0.len() / 2,
        "the unfrozen head moved only {moved} of {} values",
        h0.len()
    );

    // Only the depth branch frozen: the image backbone trains again.
    opts.freeze = vec![FreezePart::DepthBranch];
    let report = train(&cfg, dir.path(), &opts).expect("train");
    let m = &report.model;
    assert!(floats(&start.backbone.height_net) == floats(&m.backbone.height_net));
    assert!(floats(&start.backbone.img_backbone) != floats(&m.backbone.img_backbone));

    // Parts the model lacks, and freezing everything, are refused by name.
    opts.freeze = vec![FreezePart::Fusion];
    let err = train(&cfg, dir.path(), &opts).expect_err("no fusion");
    assert!(err.to_string().contains("no DHFusion"), "{err}");
    opts.freeze = vec![
        FreezePart::ImageBackbone,
        FreezePart::DepthBranch,
        FreezePart::BevHead,
    ];
    let err = train(&cfg, dir.path(), &opts).expect_err("all frozen");
    assert!(err.to_string().contains("nothing would train"), "{err}");
}

/// `--height-loss`: the labels come from the rendered height maps, the height loss falls while
/// the detector trains, BEVHeight++ supervises only its height bins, and a missing height map
/// or a depth-only preset is refused with the reason.
#[test]
fn height_loss_learns_the_rendered_heights() {
    use bevheight::geometry::perturb::OfficialAugmentation;
    use bevheight::train::TargetConfig;
    use bevheight::train::dataset::{augment, load_sample, load_sample_keep_raw};
    use bevheight::train::height_labels::NO_LABEL;
    let dir = tempfile::tempdir().expect("tempdir");
    synth(dir.path(), 5, 11);
    let cfg = tiny();
    let mut tcfg = TargetConfig::from_model(&cfg).expect("targets");
    let device = burn::tensor::Device::flex();
    let plain = load_sample(dir.path(), "000000", &cfg, &tcfg, &device).expect("sample");
    assert_eq!(plain.height_targets, None);
    tcfg.height_loss = Some(1.0);
    let s = load_sample(dir.path(), "000000", &cfg, &tcfg, &device).expect("sample");
    let labels = s.height_targets.expect("targets").labels();
    let (fh, fw) = cfg.feature_size();
    assert_eq!(labels.len(), fh * fw);
    // The road (bin 0) fills the bottom row; objects give higher bins elsewhere.
    assert!(labels[(fh - 1) * fw..].iter().filter(|&&l| l == 0).count() > fw / 2);
    assert!(labels.iter().any(|&l| l > 4), "{labels:?}");
    assert!(
        labels
            .iter()
            .all(|&l| l == NO_LABEL || (0..32).contains(&l))
    );
    // The mix rule keeps the objects the lowest surface (mostly road) hides.
    let mut mix_cfg = tcfg.clone();
    mix_cfg.height_rule = bevheight::train::height_labels::HeightRule::Mix;
    let mix = load_sample(dir.path(), "000000", &cfg, &mix_cfg, &device).expect("sample");
    let mix = mix.height_targets.expect("mix targets").labels();
    let above = |l: &[i32]| l.iter().filter(|&&b| b > 4).count();
    assert!(
        above(&mix) > above(&labels),
        "{} vs {}",
        above(&mix),
        above(&labels)
    );
    // The augmentation warps the height map with the image: an identity draw keeps the labels,
    // a rolled and zoomed one moves them but keeps the road at the bottom.
    let raw = load_sample_keep_raw(dir.path(), "000000", &cfg, &tcfg, &device).expect("raw");
    let same = OfficialAugmentation {
        ratio: 1.0,
        roll_deg: 0.0,
        pitch_deg: 0.0,
    };
    let kept = augment(&raw, &same, &cfg, &device).expect("identity draw");
    assert_eq!(
        kept.height_targets.map(|t| t.labels()),
        Some(labels.clone())
    );
    let rolled = OfficialAugmentation {
        ratio: 1.2,
        roll_deg: 3.0,
        pitch_deg: 0.5,
    };
    let moved = augment(&raw, &rolled, &cfg, &device).expect("draw");
    let moved = moved.height_targets.expect("augmented targets").labels();
    assert_ne!(moved, labels);
    assert!(moved[(fh - 1) * fw..].iter().filter(|&&l| l == 0).count() > fw / 2);

    // 12 steps of batch 5. Measured once: height loss 4.45, 4.23, 3.87 … 0.97, 0.87, 0.80.
    let mut opts = options(12, 5);
    opts.height_loss = Some(1.0);
    let report = train(&cfg, dir.path(), &opts).expect("train");
    let height: Vec<f32> = report.steps.iter().map(|s| s.height).collect();
    let total: Vec<f32> = report.steps.iter().map(|s| s.loss).collect();
    eprintln!("height losses: {height:?}");
    let (first, last) = (mean(&height[..3]), mean(&height[9..]));
    assert!(
        last < 0.8 * first,
        "the height loss must fall: first 3 steps {first}, last 3 {last}"
    );
    assert!(mean(&total[9..]) < mean(&total[..3]) / 2.0, "{total:?}");

    // BEVHeight++: the loss reads the height bins after the depth bins.
    let plus = ModelConfig::preset("bevheight_plus_synth_tiny").expect("plus preset");
    let mut one = options(1, 5);
    one.height_loss = Some(1.0);
    one.height_rule = bevheight::train::height_labels::HeightRule::Mix;
    let r = train(&plus, dir.path(), &one).expect("plus with the height loss");
    assert!(r.steps[0].height > 0.0 && r.steps[0].height.is_finite());

    let depth = ModelConfig::preset("bevdepth_synth_tiny").expect("depth preset");
    let err = train(&depth, dir.path(), &one).unwrap_err().to_string();
    assert!(err.contains("height lift"), "{err}");

    std::fs::remove_file(dir.path().join("height").join("000002.png")).unwrap();
    let err = train(&cfg, dir.path(), &one).unwrap_err().to_string();
    assert!(
        err.contains("000002.png") && err.contains("--height-loss"),
        "{err}"
    );
}
