//! Helpers shared by several integration-test modules.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use bevheight::live::{CameraInfoFields, Roi};
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

/// The official golden copied into this repository (trimmed; origin in its README).
pub const OFFICIAL_GOLDEN: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/official_bevheight"
);

/// A file of the official golden folder.
pub fn official(name: &str) -> PathBuf {
    Path::new(OFFICIAL_GOLDEN).join(name)
}

/// The official state dict as `bevheight_state_dict.safetensors` (keys without `model.`), written
/// once per test run from the golden's Lightning `bevheight.ckpt` into cargo's test scratch folder:
/// the repository keeps the weights once.
///
/// # Panics
/// If the checkpoint cannot be read or the file cannot be written.
pub fn official_state_dict() -> PathBuf {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| {
        let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("bevheight_state_dict.safetensors");
        let partial = out.with_extension(format!("{}.partial", std::process::id()));
        ckpt_to_safetensors(&official("bevheight.ckpt"), &partial);
        std::fs::rename(&partial, &out).expect("move the state dict into place");
        out
    })
    .clone()
}

/// Writes the `state_dict` of a Lightning checkpoint as safetensors, `model.` stripped.
fn ckpt_to_safetensors(ckpt: &Path, out: &Path) {
    use burn::store::pytorch_reader::{DType as Pt, PytorchReader};
    let reader = PytorchReader::with_top_level_key(ckpt, "state_dict").expect("official ckpt");
    let tensors: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = reader
        .tensors()
        .iter()
        .map(|(key, t)| {
            let dtype = match t.dtype() {
                Pt::F32 => Dtype::F32,
                Pt::F64 => Dtype::F64,
                Pt::I64 => Dtype::I64,
                Pt::I32 => Dtype::I32,
                Pt::U8 => Dtype::U8,
                Pt::Bool => Dtype::BOOL,
                other => panic!("{key}: dtype {other:?} is not in the official checkpoint"),
            };
            let key = key.strip_prefix("model.").unwrap_or(key).to_string();
            (
                key,
                dtype,
                t.shape().to_vec(),
                t.read().expect("tensor bytes"),
            )
        })
        .collect();
    let views: Vec<(String, TensorView<'_>)> = tensors
        .iter()
        .map(|(key, dtype, shape, data)| {
            let view = TensorView::new(*dtype, shape.clone(), data).expect("view");
            (key.clone(), view)
        })
        .collect();
    safetensors::serialize_to_file(views, None, out).expect("write the state dict");
}

/// A valid 1920×1080 CameraInfo with camera matrix `k` (row-major) and zero distortion.
pub fn camera_info(k: [f64; 9]) -> CameraInfoFields<'static> {
    CameraInfoFields {
        width: 1920,
        height: 1080,
        distortion_model: "plumb_bob",
        d: &[0.0; 5],
        k,
        binning_x: 0,
        binning_y: 0,
        roi: Roi::default(),
    }
}

/// Copies the safetensors file `src` to `out` tensor by tensor; `edit` gets each f32 tensor's
/// name and values and returns the name and values to write (other dtypes are copied).
pub fn rewrite_safetensors(
    src: &Path,
    out: &Path,
    edit: impl Fn(&str, Vec<f32>) -> (String, Vec<f32>),
) {
    let bytes = std::fs::read(src).expect("safetensors file");
    let st = SafeTensors::deserialize(&bytes).expect("safetensors");
    let edited: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = st
        .tensors()
        .into_iter()
        .map(|(name, v)| {
            if v.dtype() != Dtype::F32 {
                return (name, v.dtype(), v.shape().to_vec(), v.data().to_vec());
            }
            let values = v
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            let (key, values) = edit(&name, values);
            let data = values.iter().flat_map(|x| x.to_le_bytes()).collect();
            (key, Dtype::F32, v.shape().to_vec(), data)
        })
        .collect();
    let views: Vec<(String, TensorView<'_>)> = edited
        .iter()
        .map(|(key, dtype, shape, data)| {
            (
                key.clone(),
                TensorView::new(*dtype, shape.clone(), data).expect("view"),
            )
        })
        .collect();
    safetensors::serialize_to_file(views, None, out).expect("write");
}

/// Writes `scenes` held-out synthetic scenes (seed 7, the demo's 640×360, all in `val`) to
/// `out` with the `bevheight synth` binary.
pub fn synth_heldout(out: &Path, scenes: usize) {
    let synth = std::process::Command::new(env!("CARGO_BIN_EXE_bevheight"))
        .args([
            "synth",
            "--scenes",
            &scenes.to_string(),
            "--seed",
            "7",
            "--width",
            "640",
        ])
        .args(["--height", "360", "--val-fraction", "1.0", "-o"])
        .arg(out)
        .output()
        .unwrap();
    assert!(
        synth.status.success(),
        "{}",
        String::from_utf8_lossy(&synth.stderr)
    );
}

/// The body rows of a markdown table a `bench` command prints (the `| case` header and the
/// `|---|` rule left out), each split into trimmed cells.
pub fn table_rows(text: &str) -> Vec<Vec<&str>> {
    text.lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| case"))
        .map(|l| l.trim_matches('|').split('|').map(str::trim).collect())
        .collect()
}
