//! Load-time rewrites of burn modules into packed kernels: BatchNorm folded into the preceding
//! conv or deconv (`w' = w · γ/√(σ²+ε)`, `b' = (b − μ) · γ/√(σ²+ε) + β`), exact up to fp32
//! rounding.

use burn::nn::conv::{Conv2d, ConvTranspose2d};
use burn::nn::{BatchNorm, PaddingConfig2d};
use burn::tensor::Tensor;

use super::conv::{ConvGeometry, ConvGroup, PackedConv, PackedDeconv};
use crate::model::layers::ConvBn;

/// A tensor's values on the host.
pub fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("invariant: f32 weights")
}

/// The per-channel `(scale, shift)` of an inference BatchNorm: `y = x · scale + shift`.
pub fn bn_affine(bn: &BatchNorm) -> (Vec<f32>, Vec<f32>) {
    let gamma = host(bn.gamma.val());
    let beta = host(bn.beta.val());
    let mean = host(bn.running_mean.value());
    let var = host(bn.running_var.value());
    let scale: Vec<f32> = gamma
        .iter()
        .zip(&var)
        .map(|(&g, &v)| (f64::from(g) / (f64::from(v) + bn.epsilon).sqrt()) as f32)
        .collect();
    let shift = beta
        .iter()
        .zip(&mean)
        .zip(&scale)
        .map(|((&b, &m), &s)| b - m * s)
        .collect();
    (scale, shift)
}

/// The geometry of a burn conv.
///
/// # Panics
/// On `PaddingConfig2d::Same` (the model builds explicit paddings only).
pub fn geometry(conv: &Conv2d) -> ConvGeometry {
    let padding = match conv.padding {
        PaddingConfig2d::Explicit(t, l, b, r) => [t, l, b, r],
        PaddingConfig2d::Valid => [0; 4],
        PaddingConfig2d::Same => panic!("invariant: model convs use explicit padding"),
    };
    ConvGeometry {
        kernel: conv.kernel_size,
        stride: conv.stride,
        dilation: conv.dilation,
        padding,
    }
}

/// A conv's weights `[out, in/groups, kh, kw]` and bias, with `bn` folded in when given.
pub fn folded_weights(conv: &Conv2d, bn: Option<&BatchNorm>) -> (Vec<f32>, Vec<f32>) {
    let [out, _, _, _] = conv.weight.dims();
    let mut w = host(conv.weight.val());
    let mut b = conv
        .bias
        .as_ref()
        .map_or_else(|| vec![0.0; out], |b| host(b.val()));
    if let Some(bn) = bn {
        let (scale, shift) = bn_affine(bn);
        let per = w.len() / out;
        for (o, chunk) in w.chunks_mut(per).enumerate() {
            chunk.iter_mut().for_each(|v| *v *= scale[o]);
            b[o] = b[o] * scale[o] + shift[o];
        }
    }
    (w, b)
}

/// `act(bn(conv(x)))` as one packed conv.
pub fn conv(conv: &Conv2d, bn: Option<&BatchNorm>, relu: bool) -> PackedConv {
    let [out, in_g, _, _] = conv.weight.dims();
    let (w, b) = folded_weights(conv, bn);
    PackedConv::new(
        &w,
        Some(&b),
        in_g * conv.groups,
        out,
        conv.groups,
        geometry(conv),
        relu,
    )
}

/// A [`ConvBn`] as one packed conv.
pub fn conv_bn(c: &ConvBn, relu: bool) -> PackedConv {
    conv(&c.conv, Some(&c.bn), relu)
}

/// Convs that each read their own channel range of one input (`ci_start` per part; the
/// range is the conv's input width) as one conv with a group per part, outputs stacked in part
/// order, each part with its own ReLU flag. Parts reading the same range with the same flag
/// become one taller group (the head's branch convs on the shared map).
///
/// # Panics
/// If the convs differ in geometry or are grouped.
pub fn grouped(
    parts: &[(&Conv2d, Option<&BatchNorm>, bool, usize)],
    in_channels: usize,
) -> PackedConv {
    let geo = geometry(parts[0].0);
    let mut weights = Vec::new();
    let mut biases = Vec::new();
    let mut groups = Vec::new();
    let mut co_start = 0;
    for &(c, bn, relu, ci_start) in parts {
        let ci_len = c.weight.dims()[1];
        assert!(
            c.groups == 1 && geometry(c) == geo && ci_start + ci_len <= in_channels,
            "grouped convs share geometry and read inside the input"
        );
        let (w, b) = folded_weights(c, bn);
        let out = b.len();
        groups.push(ConvGroup {
            ci_start,
            ci_len,
            co_start,
            co_len: out,
            relu,
        });
        co_start += out;
        weights.extend(w);
        biases.extend(b);
    }
    merge_groups(&mut groups);
    PackedConv::from_groups(&weights, Some(&biases), in_channels, co_start, groups, geo)
}

/// Adjacent groups over the same input range with the same ReLU flag become one (a taller
/// gemm), since their weights are already stacked in order.
fn merge_groups(groups: &mut Vec<ConvGroup>) {
    let mut out: Vec<ConvGroup> = Vec::with_capacity(groups.len());
    for g in groups.drain(..) {
        match out.last_mut() {
            Some(last)
                if last.ci_start == g.ci_start
                    && last.ci_len == g.ci_len
                    && last.relu == g.relu
                    && last.co_start + last.co_len == g.co_start =>
            {
                last.co_len += g.co_len;
            }
            _ => out.push(g),
        }
    }
    *groups = out;
}

/// `act(bn(deconv(x)))` for a transposed conv with kernel = stride and no padding.
///
/// # Panics
/// If the deconv is grouped, dilated, padded or its kernel differs from its stride.
pub fn deconv(d: &ConvTranspose2d, bn: &BatchNorm, relu: bool) -> PackedDeconv {
    let [in_ch, out_per_group, k, k2] = d.weight.dims();
    assert!(
        d.groups == 1
            && k == k2
            && d.stride == [k, k]
            && d.dilation == [1, 1]
            && d.padding == [0, 0]
            && d.padding_out == [0, 0],
        "invariant: SECONDFPN deconvs have kernel = stride, no padding, one group"
    );
    let (scale, shift) = bn_affine(bn);
    let bias = match &d.bias {
        Some(b) => host(b.val())
            .iter()
            .zip(&scale)
            .zip(&shift)
            .map(|((&b, &s), &t)| b * s + t)
            .collect(),
        None => shift,
    };
    PackedDeconv::new(
        &host(d.weight.val()),
        &scale,
        bias,
        in_ch,
        out_per_group,
        k,
        relu,
    )
}
