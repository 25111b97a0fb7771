//! Weight files as `--weights` loads them ([`crate::detector::package::load_weights`]): burn
//! packages (`.bpk`), official state dicts as safetensors, Lightning / PyTorch checkpoints
//! (`.ckpt`, zip + pickle). The model is the smallest preset, built once.

use std::collections::HashMap;

use burn::module::{Module, ModuleMapper, Param};
use burn::tensor::{Device, Tensor, TensorData};

use crate::detector::package::{load_weights, save_package};
use crate::fuzz::{CaseFile, InputKind, Outcome, Target, scratch_dir};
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

/// The model, initialised from a fixed backend seed.
fn model() -> anyhow::Result<(ModelConfig, BevHeight)> {
    let config = ModelConfig::from_yaml(PRESET)?;
    let device = Device::flex();
    device.seed(0);
    let model = BevHeight::new(&config, &device);
    Ok((config, model))
}

/// Numbers the `param_id`s of a package's CBOR metadata in file order. burn draws them at
/// random, and every seed byte must be the same in every run for `(seed, case)` to reproduce
/// a case; a u64 id is `0x1b` and eight bytes, and ids with the top bit set keep that length.
fn number_param_ids(package: &mut [u8]) {
    const KEY: &[u8] = b"\x68param_id\x1b";
    let mut id = 1u64 << 63;
    let mut at = 0;
    while let Some(found) = package[at..].windows(KEY.len()).position(|w| w == KEY) {
        let value = at + found + KEY.len();
        if value + 8 > package.len() {
            break;
        }
        package[value..value + 8].copy_from_slice(&id.to_be_bytes());
        id += 1;
        at = value + 8;
    }
}

/// Replaces every float tensor by values that depend only on its position, so that the seed
/// package is a function of the preset alone: the backend's random initialisation is shared by
/// every thread (parallel tests draw from it too), so `device.seed(0)` alone does not fix it.
struct FixedValues {
    tensor: usize,
}

impl ModuleMapper for FixedValues {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        self.tensor += 1;
        let offset = self.tensor;
        param.map(|tensor| {
            let device = tensor.device();
            let shape = tensor.dims().to_vec();
            let values = (0..shape.iter().product::<usize>())
                .map(|i| ((i * 31 + offset * 7) % 17) as f32 / 17.0 - 0.5)
                .collect::<Vec<f32>>();
            Tensor::from_data(TensorData::new(values, shape), &device)
        })
    }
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
    let mut case = CaseFile::create(dir.path().join(file_name))?;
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
            if let Err(e) = case.set(bytes) {
                return Outcome::Rejected(format!("io/{}", e.kind()));
            }
            match load_weights(&mut model, &config, case.path()) {
                Ok(()) => Outcome::Accepted,
                Err(e) => Outcome::rejected("weights", &e),
            }
        }),
    })
}

/// A burn package of the tiny preset (what `bevheight import` writes).
pub fn bpk() -> anyhow::Result<Target> {
    let (config, model) = model()?;
    let model = model.map(&mut FixedValues { tensor: 0 });
    let dir = scratch_dir()?;
    let seed = dir.path().join("seed.bpk");
    save_package(&model, &config, &seed, "fuzz seed")?;
    let mut bytes = std::fs::read(&seed)?;
    number_param_ids(&mut bytes);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_package_seed_is_the_same_bytes_in_every_build() {
        let (a, b) = (bpk().expect("target"), bpk().expect("target"));
        assert!(a.seeds == b.seeds, "two builds of the .bpk seed differ");
        let ids = a.seeds[0]
            .windows(9)
            .filter(|w| w == b"\x68param_id")
            .count();
        assert!(ids > 10, "only {ids} param ids found in the seed");
    }
}
