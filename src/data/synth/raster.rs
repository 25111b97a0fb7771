//! A small triangle rasteriser with a per-pixel depth (z) buffer and an object-id buffer.
//!
//! Pixel `(x, y)` covers `[x, x+1) × [y, y+1)` and is sampled at its centre `(x+½, y+½)`. Depth is
//! the camera-frame z, interpolated perspective-correctly (1/z is linear in screen space). Triangles
//! are clipped against the near plane `z = NEAR` before projection.

use nalgebra::Vector3;

use super::camera::SynthCamera;
use super::mesh::{Rgb, Tri};

/// Near clipping plane (camera z, metres).
pub const NEAR: f64 = 0.05;

/// Id of pixels that belong to no object (road, sky, kerbs, poles, buildings).
pub const BACKGROUND: u32 = 0;

/// Colour, depth and object-id buffers of one image, row-major.
#[derive(Debug, Clone)]
pub struct Buffers {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Camera-frame depth per pixel (`f32::INFINITY` where nothing was drawn).
    pub depth: Vec<f32>,
    /// Object id per pixel: `BACKGROUND` or object index + 1.
    pub ids: Vec<u32>,
    /// Linear colour per pixel.
    pub colour: Vec<Rgb>,
}

impl Buffers {
    /// Empty buffers: infinite depth, background id, black.
    pub fn new(width: usize, height: usize) -> Self {
        let n = width * height;
        Self {
            width,
            height,
            depth: vec![f32::INFINITY; n],
            ids: vec![BACKGROUND; n],
            colour: vec![[0.0; 3]; n],
        }
    }

    /// Height above the road (road-frame z, metres) of the surface seen at each pixel centre,
    /// row-major; `NaN` where nothing was drawn. The supervision of the height loss.
    pub fn surface_heights(&self, cam: &SynthCamera) -> Vec<f32> {
        let centre = cam.centre();
        let r_t = cam.r.transpose();
        (0..self.height)
            .flat_map(|y| (0..self.width).map(move |x| (x, y)))
            .map(|(x, y)| {
                let z = self.depth[y * self.width + x];
                if !z.is_finite() {
                    return f32::NAN;
                }
                let ray = cam.ray_cam(x as f64 + 0.5, y as f64 + 0.5) * f64::from(z);
                (centre + r_t * ray).z as f32
            })
            .collect()
    }

    /// Draws one road-frame triangle with a flat colour, keeping the nearest surface per pixel.
    pub fn draw(&mut self, cam: &SynthCamera, tri: &Tri, colour: Rgb, id: u32) {
        let v = [
            cam.to_cam(&tri.v[0]),
            cam.to_cam(&tri.v[1]),
            cam.to_cam(&tri.v[2]),
        ];
        let w = self.width;
        let (depth, ids, col) = (&mut self.depth, &mut self.ids, &mut self.colour);
        raster_triangle(cam, &v, |x, y, z| {
            let i = y * w + x;
            if z < depth[i] {
                depth[i] = z;
                ids[i] = id;
                col[i] = colour;
            }
        });
    }
}

/// Pixels (row-major indices, sorted, unique) covered by `tris` alone, ignoring everything else:
/// the object's unoccluded render inside the image.
pub fn coverage(cam: &SynthCamera, tris: &[Tri]) -> Vec<usize> {
    let w = cam.width as usize;
    let mut px = Vec::new();
    for t in tris {
        let v = [
            cam.to_cam(&t.v[0]),
            cam.to_cam(&t.v[1]),
            cam.to_cam(&t.v[2]),
        ];
        raster_triangle(cam, &v, |x, y, _| px.push(y * w + x));
    }
    px.sort_unstable();
    px.dedup();
    px
}

/// Rasterises a camera-frame triangle: calls `f(x, y, depth)` for every pixel of the image whose
/// centre lies inside the projected triangle (edges inclusive), after near-plane clipping.
pub fn raster_triangle(
    cam: &SynthCamera,
    v: &[Vector3<f64>; 3],
    mut f: impl FnMut(usize, usize, f32),
) {
    let poly = clip_near(v);
    if poly.len() < 3 {
        return;
    }
    for i in 1..poly.len() - 1 {
        raster_clipped(cam, [poly[0], poly[i], poly[i + 1]], &mut f);
    }
}

/// Sutherland–Hodgman clip of a triangle against `z >= NEAR`; returns 0, 3 or 4 vertices.
fn clip_near(v: &[Vector3<f64>; 3]) -> Vec<Vector3<f64>> {
    let mut out = Vec::with_capacity(4);
    for i in 0..3 {
        let a = v[i];
        let b = v[(i + 1) % 3];
        let (ina, inb) = (a.z >= NEAR, b.z >= NEAR);
        if ina {
            out.push(a);
        }
        if ina != inb {
            let s = (NEAR - a.z) / (b.z - a.z);
            let mut p = a + (b - a) * s;
            p.z = NEAR;
            out.push(p);
        }
    }
    out
}

fn raster_clipped(cam: &SynthCamera, v: [Vector3<f64>; 3], f: &mut impl FnMut(usize, usize, f32)) {
    let (fx, fy, cx, cy) = (cam.k[(0, 0)], cam.k[(1, 1)], cam.k[(0, 2)], cam.k[(1, 2)]);
    let skew = cam.k[(0, 1)];
    let s: [(f64, f64); 3] = std::array::from_fn(|i| {
        (
            (fx * v[i].x + skew * v[i].y) / v[i].z + cx,
            fy * v[i].y / v[i].z + cy,
        )
    });
    let area = edge(s[0], s[1], s[2]);
    if area.abs() < 1e-12 {
        return;
    }
    let (w, h) = (cam.width as f64, cam.height as f64);
    let min_x = s.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
    let max_x = s.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
    let min_y = s.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    let max_y = s.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
    // Pixel x is sampled at x + 0.5: the first covered column is ceil(min_x − 0.5).
    let x0 = (min_x - 0.5).ceil().max(0.0);
    let x1 = (max_x - 0.5).floor().min(w - 1.0);
    let y0 = (min_y - 0.5).ceil().max(0.0);
    let y1 = (max_y - 0.5).floor().min(h - 1.0);
    if x0 > x1 || y0 > y1 {
        return;
    }
    let inv_area = 1.0 / area;
    let iz = [1.0 / v[0].z, 1.0 / v[1].z, 1.0 / v[2].z];
    let edges = [(s[1], s[2]), (s[2], s[0]), (s[0], s[1])];
    for y in (y0 as usize)..=(y1 as usize) {
        let py = y as f64 + 0.5;
        // Each barycentric is linear in x on this row: b = ca·x + cb. Intersect the half-lines to
        // find the covered span (widened by a pixel; the exact test below decides).
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        let mut empty = false;
        for (a, b) in edges {
            let ca = -(b.1 - a.1) * inv_area;
            let cb = ((b.0 - a.0) * (py - a.1) + (b.1 - a.1) * a.0) * inv_area;
            if ca > 0.0 {
                lo = lo.max(-cb / ca);
            } else if ca < 0.0 {
                hi = hi.min(-cb / ca);
            } else if cb < 0.0 {
                empty = true;
            }
        }
        if empty || lo > hi + 2.0 {
            continue;
        }
        let xs = ((lo - 0.5).ceil() - 1.0).max(x0);
        let xe = ((hi - 0.5).floor() + 1.0).min(x1);
        if xs > xe {
            continue;
        }
        for x in (xs as usize)..=(xe as usize) {
            let p = (x as f64 + 0.5, py);
            let b0 = edge(s[1], s[2], p) * inv_area;
            let b1 = edge(s[2], s[0], p) * inv_area;
            let b2 = edge(s[0], s[1], p) * inv_area;
            if b0 < 0.0 || b1 < 0.0 || b2 < 0.0 {
                continue;
            }
            let z = 1.0 / (b0 * iz[0] + b1 * iz[1] + b2 * iz[2]);
            f(x, y, z as f32);
        }
    }
}

/// Twice the signed area of (a, b, p).
fn edge(a: (f64, f64), b: (f64, f64), p: (f64, f64)) -> f64 {
    (b.0 - a.0) * (p.1 - a.1) - (b.1 - a.1) * (p.0 - a.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synth::mesh::{Part, Pose, push_part};
    use nalgebra::Matrix3;

    fn level_camera() -> SynthCamera {
        let k = Matrix3::new(100.0, 0.0, 50.0, 0.0, 100.0, 40.0, 0.0, 0.0, 1.0);
        SynthCamera::from_pose(100, 80, k, 0.0, 0.0, 0.0, 0.0)
    }

    #[test]
    fn square_covers_expected_pixels_and_depth() {
        // A fronto-parallel 2 m square at 10 m: projects to 20×20 px centred on (50, 40).
        let cam = level_camera();
        let part = Part::new([10.0, -1.0, -1.0], [10.0, 1.0, 1.0], [1.0; 3]);
        let pose = Pose {
            origin: Vector3::zeros(),
            yaw: 0.0,
        };
        let mut tris = Vec::new();
        push_part(&part, &pose, &mut tris);
        let mut buf = Buffers::new(100, 80);
        for t in &tris {
            buf.draw(&cam, t, [1.0; 3], 7);
        }
        let covered: Vec<usize> = (0..buf.ids.len()).filter(|&i| buf.ids[i] == 7).collect();
        assert_eq!(covered.len(), 400);
        for &i in &covered {
            let (x, y) = (i % 100, i / 100);
            assert!((40..60).contains(&x) && (30..50).contains(&y), "{x},{y}");
            assert!((buf.depth[i] - 10.0).abs() < 1e-4);
        }
        assert_eq!(coverage(&cam, &tris), covered);
    }

    #[test]
    fn nearer_surface_wins_in_either_order() {
        let cam = level_camera();
        let pose = Pose {
            origin: Vector3::zeros(),
            yaw: 0.0,
        };
        let mut near = Vec::new();
        push_part(
            &Part::new([10.0, -1.0, -1.0], [11.0, 1.0, 1.0], [1.0; 3]),
            &pose,
            &mut near,
        );
        let mut far = Vec::new();
        push_part(
            &Part::new([20.0, -3.0, -3.0], [21.0, 3.0, 3.0], [1.0; 3]),
            &pose,
            &mut far,
        );
        for near_first in [true, false] {
            let mut buf = Buffers::new(100, 80);
            let order: [(&Vec<Tri>, u32); 2] = if near_first {
                [(&near, 1), (&far, 2)]
            } else {
                [(&far, 2), (&near, 1)]
            };
            for (tris, id) in order {
                for t in tris {
                    buf.draw(&cam, t, [1.0; 3], id);
                }
            }
            assert_eq!(buf.ids[40 * 100 + 50], 1);
            assert!((buf.depth[40 * 100 + 50] - 10.0).abs() < 1e-4);
            // Outside the near square (±10 px) but inside the far one (±15 px): the far box.
            assert_eq!(buf.ids[40 * 100 + 63], 2);
            assert!((buf.depth[40 * 100 + 63] - 20.0).abs() < 1e-4);
            assert_eq!(buf.ids[0], BACKGROUND);
        }
    }

    #[test]
    fn geometry_behind_the_camera_is_clipped_not_mirrored() {
        // The camera sits inside a 1 m square tube from x = −3 to x = 5: every pixel sees the tube,
        // at depths set by where its ray meets a wall or the end face.
        let cam = level_camera();
        let pose = Pose {
            origin: Vector3::zeros(),
            yaw: 0.0,
        };
        let mut tube = Vec::new();
        push_part(
            &Part::new([-3.0, -0.5, -0.5], [5.0, 0.5, 0.5], [1.0; 3]),
            &pose,
            &mut tube,
        );
        let mut buf = Buffers::new(100, 80);
        for t in &tube {
            buf.draw(&cam, t, [1.0; 3], 3);
        }
        assert!(buf.ids.iter().all(|&id| id == 3));
        assert!((buf.depth[40 * 100 + 50] - 5.0).abs() < 1e-4);
        // Column 0, row 40: ray slope 0.495 sideways meets the wall |y| = 0.5 at x = 0.5/0.495.
        let want = 0.5 / 0.495;
        assert!(
            (f64::from(buf.depth[40 * 100]) - want).abs() < 1e-4,
            "{}",
            buf.depth[40 * 100]
        );
    }

    #[test]
    fn row_spans_match_a_brute_force_scan() {
        use rand::{Rng, SeedableRng};
        let cam = level_camera();
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        for _ in 0..300 {
            let v: [Vector3<f64>; 3] = std::array::from_fn(|_| {
                Vector3::new(
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                    rng.random_range(2.0..8.0),
                )
            });
            let mut got = Vec::new();
            raster_triangle(&cam, &v, |x, y, _| got.push((x, y)));
            got.sort_unstable();
            let s: Vec<(f64, f64)> = v
                .iter()
                .map(|p| (100.0 * p.x / p.z + 50.0, 100.0 * p.y / p.z + 40.0))
                .collect();
            let area = edge(s[0], s[1], s[2]);
            let mut want = Vec::new();
            if area.abs() >= 1e-12 {
                for x in 0..100 {
                    for y in 0..80 {
                        let p = (x as f64 + 0.5, y as f64 + 0.5);
                        let b = [
                            edge(s[1], s[2], p) / area,
                            edge(s[2], s[0], p) / area,
                            edge(s[0], s[1], p) / area,
                        ];
                        if b.iter().all(|&b| b >= 0.0) {
                            want.push((x, y));
                        }
                    }
                }
            }
            want.sort_unstable();
            assert_eq!(got, want);
        }
    }
}
