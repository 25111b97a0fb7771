//! Geometry against closed-form truth on random roadside cameras: project, lift, compare.

use bevheight::calib::{Calibration, CameraPose, Extrinsics, Intrinsics};
use bevheight::geometry::perturb::{Perturbation, warp_homography};
use bevheight::geometry::{
    Axis, BevGrid, BinSpec, DROPPED, Frustum, ImageTransform, LiftCamera, LiftKind, build_table,
    frustum_cells,
};
use image::{Rgb, RgbImage};
use nalgebra::Vector3;
use proptest::prelude::*;
use proptest::strategy::ValueTree;

/// Camera sizes: (width, height, fx) at native resolution.
const SENSORS: [(u32, u32, f64); 4] = [
    (1920, 1080, 2180.0),
    (1280, 720, 900.0),
    (1600, 1200, 1400.0),
    (640, 480, 520.0),
];

fn camera(
    sensor: usize,
    height: f64,
    pitch: f64,
    roll: f64,
    yaw: f64,
    cx_shift: f64,
) -> Calibration {
    let (w, h, f) = SENSORS[sensor];
    let intrinsics = Intrinsics::pinhole(
        f,
        f * 1.002,
        w as f64 / 2.0 + cx_shift,
        h as f64 / 2.0 - cx_shift,
        w,
        h,
    );
    let pose = CameraPose {
        x: 1.5,
        y: -2.0,
        z: height,
        roll_deg: roll,
        pitch_deg: pitch,
        yaw_deg: yaw,
    };
    Calibration {
        intrinsics,
        extrinsics: Extrinsics::from_pose(&pose),
    }
}

fn road_to_camera(calib: &Calibration, p: &Vector3<f64>) -> Vector3<f64> {
    calib
        .extrinsics
        .camera_to_road
        .inverse_transform_point(&(*p).into())
        .coords
}

/// Input sizes the network may use for each sensor (resize + crop differ).
fn input_for(sensor: usize, choice: usize) -> (u32, u32) {
    let options = [(512, 288), (704, 256), (1536, 864)];
    let _ = sensor;
    options[choice % options.len()]
}

prop_compose! {
    fn roadside()(sensor in 0usize..4, height in 3.0f64..12.0, pitch in 3.0f64..35.0, roll in -5.0f64..5.0,
                  yaw in -180.0f64..180.0, shift in -20.0f64..20.0) -> Calibration {
        camera(sensor, height, pitch, roll, yaw, shift)
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn height_lift_inverts_projection(calib in roadside(), input in 0usize..3, range in 5.0f64..80.0,
                                      bearing in -0.6f64..0.6, h in -2.0f64..3.0) {
        // A road-frame point at height h, in front of the camera along a bearing from its axis.
        let extr = &calib.extrinsics;
        let fwd = extr.rotation().column(2).into_owned();
        let heading = fwd.y.atan2(fwd.x) + bearing;
        let c = extr.camera_centre();
        prop_assume!(h < c.z - 0.5);
        let point = Vector3::new(c.x + range * heading.cos(), c.y + range * heading.sin(), h);
        let pixel = calib.intrinsics.project(&road_to_camera(&calib, &point));
        prop_assume!(pixel.is_some());
        let pixel = pixel.unwrap();
        let (iw, ih) = input_for(0, input);
        let ida = ImageTransform::official_test(calib.intrinsics.width, calib.intrinsics.height, iw, ih);
        let (u, v) = ida.to_input(pixel.x, pixel.y);
        let lifted = LiftCamera::from_calibration(&calib, ida).lift_height(u, v, h);
        prop_assert!(lifted.is_some(), "pixel below the horizon must lift");
        let err = (lifted.unwrap() - point).norm();
        prop_assert!(err < 1e-4, "height lift error {err} m at range {range}");
    }

    #[test]
    fn depth_lift_inverts_projection(calib in roadside(), input in 0usize..3, range in 2.0f64..100.0,
                                     bx in -0.5f64..0.5, by in -0.3f64..0.3) {
        let p_cam = Vector3::new(bx * range, by * range, range);
        let point = calib.extrinsics.camera_to_road.transform_point(&p_cam.into()).coords;
        let pixel = calib.intrinsics.project(&p_cam).unwrap();
        let (iw, ih) = input_for(0, input);
        let ida = ImageTransform::official_test(calib.intrinsics.width, calib.intrinsics.height, iw, ih);
        let (u, v) = ida.to_input(pixel.x, pixel.y);
        let lifted = LiftCamera::from_calibration(&calib, ida).lift_depth(u, v, range).unwrap();
        prop_assert!((lifted - point).norm() < 1e-4);
    }

    #[test]
    fn rays_above_the_horizon_are_dropped(calib in roadside(), h in -2.0f64..0.0) {
        // A direction 1° above the horizontal, straight ahead.
        let extr = &calib.extrinsics;
        let fwd = extr.rotation().column(2).into_owned();
        let dir = Vector3::new(fwd.x, fwd.y, 0.0).normalize() + Vector3::new(0.0, 0.0, 0.0175);
        let p_cam = extr.rotation().transpose() * dir;
        prop_assume!(p_cam.z > 0.1);
        let pixel = calib.intrinsics.project(&p_cam).unwrap();
        let ida = ImageTransform::identity(calib.intrinsics.width, calib.intrinsics.height);
        prop_assert!(LiftCamera::from_calibration(&calib, ida).lift_height(pixel.x, pixel.y, h).is_none());
    }
}

#[test]
fn tables_equal_brute_force_per_point_lifting() {
    let grid = BevGrid {
        x: Axis::new(0.0, 102.4, 0.8),
        y: Axis::new(-51.2, 51.2, 0.8),
        z: Axis::new(-5.0, 3.0, 8.0),
    };
    let specs = [
        (BinSpec::dair_height(), LiftKind::Height),
        (
            BinSpec::Depth {
                min: 1.0,
                max: 102.0,
                step: 2.5,
            },
            LiftKind::Depth,
        ),
    ];
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let mut nonempty = 0;
    for case in 0..12 {
        let calib = roadside().new_tree(&mut runner).unwrap().current();
        let (iw, ih) = input_for(0, case);
        let ida =
            ImageTransform::official_test(calib.intrinsics.width, calib.intrinsics.height, iw, ih);
        let camera = LiftCamera::from_calibration(&calib, ida);
        for (bins, kind) in &specs {
            let frustum = Frustum::new(iw, ih, 16, bins);
            let table = build_table(&camera, &frustum, &grid, *kind);
            // Brute force: lift every point on its own and index the grid.
            let shape = frustum.shape();
            let mut expected = vec![DROPPED; shape.len()];
            for b in 0..shape.bins {
                for r in 0..shape.rows {
                    for c in 0..shape.cols {
                        let (u, v, bin) = (frustum.xs[c], frustum.ys[r], frustum.bins[b]);
                        let p = match kind {
                            LiftKind::Height => camera.lift_height(u, v, bin),
                            LiftKind::Depth => camera.lift_depth(u, v, bin),
                        };
                        if let Some(cell) = p.and_then(|p| grid.cell_of(&p)) {
                            expected[shape.flat(b, r, c)] = cell;
                        }
                    }
                }
            }
            assert_eq!(frustum_cells(&camera, &frustum, &grid, *kind), expected);
            let mut from_table = vec![DROPPED; shape.len()];
            for (&flat, &cell) in table.point_index.iter().zip(&table.cell_index) {
                assert_eq!(from_table[flat as usize], DROPPED, "point listed twice");
                from_table[flat as usize] = cell;
            }
            assert_eq!(from_table, expected, "case {case} {kind:?}");
            assert!(
                table.cell_index.windows(2).all(|w| w[0] <= w[1]),
                "sorted by cell"
            );
            for w in table.interval_starts.windows(2) {
                let run = &table.cell_index[w[0] as usize..w[1] as usize];
                assert!(
                    !run.is_empty() && run.iter().all(|c| *c == run[0]),
                    "one cell per interval"
                );
            }
            assert_eq!(
                *table.interval_starts.last().unwrap() as usize,
                table.kept()
            );
            nonempty += usize::from(table.kept() > 0);
        }
    }
    assert!(
        nonempty >= 6,
        "only {nonempty} of 24 tables had points in the grid"
    );
}

/// Draws a gaussian blob (σ = 1.5 px) centred at a sub-pixel position.
fn blob_image(w: u32, h: u32, centre: (f64, f64)) -> RgbImage {
    RgbImage::from_fn(w, h, |x, y| {
        let d2 = (x as f64 - centre.0).powi(2) + (y as f64 - centre.1).powi(2);
        let v = (255.0 * (-d2 / (2.0 * 1.5 * 1.5)).exp()).round() as u8;
        Rgb([v, v, v])
    })
}

fn centroid(img: &RgbImage, around: (f64, f64), radius: i64) -> (f64, f64) {
    let (mut sx, mut sy, mut sw) = (0.0, 0.0, 0.0);
    for dy in -radius..=radius {
        for dx in -radius..=radius {
            let (x, y) = (around.0.round() as i64 + dx, around.1.round() as i64 + dy);
            if x < 0 || y < 0 || x >= img.width() as i64 || y >= img.height() as i64 {
                continue;
            }
            let w = img.get_pixel(x as u32, y as u32)[0] as f64;
            sx += w * x as f64;
            sy += w * y as f64;
            sw += w;
        }
    }
    (sx / sw, sy / sw)
}

#[test]
fn perturbation_warp_moves_points_to_where_the_perturbed_camera_sees_them() {
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let mut checked = 0;
    for case in 0..40 {
        let base = roadside().new_tree(&mut runner).unwrap().current();
        // Small sensor for speed: 640×480.
        let calib = camera(
            3,
            base.extrinsics.camera_height(),
            15.0,
            2.0,
            base.extrinsics.pose().yaw_deg,
            5.0,
        );
        let p = Perturbation {
            roll_deg: [1.0, -1.5, 0.0, 2.0][case % 4],
            pitch_deg: [1.0, 0.5, -1.0, -2.0][case % 4],
            yaw_deg: [0.0, 1.0, 0.0, -0.5][case % 4],
        };
        let fwd = calib.extrinsics.rotation().column(2).into_owned();
        let c = calib.extrinsics.camera_centre();
        let heading = fwd.y.atan2(fwd.x) + 0.3 * ((case as f64) * 0.7).sin();
        let range = 10.0 + case as f64;
        let point = Vector3::new(
            c.x + range * heading.cos(),
            c.y + range * heading.sin(),
            -0.5,
        );
        let original = calib
            .intrinsics
            .project(&road_to_camera(&calib, &point))
            .unwrap();
        let perturbed_extr = p.apply(&calib.extrinsics);
        let perturbed_calib = Calibration {
            intrinsics: calib.intrinsics.clone(),
            extrinsics: perturbed_extr,
        };
        let expected = calib
            .intrinsics
            .project(&road_to_camera(&perturbed_calib, &point))
            .unwrap();
        let inside =
            |q: &nalgebra::Vector2<f64>| q.x > 10.0 && q.y > 10.0 && q.x < 630.0 && q.y < 470.0;
        if !(inside(&original) && inside(&expected)) {
            continue;
        }
        let img = blob_image(640, 480, (original.x, original.y));
        let warped = warp_homography(&img, &p.homography(&calib.intrinsics));
        let found = centroid(&warped, (expected.x, expected.y), 6);
        let err = ((found.0 - expected.x).powi(2) + (found.1 - expected.y).powi(2)).sqrt();
        assert!(
            err < 0.5,
            "case {case}: warped blob at {found:?}, perturbed camera sees it at {expected:?} ({err} px)"
        );
        checked += 1;
    }
    assert!(checked >= 20, "only {checked} cases were inside the image");
}
