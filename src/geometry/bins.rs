//! Height and depth bins: the candidate heights (or depths) a pixel's feature is lifted to.

use serde::{Deserialize, Serialize};

/// How the bins of a lift are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum BinSpec {
    /// Heights above the reference plane, `h_i = min + (max − min)·(i/count)^alpha`, `i < count`
    /// (upper bound excluded). `alpha = 1.5` is the official DAIR BEVHeight "DID" layout
    /// (dense near `min`), `alpha = 1` the uniform bins of the BEVHeight++ repository.
    Height {
        /// Lowest height, metres.
        min: f64,
        /// Upper bound (excluded), metres.
        max: f64,
        /// Number of bins.
        count: usize,
        /// Increasing-gap exponent.
        alpha: f64,
    },
    /// Camera depths `d_i = min + step·i` while `d_i < max` (`torch.arange(min, max, step)`).
    Depth {
        /// First depth, metres.
        min: f64,
        /// Upper bound (excluded), metres.
        max: f64,
        /// Spacing, metres.
        step: f64,
    },
}

impl BinSpec {
    /// The official DAIR-V2X-I BEVHeight bins: 90 heights in [−2, 0), alpha 1.5.
    pub fn dair_height() -> Self {
        Self::Height {
            min: -2.0,
            max: 0.0,
            count: 90,
            alpha: 1.5,
        }
    }

    /// Number of bins.
    pub fn len(&self) -> usize {
        match *self {
            Self::Height { count, .. } => count,
            Self::Depth { min, max, step } => depth_count(min, max, step),
        }
    }

    /// True when there are no bins.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// True for height bins (height lift), false for depth bins (depth lift).
    pub fn is_height(&self) -> bool {
        matches!(self, Self::Height { .. })
    }

    /// The bin values in float64, computed as the official numpy/torch code does.
    pub fn values(&self) -> Vec<f64> {
        match *self {
            Self::Height {
                min,
                max,
                count,
                alpha,
            } => (0..count)
                .map(|i| {
                    let t = i as f64 / count as f64;
                    min + t.powf(alpha) * (max - min)
                })
                .collect(),
            Self::Depth { min, max, step } => (0..depth_count(min, max, step))
                .map(|i| min + step * i as f64)
                .collect(),
        }
    }

    /// The bin values as the network sees them (float32).
    pub fn values_f32(&self) -> Vec<f32> {
        self.values().into_iter().map(|v| v as f32).collect()
    }
}

/// `len(torch.arange(min, max, step))` = ceil((max − min) / step).
fn depth_count(min: f64, max: f64, step: f64) -> usize {
    if step <= 0.0 || max <= min {
        return 0;
    }
    ((max - min) / step).ceil() as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dair_height_bins_match_the_official_numbers() {
        let v = BinSpec::dair_height().values();
        assert_eq!(v.len(), 90);
        assert_eq!(v[0], -2.0);
        assert!((v[1] - -1.997_66).abs() < 5e-6, "{}", v[1]);
        assert!((v[2] - -1.993_37).abs() < 5e-6, "{}", v[2]);
        assert!((v[45] - -1.292_89).abs() < 5e-6, "{}", v[45]);
        assert!((v[88] - -0.066_29).abs() < 5e-6, "{}", v[88]);
        assert!((v[89] - -0.033_24).abs() < 5e-6, "{}", v[89]);
        // Gaps increase: dense near the lower bound (DID).
        assert!((v[1] - v[0]) < (v[89] - v[88]));
        assert!(((v[1] - v[0]) - 0.002_34).abs() < 1e-5);
        assert!(((v[89] - v[88]) - 0.0331).abs() < 1e-4);
    }

    #[test]
    fn depth_bins_follow_torch_arange() {
        let spec = BinSpec::Depth {
            min: 1.0,
            max: 102.0,
            step: 0.5,
        };
        let v = spec.values();
        assert_eq!(v.len(), 202);
        assert_eq!(v[0], 1.0);
        assert_eq!(v[201], 101.5);
    }

    #[test]
    fn uniform_height_bins_of_the_plus_repository() {
        let v = BinSpec::Height {
            min: -2.0,
            max: 0.0,
            count: 80,
            alpha: 1.0,
        }
        .values();
        assert_eq!(v.len(), 80);
        assert!((v[1] - -1.975).abs() < 1e-12);
        assert!((v[79] - -0.025).abs() < 1e-12);
    }
}
