//! Synthetic roadside scenes in the DAIR-V2X-I layout.
//!
//! One scene = a camera 4–10 m above an intersection, pitched 8–25° down; a textured road with
//! lanes, markings, zebra crossings, kerbs and sidewalks; props (signal poles, lamps, buildings);
//! vehicles as shaded boxes with cabins and wheels, pedestrians and cyclists as stacked boxes. A
//! z-buffer rasteriser draws it, and the labels (2D boxes, truncation, occlusion) are read off the
//! render. Everything is a pure function of the seed.
//!
//! Files: [`camera`] (camera model and sampling), [`layout`] (road, texture, props), [`shapes`]
//! (classes, sizes, part shapes), [`scene`] (object placement), [`raster`] (triangle rasteriser),
//! [`render`] (shading and the image), [`labels`] (DAIR records from the render), [`writer`]
//! (the DAIR-V2X-I folder layout).

pub mod camera;
pub mod decimal;
pub mod footprint;
pub mod labels;
pub mod layout;
pub mod mesh;
pub mod noise;
pub mod polygon;
pub mod raster;
pub mod render;
pub mod scene;
pub mod shapes;
pub mod writer;

use image::RgbImage;
use rand::SeedableRng;
use rand::rngs::StdRng;

pub use camera::{CameraRanges, SynthCamera};
pub use labels::{DairLabel, ObjectStats, SynthLabel};
pub use layout::Intersection;
pub use raster::Buffers;
pub use render::Lighting;
pub use scene::{PlacementConfig, SynthObject};
pub use shapes::{Dims, SynthClass};

/// Everything that shapes a scene apart from its seed.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthConfig {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Camera pose and focal ranges.
    pub camera: CameraRanges,
    /// Object count, distance and clearance.
    pub placement: PlacementConfig,
    /// Objects with fewer visible pixels get no label (at least 1).
    pub min_visible_px: usize,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            width: 1920,
            height: 1080,
            camera: CameraRanges::default(),
            placement: PlacementConfig::default(),
            min_visible_px: 1,
        }
    }
}

/// One generated scene with its render buffers.
#[derive(Debug, Clone)]
pub struct SynthScene {
    /// The camera (intrinsics and virtual-LiDAR → camera extrinsic).
    pub camera: SynthCamera,
    /// The intersection.
    pub layout: Intersection,
    /// Light and sensor settings.
    pub lighting: Lighting,
    /// Every placed object, labelled or not (object `k` has id `k + 1` in the id buffer).
    pub objects: Vec<SynthObject>,
    /// Render statistics per object.
    pub stats: Vec<ObjectStats>,
    /// Labels of the visible objects.
    pub labels: Vec<SynthLabel>,
    /// Depth, id and linear colour buffers.
    pub buffers: Buffers,
    /// The final 8-bit image.
    pub image: RgbImage,
}

/// Seed of scene `index` in a run seeded with `base` (scenes are independent of each other).
pub fn scene_seed(base: u64, index: u64) -> u64 {
    noise::mix64(base ^ noise::mix64(index.wrapping_add(0x5EED)))
}

/// Generates one scene; the same `(cfg, seed)` always gives the same scene.
pub fn generate(cfg: &SynthConfig, seed: u64) -> SynthScene {
    let mut rng = StdRng::seed_from_u64(seed);
    let camera = SynthCamera::sample(&mut rng, cfg.width, cfg.height, &cfg.camera);
    let layout = Intersection::sample(&mut rng, &camera);
    let lighting = Lighting::sample(&mut rng);
    let (props, obstacles) = layout.props(&mut rng, &camera);
    let objects = scene::place_objects(&mut rng, &camera, &layout, &obstacles, &cfg.placement);

    let mut buffers = Buffers::new(cfg.width as usize, cfg.height as usize);
    render::draw_ground(&mut buffers, &camera, &layout, &lighting);
    render::draw_props(&mut buffers, &camera, &props, &lighting);
    render::draw_shadows(&mut buffers, &camera, &objects, &lighting);
    render::draw_objects(&mut buffers, &camera, &objects, &lighting);
    let stats = labels::object_stats(&camera, &buffers, &objects);
    let labels = labels::make_labels(&camera, &objects, &stats, cfg.min_visible_px);
    let image = render::finish(&buffers, &camera, &lighting);
    SynthScene {
        camera,
        layout,
        lighting,
        objects,
        stats,
        labels,
        buffers,
        image,
    }
}
