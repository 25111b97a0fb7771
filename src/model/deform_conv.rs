//! Deformable 2D convolution (DCNv1, no mask, no bias) written with `select` and `matmul`, so
//! that burn's autodiff derives its backward pass from those ops.
//!
//! Why: burn-flex 0.22's `deform_conv2d_backward` loops over every (output channel, input
//! channel, kernel tap, pixel) and re-samples the input for each, so the HeightNet DCN's
//! backward was about a third of a `bevheight_synth_tiny` training step. Here each bilinear
//! sample is taken once per input channel row: the four corners of every tap are one row
//! `select` of the channels-last input, and the convolution is a grouped `matmul`. The
//! backward of `select` is a row scatter-add, which is cheap. The forward matches
//! `burn::tensor::module::deform_conv2d` (see the tests), so [`crate::model::height_net::Dcn`]
//! uses this while training and burn's op at inference, where its im2col + GEMM forward is
//! the one the parity goldens pin.
//!
//! Sampling follows burn-flex and torchvision: a tap at `(h, w)` outside `(−1, H) × (−1, W)`
//! reads 0, and each out-of-image corner of its bilinear cell reads 0.

use burn::tensor::ops::DeformConvOptions;
use burn::tensor::{Int, Tensor};

/// `deform_conv2d(x, offset, weight, None, None, options)` as differentiable tensor ops.
///
/// # Shapes
/// - `x`: `[batch, c_in, h, w]`
/// - `offset`: `[batch, 2·offset_groups·kh·kw, out_h, out_w]`, `(dy, dx)` pairs per tap
/// - `weight`: `[c_out, c_in / weight_groups, kh, kw]`
/// - returns `[batch, c_out, out_h, out_w]`
pub fn deform_conv2d_sampled(
    x: Tensor<4>,
    offset: Tensor<4>,
    weight: Tensor<4>,
    options: &DeformConvOptions<2>,
) -> Tensor<4> {
    let device = x.device();
    let [batch, c_in, in_h, in_w] = x.dims();
    let [c_out, c_per_wg, kh, kw] = weight.dims();
    let [_, _, out_h, out_w] = offset.dims();
    let (og, wg) = (options.offset_groups, options.weight_groups);
    let (taps, pixels) = (kh * kw, out_h * out_w);
    let c_per_og = c_in / og;

    // Sample positions, laid out [batch, pixel, tap, offset group].
    let offset = offset
        .reshape([batch, og, taps, 2, pixels])
        .permute([0, 4, 2, 1, 3]); // [b, p, k, g, 2]
    let off_h = offset
        .clone()
        .narrow(4, 0, 1)
        .reshape([batch, pixels, taps, og]);
    let off_w = offset.narrow(4, 1, 1).reshape([batch, pixels, taps, og]);
    let (base_h, base_w) = tap_bases(options, [kh, kw], [out_h, out_w]);
    let base =
        |v: Vec<f32>| Tensor::<1>::from_floats(v.as_slice(), &device).reshape([1, pixels, taps, 1]);
    let h = off_h + base(base_h);
    let w = off_w + base(base_w);

    // Bilinear cells: the floor is a constant of the graph; the fractions carry the offset
    // gradient.
    let y0 = h.clone().detach().floor();
    let x0 = w.clone().detach().floor();
    let ly = h.clone() - y0.clone();
    let lx = w.clone() - x0.clone();
    let hy = ly.clone().neg().add_scalar(1.0);
    let hx = lx.clone().neg().add_scalar(1.0);
    let tap_inside = inside(h.detach(), in_h) * inside(w.detach(), in_w);

    let n = batch * pixels * taps * og;
    // Row index of (b, y, x, g) in the channels-last input [b·h·w·og, c / og].
    let batch_index = Tensor::<1, Int>::arange(0..batch as i64, &device)
        .reshape([batch, 1, 1, 1])
        .mul_scalar((in_h * in_w * og) as i64);
    let group_index = Tensor::<1, Int>::arange(0..og as i64, &device).reshape([1, 1, 1, og]);
    let corner = |y: Tensor<4>, x: Tensor<4>, weight: Tensor<4>| {
        let valid = inside(y.clone(), in_h) * inside(x.clone(), in_w) * tap_inside.clone();
        let yi = y.int().clamp(0, in_h as i64 - 1);
        let xi = x.int().clamp(0, in_w as i64 - 1);
        let row = (yi.mul_scalar(in_w as i64) + xi).mul_scalar(og as i64)
            + batch_index.clone()
            + group_index.clone();
        (row.reshape([n]), (weight * valid).reshape([n, 1]))
    };
    let y1 = y0.clone().add_scalar(1.0);
    let x1 = x0.clone().add_scalar(1.0);
    let corners = [
        corner(y0.clone(), x0.clone(), hy.clone() * hx.clone()),
        corner(y0, x1.clone(), hy * lx.clone()),
        corner(y1.clone(), x0, ly.clone() * hx),
        corner(y1, x1, ly * lx),
    ];
    let (rows, weights): (Vec<_>, Vec<_>) = corners.into_iter().unzip();
    let rows = Tensor::cat(rows, 0);
    let weights = Tensor::cat(weights, 0);

    let table = x
        .reshape([batch, og, c_per_og, in_h, in_w])
        .permute([0, 3, 4, 1, 2])
        .reshape([batch * in_h * in_w * og, c_per_og]);
    let columns = (table.select(0, rows) * weights)
        .reshape([4, n, c_per_og])
        .sum_dim(0)
        .reshape([batch, pixels, taps, wg, c_in / wg]) // channel = g·c_per_og + c
        .permute([0, 3, 1, 2, 4])
        .reshape([batch, wg, pixels, taps * c_per_wg]);

    // weight [c_out, c_per_wg, kh, kw] → [wg, taps·c_per_wg, c_out / wg], rows (tap, channel).
    let per_group = c_out / wg;
    let kernel = weight
        .reshape([wg, per_group, c_per_wg, taps])
        .permute([0, 3, 2, 1])
        .reshape([1, wg, taps * c_per_wg, per_group])
        .expand([batch, wg, taps * c_per_wg, per_group]);
    columns
        .matmul(kernel) // [b, wg, p, per_group]
        .swap_dims(2, 3)
        .reshape([batch, c_out, out_h, out_w])
}

/// 1 where `−1 < v < limit`, else 0: a tap inside the sampled band of an image `limit` long,
/// and, for the integer-valued corners of its cell, a row or column of the image.
fn inside(v: Tensor<4>, limit: usize) -> Tensor<4> {
    v.clone().greater_elem(-1.0).float() * v.lower_elem(limit as f32).float()
}

/// The undeformed sample position of every (output pixel, tap), `[pixel · taps]` row-major,
/// for rows and for columns.
fn tap_bases(
    options: &DeformConvOptions<2>,
    [kh, kw]: [usize; 2],
    [out_h, out_w]: [usize; 2],
) -> (Vec<f32>, Vec<f32>) {
    let (mut rows, mut cols) = (Vec::new(), Vec::new());
    for oh in 0..out_h {
        for ow in 0..out_w {
            for i in 0..kh {
                for j in 0..kw {
                    let r = oh * options.stride[0] + i * options.dilation[0];
                    let c = ow * options.stride[1] + j * options.dilation[1];
                    rows.push(r as f32 - options.padding[0] as f32);
                    cols.push(c as f32 - options.padding[1] as f32);
                }
            }
        }
    }
    (rows, cols)
}

#[cfg(test)]
mod tests {
    use burn::tensor::module::deform_conv2d;
    use burn::tensor::{Device, Distribution, Tensor};

    use super::*;

    /// Max |a − b| over max(1, max |b|).
    fn rel_err(a: Tensor<4>, b: Tensor<4>) -> f32 {
        let scale = b.clone().abs().max().into_scalar::<f32>().max(1.0);
        (a - b).abs().max().into_scalar::<f32>() / scale
    }

    struct Case {
        x: Tensor<4>,
        offset: Tensor<4>,
        weight: Tensor<4>,
        upstream: Tensor<4>,
        options: DeformConvOptions<2>,
    }

    /// Random input; offsets up to ±3 px, so that taps cross cells and leave the image.
    fn case(device: &Device, stride: usize, weight_groups: usize, offset_groups: usize) -> Case {
        let (b, c, h, w, c_out) = (2, 8, 6, 7, 12);
        let options =
            DeformConvOptions::new([stride; 2], [1, 1], [1, 1], weight_groups, offset_groups);
        let (oh, ow) = ((h + 2 - 3) / stride + 1, (w + 2 - 3) / stride + 1);
        let n = Distribution::Uniform(-1.0, 1.0);
        Case {
            x: Tensor::random([b, c, h, w], n, device),
            offset: Tensor::random(
                [b, 2 * offset_groups * 9, oh, ow],
                Distribution::Uniform(-3.0, 3.0),
                device,
            ),
            weight: Tensor::random([c_out, c / weight_groups, 3, 3], n, device),
            upstream: Tensor::random([b, c_out, oh, ow], n, device),
            options,
        }
    }

    #[test]
    fn forward_matches_burns_deform_conv2d() {
        let device = Device::flex();
        for (stride, wg, og) in [(1, 1, 1), (1, 4, 1), (1, 2, 2), (2, 4, 2)] {
            let c = case(&device, stride, wg, og);
            let ours =
                deform_conv2d_sampled(c.x.clone(), c.offset.clone(), c.weight.clone(), &c.options);
            let burns = deform_conv2d(c.x, c.offset, c.weight, None, None, c.options.clone());
            let err = rel_err(ours, burns);
            assert!(
                err < 1e-5,
                "stride {stride}, groups {wg}/{og}: rel err {err}"
            );
        }
    }

    #[test]
    fn gradients_match_burns_deform_conv2d_backward() {
        let device = Device::flex().autodiff();
        for (stride, wg, og) in [(1, 4, 1), (1, 2, 2), (2, 1, 1)] {
            let c = case(&device, stride, wg, og);
            let grads = |ours: bool| {
                let x = c.x.clone().detach().require_grad();
                let offset = c.offset.clone().detach().require_grad();
                let weight = c.weight.clone().detach().require_grad();
                let out = if ours {
                    deform_conv2d_sampled(x.clone(), offset.clone(), weight.clone(), &c.options)
                } else {
                    deform_conv2d(
                        x.clone(),
                        offset.clone(),
                        weight.clone(),
                        None,
                        None,
                        c.options.clone(),
                    )
                };
                let g = (out * c.upstream.clone()).sum().backward();
                [x, offset, weight].map(|t| t.grad(&g).expect("a gradient"))
            };
            let (ours, burns) = (grads(true), grads(false));
            for (name, (a, b)) in ["x", "offset", "weight"]
                .iter()
                .zip(ours.into_iter().zip(burns))
            {
                let err = rel_err(a, b);
                assert!(
                    err < 1e-4,
                    "stride {stride}, groups {wg}/{og}: d{name} rel err {err}"
                );
            }
        }
    }
}
