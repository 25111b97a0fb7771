//! Weight averaging: the element-wise mean of several trained copies of one network.
//!
//! The stages of the shipped line each end on a cosine schedule's floor, from the previous
//! stage's weights; averaging such end points is stochastic weight averaging over learning-rate
//! cycles (Izmailov et al. 2018). What it gave on them is in `models/README.md`. Every float
//! tensor is averaged, batch-norm running statistics included: those are the mean of the runs'
//! statistics, not statistics re-measured under the averaged weights.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::{Tensor, TensorData};

use crate::model::BevHeight;

/// Why a set of networks cannot be averaged.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum AverageError {
    /// Nothing to average.
    #[error("no networks to average: give at least one")]
    Empty,
    /// The networks are not the same structure.
    #[error(
        "network {index} does not have the structure of network 0 ({detail}); only copies of one \
         preset can be averaged"
    )]
    Mismatch {
        /// Position of the offending network in the input.
        index: usize,
        /// The first difference found.
        detail: String,
    },
}

/// Every float tensor of a network, in visit order, as shape and values.
#[derive(Default)]
struct Gather {
    tensors: Vec<(Vec<usize>, Vec<f32>)>,
}

impl ModuleVisitor for Gather {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let tensor = param.val();
        let shape = tensor.dims().to_vec();
        let values = tensor
            .into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .expect("a float tensor converted to f32 reads back as f32");
        self.tensors.push((shape, values));
    }
}

/// Replaces every float tensor, in visit order, by the next of `means`.
struct Replace {
    means: std::vec::IntoIter<(Vec<usize>, Vec<f32>)>,
}

impl ModuleMapper for Replace {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let (shape, values) = self
            .means
            .next()
            .expect("the means were gathered from a network of this structure");
        param.map(|tensor| {
            let device = tensor.device();
            let grad = tensor.is_require_grad();
            Tensor::from_data(TensorData::new(values, shape), &device).set_require_grad(grad)
        })
    }
}

/// Every float tensor of `model` (batch-norm running statistics included, brought up to date
/// first: see [`sync_running_stats`]), in visit order.
pub(super) fn gather(model: &BevHeight) -> Vec<(Vec<usize>, Vec<f32>)> {
    sync_running_stats(model);
    let mut g = Gather::default();
    model.visit(&mut g);
    g.tensors
}

/// Applies every pending batch-norm statistics update of `model`.
///
/// burn's `RunningState` keeps the latest update of each thread aside until the next forward
/// (or a sync) folds it in; visiting, mapping and saving a module read the folded value, one
/// training step behind. [`Module::valid`] folds them in (on the shared state, so `model`
/// itself is brought up to date); the next forward then has nothing pending and computes what
/// it would have.
pub fn sync_running_stats(model: &BevHeight) {
    let _synced = model.valid();
}

/// The element-wise mean of `models` (accumulated in f64, so averaging identical copies gives
/// them back bit for bit). The first network's structure and device are kept.
///
/// # Errors
/// [`AverageError::Empty`] for no input; [`AverageError::Mismatch`] when a network has another
/// number of tensors or another shape somewhere.
pub fn average(models: &[BevHeight]) -> Result<BevHeight, AverageError> {
    let (first, rest) = models.split_first().ok_or(AverageError::Empty)?;
    let base = gather(first);
    let mut sums: Vec<Vec<f64>> = base
        .iter()
        .map(|(_, v)| v.iter().map(|&x| f64::from(x)).collect())
        .collect();
    for (i, model) in rest.iter().enumerate() {
        let index = i + 1;
        let other = gather(model);
        if other.len() != base.len() {
            return Err(AverageError::Mismatch {
                index,
                detail: format!("{} tensors against {}", other.len(), base.len()),
            });
        }
        for (t, ((shape, values), sum)) in other.iter().zip(sums.iter_mut()).enumerate() {
            if *shape != base[t].0 {
                return Err(AverageError::Mismatch {
                    index,
                    detail: format!("tensor {t} has shape {shape:?} against {:?}", base[t].0),
                });
            }
            for (s, &x) in sum.iter_mut().zip(values) {
                *s += f64::from(x);
            }
        }
    }
    let n = models.len() as f64;
    let means: Vec<(Vec<usize>, Vec<f32>)> = base
        .into_iter()
        .zip(sums)
        .map(|((shape, _), sum)| (shape, sum.into_iter().map(|s| (s / n) as f32).collect()))
        .collect();
    Ok(with_values(first, means))
}

/// A copy of `model` (without autodiff) with every float tensor, in visit order, replaced by
/// the next of `values` (as [`gather`] gives them).
///
/// The copy is made with [`Module::valid`], not `clone`: a clone shares its batch-norm running
/// statistics with the original (burn's `RunningState` is an `Arc`), so mapping a clone would
/// overwrite the original's statistics too.
pub(super) fn with_values(model: &BevHeight, values: Vec<(Vec<usize>, Vec<f32>)>) -> BevHeight {
    model.valid().map(&mut Replace {
        means: values.into_iter(),
    })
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
    fn the_mean_of_two_networks_is_their_element_wise_mean() {
        let cfg = ModelConfig::golden_small();
        let device = Device::flex();
        let a = BevHeight::new(&cfg, &device);
        let b = BevHeight::new(&cfg, &device);
        let (fa, fb) = (flat(&a), flat(&b));
        assert_ne!(fa, fb, "two initialisations differ");
        let mean = flat(&average(&[a.clone(), b]).unwrap());
        assert_eq!(mean.len(), fa.len());
        for ((m, x), y) in mean.iter().zip(&fa).zip(&fb) {
            let want = ((f64::from(*x) + f64::from(*y)) / 2.0) as f32;
            assert_eq!(*m, want);
        }
        assert_eq!(
            flat(&average(&[a.clone(), a.clone(), a.clone()]).unwrap()),
            fa
        );
    }

    #[test]
    fn other_structures_and_no_input_are_refused() {
        let device = Device::flex();
        let a = BevHeight::new(&ModelConfig::golden_small(), &device);
        let mut other = ModelConfig::golden_small();
        other.head.head_conv *= 2;
        let b = BevHeight::new(&other, &device);
        let err = average(&[a, b]).unwrap_err();
        assert!(
            matches!(err, AverageError::Mismatch { index: 1, .. }),
            "{err}"
        );
        assert_eq!(average(&[]).unwrap_err(), AverageError::Empty);
    }
}
