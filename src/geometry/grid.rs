//! The BEV grid: bounds, cell size and the official truncation-toward-zero indexing.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// One axis of the grid: `[lower, upper)` in steps of `step` metres (official `x_bound` etc.).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Axis {
    /// Lower bound, metres.
    pub lower: f64,
    /// Upper bound, metres.
    pub upper: f64,
    /// Cell size, metres.
    pub step: f64,
}

impl Axis {
    /// An axis from `[lower, upper, step]`, the official config layout.
    pub fn new(lower: f64, upper: f64, step: f64) -> Self {
        Self { lower, upper, step }
    }

    /// Number of cells: `int((upper − lower) / step)` as the official `voxel_num`.
    pub fn cells(&self) -> usize {
        ((self.upper - self.lower) / self.step) as usize
    }

    /// Cell index of a coordinate by the official rule `int((v − lower) / step)`: truncation
    /// toward zero, so values in `(lower − step, lower)` map to cell 0 and are kept. Returns
    /// `None` outside `[0, cells)` and for non-finite values (Rust would cast NaN to 0).
    pub fn index(&self, v: f64) -> Option<usize> {
        let scaled = (v - self.lower) / self.step;
        if !scaled.is_finite() {
            return None;
        }
        let i = scaled.trunc();
        if i < 0.0 || i >= self.cells() as f64 {
            None
        } else {
            Some(i as usize)
        }
    }

    /// Centre coordinate of cell `i`.
    pub fn centre(&self, i: usize) -> f64 {
        self.lower + self.step * (i as f64 + 0.5)
    }
}

/// An axis with its derived constants precomputed, for the per-point hot loop.
#[derive(Debug, Clone, Copy)]
pub struct AxisIndexer {
    lower: f64,
    inv_step: f64,
    cells: f64,
}

impl AxisIndexer {
    /// Precomputes `1 / step` and the cell count.
    pub fn new(axis: &Axis) -> Self {
        Self {
            lower: axis.lower,
            inv_step: 1.0 / axis.step,
            cells: axis.cells() as f64,
        }
    }

    /// See [`Axis::index`]; `(v − lower)·(1/step)`, truncated toward zero.
    #[inline]
    pub fn index(&self, v: f64) -> Option<usize> {
        let scaled = (v - self.lower) * self.inv_step;
        // trunc(s) ∈ [0, cells) ⇔ s ∈ (−1, cells); NaN fails both comparisons. The cast
        // truncates toward zero (and saturates the (−1, 0) band to 0), like the official int().
        if scaled > -1.0 && scaled < self.cells {
            Some(scaled as usize)
        } else {
            None
        }
    }
}

/// A grid with its derived constants precomputed, for the per-point hot loop.
#[derive(Debug, Clone, Copy)]
pub struct GridIndexer {
    x: AxisIndexer,
    y: AxisIndexer,
    z: AxisIndexer,
    nx: usize,
}

impl GridIndexer {
    /// The flat BEV cell `iy·nx + ix` of a road-frame point, or `None` if dropped.
    #[inline]
    pub fn cell_of(&self, p: &Vector3<f64>) -> Option<u32> {
        let ix = self.x.index(p.x)?;
        let iy = self.y.index(p.y)?;
        self.z.index(p.z)?;
        Some((iy * self.nx + ix) as u32)
    }
}

/// The voxel grid the lift pools into; z has one cell in BEVHeight, so the output is 2-D.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BevGrid {
    /// x (forward) axis: BEV columns.
    pub x: Axis,
    /// y (left) axis: BEV rows.
    pub y: Axis,
    /// z (up) axis.
    pub z: Axis,
}

impl BevGrid {
    /// The official DAIR-V2X-I R50 102 m grid: x [0, 102.4), y [−51.2, 51.2) at 0.8 m, z [−5, 3).
    pub fn dair_102_128() -> Self {
        Self {
            x: Axis::new(0.0, 102.4, 0.8),
            y: Axis::new(-51.2, 51.2, 0.8),
            z: Axis::new(-5.0, 3.0, 8.0),
        }
    }

    /// Number of columns (x cells).
    pub fn nx(&self) -> usize {
        self.x.cells()
    }

    /// Number of rows (y cells).
    pub fn ny(&self) -> usize {
        self.y.cells()
    }

    /// The flat BEV cell `iy·nx + ix` of a road-frame point, or `None` if dropped.
    pub fn cell_of(&self, p: &Vector3<f64>) -> Option<u32> {
        self.indexer().cell_of(p)
    }

    /// The grid with its constants precomputed (for loops over many points).
    pub fn indexer(&self) -> GridIndexer {
        GridIndexer {
            x: AxisIndexer::new(&self.x),
            y: AxisIndexer::new(&self.y),
            z: AxisIndexer::new(&self.z),
            nx: self.nx(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn official_grid_sizes() {
        assert_eq!(BevGrid::dair_102_128().nx(), 128);
        assert_eq!(BevGrid::dair_102_128().ny(), 128);
        assert_eq!(Axis::new(0.0, 140.8, 0.8).cells(), 176);
        assert_eq!(Axis::new(-70.4, 70.4, 0.4).cells(), 352);
        assert_eq!(Axis::new(-5.0, 3.0, 8.0).cells(), 1);
    }

    #[test]
    fn truncation_toward_zero_keeps_the_minus_one_band() {
        let x = Axis::new(0.0, 102.4, 0.8);
        // floor would give −1 (dropped); the official int() truncation gives 0 (kept).
        assert_eq!(x.index(-0.5), Some(0));
        assert_eq!(x.index(-0.79), Some(0));
        assert_eq!(x.index(-0.8), None);
        assert_eq!(x.index(102.39), Some(127));
        assert_eq!(x.index(102.4), None);
        let y = Axis::new(-51.2, 51.2, 0.8);
        assert_eq!(y.index(-51.9), Some(0));
        assert_eq!(y.index(-52.01), None);
    }

    #[test]
    fn non_finite_points_are_dropped_not_cast_to_zero() {
        let x = Axis::new(0.0, 102.4, 0.8);
        assert_eq!(x.index(f64::NAN), None);
        assert_eq!(x.index(f64::INFINITY), None);
        assert_eq!(x.index(f64::NEG_INFINITY), None);
        let grid = BevGrid::dair_102_128();
        assert_eq!(grid.cell_of(&Vector3::new(f64::NAN, 0.0, -1.0)), None);
        assert_eq!(grid.cell_of(&Vector3::new(10.0, 0.0, 20.0)), None);
        assert_eq!(grid.cell_of(&Vector3::new(0.4, -50.8, -1.0)), Some(0));
    }
}
