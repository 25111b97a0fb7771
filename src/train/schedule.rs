//! Learning-rate schedule: linear warm-up, then cosine decay to a floor.
//!
//! `lr(s) = base · (s + 1) / warmup` for `s < warmup`, then
//! `lr(s) = base · (r + (1 − r) · ½ (1 + cos(π · (s − warmup) / (total − warmup))))`,
//! with `r = final_ratio`. A pure function of the step, so a resumed run continues exactly.

/// Warm-up + cosine learning-rate schedule over optimiser steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LrSchedule {
    /// Peak learning rate.
    pub base: f64,
    /// Linear warm-up steps.
    pub warmup: usize,
    /// Total optimiser steps of the run.
    pub total: usize,
    /// Final learning rate as a fraction of `base`.
    pub final_ratio: f64,
}

impl LrSchedule {
    /// The learning rate of step `step` (0-based).
    pub fn at(&self, step: usize) -> f64 {
        if step < self.warmup {
            return self.base * (step + 1) as f64 / self.warmup as f64;
        }
        let span = self.total.saturating_sub(self.warmup).max(1);
        let t = ((step - self.warmup) as f64 / span as f64).min(1.0);
        let r = self.final_ratio;
        self.base * (r + (1.0 - r) * 0.5 * (1.0 + (std::f64::consts::PI * t).cos()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warmup_then_cosine_to_the_floor() {
        let s = LrSchedule {
            base: 1e-3,
            warmup: 4,
            total: 104,
            final_ratio: 0.01,
        };
        assert!((s.at(0) - 2.5e-4).abs() < 1e-12);
        assert!((s.at(3) - 1e-3).abs() < 1e-12);
        assert!((s.at(4) - 1e-3).abs() < 1e-12, "cosine starts at the peak");
        // Half-way through the cosine: base · (r + (1 − r) / 2) = 1e-3 · 0.505.
        assert!((s.at(54) - 5.05e-4).abs() < 1e-12);
        assert!((s.at(104) - 1e-5).abs() < 1e-12);
        assert!((s.at(500) - 1e-5).abs() < 1e-12, "stays at the floor");
    }
}
