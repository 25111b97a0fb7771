//! Inference convolution with its weights packed once: BatchNorm folded into weights and bias,
//! bias, residual add and ReLU applied in the epilogue, and no im2col for the wide layers.
//!
//! Three ways to run a conv, chosen at pack time from its shape:
//! - **pointwise** (1×1, stride 1, no padding): one gemm per band of pixels straight on the
//!   NCHW input;
//! - **shifted GEMM** (any kernel, stride and dilation, ≥ [`SHIFTED_MIN_CI`] input channels
//!   per group): the input is zero-padded once (and, for stride `s`, split into its `s × s`
//!   phase planes, so every tap reads a stride-1 plane); output rows are computed "wide"
//!   (`row · plane_width + col`), which turns each tap into a contiguous shift of the plane, so
//!   each tap is one gemm over a band of output rows, accumulated in a scratch block that stays
//!   in cache; the epilogue then drops the wide columns;
//! - **im2col** (few input channels per group, e.g. the 3-channel stem): columns built per
//!   band of output rows, one gemm with `K = ci · kh · kw`.
//!
//! Bands run in parallel on rayon, each gemm single-threaded. Groups may be uneven (the head's
//! merged branch convs: every branch its own input range, output range and channel counts).
//!
//! The `gemm` crate does the inner products (runtime-dispatched AVX2 / AVX-512 kernels); the
//! layout tricks live here because no crate offers an NCHW conv over borrowed buffers.

use rayon::prelude::*;

use super::fmap::Fmap;
use super::shared::SendPtr;
use super::winograd::WinogradWeights;

/// Fewer input channels per group than this use im2col (one gemm with a deep `K`) instead of
/// one shallow gemm per tap, whose output block is re-read once per tap.
pub const SHIFTED_MIN_CI: usize = 128;

/// One group of a conv: output channels `co_start..co_start+co_len` read input channels
/// `ci_start..ci_start+ci_len`.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvGroup {
    /// First input channel.
    pub ci_start: usize,
    /// Input channels.
    pub ci_len: usize,
    /// First output channel.
    pub co_start: usize,
    /// Output channels.
    pub co_len: usize,
    /// Whether the epilogue applies ReLU to this group's outputs.
    pub relu: bool,
}

/// The geometry of a 2-D convolution (square stride, dilation and padding per axis).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvGeometry {
    /// Kernel `[kh, kw]`.
    pub kernel: [usize; 2],
    /// Stride `[sh, sw]`.
    pub stride: [usize; 2],
    /// Dilation `[dh, dw]`.
    pub dilation: [usize; 2],
    /// Zero padding `[top, left, bottom, right]`.
    pub padding: [usize; 4],
}

impl ConvGeometry {
    /// Output `(rows, cols)` for an input of `(h, w)`.
    pub fn output_size(&self, h: usize, w: usize) -> (usize, usize) {
        let span = |n: usize, pad: usize, k: usize, d: usize, s: usize| {
            let full = n + pad;
            let reach = d * (k - 1) + 1;
            if full < reach {
                0
            } else {
                (full - reach) / s + 1
            }
        };
        (
            span(
                h,
                self.padding[0] + self.padding[2],
                self.kernel[0],
                self.dilation[0],
                self.stride[0],
            ),
            span(
                w,
                self.padding[1] + self.padding[3],
                self.kernel[1],
                self.dilation[1],
                self.stride[1],
            ),
        )
    }

    fn taps(&self) -> usize {
        self.kernel[0] * self.kernel[1]
    }

    fn is_pointwise(&self) -> bool {
        self.kernel == [1, 1] && self.stride == [1, 1] && self.padding == [0; 4]
    }
}

/// How a packed conv runs (chosen from its shape at pack time).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConvStrategy {
    /// 1×1 stride 1: one gemm on the input.
    Pointwise,
    /// One gemm per tap on the padded, phase-split input.
    Shifted,
    /// Column buffer per band, one gemm.
    Im2col,
    /// At most [`DIRECT_MAX_CO`] outputs per group, stride 1: a register-tiled direct conv.
    Direct,
    /// 3×3, stride 1, undilated, one group, enough channels ([`WINOGRAD_MIN_HARMONIC`]):
    /// Winograd F(2×2, 3×3).
    Winograd,
}

/// Winograd pays when `ci · co / (ci + co)` reaches this: the multiplies it saves grow with
/// `ci · co` per pixel, its transforms with `ci + co` (measured on R50 448×768: the head's
/// 64 → 2304 conv and every ≥ 128-channel block gain, 64×64 convs lose).
pub const WINOGRAD_MIN_HARMONIC: usize = 60;

/// A convolution ready for inference: weights packed per group and tap, bias folded.
#[derive(Debug, Clone)]
pub struct PackedConv {
    in_channels: usize,
    out_channels: usize,
    geometry: ConvGeometry,
    groups: Vec<ConvGroup>,
    /// Per group, row-major. Shifted / pointwise: `[tap][co][ci]`; im2col / direct:
    /// `[co][ci][tap]`.
    weights: Vec<Vec<f32>>,
    bias: Vec<f32>,
    strategy: ConvStrategy,
    winograd: Option<WinogradWeights>,
}

impl PackedConv {
    /// Packs a conv from PyTorch-layout weights `[out, in_per_group, kh, kw]` (one uniform group
    /// split) with an optional per-output bias and ReLU.
    ///
    /// # Panics
    /// If the weight length does not match the shape.
    pub fn new(
        weight: &[f32],
        bias: Option<&[f32]>,
        in_channels: usize,
        out_channels: usize,
        groups: usize,
        geometry: ConvGeometry,
        relu: bool,
    ) -> Self {
        let (ci_g, co_g) = (in_channels / groups, out_channels / groups);
        let table: Vec<ConvGroup> = (0..groups)
            .map(|g| ConvGroup {
                ci_start: g * ci_g,
                ci_len: ci_g,
                co_start: g * co_g,
                co_len: co_g,
                relu,
            })
            .collect();
        Self::from_groups(weight, bias, in_channels, out_channels, table, geometry)
    }

    /// Packs a conv with an explicit group table; `weight` holds each group's
    /// `[co_len, ci_len, kh, kw]` block in group order.
    ///
    /// # Panics
    /// If the weight length does not match the table.
    pub fn from_groups(
        weight: &[f32],
        bias: Option<&[f32]>,
        in_channels: usize,
        out_channels: usize,
        groups: Vec<ConvGroup>,
        geometry: ConvGeometry,
    ) -> Self {
        let taps = geometry.taps();
        let expected: usize = groups.iter().map(|g| g.co_len * g.ci_len * taps).sum();
        assert_eq!(weight.len(), expected, "conv weight length");
        let min_ci = groups.iter().map(|g| g.ci_len).min().unwrap_or(0);
        let max_co = groups.iter().map(|g| g.co_len).max().unwrap_or(0);
        let winograd_shape = geometry.kernel == [3, 3]
            && geometry.stride == [1, 1]
            && geometry.dilation == [1, 1]
            && geometry.padding.iter().all(|&p| p <= 2)
            && groups.len() == 1
            && min_ci * max_co >= WINOGRAD_MIN_HARMONIC * (min_ci + max_co);
        let strategy = if geometry.is_pointwise() {
            ConvStrategy::Pointwise
        } else if winograd_shape {
            ConvStrategy::Winograd
        } else if max_co <= DIRECT_MAX_CO && geometry.stride == [1, 1] {
            ConvStrategy::Direct
        } else if min_ci >= SHIFTED_MIN_CI {
            ConvStrategy::Shifted
        } else {
            ConvStrategy::Im2col
        };
        let mut offset = 0;
        let weights: Vec<Vec<f32>> = groups
            .iter()
            .map(|g| {
                let n = g.co_len * g.ci_len * taps;
                let w = &weight[offset..offset + n];
                offset += n;
                match strategy {
                    ConvStrategy::Im2col | ConvStrategy::Direct | ConvStrategy::Winograd => {
                        w.to_vec()
                    }
                    _ => {
                        let mut packed = vec![0.0; n];
                        for co in 0..g.co_len {
                            for ci in 0..g.ci_len {
                                for t in 0..taps {
                                    packed[(t * g.co_len + co) * g.ci_len + ci] =
                                        w[(co * g.ci_len + ci) * taps + t];
                                }
                            }
                        }
                        packed
                    }
                }
            })
            .collect();
        let winograd = (strategy == ConvStrategy::Winograd)
            .then(|| WinogradWeights::new(&weights[0], in_channels, out_channels));
        Self {
            in_channels,
            out_channels,
            geometry,
            groups,
            weights,
            bias: bias.map_or_else(|| vec![0.0; out_channels], <[f32]>::to_vec),
            strategy,
            winograd,
        }
    }

    /// The strategy picked for this conv's shape.
    pub fn strategy(&self) -> ConvStrategy {
        self.strategy
    }

    /// Output channels.
    pub fn out_channels(&self) -> usize {
        self.out_channels
    }

    /// The folded bias.
    pub fn bias(&self) -> &[f32] {
        &self.bias
    }

    /// `epilogue(conv(x) + bias [+ residual])`.
    ///
    /// # Panics
    /// If `x` has the wrong channel count or `residual` the wrong shape.
    pub fn forward(&self, x: &Fmap, residual: Option<&Fmap>) -> Fmap {
        self.forward_with_bias(x, residual, &self.bias)
    }

    /// [`forward`](Self::forward) with a bias supplied per call (per image: `batch · out`
    /// values, or `out` shared by all images), e.g. ASPP's image-pool branch folded in.
    ///
    /// # Panics
    /// As [`forward`](Self::forward), or if `bias` has neither length.
    pub fn forward_with_bias(&self, x: &Fmap, residual: Option<&Fmap>, bias: &[f32]) -> Fmap {
        assert_eq!(x.channels, self.in_channels, "conv input channels");
        let (ho, wo) = self.geometry.output_size(x.height, x.width);
        let mut out = Fmap::zeros(x.batch, self.out_channels, ho, wo);
        if let Some(r) = residual {
            assert_eq!(
                (r.batch, r.channels, r.height, r.width),
                (x.batch, self.out_channels, ho, wo),
                "residual shape"
            );
        }
        assert!(
            bias.len() == self.out_channels || bias.len() == x.batch * self.out_channels,
            "bias length"
        );
        if ho == 0 || wo == 0 {
            return out;
        }
        for b in 0..x.batch {
            let bias_b = if bias.len() == self.out_channels {
                bias
            } else {
                &bias[b * self.out_channels..(b + 1) * self.out_channels]
            };
            let res = residual.map(|r| r.image(b));
            let input = x.image(b);
            let dst = out.image_mut(b);
            match self.strategy {
                ConvStrategy::Pointwise => self.run_pointwise(input, x.plane(), dst, res, bias_b),
                ConvStrategy::Shifted => {
                    self.run_shifted(input, x.height, x.width, dst, ho, wo, res, bias_b)
                }
                ConvStrategy::Im2col => {
                    self.run_im2col(input, x.height, x.width, dst, ho, wo, res, bias_b)
                }
                ConvStrategy::Direct => {
                    self.run_direct(input, x.height, x.width, dst, ho, wo, res, bias_b)
                }
                ConvStrategy::Winograd => {
                    let wino = self
                        .winograd
                        .as_ref()
                        .expect("invariant: Winograd weights packed with the strategy");
                    let dst_ptr = SendPtr(dst.as_mut_ptr());
                    let relu = self.groups[0].relu;
                    let epilogue = |vals: &[f32], off: usize, co: usize| {
                        Self::epilogue(
                            vals,
                            dst_ptr,
                            off,
                            bias_b[co],
                            res.map(|r| &r[off..off + vals.len()]),
                            relu,
                        )
                    };
                    wino.run(
                        input,
                        [x.height, x.width],
                        [self.geometry.padding[0], self.geometry.padding[1]],
                        [ho, wo],
                        &epilogue,
                    );
                }
            }
        }
        out
    }

    /// Work units `(group, co range, row range)`: enough of them for every thread, each with a
    /// scratch block of a few hundred KiB.
    fn units(&self, rows: usize, row_len: usize) -> Vec<(usize, usize, usize, usize, usize)> {
        let threads = rayon::current_num_threads().max(1);
        let total_co: usize = self.groups.iter().map(|g| g.co_len).sum();
        let mut units = Vec::new();
        for (gi, g) in self.groups.iter().enumerate() {
            let target = (65_536 / g.co_len.max(1)).clamp(256, 16_384);
            let mut band = (target / row_len.max(1)).max(1);
            // Split the rows so the whole conv offers a few units per thread.
            let share = (g.co_len * threads * 3).div_ceil(total_co.max(1)).max(1);
            band = band.min(rows.div_ceil(share)).max(1);
            let bands = rows.div_ceil(band);
            let co_chunks = if bands * self.groups.len() < 2 * threads && g.co_len >= 64 {
                (2 * threads).div_ceil(bands).min(g.co_len / 32)
            } else {
                1
            };
            let co_step = g.co_len.div_ceil(co_chunks.max(1));
            for r0 in (0..rows).step_by(band) {
                for c0 in (0..g.co_len).step_by(co_step) {
                    units.push((gi, c0, co_step.min(g.co_len - c0), r0, band.min(rows - r0)));
                }
            }
        }
        units
    }

    /// The epilogue for one block: `dst[co][p] = act(acc[co][p] + bias[co] + res[co][p])`.
    fn epilogue(
        acc: &[f32],
        dst: SendPtr,
        dst_offset: usize,
        bias: f32,
        res: Option<&[f32]>,
        relu: bool,
    ) {
        // SAFETY: the caller's unit owns dst[dst_offset .. dst_offset + acc.len()].
        let out = unsafe { std::slice::from_raw_parts_mut(dst.get().add(dst_offset), acc.len()) };
        match (res, relu) {
            (Some(r), true) => {
                for ((o, &a), &rv) in out.iter_mut().zip(acc).zip(r) {
                    *o = (a + bias + rv).max(0.0);
                }
            }
            (Some(r), false) => {
                for ((o, &a), &rv) in out.iter_mut().zip(acc).zip(r) {
                    *o = a + bias + rv;
                }
            }
            (None, true) => {
                for (o, &a) in out.iter_mut().zip(acc) {
                    *o = (a + bias).max(0.0);
                }
            }
            (None, false) => {
                for (o, &a) in out.iter_mut().zip(acc) {
                    *o = a + bias;
                }
            }
        }
    }

    fn run_pointwise(
        &self,
        input: &[f32],
        plane: usize,
        dst: &mut [f32],
        res: Option<&[f32]>,
        bias: &[f32],
    ) {
        let units = self.units(plane, 1);
        let dst_ptr = SendPtr(dst.as_mut_ptr());
        units.par_iter().for_each(|&(gi, c0, cn, p0, pn)| {
            let g = &self.groups[gi];
            let w = &self.weights[gi][c0 * g.ci_len..];
            let mut acc = vec![0.0f32; cn * pn];
            // SAFETY: all strides and extents stay inside `w`, `input` and `acc`.
            unsafe {
                super::sgemm::sgemm(
                    [cn, pn, g.ci_len],
                    acc.as_mut_ptr(),
                    pn,
                    false,
                    w.as_ptr(),
                    g.ci_len,
                    input.as_ptr().add(g.ci_start * plane + p0),
                    plane,
                );
            }
            for c in 0..cn {
                let co = g.co_start + c0 + c;
                let off = co * plane + p0;
                Self::epilogue(
                    &acc[c * pn..(c + 1) * pn],
                    dst_ptr,
                    off,
                    bias[co],
                    res.map(|r| &r[off..off + pn]),
                    g.relu,
                );
            }
        });
    }

    #[allow(clippy::too_many_arguments)]
    fn run_shifted(
        &self,
        input: &[f32],
        h: usize,
        w: usize,
        dst: &mut [f32],
        ho: usize,
        wo: usize,
        res: Option<&[f32]>,
        bias: &[f32],
    ) {
        let planes = PhasePlanes::build(input, self.in_channels, h, w, &self.geometry);
        let wq = planes.pitch;
        let units = self.units(ho, wq);
        let dst_ptr = SendPtr(dst.as_mut_ptr());
        let out_plane = ho * wo;
        units.par_iter().for_each(|&(gi, c0, cn, r0, rn)| {
            let g = &self.groups[gi];
            let wts = &self.weights[gi];
            let n = rn * wq;
            let mut acc = vec![0.0f32; cn * n];
            for (t, &tap) in planes.taps.iter().enumerate() {
                let lhs = &wts[(t * g.co_len + c0) * g.ci_len..];
                let rhs_start = tap + g.ci_start * planes.chan_len + r0 * wq;
                debug_assert!(
                    rhs_start + (g.ci_len - 1) * planes.chan_len + n <= planes.data.len(),
                    "shifted read inside the planes"
                );
                // SAFETY: the read stays inside the planes (a spare row per channel plane),
                // the write inside `acc`.
                unsafe {
                    super::sgemm::sgemm(
                        [cn, n, g.ci_len],
                        acc.as_mut_ptr(),
                        n,
                        t > 0,
                        lhs.as_ptr(),
                        g.ci_len,
                        planes.data.as_ptr().add(rhs_start),
                        planes.chan_len,
                    );
                }
            }
            for c in 0..cn {
                let co = g.co_start + c0 + c;
                for i in 0..rn {
                    let off = co * out_plane + (r0 + i) * wo;
                    let a = &acc[c * n + i * wq..c * n + i * wq + wo];
                    Self::epilogue(
                        a,
                        dst_ptr,
                        off,
                        bias[co],
                        res.map(|r| &r[off..off + wo]),
                        g.relu,
                    );
                }
            }
        });
    }

    /// Im2col from the phase planes: every column row is a copy of a plane row (no per-element
    /// index arithmetic), then one gemm with `K = ci · taps` per band.
    #[allow(clippy::too_many_arguments)]
    fn run_im2col(
        &self,
        input: &[f32],
        h: usize,
        w: usize,
        dst: &mut [f32],
        ho: usize,
        wo: usize,
        res: Option<&[f32]>,
        bias: &[f32],
    ) {
        let planes = PhasePlanes::build(input, self.in_channels, h, w, &self.geometry);
        let taps = planes.taps.len();
        let wq = planes.pitch;
        let units = self.units(ho, wo);
        let dst_ptr = SendPtr(dst.as_mut_ptr());
        let out_plane = ho * wo;
        units.par_iter().for_each(|&(gi, c0, cn, r0, rn)| {
            let g = &self.groups[gi];
            let k = g.ci_len * taps;
            let n = rn * wo;
            let mut cols = vec![0.0f32; k * n];
            for ci in 0..g.ci_len {
                let chan = (g.ci_start + ci) * planes.chan_len;
                for (t, &tap) in planes.taps.iter().enumerate() {
                    let row_k = &mut cols[(ci * taps + t) * n..(ci * taps + t + 1) * n];
                    for (i, out) in row_k.chunks_exact_mut(wo).enumerate() {
                        let start = tap + chan + (r0 + i) * wq;
                        out.copy_from_slice(&planes.data[start..start + wo]);
                    }
                }
            }
            let mut acc = vec![0.0f32; cn * n];
            let lhs = &self.weights[gi][c0 * k..];
            // SAFETY: all extents stay inside `lhs`, `cols` and `acc`.
            unsafe {
                super::sgemm::sgemm(
                    [cn, n, k],
                    acc.as_mut_ptr(),
                    n,
                    false,
                    lhs.as_ptr(),
                    k,
                    cols.as_ptr(),
                    n,
                );
            }
            for c in 0..cn {
                let co = g.co_start + c0 + c;
                let off = co * out_plane + r0 * wo;
                Self::epilogue(
                    &acc[c * n..(c + 1) * n],
                    dst_ptr,
                    off,
                    bias[co],
                    res.map(|r| &r[off..off + n]),
                    g.relu,
                );
            }
        });
    }

    /// Groups of at most [`DIRECT_MAX_CO`] outputs (the head's last convs), stride 1: a
    /// register-tiled direct conv straight on the unpadded input, each input value loaded once
    /// for all of its group's outputs (a gemm with 1–3 columns wastes most of its kernel, and
    /// padding a 2304-channel input costs more than the conv).
    #[allow(clippy::too_many_arguments)]
    fn run_direct(
        &self,
        input: &[f32],
        h: usize,
        w: usize,
        dst: &mut [f32],
        ho: usize,
        wo: usize,
        res: Option<&[f32]>,
        bias: &[f32],
    ) {
        let geo = &self.geometry;
        let threads = rayon::current_num_threads().max(1);
        let band = ho.div_ceil(threads * 4).max(1);
        let units: Vec<(usize, usize)> = (0..self.groups.len())
            .flat_map(|g| (0..ho).step_by(band).map(move |r0| (g, r0)))
            .collect();
        let dst_ptr = SendPtr(dst.as_mut_ptr());
        let out_plane = ho * wo;
        let taps: Vec<(isize, isize)> = (0..geo.kernel[0])
            .flat_map(|a| (0..geo.kernel[1]).map(move |b| (a, b)))
            .map(|(a, b)| {
                (
                    (a * geo.dilation[0]) as isize - geo.padding[0] as isize,
                    (b * geo.dilation[1]) as isize - geo.padding[1] as isize,
                )
            })
            .collect();
        units.par_iter().for_each(|&(gi, r0)| {
            let g = &self.groups[gi];
            let x = &input[g.ci_start * h * w..(g.ci_start + g.ci_len) * h * w];
            let stride = direct::row_stride(wo);
            let mut acc = vec![0.0f32; DIRECT_ROWS * g.co_len * stride];
            for i0 in (r0..(r0 + band).min(ho)).step_by(DIRECT_ROWS) {
                let rn = DIRECT_ROWS.min((r0 + band).min(ho) - i0);
                direct::output_rows(
                    x,
                    [g.ci_len, h, w],
                    [i0, rn],
                    &taps,
                    &self.weights[gi],
                    g.co_len,
                    wo,
                    &mut acc,
                );
                for r in 0..rn {
                    for c in 0..g.co_len {
                        let co = g.co_start + c;
                        let off = co * out_plane + (i0 + r) * wo;
                        let a = &acc[(r * g.co_len + c) * stride..][..wo];
                        Self::epilogue(
                            a,
                            dst_ptr,
                            off,
                            bias[co],
                            res.map(|r| &r[off..off + wo]),
                            g.relu,
                        );
                    }
                }
            }
        });
    }
}

/// Outputs per group up to which [`ConvStrategy::Direct`] is used.
pub const DIRECT_MAX_CO: usize = 4;
/// Row rounding of the direct kernel's accumulators (its register tiles are 64 pixels).
const DIRECT_TILE: usize = 128;
/// Output rows the direct kernel accumulates per pass over the input channels: the loop runs
/// channel by channel (each channel's rows contiguous, so power-of-two planes cannot map every
/// channel onto the same cache sets) with the rows' accumulators in L1.
const DIRECT_ROWS: usize = 8;

/// The input of a conv zero-padded once and, for stride `s`, split into its `s × s` phase planes
/// (plane `(py, px)` holds padded rows `py, py+s, …` and columns `px, px+s, …`), so that every
/// tap reads a stride-1 plane: output `(h, w)` of tap `t` is `data[taps[t] + c · chan_len +
/// h · pitch + w]`.
struct PhasePlanes {
    data: Vec<f32>,
    /// Values per channel plane (its rows, one spare row, times the pitch).
    chan_len: usize,
    /// Values per plane row.
    pitch: usize,
    /// Offset of every tap's channel-0 read, in kernel order.
    taps: Vec<usize>,
}

impl PhasePlanes {
    fn build(input: &[f32], channels: usize, h: usize, w: usize, geo: &ConvGeometry) -> Self {
        let [sh, sw] = geo.stride;
        let [kh, kw] = geo.kernel;
        let [dh, dw] = geo.dilation;
        let (hp, wp) = (
            h + geo.padding[0] + geo.padding[2],
            w + geo.padding[1] + geo.padding[3],
        );
        let (hq, wq) = (hp.div_ceil(sh), wp.div_ceil(sw));
        // One spare row: a wide row's read runs past the plane's last row by < wq values.
        let chan_len = (hq + 1) * wq;
        let mut used = vec![false; sh * sw];
        for a in 0..kh {
            for b in 0..kw {
                used[((a * dh) % sh) * sw + (b * dw) % sw] = true;
            }
        }
        let phase_len = channels * chan_len;
        let mut data = super::fmap::zeroed(phase_len * sh * sw);
        let (pt, pl) = (geo.padding[0], geo.padding[1]);
        data[..phase_len * sh * sw]
            .par_chunks_mut(chan_len)
            .enumerate()
            .for_each(|(idx, plane)| {
                let (phase, c) = (idx / channels, idx % channels);
                if !used[phase] {
                    return;
                }
                let (py, px) = (phase / sw, phase % sw);
                let src = &input[c * h * w..(c + 1) * h * w];
                for i in 0..hq {
                    let r = i * sh + py;
                    if r < pt || r - pt >= h {
                        continue;
                    }
                    let row = &src[(r - pt) * w..(r - pt + 1) * w];
                    let out_row = &mut plane[i * wq..(i + 1) * wq];
                    if sw == 1 {
                        out_row[pl..pl + w].copy_from_slice(row);
                    } else {
                        // Columns j with pl ≤ j·sw + px < pl + w.
                        let first = (pl.saturating_sub(px)).div_ceil(sw);
                        for (j, o) in out_row.iter_mut().enumerate().skip(first) {
                            let col = j * sw + px - pl;
                            if col >= w {
                                break;
                            }
                            *o = row[col];
                        }
                    }
                }
            });
        let taps = (0..kh)
            .flat_map(|a| (0..kw).map(move |b| (a, b)))
            .map(|(a, b)| {
                let (r, q) = (a * dh, b * dw);
                let phase = (r % sh) * sw + q % sw;
                phase * phase_len + (r / sh) * wq + q / sw
            })
            .collect();
        Self {
            data,
            chan_len,
            pitch: wq,
            taps,
        }
    }
}

/// The direct kernel's inner loops, compiled for AVX-512 and AVX2+FMA and picked at run time.
mod direct {
    use super::DIRECT_TILE;

    /// Values per accumulator row: the output width rounded to whole widest tiles, plus one
    /// tile of slack (a tile at the last interior column may run past the row).
    pub fn row_stride(wo: usize) -> usize {
        wo.next_multiple_of(DIRECT_TILE) + DIRECT_TILE
    }

    /// Output rows `i0 .. i0 + rn` of a stride-1 conv with `co ≤ 4` outputs:
    /// `acc[r][c][j] = Σ_{ci, tap} w[c][ci][tap] · x[ci][i0 + r + dy][j + dx]` (zero outside the
    /// input) for `j < wo`; `acc` is `[rows][co][row_stride(wo)]`.
    #[allow(clippy::too_many_arguments)]
    pub fn output_rows(
        x: &[f32],
        dims: [usize; 3],
        rows: [usize; 2],
        taps: &[(isize, isize)],
        wts: &[f32],
        co: usize,
        wo: usize,
        acc: &mut [f32],
    ) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has AVX-512F.
                return unsafe { rows_avx512(x, dims, rows, taps, wts, co, wo, acc) };
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                // SAFETY: the CPU has AVX2 and FMA.
                return unsafe { rows_avx2(x, dims, rows, taps, wts, co, wo, acc) };
            }
        }
        dispatch::<false>(x, dims, rows, taps, wts, co, wo, acc);
    }

    /// An entry point compiled with `$features` (the same kernel, vectorised for them).
    macro_rules! entry_point {
        ($name:ident, $features:literal) => {
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = $features)]
            #[allow(clippy::too_many_arguments)]
            unsafe fn $name(
                x: &[f32],
                dims: [usize; 3],
                rows: [usize; 2],
                taps: &[(isize, isize)],
                wts: &[f32],
                co: usize,
                wo: usize,
                acc: &mut [f32],
            ) {
                dispatch::<true>(x, dims, rows, taps, wts, co, wo, acc);
            }
        };
    }
    entry_point!(rows_avx512, "avx512f,fma");
    entry_point!(rows_avx2, "avx2,fma");

    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn dispatch<const FMA: bool>(
        x: &[f32],
        dims: [usize; 3],
        rows: [usize; 2],
        taps: &[(isize, isize)],
        wts: &[f32],
        co: usize,
        wo: usize,
        acc: &mut [f32],
    ) {
        match co {
            1 => tiles::<1, FMA, 64>(x, dims, rows, taps, wts, wo, acc),
            2 => tiles::<2, FMA, 64>(x, dims, rows, taps, wts, wo, acc),
            3 => tiles::<3, FMA, 64>(x, dims, rows, taps, wts, wo, acc),
            4 => tiles::<4, FMA, 64>(x, dims, rows, taps, wts, wo, acc),
            _ => unreachable!("the direct strategy is chosen for at most 4 outputs"),
        }
    }

    #[inline(always)]
    fn fma<const FMA: bool>(a: f32, v: f32, w: f32) -> f32 {
        if FMA { v.mul_add(w, a) } else { a + v * w }
    }

    #[inline(always)]
    fn tiles<const C: usize, const FMA: bool, const T: usize>(
        x: &[f32],
        [ci, h, w]: [usize; 3],
        [i0, rn]: [usize; 2],
        taps: &[(isize, isize)],
        wts: &[f32],
        wo: usize,
        acc: &mut [f32],
    ) {
        let nt = taps.len();
        let k = ci * nt;
        let stride = row_stride(wo);
        let plane = h * w;
        acc[..rn * C * stride].fill(0.0);
        // Per output row, the taps whose input row exists, with their offset in a plane.
        let valid: Vec<Vec<(usize, isize, isize)>> = (0..rn)
            .map(|r| {
                taps.iter()
                    .enumerate()
                    .filter_map(|(t, &(dy, dx))| {
                        let y = (i0 + r) as isize + dy;
                        (y >= 0 && y < h as isize).then_some((t, y * w as isize + dx, dx))
                    })
                    .collect()
            })
            .collect();
        let dx_min = taps.iter().map(|t| t.1).min().unwrap_or(0);
        let dx_max = taps.iter().map(|t| t.1).max().unwrap_or(0);
        // Columns where every tap reads inside its row; the rest one by one.
        let lo = ((-dx_min).max(0) as usize).min(wo);
        let hi = (w as isize - dx_max).clamp(lo as isize, wo as isize) as usize;
        let max_off = valid.iter().flatten().map(|v| v.1).max().unwrap_or(0);
        let mut wc = vec![[0.0f32; C]; nt];
        for c_in in 0..ci {
            let chan = (c_in * plane) as isize;
            for (t, wt) in wc.iter_mut().enumerate() {
                for (c, v) in wt.iter_mut().enumerate() {
                    *v = wts[c * k + c_in * nt + t];
                }
            }
            for (r, row_taps) in valid.iter().enumerate() {
                let acc_r = &mut acc[r * C * stride..(r + 1) * C * stride];
                let mut j0 = lo;
                while j0 < hi {
                    let n = T.min(hi - j0);
                    // A whole tile may read past its row (into the next, discarded), never
                    // past the buffer: the last rows of the last channel go column by column.
                    if chan + max_off + (j0 + T) as isize > x.len() as isize {
                        break;
                    }
                    let mut tile = [[0.0f32; T]; C];
                    for (c, t) in tile.iter_mut().enumerate() {
                        t.copy_from_slice(&acc_r[c * stride + j0..c * stride + j0 + T]);
                    }
                    let origin = x.as_ptr().wrapping_offset(chan + j0 as isize);
                    for &(t, off, _) in row_taps {
                        // SAFETY: `chan + off + j0 + T ≤ x.len()` (checked above for the
                        // largest offset) and `chan + off + j0 ≥ 0` (j0 ≥ −dx, the row exists).
                        let xs = unsafe { &*(origin.offset(off) as *const [f32; T]) };
                        let wt = &wc[t];
                        for (c, a) in tile.iter_mut().enumerate() {
                            let wv = wt[c];
                            for (a, &v) in a.iter_mut().zip(xs) {
                                *a = fma::<FMA>(*a, v, wv);
                            }
                        }
                    }
                    for (c, t) in tile.iter().enumerate() {
                        acc_r[c * stride + j0..c * stride + j0 + n].copy_from_slice(&t[..n]);
                    }
                    j0 += n;
                }
                for j in (0..lo).chain(j0.max(lo)..wo) {
                    for &(t, off, dx) in row_taps {
                        let q = j as isize + dx;
                        if q < 0 || q >= w as isize {
                            continue;
                        }
                        let v = x[(chan + off + j as isize) as usize];
                        for c in 0..C {
                            acc_r[c * stride + j] = fma::<FMA>(acc_r[c * stride + j], v, wc[t][c]);
                        }
                    }
                }
            }
        }
    }
}

/// A transposed conv whose kernel equals its stride (SECONDFPN's upsampling deblocks): every
/// input pixel writes its own `s × s` block, so it is one gemm and a scatter.
#[derive(Debug, Clone)]
pub struct PackedDeconv {
    in_channels: usize,
    out_channels: usize,
    stride: usize,
    /// `[(co, a, b)][ci]` row-major.
    weights: Vec<f32>,
    bias: Vec<f32>,
    relu: bool,
}

impl PackedDeconv {
    /// Packs PyTorch-layout weights `[in, out, s, s]` (scaled per output channel by `scale`)
    /// with a bias per output channel.
    ///
    /// # Panics
    /// If the weight length does not match.
    pub fn new(
        weight: &[f32],
        scale: &[f32],
        bias: Vec<f32>,
        in_channels: usize,
        out_channels: usize,
        stride: usize,
        relu: bool,
    ) -> Self {
        let ss = stride * stride;
        assert_eq!(
            weight.len(),
            in_channels * out_channels * ss,
            "deconv weight"
        );
        let mut weights = vec![0.0; weight.len()];
        for ci in 0..in_channels {
            for co in 0..out_channels {
                for t in 0..ss {
                    weights[(co * ss + t) * in_channels + ci] =
                        weight[(ci * out_channels + co) * ss + t] * scale[co];
                }
            }
        }
        Self {
            in_channels,
            out_channels,
            stride,
            weights,
            bias,
            relu,
        }
    }

    /// `act(deconv(x) + bias)`.
    ///
    /// # Panics
    /// If `x` has the wrong channel count.
    pub fn forward(&self, x: &Fmap) -> Fmap {
        assert_eq!(x.channels, self.in_channels, "deconv input channels");
        let s = self.stride;
        let (h, w) = (x.height, x.width);
        let (ho, wo) = (h * s, w * s);
        let mut out = Fmap::zeros(x.batch, self.out_channels, ho, wo);
        let m = self.out_channels * s * s;
        let plane = h * w;
        let threads = rayon::current_num_threads().max(1);
        let band = h.div_ceil(threads * 2).max(1);
        for b in 0..x.batch {
            let input = x.image(b);
            let dst = SendPtr(out.image_mut(b).as_mut_ptr());
            let bands: Vec<usize> = (0..h).step_by(band).collect();
            bands.par_iter().for_each(|&r0| {
                let rn = band.min(h - r0);
                let n = rn * w;
                let mut acc = vec![0.0f32; m * n];
                // SAFETY: extents inside `weights`, `input` and `acc`.
                unsafe {
                    super::sgemm::sgemm(
                        [m, n, self.in_channels],
                        acc.as_mut_ptr(),
                        n,
                        false,
                        self.weights.as_ptr(),
                        self.in_channels,
                        input.as_ptr().add(r0 * w),
                        plane,
                    );
                }
                for co in 0..self.out_channels {
                    for a in 0..s {
                        for bb in 0..s {
                            let row = &acc[((co * s + a) * s + bb) * n..][..n];
                            for i in 0..rn {
                                let y = (r0 + i) * s + a;
                                for j in 0..w {
                                    let mut v = row[i * w + j] + self.bias[co];
                                    if self.relu {
                                        v = v.max(0.0);
                                    }
                                    // SAFETY: rows r0..r0+rn of the output belong to this band.
                                    unsafe {
                                        *dst.get().add((co * ho + y) * wo + j * s + bb) = v;
                                    }
                                }
                            }
                        }
                    }
                }
            });
        }
        out
    }
}

/// 2-D max pooling (square kernel, stride and padding; padding never wins, as PyTorch's).
pub fn max_pool2d(x: &Fmap, kernel: usize, stride: usize, padding: usize) -> Fmap {
    let (h, w) = (x.height, x.width);
    let ho = (h + 2 * padding - kernel) / stride + 1;
    let wo = (w + 2 * padding - kernel) / stride + 1;
    let mut out = Fmap::zeros(x.batch, x.channels, ho, wo);
    out.data
        .par_chunks_mut(ho * wo)
        .zip(x.data.par_chunks(h * w))
        .for_each(|(dst, src)| {
            for i in 0..ho {
                let y0 = (i * stride) as isize - padding as isize;
                for j in 0..wo {
                    let x0 = (j * stride) as isize - padding as isize;
                    let mut best = f32::NEG_INFINITY;
                    for a in 0..kernel as isize {
                        let y = y0 + a;
                        if y < 0 || y >= h as isize {
                            continue;
                        }
                        let row = &src[y as usize * w..(y as usize + 1) * w];
                        for b in 0..kernel as isize {
                            let xx = x0 + b;
                            if xx >= 0 && xx < w as isize {
                                best = best.max(row[xx as usize]);
                            }
                        }
                    }
                    dst[i * wo + j] = best;
                }
            }
        });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Direct conv of one image, PyTorch semantics (weights `[out, in/groups, kh, kw]`).
    #[allow(clippy::too_many_arguments)]
    fn reference(
        x: &[f32],
        ci: usize,
        h: usize,
        w: usize,
        wt: &[f32],
        bias: &[f32],
        co: usize,
        groups: usize,
        g: ConvGeometry,
    ) -> (Vec<f32>, usize, usize) {
        let (ho, wo) = g.output_size(h, w);
        let (ci_g, co_g) = (ci / groups, co / groups);
        let [kh, kw] = g.kernel;
        let mut y = vec![0.0; co * ho * wo];
        for o in 0..co {
            let grp = o / co_g;
            for i in 0..ho {
                for j in 0..wo {
                    let mut acc = f64::from(bias[o]);
                    for c in 0..ci_g {
                        for a in 0..kh {
                            for b in 0..kw {
                                let r = (i * g.stride[0] + a * g.dilation[0]) as isize
                                    - g.padding[0] as isize;
                                let q = (j * g.stride[1] + b * g.dilation[1]) as isize
                                    - g.padding[1] as isize;
                                if r >= 0 && q >= 0 && (r as usize) < h && (q as usize) < w {
                                    let xi = ((grp * ci_g + c) * h + r as usize) * w + q as usize;
                                    let wi = ((o * ci_g + c) * kh + a) * kw + b;
                                    acc += f64::from(wt[wi]) * f64::from(x[xi]);
                                }
                            }
                        }
                    }
                    y[(o * ho + i) * wo + j] = acc as f32;
                }
            }
        }
        (y, ho, wo)
    }

    fn values(n: usize, seed: usize) -> Vec<f32> {
        (0..n)
            .map(|i| (((i * 7919 + seed * 104_729) % 2003) as f32 / 1001.5) - 1.0)
            .collect()
    }

    fn check(
        ci: usize,
        co: usize,
        groups: usize,
        h: usize,
        w: usize,
        g: ConvGeometry,
        strategy: ConvStrategy,
    ) {
        let wt = values(co * ci / groups * g.kernel[0] * g.kernel[1], 1);
        let bias = values(co, 2);
        let x = values(2 * ci * h * w, 3);
        let res = {
            let (ho, wo) = g.output_size(h, w);
            Fmap {
                batch: 2,
                channels: co,
                height: ho,
                width: wo,
                data: values(2 * co * ho * wo, 4),
            }
        };
        let conv = PackedConv::new(&wt, Some(&bias), ci, co, groups, g, true);
        assert_eq!(conv.strategy(), strategy, "ci {ci} co {co}");
        let input = Fmap {
            batch: 2,
            channels: ci,
            height: h,
            width: w,
            data: x.clone(),
        };
        let got = conv.forward(&input, Some(&res));
        for b in 0..2 {
            let (want, ho, wo) = reference(
                &x[b * ci * h * w..(b + 1) * ci * h * w],
                ci,
                h,
                w,
                &wt,
                &bias,
                co,
                groups,
                g,
            );
            assert_eq!((got.height, got.width), (ho, wo));
            for (k, (&gv, &wv)) in got.image(b).iter().zip(&want).enumerate() {
                let wv = (wv + res.image(b)[k]).max(0.0);
                assert!(
                    (gv - wv).abs() <= 1e-4 * (1.0 + wv.abs()),
                    "{:?} ci {ci} co {co} at {k}: {gv} vs {wv}",
                    conv.strategy()
                );
            }
        }
    }

    fn geo(k: usize, s: usize, d: usize, p: usize) -> ConvGeometry {
        ConvGeometry {
            kernel: [k, k],
            stride: [s, s],
            dilation: [d, d],
            padding: [p; 4],
        }
    }

    #[test]
    fn every_strategy_matches_the_direct_conv() {
        let cases = [
            (20, 24, 1, 9, 13, geo(1, 1, 1, 0), ConvStrategy::Pointwise),
            (128, 8, 1, 9, 13, geo(3, 1, 1, 1), ConvStrategy::Shifted),
            (128, 8, 1, 11, 10, geo(3, 1, 3, 3), ConvStrategy::Shifted), // dilated
            (128, 12, 1, 11, 13, geo(3, 2, 1, 1), ConvStrategy::Shifted), // stride 2, odd sizes
            (128, 12, 1, 10, 12, geo(1, 2, 1, 0), ConvStrategy::Shifted), // phase (0, 0) only
            (20, 24, 1, 9, 13, geo(3, 1, 1, 1), ConvStrategy::Im2col),
            (3, 10, 1, 17, 15, geo(7, 2, 1, 3), ConvStrategy::Im2col), // the stem
            (32, 64, 2, 7, 9, geo(3, 1, 1, 1), ConvStrategy::Im2col),  // groups
            (16, 12, 1, 11, 13, geo(3, 2, 1, 1), ConvStrategy::Im2col), // stride 2
            (4, 6, 2, 7, 9, geo(3, 1, 2, 2), ConvStrategy::Direct),    // groups, dilated
            (16, 4, 1, 11, 13, geo(3, 2, 1, 1), ConvStrategy::Im2col), // few outputs, stride 2
            (40, 3, 1, 37, 45, geo(3, 1, 1, 1), ConvStrategy::Direct), // several tiles
            (160, 160, 1, 9, 13, geo(3, 1, 1, 1), ConvStrategy::Winograd), // odd sizes
            (64, 64, 1, 9, 13, geo(3, 1, 1, 1), ConvStrategy::Im2col), // too few channels
            (192, 160, 1, 40, 34, geo(3, 1, 1, 1), ConvStrategy::Winograd), // bands split tile rows
        ];
        for (ci, co, groups, h, w, g, strategy) in cases {
            check(ci, co, groups, h, w, g, strategy);
        }
    }

    #[test]
    fn uneven_groups_read_and_write_their_own_ranges() {
        let g = geo(3, 1, 1, 1);
        let (h, w) = (6, 7);
        let groups = vec![
            ConvGroup {
                ci_start: 0,
                ci_len: 16,
                co_start: 0,
                co_len: 2,
                relu: false,
            },
            ConvGroup {
                ci_start: 16,
                ci_len: 16,
                co_start: 2,
                co_len: 1,
                relu: true,
            },
        ];
        let w0 = values(2 * 16 * 9, 5);
        let w1 = values(16 * 9, 6);
        let bias = values(3, 7);
        let x = values(32 * h * w, 8);
        let conv = PackedConv::from_groups(
            &[w0.clone(), w1.clone()].concat(),
            Some(&bias),
            32,
            3,
            groups,
            g,
        );
        let got = conv.forward(
            &Fmap {
                batch: 1,
                channels: 32,
                height: h,
                width: w,
                data: x.clone(),
            },
            None,
        );
        let (a, _, _) = reference(&x[..16 * h * w], 16, h, w, &w0, &bias[..2], 2, 1, g);
        let (b, _, _) = reference(&x[16 * h * w..], 16, h, w, &w1, &bias[2..], 1, 1, g);
        let want: Vec<f32> = a
            .into_iter()
            .chain(b.into_iter().map(|v| v.max(0.0)))
            .collect();
        for (gv, wv) in got.data.iter().zip(&want) {
            assert!((gv - wv).abs() <= 1e-4 * (1.0 + wv.abs()), "{gv} vs {wv}");
        }
    }

    #[test]
    fn deconv_and_max_pool_match_direct_loops() {
        let (ci, co, s, h, w) = (5, 3, 2, 4, 3);
        let wt = values(ci * co * s * s, 9);
        let scale = vec![0.5, 1.0, 2.0];
        let bias = vec![0.1, -0.2, 0.3];
        let x = values(ci * h * w, 10);
        let input = Fmap {
            batch: 1,
            channels: ci,
            height: h,
            width: w,
            data: x.clone(),
        };
        let got = PackedDeconv::new(&wt, &scale, bias.clone(), ci, co, s, false).forward(&input);
        for o in 0..co {
            for y in 0..h * s {
                for xx in 0..w * s {
                    let (i, a, j, b) = (y / s, y % s, xx / s, xx % s);
                    let mut acc = 0.0;
                    for c in 0..ci {
                        acc += wt[((c * co + o) * s + a) * s + b] * x[(c * h + i) * w + j];
                    }
                    let want = acc * scale[o] + bias[o];
                    let gv = got.data[(o * h * s + y) * w * s + xx];
                    assert!((gv - want).abs() < 1e-5, "{gv} vs {want}");
                }
            }
        }
        let pooled = max_pool2d(&input, 3, 2, 1);
        assert_eq!((pooled.height, pooled.width), (2, 2));
        for c in 0..ci {
            for i in 0..2usize {
                for j in 0..2usize {
                    let mut want = f32::NEG_INFINITY;
                    for y in (2 * i).saturating_sub(1)..(2 * i + 2).min(h) {
                        for xx in (2 * j).saturating_sub(1)..(2 * j + 2).min(w) {
                            want = want.max(x[(c * h + y) * w + xx]);
                        }
                    }
                    assert_eq!(pooled.data[(c * 2 + i) * 2 + j], want);
                }
            }
        }
    }
}
