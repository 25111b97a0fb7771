//! Height-probability × context voxel pooling through a [`LiftTable`].
//!
//! Official BEVHeight lifts every frustum point `(bin, row, col)` to
//! `prob[bin, row, col] · context[:, row, col]` and sums the points of each BEV cell (a plain
//! sum, rows = y, columns = x). The full `D × fH × fW × C` tensor is never built here: the kept
//! points are first compressed to unique `(cell, pixel)` pairs (the bins of one pixel that land
//! in the same cell share one context vector), so
//!
//! ```text
//! w[pair]      = Σ_{points p of pair} prob[p]                      (scalar per pair)
//! bev[cell, :] = Σ_{pairs q of cell}  w[q] · context[:, pixel(q)]
//! ```
//! Both sums are `select_assign(…, IndexingUpdateOp::Add)` scatters.

use burn::tensor::{Device, IndexingUpdateOp, Int, Tensor, TensorData};

use crate::geometry::LiftTable;

/// Device-resident index tensors derived from a [`LiftTable`] for [`voxel_pool`].
#[derive(Debug, Clone)]
pub struct PoolIndex {
    /// Flat frustum index `bin·fH·fW + row·fW + col` of each kept point, `[K]`.
    pub points: Tensor<1, Int>,
    /// Pair id of each kept point, `[K]`.
    pub point_pair: Tensor<1, Int>,
    /// Pixel `row·fW + col` of each pair, `[P]`.
    pub pair_pixel: Tensor<1, Int>,
    /// BEV cell `y·nx + x` of each pair, `[P]`.
    pub pair_cell: Tensor<1, Int>,
    /// Number of kept points `K`.
    pub num_points: usize,
    /// Number of `(cell, pixel)` pairs `P`.
    pub num_pairs: usize,
    /// Frustum `(D, fH, fW)`.
    pub frustum: (usize, usize, usize),
    /// BEV `(ny, nx)`.
    pub grid: (usize, usize),
}

impl PoolIndex {
    /// Compresses a lift table into `(cell, pixel)` pairs and uploads the indices.
    pub fn new(table: &LiftTable, device: &Device) -> Self {
        let shape = table.frustum;
        let mut pairs: Vec<(u32, u32)> = Vec::new(); // (cell, pixel)
        let mut point_pair = Vec::with_capacity(table.kept());
        // Within one cell run, group equal pixels; the run is short, so a local sort suffices.
        for run in table.interval_starts.windows(2) {
            let (start, end) = (run[0] as usize, run[1] as usize);
            let cell = table.cell_index[start];
            let mut local: Vec<(u32, usize)> = (start..end)
                .map(|k| (shape.pixel_of(table.point_index[k] as usize) as u32, k))
                .collect();
            local.sort_unstable();
            let mut ids = vec![0i64; end - start];
            let mut last = None;
            for (pixel, k) in local {
                if last != Some(pixel) {
                    pairs.push((cell, pixel));
                    last = Some(pixel);
                }
                ids[k - start] = (pairs.len() - 1) as i64;
            }
            point_pair.extend(ids);
        }
        let k = table.kept();
        let p = pairs.len();
        let ints =
            |v: Vec<i64>, n: usize| Tensor::<1, Int>::from_data(TensorData::new(v, [n]), device);
        Self {
            points: ints(table.point_index.iter().map(|&i| i as i64).collect(), k),
            point_pair: ints(point_pair, k),
            pair_pixel: ints(pairs.iter().map(|&(_, px)| px as i64).collect(), p),
            pair_cell: ints(pairs.iter().map(|&(c, _)| c as i64).collect(), p),
            num_points: k,
            num_pairs: p,
            frustum: (shape.bins, shape.rows, shape.cols),
            grid: (table.ny, table.nx),
        }
    }
}

/// Sums `prob ⊗ context` of every kept frustum point into its BEV cell.
///
/// # Shapes
/// - `prob`: `[batch, D, fH, fW]` height-bin probabilities
/// - `context`: `[batch, C, fH, fW]`
/// - output: `[batch, C, ny, nx]`
///
/// # Panics
/// If the tensor sizes disagree with the index's frustum.
pub fn voxel_pool(prob: Tensor<4>, context: Tensor<4>, index: &PoolIndex) -> Tensor<4> {
    let [batch, d, fh, fw] = prob.dims();
    let [_, c, _, _] = context.dims();
    assert_eq!(
        (d, fh, fw),
        index.frustum,
        "height probabilities do not match the lift table"
    );
    assert_eq!(
        context.dims()[2..],
        [fh, fw],
        "context does not match the lift table"
    );
    let (ny, nx) = index.grid;
    let device = prob.device();
    let outs = (0..batch)
        .map(|b| {
            if index.num_points == 0 {
                return Tensor::zeros([1, c, ny, nx], &device);
            }
            let p = prob.clone().narrow(0, b, 1).reshape([d * fh * fw]);
            let w = Tensor::<1>::zeros([index.num_pairs], &device).select_assign(
                0,
                index.point_pair.clone(),
                p.select(0, index.points.clone()),
                IndexingUpdateOp::Add,
            ); // [P]
            let ctx = context
                .clone()
                .narrow(0, b, 1)
                .reshape([c, fh * fw])
                .swap_dims(0, 1); // [fH·fW, C]
            let vals = ctx.select(0, index.pair_pixel.clone())
                * w.unsqueeze_dim::<2>(1).expand([index.num_pairs, c]); // [P, C]
            Tensor::<2>::zeros([ny * nx, c], &device)
                .select_assign(0, index.pair_cell.clone(), vals, IndexingUpdateOp::Add) // [ny·nx, C]
                .swap_dims(0, 1)
                .reshape([1, c, ny, nx])
        })
        .collect();
    Tensor::cat(outs, 0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::FrustumShape;

    /// Dense reference: loop over every frustum point.
    fn dense(
        prob: &[f32],
        ctx: &[f32],
        cells: &[Option<u32>],
        shape: FrustumShape,
        c: usize,
        n: usize,
    ) -> Vec<f32> {
        let px = shape.rows * shape.cols;
        let mut out = vec![0.0; c * n];
        for (flat, cell) in cells.iter().enumerate() {
            if let Some(cell) = cell {
                let pixel = flat % px;
                for ch in 0..c {
                    out[ch * n + *cell as usize] += prob[flat] * ctx[ch * px + pixel];
                }
            }
        }
        out
    }

    #[test]
    fn voxel_pool_matches_dense_sum() {
        let device = Device::flex();
        let shape = FrustumShape {
            bins: 3,
            rows: 2,
            cols: 2,
        };
        let (nx, ny, c) = (3, 2, 2);
        // Bins of pixel 0 share cell 4 (compressed into one pair), one point dropped.
        let cells = [
            Some(4),
            Some(1),
            None,
            Some(5),
            Some(4),
            Some(1),
            Some(0),
            Some(5),
            Some(4),
            Some(2),
            Some(0),
            Some(5),
        ];
        let table = LiftTable::from_cells(shape, nx, ny, cells);
        let index = PoolIndex::new(&table, &device);
        assert_eq!(index.num_points, 11);
        assert!(index.num_pairs < 11, "pairs compress bins of one pixel");
        let prob: Vec<f32> = (0..12).map(|i| 0.1 + i as f32 * 0.05).collect();
        let ctx: Vec<f32> = (0..8).map(|i| 1.0 - i as f32 * 0.3).collect();
        let p = Tensor::<4>::from_data(TensorData::new(prob.clone(), [1, 3, 2, 2]), &device);
        let x = Tensor::<4>::from_data(TensorData::new(ctx.clone(), [1, c, 2, 2]), &device);
        let got = voxel_pool(p, x, &index)
            .into_data()
            .try_into_vec::<f32>()
            .expect("f32");
        let want = dense(&prob, &ctx, &cells, shape, c, nx * ny);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-6, "{got:?} vs {want:?}");
        }
    }
}
