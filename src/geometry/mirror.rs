//! The mirrored view for test-time flipping.
//!
//! A horizontally flipped image is exactly what a camera sees of the world mirrored about the
//! road frame's x–z plane (`y → −y`), if the camera is mirrored with it: optical `x → −x`
//! (`R' = S·R·M`, `t' = S·t`, with `S = diag(1, −1, 1)` on the road side and
//! `M = diag(−1, 1, 1)` on the camera side, so `R'` is a proper rotation again) and the
//! principal point moved to `W − 1 − cx` (pixel centres at integers, as OpenCV and the
//! official frustum count them). The ground stays `z = 0`; a camera rolled one way becomes one
//! rolled the other. A box `(x, y, z, yaw)` seen in the mirrored view is `(x, −y, z, −yaw)` in
//! the real one.

use image::RgbImage;
use nalgebra::{Matrix3, Vector3};

use crate::calib::{Calibration, Distortion, DistortionModel, Extrinsics, Intrinsics};

/// The calibration of the horizontally flipped image of `calibration`'s camera, in the road
/// frame mirrored about `y = 0`.
pub fn mirror_calibration(calibration: &Calibration) -> Calibration {
    let road = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, 1.0));
    let optical = Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, 1.0));
    let extr = &calibration.extrinsics;
    let rotation = road * extr.rotation() * optical;
    let translation = road * extr.camera_centre();
    let intr = &calibration.intrinsics;
    let mut k = intr.k;
    k[(0, 1)] = -k[(0, 1)];
    k[(0, 2)] = f64::from(intr.width) - 1.0 - k[(0, 2)];
    Calibration {
        intrinsics: Intrinsics {
            k,
            distortion: mirror_distortion(&intr.distortion),
            width: intr.width,
            height: intr.height,
        },
        extrinsics: Extrinsics::from_rotation_translation(&rotation, &translation),
    }
}

/// Distortion of the mirrored lens: with `x → −x` the radial terms and `p1` stay, `p2` (the
/// 4th coefficient of plumb_bob and rational_polynomial) changes sign; equidistant is radial.
fn mirror_distortion(distortion: &Distortion) -> Distortion {
    let mut mirrored = distortion.clone();
    let has_tangential = matches!(
        distortion.model,
        DistortionModel::PlumbBob | DistortionModel::RationalPolynomial
    );
    if has_tangential && let Some(p2) = mirrored.coefficients.get_mut(3) {
        *p2 = -*p2;
    }
    mirrored
}

/// The image flipped left to right.
pub fn mirror_image(image: &RgbImage) -> RgbImage {
    image::imageops::flip_horizontal(image)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calib::CameraPose;

    fn roadside() -> Calibration {
        let mut intrinsics = Intrinsics::pinhole(700.0, 710.0, 300.5, 190.25, 640, 360);
        intrinsics.k[(0, 1)] = 0.5;
        Calibration {
            intrinsics,
            extrinsics: Extrinsics::from_pose(&CameraPose {
                x: 0.3,
                y: -1.2,
                z: 6.5,
                roll_deg: 2.0,
                pitch_deg: 14.0,
                yaw_deg: 7.0,
            }),
        }
    }

    /// Road point → pixel through a calibration.
    fn pixel(calibration: &Calibration, p: Vector3<f64>) -> (f64, f64) {
        let cam = calibration.extrinsics.camera_to_road.inverse() * nalgebra::Point3::from(p);
        let q = calibration
            .intrinsics
            .project(&cam.coords)
            .expect("in front");
        (q.x, q.y)
    }

    #[test]
    fn a_mirrored_road_point_lands_on_the_flipped_pixel() {
        let calib = roadside();
        let mirrored = mirror_calibration(&calib);
        for p in [
            Vector3::new(20.0, 3.0, 0.0),
            Vector3::new(45.0, -12.0, 1.5),
            Vector3::new(9.0, 0.5, 3.2),
        ] {
            let (u, v) = pixel(&calib, p);
            let (um, vm) = pixel(&mirrored, Vector3::new(p.x, -p.y, p.z));
            assert!((um - (639.0 - u)).abs() < 1e-9, "u {u} mirrored {um}");
            assert!((vm - v).abs() < 1e-9, "v {v} mirrored {vm}");
        }
    }

    #[test]
    fn the_mirrored_camera_is_a_proper_rotation_at_the_same_height_with_opposite_roll() {
        let calib = roadside();
        let mirrored = mirror_calibration(&calib);
        let r = mirrored.extrinsics.rotation();
        assert!((r.determinant() - 1.0).abs() < 1e-12);
        assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-12);
        let (a, b) = (calib.extrinsics.pose(), mirrored.extrinsics.pose());
        assert!((b.z - a.z).abs() < 1e-12 && (b.y + a.y).abs() < 1e-12);
        assert!((b.roll_deg + a.roll_deg).abs() < 1e-9, "{a:?} {b:?}");
        assert!((b.pitch_deg - a.pitch_deg).abs() < 1e-9);
        assert!((b.yaw_deg + a.yaw_deg).abs() < 1e-9);
    }

    #[test]
    fn mirroring_twice_returns_the_calibration() {
        let calib = roadside();
        let twice = mirror_calibration(&mirror_calibration(&calib));
        assert!((twice.extrinsics.rotation() - calib.extrinsics.rotation()).norm() < 1e-12);
        assert!(
            (twice.extrinsics.camera_centre() - calib.extrinsics.camera_centre()).norm() < 1e-12
        );
        assert_eq!(twice.intrinsics, calib.intrinsics);
    }

    /// BEV cell of every frustum point of a table (`None` where it is dropped).
    fn dense_cells(table: &crate::geometry::LiftTable) -> Vec<Option<u32>> {
        let mut cells = vec![None; table.frustum.len()];
        for (&point, &cell) in table.point_index.iter().zip(&table.cell_index) {
            cells[point as usize] = Some(cell);
        }
        cells
    }

    #[test]
    fn the_mirrored_lift_table_is_the_real_one_flipped_in_columns_and_y() {
        use crate::geometry::{BevGrid, BinSpec, Geometry, GeometryConfig};
        let config = GeometryConfig {
            input_width: 640,
            input_height: 352,
            stride: 16,
            lifts: vec![BinSpec::dair_height()],
            grid: BevGrid::dair_102_128(),
        };
        let calib = roadside();
        let real = Geometry::build(&calib, &config, 1).unwrap();
        let mirrored = Geometry::build(&mirror_calibration(&calib), &config, 1).unwrap();
        let (a, b) = (&real.tables[0], &mirrored.tables[0]);
        let (cells_a, cells_b) = (dense_cells(a), dense_cells(b));
        let shape = a.frustum;
        let (nx, ny) = (a.nx as u32, a.ny as u32);
        let (mut same, mut kept) = (0usize, 0usize);
        for bin in 0..shape.bins {
            for row in 0..shape.rows {
                for col in 0..shape.cols {
                    let Some(cell) = cells_a[shape.flat(bin, row, col)] else {
                        continue;
                    };
                    kept += 1;
                    let flipped = (ny - 1 - cell / nx) * nx + cell % nx;
                    same += usize::from(
                        cells_b[shape.flat(bin, row, shape.cols - 1 - col)] == Some(flipped),
                    );
                }
            }
        }
        assert!(
            kept > 10_000,
            "the camera sees the grid: {kept} points kept"
        );
        assert!(
            b.kept().abs_diff(kept) * 1000 <= kept,
            "{} vs {kept} kept",
            b.kept()
        );
        // Points exactly on a cell boundary may round to either side.
        assert!(
            same * 1000 >= kept * 999,
            "{same} of {kept} points mirror exactly"
        );
    }

    #[test]
    fn plumb_bob_p2_changes_sign_and_radial_terms_stay() {
        let d = Distortion {
            model: DistortionModel::PlumbBob,
            coefficients: vec![-0.3, 0.1, 0.01, 0.02, 0.005],
        };
        assert_eq!(
            mirror_distortion(&d).coefficients,
            vec![-0.3, 0.1, 0.01, -0.02, 0.005]
        );
        let fisheye = Distortion {
            model: DistortionModel::Equidistant,
            coefficients: vec![0.1, 0.2, 0.3, 0.4],
        };
        assert_eq!(mirror_distortion(&fisheye), fisheye);
    }

    #[test]
    fn flipping_the_image_twice_gives_it_back() {
        let img = RgbImage::from_fn(5, 3, |x, y| image::Rgb([x as u8, y as u8, 7]));
        let once = mirror_image(&img);
        assert_eq!(once.get_pixel(0, 1), img.get_pixel(4, 1));
        assert_eq!(mirror_image(&once), img);
    }
}
