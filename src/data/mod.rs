//! Data: dataset readers and the synthetic roadside scene generator.

pub mod synth;
