//! The training loop.
//!
//! One epoch visits every sample once in a seeded shuffle (the order of epoch `e` depends only
//! on the seed and `e`, so a resumed run sees the same batches). A step: batched image
//! backbone + HeightNet, per-image lift through each frame's own lift tables (two and DHFusion
//! for BEVHeight++), batched BEV head, CenterHead loss, backward, global-norm clipping, AdamW at
//! the scheduled rate. Checkpoints are written at epoch ends; `--resume` continues from one;
//! [`FreezePart`]s stay fixed for multi-stage training. The frames are preprocessed once and
//! held in memory, or — [`TrainOptions::stream`] — read from disk for each batch, with the same
//! result either way.

use std::borrow::Cow;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::activation::softmax;
use burn::tensor::{Device, Tensor, TensorData};
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;

use super::TrainError;
use super::checkpoint::{self, RunState};
use super::clip::clip_global_norm;
use super::dataset::{
    Sample, Split, augment, augmentation_draw, flip_draw, list_ids, load_sample,
    load_sample_keep_raw, mirror_sample,
};
use super::ema::WeightEma;
use super::height_labels::HeightRule;
use super::loss::{center_head_loss, height_bce};
use super::schedule::LrSchedule;
use super::targets::TargetConfig;
use crate::model::{BevHeight, ModelConfig, PoolIndex, TaskOutput, weights};

/// The official initial bias of every heatmap output conv (`SeparateHead init_bias`).
pub const HEATMAP_INIT_BIAS: f32 = -2.19;

/// Everything a run needs besides the model configuration and the data folder.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOptions {
    /// Epochs to train (in total, counting the epochs of a resumed checkpoint).
    pub epochs: usize,
    /// Samples per optimiser step.
    pub batch_size: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// AdamW weight decay (official 1e-7).
    pub weight_decay: f64,
    /// Linear warm-up steps (clamped to a tenth of the run).
    pub warmup_steps: usize,
    /// Final learning rate as a fraction of the peak.
    pub final_lr_ratio: f64,
    /// Global gradient-norm limit (official 5).
    pub grad_clip: f32,
    /// Seed of the initial weights and of the sample order.
    pub seed: u64,
    /// Which frames to train on.
    pub split: Split,
    /// Output folder for checkpoints and the loss log; `None` writes nothing.
    pub out: Option<PathBuf>,
    /// Save a checkpoint every this many epochs (and after the last).
    pub checkpoint_every: usize,
    /// Checkpoint folder to resume from (model, optimiser and step).
    pub resume: Option<PathBuf>,
    /// Initial weights: a burn record (`.bpk`) or official weights (`.safetensors`, `.ckpt`).
    pub init: Option<PathBuf>,
    /// Stop after this many optimiser steps in total (the schedule still spans `epochs`).
    pub max_steps: Option<usize>,
    /// Show a progress bar on stderr.
    pub progress: bool,
    /// The official intrinsic/extrinsic augmentation (spec §4.6) on each sample with
    /// probability ½, drawn per (seed, step, batch slot).
    pub augment: bool,
    /// Train half the samples mirrored (drawn per seed, step and batch slot): the image
    /// flipped with the mirrored calibration and the boxes mirrored ([`mirror_sample`]).
    pub flip: bool,
    /// Parts of the network kept fixed (multi-stage training: see [`FreezePart`]).
    pub freeze: Vec<FreezePart>,
    /// Weights of the ten regression channels `[reg(2), z, dim(3), rot(2), vel(2)]` in the box
    /// loss (the official CenterPoint `code_weights` when `None`).
    pub code_weights: Option<[f32; 10]>,
    /// Read and preprocess each batch's frames from disk when it is trained on, instead of
    /// holding every preprocessed frame in memory (a 1280×704 input takes about 13 MB a frame
    /// held). The same steps, slower by the loading.
    pub stream: bool,
    /// Weight of the height loss against `height/{id}.png` (see
    /// [`height_labels`](super::height_labels)); `None`: off (the official DAIR-V2X-I recipe).
    pub height_loss: Option<f32>,
    /// Which height each feature cell is trained towards by the height loss.
    pub height_rule: HeightRule,
    /// Decay of a moving average of the weights kept beside them and saved with each
    /// checkpoint (`ema/`, see [`WeightEma`]); `None`: off.
    pub ema: Option<f64>,
}

/// A part of the network that [`train`] can keep fixed: its parameters get no gradient and no
/// optimiser update, and its BatchNorms use (and keep) their running statistics, as mmdet's
/// `frozen_stages` (burn [`Module::freeze`]). Multi-stage training: train everything, then
/// `--init` from that checkpoint with the trained parts frozen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FreezePart {
    /// The image ResNet and its SECONDFPN (`backbone.img_backbone`, `backbone.img_neck`).
    ImageBackbone,
    /// The HeightNet / DepthNet: depth and height distributions and the context
    /// (`backbone.height_net`).
    DepthBranch,
    /// BEVHeight++'s DHFusion (`backbone.dh_fusion`).
    Fusion,
    /// The BEV trunk, neck and CenterHead (`head`).
    BevHead,
}

/// `model` with the parts in `parts` frozen (see [`FreezePart`]).
///
/// # Errors
/// [`TrainError::Config`] when a part does not exist in this model (`fusion` without
/// DHFusion) or when every part would be frozen.
pub fn freeze_parts(mut model: BevHeight, parts: &[FreezePart]) -> Result<BevHeight, TrainError> {
    let has_fusion = model.backbone.dh_fusion.is_some();
    if parts.contains(&FreezePart::Fusion) && !has_fusion {
        return Err(TrainError::Config(
            "--freeze fusion: this model has no DHFusion (only model_type bevheight_plus does)"
                .into(),
        ));
    }
    let all = 3 + usize::from(has_fusion);
    let mut distinct = parts.to_vec();
    distinct.sort_by_key(|p| *p as u8);
    distinct.dedup();
    if distinct.len() >= all {
        return Err(TrainError::Config(
            "--freeze: every part of the network is frozen, nothing would train".into(),
        ));
    }
    for part in distinct {
        match part {
            FreezePart::ImageBackbone => {
                model.backbone.img_backbone = model.backbone.img_backbone.freeze();
                model.backbone.img_neck = model.backbone.img_neck.freeze();
            }
            FreezePart::DepthBranch => {
                model.backbone.height_net = model.backbone.height_net.freeze();
            }
            FreezePart::Fusion => {
                model.backbone.dh_fusion = model.backbone.dh_fusion.map(Module::freeze);
            }
            FreezePart::BevHead => model.head = model.head.freeze(),
        }
    }
    Ok(model)
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            epochs: 20,
            batch_size: 4,
            lr: 1e-3,
            weight_decay: 1e-7,
            warmup_steps: 100,
            final_lr_ratio: 0.01,
            grad_clip: 5.0,
            seed: 0,
            split: Split::Train,
            out: None,
            checkpoint_every: 1,
            resume: None,
            init: None,
            max_steps: None,
            progress: true,
            augment: false,
            flip: false,
            freeze: Vec::new(),
            code_weights: None,
            stream: false,
            height_loss: None,
            height_rule: HeightRule::Lowest,
            ema: None,
        }
    }
}

/// What one optimiser step did.
#[derive(Debug, Clone, PartialEq)]
pub struct StepLog {
    /// Step index (0-based, over the whole run).
    pub step: usize,
    /// Epoch index (0-based).
    pub epoch: usize,
    /// Total loss.
    pub loss: f32,
    /// Σ heatmap losses over tasks.
    pub heatmap: f32,
    /// Σ regression losses over tasks (weight included).
    pub bbox: f32,
    /// The height loss, weight included (0 without `--height-loss`).
    pub height: f32,
    /// Learning rate used.
    pub lr: f64,
    /// Global gradient norm before clipping.
    pub grad_norm: f32,
    /// Throughput of this step.
    pub samples_per_s: f32,
}

/// The result of a run.
#[derive(Debug)]
pub struct TrainReport {
    /// Every step of this invocation (a resumed run lists only its new steps).
    pub steps: Vec<StepLog>,
    /// The last checkpoint written, if any.
    pub last_checkpoint: Option<PathBuf>,
    /// The trained network (on the autodiff device).
    pub model: BevHeight,
    /// Number of training samples.
    pub num_samples: usize,
}

/// Batched forward with one set of lift tables per image (`pools[b]` in the order of
/// [`ModelConfig::lifts`]: `[height]`, `[depth]` or `[depth, height]` for BEVHeight++).
///
/// The image backbone, HeightNet and BEV head run batched; the lift (and, for BEVHeight++,
/// the image-view concat and DHFusion) runs per image through
/// [`BevHeight::lift_features`], so each image is fused as at inference (batch 1: no
/// cross-image mixing of the official stack/reshape quirk).
///
/// # Shapes
/// - `img`: `[batch, 3, H, W]`, `mlp_input`: `[batch, 27]`, `pools.len() == batch`
/// - output: one [`TaskOutput`] per task, maps `[batch, c, ny, nx]`
///
/// # Panics
/// If an image has fewer pooling indices than the model has lifts.
pub fn forward_batch(
    model: &BevHeight,
    img: Tensor<4>,
    mlp_input: Tensor<2>,
    pools: &[&[PoolIndex]],
) -> Vec<TaskOutput> {
    forward_batch_with_bins(model, img, mlp_input, pools).0
}

/// [`forward_batch`] that also returns the HeightNet's bin logits `[batch, ΣD, fH, fW]`.
fn forward_batch_with_bins(
    model: &BevHeight,
    img: Tensor<4>,
    mlp_input: Tensor<2>,
    pools: &[&[PoolIndex]],
) -> (Vec<TaskOutput>, Tensor<4>) {
    let feats = model.image_features(img);
    let hn = model.backbone.height_net.forward(feats, mlp_input);
    let bev = pools
        .iter()
        .enumerate()
        .map(|(b, lifts)| {
            model
                .lift_features(
                    hn.height_logits.clone().narrow(0, b, 1),
                    hn.context.clone().narrow(0, b, 1),
                    lifts,
                )
                .bev_feat
        })
        .collect();
    (model.head.forward(Tensor::cat(bev, 0)), hn.height_logits)
}

/// The height loss of a batch: the softmax over the height lift's bins of `logits` against
/// each sample's labels (a sample without labels contributes none), times `weight`.
fn height_loss(logits: Tensor<4>, batch: &[&Sample], cfg: &ModelConfig, weight: f32) -> Tensor<1> {
    let offset: usize = cfg
        .lifts()
        .iter()
        .take_while(|l| !l.is_height())
        .map(|l| l.len())
        .sum();
    let prob = softmax(logits.narrow(1, offset, cfg.bins.count), 1);
    let targets: Vec<_> = batch.iter().map(|s| s.height_targets.as_ref()).collect();
    height_bce(prob, &targets).mul_scalar(weight)
}

/// Forces the lazy initialisation of every float parameter.
struct Materialize;

impl ModuleVisitor for Materialize {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let _ = param.val();
    }
}

/// What a step needs besides the model, optimiser and batch.
#[derive(Debug, Clone, Copy)]
pub struct StepContext<'a> {
    /// The model configuration.
    pub cfg: &'a ModelConfig,
    /// Target assignment.
    pub targets: &'a TargetConfig,
    /// The autodiff device.
    pub device: &'a Device,
    /// Global gradient-norm limit.
    pub grad_clip: f32,
}

/// Loss and gradient statistics of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepStats {
    /// Total loss.
    pub loss: f32,
    /// Σ heatmap losses.
    pub heatmap: f32,
    /// Σ regression losses.
    pub bbox: f32,
    /// The height loss, weight included (0 when off).
    pub height: f32,
    /// Global gradient norm before clipping.
    pub grad_norm: f32,
}

/// One optimiser step on `batch` at learning rate `lr`: forward, loss, backward, clipping,
/// AdamW. Returns the updated model.
///
/// # Errors
/// [`TrainError::Config`] when the loss is not finite (the model is not updated).
pub fn train_step(
    model: BevHeight,
    optim: &mut ModuleOptimizer,
    batch: &[&Sample],
    lr: f64,
    ctx: &StepContext<'_>,
) -> Result<(BevHeight, StepStats), TrainError> {
    let (img, mlp) = batch_tensors(batch, ctx.cfg, ctx.device);
    let pools: Vec<&[PoolIndex]> = batch.iter().map(|s| s.pools.as_slice()).collect();
    let (outputs, bin_logits) = forward_batch_with_bins(&model, img, mlp, &pools);
    let targets: Vec<_> = batch.iter().map(|s| s.targets.clone()).collect();
    let mut loss = center_head_loss(&outputs, &targets, ctx.targets);
    let mut height = 0.0;
    if let Some(weight) = ctx.targets.height_loss {
        let h = height_loss(bin_logits, batch, ctx.cfg, weight);
        height = h.clone().into_scalar::<f32>();
        loss.total = loss.total + h;
    }
    let total = loss.total.clone().into_scalar::<f32>();
    if !total.is_finite() {
        return Err(TrainError::Config(format!(
            "the loss became {total}: lower --lr"
        )));
    }
    let mut grads = GradientsParams::from_grads(loss.total.backward(), &model);
    let grad_norm = clip_global_norm(&model, &mut grads, ctx.grad_clip);
    let model = optim.step(lr, model, grads);
    Ok((
        model,
        StepStats {
            loss: total,
            heatmap: loss.heatmap.iter().sum(),
            bbox: loss.bbox.iter().sum(),
            height,
            grad_norm,
        },
    ))
}

/// Sets every heatmap output bias to the official −2.19 (prior p ≈ 0.1).
pub fn init_heatmap_bias(mut model: BevHeight) -> BevHeight {
    for t in &mut model.head.task_heads {
        if let Some(bias) = t.heatmap.final_conv.bias.take() {
            let b: Param<Tensor<1>> = bias.map(|x| x.zeros_like().add_scalar(HEATMAP_INIT_BIAS));
            t.heatmap.final_conv.bias = Some(b.set_require_grad(true));
        }
    }
    model
}

fn batch_tensors(batch: &[&Sample], cfg: &ModelConfig, device: &Device) -> (Tensor<4>, Tensor<2>) {
    let (h, w) = (cfg.input.height, cfg.input.width);
    let mut img = Vec::with_capacity(batch.len() * 3 * h * w);
    let mut mlp = Vec::with_capacity(batch.len() * 27);
    for s in batch {
        img.extend_from_slice(&s.image);
        mlp.extend_from_slice(&s.mlp_input);
    }
    (
        Tensor::from_data(TensorData::new(img, [batch.len(), 3, h, w]), device),
        Tensor::from_data(TensorData::new(mlp, [batch.len(), 27]), device),
    )
}

/// The sample order of epoch `epoch`.
fn epoch_order(n: usize, seed: u64, epoch: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    let mut rng =
        StdRng::seed_from_u64(seed ^ (0x9E37_79B9_7F4A_7C15u64.wrapping_mul(epoch as u64 + 1)));
    order.shuffle(&mut rng);
    order
}

/// A fresh network for `cfg` (seeded, official heatmap bias) with `opts.init` weights applied.
///
/// # Errors
/// [`TrainError::Checkpoint`] when the initial weights cannot be loaded.
pub fn initial_model(
    cfg: &ModelConfig,
    opts: &TrainOptions,
    device: &Device,
) -> Result<BevHeight, TrainError> {
    // The device RNG is process-wide: hold the lock from seeding to the last initial draw so
    // concurrent runs (tests) cannot interleave their draws.
    static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let mut model = {
        let _guard = INIT.lock().unwrap_or_else(|e| e.into_inner());
        device.seed(opts.seed);
        let model = init_heatmap_bias(BevHeight::new(cfg, device));
        // Parameters are initialised lazily; draw them all now, while the lock is held.
        model.visit(&mut Materialize);
        model
    };
    if let Some(path) = &opts.init {
        model = match path.extension().and_then(|e| e.to_str()) {
            Some("bpk") => checkpoint::load_record(model, path)?,
            _ => {
                let report =
                    weights::load(&mut model, cfg, path).map_err(|e| TrainError::Checkpoint {
                        path: path.clone(),
                        message: e.to_string(),
                    })?;
                tracing::info!(
                    applied = report.applied,
                    "loaded initial weights {}",
                    path.display()
                );
                model
            }
        };
    }
    Ok(model)
}

/// Loads and preprocesses every frame of `split`; `keep_raw` keeps the decoded images and
/// calibrations for the augmentation.
///
/// # Errors
/// [`TrainError::Data`] naming a bad file.
pub fn load_samples(
    data: &Path,
    cfg: &ModelConfig,
    tcfg: &TargetConfig,
    split: Split,
    device: &Device,
    progress: bool,
    keep_raw: bool,
) -> Result<Vec<Sample>, TrainError> {
    let ids = list_ids(data, split)?;
    let bar = bar(
        ids.len() as u64,
        progress,
        "{bar:30} {pos}/{len} frames loaded {elapsed}",
    );
    let samples = ids
        .iter()
        .map(|id| {
            let s = if keep_raw {
                load_sample_keep_raw(data, id, cfg, tcfg, device)
            } else {
                load_sample(data, id, cfg, tcfg, device)
            };
            bar.inc(1);
            s
        })
        .collect::<Result<Vec<_>, _>>()?;
    bar.finish_and_clear();
    Ok(samples)
}

/// The training frames: preprocessed up front, or listed and read when a batch needs them.
enum Frames {
    /// Every frame preprocessed and held ([`load_samples`]).
    Held(Vec<Sample>),
    /// Frame ids, each read and preprocessed when its batch comes up.
    Streamed {
        /// The data folder.
        root: PathBuf,
        /// Frame ids of the split, sorted as [`list_ids`] gives them.
        ids: Vec<String>,
    },
}

impl Frames {
    /// The frames of `opts.split` under `data`, held or streamed as `opts.stream` says; raw
    /// images are kept for `opts.augment` and `opts.flip`.
    fn open(
        data: &Path,
        cfg: &ModelConfig,
        tcfg: &TargetConfig,
        opts: &TrainOptions,
        device: &Device,
    ) -> Result<Self, TrainError> {
        if opts.stream {
            let ids = list_ids(data, opts.split)?;
            tracing::info!(
                frames = ids.len(),
                "streaming frames from {}",
                data.display()
            );
            return Ok(Self::Streamed {
                root: data.to_path_buf(),
                ids,
            });
        }
        let samples = load_samples(
            data,
            cfg,
            tcfg,
            opts.split,
            device,
            opts.progress,
            opts.augment || opts.flip,
        )?;
        Ok(Self::Held(samples))
    }

    /// Number of frames.
    fn len(&self) -> usize {
        match self {
            Self::Held(samples) => samples.len(),
            Self::Streamed { ids, .. } => ids.len(),
        }
    }

    /// The frames at `indices`, borrowed when held, read from disk when streamed.
    fn batch(
        &self,
        indices: &[usize],
        cfg: &ModelConfig,
        tcfg: &TargetConfig,
        keep_raw: bool,
        device: &Device,
    ) -> Result<Vec<Cow<'_, Sample>>, TrainError> {
        indices
            .iter()
            .map(|&i| match self {
                Self::Held(samples) => Ok(Cow::Borrowed(&samples[i])),
                Self::Streamed { root, ids } => {
                    let sample = if keep_raw {
                        load_sample_keep_raw(root, &ids[i], cfg, tcfg, device)
                    } else {
                        load_sample(root, &ids[i], cfg, tcfg, device)
                    };
                    sample.map(Cow::Owned)
                }
            })
            .collect()
    }
}

fn bar(len: u64, visible: bool, template: &str) -> ProgressBar {
    if !visible {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(len);
    if let Ok(style) = ProgressStyle::with_template(template) {
        b.set_style(style);
    }
    b
}

const CSV_HEADER: &str = "step,epoch,loss,heatmap,bbox,lr,grad_norm,samples_per_s,height";

/// Opens `out/loss.csv`: a new log, or — resuming from a checkpoint taken after `steps_done`
/// steps — the old log cut back to its first `steps_done` steps, so the steps the interrupted
/// run logged after its last checkpoint (and now trains again) are not listed twice.
fn csv_log(
    out: Option<&Path>,
    steps_done: Option<u64>,
) -> Result<Option<std::fs::File>, TrainError> {
    let Some(out) = out else { return Ok(None) };
    let p = out.join("loss.csv");
    let io = |e: std::io::Error| TrainError::Checkpoint {
        path: p.clone(),
        message: e.to_string(),
    };
    std::fs::create_dir_all(out).map_err(io)?;
    let mut kept = format!("{CSV_HEADER}\n");
    if let Some(done) = steps_done
        && let Ok(old) = std::fs::read_to_string(&p)
    {
        for line in old.lines().skip(1) {
            let step = line.split(',').next().and_then(|s| s.parse::<u64>().ok());
            if step.is_some_and(|s| s < done) {
                kept.push_str(line);
                kept.push('\n');
            }
        }
    }
    let tmp = out.join("loss.csv.tmp");
    std::fs::write(&tmp, &kept).map_err(io)?;
    std::fs::rename(&tmp, &p).map_err(io)?;
    let f = std::fs::OpenOptions::new()
        .append(true)
        .open(&p)
        .map_err(io)?;
    Ok(Some(f))
}

/// The moving average a run starts with: a resumed run's saved one (`ema/` of the checkpoint,
/// `step` updates old), else `model`'s weights.
fn start_ema(
    model: &BevHeight,
    decay: f64,
    resume: Option<&Path>,
    step: usize,
) -> Result<WeightEma, TrainError> {
    let saved = resume
        .map(|dir| dir.join(checkpoint::EMA_DIR).join(checkpoint::MODEL_FILE))
        .filter(|p| p.is_file());
    match (resume, saved) {
        (_, Some(path)) => {
            // Into a copy (`valid`), not a clone: a clone shares its batch-norm statistics and
            // loading it would overwrite the run's own.
            let averaged = checkpoint::load_record(model.valid(), &path)?;
            WeightEma::resume(&averaged, decay, step as u64)
        }
        (Some(dir), None) => {
            tracing::warn!(
                "{} has no ema/ (trained without --ema): the moving average starts at the \
                 resumed weights",
                dir.display()
            );
            WeightEma::new(model, decay)
        }
        (None, None) => WeightEma::new(model, decay),
    }
}

/// Trains `cfg` on the DAIR-V2X-I folder `data`.
///
/// # Errors
/// [`TrainError`] when the configuration cannot be trained, a data file is bad, or a
/// checkpoint cannot be read or written.
pub fn train(
    cfg: &ModelConfig,
    data: &Path,
    opts: &TrainOptions,
) -> Result<TrainReport, TrainError> {
    if opts.batch_size == 0 || opts.epochs == 0 {
        return Err(TrainError::Config(
            "--batch-size and --epochs must be at least 1".into(),
        ));
    }
    if opts.flip && !cfg.is_symmetric_in_y() {
        return Err(TrainError::Config(format!(
            "--flip needs a BEV grid centred on y = 0, but grid.y is {:?} (decode.pc_range y {}): \
             centre both on 0 or train without --flip",
            cfg.grid.y, cfg.decode.pc_range[1]
        )));
    }
    let mut tcfg = TargetConfig::from_model(cfg)?;
    if let Some(weights) = opts.code_weights {
        if let Some(bad) = weights.iter().find(|w| !w.is_finite() || **w < 0.0) {
            return Err(TrainError::Config(format!(
                "--code-weights: {bad} is not a finite weight ≥ 0"
            )));
        }
        tcfg.code_weights = weights;
    }
    if let Some(weight) = opts.height_loss {
        if !weight.is_finite() || weight <= 0.0 {
            return Err(TrainError::Config(format!(
                "--height-loss: {weight} is not a finite weight > 0"
            )));
        }
        if !cfg.lifts().iter().any(|l| l.is_height()) {
            return Err(TrainError::Config(
                "--height-loss needs a height lift: this preset lifts by depth only".into(),
            ));
        }
        tcfg.height_loss = Some(weight);
        tcfg.height_rule = opts.height_rule;
    }
    let device = Device::flex().autodiff();
    let mut model = initial_model(cfg, opts, &device)?;
    let frames = Frames::open(data, cfg, &tcfg, opts, &device)?;
    let n = frames.len();
    let steps_per_epoch = n.div_ceil(opts.batch_size);
    let total_steps = opts.epochs * steps_per_epoch;
    let schedule = LrSchedule {
        base: opts.lr,
        warmup: opts.warmup_steps.min(total_steps / 10).max(1),
        total: total_steps,
        final_ratio: opts.final_lr_ratio,
    };
    let mut optim: ModuleOptimizer = AdamWConfig::new()
        .with_weight_decay(opts.weight_decay as f32)
        .with_epsilon(1e-8)
        .init();
    let (mut epoch0, mut step) = (0, 0);
    if let Some(dir) = &opts.resume {
        let (state, saved_cfg) = checkpoint::read_meta(dir)?;
        if &saved_cfg != cfg {
            return Err(TrainError::Checkpoint {
                path: dir.clone(),
                message: "was trained with a different model configuration than --preset".into(),
            });
        }
        model = checkpoint::load_record(model, &dir.join(checkpoint::MODEL_FILE))?;
        optim = checkpoint::load_optim(optim, &dir.join(checkpoint::OPTIM_FILE))?;
        (epoch0, step) = (state.epoch, state.step);
        tracing::info!(epoch = epoch0, step, "resumed from {}", dir.display());
    }
    if !opts.freeze.is_empty() {
        model = freeze_parts(model, &opts.freeze)?;
        tracing::info!(parts = ?opts.freeze, "frozen");
    }
    let mut ema = match opts.ema {
        None => None,
        Some(decay) => Some(start_ema(&model, decay, opts.resume.as_deref(), step)?),
    };
    if let Some(out) = &opts.out {
        std::fs::create_dir_all(out).map_err(|e| TrainError::Checkpoint {
            path: out.clone(),
            message: e.to_string(),
        })?;
    }
    let mut csv = csv_log(
        opts.out.as_deref(),
        opts.resume.as_ref().map(|_| step as u64),
    )?;
    let ctx = StepContext {
        cfg,
        targets: &tcfg,
        device: &device,
        grad_clip: opts.grad_clip,
    };
    let max_steps = opts.max_steps.unwrap_or(usize::MAX).min(total_steps);
    let progress = bar(
        max_steps.saturating_sub(step) as u64,
        opts.progress,
        "{bar:30} {pos}/{len} steps {elapsed} eta {eta} {msg}",
    );
    let mut logs = Vec::new();
    let mut last_checkpoint = None;
    'epochs: for epoch in epoch0..opts.epochs {
        let order = epoch_order(n, opts.seed, epoch);
        let mut epoch_loss = (0.0f64, 0usize);
        for chunk in order.chunks(opts.batch_size) {
            if step >= max_steps {
                break 'epochs;
            }
            let t0 = Instant::now();
            let batch = frames
                .batch(chunk, cfg, &tcfg, opts.augment || opts.flip, &device)?
                .into_iter()
                .enumerate()
                .map(|(slot, sample)| {
                    let sample = if opts.flip && flip_draw(opts.seed, step, slot) {
                        Cow::Owned(mirror_sample(&sample, cfg, &tcfg, &device)?)
                    } else {
                        sample
                    };
                    let draw = opts
                        .augment
                        .then(|| augmentation_draw(opts.seed, step, slot))
                        .flatten();
                    match draw {
                        Some(a) => augment(&sample, &a, cfg, &device).map(Cow::Owned),
                        None => Ok(sample),
                    }
                })
                .collect::<Result<Vec<_>, TrainError>>()?;
            let batch: Vec<&Sample> = batch.iter().map(AsRef::as_ref).collect();
            let lr = schedule.at(step);
            let (next, stats) = train_step(model, &mut optim, &batch, lr, &ctx)?;
            model = next;
            if let Some(ema) = ema.as_mut() {
                ema.update(&model);
            }
            let total = stats.loss;
            let log = StepLog {
                step,
                epoch,
                loss: stats.loss,
                heatmap: stats.heatmap,
                bbox: stats.bbox,
                height: stats.height,
                lr,
                grad_norm: stats.grad_norm,
                samples_per_s: batch.len() as f32 / t0.elapsed().as_secs_f32(),
            };
            if let Some(f) = csv.as_mut() {
                let _ = writeln!(
                    f,
                    "{},{},{:.6},{:.6},{:.6},{:.3e},{:.4},{:.3},{:.6}",
                    log.step,
                    log.epoch,
                    log.loss,
                    log.heatmap,
                    log.bbox,
                    log.lr,
                    log.grad_norm,
                    log.samples_per_s,
                    log.height
                );
            }
            progress.set_message(format!(
                "epoch {} loss {:.4} (hm {:.3} box {:.3} height {:.3}) lr {:.1e} {:.2} samples/s",
                epoch + 1,
                log.loss,
                log.heatmap,
                log.bbox,
                log.height,
                log.lr,
                log.samples_per_s
            ));
            progress.inc(1);
            epoch_loss = (epoch_loss.0 + f64::from(total), epoch_loss.1 + 1);
            logs.push(log);
            step += 1;
        }
        let done = epoch + 1;
        let last = done == opts.epochs || step >= max_steps;
        if let Some(out) = &opts.out
            && (done % opts.checkpoint_every.max(1) == 0 || last)
            && epoch_loss.1 > 0
        {
            let dir = checkpoint::epoch_dir(out, done);
            let state = RunState {
                epoch: done,
                step,
                seed: opts.seed,
                batch_size: opts.batch_size,
                lr: opts.lr,
                weight_decay: opts.weight_decay,
                total_steps,
                epoch_loss: (epoch_loss.0 / epoch_loss.1 as f64) as f32,
            };
            checkpoint::save(&dir, &model, &optim, &state, cfg)?;
            if let Some(ema) = &ema {
                checkpoint::save_ema(&dir, &ema.weights(&model), cfg)?;
            }
            tracing::info!(
                epoch = done,
                step,
                loss = state.epoch_loss,
                "checkpoint {}",
                dir.display()
            );
            last_checkpoint = Some(dir);
        }
    }
    progress.finish_and_clear();
    Ok(TrainReport {
        steps: logs,
        last_checkpoint,
        model,
        num_samples: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn first_weights(seed: u64) -> Vec<f32> {
        let cfg = ModelConfig::preset("bevheight_synth_tiny").expect("tiny");
        let opts = TrainOptions {
            seed,
            ..TrainOptions::default()
        };
        let model = initial_model(&cfg, &opts, &Device::flex()).expect("model");
        let w = model.head.shared_conv.conv.weight.val();
        let b = model.head.task_heads[1]
            .heatmap
            .final_conv
            .bias
            .as_ref()
            .expect("bias");
        let mut v = w.into_data().try_into_vec::<f32>().expect("f32");
        v.extend(b.val().into_data().try_into_vec::<f32>().expect("f32"));
        v
    }

    #[test]
    fn negative_or_nan_code_weights_are_refused_before_any_work() {
        let cfg = ModelConfig::preset("bevheight_synth_tiny").expect("tiny");
        for bad in [-1.0, f32::NAN] {
            let mut weights = crate::train::targets::OFFICIAL_CODE_WEIGHTS;
            weights[6] = bad;
            let opts = TrainOptions {
                code_weights: Some(weights),
                ..TrainOptions::default()
            };
            let err = train(&cfg, Path::new("no-such-folder"), &opts).expect_err("bad weight");
            assert!(matches!(err, TrainError::Config(_)), "{err}");
            assert!(err.to_string().contains("--code-weights"), "{err}");
        }
    }

    #[test]
    fn initial_weights_are_seeded_and_heatmap_bias_official() {
        // burn's device RNG is process-wide and other tests of this binary draw from it in
        // parallel, so the comparison runs alone in a child process of this test binary.
        const NAME: &str =
            "train::trainer::tests::initial_weights_are_seeded_and_heatmap_bias_official";
        if std::env::var_os("BEVHEIGHT_SEED_CHILD").is_none() {
            let exe = std::env::current_exe().expect("test binary");
            let out = std::process::Command::new(exe)
                .args(["--exact", NAME, "--test-threads=1", "--nocapture"])
                .env("BEVHEIGHT_SEED_CHILD", "1")
                .output()
                .expect("child test run");
            let text = String::from_utf8_lossy(&out.stdout);
            assert!(out.status.success(), "child run failed:\n{text}");
            assert!(text.contains("1 passed"), "the child ran no test:\n{text}");
            return;
        }
        let a = first_weights(3);
        assert_eq!(a, first_weights(3));
        assert_ne!(a, first_weights(4));
        assert!(a[a.len() - 2..].iter().all(|&b| b == HEATMAP_INIT_BIAS));
    }

    #[test]
    fn epoch_order_is_a_seeded_permutation() {
        let a = epoch_order(10, 7, 0);
        assert_eq!(a, epoch_order(10, 7, 0));
        assert_ne!(a, epoch_order(10, 7, 1), "epochs differ");
        let mut s = a.clone();
        s.sort();
        assert_eq!(s, (0..10).collect::<Vec<_>>());
    }
}
