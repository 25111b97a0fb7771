//! The shipped presets (`config/models/*.yaml`, compiled in) and the YAML form of a
//! [`ModelConfig`].

use super::{ConfigError, ModelConfig};

/// The shipped presets: (name, YAML text) of every `config/models/*.yaml`.
pub const PRESETS: [(&str, &str); 18] = [
    (
        "bevheight_golden_small",
        include_str!("../../../config/models/bevheight_golden_small.yaml"),
    ),
    (
        "bevheight_r50_dair_102_128x128",
        include_str!("../../../config/models/bevheight_r50_dair_102_128x128.yaml"),
    ),
    (
        "bevheight_r101_dair_102_256x256",
        include_str!("../../../config/models/bevheight_r101_dair_102_256x256.yaml"),
    ),
    (
        "bevheight_r50_rope3d_102_128x128",
        include_str!("../../../config/models/bevheight_r50_rope3d_102_128x128.yaml"),
    ),
    (
        "bevheight_r50_rope3d_140_176x176",
        include_str!("../../../config/models/bevheight_r50_rope3d_140_176x176.yaml"),
    ),
    (
        "bevheight_plus_r101_dair_102_256x256",
        include_str!("../../../config/models/bevheight_plus_r101_dair_102_256x256.yaml"),
    ),
    (
        "bevheight_plus_r101_rope3d_102_256x256",
        include_str!("../../../config/models/bevheight_plus_r101_rope3d_102_256x256.yaml"),
    ),
    (
        "bevdepth_r101_dair_102_256x256",
        include_str!("../../../config/models/bevdepth_r101_dair_102_256x256.yaml"),
    ),
    (
        "bevheight_plus_small",
        include_str!("../../../config/models/bevheight_plus_small.yaml"),
    ),
    (
        "bevdepth_small",
        include_str!("../../../config/models/bevdepth_small.yaml"),
    ),
    (
        "bevheight_synth_tiny",
        include_str!("../../../config/models/bevheight_synth_tiny.yaml"),
    ),
    (
        "bevheight_synth_tiny_640",
        include_str!("../../../config/models/bevheight_synth_tiny_640.yaml"),
    ),
    (
        "bevheight_synth_tiny_1280",
        include_str!("../../../config/models/bevheight_synth_tiny_1280.yaml"),
    ),
    (
        "bevheight_synth_tiny_640_fine",
        include_str!("../../../config/models/bevheight_synth_tiny_640_fine.yaml"),
    ),
    (
        "bevdepth_synth_tiny",
        include_str!("../../../config/models/bevdepth_synth_tiny.yaml"),
    ),
    (
        "bevheight_plus_synth_tiny",
        include_str!("../../../config/models/bevheight_plus_synth_tiny.yaml"),
    ),
    (
        "bevheight_plus_tiny_ref",
        include_str!("../../../config/models/bevheight_plus_tiny_ref.yaml"),
    ),
    (
        "bevdepth_tiny_ref",
        include_str!("../../../config/models/bevdepth_tiny_ref.yaml"),
    ),
];

impl ModelConfig {
    /// A shipped preset by name (see [`PRESETS`]), or `None` for an unknown name.
    ///
    /// # Panics
    /// If a shipped preset fails to parse (checked by the unit tests).
    pub fn preset(name: &str) -> Option<Self> {
        PRESETS
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, text)| Self::from_yaml(text).expect("invariant: shipped preset is valid"))
    }

    /// The official DAIR-V2X-I R50 config (`bev_height_lss_r50_864_1536_128x128_102`).
    pub fn r50_dair_v2x_102() -> Self {
        Self::preset("bevheight_r50_dair_102_128x128").expect("invariant: preset exists")
    }

    /// The official DAIR-V2X-I R101 config (`bev_height_lss_r101_864_1536_256x256_102`).
    pub fn r101_dair_v2x_102() -> Self {
        Self::preset("bevheight_r101_dair_102_256x256").expect("invariant: preset exists")
    }

    /// The small configuration of the official golden data.
    pub fn golden_small() -> Self {
        Self::preset("bevheight_golden_small").expect("invariant: preset exists")
    }

    /// Parses a YAML preset and validates it.
    ///
    /// # Errors
    /// [`ConfigError::Yaml`] on a parse error, [`ConfigError::Inconsistent`] if it fails
    /// [`validate`](Self::validate).
    pub fn from_yaml(text: &str) -> Result<Self, ConfigError> {
        let cfg: Self = serde_yaml::from_str(text)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Serialises to YAML.
    ///
    /// # Errors
    /// Only if serde_yaml fails (not expected for this type).
    pub fn to_yaml(&self) -> Result<String, ConfigError> {
        Ok(serde_yaml::to_string(self)?)
    }
}
