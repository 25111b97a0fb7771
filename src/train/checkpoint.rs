//! Training checkpoints: one folder per save, `OUT/checkpoints/epoch-NNNN/` with
//!
//! ```text
//! model.bpk     the network (burn record, burnpack)
//! optim.bpk     the AdamW state (moments per parameter id)
//! state.json    epochs and steps done, seed, hyper-parameters
//! config.yaml   the model configuration it was trained with
//! ema/          with `--ema`: the moving average of the weights, as model.bpk + config.yaml
//! ```
//! `model.bpk` + `config.yaml` are all inference needs ([`load_model`]); `ema/` holds just
//! those, so `bevheight import OUT/checkpoints/epoch-NNNN/ema` (or `average`) reads it as it
//! reads a checkpoint folder.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use super::TrainError;
use crate::model::{BevHeight, ModelConfig};

/// File name of the network record.
pub const MODEL_FILE: &str = "model.bpk";
/// File name of the optimiser record.
pub const OPTIM_FILE: &str = "optim.bpk";
/// File name of the run state.
pub const STATE_FILE: &str = "state.json";
/// File name of the model configuration.
pub const CONFIG_FILE: &str = "config.yaml";
/// Sub-folder of the moving average of the weights (`--ema`).
pub const EMA_DIR: &str = "ema";

/// Where a run stands, saved with each checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunState {
    /// Epochs completed.
    pub epoch: usize,
    /// Optimiser steps completed.
    pub step: usize,
    /// Base seed of the run.
    pub seed: u64,
    /// Samples per step.
    pub batch_size: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// AdamW weight decay.
    pub weight_decay: f64,
    /// Total steps the schedule was laid out for.
    pub total_steps: usize,
    /// Mean loss of the last epoch.
    pub epoch_loss: f32,
}

fn ck_err(path: &Path, message: impl ToString) -> TrainError {
    TrainError::Checkpoint {
        path: path.to_path_buf(),
        message: message.to_string(),
    }
}

/// Writes a checkpoint folder `dir` (created if needed).
///
/// # Errors
/// [`TrainError::Checkpoint`] when a file cannot be written.
pub fn save(
    dir: &Path,
    model: &BevHeight,
    optim: &ModuleOptimizer,
    state: &RunState,
    cfg: &ModelConfig,
) -> Result<(), TrainError> {
    // Without this the saved batch-norm statistics miss the last step's update, and a resumed
    // run would continue from statistics one step old.
    super::average::sync_running_stats(model);
    write_weights(dir, model, cfg)?;
    let p = dir.join(OPTIM_FILE);
    optim.save(&p).map_err(|e| ck_err(&p, format!("{e:?}")))?;
    let p = dir.join(STATE_FILE);
    let text = serde_json::to_string_pretty(state).map_err(|e| ck_err(&p, e))?;
    std::fs::write(&p, text).map_err(|e| ck_err(&p, e))
}

/// Writes `model.bpk` and `config.yaml` into `dir` (created if needed): what [`load_model`]
/// reads.
fn write_weights(dir: &Path, model: &BevHeight, cfg: &ModelConfig) -> Result<(), TrainError> {
    std::fs::create_dir_all(dir).map_err(|e| ck_err(dir, e))?;
    let p = dir.join(MODEL_FILE);
    model
        .clone()
        .save_file(&p)
        .map_err(|e| ck_err(&p, format!("{e:?}")))?;
    let p = dir.join(CONFIG_FILE);
    let text = cfg.to_yaml().map_err(|e| ck_err(&p, e))?;
    std::fs::write(&p, text).map_err(|e| ck_err(&p, e))
}

/// Writes the moving average `ema` of a run's weights into the checkpoint folder `dir`, as
/// `dir/ema/model.bpk` + `dir/ema/config.yaml` (a folder [`load_model`] reads).
///
/// # Errors
/// [`TrainError::Checkpoint`] when a file cannot be written.
pub fn save_ema(dir: &Path, ema: &BevHeight, cfg: &ModelConfig) -> Result<(), TrainError> {
    write_weights(&dir.join(EMA_DIR), ema, cfg)
}

/// The folder of the checkpoint after `epoch` epochs under a run's output folder.
pub fn epoch_dir(out: &Path, epoch: usize) -> PathBuf {
    out.join("checkpoints").join(format!("epoch-{epoch:04}"))
}

/// Reads a checkpoint's run state and configuration.
///
/// # Errors
/// [`TrainError::Checkpoint`] when a file is missing or malformed.
pub fn read_meta(dir: &Path) -> Result<(RunState, ModelConfig), TrainError> {
    let p = dir.join(STATE_FILE);
    let text = std::fs::read_to_string(&p).map_err(|e| {
        ck_err(
            &p,
            format!("{e}: --resume takes a checkpoint folder (OUT/checkpoints/epoch-NNNN)"),
        )
    })?;
    let state: RunState = serde_json::from_str(&text).map_err(|e| ck_err(&p, e))?;
    let p = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&p).map_err(|e| ck_err(&p, e))?;
    let cfg = ModelConfig::from_yaml(&text).map_err(|e| ck_err(&p, e))?;
    Ok((state, cfg))
}

/// Loads a burn record into `model` (parameter ids included, so a saved optimiser state
/// matches).
///
/// # Errors
/// [`TrainError::Checkpoint`] when the record is unreadable or does not fit the network.
pub fn load_record(model: BevHeight, path: &Path) -> Result<BevHeight, TrainError> {
    model
        .try_load_file(path)
        .map_err(|e| ck_err(path, format!("{e:?}")))
}

/// Loads the optimiser state saved beside a model.
///
/// # Errors
/// [`TrainError::Checkpoint`] when the record is unreadable.
pub fn load_optim(optim: ModuleOptimizer, path: &Path) -> Result<ModuleOptimizer, TrainError> {
    optim.load(path).map_err(|e| ck_err(path, format!("{e:?}")))
}

/// A trained network from a checkpoint folder (`model.bpk` + `config.yaml`), for inference.
///
/// # Errors
/// [`TrainError::Checkpoint`] when a file is missing, malformed or does not fit.
pub fn load_model(dir: &Path, device: &Device) -> Result<(BevHeight, ModelConfig), TrainError> {
    let p = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&p).map_err(|e| ck_err(&p, e))?;
    let cfg = ModelConfig::from_yaml(&text).map_err(|e| ck_err(&p, e))?;
    let model = load_record(BevHeight::new(&cfg, device), &dir.join(MODEL_FILE))?;
    Ok((model, cfg))
}
