//! The three model types (BEVDepth, BEVHeight, BEVHeight++) through one Detector: geometry
//! with one or two lift tables, the shared HeightNet split into depth/height/context, two
//! pools, DHFusion, the same head and decoder.

use std::path::Path;

use bevheight::calib;
use bevheight::detector::Detector;
use bevheight::frame::Frame;
use bevheight::geometry::LiftKind;
use bevheight::model::config::ModelType;
use burn::tensor::{Device, Tensor, TensorData};

fn calibration() -> bevheight::calib::Calibration {
    calib::load_complete(&Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/roadside_example.yaml"))
        .expect("example calibration")
}

fn frame() -> Frame {
    let image = image::RgbImage::from_fn(1920, 1080, |x, y| {
        image::Rgb([(x % 251) as u8, (y % 241) as u8, ((x + y) % 239) as u8])
    });
    Frame {
        stamp_ns: 42,
        frame_id: "cam".into(),
        image,
    }
}

#[test]
fn every_model_type_detects_through_the_same_detector() {
    let device = Device::flex();
    for (preset, kind, lifts) in [
        (
            "bevheight_golden_small",
            ModelType::Bevheight,
            vec![LiftKind::Height],
        ),
        ("bevdepth_small", ModelType::Bevdepth, vec![LiftKind::Depth]),
        (
            "bevheight_plus_small",
            ModelType::BevheightPlus,
            vec![LiftKind::Depth, LiftKind::Height],
        ),
    ] {
        let det = Detector::load(preset, None, &device).unwrap();
        assert_eq!(det.config().model_type, kind);
        let geo = det.geometry(&calibration(), 3).unwrap();
        assert_eq!(geo.tables.len(), lifts.len(), "{preset}");
        for (table, (frustum, kind)) in geo.tables.iter().zip(geo.frustums.iter().zip(&lifts)) {
            assert_eq!(table.frustum.bins, frustum.bins.len());
            assert!(table.kept() > 0, "{preset}: {kind:?} table keeps no point");
        }
        let out = det.detect(&frame(), &geo).unwrap();
        assert_eq!(out.generation, 3);
        for b in &out.boxes {
            assert!(
                b.centre.iter().chain(&b.size).all(|v| v.is_finite()),
                "{preset}"
            );
        }
        println!(
            "{preset}: {} boxes, {:.0} ms",
            out.boxes.len(),
            out.timings.total_ms
        );
    }
}

#[test]
fn bevheight_plus_appends_the_height_distribution_and_fuses_two_bevs() {
    let device = Device::flex();
    let det = Detector::load("bevheight_plus_small", None, &device).unwrap();
    let cfg = det.config().clone();
    let geo = det.geometry(&calibration(), 1).unwrap();
    let pools = det.prepare(&geo).unwrap();
    let img = Tensor::<4>::random(
        [1, 3, cfg.input.height, cfg.input.width],
        burn::tensor::Distribution::Normal(0.0, 1.0),
        &device,
    );
    let mlp = Tensor::<2>::from_data(TensorData::new(geo.mlp_input.to_vec(), [1, 27]), &device);
    let out = det.model().forward_lifts(img, mlp, &pools);
    let (fh, fw) = cfg.feature_size();
    let depth = out.depth_prob.clone().expect("depth distribution");
    assert_eq!(depth.dims(), [1, 49, fh, fw]);
    assert_eq!(out.height_prob.dims(), [1, 16, fh, fw]);
    // Each distribution sums to one per pixel.
    for p in [depth, out.height_prob.clone()] {
        let err: f32 = (p.sum_dim(1) - 1.0).abs().max().into_scalar();
        assert!(err < 1e-5, "softmax sums off by {err}");
    }
    assert_eq!(out.bev_lifts.len(), 2);
    for bev in &out.bev_lifts {
        assert_eq!(bev.dims(), [1, 32, 64, 64]);
    }
    // The last 16 BEV channels are the pooled height probabilities: their sum over channels is
    // the total probability mass that landed in each cell, so over the whole grid it equals the
    // number of (pixel, bin) mass kept by the height table, at most fH·fW.
    let bev_h = out.bev_lifts[1].clone();
    let mass: f32 = bev_h.narrow(1, 16, 16).sum().into_scalar();
    assert!(mass > 0.0 && mass <= (fh * fw) as f32 + 1e-3, "mass {mass}");
    assert_eq!(out.bev_feat.dims(), [1, 32, 64, 64]);
    let fused_vs_depth: f32 = (out.bev_feat.clone() - out.bev_lifts[0].clone())
        .abs()
        .max()
        .into_scalar();
    assert!(fused_vs_depth > 0.0, "DHFusion changed nothing");
}
