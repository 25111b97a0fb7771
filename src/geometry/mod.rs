//! Geometry: frames, bins, frustum, height/depth lifting, BEV grid and lift tables.

pub mod lift_table;

pub use lift_table::{FrustumShape, LiftTable};
