//! DHFusion against a PyTorch reference written from the spec (`scripts/make_dh_fusion_fixture.py`,
//! committed fixture `tests/fixtures/dh_fusion/dh_fusion.safetensors`): 3 layers × 8 heads ×
//! 4 points × 2 queues on 32 channels over a 6×9 BEV, random sampling offsets of ±3 cells,
//! batch 1 and batch 2 (the official stack/reshape batch quirk).

use std::path::Path;

use bevheight::model::dh_fusion::{DhFusion, DhFusionConfig, FusionQuery};
use bevheight::parity::golden::read_all;
use burn::store::{ModuleSnapshot, PyTorchToBurnAdapter, SafetensorsStore};
use burn::tensor::{Device, Tensor, TensorData};

#[test]
fn dh_fusion_matches_the_pytorch_reference() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/dh_fusion/dh_fusion.safetensors");
    let device = Device::flex();
    let cfg = DhFusionConfig {
        channels: 32,
        heads: 8,
        points: 4,
        layers: 3,
        ffn_channels: 48,
        query: FusionQuery::Roadside,
    };
    let mut fusion = DhFusion::new(&cfg, &device);
    let mut store = SafetensorsStore::from_file(&path)
        .with_from_adapter(PyTorchToBurnAdapter)
        .allow_partial(true)
        .validate(true);
    let result = fusion.load_from(&mut store).expect("fixture loads");
    assert!(result.missing.is_empty(), "missing: {:?}", result.missing);
    assert!(result.errors.is_empty(), "errors: {:?}", result.errors);
    assert_eq!(result.applied.len(), 3 * 16);

    let t = read_all(&path).expect("fixture tensors");
    let dev = |name: &str| -> Tensor<4> {
        Tensor::from_data(
            TensorData::new(t[name].f32s.clone(), t[name].shape.clone()),
            &device,
        )
    };
    let (d, h) = (dev("input.bev_depth"), dev("input.bev_height"));
    for (name, got) in [
        (
            "output.b1",
            fusion.forward(d.clone().narrow(0, 0, 1), h.clone().narrow(0, 0, 1)),
        ),
        ("output.b2", fusion.forward(d, h)),
    ] {
        let want = &t[name];
        assert_eq!(got.dims().to_vec(), want.shape, "{name}");
        let got: Vec<f32> = got.into_data().try_to_vec().unwrap();
        let worst = got
            .iter()
            .zip(&want.f32s)
            .map(|(a, b)| (a - b).abs() / b.abs().max(1.0))
            .fold(0f32, f32::max);
        println!("{name}: max |Δ|/max(1,|ref|) = {worst:.2e}");
        // Feature-map tolerance of the BEVHeight golden README.
        assert!(worst <= 1e-4, "{name}: {worst}");
    }
}
