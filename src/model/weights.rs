//! Official BEVHeight weight import: safetensors state dict or Lightning `.ckpt`.
//!
//! Both go through burn-store ([`SafetensorsStore`] with [`PyTorchToBurnAdapter`], or
//! [`PytorchStore`] with top-level key `state_dict` and the `model.` prefix stripped), with the
//! key remaps of [`official_remaps`]. Loading is strict: every module tensor must be supplied
//! with the right shape and every file key must be consumed or on the ignore list
//! ([`is_ignored`]); anything else is a [`WeightsError::Keys`] naming the key and shapes.
//! The `backbone.frustum` buffer is read and returned so the caller can compare or use it.

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::io::Read;
use std::path::Path;
use std::sync::{Mutex, OnceLock};

use burn::store::{
    ApplyError, KeyRemapper, ModuleSnapshot, ModuleStore, PyTorchToBurnAdapter, PytorchStore,
    SafetensorsStore,
};

use super::BevHeight;
use super::config::ModelConfig;
use super::resnet::ResNet;

/// Official key suffix that carries no module weight: BatchNorm step counters.
pub const IGNORED_SUFFIX: &str = ".num_batches_tracked";

/// Official LSS buffers that carry no module weight (`frustum` is returned in
/// [`LoadReport::frustum`]; the voxel buffers follow from the grid config).
pub const IGNORED_BUFFERS: [&str; 5] = [
    "backbone.frustum",
    "backbone.frustum_depth",
    "backbone.voxel_size",
    "backbone.voxel_coord",
    "backbone.voxel_num",
];

/// One problem with one key.
#[derive(Debug, Clone, PartialEq)]
pub enum KeyProblem {
    /// A module tensor the file does not supply.
    Missing {
        /// Module path (after remapping).
        path: String,
        /// Shape the module expects.
        expected: Vec<usize>,
    },
    /// A file key no module tensor consumes and not on the ignore list.
    Unexpected {
        /// Official key.
        key: String,
        /// Its shape in the file.
        found: Vec<usize>,
    },
    /// A file tensor whose shape differs from the module's.
    ShapeMismatch {
        /// Official key.
        key: String,
        /// Module path it maps to.
        path: String,
        /// Module shape.
        expected: Vec<usize>,
        /// File shape.
        found: Vec<usize>,
    },
    /// Any other per-tensor failure reported by burn-store.
    Other(String),
}

impl fmt::Display for KeyProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Missing { path, expected } => {
                write!(
                    f,
                    "missing: module tensor `{path}` {expected:?} has no key in the file"
                )
            }
            Self::Unexpected { key, found } => {
                write!(
                    f,
                    "unexpected: file key `{key}` {found:?} is used by no module tensor"
                )
            }
            Self::ShapeMismatch {
                key,
                path,
                expected,
                found,
            } => write!(
                f,
                "shape: file key `{key}` is {found:?} but module tensor `{path}` is {expected:?}"
            ),
            Self::Other(m) => write!(f, "{m}"),
        }
    }
}

/// Weight import failure.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// The store could not read the file.
    #[error("reading weights {path}: {message}")]
    Store {
        /// File path.
        path: String,
        /// Store error text.
        message: String,
    },
    /// Keys are missing, unexpected or mis-shaped.
    #[error("weights {path}: {} key problem(s):\n{}", problems.len(), problems.iter().map(|p| format!("  {p}")).collect::<Vec<_>>().join("\n"))]
    Keys {
        /// File path.
        path: String,
        /// Every problem found.
        problems: Vec<KeyProblem>,
    },
}

/// What a successful import did.
#[derive(Debug, Clone)]
pub struct LoadReport {
    /// Number of module tensors set.
    pub applied: usize,
    /// Official keys read but deliberately not loaded (see [`is_ignored`]).
    pub ignored: Vec<String>,
    /// The checkpoint's `backbone.frustum` `(shape, values)` `[D, fH, fW, 4]`, if present.
    pub frustum: Option<(Vec<usize>, Vec<f32>)>,
}

/// Regex remaps from mmdet / torchvision ResNet keys to [`ResNet`] paths: the
/// `downsample` `nn.Sequential(conv, bn)` children `0`, `1` become `conv`, `bn`.
pub fn resnet_remaps() -> Vec<(String, String)> {
    vec![
        (
            r"\.downsample\.0\.".to_string(),
            ".downsample.conv.".to_string(),
        ),
        (r"\.downsample\.1\.".into(), ".downsample.bn.".into()),
    ]
}

/// Regex remaps from official (prefix-free) keys to module paths, in application order.
pub fn official_remaps(cfg: &ModelConfig) -> Vec<(String, String)> {
    let aspp = cfg.height_net.num_blocks;
    let dcn = aspp + 1;
    let final_conv = dcn + 1;
    // Upstream BEVDepth checkpoints ([BD]): `depth_net.*` is the same net under other names,
    // with the final 1×1 conv as `depth_conv.{final}` (`depth_conv.5`). Then the
    // nn.Sequential children of mmdet ResLayer downsample (both ResNets), SECONDFPN
    // deblocks / reduce conv / height_conv / ASPP / separate heads.
    let mut rules: Vec<(String, String)> = vec![
        (
            format!(r"^backbone\.depth_net\.depth_conv\.{final_conv}\."),
            "backbone.height_net.height_layer.".to_string(),
        ),
        (
            r"^backbone\.depth_net\.depth_(mlp|se|conv)\.".into(),
            "backbone.height_net.height_${1}.".into(),
        ),
        (
            r"^backbone\.depth_net\.".into(),
            "backbone.height_net.".into(),
        ),
    ];
    rules.extend(resnet_remaps());
    rules.extend([
        (
            r"\.deblocks\.(\d+)\.0\.".into(),
            ".deblocks.${1}.conv.".into(),
        ),
        (
            r"\.deblocks\.(\d+)\.1\.".into(),
            ".deblocks.${1}.bn.".into(),
        ),
        (
            r"^backbone\.height_net\.reduce_conv\.0\.".into(),
            "backbone.height_net.reduce_conv.conv.".into(),
        ),
        (
            r"^backbone\.height_net\.reduce_conv\.1\.".into(),
            "backbone.height_net.reduce_conv.bn.".into(),
        ),
        // height_conv = Sequential(BasicBlock × num_blocks, ASPP, DCN).
        (
            format!(r"^backbone\.height_net\.height_conv\.{aspp}\."),
            "backbone.height_net.aspp.".into(),
        ),
        (
            format!(r"^backbone\.height_net\.height_conv\.{dcn}\."),
            "backbone.height_net.dcn.".into(),
        ),
        (
            r"^backbone\.height_net\.height_conv\.(\d+)\.".into(),
            "backbone.height_net.blocks.${1}.".into(),
        ),
        // ASPP global branch Sequential(AdaptiveAvgPool2d, Conv, BN, ReLU).
        (
            r"\.aspp\.global_avg_pool\.1\.".into(),
            ".aspp.global_avg_pool.conv.".into(),
        ),
        (
            r"\.aspp\.global_avg_pool\.2\.".into(),
            ".aspp.global_avg_pool.bn.".into(),
        ),
        // SeparateHead Sequential(ConvModule × (n−1), Conv2d).
        (
            r"(task_heads\.\d+\.\w+)\.(\d+)\.(conv|bn)\.".into(),
            "${1}.convs.${2}.${3}.".into(),
        ),
        (
            r"(task_heads\.\d+\.\w+)\.(\d+)\.(weight|bias)$".into(),
            "${1}.final_conv.${3}".into(),
        ),
    ]);
    rules
}

/// Rule sets already compiled: a process that loads weights again and again (training
/// checkpoints, tests, the weight fuzz targets) compiles each set's ~30 regexes once.
type CompiledRemaps = Mutex<HashMap<Vec<(String, String)>, KeyRemapper>>;

fn remapper(cfg: &ModelConfig, strip_model_prefix: bool) -> KeyRemapper {
    static COMPILED: OnceLock<CompiledRemaps> = OnceLock::new();
    let mut rules = Vec::new();
    if strip_model_prefix {
        rules.push((r"^model\.".to_string(), String::new()));
    }
    rules.extend(official_remaps(cfg));
    let mut compiled = COMPILED
        .get_or_init(Mutex::default)
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    compiled
        .entry(rules)
        .or_insert_with_key(|rules| {
            KeyRemapper::from_patterns(rules.clone()).expect("invariant: remap regexes are valid")
        })
        .clone()
}

/// Maps each official file key to its module path with the same remapper the store uses.
fn remapped_names(remapper: &KeyRemapper, keys: &[String]) -> BTreeMap<String, String> {
    let pairs = remapper.to_regex_pairs();
    keys.iter()
        .map(|key| {
            let mut path = key.clone();
            for (re, rep) in &pairs {
                path = re.replace_all(&path, rep.as_str()).into_owned();
            }
            (path, key.clone())
        })
        .collect()
}

/// True for an official key that is read but deliberately not loaded into a module.
pub fn is_ignored(key: &str) -> bool {
    let key = key.strip_prefix("model.").unwrap_or(key);
    key.ends_with(IGNORED_SUFFIX) || IGNORED_BUFFERS.contains(&key)
}

/// Loads official weights, choosing the reader by extension: `.safetensors` →
/// [`load_safetensors`], anything else (`.ckpt`, `.pt`, `.pth`) → [`load_lightning_ckpt`].
///
/// # Errors
/// As the chosen loader.
pub fn load(
    model: &mut BevHeight,
    cfg: &ModelConfig,
    path: &Path,
) -> Result<LoadReport, WeightsError> {
    match path.extension().and_then(|e| e.to_str()) {
        Some("safetensors") => load_safetensors(model, cfg, path),
        _ => load_lightning_ckpt(model, cfg, path),
    }
}

/// Loads an official state dict saved as safetensors (keys without the `model.` prefix).
///
/// # Errors
/// [`WeightsError::Store`] if the file cannot be read, [`WeightsError::Keys`] listing every
/// missing, unexpected or mis-shaped key.
pub fn load_safetensors(
    model: &mut BevHeight,
    cfg: &ModelConfig,
    path: &Path,
) -> Result<LoadReport, WeightsError> {
    load_safetensors_with(model, remapper(cfg, false), path, &is_ignored)
}

/// Loads a ResNet state dict saved as safetensors with torchvision / mmdet key names
/// (`conv1.weight`, `layer1.0.downsample.0.weight`, …, no prefix), as strictly as
/// [`load_safetensors`]: every tensor of `model` must be supplied with its shape and every file
/// key consumed (`num_batches_tracked` and `fc.*` excepted: the classifier is not part of the
/// backbone).
///
/// # Errors
/// As [`load_safetensors`].
pub fn load_resnet_safetensors(
    model: &mut ResNet,
    path: &Path,
) -> Result<LoadReport, WeightsError> {
    let remap =
        KeyRemapper::from_patterns(resnet_remaps()).expect("invariant: remap regexes are valid");
    // torchvision checkpoints carry the ImageNet classifier `fc`; mmdet drops it too.
    load_safetensors_with(model, remap, path, &|k| {
        is_ignored(k) || k.starts_with("fc.")
    })
}

/// [`load_safetensors`] for any module with the given key remapper.
fn load_safetensors_with<M: ModuleSnapshot>(
    model: &mut M,
    remap: KeyRemapper,
    path: &Path,
    ignore: &dyn Fn(&str) -> bool,
) -> Result<LoadReport, WeightsError> {
    let store_err = |message: String| WeightsError::Store {
        path: path.display().to_string(),
        message,
    };
    let keys = safetensors_keys(path).map_err(store_err)?;
    let names = remapped_names(&remap, &keys);
    let mut store = SafetensorsStore::from_file(path)
        .with_from_adapter(PyTorchToBurnAdapter)
        .remap(remap)
        .skip_enum_variants(true)
        .map_indices_contiguous(false)
        .allow_partial(true)
        .validate(false);
    let result = model
        .load_from(&mut store)
        .map_err(|e| store_err(e.to_string()))?;
    let frustum = match store
        .get_tensor("backbone.frustum")
        .map_err(|e| store_err(e.to_string()))?
    {
        Some(t) => Some(pack_f32(t).map_err(store_err)?),
        None => None,
    };
    let file_shapes = all_shapes(
        store
            .get_all_tensors()
            .map_err(|e| store_err(e.to_string()))?,
    );
    check(model, path, result, &names, &file_shapes, frustum, ignore)
}

/// Loads a Lightning checkpoint (`torch.save({'state_dict': {'model.' + key: tensor}})`), or a
/// bare PyTorch state dict (with or without the `model.` prefix).
///
/// burn-store's [`PytorchStore`] reads the zip/pickle directly (top-level key `state_dict`
/// when present); no Python step is needed.
///
/// # Errors
/// As [`load_safetensors`].
pub fn load_lightning_ckpt(
    model: &mut BevHeight,
    cfg: &ModelConfig,
    path: &Path,
) -> Result<LoadReport, WeightsError> {
    let store_err = |message: String| WeightsError::Store {
        path: path.display().to_string(),
        message,
    };
    use burn::store::pytorch_reader::PytorchReader;
    // Lightning nests the weights under `state_dict`; a bare `torch.save(state_dict)` does not.
    let (keys, nested) = match PytorchReader::with_top_level_key(path, "state_dict") {
        Ok(reader) => (reader.keys(), true),
        Err(nested_err) => match PytorchReader::new(path) {
            Ok(reader) => (reader.keys(), false),
            Err(e) => {
                return Err(store_err(format!(
                    "{nested_err}; without top-level key: {e}"
                )));
            }
        },
    };
    let remap = remapper(cfg, true);
    let names = remapped_names(&remap, &keys);
    let store = PytorchStore::from_file(path);
    let store = if nested {
        store.with_top_level_key("state_dict")
    } else {
        store
    };
    let mut store = store
        .remap(remap)
        .map_indices_contiguous(false)
        .allow_partial(true)
        .validate(false);
    let result = model
        .load_from(&mut store)
        .map_err(|e| store_err(e.to_string()))?;
    let frustum = match store
        .get_tensor("backbone.frustum")
        .map_err(|e| store_err(e.to_string()))?
    {
        Some(t) => Some(pack_f32(t).map_err(store_err)?),
        None => None,
    };
    let file_shapes = all_shapes(
        store
            .get_all_tensors()
            .map_err(|e| store_err(e.to_string()))?,
    );
    check(
        model,
        path,
        result,
        &names,
        &file_shapes,
        frustum,
        &is_ignored,
    )
}

fn all_shapes(
    tensors: &BTreeMap<String, burn::store::burn_pack::Tensor>,
) -> BTreeMap<String, Vec<usize>> {
    tensors
        .iter()
        .map(|(k, t)| (k.clone(), t.shape.as_slice().to_vec()))
        .collect()
}

/// Turns burn-store's apply report into strict errors; `ignore` says which unused file keys
/// are expected.
fn check<M: ModuleSnapshot>(
    model: &M,
    path: &Path,
    result: burn::store::ApplyResult,
    names: &BTreeMap<String, String>,
    file_shapes: &BTreeMap<String, Vec<usize>>,
    frustum: Option<(Vec<usize>, Vec<f32>)>,
    ignore: &dyn Fn(&str) -> bool,
) -> Result<LoadReport, WeightsError> {
    let official = |p: &str| names.get(p).cloned().unwrap_or_else(|| p.to_string());
    let module_shapes: BTreeMap<String, Vec<usize>> = model
        .collect(None, None, true)
        .into_iter()
        .map(|t| (t.name.clone(), t.shape.as_slice().to_vec()))
        .collect();
    let mut problems = Vec::new();
    for (p, _) in &result.missing {
        problems.push(KeyProblem::Missing {
            path: p.clone(),
            expected: module_shapes.get(p).cloned().unwrap_or_default(),
        });
    }
    let mut ignored = Vec::new();
    for p in &result.unused {
        let key = official(p);
        if ignore(&key) {
            ignored.push(key);
        } else {
            problems.push(KeyProblem::Unexpected {
                found: file_shapes.get(p).cloned().unwrap_or_default(),
                key,
            });
        }
    }
    for e in &result.errors {
        problems.push(match e {
            ApplyError::ShapeMismatch {
                path: p,
                expected,
                found,
            } => KeyProblem::ShapeMismatch {
                key: official(p),
                path: p.clone(),
                expected: expected.as_slice().to_vec(),
                found: found.as_slice().to_vec(),
            },
            other => KeyProblem::Other(other.to_string()),
        });
    }
    if !problems.is_empty() {
        return Err(WeightsError::Keys {
            path: path.display().to_string(),
            problems,
        });
    }
    ignored.sort();
    Ok(LoadReport {
        applied: result.applied.len(),
        ignored,
        frustum,
    })
}

fn pack_f32(t: &burn::store::burn_pack::Tensor) -> Result<(Vec<usize>, Vec<f32>), String> {
    if t.dtype != burn::tensor::DType::F32 {
        return Err(format!("`{}` is {:?}, expected F32", t.name, t.dtype));
    }
    let bytes = t.to_bytes().map_err(|e| e.to_string())?;
    let values = bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    Ok((t.shape.as_slice().to_vec(), values))
}

/// Keys of a safetensors file, read from its JSON header only.
fn safetensors_keys(path: &Path) -> Result<Vec<String>, String> {
    let mut f = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let mut len = [0u8; 8];
    f.read_exact(&mut len).map_err(|e| e.to_string())?;
    let n = u64::from_le_bytes(len);
    // A header cannot be longer than the file that holds it; checked before allocating (a
    // corrupt length allocated 64 MiB for a 300-byte file, found by `bench fuzz`).
    let file_len = f.metadata().map_err(|e| e.to_string())?.len();
    if n > 100_000_000 || n > file_len.saturating_sub(8) {
        return Err(format!(
            "safetensors header of {n} bytes in a file of {file_len} bytes"
        ));
    }
    let mut header = vec![0u8; n as usize];
    f.read_exact(&mut header).map_err(|e| e.to_string())?;
    let map: BTreeMap<String, serde_json::Value> =
        serde_json::from_slice(&header).map_err(|e| format!("safetensors header: {e}"))?;
    Ok(map.into_keys().filter(|k| k != "__metadata__").collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn remaps_cover_every_sequential_child() {
        let cfg = ModelConfig::from_yaml(include_str!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/config/models/bevheight_r50_dair_102_128x128.yaml"
        )))
        .expect("preset");
        let remap = remapper(&cfg, true);
        let keys = [
            "model.backbone.img_backbone.layer2.0.downsample.1.running_var",
            "model.backbone.img_neck.deblocks.3.0.weight",
            "model.backbone.height_net.reduce_conv.1.bias",
            "model.backbone.height_net.height_conv.2.conv1.weight",
            "model.backbone.height_net.height_conv.3.global_avg_pool.2.weight",
            "model.backbone.height_net.height_conv.3.aspp4.atrous_conv.weight",
            "model.backbone.height_net.height_conv.4.conv_offset.bias",
            "model.head.task_heads.5.heatmap.0.bn.running_mean",
            "model.head.task_heads.5.heatmap.1.bias",
        ]
        .map(String::from);
        let got: Vec<String> = remapped_names(&remap, &keys).into_keys().collect();
        let mut want = vec![
            "backbone.img_backbone.layer2.0.downsample.bn.running_var",
            "backbone.img_neck.deblocks.3.conv.weight",
            "backbone.height_net.reduce_conv.bn.bias",
            "backbone.height_net.blocks.2.conv1.weight",
            "backbone.height_net.aspp.global_avg_pool.bn.weight",
            "backbone.height_net.aspp.aspp4.atrous_conv.weight",
            "backbone.height_net.dcn.conv_offset.bias",
            "head.task_heads.5.heatmap.convs.0.bn.running_mean",
            "head.task_heads.5.heatmap.final_conv.bias",
        ];
        want.sort();
        assert_eq!(got, want);
    }

    #[test]
    fn ignore_list_is_exact() {
        assert!(is_ignored("model.backbone.frustum"));
        assert!(is_ignored("head.trunk.bn1.num_batches_tracked"));
        assert!(is_ignored("backbone.voxel_num"));
        assert!(!is_ignored("backbone.frustum_extra"));
        assert!(!is_ignored("head.trunk.bn1.running_mean"));
    }

    /// A preset's module tree against the spec's derived official key listing
    /// (tests/fixtures/checkpoint_keys): same key set and shapes. This covers the Bottleneck
    /// ResNet-50/101 paths the small golden does not exercise (structure only, not numerics).
    fn assert_tree_matches_listing(preset: &str, listing: &str) {
        let listing = std::fs::read_to_string(format!(
            "{}/tests/fixtures/checkpoint_keys/{listing}",
            env!("CARGO_MANIFEST_DIR")
        ))
        .expect("spec key listing");
        let text = std::fs::read_to_string(format!(
            "{}/config/models/{preset}",
            env!("CARGO_MANIFEST_DIR")
        ))
        .expect("preset file");
        let cfg = ModelConfig::from_yaml(&text).expect("preset");
        let model = BevHeight::new(&cfg, &burn::tensor::Device::flex());
        // The adapter names BN affine params weight/bias and transposes Linear back to [out, in].
        let ours: BTreeMap<String, Vec<usize>> = model
            .collect(
                None,
                Some(Box::new(burn::store::BurnToPyTorchAdapter)),
                true,
            )
            .into_iter()
            .map(|t| (t.name.clone(), t.shape.as_slice().to_vec()))
            .collect();
        let remap = remapper(&cfg, true);
        let mut official = BTreeMap::new();
        for line in listing.lines().filter(|l| !l.trim().is_empty()) {
            let (key, shape) = line.split_once('\t').expect("key<TAB>shape");
            if is_ignored(key) {
                continue;
            }
            let shape: Vec<usize> = serde_json::from_str(shape).expect("shape list");
            let path = remapped_names(&remap, &[key.to_string()])
                .into_keys()
                .next()
                .expect("one");
            official.insert(path, shape);
        }
        let only_ours: Vec<_> = ours.keys().filter(|k| !official.contains_key(*k)).collect();
        let only_official: Vec<_> = official.keys().filter(|k| !ours.contains_key(*k)).collect();
        assert!(
            only_ours.is_empty() && only_official.is_empty(),
            "ours only: {only_ours:?}\nofficial only: {only_official:?}"
        );
        for (k, shape) in &official {
            assert_eq!(&ours[k], shape, "{k}");
        }
    }

    #[test]
    fn r50_module_tree_matches_official_key_listing() {
        assert_tree_matches_listing(
            "bevheight_r50_dair_102_128x128.yaml",
            "keys_bevheight_r50_dair_102_128x128.txt",
        );
    }

    #[test]
    fn r101_module_tree_matches_official_key_listing() {
        assert_tree_matches_listing(
            "bevheight_r101_dair_102_256x256.yaml",
            "keys_bevheight_r101_dair_102_256x256.txt",
        );
    }

    /// The module tree of a preset as official names and shapes.
    fn official_tree(preset: &str) -> BTreeMap<String, Vec<usize>> {
        let cfg = ModelConfig::preset(preset).expect("shipped preset");
        BevHeight::new(&cfg, &burn::tensor::Device::flex())
            .collect(
                None,
                Some(Box::new(burn::store::BurnToPyTorchAdapter)),
                true,
            )
            .into_iter()
            .map(|t| (t.name.clone(), t.shape.as_slice().to_vec()))
            .collect()
    }

    /// BEVHeight++ (spec §3.3): the BEVHeight R101 keys plus 16 DHFusion tensors per layer,
    /// `height_layer` with 202 + 80 outputs and the BEV trunk widths doubled.
    #[test]
    fn bevheight_plus_tree_is_bevheight_plus_dh_fusion() {
        let plus = official_tree("bevheight_plus_r101_dair_102_256x256");
        let base = official_tree("bevheight_r101_dair_102_256x256");
        let fusion: BTreeMap<_, _> = plus
            .iter()
            .filter(|(k, _)| k.starts_with("backbone.dh_fusion."))
            .collect();
        assert_eq!(fusion.len(), 3 * 16);
        for l in 0..3 {
            let p = |s: &str| format!("backbone.dh_fusion.fusion_layers.{l}.{s}");
            for (key, shape) in [
                ("cross_attn.sampling_offsets.weight", vec![128, 320]),
                ("cross_attn.sampling_offsets.bias", vec![128]),
                ("cross_attn.attention_weights.weight", vec![64, 320]),
                ("cross_attn.attention_weights.bias", vec![64]),
                ("cross_attn.value_proj.weight", vec![160, 160]),
                ("cross_attn.output_proj.weight", vec![160, 160]),
                ("cross_attn.norm.weight", vec![160]),
                ("cross_attn.norm.bias", vec![160]),
                ("linear1.weight", vec![256, 160]),
                ("linear2.weight", vec![160, 256]),
                ("norm.weight", vec![160]),
            ] {
                assert_eq!(plus.get(&p(key)), Some(&shape), "{}", p(key));
            }
        }
        assert_eq!(
            plus["backbone.height_net.height_layer.weight"],
            vec![282, 512, 1, 1]
        );
        assert_eq!(plus["head.trunk.conv1.weight"], vec![320, 160, 7, 7]);
        assert_eq!(
            plus["head.trunk.layer3.0.downsample.conv.weight"],
            vec![1280, 640, 1, 1]
        );
        let names = |t: &BTreeMap<String, Vec<usize>>| -> Vec<String> {
            t.keys()
                .filter(|k| !k.starts_with("backbone.dh_fusion."))
                .cloned()
                .collect()
        };
        assert_eq!(names(&plus), names(&base));
        // BEVDepth: the BEVHeight tree, 202 depth logits, no fusion.
        let depth = official_tree("bevdepth_r101_dair_102_256x256");
        assert_eq!(names(&depth), names(&base));
        assert_eq!(depth.len(), base.len());
        assert_eq!(
            depth["backbone.height_net.height_layer.weight"],
            vec![202, 512, 1, 1]
        );
    }

    #[test]
    fn upstream_bevdepth_keys_map_onto_the_shared_net() {
        let cfg = ModelConfig::preset("bevdepth_small").expect("preset");
        let keys: Vec<String> = [
            "model.backbone.depth_net.depth_conv.5.weight",
            "model.backbone.depth_net.depth_conv.4.conv_offset.bias",
            "model.backbone.depth_net.depth_conv.3.aspp1.bn.weight",
            "model.backbone.depth_net.depth_conv.1.conv2.weight",
            "model.backbone.depth_net.depth_mlp.fc1.weight",
            "model.backbone.depth_net.reduce_conv.0.weight",
            "model.backbone.depth_net.context_conv.bias",
        ]
        .map(String::from)
        .to_vec();
        let got: Vec<String> = remapped_names(&remapper(&cfg, true), &keys)
            .into_keys()
            .collect();
        let mut want = vec![
            "backbone.height_net.height_layer.weight",
            "backbone.height_net.dcn.conv_offset.bias",
            "backbone.height_net.aspp.aspp1.bn.weight",
            "backbone.height_net.blocks.1.conv2.weight",
            "backbone.height_net.height_mlp.fc1.weight",
            "backbone.height_net.reduce_conv.conv.weight",
            "backbone.height_net.context_conv.bias",
        ];
        want.sort();
        assert_eq!(got, want);
    }
}
