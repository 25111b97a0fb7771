//! Presets and weights: resolving a preset name or file, loading any supported weights file
//! into a network, and the `.bpk` model package that `bevheight import` writes.
//!
//! A package is a burn `burnpack` file (burn 0.22's native record format) whose metadata holds
//! the preset YAML (`bevheight.preset`) and the file it was imported from
//! (`bevheight.source`), so a package alone is a complete model. Loading weights recorded for
//! another preset is refused before any tensor is read.

use std::path::{Path, PathBuf};

use burn::store::{BurnpackStore, ModuleSnapshot};

use crate::geometry::BinSpec;
use crate::model::config::PRESETS;
use crate::model::weights::{self, WeightsError};
use crate::model::{BevHeight, ModelConfig};

/// Metadata key holding the preset YAML inside a package.
pub const PRESET_KEY: &str = "bevheight.preset";
/// Metadata key holding the imported file's name.
pub const SOURCE_KEY: &str = "bevheight.source";
/// File extension of packages.
pub const PACKAGE_EXTENSION: &str = "bpk";

/// Why a preset or weights file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum PackageError {
    /// Neither a file nor a shipped preset name.
    #[error("preset `{name}`: no such file and no shipped preset of that name (shipped: {known})")]
    UnknownPreset {
        /// What was asked for.
        name: String,
        /// The shipped names.
        known: String,
    },
    /// The preset file could not be read or parsed.
    #[error("preset {path}: {message}")]
    BadPreset {
        /// File path.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// An official weights file failed to load (missing/extra/mis-shaped keys, corrupt file).
    #[error(transparent)]
    Weights(#[from] WeightsError),
    /// A package could not be read.
    #[error("model package {path}: {message}")]
    BadPackage {
        /// File path.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// A package made for another preset.
    #[error(
        "model package {path} was imported for another preset ({detail}); load it with the preset \
         it records (`Detector::load_package`, or `--model` = that preset) or re-import the checkpoint"
    )]
    PresetMismatch {
        /// File path.
        path: String,
        /// The first differing part.
        detail: String,
    },
    /// The checkpoint's `frustum` buffer disagrees with the preset's bins.
    #[error(
        "weights {path}: the checkpoint's `backbone.frustum` {found} but preset bins give {expected}; \
         the checkpoint decides: use a preset with its bins (e.g. `bevheight preset from-official`)"
    )]
    FrustumMismatch {
        /// File path.
        path: String,
        /// What the checkpoint holds.
        found: String,
        /// What the preset computes.
        expected: String,
    },
    /// Writing a package failed.
    #[error("writing model package {path}: {message}")]
    Write {
        /// File path.
        path: String,
        /// What went wrong.
        message: String,
    },
}

/// A preset by file path (YAML) or shipped name (`bevheight_golden_small`, …; a `.yaml`
/// suffix and a `config/models/` prefix are accepted for the names).
///
/// # Errors
/// [`PackageError::UnknownPreset`] or [`PackageError::BadPreset`].
pub fn resolve_preset(preset: &Path) -> Result<ModelConfig, PackageError> {
    if preset.is_file() {
        let bad = |message: String| PackageError::BadPreset {
            path: preset.display().to_string(),
            message,
        };
        let text = std::fs::read_to_string(preset).map_err(|e| bad(e.to_string()))?;
        return ModelConfig::from_yaml(&text).map_err(|e| bad(e.to_string()));
    }
    let name = preset
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or_default();
    ModelConfig::preset(name).ok_or_else(|| PackageError::UnknownPreset {
        name: preset.display().to_string(),
        known: PRESETS
            .iter()
            .map(|(n, _)| *n)
            .collect::<Vec<_>>()
            .join(", "),
    })
}

fn is_package(path: &Path) -> bool {
    path.extension().and_then(|e| e.to_str()) == Some(PACKAGE_EXTENSION)
}

/// The preset recorded in a package.
///
/// # Errors
/// [`PackageError::BadPackage`] if the file is unreadable or carries no preset.
pub fn package_preset(path: &Path) -> Result<ModelConfig, PackageError> {
    let bad = |message: String| PackageError::BadPackage {
        path: path.display().to_string(),
        message,
    };
    check_metadata_length(path).map_err(bad)?;
    let reader =
        burn::store::burn_pack::Reader::from_file(path).map_err(|e| bad(format!("{e}")))?;
    let yaml = reader.metadata().get(PRESET_KEY).ok_or_else(|| {
        bad(format!(
            "no `{PRESET_KEY}` metadata: not written by `bevheight import`"
        ))
    })?;
    ModelConfig::from_yaml(yaml).map_err(|e| bad(format!("recorded preset: {e}")))
}

/// Refuses a package whose header declares more metadata than the file holds. burn's reader
/// allocates the declared length (up to 100 MiB) before reading it: a 255-byte file made the
/// loader take 80–97 MiB (`bench fuzz`, weights.bpk, seed 20261225).
fn check_metadata_length(path: &Path) -> Result<(), String> {
    use burn::store::burn_pack::{HEADER_SIZE, Header};
    use std::io::Read as _;
    let mut file = std::fs::File::open(path).map_err(|e| format!("cannot open: {e}"))?;
    let file_len = file.metadata().map_err(|e| e.to_string())?.len();
    let mut bytes = [0u8; HEADER_SIZE];
    file.read_exact(&mut bytes)
        .map_err(|_| format!("{file_len} bytes: shorter than the {HEADER_SIZE}-byte header"))?;
    let header = Header::from_bytes(&bytes).map_err(|e| e.to_string())?;
    let needed = HEADER_SIZE as u64 + u64::from(header.metadata_size);
    if needed > file_len {
        return Err(format!(
            "the header declares {} bytes of metadata but the file has only {file_len} bytes \
             (truncated or not a package: re-run `bevheight import`)",
            header.metadata_size
        ));
    }
    Ok(())
}

/// Loads weights of any supported kind into `model` (built from `config`).
///
/// # Errors
/// [`PackageError::PresetMismatch`] for a package of another preset, [`PackageError::Weights`]
/// naming every bad key of an official file, [`PackageError::FrustumMismatch`] when an official
/// checkpoint's bins differ from the preset's.
pub fn load_weights(
    model: &mut BevHeight,
    config: &ModelConfig,
    path: &Path,
) -> Result<(), PackageError> {
    if is_package(path) {
        let recorded = package_preset(path)?;
        if recorded != *config {
            return Err(PackageError::PresetMismatch {
                path: path.display().to_string(),
                detail: first_difference(&recorded, config),
            });
        }
        let store = BurnpackStore::from_file(path)
            .auto_extension(false)
            .validate(true);
        return load_store(model, store, &path.display().to_string());
    }
    let report = weights::load(model, config, path)?;
    if let Some((shape, values)) = report.frustum {
        check_frustum(path, config, &shape, &values)?;
    }
    Ok(())
}

/// Loads package bytes compiled into the binary (the demo's embedded model) into `model`.
/// The caller names the preset; every tensor must match it exactly (`name` is only used in
/// error messages).
///
/// # Errors
/// [`PackageError::BadPackage`] on a missing, unused or mis-shaped tensor.
pub fn load_static_weights(
    model: &mut BevHeight,
    data: &'static [u8],
    name: &str,
) -> Result<(), PackageError> {
    load_store(model, BurnpackStore::from_static(data).validate(true), name)
}

/// Loads every tensor of a package store into `model`, strictly: a missing, unused or
/// mis-shaped tensor is an error naming `name`.
fn load_store(
    model: &mut BevHeight,
    mut store: BurnpackStore,
    name: &str,
) -> Result<(), PackageError> {
    let bad = |message: String| PackageError::BadPackage {
        path: name.to_string(),
        message,
    };
    let result = model
        .load_from(&mut store)
        .map_err(|e| bad(e.to_string()))?;
    if !result.is_success() || !result.missing.is_empty() || !result.unused.is_empty() {
        return Err(bad(format!(
            "{} missing, {} unused, {} errors (first: {:?} {:?} {:?})",
            result.missing.len(),
            result.unused.len(),
            result.errors.len(),
            result.missing.first(),
            result.unused.first(),
            result.errors.first().map(|e| e.to_string()),
        )));
    }
    Ok(())
}

/// Compares the bin column of an official `[D, fH, fW, 4]` frustum buffer with the preset.
fn check_frustum(
    path: &Path,
    config: &ModelConfig,
    shape: &[usize],
    values: &[f32],
) -> Result<(), PackageError> {
    // `backbone.frustum` is the height frustum, or the depth one for BEVDepth.
    let spec: BinSpec = match (config.model_type, &config.depth_bins) {
        (crate::model::config::ModelType::Bevdepth, Some(d)) => d.spec(),
        _ => config.height_spec(),
    };
    let bins = spec.values();
    let (fh, fw) = config.feature_size();
    let expected_shape = [bins.len(), fh, fw, 4];
    let mismatch = |found: String, expected: String| PackageError::FrustumMismatch {
        path: path.display().to_string(),
        found,
        expected,
    };
    if shape != expected_shape || values.len() != shape.iter().product::<usize>() {
        return Err(mismatch(
            format!("has shape {shape:?}"),
            format!("{expected_shape:?}"),
        ));
    }
    let plane = fh * fw * 4;
    for (b, &want) in bins.iter().enumerate() {
        let got = f64::from(values[b * plane + 2]);
        if (got - want).abs() > 1e-4 {
            return Err(mismatch(
                format!("has bin {b} = {got:.5} m"),
                format!("{want:.5} m"),
            ));
        }
    }
    Ok(())
}

/// A readable description of where two presets first differ.
fn first_difference(recorded: &ModelConfig, asked: &ModelConfig) -> String {
    let (a, b) = (
        recorded.to_yaml().unwrap_or_default(),
        asked.to_yaml().unwrap_or_default(),
    );
    for (la, lb) in a.lines().zip(b.lines()) {
        if la != lb {
            return format!("recorded `{}`, asked `{}`", la.trim(), lb.trim());
        }
    }
    "the presets differ in length".to_string()
}

/// Writes `model` and its preset as a package at `path`, via `path.partial` and a rename.
///
/// # Errors
/// [`PackageError::Write`].
pub fn save_package(
    model: &BevHeight,
    config: &ModelConfig,
    path: &Path,
    source: &str,
) -> Result<(), PackageError> {
    let fail = |message: String| PackageError::Write {
        path: path.display().to_string(),
        message,
    };
    let yaml = config.to_yaml().map_err(|e| fail(e.to_string()))?;
    let mut partial = PathBuf::from(path);
    partial.as_mut_os_string().push(".partial");
    let mut store = BurnpackStore::from_file(&partial)
        .auto_extension(false)
        .overwrite(true)
        .metadata(PRESET_KEY, yaml)
        .metadata(SOURCE_KEY, source);
    model
        .save_into(&mut store)
        .map_err(|e| fail(e.to_string()))?;
    std::fs::rename(&partial, path).map_err(|e| fail(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_names_resolve_and_unknown_ones_list_the_shipped() {
        assert!(resolve_preset(Path::new("bevheight_golden_small")).is_ok());
        assert!(resolve_preset(Path::new("config/models/bevheight_golden_small.yaml")).is_ok());
        let err = resolve_preset(Path::new("no_such_preset"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("no_such_preset") && err.contains("bevheight_golden_small"),
            "{err}"
        );
    }

    #[test]
    fn frustum_check_names_the_first_wrong_bin() {
        let cfg = ModelConfig::golden_small();
        let (fh, fw) = cfg.feature_size();
        let bins = BinSpec::dair_height().values();
        let mut buf = Vec::new();
        for &b in &bins {
            for _ in 0..fh * fw {
                buf.extend_from_slice(&[0.0, 0.0, b as f32, 1.0]);
            }
        }
        let shape = [bins.len(), fh, fw, 4];
        assert!(check_frustum(Path::new("w.ckpt"), &cfg, &shape, &buf).is_ok());
        buf[3 * fh * fw * 4 + 2] += 0.01;
        let err = check_frustum(Path::new("w.ckpt"), &cfg, &shape, &buf)
            .unwrap_err()
            .to_string();
        assert!(err.contains("bin 3") && err.contains("w.ckpt"), "{err}");
    }
}
