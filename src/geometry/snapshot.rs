//! The geometry snapshot: everything the network needs from one calibration generation.
//!
//! A snapshot is immutable. The node builds a new one off the hot path when the calibration
//! changes and swaps it in atomically; a frame keeps the snapshot it started with.

use std::sync::atomic::{AtomicU64, Ordering};

use serde::{Deserialize, Serialize};

use super::bins::BinSpec;
use super::frames::GroundPlane;
use super::frustum::Frustum;
use super::grid::BevGrid;
use super::image_transform::ImageTransform;
use super::lift::LiftCamera;
use super::lift_table::LiftTable;
use super::mlp_input::mlp_input;
use super::tables::{LiftKind, build_table};
use crate::calib::Calibration;

/// The lift geometry a model needs: input size, stride, bins and BEV grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GeometryConfig {
    /// Network input width in pixels.
    pub input_width: u32,
    /// Network input height in pixels.
    pub input_height: u32,
    /// Feature-map stride (`downsample_factor`).
    pub stride: u32,
    /// The lifts of the model: one height lift (BEVHeight), one depth lift (BEVDepth) or both
    /// (BEVHeight++), in the model's order.
    pub lifts: Vec<BinSpec>,
    /// The BEV grid pooled into.
    pub grid: BevGrid,
}

impl GeometryConfig {
    /// The official DAIR-V2X-I R50 102 m 128×128 geometry (864×1536, stride 16, 90 bins).
    pub fn dair_r50_102() -> Self {
        Self {
            input_width: 1536,
            input_height: 864,
            stride: 16,
            lifts: vec![BinSpec::dair_height()],
            grid: BevGrid::dair_102_128(),
        }
    }
}

/// Why a geometry snapshot could not be built.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GeometryError {
    /// The input size is not a multiple of the stride, or is zero.
    #[error("input {width}×{height} must be a positive multiple of the stride {stride}")]
    BadInput {
        /// Input width.
        width: u32,
        /// Input height.
        height: u32,
        /// Stride.
        stride: u32,
    },
    /// A lift has no bins.
    #[error("lift {index} has no bins: check its min/max/count/step")]
    NoBins {
        /// Index of the lift.
        index: usize,
    },
    /// The grid has no cells.
    #[error("the BEV grid has no cells: check x/y/z bounds and steps")]
    EmptyGrid,
}

/// Source of [`Geometry::id`].
static NEXT_GEOMETRY_ID: AtomicU64 = AtomicU64::new(1);

/// One calibration generation's geometry: lift camera, frustums, lift tables and MLP input.
#[derive(Debug, Clone)]
pub struct Geometry {
    /// Process-unique identity of this snapshot (clones share it): lets consumers cache
    /// per-snapshot device data (e.g. pooling indices) without comparing tables.
    pub id: u64,
    /// Monotonic calibration generation this snapshot belongs to.
    pub generation: u64,
    /// The calibration it was built from.
    pub calibration: Calibration,
    /// The configuration it was built for.
    pub config: GeometryConfig,
    /// Original image → network input.
    pub ida: ImageTransform,
    /// The lift camera.
    pub camera: LiftCamera,
    /// One frustum per lift.
    pub frustums: Vec<Frustum>,
    /// One lift table per lift.
    pub tables: Vec<LiftTable>,
    /// The 27-value camera-aware MLP input.
    pub mlp_input: [f32; 27],
    /// Camera height above the reference plane, metres.
    pub reference_height: f64,
}

impl Geometry {
    /// Builds the snapshot for a calibration with the official test-time image transform.
    pub fn build(
        calibration: &Calibration,
        config: &GeometryConfig,
        generation: u64,
    ) -> Result<Self, GeometryError> {
        let intr = &calibration.intrinsics;
        let ida = ImageTransform::official_test(
            intr.width,
            intr.height,
            config.input_width,
            config.input_height,
        );
        Self::build_with_transform(calibration, config, ida, generation)
    }

    /// Builds the snapshot for a calibration and an explicit image transform.
    pub fn build_with_transform(
        calibration: &Calibration,
        config: &GeometryConfig,
        ida: ImageTransform,
        generation: u64,
    ) -> Result<Self, GeometryError> {
        let (w, h, s) = (config.input_width, config.input_height, config.stride);
        if s == 0 || w == 0 || h == 0 || w % s != 0 || h % s != 0 {
            return Err(GeometryError::BadInput {
                width: w,
                height: h,
                stride: s,
            });
        }
        if config.grid.nx() == 0 || config.grid.ny() == 0 || config.grid.z.cells() == 0 {
            return Err(GeometryError::EmptyGrid);
        }
        let camera = LiftCamera::from_calibration(calibration, ida);
        let mut frustums = Vec::new();
        let mut tables = Vec::new();
        for (index, bins) in config.lifts.iter().enumerate() {
            if bins.is_empty() {
                return Err(GeometryError::NoBins { index });
            }
            let frustum = Frustum::new(w, h, s, bins);
            let kind = if bins.is_height() {
                LiftKind::Height
            } else {
                LiftKind::Depth
            };
            tables.push(build_table(&camera, &frustum, &config.grid, kind));
            frustums.push(frustum);
        }
        let extr = &calibration.extrinsics;
        let mlp_input = mlp_input(
            &calibration.intrinsics.k,
            &ida,
            &nalgebra::Matrix3::identity(),
            &extr.camera_to_road_matrix(),
        );
        Ok(Self {
            id: NEXT_GEOMETRY_ID.fetch_add(1, Ordering::Relaxed),
            generation,
            calibration: calibration.clone(),
            config: config.clone(),
            ida,
            camera,
            frustums,
            tables,
            mlp_input,
            reference_height: GroundPlane::from_extrinsics(extr).reference_height(),
        })
    }
}
