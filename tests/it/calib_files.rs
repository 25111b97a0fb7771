//! Calibration loaders on the sample files under `calib/`, and malformed files that must
//! each give a clear error naming the field (never a panic).

use std::path::{Path, PathBuf};

use bevheight::calib::{self, CalibError, CalibFormat};
use bevheight::geometry::frames::GroundPlane;

fn sample(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("calib")
        .join(name)
}

#[test]
fn all_sample_formats_load_and_agree() {
    let ours = calib::load(&sample("roadside_example.yaml")).unwrap();
    assert_eq!(ours.format, CalibFormat::BevheightYaml);
    let matrix = calib::load(&sample("roadside_example_matrix.yaml")).unwrap();
    let dair = calib::load(&sample("dair-v2x-i/calib/camera_intrinsic/000000.json")).unwrap();
    let dair_from_extrinsic = calib::load(&sample(
        "dair-v2x-i/calib/virtuallidar_to_camera/000000.json",
    ))
    .unwrap();
    assert_eq!(dair.format, CalibFormat::DairV2xI);
    assert_eq!(dair, dair_from_extrinsic);
    let reference = ours.extrinsics.unwrap().camera_to_road_matrix();
    for other in [&matrix, &dair] {
        let m = other.extrinsics.unwrap().camera_to_road_matrix();
        assert!((m - reference).abs().max() < 1e-9, "{:?}", other.format);
        assert_eq!(other.intrinsics.k, ours.intrinsics.k);
    }
    let ros = calib::load(&sample("camera_info_example.yaml")).unwrap();
    assert_eq!(ros.format, CalibFormat::RosCameraInfo);
    assert!(ros.extrinsics.is_none());
    assert_eq!(ros.intrinsics.k, ours.intrinsics.k);
    assert!(matches!(
        ros.complete(Path::new("x.yaml")),
        Err(CalibError::Missing { .. })
    ));
}

#[test]
fn rope3d_road_frame_comes_from_the_ground_plane() {
    let rope = calib::load(&sample("rope3d/calib/000000.txt")).unwrap();
    assert_eq!(rope.format, CalibFormat::Rope3d);
    let extr = rope.extrinsics.unwrap();
    // Origin on the ground below the camera, camera 6.1 m up, same tilt as the sample camera.
    let c = extr.camera_centre();
    assert!(c.x.abs() < 1e-12 && c.y.abs() < 1e-12 && (c.z - 6.1).abs() < 1e-6);
    let ours = calib::load(&sample("roadside_example.yaml"))
        .unwrap()
        .extrinsics
        .unwrap();
    assert!((extr.up_in_camera() - ours.up_in_camera()).norm() < 1e-6);
    let plane = GroundPlane::from_extrinsics(&extr);
    assert!((plane.reference_height() - 6.1).abs() < 1e-6);
    // x forward: the optical axis projected on the road points along +x.
    let fwd = extr.rotation().column(2).into_owned();
    // (The minimal levelling rotation leaves a small yaw when the camera is rolled.)
    assert!(fwd.x > 0.9 && fwd.y.abs() < 0.03, "{fwd:?}");
    let from_denorm = calib::load(&sample("rope3d/denorm/000000.txt")).unwrap();
    assert_eq!(from_denorm.extrinsics, rope.extrinsics);
}

#[test]
fn pose_round_trips_through_the_matrix() {
    let ours = calib::load(&sample("roadside_example.yaml"))
        .unwrap()
        .extrinsics
        .unwrap();
    let pose = ours.pose();
    assert!(
        (pose.roll_deg - 1.3).abs() < 1e-9
            && (pose.pitch_deg - 12.0).abs() < 1e-9
            && (pose.yaw_deg - 2.0).abs() < 1e-9
    );
    assert!((ours.optical_axis_pitch_deg() - 12.0).abs() < 1e-9);
}

const GOOD_YAML: &str = "image_width: 1920\nimage_height: 1080\ncamera_matrix: [2000, 0, 960, 0, 2000, 540, 0, 0, 1]\ncamera_to_road:\n  pose: {x: 0, y: 0, z: 6, roll_deg: 0, pitch_deg: 12, yaw_deg: 0}\n";

/// Writes `content` as `name` in a fresh folder tree and loads `load_name`.
fn load_files(
    files: &[(&str, &str)],
    load_name: &str,
) -> Result<calib::CalibrationFile, CalibError> {
    let dir = tempfile::tempdir().unwrap();
    for (name, content) in files {
        let path = dir.path().join(name);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, content).unwrap();
    }
    calib::load(&dir.path().join(load_name))
}

fn expect_error(files: &[(&str, &str)], load_name: &str, field: &str, words: &str) {
    let result = std::panic::catch_unwind(|| load_files(files, load_name));
    let result = result.unwrap_or_else(|_| panic!("{load_name}: loader panicked"));
    let err = result
        .err()
        .unwrap_or_else(|| panic!("{load_name}: defect `{words}` was accepted"));
    let text = err.to_string();
    assert!(
        text.contains(field),
        "error for `{words}` does not name `{field}`: {text}"
    );
    assert!(text.contains(words), "error does not say `{words}`: {text}");
    assert!(
        text.contains(load_name.rsplit('/').next().unwrap())
            || text.contains(".json")
            || text.contains(".txt"),
        "error names no file: {text}"
    );
}

#[test]
fn the_good_yaml_is_accepted() {
    assert!(load_files(&[("c.yaml", GOOD_YAML)], "c.yaml").is_ok());
}

#[test]
fn malformed_files_give_clear_errors() {
    let yaml = |from: &str, to: &str| GOOD_YAML.replace(from, to);
    let cases: Vec<(String, &str, &str)> = vec![
        (
            yaml(
                "camera_matrix: [2000, 0, 960, 0, 2000, 540, 0, 0, 1]",
                "camera_matrix: [2000, 0, .nan, 0, 2000, 540, 0, 0, 1]",
            ),
            "camera_matrix",
            "finite",
        ),
        (
            yaml(
                "[2000, 0, 960, 0, 2000, 540, 0, 0, 1]",
                "[0, 0, 960, 0, 2000, 540, 0, 0, 1]",
            ),
            "camera_matrix",
            "positive",
        ),
        (
            yaml(
                "[2000, 0, 960, 0, 2000, 540, 0, 0, 1]",
                "[2000, 0, 960, 0, -5, 540, 0, 0, 1]",
            ),
            "camera_matrix",
            "positive",
        ),
        (
            yaml(
                "[2000, 0, 960, 0, 2000, 540, 0, 0, 1]",
                "[2000, 0, 960, 0, 2000, 540]",
            ),
            "camera_matrix",
            "expected 9",
        ),
        (
            yaml(
                "[2000, 0, 960, 0, 2000, 540, 0, 0, 1]",
                "[2000, 0, 960, 0, 2000, 540, 0, 1, 1]",
            ),
            "camera_matrix",
            "last row",
        ),
        (yaml("image_width: 1920\n", ""), "image_width", "missing"),
        (
            yaml("image_height: 1080", "image_height: -3"),
            "image_height",
            "non-negative integer",
        ),
        (
            yaml("z: 6", "z: -1.5"),
            "camera_to_road",
            "above the reference plane",
        ),
        (
            yaml(
                "pose: {x: 0, y: 0, z: 6, roll_deg: 0, pitch_deg: 12, yaw_deg: 0}",
                "pose: {x: 0, y: 0, z: 6, roll_deg: 0, yaw_deg: 0}",
            ),
            "pitch_deg",
            "missing",
        ),
        (
            yaml(
                "pose: {x: 0, y: 0, z: 6, roll_deg: 0, pitch_deg: 12, yaw_deg: 0}",
                "matrix: [1,0,0,0, 0,1,0,0, 0,0,1.1,6, 0,0,0,1]",
            ),
            "matrix",
            "orthonormal",
        ),
        (
            yaml(
                "pose: {x: 0, y: 0, z: 6, roll_deg: 0, pitch_deg: 12, yaw_deg: 0}",
                "matrix: [1,0,0,0, 0,1,0,0, 0,0,1,6]",
            ),
            "matrix",
            "expected 16",
        ),
        (
            yaml(
                "pose: {x: 0, y: 0, z: 6, roll_deg: 0, pitch_deg: 12, yaw_deg: 0}",
                "matrix: [1,0,0,0, 0,1,0,0, 0,0,-1,6, 0,0,0,1]",
            ),
            "matrix",
            "reflection",
        ),
        (
            yaml(
                "camera_to_road:\n  pose: {x: 0, y: 0, z: 6, roll_deg: 0, pitch_deg: 12, yaw_deg: 0}\n",
                "",
            ),
            "camera_to_road",
            "missing",
        ),
        (
            yaml("pitch_deg: 12", "pitch_deg: twelve"),
            "pitch_deg",
            "must be a number",
        ),
        (
            format!("{GOOD_YAML}distortion_model: fancy_lens\n"),
            "distortion_model",
            "unknown model",
        ),
        ("image_width: [1920\n".to_string(), "c.yaml", "cannot parse"),
    ];
    assert!(cases.len() >= 12);
    for (content, field, words) in &cases {
        expect_error(&[("c.yaml", content)], "c.yaml", field, words);
    }
    // ROS camera_info defects.
    let ros = std::fs::read_to_string(sample("camera_info_example.yaml")).unwrap();
    expect_error(
        &[(
            "ros.yaml",
            &ros.replace(
                "rows: 3\n  cols: 3\n  data: [2180.5",
                "rows: 2\n  cols: 3\n  data: [2180.5",
            ),
        )],
        "ros.yaml",
        "camera_matrix.rows",
        "expected 3×3",
    );
    expect_error(
        &[(
            "ros.yaml",
            &ros.replace(
                "data: [1.0, 0.0, 0.0, 0.0, 1.0",
                "data: [2.0, 0.0, 0.0, 0.0, 1.0",
            ),
        )],
        "ros.yaml",
        "rectification_matrix",
        "orthonormal",
    );
    // DAIR defects.
    let intr = r#"{"cam_K": [2000, 0, 960, 0, 2000, 540, 0, 0, 1], "cam_D": [0,0,0,0,0]}"#;
    let extr = r#"{"rotation": [[0,-1,0],[-0.2079116908,0,-0.9781476007],[0.9781476007,0,-0.2079116908]], "translation": [[0],[5.8688856],[1.2474701]]}"#;
    let i = "calib/camera_intrinsic/1.json";
    let e = "calib/virtuallidar_to_camera/1.json";
    expect_error(&[(i, intr)], i, "1.json", "cannot read");
    expect_error(
        &[(i, &intr.replace("\"cam_K\"", "\"K\"")), (e, extr)],
        i,
        "cam_K",
        "missing",
    );
    expect_error(
        &[
            (i, intr),
            (
                e,
                &extr.replace("[[0],[5.8688856],[1.2474701]]", "[[0],[5.8688856]]"),
            ),
        ],
        i,
        "translation",
        "expected 3",
    );
    expect_error(
        &[(i, intr), (e, &extr.replace("[[0,-1,0]", "[[0,-2,0]"))],
        i,
        "rotation",
        "orthonormal",
    );
    expect_error(
        &[
            (i, intr),
            (
                e,
                &extr.replace(
                    "[[0],[5.8688856],[1.2474701]]",
                    "[[0],[-5.8688856],[-1.2474701]]",
                ),
            ),
        ],
        i,
        "rotation/translation",
        "above the reference plane",
    );
    expect_error(
        &[(i, "{\"cam_K\": [1, 2,"), (e, extr)],
        i,
        "1.json",
        "cannot parse",
    );
    // Rope3D defects.
    let p2 = "P2: 2000 0 960 0 0 2000 540 0 0 0 1 0\n";
    let c = "calib/7.txt";
    let d = "denorm/7.txt";
    expect_error(
        &[(c, "P1: 1 2 3\n"), (d, "0 -0.97 -0.2 6")],
        c,
        "P2",
        "missing",
    );
    expect_error(
        &[(c, "P2: 2000 0 960 0 0 2000 540\n"), (d, "0 -0.97 -0.2 6")],
        c,
        "P2",
        "expected 12",
    );
    expect_error(
        &[
            (c, "P2: 2000 0 960 45.5 0 2000 540 0 0 0 1 0\n"),
            (d, "0 -0.97 -0.2 6"),
        ],
        c,
        "P2",
        "column 4",
    );
    expect_error(&[(c, p2), (d, "0 0 0 6")], c, "denorm", "zero");
    expect_error(
        &[(c, p2), (d, "0 -0.97 -0.2 -6")],
        c,
        "denorm",
        "below the ground plane",
    );
    expect_error(&[(c, p2), (d, "0 -0.97 nan 6")], c, "denorm", "finite");
    // Unknown formats.
    expect_error(
        &[("notes.txt", "hello")],
        "notes.txt",
        "notes.txt",
        "unknown calibration format",
    );
    expect_error(
        &[("c.ini", "x=1")],
        "c.ini",
        "c.ini",
        "unknown calibration format",
    );
}
