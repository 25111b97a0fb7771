//! An exponential moving average of the weights during a run (Polyak averaging): after every
//! optimiser step `ema ← d·ema + (1 − d)·weights`.
//!
//! The shipped line gained most from averaging the end points of fine-tuning runs
//! ([`average`](super::average), `models/README.md`); the moving average is the same idea within
//! one run, at every step and for the cost of one copy of the weights. The decay ramps up as
//! TensorFlow's `ExponentialMovingAverage(num_updates)` does, `min(d, (1 + n)/(10 + n))` after
//! `n` updates, so a run from scratch is not dragged back to its random start. Batch-norm running
//! statistics are averaged with the weights, as timm's `ModelEmaV2` does.

use super::TrainError;
use super::average::{gather, with_values};
use crate::model::BevHeight;

/// The moving average of a network's float tensors.
#[derive(Debug, Clone)]
pub struct WeightEma {
    decay: f64,
    updates: u64,
    values: Vec<(Vec<usize>, Vec<f32>)>,
}

impl WeightEma {
    /// Starts the average at `model`'s weights.
    ///
    /// # Errors
    /// [`TrainError::Config`] when `decay` is not in (0, 1).
    pub fn new(model: &BevHeight, decay: f64) -> Result<Self, TrainError> {
        if !(decay > 0.0 && decay < 1.0) {
            return Err(TrainError::Config(format!(
                "--ema {decay}: the decay must lie strictly between 0 and 1 (e.g. 0.998 averages \
                 over about 500 steps)"
            )));
        }
        Ok(Self {
            decay,
            updates: 0,
            values: gather(model),
        })
    }

    /// Restarts from a saved average (e.g. a resumed run's) that has seen `updates` steps.
    ///
    /// # Errors
    /// As [`WeightEma::new`].
    pub fn resume(model: &BevHeight, decay: f64, updates: u64) -> Result<Self, TrainError> {
        let mut ema = Self::new(model, decay)?;
        ema.updates = updates;
        Ok(ema)
    }

    /// The decay the next update uses.
    pub fn current_decay(&self) -> f64 {
        let n = self.updates as f64;
        self.decay.min((1.0 + n) / (10.0 + n))
    }

    /// Updates made so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Moves the average towards `model`'s weights (one optimiser step).
    ///
    /// # Panics
    /// When `model` has another structure than the network the average started from.
    pub fn update(&mut self, model: &BevHeight) {
        let d = self.current_decay();
        let current = gather(model);
        assert_eq!(
            current.len(),
            self.values.len(),
            "the moving average follows one network"
        );
        for ((_, avg), (_, now)) in self.values.iter_mut().zip(current) {
            for (a, x) in avg.iter_mut().zip(now) {
                *a = (d * f64::from(*a) + (1.0 - d) * f64::from(x)) as f32;
            }
        }
        self.updates += 1;
    }

    /// A copy of `model` (without autodiff) with the averaged weights; structure and parameter
    /// ids kept.
    pub fn weights(&self, model: &BevHeight) -> BevHeight {
        with_values(model, self.values.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ModelConfig;
    use burn::tensor::Device;

    fn flat(model: &BevHeight) -> Vec<f32> {
        gather(model).into_iter().flat_map(|(_, v)| v).collect()
    }

    #[test]
    fn the_average_follows_the_closed_form() {
        let cfg = ModelConfig::golden_small();
        let device = Device::flex();
        let a = BevHeight::new(&cfg, &device);
        let b = BevHeight::new(&cfg, &device);
        let (fa, fb) = (flat(&a), flat(&b));
        let mut ema = WeightEma::new(&a, 0.5).unwrap();
        // Updates 0 and 1 ramp the decay: 1/10, then 2/11; from 8 updates on it is 0.5.
        let (d0, d1) = (0.1, 2.0 / 11.0);
        assert_eq!(ema.current_decay(), d0);
        ema.update(&b);
        assert_eq!(ema.current_decay(), d1);
        ema.update(&a);
        assert_eq!(ema.updates(), 2);
        let got = flat(&ema.weights(&a));
        for ((g, x), y) in got.iter().zip(&fa).zip(&fb) {
            let (x, y) = (f64::from(*x), f64::from(*y));
            let after_b = f64::from((d0 * x + (1.0 - d0) * y) as f32);
            assert_eq!(*g, (d1 * after_b + (1.0 - d1) * x) as f32);
        }
        let mut late = WeightEma::resume(&a, 0.5, 100).unwrap();
        late.update(&b);
        for ((g, x), y) in flat(&late.weights(&a)).iter().zip(&fa).zip(&fb) {
            assert_eq!(*g, ((f64::from(*x) + f64::from(*y)) / 2.0) as f32);
        }
    }

    #[test]
    fn a_constant_network_is_its_own_average_and_bad_decays_are_refused() {
        let device = Device::flex();
        let a = BevHeight::new(&ModelConfig::golden_small(), &device);
        let mut ema = WeightEma::new(&a, 0.998).unwrap();
        for _ in 0..3 {
            ema.update(&a);
        }
        assert_eq!(flat(&ema.weights(&a)), flat(&a));
        for bad in [0.0, 1.0, -0.5, f64::NAN] {
            let err = WeightEma::new(&a, bad).unwrap_err().to_string();
            assert!(err.contains("--ema"), "{err}");
        }
    }
}
