//! Winograd F(2×2, 3×3) for 3×3 stride-1 undilated convs: 16 gemms of `[co × ci] · [ci ×
//! tiles]` on transformed 4×4 input patches replace 36 multiply-adds per 2×2 output block by
//! 16 (2.25× fewer), the transforms costing `O((ci + co) · pixels)`.
//!
//! Lavin & Gray, "Fast Algorithms for Convolutional Neural Networks", CVPR 2016
//! (arXiv:1509.09308). With `d` the 4×4 input patch, `g` the 3×3 kernel:
//! `Y = Aᵀ [(G g Gᵀ) ⊙ (Bᵀ d B)] A`, with
//! `Bᵀ = [1 0 −1 0; 0 1 1 0; 0 −1 1 0; 0 1 0 −1]`, `G = [1 0 0; ½ ½ ½; ½ −½ ½; 0 0 1]`,
//! `Aᵀ = [1 1 1 0; 0 1 −1 −1]`. Its fp32 error is a few ulps above the direct conv's (the
//! transforms only add, subtract and halve).
//!
//! Eager PyTorch on the CPU does not use it (oneDNN's Winograd is opt-in); no crate offers it
//! over borrowed NCHW buffers.

use rayon::prelude::*;

/// Tiles per gemm column block.
const TILE_BAND: usize = 256;
/// Output channels per gemm row block.
const CO_BLOCK: usize = 256;

/// The weights of a 3×3 conv transformed once: `u[ξ][co][ci]` for the 16 positions ξ of the
/// 4×4 transformed tile.
#[derive(Debug, Clone)]
pub struct WinogradWeights {
    in_channels: usize,
    out_channels: usize,
    u: Vec<f32>,
}

impl WinogradWeights {
    /// Transforms PyTorch-layout weights `[co, ci, 3, 3]` (`G g Gᵀ`, in f64).
    ///
    /// # Panics
    /// If the weight length does not match.
    #[allow(clippy::needless_range_loop)] // the transforms index rows and columns together
    pub fn new(weight: &[f32], in_channels: usize, out_channels: usize) -> Self {
        assert_eq!(
            weight.len(),
            out_channels * in_channels * 9,
            "3×3 weight length"
        );
        let mut u = vec![0.0f32; 16 * out_channels * in_channels];
        for co in 0..out_channels {
            for ci in 0..in_channels {
                let g = &weight[(co * in_channels + ci) * 9..][..9];
                let g = |r: usize, c: usize| f64::from(g[r * 3 + c]);
                // G g: 4×3.
                let mut gg = [[0.0f64; 3]; 4];
                for c in 0..3 {
                    gg[0][c] = g(0, c);
                    gg[1][c] = 0.5 * (g(0, c) + g(1, c) + g(2, c));
                    gg[2][c] = 0.5 * (g(0, c) - g(1, c) + g(2, c));
                    gg[3][c] = g(2, c);
                }
                // (G g) Gᵀ: 4×4.
                for (r, row) in gg.iter().enumerate() {
                    let t = [
                        row[0],
                        0.5 * (row[0] + row[1] + row[2]),
                        0.5 * (row[0] - row[1] + row[2]),
                        row[2],
                    ];
                    for (c, v) in t.into_iter().enumerate() {
                        u[((r * 4 + c) * out_channels + co) * in_channels + ci] = v as f32;
                    }
                }
            }
        }
        Self {
            in_channels,
            out_channels,
            u,
        }
    }

    /// `act(conv(x) + bias [+ residual])` for one image `[ci, h, w]` into `dst` `[co, ho, wo]`,
    /// padding `[top, left]` (the output size comes from the caller's geometry).
    ///
    /// `epilogue(values, dst_offset, co)` is called with each finished output run.
    #[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
    pub fn run(
        &self,
        input: &[f32],
        [h, w]: [usize; 2],
        [pt, pl]: [usize; 2],
        [ho, wo]: [usize; 2],
        epilogue: &(dyn Fn(&[f32], usize, usize) + Sync),
    ) {
        let (th, tw) = (ho.div_ceil(2), wo.div_ceil(2));
        let tiles = th * tw;
        let ci = self.in_channels;
        // V[ξ][ci][tile], built channel by channel in parallel, a tile row at a time on
        // contiguous vectors (the patch columns split into even and odd).
        let mut v = super::fmap::zeroed(16 * ci * tiles);
        let v_ptr = super::shared::SharedMut::new(&mut v);
        (0..ci).into_par_iter().for_each(|c| {
            let src = &input[c * h * w..(c + 1) * h * w];
            let pw = 2 * tw + 2;
            // Even and odd columns of padded rows 2·ty … 2·ty + 3, one more than tw each.
            let mut even = [
                vec![0.0f32; tw + 1],
                vec![0.0f32; tw + 1],
                vec![0.0f32; tw + 1],
                vec![0.0f32; tw + 1],
            ];
            let mut odd = even.clone();
            let mut padded = vec![0.0f32; pw];
            // bd[q][r]: row r of Bᵀ d for patch column q.
            let mut bd = vec![
                [
                    vec![0.0f32; tw],
                    vec![0.0f32; tw],
                    vec![0.0f32; tw],
                    vec![0.0f32; tw]
                ];
                4
            ];
            for ty in 0..th {
                for r in 0..4 {
                    padded.fill(0.0);
                    let y = (2 * ty + r) as isize - pt as isize;
                    if y >= 0 && (y as usize) < h {
                        let n = w.min(pw - pl);
                        padded[pl..pl + n]
                            .copy_from_slice(&src[y as usize * w..y as usize * w + n]);
                    }
                    for k in 0..=tw {
                        even[r][k] = padded[2 * k];
                        odd[r][k] = padded[2 * k + 1];
                    }
                }
                // Column q of the patch for every tile: even[k], odd[k], even[k+1], odd[k+1].
                let col = |r: usize, q: usize| -> &[f32] {
                    match q {
                        0 => &even[r][..tw],
                        1 => &odd[r][..tw],
                        2 => &even[r][1..],
                        _ => &odd[r][1..],
                    }
                };
                // Bᵀ d, per patch column q, as vectors over the tiles.
                for q in 0..4 {
                    let (d0, d1, d2, d3) = (col(0, q), col(1, q), col(2, q), col(3, q));
                    let [b0, b1, b2, b3] = &mut bd[q];
                    for k in 0..tw {
                        b0[k] = d0[k] - d2[k];
                        b1[k] = d1[k] + d2[k];
                        b2[k] = d2[k] - d1[k];
                        b3[k] = d1[k] - d3[k];
                    }
                }
                // (Bᵀ d) B: row r of the product from the four columns.
                for r in 0..4 {
                    let (c0, c1, c2, c3) = (&bd[0][r], &bd[1][r], &bd[2][r], &bd[3][r]);
                    let at = |q: usize| ((r * 4 + q) * ci + c) * tiles + ty * tw;
                    // SAFETY: channel `c` owns its rows `[ξ][c][..]` of V.
                    let (o0, o1, o2, o3) = unsafe {
                        (
                            v_ptr.slice_mut(at(0), tw),
                            v_ptr.slice_mut(at(1), tw),
                            v_ptr.slice_mut(at(2), tw),
                            v_ptr.slice_mut(at(3), tw),
                        )
                    };
                    for k in 0..tw {
                        o0[k] = c0[k] - c2[k];
                        o1[k] = c1[k] + c2[k];
                        o2[k] = c2[k] - c1[k];
                        o3[k] = c1[k] - c3[k];
                    }
                }
            }
        });
        let co = self.out_channels;
        let units: Vec<(usize, usize)> = (0..tiles)
            .step_by(TILE_BAND)
            .flat_map(|t0| (0..co).step_by(CO_BLOCK).map(move |c0| (t0, c0)))
            .collect();
        units.par_iter().for_each(|&(t0, c0)| {
            let (tn, cn) = (TILE_BAND.min(tiles - t0), CO_BLOCK.min(co - c0));
            let mut m = vec![0.0f32; 16 * cn * tn];
            for xi in 0..16 {
                // SAFETY: extents inside U's ξ block, V's ξ block and `m`.
                unsafe {
                    super::sgemm::sgemm(
                        [cn, tn, ci],
                        m.as_mut_ptr().add(xi * cn * tn),
                        tn,
                        false,
                        self.u.as_ptr().add((xi * co + c0) * ci),
                        ci,
                        v.as_ptr().add(xi * ci * tiles + t0),
                        tiles,
                    );
                }
            }
            // Aᵀ M A per (co, run of tiles in one tile row), on vectors over the tiles.
            let mut s0 = [
                vec![0.0f32; tw],
                vec![0.0f32; tw],
                vec![0.0f32; tw],
                vec![0.0f32; tw],
            ];
            let mut s1 = s0.clone();
            let mut rows = [vec![0.0f32; 2 * tw], vec![0.0f32; 2 * tw]];
            for c in 0..cn {
                let mut t = t0;
                while t < t0 + tn {
                    let ty = t / tw;
                    let row_end = ((ty + 1) * tw).min(t0 + tn);
                    let len = row_end - t;
                    let at = |xi: usize| &m[(xi * cn + c) * tn + t - t0..][..len];
                    for q in 0..4 {
                        let (m0, m1, m2, m3) = (at(q), at(4 + q), at(8 + q), at(12 + q));
                        for k in 0..len {
                            s0[q][k] = m0[k] + m1[k] + m2[k];
                            s1[q][k] = m1[k] - m2[k] - m3[k];
                        }
                    }
                    for (r, sr) in [&s0, &s1].into_iter().enumerate() {
                        for k in 0..len {
                            rows[r][2 * k] = sr[0][k] + sr[1][k] + sr[2][k];
                            rows[r][2 * k + 1] = sr[1][k] - sr[2][k] - sr[3][k];
                        }
                    }
                    let x0 = 2 * (t - ty * tw);
                    let x1 = (x0 + 2 * len).min(wo);
                    for (r, row) in rows.iter().enumerate() {
                        let y = 2 * ty + r;
                        if y < ho {
                            epilogue(&row[..x1 - x0], (c0 + c) * ho * wo + y * wo + x0, c0 + c);
                        }
                    }
                    t = row_end;
                }
            }
        });
    }
}
