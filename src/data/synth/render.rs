//! Scene rendering: sky and textured road per pixel, then props and objects through the z-buffer,
//! flat Lambert shading, blob shadows, haze, exposure, white balance, vignetting and sensor noise.

use image::RgbImage;
use nalgebra::{Point2, Vector3};
use rand::Rng;

use super::camera::SynthCamera;
use super::layout::Intersection;
use super::mesh::{Rgb, Tri};
use super::noise;
use super::polygon::convex_hull;
use super::raster::{BACKGROUND, Buffers, raster_triangle};
use super::scene::SynthObject;

/// Road points further than this (m) are treated as haze.
const FAR: f64 = 600.0;

/// Light and sensor settings of one scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Lighting {
    /// Unit vector towards the sun (road frame).
    pub sun: Vector3<f64>,
    /// Ambient (sky) light.
    pub ambient: f32,
    /// Direct sunlight strength.
    pub diffuse: f32,
    /// Sky colour at the zenith.
    pub sky_top: Rgb,
    /// Sky colour at the horizon; also the haze colour.
    pub haze: Rgb,
    /// Distance (m) over which haze reaches 63 %.
    pub fog_m: f64,
    /// Overall gain.
    pub exposure: f32,
    /// Per-channel white balance gains.
    pub tint: Rgb,
    /// Sensor noise standard deviation in 8-bit steps.
    pub noise_sigma: f32,
    /// Vignetting strength at the image corners.
    pub vignette: f32,
    /// Seed of the noise pattern.
    pub seed: u64,
}

impl Lighting {
    /// Samples daylight conditions from overcast to low sun.
    pub fn sample<R: Rng>(rng: &mut R) -> Self {
        let elev = rng.random_range(15f64..70.0).to_radians();
        let azim = rng.random_range(0.0..std::f64::consts::TAU);
        let overcast = rng.random_range(0.0..1.0f32);
        let b = rng.random_range(0.75..1.0f32);
        Self {
            sun: Vector3::new(elev.cos() * azim.cos(), elev.cos() * azim.sin(), elev.sin()),
            ambient: 0.35 + 0.35 * overcast,
            diffuse: 0.9 * (1.0 - overcast) + 0.1,
            sky_top: [0.35 + 0.4 * overcast, 0.5 + 0.3 * overcast, 0.85 * b],
            haze: [0.72 * b, 0.76 * b, 0.8 * b],
            fog_m: rng.random_range(300.0..1500.0),
            exposure: rng.random_range(0.8..1.25),
            tint: [
                rng.random_range(0.93..1.07),
                1.0,
                rng.random_range(0.93..1.07),
            ],
            noise_sigma: rng.random_range(0.5..5.0),
            vignette: rng.random_range(0.0..0.35),
            seed: rng.random(),
        }
    }

    /// Flat Lambert shade of a surface with unit normal `n` and albedo `c`.
    pub fn shade(&self, c: Rgb, n: &Vector3<f64>) -> Rgb {
        let lambert = n.dot(&self.sun).max(0.0) as f32;
        let sky = 0.75 + 0.25 * n.z as f32;
        let k = self.ambient * sky + self.diffuse * lambert;
        [c[0] * k, c[1] * k, c[2] * k]
    }
}

/// Sky colour for a road-frame ray direction with `d.z > 0`.
fn sky(light: &Lighting, d: &Vector3<f64>) -> Rgb {
    let t = (d.z / d.norm()).clamp(0.0, 1.0).sqrt() as f32;
    let c: Rgb = std::array::from_fn(|i| light.haze[i] + (light.sky_top[i] - light.haze[i]) * t);
    // Soft clouds on a layer 1 km up, faded out towards the horizon where they would alias.
    let s = 1000.0 / d.z.max(1e-3);
    let cloud = noise::value(light.seed ^ 9, d.x * s / 3000.0, d.y * s / 3000.0);
    let k = ((cloud - 0.45) * 2.0).clamp(0.0, 1.0) * 0.6 * t;
    [
        c[0] + (0.95 - c[0]) * k,
        c[1] + (0.95 - c[1]) * k,
        c[2] + (0.95 - c[2]) * k,
    ]
}

/// Fills every pixel with sky or the textured road plane (depth = camera z of the road point).
pub fn draw_ground(buf: &mut Buffers, cam: &SynthCamera, layout: &Intersection, light: &Lighting) {
    let m = cam.r.transpose() * cam.k.try_inverse().expect("invertible K");
    let c = cam.centre();
    let up = Vector3::z();
    for y in 0..buf.height {
        for x in 0..buf.width {
            let i = y * buf.width + x;
            let d = m * Vector3::new(x as f64 + 0.5, y as f64 + 0.5, 1.0);
            if d.z >= 0.0 {
                buf.colour[i] = sky(light, &d);
                continue;
            }
            // d has camera z = 1, so the ray parameter is the camera depth.
            let s = -c.z / d.z;
            if s > FAR {
                buf.colour[i] = light.haze;
                continue;
            }
            let p = c + d * s;
            buf.colour[i] = light.shade(layout.albedo(p.x, p.y), &up);
            buf.depth[i] = s as f32;
        }
    }
}

/// Draws background triangles (kerbs, poles, buildings).
pub fn draw_props(buf: &mut Buffers, cam: &SynthCamera, tris: &[Tri], light: &Lighting) {
    for t in tris {
        buf.draw(cam, t, light.shade(t.colour, &t.normal), BACKGROUND);
    }
}

/// Darkens the road under and beside each object where its box blocks the sun.
pub fn draw_shadows(
    buf: &mut Buffers,
    cam: &SynthCamera,
    objects: &[SynthObject],
    light: &Lighting,
) {
    let lit = light.ambient + light.diffuse * light.sun.z as f32;
    let dark = light.ambient / lit;
    let off = -light.sun / light.sun.z.max(0.2);
    let mut shaded = vec![false; buf.ids.len()];
    for o in objects {
        let corners = o.corners();
        let pts: Vec<Point2<f64>> = corners
            .iter()
            .map(|p| {
                let q = p + off * p.z;
                Point2::new(q.x, q.y)
            })
            .collect();
        let hull = convex_hull(&pts);
        if hull.len() < 3 {
            continue;
        }
        let lift = |p: &Point2<f64>| cam.to_cam(&Vector3::new(p.x, p.y, 0.0));
        let w = buf.width;
        for k in 1..hull.len() - 1 {
            let v = [lift(&hull[0]), lift(&hull[k]), lift(&hull[k + 1])];
            raster_triangle(cam, &v, |x, y, z| {
                let i = y * w + x;
                // Only road pixels (the shadow lies on the plane), each darkened once.
                if !shaded[i] && buf.ids[i] == BACKGROUND && (buf.depth[i] - z).abs() <= 1e-3 * z {
                    let c = &mut buf.colour[i];
                    *c = [c[0] * dark, c[1] * dark, c[2] * dark];
                    shaded[i] = true;
                }
            });
        }
    }
}

/// Draws the objects (id = index + 1).
pub fn draw_objects(
    buf: &mut Buffers,
    cam: &SynthCamera,
    objects: &[SynthObject],
    light: &Lighting,
) {
    for (k, o) in objects.iter().enumerate() {
        for t in o.triangles() {
            buf.draw(cam, &t, light.shade(t.colour, &t.normal), k as u32 + 1);
        }
    }
}

/// Haze, exposure, white balance, vignetting and sensor noise; quantises to 8-bit RGB.
pub fn finish(buf: &Buffers, cam: &SynthCamera, light: &Lighting) -> RgbImage {
    let (w, h) = (buf.width, buf.height);
    let (cx, cy) = (cam.k[(0, 2)], cam.k[(1, 2)]);
    let r2max = cx * cx + cy * cy;
    // Irwin–Hall(2): a + b − 1 of two uniforms has variance 1/6.
    let noise_scale = light.noise_sigma * 6f32.sqrt();
    let mut img = RgbImage::new(w as u32, h as u32);
    for (i, px) in img.pixels_mut().enumerate() {
        let (x, y) = ((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
        let mut c = buf.colour[i];
        let d = buf.depth[i];
        if d.is_finite() {
            let f = 1.0 - (-(f64::from(d)) / light.fog_m).exp() as f32;
            for (ck, hk) in c.iter_mut().zip(light.haze) {
                *ck += (hk - *ck) * f;
            }
        }
        let r2 = ((x - cx).powi(2) + (y - cy).powi(2)) / r2max;
        let vig = 1.0 - light.vignette * r2 as f32;
        let hsh = noise::mix64(light.seed ^ (i as u64).wrapping_mul(0x9E37_79B9));
        for (k, out) in px.0.iter_mut().enumerate() {
            let a = ((hsh >> (k * 21)) & 0x3FF) as f32 / 1024.0;
            let b = ((hsh >> (k * 21 + 10)) & 0x3FF) as f32 / 1024.0;
            let n = (a + b - 1.0) * noise_scale;
            let v = c[k] * light.exposure * light.tint[k] * vig * 255.0 + n;
            *out = v.round().clamp(0.0, 255.0) as u8;
        }
    }
    img
}
