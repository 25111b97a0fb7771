//! Data: dataset readers and converters, per-pixel height maps, the ground-truth side channel,
//! boxes on the wire, and the synthetic roadside scene generator.

pub mod convert;
pub mod height_map;
pub mod labels;
pub mod sidecar;
pub mod synth;
