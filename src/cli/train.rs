//! `bevheight train`: trains a preset on a DAIR-V2X-I folder (real or `bevheight synth`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};

use crate::model::ModelConfig;
use crate::train::{Split, TrainOptions, train};

/// Arguments of `bevheight train`.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    /// Model preset name (`config/models/NAME.yaml`, e.g. `bevheight_synth_tiny`) or a path to
    /// a model YAML.
    #[arg(long)]
    pub preset: String,
    /// DAIR-V2X-I folder (`image/`, `calib/`, `label/camera/`).
    #[arg(long)]
    pub data: PathBuf,
    /// Frames to train on.
    #[arg(long, value_enum, default_value_t = Split::Train)]
    pub split: Split,
    /// Epochs in total (a resumed run continues up to this many).
    #[arg(long, default_value_t = 20)]
    pub epochs: usize,
    /// Samples per optimiser step.
    #[arg(long, default_value_t = 4)]
    pub batch_size: usize,
    /// Peak learning rate (warm-up, then cosine decay to 1 % of it).
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// AdamW weight decay (official 1e-7).
    #[arg(long, default_value_t = 1e-7)]
    pub weight_decay: f64,
    /// Linear warm-up steps (at most a tenth of the run).
    #[arg(long, default_value_t = 100)]
    pub warmup_steps: usize,
    /// Global gradient-norm limit (official 5).
    #[arg(long, default_value_t = 5.0)]
    pub grad_clip: f32,
    /// Seed of the initial weights and the sample order.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder: `loss.csv` and `checkpoints/epoch-NNNN/`.
    #[arg(long, default_value = "train-out")]
    pub out: PathBuf,
    /// Save a checkpoint every this many epochs (and after the last).
    #[arg(long, default_value_t = 1)]
    pub checkpoint_every: usize,
    /// Resume from a checkpoint folder (model, optimiser, step).
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Initial weights: a burn record (`.bpk`) or official weights (`.safetensors`, `.ckpt`).
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Stop after this many optimiser steps in total.
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// The official intrinsic/extrinsic augmentation of spec §4.6 (focal ratio N(1, 0.2),
    /// roll N(0, 2°), pitch N(0, 0.67°), on half the samples), image and lift table rebuilt
    /// per draw.
    #[arg(long)]
    pub augment: bool,
    /// Train half the samples mirrored: the image flipped left to right with the mirrored
    /// calibration, the boxes at (x, −y) with yaw −yaw (exact, like `--flip-test` at test
    /// time). Needs a preset whose BEV grid is centred on y = 0.
    #[arg(long)]
    pub flip: bool,
    /// Keep a part fixed (repeatable): `image-backbone`, `depth-branch` (HeightNet), `fusion`
    /// (BEVHeight++ DHFusion) or `bev-head`. Multi-stage training: train, then `--init` the
    /// previous stage's `model.bpk` with the trained parts frozen.
    #[arg(long, value_enum)]
    pub freeze: Vec<crate::train::FreezePart>,
    /// Box-loss weights of the ten regression channels, comma-separated, in the order
    /// `reg_x,reg_y,z,l,w,h,sin,cos,vx,vy` (official `1,1,1,1,1,1,1,1,0.5,0.5`), e.g. a
    /// heavier heading with `…,2,2,0.5,0.5`.
    #[arg(long, value_delimiter = ',')]
    pub code_weights: Option<Vec<f32>>,
    /// Read each batch's frames from disk when it is trained on instead of preprocessing them
    /// all into memory first: for data sets larger than memory (every 1280×704 frame held takes
    /// about 13 MB). Same result, slower by the loading.
    #[arg(long)]
    pub stream: bool,
    /// Supervise the height distribution with each frame's `height/{id}.png` (the surface
    /// height per pixel `bevheight synth` writes): binary cross-entropy against each feature
    /// cell's target (see `--height-rule`), times this weight (BEVHeight++'s `get_height_loss`
    /// uses 3). With `--augment` the height map is warped with the image.
    #[arg(long, value_name = "WEIGHT")]
    pub height_loss: Option<f32>,
    /// What `--height-loss` trains each feature cell towards: `lowest` (the official one-hot
    /// bin of the patch's lowest surface, mostly the road) or `mix` (the patch's share of
    /// pixels per bin, objects included).
    #[arg(long, value_enum, default_value_t)]
    pub height_rule: crate::train::height_labels::HeightRule,
    /// Keep a moving average of the weights with this decay (e.g. 0.998: about the last 500
    /// steps) and save it with each checkpoint as `epoch-NNNN/ema/`, which `import` and
    /// `average` read like a checkpoint folder (`--init` takes its `ema/model.bpk`).
    #[arg(long, value_name = "DECAY")]
    pub ema: Option<f64>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// The model configuration named by `--preset`: a shipped preset name or a YAML file.
///
/// # Errors
/// When the name is neither a preset nor a readable, valid YAML file.
pub fn resolve_preset(preset: &str) -> Result<ModelConfig> {
    if let Some(cfg) = ModelConfig::preset(preset) {
        return Ok(cfg);
    }
    let path = PathBuf::from(preset);
    if !path.is_file() {
        let names: Vec<&str> = crate::model::config::PRESETS.iter().map(|p| p.0).collect();
        bail!(
            "--preset {preset}: neither a preset ({}) nor a YAML file",
            names.join(", ")
        );
    }
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {preset}"))?;
    ModelConfig::from_yaml(&text).with_context(|| format!("--preset {preset}"))
}

/// Runs the job.
pub fn run(args: &TrainArgs) -> Result<ExitCode> {
    let cfg = resolve_preset(&args.preset)?;
    let code_weights = match &args.code_weights {
        None => None,
        Some(w) => Some(<[f32; 10]>::try_from(w.as_slice()).map_err(|_| {
            anyhow::anyhow!(
                "--code-weights takes 10 comma-separated values \
                 (reg_x,reg_y,z,l,w,h,sin,cos,vx,vy), got {}",
                w.len()
            )
        })?),
    };
    let opts = TrainOptions {
        epochs: args.epochs,
        batch_size: args.batch_size,
        lr: args.lr,
        weight_decay: args.weight_decay,
        warmup_steps: args.warmup_steps,
        grad_clip: args.grad_clip,
        seed: args.seed,
        split: args.split,
        out: Some(args.out.clone()),
        checkpoint_every: args.checkpoint_every,
        resume: args.resume.clone(),
        init: args.init.clone(),
        max_steps: args.max_steps,
        progress: !args.quiet,
        augment: args.augment,
        flip: args.flip,
        freeze: args.freeze.clone(),
        code_weights,
        stream: args.stream,
        height_loss: args.height_loss,
        height_rule: args.height_rule,
        ema: args.ema,
        ..TrainOptions::default()
    };
    let report = train(&cfg, &args.data, &opts)?;
    let first = report.steps.first().map(|s| s.loss);
    let last = report.steps.last().map(|s| s.loss);
    tracing::info!(
        samples = report.num_samples,
        steps = report.steps.len(),
        first_loss = first,
        last_loss = last,
        "done; last checkpoint {}",
        report
            .last_checkpoint
            .as_ref()
            .map_or("none".into(), |p| p.display().to_string())
    );
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::FreezePart;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        train: TrainArgs,
    }

    #[test]
    fn freeze_is_repeatable_and_names_its_values() {
        let base = ["bevheight", "--preset", "p", "--data", "d"];
        let cli = Cli::try_parse_from(base).expect("no --freeze");
        assert!(cli.train.freeze.is_empty());
        let args = base
            .iter()
            .chain(&["--freeze", "depth-branch", "--freeze", "image-backbone"]);
        let cli = Cli::try_parse_from(args).expect("two parts");
        assert_eq!(
            cli.train.freeze,
            vec![FreezePart::DepthBranch, FreezePart::ImageBackbone]
        );
        let err = Cli::try_parse_from(base.iter().chain(&["--freeze", "neck"]))
            .expect_err("unknown part")
            .to_string();
        assert!(
            err.contains("depth-branch") && err.contains("bev-head"),
            "{err}"
        );
    }

    #[test]
    fn code_weights_are_ten_comma_separated_values() {
        let base = ["bevheight", "--preset", "p", "--data", "d"];
        let cli = Cli::try_parse_from(base).expect("no --code-weights");
        assert_eq!(cli.train.code_weights, None);
        let args = base
            .iter()
            .chain(&["--code-weights", "1,1,1,1,1,1,2,2,0.5,0.5"]);
        let cli = Cli::try_parse_from(args).expect("ten weights");
        assert_eq!(
            cli.train.code_weights,
            Some(vec![1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 0.5, 0.5])
        );
        let mut short = Cli::try_parse_from(base.iter().chain(&["--code-weights", "1,2"]))
            .expect("parses")
            .train;
        short.preset = "bevheight_synth_tiny".into();
        let err = run(&short).expect_err("two weights").to_string();
        assert!(
            err.contains("10 comma-separated values") && err.contains("got 2"),
            "{err}"
        );
    }
}
