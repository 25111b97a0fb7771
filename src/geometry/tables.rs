//! Building lift tables from a lift camera, a frustum and a BEV grid.

use super::frustum::Frustum;
use super::grid::BevGrid;
use super::lift::{LiftCamera, lift_ray_height_inv};
use super::lift_table::{CellSorter, DROPPED, LiftTable};

/// Which lift a table is built for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LiftKind {
    /// Bins are heights above the reference plane (BEVHeight).
    Height,
    /// Bins are camera depths (BEVDepth).
    Depth,
}

/// The BEV cell of every frustum point in flat order (`DROPPED` where none), the reference
/// per-point computation that tables are built from.
pub fn frustum_cells(
    camera: &LiftCamera,
    frustum: &Frustum,
    grid: &BevGrid,
    kind: LiftKind,
) -> Vec<u32> {
    let shape = frustum.shape();
    let pixels = shape.rows * shape.cols;
    let mut rays = RaysSoa::with_capacity(pixels);
    for &v in &frustum.ys {
        for &u in &frustum.xs {
            rays.push(camera.ray(u, v));
        }
    }
    let centre = camera.centre();
    let mut cells = vec![DROPPED; shape.len()];
    if camera.has_bda() {
        // Rare (training augmentation): the general per-point path.
        let indexer = grid.indexer();
        for (b, &bin) in frustum.bins.iter().enumerate() {
            let out = &mut cells[b * pixels..(b + 1) * pixels];
            for (p, cell) in out.iter_mut().enumerate() {
                let ray = nalgebra::Vector3::new(rays.x[p], rays.y[p], rays.z[p]);
                let point = match kind {
                    LiftKind::Height => lift_ray_height_inv(&centre, &ray, rays.inv_z[p], bin),
                    LiftKind::Depth => (bin > 0.0).then(|| centre + ray * bin),
                };
                if let Some(c) = point.and_then(|q| indexer.cell_of(&camera.apply_bda(q))) {
                    *cell = c;
                }
            }
        }
        return cells;
    }
    let bounds = CellBounds::new(grid);
    for (b, &bin) in frustum.bins.iter().enumerate() {
        let out = &mut cells[b * pixels..(b + 1) * pixels];
        match kind {
            LiftKind::Height => height_bin_cells(rays.view(0..pixels), centre, bin, &bounds, out),
            LiftKind::Depth => {
                if bin > 0.0 {
                    depth_bin_cells(rays.view(0..pixels), centre, bin, &bounds, out);
                }
            }
        }
    }
    cells
}

/// Pixel rays as structure-of-arrays, so the per-bin loops below vectorise.
struct RaysSoa {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    inv_z: Vec<f64>,
}

impl RaysSoa {
    fn with_capacity(n: usize) -> Self {
        Self {
            x: Vec::with_capacity(n),
            y: Vec::with_capacity(n),
            z: Vec::with_capacity(n),
            inv_z: Vec::with_capacity(n),
        }
    }

    fn push(&mut self, ray: nalgebra::Vector3<f64>) {
        self.x.push(ray.x);
        self.y.push(ray.y);
        self.z.push(ray.z);
        self.inv_z.push(1.0 / ray.z);
    }

    /// The rays of pixels `range`.
    fn view(&self, range: std::ops::Range<usize>) -> RaysView<'_> {
        RaysView {
            x: &self.x[range.clone()],
            y: &self.y[range.clone()],
            z: &self.z[range.clone()],
            inv_z: &self.inv_z[range],
        }
    }
}

/// A run of pixels' rays out of a [`RaysSoa`].
#[derive(Clone, Copy)]
struct RaysView<'a> {
    x: &'a [f64],
    y: &'a [f64],
    z: &'a [f64],
    inv_z: &'a [f64],
}

/// Each frustum row's ray bounds (min and max of `x`, `y`, `z`, `1/z` over its pixels), for
/// culling whole rows of a bin; NaN for a row with a non-finite component, which is never
/// culled.
struct RowBounds {
    lo: Vec<[f64; 4]>,
    hi: Vec<[f64; 4]>,
}

impl RowBounds {
    fn new(rays: &RaysSoa, rows: usize, cols: usize) -> Self {
        let (mut lo, mut hi) = (Vec::with_capacity(rows), Vec::with_capacity(rows));
        for r in 0..rows {
            let view = rays.view(r * cols..(r + 1) * cols);
            let mut row_lo = [f64::INFINITY; 4];
            let mut row_hi = [f64::NEG_INFINITY; 4];
            let mut finite = true;
            for (k, comp) in [view.x, view.y, view.z, view.inv_z].into_iter().enumerate() {
                for &v in comp {
                    finite &= v.is_finite();
                    row_lo[k] = row_lo[k].min(v);
                    row_hi[k] = row_hi[k].max(v);
                }
            }
            if !finite {
                row_lo = [f64::NAN; 4];
                row_hi = [f64::NAN; 4];
            }
            lo.push(row_lo);
            hi.push(row_hi);
        }
        Self { lo, hi }
    }

    /// True when no pixel of row `r` has a kept point in bin `bin`.
    ///
    /// Exact, not a heuristic: rounded `+`, `−` and `×` by a constant are monotone, so the
    /// bounds pushed through the same operations as [`height_bin_cells_generic`] and
    /// [`depth_bin_cells_generic`] bound every point's rounded coordinates.
    fn culls(
        &self,
        r: usize,
        centre: nalgebra::Vector3<f64>,
        bin: f64,
        kind: LiftKind,
        bounds: &CellBounds,
    ) -> bool {
        let (lo, hi) = (self.lo[r], self.hi[r]);
        let c = [centre.x, centre.y, centre.z];
        let (mut p_lo, mut p_hi) = ([0.0; 3], [0.0; 3]);
        match kind {
            LiftKind::Depth => {
                if bin.is_nan() || bin <= 0.0 {
                    return true;
                }
                for a in 0..3 {
                    p_lo[a] = c[a] + lo[a] * bin;
                    p_hi[a] = c[a] + hi[a] * bin;
                }
            }
            LiftKind::Height => {
                let dh = bin - centre.z;
                let (t_lo, t_hi) = product_bounds(dh, dh, lo[3], hi[3]);
                if t_hi <= 0.0 {
                    return true;
                }
                for a in 0..3 {
                    let (q_lo, q_hi) = product_bounds(lo[a], hi[a], t_lo, t_hi);
                    p_lo[a] = c[a] + q_lo;
                    p_hi[a] = c[a] + q_hi;
                }
            }
        }
        bounds.all_outside(p_lo, p_hi)
    }
}

/// Bounds of the rounded product `a·b` over `a ∈ [a0, a1]`, `b ∈ [b0, b1]`: the exact product
/// is extreme at a corner and rounding is monotone. NaN bounds where a corner is NaN.
fn product_bounds(a0: f64, a1: f64, b0: f64, b1: f64) -> (f64, f64) {
    let p = [a0 * b0, a0 * b1, a1 * b0, a1 * b1];
    if p.iter().any(|v| v.is_nan()) {
        return (f64::NAN, f64::NAN);
    }
    (
        p[0].min(p[1]).min(p[2]).min(p[3]),
        p[0].max(p[1]).max(p[2]).max(p[3]),
    )
}

/// The grid's indexing constants, flattened for the branch-free loops. The arithmetic is the
/// same as [`super::grid::AxisIndexer::index`]: `s = (v − lower)·(1/step)`, kept when
/// `−1 < s < cells`, index `s` truncated toward zero.
struct CellBounds {
    lower: [f64; 3],
    inv_step: [f64; 3],
    cells: [f64; 3],
    nx: i32,
}

impl CellBounds {
    fn new(grid: &BevGrid) -> Self {
        let axes = [grid.x, grid.y, grid.z];
        Self {
            lower: axes.map(|a| a.lower),
            inv_step: axes.map(|a| 1.0 / a.step),
            cells: axes.map(|a| a.cells() as f64),
            nx: i32::try_from(grid.nx()).expect("invariant: grids are far below 2³¹ cells"),
        }
    }

    /// The cell of `(x, y, z)` or [`DROPPED`]; written without branches and with in-range
    /// float → int conversions so the per-bin loops vectorise.
    #[inline(always)]
    fn cell(&self, x: f64, y: f64, z: f64, valid: bool) -> u32 {
        let sx = (x - self.lower[0]) * self.inv_step[0];
        let sy = (y - self.lower[1]) * self.inv_step[1];
        let sz = (z - self.lower[2]) * self.inv_step[2];
        let inside = valid
            & (sx > -1.0)
            & (sx < self.cells[0])
            & (sy > -1.0)
            & (sy < self.cells[1])
            & (sz > -1.0)
            & (sz < self.cells[2]);
        // For kept points s ∈ (−1, cells), where clamping to [0, cells − 1] and truncating
        // equals truncating toward zero; other points are masked below.
        let ix = to_index(sx, self.cells[0]);
        let iy = to_index(sy, self.cells[1]);
        let cell = iy.wrapping_mul(self.nx).wrapping_add(ix);
        // DROPPED is u32::MAX, i.e. −1 as i32.
        (if inside { cell } else { -1 }) as u32
    }
}

impl CellBounds {
    /// True when every point with coordinates in `[lo, hi]` (per axis) is dropped by
    /// [`CellBounds::cell`]: the scaling is monotone under rounding, so the scaled ends bound
    /// the scaled points. NaN never proves anything.
    fn all_outside(&self, lo: [f64; 3], hi: [f64; 3]) -> bool {
        (0..3).any(|k| {
            let a = (lo[k] - self.lower[k]) * self.inv_step[k];
            let b = (hi[k] - self.lower[k]) * self.inv_step[k];
            let (s_min, s_max) = if a <= b { (a, b) } else { (b, a) };
            !a.is_nan() && !b.is_nan() && (s_max <= -1.0 || s_min >= self.cells[k])
        })
    }
}

/// `s` clamped to `[0, cells − 1]` (NaN → 0) and truncated toward zero.
#[inline(always)]
fn to_index(s: f64, cells: f64) -> i32 {
    let clamped = s.max(0.0).min(cells - 1.0);
    // SAFETY: `clamped` is finite and in [0, cells − 1], and grids have far fewer than 2³¹
    // cells per axis, so the value is representable as i32.
    unsafe { clamped.to_int_unchecked::<i32>() }
}

/// Runs a per-bin loop with AVX2 when the CPU has it (4 `f64` lanes instead of SSE2's 2;
/// no FMA, so results are bit-identical), else the baseline build.
macro_rules! dispatch {
    ($generic:ident, $avx2:ident, $($arg:expr),*) => {{
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            unsafe { $avx2($($arg),*) };
            return;
        }
        $generic($($arg),*)
    }};
}

/// One height bin over every pixel (see [`height_bin_cells_generic`]).
fn height_bin_cells(
    rays: RaysView<'_>,
    centre: nalgebra::Vector3<f64>,
    bin: f64,
    bounds: &CellBounds,
    out: &mut [u32],
) {
    dispatch!(
        height_bin_cells_generic,
        height_bin_cells_avx2,
        rays,
        centre,
        bin,
        bounds,
        out
    )
}

/// [`height_bin_cells_generic`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn height_bin_cells_avx2(
    rays: RaysView<'_>,
    centre: nalgebra::Vector3<f64>,
    bin: f64,
    bounds: &CellBounds,
    out: &mut [u32],
) {
    height_bin_cells_generic(rays, centre, bin, bounds, out);
}

/// One depth bin over every pixel (see [`depth_bin_cells_generic`]).
fn depth_bin_cells(
    rays: RaysView<'_>,
    centre: nalgebra::Vector3<f64>,
    d: f64,
    bounds: &CellBounds,
    out: &mut [u32],
) {
    dispatch!(
        depth_bin_cells_generic,
        depth_bin_cells_avx2,
        rays,
        centre,
        d,
        bounds,
        out
    )
}

/// [`depth_bin_cells_generic`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn depth_bin_cells_avx2(
    rays: RaysView<'_>,
    centre: nalgebra::Vector3<f64>,
    d: f64,
    bounds: &CellBounds,
    out: &mut [u32],
) {
    depth_bin_cells_generic(rays, centre, d, bounds, out);
}

/// One height bin over every pixel: the ray meets the plane `z = bin` at
/// `t = (bin − c_z)/r_z` (as [`lift_ray_height_inv`]); `t` must be positive and finite.
#[inline(always)]
fn height_bin_cells_generic(
    rays: RaysView<'_>,
    centre: nalgebra::Vector3<f64>,
    bin: f64,
    bounds: &CellBounds,
    out: &mut [u32],
) {
    let dh = bin - centre.z;
    let n = out.len();
    let (rx, ry, rz, inv) = (&rays.x[..n], &rays.y[..n], &rays.z[..n], &rays.inv_z[..n]);
    for p in 0..n {
        let t = dh * inv[p];
        let valid = (t > 0.0) & (t < f64::INFINITY);
        let x = centre.x + rx[p] * t;
        let y = centre.y + ry[p] * t;
        let z = centre.z + rz[p] * t;
        out[p] = bounds.cell(x, y, z, valid);
    }
}

/// One depth bin (`d > 0`) over every pixel: `C + d·ray`.
#[inline(always)]
fn depth_bin_cells_generic(
    rays: RaysView<'_>,
    centre: nalgebra::Vector3<f64>,
    d: f64,
    bounds: &CellBounds,
    out: &mut [u32],
) {
    let n = out.len();
    let (rx, ry, rz) = (&rays.x[..n], &rays.y[..n], &rays.z[..n]);
    for p in 0..n {
        let x = centre.x + rx[p] * d;
        let y = centre.y + ry[p] * d;
        let z = centre.z + rz[p] * d;
        out[p] = bounds.cell(x, y, z, true);
    }
}

/// The cells of the given rows of one bin (`rows` lists row indices; each row is `cols`
/// pixels), written row after row into `out`.
fn rows_cells(
    rays: &RaysSoa,
    centre: nalgebra::Vector3<f64>,
    bin: f64,
    kind: LiftKind,
    bounds: &CellBounds,
    (rows, cols): (&[u32], usize),
    out: &mut [u32],
) {
    dispatch!(
        rows_cells_generic,
        rows_cells_avx2,
        rays,
        centre,
        bin,
        kind,
        bounds,
        (rows, cols),
        out
    )
}

/// [`rows_cells_generic`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn rows_cells_avx2(
    rays: &RaysSoa,
    centre: nalgebra::Vector3<f64>,
    bin: f64,
    kind: LiftKind,
    bounds: &CellBounds,
    rows: (&[u32], usize),
    out: &mut [u32],
) {
    rows_cells_generic(rays, centre, bin, kind, bounds, rows, out);
}

/// See [`rows_cells`]: the per-bin loops of [`frustum_cells`], row by row.
#[inline(always)]
fn rows_cells_generic(
    rays: &RaysSoa,
    centre: nalgebra::Vector3<f64>,
    bin: f64,
    kind: LiftKind,
    bounds: &CellBounds,
    (rows, cols): (&[u32], usize),
    out: &mut [u32],
) {
    for (&r, out) in rows.iter().zip(out.chunks_exact_mut(cols)) {
        let view = rays.view(r as usize * cols..(r as usize + 1) * cols);
        match kind {
            LiftKind::Height => height_bin_cells_generic(view, centre, bin, bounds, out),
            LiftKind::Depth => depth_bin_cells_generic(view, centre, bin, bounds, out),
        }
    }
}

/// Builds the lift table of one lift (height or depth) for a fixed camera, frustum and grid.
///
/// Rows of a bin that provably hold no kept point (every pixel outside the grid or past the
/// horizon, shown from the row's ray bounds) are skipped without computing them. The cells of
/// the other rows are computed once, kept row after row, counted, then placed.
pub fn build_table(
    camera: &LiftCamera,
    frustum: &Frustum,
    grid: &BevGrid,
    kind: LiftKind,
) -> LiftTable {
    if camera.has_bda() {
        let cells = frustum_cells(camera, frustum, grid, kind);
        return LiftTable::from_cell_slice(frustum.shape(), grid.nx(), grid.ny(), &cells);
    }
    let shape = frustum.shape();
    let (rows, cols) = (shape.rows, shape.cols);
    let pixels = rows * cols;
    if pixels == 0 {
        return LiftTable::from_cell_slice(shape, grid.nx(), grid.ny(), &[]);
    }
    let mut rays = RaysSoa::with_capacity(pixels);
    for &v in &frustum.ys {
        for &u in &frustum.xs {
            rays.push(camera.ray(u, v));
        }
    }
    let centre = camera.centre();
    let bounds = CellBounds::new(grid);
    let row_bounds = RowBounds::new(&rays, rows, cols);
    // The rows of each bin that may hold kept points; bin `b`'s are
    // `live[live_at[b]..live_at[b + 1]]`.
    let row_ids = u32::try_from(rows).expect("invariant: frustum rows fit u32");
    let mut live = Vec::new();
    let mut live_at = Vec::with_capacity(shape.bins + 1);
    live_at.push(0);
    for &bin in &frustum.bins {
        live.extend(
            (0..row_ids).filter(|&r| !row_bounds.culls(r as usize, centre, bin, kind, &bounds)),
        );
        live_at.push(live.len());
    }
    let mut cells = Vec::with_capacity(live.len() * cols);
    let mut buf = vec![DROPPED; pixels];
    for (b, &bin) in frustum.bins.iter().enumerate() {
        let bin_rows = &live[live_at[b]..live_at[b + 1]];
        let out = &mut buf[..bin_rows.len() * cols];
        rows_cells(&rays, centre, bin, kind, &bounds, (bin_rows, cols), out);
        cells.extend_from_slice(out);
    }
    let mut sorter = CellSorter::new(grid.nx(), grid.ny());
    sorter.count(&cells);
    let mut scatter = sorter.into_scatter();
    for b in 0..shape.bins {
        for i in live_at[b]..live_at[b + 1] {
            let first = shape.flat(b, live[i] as usize, 0);
            scatter.place(first, &cells[i * cols..(i + 1) * cols]);
        }
    }
    // The cells are placed: their memory, already paged in, takes the cell index.
    scatter.finish_into(shape, cells)
}

#[cfg(test)]
mod tests {
    use nalgebra::{Matrix3, Matrix4, Rotation3, Vector3};

    use super::*;
    use crate::geometry::{Axis, BinSpec, ImageTransform};

    /// A 1280×720 camera at 6 m, pitched down by `pitch_deg` and turned by `yaw_deg`.
    fn camera(pitch_deg: f64, yaw_deg: f64) -> LiftCamera {
        let (s, c) = pitch_deg.to_radians().sin_cos();
        let right = Vector3::new(0.0, -1.0, 0.0);
        let down = Vector3::new(-s, 0.0, -c);
        let forward = Vector3::new(c, 0.0, -s);
        let yaw = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw_deg.to_radians());
        let rotation = yaw * Matrix3::from_columns(&[right, down, forward]);
        let mut camera_to_road = Matrix4::identity();
        camera_to_road
            .fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&rotation);
        camera_to_road
            .fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&Vector3::new(0.5, -0.3, 6.0));
        let k = Matrix3::new(1000.0, 0.0, 640.0, 0.0, 1002.0, 360.0, 0.0, 0.0, 1.0);
        LiftCamera::new(
            &k,
            &camera_to_road,
            ImageTransform::identity(1280, 720),
            Matrix3::identity(),
        )
    }

    #[test]
    fn culled_build_equals_the_per_point_cells() {
        let grids = [
            BevGrid::dair_102_128(),
            BevGrid {
                x: Axis::new(10.0, 20.0, 0.25),
                y: Axis::new(-3.0, 5.0, 0.5),
                z: Axis::new(-1.5, -0.5, 1.0),
            },
            BevGrid {
                x: Axis::new(60.0, 90.0, 1.0),
                y: Axis::new(-40.0, 10.0, 1.0),
                z: Axis::new(-5.0, 3.0, 8.0),
            },
        ];
        // Heights below, at and above the camera (6 m); depths at, below and above zero.
        let lifts = [
            (
                LiftKind::Height,
                vec![-2.5, -1.0, -0.3, 0.0, 2.0, 6.0, 9.0, f64::NAN],
            ),
            (
                LiftKind::Depth,
                vec![-1.0, 0.0, 0.5, 3.0, 12.5, 40.0, 95.0, f64::NAN],
            ),
        ];
        let mut kept = 0;
        for (pitch, yaw) in [(10.0, 0.0), (30.0, 35.0), (15.0, -150.0), (-5.0, 90.0)] {
            let camera = camera(pitch, yaw);
            for grid in &grids {
                for (kind, bins) in &lifts {
                    let mut frustum = Frustum::new(1280, 720, 16, &BinSpec::dair_height());
                    frustum.bins.clone_from(bins);
                    let table = build_table(&camera, &frustum, grid, *kind);
                    let cells = frustum_cells(&camera, &frustum, grid, *kind);
                    let expected =
                        LiftTable::from_cell_slice(frustum.shape(), grid.nx(), grid.ny(), &cells);
                    assert_eq!(table, expected, "pitch {pitch} yaw {yaw} {kind:?} {grid:?}");
                    kept += table.kept();
                }
            }
        }
        assert!(kept > 10_000, "only {kept} kept points over all cases");
    }
}
