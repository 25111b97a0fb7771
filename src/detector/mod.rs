//! The Detector: one loaded network plus everything between a decoded [`Frame`] and road-frame
//! [`Box3d`]es. ROS-agnostic; the node, `detect`, `replay`, `eval` and `demo` all use it.
//!
//! ```text
//! let det = Detector::load("bevheight_golden_small", Some(weights), &Backend::Flex.device()?)?;
//! let geo = det.geometry(&calibration, generation)?;   // lift tables: once per calibration
//! let out = det.detect(&frame, &geo)?;                  // per frame
//! ```
//! A [`Geometry`] is built off the hot path; its pooling indices are uploaded on first use and
//! cached by [`Geometry::id`] (a few snapshots, so several cameras can share one Detector).
//! Optionally each frame also runs through [`TestView`]s (flipped, shifted) and through further
//! networks of the same preset (an ensemble); their head maps are averaged before one decode.

#![deny(missing_docs)]

pub mod backend;
pub mod boxes;
pub mod package;
pub mod preprocess;
pub mod settings;
mod snapshot_cache;
pub mod test_view;

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use burn::tensor::{Device, Tensor, TensorData};
use image::RgbImage;
use serde::{Deserialize, Serialize};

pub use backend::{Backend, BackendError};
pub use boxes::Box3d;
pub use package::{PackageError, resolve_preset};
pub use settings::{DetectionSettings, ScoreThresholdOutOfRange};
pub use test_view::TestView;

use snapshot_cache::SnapshotCache;

use crate::calib::Calibration;
use crate::frame::{Frame, FrameError};
use crate::geometry::mirror::{mirror_calibration, mirror_image};
use crate::geometry::mlp_input::mlp_input;
use crate::geometry::{Geometry, GeometryError};
use crate::model::decode::TaskMaps;
use crate::model::fused::InferenceNet;
use crate::model::view_average::average_views;
use crate::model::{BevHeight, ModelConfig, PoolIndex, decode, task_maps};

/// Why the Detector could not load or run.
#[derive(Debug, thiserror::Error)]
pub enum DetectorError {
    /// Preset or weights could not be loaded.
    #[error(transparent)]
    Package(#[from] PackageError),
    /// The backend is unavailable.
    #[error(transparent)]
    Backend(#[from] BackendError),
    /// The frame is unusable (e.g. its size differs from the calibration's).
    #[error("frame: {0}")]
    Frame(#[from] FrameError),
    /// The lift geometry could not be built for this calibration.
    #[error("geometry: {0}")]
    Geometry(#[from] GeometryError),
    /// A detection setting out of range.
    #[error(transparent)]
    Settings(#[from] ScoreThresholdOutOfRange),
    /// Test-time flipping needs a BEV grid (and head grid) symmetric about `y = 0`.
    #[error(
        "test-time flip needs a BEV grid symmetric about y = 0, but the preset's grid y is \
         [{lower}, {upper}] (head pc_range y {pc_range_y}): centre grid.y and decode.pc_range \
         on 0 or run without the flip"
    )]
    FlipNeedsSymmetricGrid {
        /// Grid y lower bound, metres.
        lower: f64,
        /// Grid y upper bound, metres.
        upper: f64,
        /// The decoder's `pc_range[1]`, metres.
        pc_range_y: f32,
    },
    /// An ensemble member of another preset.
    #[error(
        "an ensemble member must be a package of the same preset (input, bins, grid, widths) \
         as the main weights: import it for that preset"
    )]
    EnsembleMismatch,
    /// The geometry was built for another model configuration.
    #[error(
        "geometry was built for input {geo_w}×{geo_h} / stride {geo_s}, but the model takes \
         {w}×{h} / stride {s}: build it with `Detector::geometry`"
    )]
    GeometryMismatch {
        /// Geometry input width.
        geo_w: u32,
        /// Geometry input height.
        geo_h: u32,
        /// Geometry stride.
        geo_s: u32,
        /// Model input width.
        w: u32,
        /// Model input height.
        h: u32,
        /// Model stride.
        s: u32,
    },
}

/// Wall time of each stage of one [`Detector::detect`], milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTimings {
    /// Resize, crop, normalise and upload.
    pub preprocess_ms: f64,
    /// The network forward pass up to the head maps on the host (lift + pooling included;
    /// with test-time flipping, the mirrored pass and its preprocessing too).
    pub network_ms: f64,
    /// Top-K, NMS and box conversion.
    pub decode_ms: f64,
    /// Everything.
    pub total_ms: f64,
}

/// The output for one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detections {
    /// The frame's stamp, nanoseconds.
    pub stamp_ns: i64,
    /// The frame's `frame_id` (the camera).
    pub frame_id: String,
    /// Calibration generation of the geometry used.
    pub generation: u64,
    /// Boxes after the decoder's score threshold and NMS and the settings' score threshold,
    /// best first within a task.
    pub boxes: Vec<Box3d>,
    /// Stage times.
    pub timings: StageTimings,
}

/// What one [`TestView`] needs for one geometry snapshot.
#[derive(Debug)]
struct ViewData {
    /// The view's image transform.
    ida: crate::geometry::ImageTransform,
    /// The MLP input of the view's calibration at the frame's own crop.
    mlp_input: [f32; 27],
    /// Its pooling indices, uploaded.
    pools: Vec<PoolIndex>,
}

/// A loaded network, ready to detect.
pub struct Detector {
    config: ModelConfig,
    model: BevHeight,
    device: Device,
    class_names: Vec<String>,
    pools: SnapshotCache<Vec<PoolIndex>>,
    views: SnapshotCache<Vec<ViewData>>,
    settings: DetectionSettings,
    /// The networks each view runs: this model first, then the ensemble members; the fused
    /// CPU rewrite on flex ([`InferenceNet::for_device`]).
    nets: Vec<InferenceNet>,
}

impl std::fmt::Debug for Detector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Detector")
            .field(
                "input",
                &(self.config.input.width, self.config.input.height),
            )
            .field("classes", &self.class_names)
            .finish_non_exhaustive()
    }
}

impl Detector {
    /// Loads a preset (shipped name or YAML path) and its weights.
    ///
    /// `weights`: a `.bpk` package from `bevheight import` (its recorded preset must equal
    /// this one), an official `.safetensors` state dict or a Lightning `.ckpt` / `.pth`.
    /// `None` keeps random weights (tests and benchmarks only).
    ///
    /// # Errors
    /// [`DetectorError::Package`] naming the file and the problem.
    pub fn load(
        preset: impl AsRef<Path>,
        weights: Option<&Path>,
        device: &Device,
    ) -> Result<Self, DetectorError> {
        let config = resolve_preset(preset.as_ref())?;
        let mut model = BevHeight::new(&config, device);
        if let Some(path) = weights {
            package::load_weights(&mut model, &config, path)?;
        }
        Ok(Self::new(config, model, device.clone()))
    }

    /// Loads a `.bpk` package on its own: the preset is the one recorded inside it.
    ///
    /// # Errors
    /// [`DetectorError::Package`] if the file is not a bevheight package.
    pub fn load_package(path: &Path, device: &Device) -> Result<Self, DetectorError> {
        let config = package::package_preset(path)?;
        let mut model = BevHeight::new(&config, device);
        package::load_weights(&mut model, &config, path)?;
        Ok(Self::new(config, model, device.clone()))
    }

    /// Loads package bytes compiled into the binary for the shipped preset `preset` (the
    /// demo's embedded model).
    ///
    /// # Errors
    /// [`DetectorError::Package`] for an unknown preset or weights that do not fit it.
    pub fn load_static(
        preset: &str,
        data: &'static [u8],
        device: &Device,
    ) -> Result<Self, DetectorError> {
        let config = resolve_preset(Path::new(preset))?;
        let mut model = BevHeight::new(&config, device);
        package::load_static_weights(&mut model, data, preset)?;
        Ok(Self::new(config, model, device.clone()))
    }

    /// Wraps an already built network.
    pub fn new(config: ModelConfig, model: BevHeight, device: Device) -> Self {
        let class_names = config.head.class_names();
        let nets = vec![InferenceNet::for_device(&model, &device)];
        Self {
            config,
            model,
            device,
            class_names,
            pools: SnapshotCache::new(),
            views: SnapshotCache::new(),
            settings: DetectionSettings::default(),
            nets,
        }
    }

    /// Sets what [`detect`](Self::detect) keeps and which extra passes it runs (by default
    /// every box the decoder keeps, one pass). Each test-time view runs beside the frame as it
    /// is; the head maps are averaged (heatmaps as probabilities, headings as axes, see
    /// [`average_views`]) and decoded once.
    ///
    /// # Errors
    /// [`DetectorError::Settings`] for a score threshold outside `[0, 1]`,
    /// [`DetectorError::FlipNeedsSymmetricGrid`] for a mirrored view when the preset's grid
    /// is not centred on `y = 0` (the mirrored view would cover other ground).
    pub fn set_settings(&mut self, settings: DetectionSettings) -> Result<(), DetectorError> {
        settings.check_score_threshold()?;
        if settings.test_views.iter().any(|v| v.mirror) && !self.config.is_symmetric_in_y() {
            return Err(DetectorError::FlipNeedsSymmetricGrid {
                lower: self.config.grid.y[0],
                upper: self.config.grid.y[1],
                pc_range_y: self.config.decode.pc_range[1],
            });
        }
        self.settings = settings;
        Ok(())
    }

    /// The settings in effect.
    pub fn settings(&self) -> &DetectionSettings {
        &self.settings
    }

    /// Adds a network of the same preset whose head maps are averaged with this one's (an
    /// ensemble; every test-time view runs through each network).
    ///
    /// # Errors
    /// [`DetectorError::EnsembleMismatch`] when `config` is not this detector's preset.
    pub fn add_member(
        &mut self,
        config: &ModelConfig,
        model: BevHeight,
    ) -> Result<(), DetectorError> {
        if *config != self.config {
            return Err(DetectorError::EnsembleMismatch);
        }
        self.nets
            .push(InferenceNet::for_device(&model, &self.device));
        Ok(())
    }

    /// Loads a `.bpk` package as an ensemble member ([`add_member`](Self::add_member)).
    ///
    /// # Errors
    /// [`DetectorError::Package`] for a file that is not a package,
    /// [`DetectorError::EnsembleMismatch`] for one of another preset.
    pub fn add_member_package(&mut self, path: &Path) -> Result<(), DetectorError> {
        let config = package::package_preset(path)?;
        if config != self.config {
            return Err(DetectorError::EnsembleMismatch);
        }
        let mut model = BevHeight::new(&config, &self.device);
        package::load_weights(&mut model, &config, path)?;
        self.add_member(&config, model)
    }

    /// How many networks run per view (1 + the ensemble members).
    pub fn networks(&self) -> usize {
        self.nets.len()
    }

    /// The extra test-time passes ([`set_settings`](Self::set_settings)).
    pub fn test_views(&self) -> &[TestView] {
        &self.settings.test_views
    }

    /// The model configuration.
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// The network.
    pub fn model(&self) -> &BevHeight {
        &self.model
    }

    /// The device it runs on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The global class list, in label order.
    pub fn class_names(&self) -> &[String] {
        &self.class_names
    }

    /// Builds this model's lift geometry for a calibration (the official test-time resize).
    ///
    /// # Errors
    /// [`DetectorError::Geometry`] if the configuration cannot form a table.
    pub fn geometry(
        &self,
        calibration: &Calibration,
        generation: u64,
    ) -> Result<Geometry, DetectorError> {
        Ok(Geometry::build(
            calibration,
            &self.config.geometry_config(),
            generation,
        )?)
    }

    /// The pooling indices of a geometry snapshot, uploaded once and cached by its id (with
    /// test-time flipping on, the mirrored view's too). Call it off the hot path (e.g. right
    /// after a calibration rebuild) to keep the first frame fast.
    ///
    /// # Errors
    /// [`DetectorError::GeometryMismatch`] if the geometry belongs to another configuration,
    /// [`DetectorError::Geometry`] if the mirrored view's tables cannot be built.
    pub fn prepare(&self, geometry: &Geometry) -> Result<Arc<Vec<PoolIndex>>, DetectorError> {
        self.check_geometry(geometry)?;
        let pool = self
            .pools
            .get_or_try_insert(geometry.id, || -> Result<_, DetectorError> {
                Ok(self.upload_pools(geometry))
            })?;
        if !self.settings.test_views.is_empty() {
            self.prepare_views(geometry)?;
        }
        Ok(pool)
    }

    /// The test-time views of a snapshot, built and uploaded once.
    fn prepare_views(&self, geometry: &Geometry) -> Result<Arc<Vec<ViewData>>, DetectorError> {
        self.views.get_or_try_insert(geometry.id, || {
            let mirrored = mirror_calibration(&geometry.calibration);
            self.settings
                .test_views
                .iter()
                .map(|view| {
                    let mut ida = geometry.ida;
                    ida.offset_x -= f64::from(view.shift[0]);
                    ida.offset_y -= f64::from(view.shift[1]);
                    let calibration = if view.mirror {
                        &mirrored
                    } else {
                        &geometry.calibration
                    };
                    let built = Geometry::build_with_transform(
                        calibration,
                        &geometry.config,
                        ida,
                        geometry.generation,
                    )?;
                    // The camera-aware MLP sees the frame's own crop: it normalises its input
                    // with batch statistics, and a network trained at one crop has next to no
                    // variance in the crop entries, so a shifted crop there would be far out
                    // of range. The lift tables carry the true shift.
                    let mlp_input = mlp_input(
                        &calibration.intrinsics.k,
                        &geometry.ida,
                        &nalgebra::Matrix3::identity(),
                        &calibration.extrinsics.camera_to_road_matrix(),
                    );
                    Ok(ViewData {
                        ida,
                        mlp_input,
                        pools: self.upload_pools(&built),
                    })
                })
                .collect()
        })
    }

    /// Uploads a snapshot's lift tables as pooling indices.
    fn upload_pools(&self, geometry: &Geometry) -> Vec<PoolIndex> {
        geometry
            .tables
            .iter()
            .map(|t| PoolIndex::new(t, &self.device))
            .collect()
    }

    fn check_geometry(&self, geometry: &Geometry) -> Result<(), DetectorError> {
        let want = self.config.geometry_config();
        let got = &geometry.config;
        if *got != want || geometry.tables.len() != want.lifts.len() {
            return Err(DetectorError::GeometryMismatch {
                geo_w: got.input_width,
                geo_h: got.input_height,
                geo_s: got.stride,
                w: want.input_width,
                h: want.input_height,
                s: want.stride,
            });
        }
        Ok(())
    }

    /// Detects objects in one frame with the geometry of its calibration.
    ///
    /// # Errors
    /// [`DetectorError::Frame`] when the image size differs from the calibration's,
    /// [`DetectorError::GeometryMismatch`] for a geometry of another configuration.
    pub fn detect(&self, frame: &Frame, geometry: &Geometry) -> Result<Detections, DetectorError> {
        let (boxes, timings) = self.detect_image(&frame.image, geometry)?;
        Ok(Detections {
            stamp_ns: frame.stamp_ns,
            frame_id: frame.frame_id.clone(),
            generation: geometry.generation,
            boxes,
            timings,
        })
    }

    /// [`detect`](Self::detect) on a bare RGB image.
    ///
    /// # Errors
    /// As [`detect`](Self::detect).
    pub fn detect_image(
        &self,
        image: &RgbImage,
        geometry: &Geometry,
    ) -> Result<(Vec<Box3d>, StageTimings), DetectorError> {
        let start = Instant::now();
        let intr = &geometry.calibration.intrinsics;
        if image.dimensions() != (intr.width, intr.height) {
            return Err(FrameError::SizeMismatch {
                width: image.width(),
                height: image.height(),
                calib_width: intr.width,
                calib_height: intr.height,
            }
            .into());
        }
        let pool = self.prepare(geometry)?;
        let (img, mlp) = self.upload(image, &geometry.ida, &geometry.mlp_input);
        let t_pre = Instant::now();
        let networks = self.nets.iter();
        let mut passes: Vec<Vec<TaskMaps>> = networks
            .clone()
            .map(|net| head_maps(net, img.clone(), mlp.clone(), &pool))
            .collect();
        let views = &self.settings.test_views;
        if !views.is_empty() {
            let data = self.prepare_views(geometry)?;
            let flipped = views.iter().any(|v| v.mirror).then(|| mirror_image(image));
            for (view, data) in views.iter().zip(data.iter()) {
                let source = match (&flipped, view.mirror) {
                    (Some(f), true) => f,
                    _ => image,
                };
                let (img, mlp) = self.upload(source, &data.ida, &data.mlp_input);
                for net in networks.clone() {
                    let out = head_maps(net, img.clone(), mlp.clone(), &data.pools);
                    passes.push(if view.mirror {
                        out.iter().map(TaskMaps::unmirrored).collect()
                    } else {
                        out
                    });
                }
            }
        }
        let maps: Vec<TaskMaps> = if passes.len() == 1 {
            passes.remove(0)
        } else {
            (0..passes[0].len())
                .map(|task| average_views(&passes.iter().map(|p| &p[task]).collect::<Vec<_>>()))
                .collect()
        };
        let t_net = Instant::now();
        let boxes = decode::decode(&maps, &self.config.decode)
            .iter()
            .filter(|d| self.settings.keeps(d.score))
            .map(|d| Box3d::from_detection(d, &self.class_names))
            .collect();
        let t_dec = Instant::now();
        let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
        Ok((
            boxes,
            StageTimings {
                preprocess_ms: ms(start, t_pre),
                network_ms: ms(t_pre, t_net),
                decode_ms: ms(t_net, t_dec),
                total_ms: ms(start, t_dec),
            },
        ))
    }

    /// Preprocesses one image with an image transform and uploads it with an MLP input.
    fn upload(
        &self,
        image: &RgbImage,
        ida: &crate::geometry::ImageTransform,
        mlp_input: &[f32; 27],
    ) -> (Tensor<4>, Tensor<2>) {
        let values = preprocess::preprocess(image, ida, &self.config.input);
        let (h, w) = (self.config.input.height, self.config.input.width);
        let img = Tensor::<4>::from_data(TensorData::new(values, [1, 3, h, w]), &self.device);
        let mlp =
            Tensor::<2>::from_data(TensorData::new(mlp_input.to_vec(), [1, 27]), &self.device);
        (img, mlp)
    }

    /// Writes the network as a `.bpk` package with its preset recorded inside, atomically
    /// (a `.partial` file renamed into place).
    ///
    /// # Errors
    /// [`DetectorError::Package`] on a write failure.
    pub fn save_package(&self, path: &Path, source: &str) -> Result<(), DetectorError> {
        Ok(package::save_package(
            &self.model,
            &self.config,
            path,
            source,
        )?)
    }
}

/// A network up to the head maps of one uploaded image, on the host.
fn head_maps(
    net: &InferenceNet,
    img: Tensor<4>,
    mlp: Tensor<2>,
    pools: &[PoolIndex],
) -> Vec<TaskMaps> {
    task_maps(&net.forward_lifts(img, mlp, pools).tasks, 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detector_is_shareable_across_threads() {
        fn assert_send_sync<T: Send + Sync>() {}
        assert_send_sync::<Detector>();
    }
}
