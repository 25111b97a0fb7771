//! Global-norm gradient clipping, as PyTorch's `clip_grad_norm_` (what Lightning's
//! `gradient_clip_val = 5` runs): one L2 norm over every gradient of the model, and all
//! gradients scaled by `max_norm / (norm + 1e-6)` when that is below 1.
//!
//! (burn's `GradientClipping::Norm` clips each parameter tensor on its own, which is not the
//! official behaviour.)

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;

struct SquaredNorm<'a> {
    grads: &'a GradientsParams,
    acc: Option<Tensor<1>>,
}

impl ModuleVisitor for SquaredNorm<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            let s = (g.clone() * g).sum();
            self.acc = Some(match self.acc.take() {
                Some(a) => a + s,
                None => s,
            });
        }
    }
}

struct Scale<'a> {
    grads: &'a mut GradientsParams,
    factor: f32,
}

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register(param.id, g.mul_scalar(self.factor));
        }
    }
}

/// The global L2 norm of `module`'s gradients in `grads`.
pub fn global_norm<M: Module>(module: &M, grads: &GradientsParams) -> f32 {
    let mut v = SquaredNorm { grads, acc: None };
    module.visit(&mut v);
    v.acc.map_or(0.0, |a| a.into_scalar::<f32>()).sqrt()
}

/// Clips `grads` to a global norm of at most `max_norm`; returns the norm before clipping.
pub fn clip_global_norm<M: Module>(module: &M, grads: &mut GradientsParams, max_norm: f32) -> f32 {
    let norm = global_norm(module, grads);
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 {
        module.visit(&mut Scale {
            grads,
            factor: coef,
        });
    }
    norm
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};
    use burn::tensor::{Device, TensorData};

    fn grads_of(layer: &Linear, x: Tensor<2>) -> GradientsParams {
        GradientsParams::from_grads(layer.forward(x).sum().backward(), layer)
    }

    #[test]
    fn clips_the_global_norm_not_each_tensor() {
        let device = Device::flex().autodiff();
        let layer = LinearConfig::new(2, 1).init(&device);
        // d(sum(xW + b))/dW = x = (3, 4) per row, db = 1: global norm √(9 + 16 + 1) = √26.
        let x = Tensor::<2>::from_data(TensorData::new(vec![3.0f32, 4.0], [1, 2]), &device);
        let mut grads = grads_of(&layer, x);
        let norm = clip_global_norm(&layer, &mut grads, 1.0);
        assert!((norm - 26f32.sqrt()).abs() < 1e-5, "{norm}");
        let after = global_norm(&layer, &grads);
        assert!((after - 1.0).abs() < 1e-4, "{after}");
        let gw = grads
            .get::<2>(layer.weight.id)
            .expect("weight grad")
            .into_data()
            .try_into_vec::<f32>()
            .expect("f32");
        // Every tensor scaled by the same 1/√26 (a per-tensor clip would give (0.6, 0.8)).
        let s = 1.0 / 26f32.sqrt();
        assert!(
            (gw[0] - 3.0 * s).abs() < 1e-4 && (gw[1] - 4.0 * s).abs() < 1e-4,
            "{gw:?}"
        );
        // Below the limit nothing changes.
        let mut g2 = grads_of(
            &layer,
            Tensor::<2>::from_data(TensorData::new(vec![0.1f32, 0.1], [1, 2]), &device),
        );
        let n2 = clip_global_norm(&layer, &mut g2, 5.0);
        assert!((global_norm(&layer, &g2) - n2).abs() < 1e-6);
    }
}
