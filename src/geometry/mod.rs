//! Geometry: frames, bins, frustum, height/depth lifting, BEV grid and lift tables.
//!
//! Everything here is pure f64 math on the calibration; the network only ever sees the
//! results (lift tables, MLP input), so a calibration change is a table rebuild.

pub mod bins;
pub mod frames;
pub mod frustum;
pub mod grid;
pub mod image_transform;
pub mod lift;
pub mod lift_table;
pub mod mirror;
pub mod mlp_input;
pub mod perturb;
pub mod snapshot;
pub mod tables;

pub use bins::BinSpec;
pub use frustum::Frustum;
pub use grid::{Axis, BevGrid};
pub use image_transform::ImageTransform;
pub use lift::LiftCamera;
pub use lift_table::{DROPPED, FrustumShape, LiftTable};
pub use snapshot::{Geometry, GeometryConfig, GeometryError};
pub use tables::{LiftKind, build_table, frustum_cells};
