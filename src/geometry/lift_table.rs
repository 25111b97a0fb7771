//! Lift tables: the constant mapping from frustum points to BEV cells.
//!
//! For a fixed calibration, image size, stride, bin set and BEV grid, every frustum point
//! `(bin, row, col)` lands in one BEV cell or in none. The table stores only the kept points,
//! sorted by cell, with the start of each run of equal cells (BEVPoolV2-style intervals), so
//! per-frame voxel pooling is a gather-multiply-add with no geometry at all.

/// Shape of the frustum a table was built for: `bins × rows × cols` points.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrustumShape {
    /// Number of height (or depth) bins `D`.
    pub bins: usize,
    /// Feature-map rows `fH`.
    pub rows: usize,
    /// Feature-map columns `fW`.
    pub cols: usize,
}

impl FrustumShape {
    /// Total number of frustum points `D·fH·fW`.
    pub fn len(&self) -> usize {
        self.bins * self.rows * self.cols
    }

    /// True when the frustum has no points.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Flat index of point `(bin, row, col)`: `bin·fH·fW + row·fW + col` (official layout).
    pub fn flat(&self, bin: usize, row: usize, col: usize) -> usize {
        (bin * self.rows + row) * self.cols + col
    }

    /// Pixel (feature-map) index of a flat point index: `row·fW + col`.
    pub fn pixel_of(&self, flat: usize) -> usize {
        flat % (self.rows * self.cols)
    }
}

/// Marker for a frustum point that lands in no BEV cell.
pub const DROPPED: u32 = u32::MAX;

/// An immutable lift table: kept frustum points sorted by their BEV cell.
#[derive(Debug, Clone, PartialEq)]
pub struct LiftTable {
    /// The frustum this table indexes.
    pub frustum: FrustumShape,
    /// BEV grid columns (x cells).
    pub nx: usize,
    /// BEV grid rows (y cells).
    pub ny: usize,
    /// Flat frustum index of each kept point, in cell order.
    pub point_index: Vec<u32>,
    /// BEV cell `y·nx + x` of each kept point; non-decreasing.
    pub cell_index: Vec<u32>,
    /// Start offset of each run of equal cells in `point_index`, followed by `point_index.len()`.
    pub interval_starts: Vec<u32>,
}

impl LiftTable {
    /// Builds a table from the cell of every frustum point in flat order (`None` = dropped).
    ///
    /// # Panics
    /// If `cells` does not yield exactly `frustum.len()` items or a cell is outside `nx·ny`.
    pub fn from_cells(
        frustum: FrustumShape,
        nx: usize,
        ny: usize,
        cells: impl IntoIterator<Item = Option<u32>>,
    ) -> Self {
        let dense: Vec<u32> = cells.into_iter().map(|c| c.unwrap_or(DROPPED)).collect();
        Self::from_cell_slice(frustum, nx, ny, &dense)
    }

    /// Builds a table from a dense per-point cell array (`DROPPED` = not kept), by a stable
    /// counting sort over cells: O(points + cells), points keep their flat order within a cell.
    ///
    /// # Panics
    /// If `cells.len() != frustum.len()` or a kept cell is outside `nx·ny`.
    pub fn from_cell_slice(frustum: FrustumShape, nx: usize, ny: usize, cells: &[u32]) -> Self {
        assert_eq!(
            cells.len(),
            frustum.len(),
            "one cell entry per frustum point"
        );
        let mut sorter = CellSorter::new(nx, ny);
        sorter.count(cells);
        let mut scatter = sorter.into_scatter();
        scatter.place(0, cells);
        scatter.finish(frustum)
    }

    /// Number of kept frustum points.
    pub fn kept(&self) -> usize {
        self.point_index.len()
    }

    /// Number of distinct occupied BEV cells.
    pub fn occupied_cells(&self) -> usize {
        self.interval_starts.len().saturating_sub(1)
    }
}

/// The stable counting sort behind every table, in two phases so that a builder can stream
/// the cells twice (count, then place) instead of storing all of them: [`CellSorter::count`]
/// over every chunk of cells, then [`CellScatter::place`] over the same chunks in the same
/// order.
#[derive(Debug)]
pub struct CellSorter {
    nx: usize,
    ny: usize,
    /// `counts[c + 1]` = points in cell `c` (with `odd`, of the points at odd chunk offsets).
    counts: Vec<u32>,
    /// The counts of the points at odd offsets of each chunk, kept apart so that neighbouring
    /// points in one cell do not wait on each other's increment; summed into `counts` before
    /// placing.
    odd: Vec<u32>,
}

impl CellSorter {
    /// An empty count for an `nx × ny` grid.
    pub fn new(nx: usize, ny: usize) -> Self {
        Self {
            nx,
            ny,
            counts: vec![0; nx * ny + 1],
            odd: vec![0; nx * ny + 1],
        }
    }

    /// Counts one chunk of cells (`DROPPED` = not kept).
    ///
    /// # Panics
    /// If a kept cell is outside the grid.
    pub fn count(&mut self, cells: &[u32]) {
        let pairs = cells.chunks_exact(2);
        let rest = pairs.remainder();
        for pair in pairs {
            Self::count_one(&mut self.counts, self.nx, self.ny, pair[0]);
            Self::count_one(&mut self.odd, self.nx, self.ny, pair[1]);
        }
        for &cell in rest {
            Self::count_one(&mut self.counts, self.nx, self.ny, cell);
        }
    }

    #[inline(always)]
    fn count_one(counts: &mut [u32], nx: usize, ny: usize, cell: u32) {
        if cell != DROPPED {
            assert!(
                (cell as usize) < nx * ny,
                "cell {cell} outside {nx}×{ny} grid"
            );
            counts[cell as usize + 1] += 1;
        }
    }

    /// Turns the counts into run starts, ready to place the points.
    pub fn into_scatter(mut self) -> CellScatter {
        let n_cells = self.nx * self.ny;
        for (c, odd) in self.counts.iter_mut().zip(&self.odd) {
            *c += odd;
        }
        let mut interval_starts = Vec::new();
        let mut occupied = Vec::new();
        for c in 0..n_cells {
            if self.counts[c + 1] > 0 {
                interval_starts.push(self.counts[c]);
                occupied.push(c as u32);
            }
            self.counts[c + 1] += self.counts[c];
        }
        let kept = self.counts[n_cells] as usize;
        interval_starts.push(kept as u32);
        CellScatter {
            nx: self.nx,
            ny: self.ny,
            next: self.counts,
            point_index: vec![0; kept],
            interval_starts,
            occupied,
        }
    }
}

/// The second phase of [`CellSorter`]: places each kept point at its cell's next slot.
#[derive(Debug)]
pub struct CellScatter {
    nx: usize,
    ny: usize,
    next: Vec<u32>,
    point_index: Vec<u32>,
    interval_starts: Vec<u32>,
    occupied: Vec<u32>,
}

impl CellScatter {
    /// Places one chunk whose first point has flat index `first`; chunks must come in the
    /// order and with the contents they were counted with.
    ///
    /// # Panics
    /// If the chunk holds more points of a cell than were counted.
    pub fn place(&mut self, first: usize, cells: &[u32]) {
        for (offset, &cell) in cells.iter().enumerate() {
            if cell != DROPPED {
                let slot = &mut self.next[cell as usize];
                self.point_index[*slot as usize] = (first + offset) as u32;
                *slot += 1;
            }
        }
    }

    /// The table, with `cell_index` written run by run.
    pub fn finish(self, frustum: FrustumShape) -> LiftTable {
        let kept = self.point_index.len();
        self.finish_into(frustum, Vec::with_capacity(kept))
    }

    /// [`CellScatter::finish`] writing `cell_index` into `buffer` (cleared first), so that a
    /// builder can hand over memory it already touched instead of fresh pages.
    pub fn finish_into(self, frustum: FrustumShape, buffer: Vec<u32>) -> LiftTable {
        let mut cell_index = buffer;
        cell_index.clear();
        for (run, &cell) in self.interval_starts.windows(2).zip(&self.occupied) {
            cell_index.resize(run[1] as usize, cell);
        }
        LiftTable {
            frustum,
            nx: self.nx,
            ny: self.ny,
            point_index: self.point_index,
            cell_index,
            interval_starts: self.interval_starts,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sorts_by_cell_and_marks_intervals() {
        let shape = FrustumShape {
            bins: 2,
            rows: 1,
            cols: 3,
        };
        let cells = [Some(5), None, Some(2), Some(5), Some(2), None];
        let table = LiftTable::from_cells(shape, 3, 2, cells);
        assert_eq!(table.cell_index, vec![2, 2, 5, 5]);
        assert_eq!(table.point_index, vec![2, 4, 0, 3]);
        assert_eq!(table.interval_starts, vec![0, 2, 4]);
        assert_eq!(table.occupied_cells(), 2);
        assert_eq!(shape.pixel_of(4), 1);
    }
}
