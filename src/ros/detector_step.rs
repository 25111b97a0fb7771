//! [`DetectStep`] backed by the crate's detector. TEMPORARY until `src/detector` lands on
//! main: loading refuses with a clear message, so the node's wiring builds and is tested.

use super::config::NodeConfig;
use super::step::DetectStep;

/// Loads the detector named by `model.preset` / `model.weights`.
pub fn load(config: &NodeConfig) -> anyhow::Result<Box<dyn DetectStep>> {
    anyhow::bail!(
        "model.preset {}: the detector is not merged into this branch yet",
        config.preset.display()
    )
}
