//! Building lift tables from a lift camera, a frustum and a BEV grid.

use nalgebra::Matrix3;

use super::frustum::Frustum;
use super::grid::BevGrid;
use super::lift::{LiftCamera, lift_ray_height_inv};
use super::lift_table::{DROPPED, LiftTable};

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
    let rays: Vec<_> = frustum
        .ys
        .iter()
        .flat_map(|&v| frustum.xs.iter().map(move |&u| (u, v)))
        .map(|(u, v)| {
            let ray = camera.ray(u, v);
            (ray, 1.0 / ray.z)
        })
        .collect();
    let centre = camera.centre();
    let indexer = grid.indexer();
    let bda = camera.has_bda();
    let mut cells = vec![DROPPED; shape.len()];
    for (b, &bin) in frustum.bins.iter().enumerate() {
        let out = &mut cells[b * pixels..(b + 1) * pixels];
        for (cell, (ray, inv_ray_z)) in out.iter_mut().zip(&rays) {
            let point = match kind {
                LiftKind::Height => lift_ray_height_inv(&centre, ray, *inv_ray_z, bin),
                LiftKind::Depth => (bin > 0.0).then(|| centre + ray * bin),
            };
            if let Some(p) = point {
                let p = if bda { camera.apply_bda(p) } else { p };
                if let Some(c) = indexer.cell_of(&p) {
                    *cell = c;
                }
            }
        }
    }
    cells
}

/// Builds the lift table of one lift (height or depth) for a fixed camera, frustum and grid.
pub fn build_table(
    camera: &LiftCamera,
    frustum: &Frustum,
    grid: &BevGrid,
    kind: LiftKind,
) -> LiftTable {
    let cells = frustum_cells(camera, frustum, grid, kind);
    LiftTable::from_cell_slice(frustum.shape(), grid.nx(), grid.ny(), &cells)
}

/// True when `m` is exactly the identity (skips the BEV-augmentation multiply).
pub(crate) fn is_identity(m: &Matrix3<f64>) -> bool {
    *m == Matrix3::identity()
}
