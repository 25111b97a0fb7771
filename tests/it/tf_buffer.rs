//! TF buffer: chained lookups against hand-composed transforms, interpolation, static versus
//! dynamic validity, latest common time, and a static transform that arrives late.

use bevheight::live::{StampedTransform, TfBuffer};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

const S: i64 = 1_000_000_000;

fn msg(parent: &str, child: &str, stamp_ns: i64, iso: &Isometry3<f64>) -> StampedTransform {
    let t = iso.translation.vector;
    let q = iso.rotation.coords;
    StampedTransform {
        parent: parent.into(),
        child: child.into(),
        stamp_ns,
        translation: [t.x, t.y, t.z],
        rotation: [q.x, q.y, q.z, q.w],
    }
}

fn iso(t: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

fn assert_close(a: &Isometry3<f64>, b: &Isometry3<f64>, tol: f64) {
    let dt = (a.translation.vector - b.translation.vector).norm();
    let dr = a.rotation.angle_to(&b.rotation);
    assert!(dt < tol && dr < tol, "Δt {dt:e}, Δr {dr:e}\n{a}\n{b}");
}

/// road → pole (static) → camera_link (dynamic, swaying) → camera_optical (static).
fn tree() -> (
    TfBuffer,
    Isometry3<f64>,
    [Isometry3<f64>; 2],
    Isometry3<f64>,
) {
    let mut buf = TfBuffer::default();
    let road_pole = iso([10.0, -3.0, 0.0], [0.0, 0.0, 0.4]);
    let sway = [
        iso([0.0, 0.0, 6.0], [0.01, 0.20, -0.05]),
        iso([0.2, -0.1, 6.1], [-0.03, 0.26, 0.07]),
    ];
    let optical = Isometry3::from_parts(
        Translation3::new(0.05, 0.0, 0.0),
        UnitQuaternion::from_euler_angles(
            -std::f64::consts::FRAC_PI_2,
            0.0,
            -std::f64::consts::FRAC_PI_2,
        ),
    );
    buf.set_transform(&msg("road", "pole", 0, &road_pole), true)
        .unwrap();
    buf.set_transform(&msg("pole", "camera_link", 10 * S, &sway[0]), false)
        .unwrap();
    buf.set_transform(&msg("pole", "camera_link", 11 * S, &sway[1]), false)
        .unwrap();
    buf.set_transform(&msg("/camera_link", "/camera_optical", 0, &optical), true)
        .unwrap();
    (buf, road_pole, sway, optical)
}

#[test]
fn chained_lookup_equals_the_composition_both_ways() {
    let (buf, road_pole, sway, optical) = tree();
    let want = road_pole * sway[0] * optical;
    let got = buf.lookup("road", "camera_optical", 10 * S).unwrap();
    assert_close(&got, &want, 1e-12);
    let back = buf.lookup("camera_optical", "road", 10 * S).unwrap();
    assert_close(&back, &want.inverse(), 1e-12);
    // Through a common ancestor that is not the root: optical → pole.
    let mid = buf.lookup("pole", "camera_optical", 11 * S).unwrap();
    assert_close(&mid, &(sway[1] * optical), 1e-12);
    // A point really maps: the camera centre lands where the composition puts it.
    let centre = got.transform_point(&nalgebra::Point3::origin());
    assert_close(
        &Isometry3::translation(centre.x, centre.y, centre.z),
        &Isometry3::from_parts(want.translation, UnitQuaternion::identity()),
        1e-12,
    );
}

#[test]
fn dynamic_edges_interpolate_between_neighbours() {
    let (buf, road_pole, sway, optical) = tree();
    let at = |r: f64| {
        buf.lookup("pole", "camera_link", 10 * S + (r * S as f64) as i64)
            .unwrap()
    };
    let mid = at(0.25);
    let t_want = sway[0]
        .translation
        .vector
        .lerp(&sway[1].translation.vector, 0.25);
    assert!((mid.translation.vector - t_want).norm() < 1e-12);
    let q_want = sway[0].rotation.slerp(&sway[1].rotation, 0.25);
    assert!(mid.rotation.angle_to(&q_want) < 1e-12);
    // Slerp, not a mix: the angle from the first sample grows linearly with time.
    let total = sway[0].rotation.angle_to(&sway[1].rotation);
    for r in [0.1, 0.5, 0.9] {
        let a = sway[0].rotation.angle_to(&at(r).rotation);
        assert!((a - r * total).abs() < 1e-12, "r {r}: {a} vs {}", r * total);
    }
    // Chained through statics at an interpolated stamp.
    let full = buf
        .lookup("road", "camera_optical", 10 * S + S / 4)
        .unwrap();
    assert_close(&full, &(road_pole * mid * optical), 1e-12);
}

#[test]
fn statics_hold_at_any_stamp_dynamics_only_near_their_data() {
    let (buf, road_pole, sway, _) = tree();
    for stamp in [1, -5 * S, 10 * S, 1_000_000 * S] {
        assert_close(
            &buf.lookup("road", "pole", stamp).unwrap(),
            &road_pole,
            1e-12,
        );
    }
    // Within the 100 ms tolerance past the newest sample: the newest sample.
    let near = buf
        .lookup("pole", "camera_link", 11 * S + 90_000_000)
        .unwrap();
    assert_close(&near, &sway[1], 1e-12);
    let near = buf
        .lookup("pole", "camera_link", 10 * S - 90_000_000)
        .unwrap();
    assert_close(&near, &sway[0], 1e-12);
    for stamp in [11 * S + 200_000_000, 9 * S] {
        let e = buf.lookup("road", "camera_optical", stamp).unwrap_err();
        assert_eq!(e.cause(), "tf_extrapolation", "{e}");
        assert!(e.to_string().contains("pole ← camera_link"), "{e}");
    }
    // Stamp 0 = latest common time = the newest dynamic sample.
    assert_close(
        &buf.lookup("pole", "camera_link", 0).unwrap(),
        &sway[1],
        1e-12,
    );
}

#[test]
fn latest_common_time_of_two_dynamic_edges() {
    let mut buf = TfBuffer::default();
    for (s, x) in [(1, 1.0), (2, 2.0), (3, 3.0)] {
        buf.set_transform(&msg("a", "b", s * S, &iso([x, 0.0, 0.0], [0.0; 3])), false)
            .unwrap();
    }
    for (s, y) in [(1, 10.0), (2, 20.0)] {
        buf.set_transform(&msg("b", "c", s * S, &iso([0.0, y, 0.0], [0.0; 3])), false)
            .unwrap();
    }
    // Latest common time is 2 s (c has nothing newer): a←b at 2 s is x = 2.
    let t = buf.lookup("a", "c", 0).unwrap().translation.vector;
    assert!((t - Vector3::new(2.0, 20.0, 0.0)).norm() < 1e-12, "{t}");
}

#[test]
fn a_late_static_connects_the_tree() {
    let mut buf = TfBuffer::default();
    let cam = iso([0.0, 0.0, 5.5], [0.0, 0.3, 0.0]);
    buf.set_transform(&msg("pole", "camera", 0, &cam), true)
        .unwrap();
    assert_eq!(
        buf.lookup("road", "camera", 5 * S).unwrap_err().cause(),
        "tf_unknown_frame"
    );
    buf.set_transform(&msg("map", "road", 0, &Isometry3::identity()), true)
        .unwrap();
    assert_eq!(
        buf.lookup("road", "camera", 5 * S).unwrap_err().cause(),
        "tf_not_connected"
    );
    // The static that was missing arrives (transient-local late joiner): every stamp works,
    // also the stamps of frames that arrived before it.
    let pole = iso([3.0, 1.0, 0.0], [0.0, 0.0, -0.2]);
    buf.set_transform(&msg("road", "pole", 999 * S, &pole), true)
        .unwrap();
    for stamp in [1, 5 * S, 2000 * S] {
        assert_close(
            &buf.lookup("road", "camera", stamp).unwrap(),
            &(pole * cam),
            1e-12,
        );
    }
    // A static replaces an earlier dynamic of the same child.
    buf.set_transform(
        &msg("road", "sign", 7 * S, &iso([1.0, 0.0, 0.0], [0.0; 3])),
        false,
    )
    .unwrap();
    buf.set_transform(
        &msg("road", "sign", 0, &iso([2.0, 0.0, 0.0], [0.0; 3])),
        true,
    )
    .unwrap();
    let x = buf
        .lookup("road", "sign", 100 * S)
        .unwrap()
        .translation
        .vector
        .x;
    assert_eq!(x, 2.0);
}

#[test]
fn a_loop_is_reported_not_followed_forever() {
    let mut buf = TfBuffer::default();
    let i = Isometry3::identity();
    buf.set_transform(&msg("a", "b", 0, &i), true).unwrap();
    buf.set_transform(&msg("b", "c", 0, &i), true).unwrap();
    buf.set_transform(&msg("c", "a", 0, &i), true).unwrap();
    buf.set_transform(&msg("x", "y", 0, &i), true).unwrap();
    assert_eq!(buf.lookup("y", "b", 0).unwrap_err().cause(), "tf_loop");
}
