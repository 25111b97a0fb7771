//! `bevheight_replay.json`: what a replay did, written into its output bag directory — the
//! inputs, the model, the perturbation protocol and, per frame, the stamp, the perturbation
//! applied, the calibration generation and the number of boxes. `eval bag` labels runs with it.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// File name of the record inside the output bag.
pub const RECORD_FILE: &str = "bevheight_replay.json";

/// One replayed frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplayFrame {
    /// Image header stamp (= the detections' stamp), ns.
    pub stamp_ns: i64,
    /// Roll offset applied, degrees.
    pub roll_deg: f64,
    /// Pitch offset applied, degrees.
    pub pitch_deg: f64,
    /// Yaw offset applied, degrees.
    pub yaw_deg: f64,
    /// Calibration generation the frame was detected with.
    pub generation: u64,
    /// Boxes detected.
    pub boxes: usize,
    /// Time to build the geometry for this frame, ms (0 when the previous one was reused).
    pub geometry_ms: f64,
    /// The detector's own time for this frame ([`crate::detector::StageTimings::total_ms`]), ms.
    pub detect_ms: f64,
}

/// The whole record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplayRecord {
    /// Input bag.
    pub input: PathBuf,
    /// Image topic read.
    pub image_topic: String,
    /// Model, weights and backend, in words.
    pub model: String,
    /// The perturbation protocol ([`super::PerturbSpec::describe`]).
    pub perturbation: String,
    /// Frames, in bag order.
    pub frames: Vec<ReplayFrame>,
    /// Images skipped because no calibration was known yet.
    pub skipped_without_calibration: usize,
    /// Wall time of the whole replay, seconds.
    pub seconds: f64,
}

impl ReplayRecord {
    /// Reads the record of the bag directory `bag`.
    ///
    /// # Errors
    /// A message naming the file.
    pub fn read(bag: &Path) -> Result<Self, String> {
        let path = bag.join(RECORD_FILE);
        let text =
            std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Writes the record into the bag directory `bag`.
    ///
    /// # Errors
    /// I/O and serialisation errors.
    pub fn write(&self, bag: &Path) -> std::io::Result<PathBuf> {
        let path = bag.join(RECORD_FILE);
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(&path, text + "\n")?;
        Ok(path)
    }
}
