//! The DAIR-V2X-I geometry against the official BEVHeight golden data
//! (`tests/fixtures/official_bevheight`, produced by the official code).

use std::path::PathBuf;

use bevheight::geometry::{
    BevGrid, BinSpec, DROPPED, Frustum, ImageTransform, LiftCamera, LiftKind, frustum_cells,
};
use nalgebra::{Matrix3, Matrix4};
use safetensors::{Dtype, SafeTensors};

fn golden_dir() -> PathBuf {
    PathBuf::from(crate::support::OFFICIAL_GOLDEN)
}

struct Golden {
    bytes: Vec<u8>,
}

impl Golden {
    fn load() -> Self {
        let path = golden_dir().join("bevheight_golden.safetensors");
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        Self { bytes }
    }

    fn tensor(&self, name: &str) -> (Vec<usize>, Vec<f64>) {
        let st = SafeTensors::deserialize(&self.bytes).expect("golden safetensors header");
        let view = st
            .tensor(name)
            .unwrap_or_else(|_| panic!("golden has no tensor {name}"));
        let data = view.data();
        let values = match view.dtype() {
            Dtype::F32 => data
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().unwrap()) as f64)
                .collect(),
            Dtype::I32 => data
                .chunks_exact(4)
                .map(|c| i32::from_le_bytes(c.try_into().unwrap()) as f64)
                .collect(),
            other => panic!("{name}: unexpected dtype {other:?}"),
        };
        (view.shape().to_vec(), values)
    }

    fn matrix4(&self, name: &str) -> Matrix4<f64> {
        let (_, v) = self.tensor(name);
        Matrix4::from_row_slice(&v[..16])
    }
}

fn golden_camera(g: &Golden) -> LiftCamera {
    let intrin = g.matrix4("mats.intrin_mats");
    let k = intrin.fixed_view::<3, 3>(0, 0).into_owned();
    let ida = ImageTransform::from_matrix(&g.matrix4("mats.ida_mats"), 512, 288);
    let bda = g
        .matrix4("mats.bda_mat")
        .fixed_view::<3, 3>(0, 0)
        .into_owned();
    assert_eq!(bda, Matrix3::identity());
    LiftCamera::new(&k, &g.matrix4("mats.sensor2ego_mats"), ida, bda)
}

#[test]
fn frustum_equals_the_official_buffer() {
    let g = Golden::load();
    let (shape, reference) = g.tensor("frustum");
    assert_eq!(shape, vec![90, 18, 32, 4]);
    let ours = Frustum::new(512, 288, 16, &BinSpec::dair_height()).to_official_buffer();
    assert_eq!(ours.len(), reference.len());
    let worst = ours
        .iter()
        .zip(&reference)
        .map(|(a, b)| (*a as f64 - b).abs())
        .fold(0.0, f64::max);
    assert!(worst <= 1e-4, "frustum max abs diff {worst}");
}

#[test]
fn lifted_points_and_voxels_match_the_official_geometry() {
    let g = Golden::load();
    let camera = golden_camera(&g);
    let frustum = Frustum::new(512, 288, 16, &BinSpec::dair_height());
    let (_, geom) = g.tensor("geom_xyz");
    let (_, voxel) = g.tensor("geom_voxel_int");
    let grid = BevGrid::dair_102_128();
    let shape = frustum.shape();
    let mut worst_ratio = 0.0f64;
    let mut worst_near = 0.0f64;
    let mut dropped_by_us = 0;
    for b in 0..shape.bins {
        for r in 0..shape.rows {
            for c in 0..shape.cols {
                let flat = shape.flat(b, r, c);
                let reference = [geom[flat * 3], geom[flat * 3 + 1], geom[flat * 3 + 2]];
                match camera.lift_height(frustum.xs[c], frustum.ys[r], frustum.bins[b]) {
                    Some(p) => {
                        // README tolerance: max(1e-3 m, 2e-5·|ref|). Beyond 1 km (rays within a
                        // fraction of a degree of the horizon, up to 2e4 m here) the official
                        // float32 result itself carries ~1e-4 relative error from cancellation in
                        // the ray's vertical component; we compute in float64, so there we
                        // allow 1e-4 relative. Every such point is far outside the grid.
                        let range = reference[0].hypot(reference[1]);
                        for k in 0..3 {
                            let relative = if range > 1000.0 { 1e-4 } else { 2e-5 };
                            let tol = 1e-3f64.max(relative * reference[k].abs());
                            let ratio = (p[k] - reference[k]).abs() / tol;
                            worst_ratio = worst_ratio.max(ratio);
                            if range <= 1000.0 {
                                worst_near = worst_near.max((p[k] - reference[k]).abs());
                            }
                        }
                    }
                    None => {
                        // Behind-camera rays: the official code lifts them behind the camera,
                        // where they must fall outside the grid (so dropping them changes nothing).
                        dropped_by_us += 1;
                        let v = [voxel[flat * 3], voxel[flat * 3 + 1]];
                        assert!(
                            v[0] < 0.0 || v[0] >= 128.0 || v[1] < 0.0 || v[1] >= 128.0,
                            "{flat}: {v:?}"
                        );
                    }
                }
            }
        }
    }
    assert!(
        worst_ratio <= 1.0,
        "geom_xyz exceeds the README tolerance by ×{worst_ratio}"
    );
    eprintln!(
        "geom_xyz worst diff / tolerance = {worst_ratio:.3}; within 1 km max abs diff {worst_near:.2e} m; \
         {dropped_by_us} behind-camera points dropped"
    );

    let cells = frustum_cells(&camera, &frustum, &grid, LiftKind::Height);
    let mut kept = 0;
    let mut mismatches = 0;
    for (flat, &cell) in cells.iter().enumerate() {
        let (vx, vy, vz) = (voxel[flat * 3], voxel[flat * 3 + 1], voxel[flat * 3 + 2]);
        let official_kept = (0.0..128.0).contains(&vx) && (0.0..128.0).contains(&vy) && vz == 0.0;
        let official_cell = official_kept.then(|| (vy as u32) * 128 + vx as u32);
        let ours = (cell != DROPPED).then_some(cell);
        kept += usize::from(ours.is_some());
        if ours != official_cell {
            mismatches += 1;
        }
    }
    eprintln!("kept {kept} points, {mismatches} cell mismatches vs geom_voxel_int");
    assert_eq!(kept, 39_454, "official kept count");
    assert!(mismatches <= 2, "{mismatches} voxel mismatches");
}

#[test]
fn mlp_input_matches_the_official_vector() {
    let g = Golden::load();
    let (_, reference) = g.tensor("mlp_input_raw");
    let k = g
        .matrix4("mats.intrin_mats")
        .fixed_view::<3, 3>(0, 0)
        .into_owned();
    let ida = ImageTransform::from_matrix(&g.matrix4("mats.ida_mats"), 512, 288);
    let ours = bevheight::geometry::mlp_input::mlp_input(
        &k,
        &ida,
        &Matrix3::identity(),
        &g.matrix4("mats.sensor2ego_mats"),
    );
    for (i, (a, b)) in ours.iter().zip(&reference).enumerate() {
        assert!(
            (*a as f64 - b).abs() <= 1e-6 * b.abs().max(1.0),
            "element {i}: {a} vs {b}"
        );
    }
}

#[test]
fn the_golden_camera_pose_is_our_pose_convention() {
    // meta: pitched 12° down, rolled 1.3°, yawed 2°, at (0.35, −0.42, 6.1).
    let pose = bevheight::calib::CameraPose {
        x: 0.35,
        y: -0.42,
        z: 6.1,
        roll_deg: 1.3,
        pitch_deg: 12.0,
        yaw_deg: 2.0,
    };
    let ours = bevheight::calib::Extrinsics::from_pose(&pose).camera_to_road_matrix();
    let text = std::fs::read_to_string(golden_dir().join("bevheight_meta.json")).unwrap();
    let meta: serde_json::Value = serde_json::from_str(&text).unwrap();
    let rows = meta["camera"]["sensor2ego"].as_array().unwrap();
    for (r, row) in rows.iter().enumerate() {
        for (c, v) in row.as_array().unwrap().iter().enumerate() {
            assert!(
                (ours[(r, c)] - v.as_f64().unwrap()).abs() < 1e-12,
                "({r},{c})"
            );
        }
    }
}
