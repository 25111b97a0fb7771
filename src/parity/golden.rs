//! Reading golden tensors (safetensors, f32 and i32) into host memory.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result, bail};
use safetensors::{Dtype, SafeTensors};

/// One host tensor of a golden file.
#[derive(Debug, Clone)]
pub struct HostTensor {
    /// Shape.
    pub shape: Vec<usize>,
    /// Values of an f32 tensor (empty for i32).
    pub f32s: Vec<f32>,
    /// Values of an i32 tensor (empty for f32).
    pub i32s: Vec<i32>,
}

/// The tensors of a golden file by name.
pub type Tensors = BTreeMap<String, HostTensor>;

/// Reads every tensor of a safetensors file.
///
/// # Errors
/// When the file is unreadable, not safetensors, or holds a dtype other than f32/i32.
pub fn read_all(path: &Path) -> Result<Tensors> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let st = SafeTensors::deserialize(&bytes)
        .with_context(|| format!("{}: not a safetensors file", path.display()))?;
    let mut out = BTreeMap::new();
    for (name, view) in st.tensors() {
        let data = view.data();
        let words = data.chunks_exact(4).map(|b| [b[0], b[1], b[2], b[3]]);
        let (f32s, i32s) = match view.dtype() {
            Dtype::F32 => (words.map(f32::from_le_bytes).collect(), vec![]),
            Dtype::I32 => (vec![], words.map(i32::from_le_bytes).collect()),
            other => bail!(
                "{}: tensor `{name}` has dtype {other:?}; golden tensors are f32 or i32",
                path.display()
            ),
        };
        out.insert(
            name,
            HostTensor {
                shape: view.shape().to_vec(),
                f32s,
                i32s,
            },
        );
    }
    Ok(out)
}

/// A tensor that must be present.
///
/// # Errors
/// Naming the tensor and the file when it is absent.
pub fn need<'a>(g: &'a Tensors, name: &str, file: &Path) -> Result<&'a HostTensor> {
    g.get(name)
        .with_context(|| format!("{}: no tensor `{name}`", file.display()))
}
