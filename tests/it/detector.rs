//! The Detector against the official golden data: preprocessing, `.bpk` packages, the named
//! errors of bad weights / presets / frames, and the `detect`, `import` and `preset` commands.

use std::path::{Path, PathBuf};
use std::process::Command;

use bevheight::calib;
use bevheight::detector::preprocess::{normalise, preprocess};
use bevheight::detector::{Detector, DetectorError, PackageError};
use bevheight::frame::Frame;
use bevheight::geometry::ImageTransform;
use bevheight::model::ModelConfig;
use burn::tensor::Device;
use safetensors::SafeTensors;

use crate::support::{official as golden, official_state_dict};

fn repo(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(name)
}

fn golden_f32(file: &str, name: &str) -> Vec<f32> {
    let bytes = std::fs::read(golden(file)).expect("golden file");
    let st = SafeTensors::deserialize(&bytes).expect("safetensors");
    st.tensor(name)
        .expect("tensor")
        .data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect()
}

fn golden_image() -> image::RgbImage {
    image::open(golden("input_image_1920x1080.png"))
        .expect("golden image")
        .to_rgb8()
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bevheight"))
}

#[test]
fn normalisation_of_the_pil_resize_is_the_golden_input_exactly() {
    let cfg = ModelConfig::golden_small();
    let resized = image::open(golden("input_resized_512x288.png"))
        .unwrap()
        .to_rgb8();
    let ours = normalise(&resized, &cfg.input);
    let want = golden_f32("input_tensor_288x512.safetensors", "img_input");
    assert_eq!(ours.len(), want.len());
    let max = ours
        .iter()
        .zip(&want)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    println!("normalise(PIL resize) vs img_input: max |Δ| = {max:.2e}");
    assert!(max <= 1e-5, "max |Δ| = {max}");
}

#[test]
fn our_bicubic_resize_is_within_two_grey_levels_of_pil() {
    let cfg = ModelConfig::golden_small();
    let ida = ImageTransform::official_test(1920, 1080, 512, 288);
    let ours = preprocess(&golden_image(), &ida, &cfg.input);
    let want = golden_f32("input_tensor_288x512.safetensors", "img_input");
    // Differences in grey levels: normalised Δ × std of its channel.
    let plane = 288 * 512;
    let mut worst = 0f32;
    let mut sum = 0f64;
    for (i, (a, b)) in ours.iter().zip(&want).enumerate() {
        let grey = (a - b).abs() * cfg.input.std[i / plane];
        worst = worst.max(grey);
        sum += f64::from(grey);
    }
    let mean = sum / ours.len() as f64;
    println!("Catmull–Rom vs PIL bicubic: max {worst:.2} grey levels, mean {mean:.3}");
    assert!(worst <= 2.5 && mean <= 0.5, "max {worst}, mean {mean}");
}

#[test]
fn the_example_calibration_is_the_golden_camera() {
    // The same camera as the golden's `mats.*`: the Detector's geometry gives its MLP input.
    let det = Detector::load("bevheight_golden_small", None, &Device::flex()).unwrap();
    let calibration = calib::load_complete(&repo("calib/roadside_example.yaml")).unwrap();
    let geo = det.geometry(&calibration, 7).unwrap();
    let want = golden_f32("bevheight_golden.safetensors", "mlp_input_raw");
    for (i, (a, b)) in geo.mlp_input.iter().zip(&want).enumerate() {
        assert!(
            (a - b).abs() <= 1e-4 * b.abs().max(1.0),
            "mlp_input[{i}]: {a} vs {b}"
        );
    }
    assert_eq!(geo.generation, 7);
}

fn detect_golden(det: &Detector) -> bevheight::detector::Detections {
    let calibration = calib::load_complete(&repo("calib/roadside_example.yaml")).unwrap();
    let geo = det.geometry(&calibration, 1).unwrap();
    let frame = Frame {
        stamp_ns: 1_700_000_000_123_456_789,
        frame_id: "cam0".into(),
        image: golden_image(),
    };
    det.detect(&frame, &geo).unwrap()
}

#[test]
fn a_package_loads_the_same_network_as_the_checkpoint() {
    let device = Device::flex();
    let dir = tempfile::tempdir().unwrap();
    let pkg = dir.path().join("golden.bpk");
    let from_ckpt = Detector::load(
        "bevheight_golden_small",
        Some(&golden("bevheight.ckpt")),
        &device,
    )
    .unwrap();
    from_ckpt.save_package(&pkg, "bevheight.ckpt").unwrap();
    assert!(!dir.path().join("golden.bpk.partial").exists());
    let from_pkg = Detector::load_package(&pkg, &device).unwrap();
    assert_eq!(from_pkg.config(), from_ckpt.config());
    let a = detect_golden(&from_ckpt);
    let b = detect_golden(&from_pkg);
    assert!(!a.boxes.is_empty());
    assert_eq!(
        a.boxes, b.boxes,
        "package and checkpoint give different boxes"
    );
    assert_eq!(a.stamp_ns, 1_700_000_000_123_456_789);
    assert_eq!(a.frame_id, "cam0");
    // Every box is a real box: finite, positive size, class of the preset.
    let classes = from_ckpt.class_names();
    for b in &a.boxes {
        assert!(b.centre.iter().chain(&b.size).all(|v| v.is_finite()));
        assert!(b.size.iter().all(|&v| v > 0.0), "{b:?}");
        assert!(classes.contains(&b.class), "{}", b.class);
        assert!(b.score > 0.1 && b.score < 1.0);
    }
}

#[test]
fn a_package_for_another_preset_is_refused_by_name() {
    let device = Device::flex();
    let dir = tempfile::tempdir().unwrap();
    let pkg = dir.path().join("random.bpk");
    Detector::load("bevheight_golden_small", None, &device)
        .unwrap()
        .save_package(&pkg, "random")
        .unwrap();
    let mut other = ModelConfig::golden_small();
    other.decode.score_threshold = 0.3;
    let preset = dir.path().join("other.yaml");
    std::fs::write(&preset, other.to_yaml().unwrap()).unwrap();
    let err = Detector::load(&preset, Some(&pkg), &device).unwrap_err();
    assert!(
        matches!(
            err,
            DetectorError::Package(PackageError::PresetMismatch { .. })
        ),
        "{err}"
    );
    let msg = err.to_string();
    assert!(
        msg.contains("score_threshold") && msg.contains("random.bpk"),
        "{msg}"
    );
}

#[test]
fn bad_weights_files_give_named_errors() {
    let device = Device::flex();
    let dir = tempfile::tempdir().unwrap();
    // Weights of the golden (R18 base 8) into the R50 preset: key shapes named.
    let err = Detector::load(
        "bevheight_r50_dair_102_128x128",
        Some(&official_state_dict()),
        &device,
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("backbone.img_backbone") && err.contains("shape"),
        "{}",
        &err[..err.len().min(600)]
    );
    // A truncated checkpoint.
    let bytes = std::fs::read(golden("bevheight.ckpt")).unwrap();
    let cut = dir.path().join("cut.ckpt");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let err = Detector::load("bevheight_golden_small", Some(&cut), &device)
        .unwrap_err()
        .to_string();
    assert!(err.contains("cut.ckpt"), "{err}");
    // A corrupt package.
    let junk = dir.path().join("junk.bpk");
    std::fs::write(&junk, b"not a burnpack file at all").unwrap();
    let err = Detector::load_package(&junk, &device)
        .unwrap_err()
        .to_string();
    assert!(err.contains("junk.bpk"), "{err}");
    // A missing file.
    let err = Detector::load(
        "bevheight_golden_small",
        Some(&dir.path().join("absent.safetensors")),
        &device,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("absent.safetensors"), "{err}");
    // Bins that disagree with the checkpoint's frustum buffer.
    let mut cfg = ModelConfig::golden_small();
    cfg.bins.alpha = 1.0;
    let preset = dir.path().join("uniform_bins.yaml");
    std::fs::write(&preset, cfg.to_yaml().unwrap()).unwrap();
    let err = Detector::load(&preset, Some(&golden("bevheight.ckpt")), &device)
        .unwrap_err()
        .to_string();
    assert!(err.contains("frustum") && err.contains("bin 1"), "{err}");
}

#[test]
fn a_frame_of_the_wrong_size_is_refused_with_both_sizes() {
    let det = Detector::load("bevheight_golden_small", None, &Device::flex()).unwrap();
    let calibration = calib::load_complete(&repo("calib/roadside_example.yaml")).unwrap();
    let geo = det.geometry(&calibration, 1).unwrap();
    let frame = Frame {
        stamp_ns: 0,
        frame_id: "cam".into(),
        image: image::RgbImage::new(1280, 720),
    };
    let err = det.detect(&frame, &geo).unwrap_err().to_string();
    assert!(err.contains("1280") && err.contains("1920"), "{err}");
    // A geometry for another model configuration.
    let r50 = Detector::load("bevheight_r50_dair_102_128x128", None, &Device::flex()).unwrap();
    let other = r50.geometry(&calibration, 1).unwrap();
    let frame = Frame {
        image: golden_image(),
        ..frame
    };
    let err = det.detect(&frame, &other).unwrap_err().to_string();
    assert!(err.contains("1536") && err.contains("512"), "{err}");
}

#[test]
fn detect_and_import_commands_agree_with_the_library() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let run = |args: &[&str]| {
        let o = bin().args(args).output().unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stdout).to_string(),
            String::from_utf8_lossy(&o.stderr).to_string(),
        )
    };
    let image = golden("input_image_1920x1080.png");
    let calib_file = repo("calib/roadside_example.yaml");
    let ckpt = golden("bevheight.ckpt");
    let (code, stdout, stderr) = run(&[
        "detect",
        image.to_str().unwrap(),
        "--calib",
        calib_file.to_str().unwrap(),
        "--model",
        "bevheight_golden_small",
        "--weights",
        ckpt.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    let cli: bevheight::detector::Detections = serde_json::from_str(&stdout).unwrap();
    let det = Detector::load("bevheight_golden_small", Some(&ckpt), &Device::flex()).unwrap();
    // Through the same JSON parser as the CLI output (serde_json's float parsing is not
    // correctly rounded without its `float_roundtrip` feature: 1 ulp differences otherwise).
    let lib: bevheight::detector::Detections =
        serde_json::from_str(&serde_json::to_string(&detect_golden(&det)).unwrap()).unwrap();
    assert!(!lib.boxes.is_empty());
    assert_eq!(cli.boxes, lib.boxes);
    let png = image::open(out.join("input_image_1920x1080_boxes.png")).unwrap();
    assert_eq!((png.width(), png.height()), (1920, 1080));
    assert!(out.join("input_image_1920x1080_bev.png").is_file());
    let saved = std::fs::read_to_string(out.join("input_image_1920x1080_detections.json")).unwrap();
    assert_eq!(saved.trim(), stdout.trim());

    // import → package → detect without --model gives the same boxes.
    let pkg = dir.path().join("golden.bpk");
    let (code, _, stderr) = run(&[
        "import",
        ckpt.to_str().unwrap(),
        "--model",
        "bevheight_golden_small",
        "-o",
        pkg.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    let (code, stdout, stderr) = run(&[
        "detect",
        image.to_str().unwrap(),
        "--calib",
        calib_file.to_str().unwrap(),
        "--weights",
        pkg.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    let from_pkg: bevheight::detector::Detections = serde_json::from_str(&stdout).unwrap();
    assert_eq!(from_pkg.boxes, lib.boxes);

    // A calibration without extrinsics is named as the problem.
    let (code, _, stderr) = run(&[
        "detect",
        image.to_str().unwrap(),
        "--calib",
        repo("calib/camera_info_example.yaml").to_str().unwrap(),
        "--weights",
        pkg.to_str().unwrap(),
    ]);
    assert_ne!(code, Some(0));
    assert!(
        stderr.to_lowercase().contains("extrinsic") || stderr.contains("camera_to_road"),
        "{stderr}"
    );
    // No weights at all is refused rather than silently random.
    let (code, _, stderr) = run(&[
        "detect",
        image.to_str().unwrap(),
        "--calib",
        calib_file.to_str().unwrap(),
        "--model",
        "bevheight_golden_small",
    ]);
    assert_ne!(code, Some(0));
    assert!(stderr.contains("--weights"), "{stderr}");
}

#[test]
fn preset_from_official_rebuilds_the_golden_preset() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("p.yaml");
    let o = bin()
        .args([
            "preset",
            "from-official",
            golden("bevheight_meta.json").to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let built = ModelConfig::from_yaml(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(built, ModelConfig::golden_small());
    // A config missing a dict names the key.
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, r#"{"backbone_conf": {}}"#).unwrap();
    let o = bin()
        .args([
            "preset",
            "from-official",
            bad.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("missing key"), "{err}");
}

/// Every float tensor of a network, by name, as f32 values.
fn named_tensors(detector: &Detector) -> Vec<(String, Vec<f32>)> {
    use burn::store::ModuleSnapshot;
    detector
        .model()
        .collect(None, None, false)
        .into_iter()
        .filter(|t| t.dtype == burn::tensor::DType::F32)
        .map(|t| {
            let bytes = t.to_bytes().unwrap();
            let values = bytes
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
                .collect();
            (t.name.clone(), values)
        })
        .collect()
}

#[test]
fn average_command_writes_the_mean_package_and_refuses_mixed_presets() {
    let device = Device::flex();
    let dir = tempfile::tempdir().unwrap();
    let trained = dir.path().join("golden.bpk");
    Detector::load(
        "bevheight_golden_small",
        Some(&golden("bevheight.ckpt")),
        &device,
    )
    .unwrap()
    .save_package(&trained, "bevheight.ckpt")
    .unwrap();
    let random = dir.path().join("random.bpk");
    Detector::load("bevheight_golden_small", None, &device)
        .unwrap()
        .save_package(&random, "random")
        .unwrap();
    let run = |args: &[&str]| {
        let o = bin().args(args).output().unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).to_string(),
        )
    };
    let path = |p: &Path| p.to_str().unwrap().to_string();

    // The mean of the trained and the random network, tensor by tensor.
    let mean = dir.path().join("mean.bpk");
    let (code, stderr) = run(&[
        "average",
        &path(&trained),
        &path(&random),
        "-o",
        &path(&mean),
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    let a = named_tensors(&Detector::load_package(&trained, &device).unwrap());
    let b = named_tensors(&Detector::load_package(&random, &device).unwrap());
    let m = named_tensors(&Detector::load_package(&mean, &device).unwrap());
    assert!(
        a.len() > 100 && a.len() == m.len(),
        "{} {}",
        a.len(),
        m.len()
    );
    let mut differing = 0;
    for (((name, x), (_, y)), (mname, z)) in a.iter().zip(&b).zip(&m) {
        assert_eq!(name, mname);
        for ((x, y), z) in x.iter().zip(y).zip(z) {
            assert_eq!(*z, ((f64::from(*x) + f64::from(*y)) / 2.0) as f32, "{name}");
            differing += usize::from(x != y);
        }
    }
    assert!(differing > 10_000, "the two inputs differ: {differing}");

    // Copies of one network average to it: the same boxes.
    let same = dir.path().join("same.bpk");
    let (code, stderr) = run(&[
        "average",
        &path(&trained),
        &path(&trained),
        "-o",
        &path(&same),
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    assert_eq!(
        detect_golden(&Detector::load_package(&same, &device).unwrap()).boxes,
        detect_golden(&Detector::load_package(&trained, &device).unwrap()).boxes
    );

    // Another preset is refused by name, and nothing is written.
    let mut other = ModelConfig::golden_small();
    other.decode.score_threshold = 0.3;
    let other_pkg = dir.path().join("other.bpk");
    Detector::new(
        other.clone(),
        bevheight::model::BevHeight::new(&other, &device),
        device.clone(),
    )
    .save_package(&other_pkg, "other")
    .unwrap();
    let refused = dir.path().join("refused.bpk");
    let (code, stderr) = run(&[
        "average",
        &path(&trained),
        &path(&other_pkg),
        "-o",
        &path(&refused),
    ]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains("other.bpk") && stderr.contains("another preset"),
        "{stderr}"
    );
    assert!(!refused.exists());
    let (code, stderr) = run(&["average", &path(&trained), "-o", &path(&refused)]);
    assert_eq!(code, Some(2), "one input is a usage error: {stderr}");
    let not_a_package = dir.path().join("mean.safetensors");
    let (code, stderr) = run(&[
        "average",
        &path(&trained),
        &path(&trained),
        "-o",
        &path(&not_a_package),
    ]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("must end in .bpk"), "{stderr}");
    assert!(!not_a_package.exists());
}
