//! Deformable conv (DCNv1, torchvision / mmcv semantics) for inference: each `(pixel, tap,
//! offset group)` computes its bilinear corners and weights once, every channel of the group
//! is sampled with them into a column block, and one gemm per weight group runs on it; bands
//! of pixels run in parallel.
//!
//! burn-flex's `deform_conv2d` re-derives the corners for every channel and calls gemm on the
//! whole map single-threaded; no crate offers a DCN over borrowed NCHW buffers.

use rayon::prelude::*;

use super::fmap::Fmap;

/// Output pixels per work unit.
const BAND: usize = 128;

/// A 3×3-style deformable conv (stride 1, "same" padding, dilation 1) ready for inference.
#[derive(Debug, Clone)]
pub struct PackedDcn {
    in_channels: usize,
    out_channels: usize,
    kernel: [usize; 2],
    groups: usize,
    offset_groups: usize,
    /// PyTorch layout `[out, in / groups, kh, kw]`: per group a row-major `[co_g][ci_g · taps]`.
    weight: Vec<f32>,
}

/// One tap's bilinear corners for one pixel: flat indices into a channel plane and weights
/// (zero where the corner is outside the image).
#[derive(Debug, Clone, Copy, Default)]
struct Corners {
    idx: [u32; 4],
    w: [f32; 4],
}

impl PackedDcn {
    /// Packs a DCN from its weights `[out, in / groups, kh, kw]`.
    ///
    /// # Panics
    /// If the weight length does not match.
    pub fn new(
        weight: Vec<f32>,
        in_channels: usize,
        out_channels: usize,
        kernel: [usize; 2],
        groups: usize,
        offset_groups: usize,
    ) -> Self {
        assert_eq!(
            weight.len(),
            out_channels * in_channels / groups * kernel[0] * kernel[1],
            "DCN weight length"
        );
        Self {
            in_channels,
            out_channels,
            kernel,
            groups,
            offset_groups,
            weight,
        }
    }

    /// `dcn(x, offset)`; `offset` is `[batch, 2 · offset_groups · taps, h, w]` with `(dy, dx)`
    /// per tap, as torchvision's.
    ///
    /// # Panics
    /// If the shapes do not match.
    pub fn forward(&self, x: &Fmap, offset: &Fmap) -> Fmap {
        let [kh, kw] = self.kernel;
        let taps = kh * kw;
        assert_eq!(x.channels, self.in_channels, "DCN input channels");
        assert_eq!(
            (offset.batch, offset.channels, offset.height, offset.width),
            (x.batch, 2 * self.offset_groups * taps, x.height, x.width),
            "DCN offset shape"
        );
        let (h, w) = (x.height, x.width);
        let plane = h * w;
        let mut out = Fmap::zeros(x.batch, self.out_channels, h, w);
        let (pad_h, pad_w) = ((kh / 2) as f32, (kw / 2) as f32);
        let per_offset_group = self.in_channels / self.offset_groups;
        let (ci_g, co_g) = (
            self.in_channels / self.groups,
            self.out_channels / self.groups,
        );
        let k_g = ci_g * taps;
        for b in 0..x.batch {
            let input = x.image(b);
            let offs = offset.image(b);
            let results: Vec<(usize, Vec<f32>)> = (0..plane)
                .step_by(BAND)
                .collect::<Vec<_>>()
                .into_par_iter()
                .map(|p0| {
                    let n = BAND.min(plane - p0);
                    let mut cols = vec![0.0f32; self.in_channels * taps * n];
                    let mut corners = vec![Corners::default(); n];
                    for og in 0..self.offset_groups {
                        for t in 0..taps {
                            let (ky, kx) = ((t / kw) as f32, (t % kw) as f32);
                            let oy = &offs[(og * 2 * taps + 2 * t) * plane + p0..][..n];
                            let ox = &offs[(og * 2 * taps + 2 * t + 1) * plane + p0..][..n];
                            for (i, c) in corners.iter_mut().enumerate() {
                                let p = p0 + i;
                                let y = (p / w) as f32 + ky - pad_h + oy[i];
                                let xx = (p % w) as f32 + kx - pad_w + ox[i];
                                *c = bilinear_corners(y, xx, h, w);
                            }
                            for c in og * per_offset_group..(og + 1) * per_offset_group {
                                let src = &input[c * plane..(c + 1) * plane];
                                let row = &mut cols[(c * taps + t) * n..(c * taps + t + 1) * n];
                                for (v, k) in row.iter_mut().zip(&corners) {
                                    *v = k.w[0] * src[k.idx[0] as usize]
                                        + k.w[1] * src[k.idx[1] as usize]
                                        + k.w[2] * src[k.idx[2] as usize]
                                        + k.w[3] * src[k.idx[3] as usize];
                                }
                            }
                        }
                    }
                    let mut acc = vec![0.0f32; self.out_channels * n];
                    for g in 0..self.groups {
                        // SAFETY: the extents stay inside the weight, the group's column rows
                        // and its output rows.
                        unsafe {
                            super::sgemm::sgemm(
                                [co_g, n, k_g],
                                acc.as_mut_ptr().add(g * co_g * n),
                                n,
                                false,
                                self.weight.as_ptr().add(g * co_g * k_g),
                                k_g,
                                cols.as_ptr().add(g * k_g * n),
                                n,
                            );
                        }
                    }
                    (p0, acc)
                })
                .collect();
            let dst = out.image_mut(b);
            for (p0, acc) in results {
                let n = acc.len() / self.out_channels;
                for (co, row) in acc.chunks_exact(n).enumerate() {
                    dst[co * plane + p0..co * plane + p0 + n].copy_from_slice(row);
                }
            }
        }
        out
    }
}

/// torchvision's `bilinear_interpolate` as corner indices and weights: zero outside
/// `(-1, h) × (-1, w)`, each corner outside the image dropped.
fn bilinear_corners(y: f32, x: f32, h: usize, w: usize) -> Corners {
    if y <= -1.0 || y >= h as f32 || x <= -1.0 || x >= w as f32 {
        return Corners::default();
    }
    let (y_low, x_low) = (y.floor(), x.floor());
    let (ly, lx) = (y - y_low, x - x_low);
    let (hy, hx) = (1.0 - ly, 1.0 - lx);
    let (yl, xl) = (y_low as isize, x_low as isize);
    let (yh, xh) = (yl + 1, xl + 1);
    let inside = |r: isize, c: isize| r >= 0 && c >= 0 && (r as usize) < h && (c as usize) < w;
    let mut out = Corners::default();
    for (k, (r, c, wt)) in [
        (yl, xl, hy * hx),
        (yl, xh, hy * lx),
        (yh, xl, ly * hx),
        (yh, xh, ly * lx),
    ]
    .into_iter()
    .enumerate()
    {
        if inside(r, c) {
            out.idx[k] = (r as usize * w + c as usize) as u32;
            out.w[k] = wt;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::module::deform_conv2d;
    use burn::tensor::ops::DeformConvOptions;
    use burn::tensor::{Device, Distribution, Tensor};

    #[test]
    fn matches_burns_deform_conv2d() {
        let device = Device::flex();
        let (c, co, h, w, groups, og) = (8, 6, 7, 9, 2, 2);
        let x: Tensor<4> = Tensor::random([2, c, h, w], Distribution::Normal(0.0, 1.0), &device);
        // Offsets of a few pixels, some sampling outside the image.
        let offset: Tensor<4> = Tensor::random(
            [2, 2 * og * 9, h, w],
            Distribution::Normal(0.0, 2.0),
            &device,
        );
        let weight: Tensor<4> = Tensor::random(
            [co, c / groups, 3, 3],
            Distribution::Normal(0.0, 1.0),
            &device,
        );
        let options = DeformConvOptions::new([1, 1], [1, 1], [1, 1], groups, og);
        let want = Fmap::from_tensor(deform_conv2d(
            x.clone(),
            offset.clone(),
            weight.clone(),
            None,
            None,
            options,
        ));
        let dcn = PackedDcn::new(
            weight.into_data().try_into_vec::<f32>().expect("f32"),
            c,
            co,
            [3, 3],
            groups,
            og,
        );
        let got = dcn.forward(&Fmap::from_tensor(x), &Fmap::from_tensor(offset));
        for (g, w) in got.data.iter().zip(&want.data) {
            assert!((g - w).abs() <= 1e-4 * (1.0 + w.abs()), "{g} vs {w}");
        }
    }
}
