//! Malformed inputs of every kind the node receives, each refused with its own cause, counted
//! in the diagnostics, and never a panic; refused calibration leaves the old one in place.

use std::time::Duration;

use crate::support::camera_info;
use bevheight::calib::{CalibFormat, CalibrationFile, CameraPose, Extrinsics, Intrinsics};
use bevheight::frame::{decode_compressed, decode_raw};
use bevheight::geometry::GeometryConfig;
use bevheight::live::{
    CalibrationStore, Diagnostics, Level, ParamValue, StampedTransform, StoreConfig, TfBuffer,
};
use image::codecs::jpeg::JpegEncoder;
use image::codecs::png::PngEncoder;
use image::{ExtendedColorType, ImageEncoder, Rgb, RgbImage};

fn jpeg() -> Vec<u8> {
    let img = RgbImage::from_fn(64, 48, |x, y| Rgb([x as u8 * 4, y as u8 * 5, 128]));
    let mut out = Vec::new();
    JpegEncoder::new_with_quality(&mut out, 90)
        .write_image(&img, 64, 48, ExtendedColorType::Rgb8)
        .unwrap();
    out
}

fn png() -> Vec<u8> {
    let img = RgbImage::new(8, 8);
    let mut out = Vec::new();
    PngEncoder::new(&mut out)
        .write_image(&img, 8, 8, ExtendedColorType::Rgb8)
        .unwrap();
    out
}

fn tf(translation: [f64; 3], rotation: [f64; 4]) -> StampedTransform {
    StampedTransform {
        parent: "road".into(),
        child: "camera_optical".into(),
        stamp_ns: 5,
        translation,
        rotation,
    }
}

#[test]
fn every_malformed_input_is_counted_by_its_cause() {
    let mut diag = Diagnostics::new(5_000_000_000, 50);
    let now = 1_000;
    let mut causes = Vec::new();
    let mut count = |cause: &'static str, diag: &mut Diagnostics| {
        diag.record_malformed(cause, now);
        causes.push(cause);
    };

    // Raw images.
    let rgb = [0u8; 4 * 3 * 2];
    for (enc, w, h, step, data, want) in [
        ("rgb8", 4, 2, 11, &rgb[..], "step_too_small"),
        ("rgb8", 0, 2, 12, &rgb[..], "zero_size"),
        ("yuv422", 4, 2, 12, &rgb[..], "unknown_encoding"),
        ("rgb8", 4, 2, 12, &rgb[..20], "data_too_short"),
        ("mono8", 4, 2, 4, &[][..], "empty_data"),
    ] {
        let e = decode_raw(enc, w, h, step, false, data).unwrap_err();
        assert_eq!(e.cause(), want, "{e}");
        count(e.cause(), &mut diag);
    }

    // Compressed images.
    let good = jpeg();
    let truncated = &good[..good.len() / 2];
    let mut corrupt = vec![0xff, 0xd8, 0xff, 0xc0, 0x00, 0x03];
    corrupt.extend([0x42; 64]);
    corrupt.extend([0xff, 0xd9]);
    for (format, data, want) in [
        ("jpeg", truncated, "truncated_compressed"),
        ("jpeg", &corrupt[..], "corrupt_compressed"),
        ("theora", &good[..], "unsupported_format"),
        ("bgr8; jpeg compressed bgr8", &png()[..], "format_mismatch"),
    ] {
        let e = decode_compressed(format, data).unwrap_err();
        assert_eq!(e.cause(), want, "{e}");
        assert!(e.to_string().contains("field `"), "names the field: {e}");
        count(e.cause(), &mut diag);
    }

    // Calibration: the store holds a valid calibration throughout.
    let store = CalibrationStore::new(StoreConfig::new(GeometryConfig::dair_r50_102())).unwrap();
    let pose = CameraPose {
        x: 0.0,
        y: 0.0,
        z: 6.0,
        roll_deg: 0.5,
        pitch_deg: 12.0,
        yaw_deg: 0.0,
    };
    let file = CalibrationFile {
        format: CalibFormat::BevheightYaml,
        camera_name: None,
        intrinsics: Intrinsics::pinhole(2000.0, 2000.0, 960.0, 540.0, 1920, 1080),
        extrinsics: Some(Extrinsics::from_pose(&pose)),
    };
    store.set_file(&file).unwrap();
    let before = store.calibration().unwrap();
    let generation = store.generation();

    let mut nan_k = [2000.0, 0.0, 960.0, 0.0, 2000.0, 540.0, 0.0, 0.0, 1.0];
    nan_k[2] = f64::NAN;
    for (k, want) in [
        ([0.0; 9], "camera_info_uncalibrated"),
        (nan_k, "camera_info_k_not_finite"),
    ] {
        let r = store.set_camera_info(&camera_info(k)).unwrap_err();
        assert_eq!(r.cause, want, "{}", r.reason);
        count(r.cause, &mut diag);
    }

    let mut buf = TfBuffer::default();
    for (t, want) in [
        (
            tf([f64::NAN, 0.0, 6.0], [0.0, 0.0, 0.0, 1.0]),
            "tf_not_finite",
        ),
        (
            tf([0.0, 0.0, 6.0], [0.0, 0.0, 0.0, 0.9]),
            "tf_non_unit_quaternion",
        ),
        (
            tf([0.0, 0.0, 6.0], [0.0, 0.0, 0.0, f64::NAN]),
            "tf_not_finite",
        ),
    ] {
        let e = buf.set_transform(&t, false).unwrap_err();
        assert_eq!(e.cause(), want, "{e}");
        count(e.cause(), &mut diag);
    }
    assert!(
        !buf.has_frame("camera_optical"),
        "refused transforms are not stored"
    );

    // An out-of-range pose parameter, and a set with one bad value among good ones.
    for set in [
        vec![("camera.pose.pitch", ParamValue::Double(120.0))],
        vec![
            ("camera.pose.pitch", ParamValue::Double(15.0)),
            ("camera.pose.roll", ParamValue::Double(1.0)),
            ("camera.pose.yaw", ParamValue::Double(400.0)),
        ],
    ] {
        let r = store.set_pose_parameters(&set);
        assert!(!r.successful);
        assert!(r.reason.contains("none applied"), "{}", r.reason);
        count("pose_parameters_invalid", &mut diag);
    }

    // Nothing changed in the store.
    assert_eq!(store.calibration().unwrap(), before);
    assert_eq!(store.generation(), generation);
    assert!(store.wait_for_generation(generation, Duration::from_secs(60)));
    let snapshot = store.current().unwrap();
    assert_eq!(snapshot.generation, generation);
    assert_eq!(snapshot.calibration, before.0);
    assert_eq!(store.status().rejected.values().sum::<u64>(), 4);

    // Every cause is its own counter.
    let report = diag.report(now);
    let mut distinct = causes.clone();
    distinct.sort_unstable();
    distinct.dedup();
    assert!(distinct.len() >= 14, "{} distinct causes", distinct.len());
    for cause in &distinct {
        let n = causes.iter().filter(|c| *c == cause).count().to_string();
        assert_eq!(
            report.get(&format!("malformed.{cause}")),
            Some(n.as_str()),
            "{cause}"
        );
    }
    assert_eq!(report.get("malformed.tf_not_finite"), Some("2"));
    assert_eq!(
        report.level,
        Level::Error,
        "no images and no calibration status yet"
    );
    diag.set_calibration(store.status());
    diag.record_input(now);
    assert_eq!(
        diag.report(now).level,
        Level::Warn,
        "malformed inputs in the window"
    );
}
