//! [`DetectionSettings`]: what a [`Detector`](super::Detector) keeps and which passes it runs.
//!
//! The one settings type of every job that detects: the node reads it from its parameters
//! (`score_threshold`, `model.test_views`), `detect`, `replay` and `eval model` from
//! `--min-score` / `--flip-test` / `--test-view`, `demo` from its own flags. The detector applies
//! it inside [`Detector::detect`](super::Detector::detect), so the same settings give the same
//! boxes on every path.

use serde::{Deserialize, Serialize};

use super::TestView;

/// The settings every detection path shares.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectionSettings {
    /// Boxes scoring below this are dropped (`score >= score_threshold` is kept), on top of the
    /// preset's `decode.score_threshold`, which the decoder applies first. 0 keeps every box the
    /// decoder keeps.
    pub score_threshold: f32,
    /// Extra test-time passes averaged with each frame's (none by default).
    pub test_views: Vec<TestView>,
}

/// A setting out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("score_threshold {0} is not in [0, 1]: give a score between 0 (keep every box) and 1")]
pub struct ScoreThresholdOutOfRange(pub f32);

impl DetectionSettings {
    /// Settings with a score threshold and test views.
    pub fn new(score_threshold: f32, test_views: Vec<TestView>) -> Self {
        Self {
            score_threshold,
            test_views,
        }
    }

    /// Checks the score threshold is a number in `[0, 1]`.
    ///
    /// # Errors
    /// [`ScoreThresholdOutOfRange`] otherwise.
    pub fn check_score_threshold(&self) -> Result<(), ScoreThresholdOutOfRange> {
        if (0.0..=1.0).contains(&self.score_threshold) {
            Ok(())
        } else {
            Err(ScoreThresholdOutOfRange(self.score_threshold))
        }
    }

    /// Whether a box of this score is kept.
    pub fn keeps(&self, score: f32) -> bool {
        score >= self.score_threshold
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_threshold_is_inclusive_and_checked() {
        let s = DetectionSettings::new(0.3, Vec::new());
        assert!(s.keeps(0.3) && s.keeps(0.9) && !s.keeps(0.299_99));
        assert!(s.check_score_threshold().is_ok());
        for bad in [-0.1, 1.5, f32::NAN] {
            let err = DetectionSettings::new(bad, Vec::new())
                .check_score_threshold()
                .unwrap_err();
            assert!(err.to_string().contains("score_threshold"), "{err}");
        }
        assert!(DetectionSettings::default().keeps(0.0));
    }
}
