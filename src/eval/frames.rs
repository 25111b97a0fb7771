//! Pairs the prediction folder with the ground-truth folder, frame by frame.
//!
//! As in `kitti_common.get_label_annos`: the frames are the prediction folder's files named
//! `NNNNNN.txt` (six digits), in sorted order; each needs a ground-truth file of the same name.
//! Ground-truth files without a prediction are not evaluated.

use std::path::{Path, PathBuf};

use super::error::{EvalError, Result};
use crate::data::labels::kitti::{KittiObject, LabelKind, read_labels};

/// One image: its id (file stem), ground-truth objects and detections.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// The six-digit file stem, e.g. `000023`.
    pub id: String,
    /// Ground-truth objects, in file order.
    pub gt: Vec<KittiObject>,
    /// Detections, in file order.
    pub pred: Vec<KittiObject>,
}

/// True for names like `000123.txt`.
fn is_frame_file(name: &str) -> bool {
    name.len() == 10 && name.ends_with(".txt") && name[..6].bytes().all(|b| b.is_ascii_digit())
}

fn ensure_dir(path: &Path) -> Result<()> {
    if path.is_dir() {
        Ok(())
    } else {
        Err(EvalError::NotADirectory {
            path: path.to_path_buf(),
        })
    }
}

/// Lists the prediction frame files (`NNNNNN.txt`) of `pred_dir`, sorted by name.
pub fn list_prediction_files(pred_dir: &Path) -> Result<Vec<PathBuf>> {
    ensure_dir(pred_dir)?;
    let io_err = |source| EvalError::Io {
        path: pred_dir.to_path_buf(),
        source,
    };
    let mut files = Vec::new();
    for entry in std::fs::read_dir(pred_dir).map_err(io_err)? {
        let entry = entry.map_err(io_err)?;
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        if is_frame_file(name) {
            files.push(entry.path());
        } else if name.ends_with(".txt") {
            tracing::warn!(file = %entry.path().display(), "not named NNNNNN.txt: skipped");
        }
    }
    files.sort();
    if files.is_empty() {
        return Err(EvalError::NoFrames {
            path: pred_dir.to_path_buf(),
        });
    }
    Ok(files)
}

/// Loads every frame of `pred_dir` with its ground truth from `gt_dir`.
pub fn load_frames(gt_dir: &Path, pred_dir: &Path) -> Result<Vec<Frame>> {
    ensure_dir(gt_dir)?;
    let files = list_prediction_files(pred_dir)?;
    let mut frames = Vec::with_capacity(files.len());
    for pred_path in files {
        let file_name = pred_path.file_name().unwrap_or_default();
        let gt_path = gt_dir.join(file_name);
        if !gt_path.is_file() {
            return Err(EvalError::MissingGroundTruth {
                pred: pred_path,
                gt: gt_path,
            });
        }
        let id = pred_path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or_default()
            .to_string();
        frames.push(Frame {
            id,
            gt: read_labels(&gt_path, LabelKind::GroundTruth)?,
            pred: read_labels(&pred_path, LabelKind::Prediction)?,
        });
    }
    Ok(frames)
}

#[cfg(test)]
mod tests {
    use super::*;

    const LINE: &str = "Car 0 0 0 1 2 3 50 1 1 1 0 0 10 0";

    #[test]
    fn frame_names() {
        assert!(is_frame_file("000001.txt"));
        assert!(!is_frame_file("0000011.txt"));
        assert!(!is_frame_file("00000a.txt"));
        assert!(!is_frame_file("000001.json"));
    }

    #[test]
    fn missing_gt_and_dirs_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let gt = dir.path().join("gt");
        let pred = dir.path().join("pred");
        let err = load_frames(&gt, &pred).unwrap_err();
        assert!(err.to_string().contains("not a folder"), "{err}");
        std::fs::create_dir_all(&gt).unwrap();
        std::fs::create_dir_all(&pred).unwrap();
        assert!(matches!(
            load_frames(&gt, &pred),
            Err(EvalError::NoFrames { .. })
        ));
        std::fs::write(pred.join("000002.txt"), format!("{LINE} 0.5\n")).unwrap();
        std::fs::write(pred.join("000001.txt"), format!("{LINE} 0.5\n")).unwrap();
        std::fs::write(gt.join("000001.txt"), format!("{LINE}\n")).unwrap();
        let err = load_frames(&gt, &pred).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("000002.txt") && msg.contains("ground-truth"),
            "{msg}"
        );
        std::fs::write(gt.join("000002.txt"), "").unwrap();
        std::fs::write(gt.join("000003.txt"), format!("{LINE}\n")).unwrap();
        let frames = load_frames(&gt, &pred).unwrap();
        let ids: Vec<_> = frames.iter().map(|f| f.id.as_str()).collect();
        assert_eq!(ids, ["000001", "000002"]);
        assert_eq!(frames[0].gt.len(), 1);
        assert!(frames[1].gt.is_empty());
    }
}
