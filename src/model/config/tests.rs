//! Tests of the model configuration: presets, the official dict, validation, geometry.

use super::*;

const GOLDEN_META: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/official_bevheight/bevheight_meta.json"
);
const SMALL_PRESET: &str = include_str!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/config/models/bevheight_golden_small.yaml"
));
const R50_PRESET: &str = include_str!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/config/models/bevheight_r50_dair_102_128x128.yaml"
));

#[test]
fn official_golden_config_matches_small_preset() {
    let Ok(text) = std::fs::read_to_string(GOLDEN_META) else {
        panic!("golden meta not found at {GOLDEN_META}");
    };
    let meta: serde_json::Value = serde_json::from_str(&text).expect("meta JSON");
    let official = ModelConfig::from_official(&meta["config"]).expect("official config");
    let preset = ModelConfig::from_yaml(SMALL_PRESET).expect("preset");
    assert_eq!(official, preset);
    assert_eq!(official.feature_size(), (18, 32));
    assert_eq!(
        (official.grid.nx(), official.grid.ny(), official.grid.nz()),
        (128, 128, 1)
    );
}

#[test]
fn r50_preset_validates_with_official_shapes() {
    let cfg = ModelConfig::from_yaml(R50_PRESET).expect("preset");
    assert_eq!(
        cfg.img_backbone.stage_channels(),
        vec![256, 512, 1024, 2048]
    );
    assert_eq!(cfg.feature_size(), (54, 96));
    assert_eq!(cfg.bev_backbone.stage_channels(), vec![160, 320, 640]);
    assert_eq!(cfg.head.num_classes(), vec![1, 2, 2, 1, 2, 2]);
}

#[test]
fn grid_cells_follow_the_official_truncation_like_the_lift_tables() {
    // 0.3 / 0.1 = 2.9999999999999996: the official LongTensor gives 2 cells.
    let grid = BevGridConfig {
        x: [0.0, 0.3, 0.1],
        y: [-51.2, 51.2, 0.8],
        z: [-5.0, 3.0, 8.0],
    };
    assert_eq!((grid.nx(), grid.ny(), grid.nz()), (2, 128, 1));
    assert_eq!(crate::geometry::Axis::new(0.0, 0.3, 0.1).cells(), grid.nx());
    for (name, text) in PRESETS {
        let cfg = ModelConfig::from_yaml(text).unwrap_or_else(|e| panic!("{name}: {e}"));
        let geo = cfg.geometry_config().grid;
        assert_eq!(
            (cfg.grid.nx(), cfg.grid.ny()),
            (geo.x.cells(), geo.y.cells()),
            "{name}"
        );
    }
}

#[test]
fn every_shipped_preset_parses_and_round_trips() {
    for (name, text) in PRESETS {
        let cfg = ModelConfig::from_yaml(text).unwrap_or_else(|e| panic!("{name}: {e}"));
        let again = ModelConfig::from_yaml(&cfg.to_yaml().expect("yaml")).expect("reparse");
        assert_eq!(cfg, again, "{name}");
    }
    let r101 = ModelConfig::r101_dair_v2x_102();
    assert_eq!((r101.grid.nx(), r101.grid.ny()), (256, 256));
    assert_eq!(r101.img_backbone.arch().map(|a| a.1[2]), Some(23));
    assert_eq!(ModelConfig::r50_dair_v2x_102().grid.nx(), 128);
    assert!(ModelConfig::preset("nope").is_none());
}

/// The dotted paths of every leaf where two configurations differ (field by field over the
/// parsed [`ModelConfig`]s, via their serialised form).
fn differing_fields(a: &ModelConfig, b: &ModelConfig) -> Vec<String> {
    fn walk(path: &str, a: &serde_yaml::Value, b: &serde_yaml::Value, out: &mut Vec<String>) {
        use serde_yaml::Value;
        match (a, b) {
            (Value::Mapping(ma), Value::Mapping(mb)) => {
                let keys: Vec<&Value> = ma.keys().chain(mb.keys()).collect();
                let mut seen = Vec::new();
                for k in keys {
                    if seen.contains(&k) {
                        continue;
                    }
                    seen.push(k);
                    let name = k.as_str().unwrap_or("?");
                    let p = if path.is_empty() {
                        name.to_string()
                    } else {
                        format!("{path}.{name}")
                    };
                    match (ma.get(k), mb.get(k)) {
                        (Some(x), Some(y)) => walk(&p, x, y, out),
                        _ => out.push(p),
                    }
                }
            }
            _ if a != b => out.push(path.to_string()),
            _ => {}
        }
    }
    let va = serde_yaml::to_value(a).expect("serialise");
    let vb = serde_yaml::to_value(b).expect("serialise");
    let mut out = Vec::new();
    walk("", &va, &vb, &mut out);
    out.sort();
    out
}

fn assert_bins(values: &[f64], n: usize, first: f64, mid: f64, last: f64, name: &str) {
    assert_eq!(values.len(), n, "{name}: bin count");
    for (what, got, want) in [
        ("first", values[0], first),
        ("middle", values[n / 2], mid),
        ("last", values[n - 1], last),
    ] {
        assert!(
            (got - want).abs() < 1e-4,
            "{name}: {what} bin {got} ≠ {want}"
        );
    }
}

#[test]
fn synthetic_presets_share_every_weight_shape() {
    // The 320, 640 and 1280 presets fine-tune from each other's weights, and the 0.6 m one
    // from the 640 weights: they may differ only in the input size or the BEV grid.
    let get = |n: &str| ModelConfig::preset(n).unwrap_or_else(|| panic!("preset {n}"));
    let p640 = get("bevheight_synth_tiny_640");
    for other in ["bevheight_synth_tiny", "bevheight_synth_tiny_1280"] {
        assert_eq!(
            differing_fields(&p640, &get(other)),
            ["input.height", "input.width"],
            "{other}"
        );
    }
    assert_eq!(
        differing_fields(&p640, &get("bevheight_synth_tiny_640_fine")),
        ["decode.voxel_size", "grid.x", "grid.y"]
    );
    let p1280 = get("bevheight_synth_tiny_1280");
    assert_eq!((p1280.input.width, p1280.input.height), (1280, 704));
}

#[test]
fn rope3d_presets_differ_from_dair_only_where_the_spec_says() {
    let get = |n: &str| ModelConfig::preset(n).unwrap_or_else(|| panic!("preset {n}"));
    let dair50 = get("bevheight_r50_dair_102_128x128");
    let rope50 = get("bevheight_r50_rope3d_102_128x128");
    let rope50_140 = get("bevheight_r50_rope3d_140_176x176");
    let dair_plus = get("bevheight_plus_r101_dair_102_256x256");
    let rope_plus = get("bevheight_plus_r101_rope3d_102_256x256");

    // Spec §1.1: the Rope3D configs are the DAIR ones with d_bound [-1.5, 3.0, 180] (the
    // class filter, pkl names and epochs are not model fields). Alpha stays 1.5.
    assert_eq!(
        differing_fields(&dair50, &rope50),
        ["bins.count", "bins.max_m", "bins.min_m"]
    );
    // The 140 m config (spec §1.1 table + the official coder ranges): grid and coder only.
    assert_eq!(
        differing_fields(&rope50, &rope50_140),
        [
            "decode.pc_range",
            "decode.post_center_range",
            "grid.x",
            "grid.y"
        ]
    );
    assert_eq!((rope50_140.grid.nx(), rope50_140.grid.ny()), (176, 176));
    assert_eq!(rope50_140.grid.x, [0.0, 140.8, 0.8]);
    assert_eq!(rope50_140.grid.y, [-70.4, 70.4, 0.8]);
    assert_eq!((rope50.grid.nx(), rope50.grid.ny()), (128, 128));
    // BEVHeight++ Rope3D (spec §1.6): h_bound [-1.5, 3.0, 80]; the count is unchanged.
    assert_eq!(
        differing_fields(&dair_plus, &rope_plus),
        ["bins.max_m", "bins.min_m"]
    );
    assert_eq!(rope_plus.lift_bins(), vec![202, 80]);
    assert_eq!(rope_plus.head.tasks, dair_plus.head.tasks);

    // Bin values. [BH]: h_i = -1.5 + 4.5·(i/180)^1.5 → -1.5, 0.090990 (i = 90), 2.9626.
    assert_bins(
        &rope50.height_spec().values(),
        180,
        -1.5,
        -1.5 + 4.5 * 0.5f64.powf(1.5),
        2.962557,
        "bevheight rope3d",
    );
    assert_eq!(rope50.height_spec(), rope50_140.height_spec());
    // [BHP]: h_i = -1.5 + 4.5·i/80 = -1.5 + 0.05625·i → -1.5, 0.75 (i = 40), 2.94375.
    assert_bins(
        &rope_plus.height_spec().values(),
        80,
        -1.5,
        0.75,
        2.94375,
        "bevheight++ rope3d",
    );
    // The DAIR sibling keeps the spec's DAIR bins: -2.0, -1.29289 (i = 45), -0.03324.
    assert_bins(
        &dair50.height_spec().values(),
        90,
        -2.0,
        -1.29289,
        -0.03324,
        "bevheight dair",
    );
}

#[test]
fn geometry_config_of_r50_is_the_official_dair_geometry() {
    let geo = ModelConfig::r50_dair_v2x_102().geometry_config();
    assert_eq!(geo, crate::geometry::GeometryConfig::dair_r50_102());
}

#[test]
fn validate_rejects_sizes_the_necks_cannot_align() {
    let mut cfg = ModelConfig::from_yaml(R50_PRESET).expect("preset");
    assert_eq!(cfg.img_backbone.max_output_stride(), 32);
    assert_eq!(cfg.bev_backbone.max_output_stride(), 8);
    cfg.input.height = 432; // divisible by 16 but not 32: layer4 would be 14 rows, not 13.5
    let err = cfg.validate().expect_err("432 rows").to_string();
    assert!(
        err.contains("432x1536") && err.contains("multiples of 32"),
        "{err}"
    );
    cfg.input.height = 448;
    cfg.validate().expect("448 rows align");
    cfg.grid.x[1] = 100.0; // 125 columns
    let err = cfg.validate().expect_err("125 columns").to_string();
    assert!(
        err.contains("grid") && err.contains("multiples of 8"),
        "{err}"
    );
}

#[test]
fn validate_rejects_channel_mismatch() {
    let mut cfg = ModelConfig::from_yaml(R50_PRESET).expect("preset");
    cfg.img_neck.in_channels[0] = 64;
    assert!(matches!(cfg.validate(), Err(ConfigError::Inconsistent(_))));
}
