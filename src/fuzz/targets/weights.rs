//! Weight files as `--weights` loads them ([`crate::detector::package::load_weights`]): burn
//! packages (`.bpk`), official state dicts as safetensors, Lightning / PyTorch checkpoints
//! (`.ckpt`, zip + pickle). The model is the smallest preset, built once.

use std::collections::HashMap;
use std::path::PathBuf;

use burn::tensor::Device;

use crate::detector::package::{load_weights, save_package};
use crate::fuzz::{InputKind, Outcome, Target, scratch_dir};
use crate::model::BevHeight;
use crate::model::config::ModelConfig;

const PRESET: &str = include_str!("../../../config/models/bevheight_tiny_random.yaml");

/// A Lightning checkpoint made by `torch.save` (three tensors under `state_dict`; see
/// `tests/fixtures/fuzz/README.md`).
const TINY_CKPT: &[u8] = include_bytes!("../../../tests/fixtures/fuzz/tiny_state_dict.ckpt");

fn weights_bound(n: usize) -> usize {
    (64 << 20) + 16 * n
}

const WEIGHTS_BOUND: &str = "64 MiB (the model and its copy) + 16 × input";

fn model() -> anyhow::Result<(ModelConfig, BevHeight)> {
    let config = ModelConfig::from_yaml(PRESET)?;
    let model = BevHeight::new(&config, &Device::flex());
    Ok((config, model))
}

fn target(
    name: &'static str,
    about: &'static str,
    seeds: Vec<Vec<u8>>,
    focus: Option<usize>,
    file_name: &'static str,
) -> anyhow::Result<Target> {
    let (config, mut model) = model()?;
    let dir = scratch_dir()?;
    let path: PathBuf = dir.path().join(file_name);
    Ok(Target {
        name,
        about,
        seeds,
        kind: InputKind::Binary,
        focus,
        alloc_bound: weights_bound,
        alloc_bound_text: WEIGHTS_BOUND,
        run: Box::new(move |bytes| {
            let _keep = &dir;
            if let Err(e) = std::fs::write(&path, bytes) {
                return Outcome::Rejected(format!("io/{}", e.kind()));
            }
            match load_weights(&mut model, &config, &path) {
                Ok(()) => Outcome::Accepted,
                Err(e) => Outcome::rejected("weights", &e),
            }
        }),
    })
}

/// A burn package of the tiny preset (what `bevheight import` writes).
pub fn bpk() -> anyhow::Result<Target> {
    let (config, model) = model()?;
    let dir = scratch_dir()?;
    let seed = dir.path().join("seed.bpk");
    save_package(&model, &config, &seed, "fuzz seed")?;
    let bytes = std::fs::read(&seed)?;
    target(
        "weights.bpk",
        "burn package (.bpk): header, preset metadata, tensor table and data",
        vec![bytes],
        Some(4096),
        "case.bpk",
    )
}

/// Safetensors state dicts: f32 / i64 tensors with official key names.
pub fn safetensors() -> anyhow::Result<Target> {
    use safetensors::tensor::{Dtype, TensorView};
    let f32s: Vec<u8> = (0..24).flat_map(|i| (i as f32).to_le_bytes()).collect();
    let i64s: Vec<u8> = 7i64.to_le_bytes().to_vec();
    let one = |entries: Vec<(&str, Dtype, Vec<usize>, &[u8])>| -> anyhow::Result<Vec<u8>> {
        let views: HashMap<String, TensorView<'_>> = entries
            .into_iter()
            .map(|(k, d, s, b)| Ok((k.to_owned(), TensorView::new(d, s, b)?)))
            .collect::<anyhow::Result<_>>()?;
        Ok(safetensors::serialize(&views, None)?)
    };
    let seeds = vec![
        one(vec![
            (
                "backbone.img_backbone.conv1.weight",
                Dtype::F32,
                vec![2, 3, 2, 2],
                &f32s,
            ),
            (
                "backbone.img_backbone.bn1.num_batches_tracked",
                Dtype::I64,
                vec![],
                &i64s,
            ),
        ])?,
        one(vec![(
            "head.trunk.conv1.weight",
            Dtype::F32,
            vec![24],
            &f32s,
        )])?,
    ];
    target(
        "weights.safetensors",
        "safetensors state dict: header length, JSON header, dtypes, shapes, offsets",
        seeds,
        None,
        "case.safetensors",
    )
}

/// Lightning checkpoints (`torch.save` zip: pickle and tensor storages).
pub fn ckpt() -> anyhow::Result<Target> {
    target(
        "weights.ckpt",
        "PyTorch / Lightning checkpoint: zip directory, pickle opcodes, storages",
        vec![TINY_CKPT.to_vec()],
        None,
        "case.ckpt",
    )
}
