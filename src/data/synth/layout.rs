//! The road layout: a four-arm intersection with lanes, markings, zebra crossings, kerbs and
//! sidewalks, its procedural ground texture, and the static props around it (poles, buildings).
//!
//! The intersection has its own local frame `(u, v)` on the road plane: road A runs along u, road B
//! along v, both crossing at the local origin. Traffic keeps to the right.

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::{Vector2, Vector3};
use rand::Rng;

use super::camera::SynthCamera;
use super::footprint::Footprint;
use super::mesh::{Part, Pose, Rgb, Tri, push_part};
use super::noise;

/// Length of each arm drawn beyond the intersection (m).
const ARM_LENGTH: f64 = 250.0;
/// Width of a kerb stone (m).
const KERB_WIDTH: f64 = 0.2;

/// What the road surface is at a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Region {
    /// The central box where both roads overlap.
    Junction,
    /// An arm of road A (`|u|` beyond the junction); `s` = distance from the junction edge.
    ArmA {
        /// Distance from the junction edge along the arm (m).
        s: f64,
    },
    /// An arm of road B; `s` = distance from the junction edge.
    ArmB {
        /// Distance from the junction edge along the arm (m).
        s: f64,
    },
    /// Sidewalk along either road.
    Sidewalk,
    /// Anything further out (grass, dirt, plazas).
    Lot,
}

/// A sampled intersection.
#[derive(Debug, Clone, PartialEq)]
pub struct Intersection {
    /// Junction centre in the road frame.
    pub centre: Vector2<f64>,
    /// Direction of road A (+u) as a yaw in the road frame.
    pub angle: f64,
    /// Lanes per direction on road A.
    pub lanes_a: u32,
    /// Lanes per direction on road B.
    pub lanes_b: u32,
    /// Lane width on road A (m).
    pub lane_w_a: f64,
    /// Lane width on road B (m).
    pub lane_w_b: f64,
    /// Sidewalk width (m).
    pub sidewalk_w: f64,
    /// Gap between the junction edge and the zebra crossing (m).
    pub zebra_gap: f64,
    /// Zebra crossing length along the arm (m).
    pub zebra_len: f64,
    /// Kerb height (m).
    pub kerb_h: f64,
    /// Texture seed.
    pub seed: u64,
    /// Asphalt albedo.
    pub asphalt: Rgb,
    /// Sidewalk albedo.
    pub sidewalk: Rgb,
    /// Lot albedo.
    pub lot: Rgb,
    /// Paint visibility in `[0, 1]` (1 = fresh).
    pub paint: f32,
}

impl Intersection {
    /// Samples an intersection in front of `cam`, its centre 15–50 m ahead along the view.
    pub fn sample<R: Rng>(rng: &mut R, cam: &SynthCamera) -> Self {
        let dist = rng.random_range(15.0..50.0);
        let bearing = cam.yaw + rng.random_range(-0.25..0.25);
        let centre = Vector2::new(dist * bearing.cos(), dist * bearing.sin());
        let grey = rng.random_range(0.16..0.32f32);
        let lot = if rng.random_bool(0.5) {
            [
                rng.random_range(0.18..0.3),
                rng.random_range(0.3..0.45),
                rng.random_range(0.12..0.2),
            ]
        } else {
            let g = rng.random_range(0.3..0.45);
            [g * 1.05, g, g * 0.85]
        };
        let sw = rng.random_range(0.45..0.65f32);
        Self {
            centre,
            angle: rng.random_range(0.0..FRAC_PI_2),
            lanes_a: rng.random_range(1..=3),
            lanes_b: rng.random_range(1..=3),
            lane_w_a: rng.random_range(3.0..3.75),
            lane_w_b: rng.random_range(3.0..3.75),
            sidewalk_w: rng.random_range(2.0..5.0),
            zebra_gap: rng.random_range(0.5..3.0),
            zebra_len: rng.random_range(3.0..6.0),
            kerb_h: rng.random_range(0.1..0.2),
            seed: rng.random(),
            asphalt: [
                grey,
                grey * rng.random_range(0.98..1.02),
                grey * rng.random_range(0.97..1.05),
            ],
            sidewalk: [sw, sw * 0.97, sw * 0.92],
            lot,
            paint: rng.random_range(0.55..1.0),
        }
    }

    /// Half width of road A (across v).
    pub fn half_a(&self) -> f64 {
        f64::from(self.lanes_a) * self.lane_w_a
    }

    /// Half width of road B (across u).
    pub fn half_b(&self) -> f64 {
        f64::from(self.lanes_b) * self.lane_w_b
    }

    /// Road-frame `(x, y)` → local `(u, v)`.
    pub fn to_local(&self, x: f64, y: f64) -> (f64, f64) {
        let (s, c) = self.angle.sin_cos();
        let (dx, dy) = (x - self.centre.x, y - self.centre.y);
        (c * dx + s * dy, -s * dx + c * dy)
    }

    /// Local `(u, v)` → road-frame `(x, y)`.
    pub fn to_road(&self, u: f64, v: f64) -> Vector2<f64> {
        let (s, c) = self.angle.sin_cos();
        Vector2::new(self.centre.x + c * u - s * v, self.centre.y + s * u + c * v)
    }

    /// The placement of the local frame in the road frame.
    pub fn pose(&self) -> Pose {
        Pose {
            origin: Vector3::new(self.centre.x, self.centre.y, 0.0),
            yaw: self.angle,
        }
    }

    /// The surface region at local `(u, v)`.
    pub fn region(&self, u: f64, v: f64) -> Region {
        let (ha, hb) = (self.half_a(), self.half_b());
        let (on_a, on_b) = (v.abs() <= ha, u.abs() <= hb);
        match (on_a, on_b) {
            (true, true) => Region::Junction,
            (true, false) => Region::ArmA { s: u.abs() - hb },
            (false, true) => Region::ArmB { s: v.abs() - ha },
            (false, false) => {
                if v.abs() - ha <= self.sidewalk_w || u.abs() - hb <= self.sidewalk_w {
                    Region::Sidewalk
                } else {
                    Region::Lot
                }
            }
        }
    }

    /// True when an arm position `s` (distance from the junction) lies on the zebra crossing.
    pub fn in_zebra(&self, s: f64) -> bool {
        s >= self.zebra_gap && s <= self.zebra_gap + self.zebra_len
    }

    /// Local lateral coordinate of lane `k` (0 = innermost) for traffic along +axis (`forward`)
    /// or −axis on road A (lateral = v) or road B (lateral = u). Right-hand traffic.
    pub fn lane_centre(&self, road_a: bool, forward: bool, k: u32) -> f64 {
        let w = if road_a { self.lane_w_a } else { self.lane_w_b };
        let off = (f64::from(k) + 0.5) * w;
        // Road A: +u traffic keeps to −v. Road B: +v traffic keeps to +u.
        match (road_a, forward) {
            (true, true) | (false, false) => -off,
            (true, false) | (false, true) => off,
        }
    }

    /// Heading (road-frame yaw) of traffic on road A or B in the +axis (`forward`) or −axis direction.
    pub fn heading(&self, road_a: bool, forward: bool) -> f64 {
        let base = if road_a {
            self.angle
        } else {
            self.angle + FRAC_PI_2
        };
        if forward { base } else { base + PI }
    }

    /// Ground albedo at road-frame `(x, y)`.
    pub fn albedo(&self, x: f64, y: f64) -> Rgb {
        let (u, v) = self.to_local(x, y);
        let grain = 0.9 + 0.2 * noise::value(self.seed, x * 3.1, y * 3.1);
        let patch = 0.85 + 0.3 * noise::value(self.seed ^ 1, x * 0.15, y * 0.15);
        let asphalt = scale(self.asphalt, grain * patch);
        match self.region(u, v) {
            Region::Junction => asphalt,
            Region::ArmA { s } => self.arm_albedo(
                asphalt,
                s,
                v,
                u.signum(),
                self.half_a(),
                self.lanes_a,
                self.lane_w_a,
                x,
                y,
            ),
            Region::ArmB { s } => self.arm_albedo(
                asphalt,
                s,
                u,
                -v.signum(),
                self.half_b(),
                self.lanes_b,
                self.lane_w_b,
                x,
                y,
            ),
            Region::Sidewalk => {
                let tile = 0.5;
                let joint = (u / tile).rem_euclid(1.0) < 0.05 || (v / tile).rem_euclid(1.0) < 0.05;
                let c = scale(
                    self.sidewalk,
                    0.92 + 0.16 * noise::value(self.seed ^ 2, x * 2.0, y * 2.0),
                );
                if joint { scale(c, 0.8) } else { c }
            }
            Region::Lot => scale(
                self.lot,
                0.7 + 0.6 * noise::value(self.seed ^ 3, x * 0.7, y * 0.7),
            ),
        }
    }

    /// Markings on an arm. `lat` is the lateral coordinate; `incoming_sign` is the sign of `lat`
    /// on the half that carries traffic towards the junction.
    #[allow(clippy::too_many_arguments)]
    fn arm_albedo(
        &self,
        asphalt: Rgb,
        s: f64,
        lat: f64,
        incoming_sign: f64,
        half: f64,
        lanes: u32,
        lane_w: f64,
        x: f64,
        y: f64,
    ) -> Rgb {
        let white = [0.85, 0.85, 0.82];
        let yellow = [0.8, 0.62, 0.12];
        let wear = self.paint * (0.75 + 0.25 * noise::value(self.seed ^ 4, x * 1.7, y * 1.7));
        let paint = |c: Rgb| mix(asphalt, c, wear);
        let a = lat.abs();
        if self.in_zebra(s) {
            return if a < half - 0.3 && (lat / 1.0).rem_euclid(1.0) < 0.5 {
                paint(white)
            } else {
                asphalt
            };
        }
        let stop = self.zebra_gap + self.zebra_len + 0.8;
        if (stop..stop + 0.4).contains(&s) && lat * incoming_sign > 0.0 && a < half - 0.3 {
            return paint(white);
        }
        if s < stop {
            return asphalt;
        }
        if (0.06..0.2).contains(&a) {
            return paint(yellow);
        }
        if (half - 0.35..half - 0.2).contains(&a) {
            return paint(white);
        }
        let solid = s < stop + 25.0;
        for k in 1..lanes {
            if (a - f64::from(k) * lane_w).abs() < 0.075
                && (solid || (s / 9.0).rem_euclid(1.0) < 0.35)
            {
                return paint(white);
            }
        }
        asphalt
    }

    /// Static props: kerbs, signal poles, street lamps and buildings, as triangles (background), and
    /// the footprints objects must keep clear of.
    pub fn props<R: Rng>(&self, rng: &mut R, cam: &SynthCamera) -> (Vec<Tri>, Vec<Footprint>) {
        let mut parts: Vec<Part> = Vec::new();
        let mut obstacles = Vec::new();
        let (ha, hb, sw) = (self.half_a(), self.half_b(), self.sidewalk_w);
        let kerb = [0.62f32, 0.62, 0.6];
        let metal = {
            let g = rng.random_range(0.25..0.55f32);
            [g, g, g * 1.03]
        };
        for su in [-1.0, 1.0] {
            for sv in [-1.0, 1.0] {
                // Kerbs along the edges of road A and road B in this quadrant.
                parts.push(quad_part(
                    su,
                    sv,
                    [hb, hb + ARM_LENGTH],
                    [ha, ha + KERB_WIDTH],
                    [0.0, self.kerb_h],
                    kerb,
                ));
                parts.push(quad_part(
                    su,
                    sv,
                    [hb, hb + KERB_WIDTH],
                    [ha, ha + ARM_LENGTH],
                    [0.0, self.kerb_h],
                    kerb,
                ));
                // A signal pole on the corner with an arm over road B.
                if rng.random_bool(0.6) {
                    let (pu, pv) = (su * (hb + 0.8), sv * (ha + 0.8));
                    let h = rng.random_range(5.0..7.0);
                    parts.push(Part::new(
                        [pu - 0.13, pv - 0.13, 0.0],
                        [pu + 0.13, pv + 0.13, h],
                        metal,
                    ));
                    let reach = hb * rng.random_range(0.5..1.0);
                    let (a0, a1) = (pu.min(pu - su * reach), pu.max(pu - su * reach));
                    parts.push(Part::new(
                        [a0, pv - 0.08, h - 0.35],
                        [a1, pv + 0.08, h - 0.2],
                        metal,
                    ));
                    let eu = pu - su * reach;
                    let head = [0.08f32, 0.08, 0.06];
                    parts.push(Part::new(
                        [eu - 0.2, pv - 0.2, h - 1.4],
                        [eu + 0.2, pv + 0.2, h - 0.35],
                        head,
                    ));
                    obstacles.push(self.obstacle(pu, pv, 0.3, 0.3));
                }
                // Street lamps along road A.
                if rng.random_bool(0.5) {
                    let spacing = rng.random_range(20.0..40.0);
                    let h = rng.random_range(7.0..10.0);
                    let mut d = hb + sw + rng.random_range(5.0..15.0);
                    while d < 120.0 {
                        let (pu, pv) = (su * d, sv * (ha + 0.5));
                        parts.push(Part::new(
                            [pu - 0.1, pv - 0.1, 0.0],
                            [pu + 0.1, pv + 0.1, h],
                            metal,
                        ));
                        let (b0, b1) = (pv.min(pv - sv * 1.8), pv.max(pv - sv * 1.8));
                        parts.push(Part::new(
                            [pu - 0.15, b0, h - 0.2],
                            [pu + 0.15, b1, h],
                            metal,
                        ));
                        obstacles.push(self.obstacle(pu, pv, 0.2, 0.2));
                        d += spacing;
                    }
                }
                self.buildings(rng, cam, su, sv, &mut parts);
            }
        }
        let pose = self.pose();
        let mut tris = Vec::with_capacity(parts.len() * 12);
        for p in &parts {
            push_part(p, &pose, &mut tris);
        }
        (tris, obstacles)
    }

    fn obstacle(&self, u: f64, v: f64, l: f64, w: f64) -> Footprint {
        Footprint {
            centre: self.to_road(u, v),
            half_l: l / 2.0,
            half_w: w / 2.0,
            yaw: self.angle,
        }
    }

    /// Buildings in the lot of quadrant (su, sv), kept out of the camera's near view.
    fn buildings<R: Rng>(
        &self,
        rng: &mut R,
        cam: &SynthCamera,
        su: f64,
        sv: f64,
        parts: &mut Vec<Part>,
    ) {
        let (ha, hb, sw) = (self.half_a(), self.half_b(), self.sidewalk_w);
        let hfov = (f64::from(cam.width) / 2.0 / cam.k[(0, 0)]).atan();
        let centre_dist = self.centre.norm();
        let n = rng.random_range(0..4);
        let mut along = hb + sw + rng.random_range(2.0..8.0);
        for _ in 0..n {
            let len = rng.random_range(10.0..35.0);
            let depth = rng.random_range(8.0..25.0);
            let height = rng.random_range(5.0..28.0);
            let setback = ha + sw + rng.random_range(1.0..6.0);
            let (u0, u1) = (su * along, su * (along + len));
            let (v0, v1) = (sv * setback, sv * (setback + depth));
            along += len + rng.random_range(2.0..10.0);
            let corners = [(u0, v0), (u1, v0), (u1, v1), (u0, v1)].map(|(u, v)| self.to_road(u, v));
            let blocks_view = corners.iter().any(|p| {
                let dist = p.norm();
                let bearing = wrap(p.y.atan2(p.x) - cam.yaw);
                dist < 25.0 || (bearing.abs() < hfov + 0.1 && dist < centre_dist + 25.0)
            });
            if blocks_view {
                continue;
            }
            let tint = rng.random_range(0.35..0.8f32);
            let wall = match rng.random_range(0..3) {
                0 => [tint, tint * 0.95, tint * 0.85],
                1 => [tint * 0.9, tint * 0.6, tint * 0.45],
                _ => [tint * 0.85, tint * 0.9, tint],
            };
            let (umin, umax) = (u0.min(u1), u0.max(u1));
            let (vmin, vmax) = (v0.min(v1), v0.max(v1));
            parts.push(Part::new([umin, vmin, 0.0], [umax, vmax, height], wall));
            // Windows on the facade facing road A.
            let glass = [0.12f32, 0.16, 0.22];
            let face = if sv > 0.0 { vmin } else { vmax };
            let mut z = 1.2;
            while z + 1.6 < height {
                let mut u = umin + 1.0;
                while u + 1.5 < umax {
                    let (f0, f1) = (face - 0.05, face + 0.05);
                    parts.push(Part::new([u, f0, z], [u + 1.4, f1, z + 1.5], glass));
                    u += 2.8;
                }
                z += 3.2;
            }
        }
    }
}

fn quad_part(su: f64, sv: f64, u: [f64; 2], v: [f64; 2], z: [f64; 2], colour: Rgb) -> Part {
    let (u0, u1) = (su * u[0], su * u[1]);
    let (v0, v1) = (sv * v[0], sv * v[1]);
    Part::new(
        [u0.min(u1), v0.min(v1), z[0]],
        [u0.max(u1), v0.max(v1), z[1]],
        colour,
    )
}

/// Wraps an angle into `(−π, π]`.
pub fn wrap(a: f64) -> f64 {
    let mut a = a.rem_euclid(2.0 * PI);
    if a > PI {
        a -= 2.0 * PI;
    }
    a
}

fn scale(c: Rgb, k: f32) -> Rgb {
    [c[0] * k, c[1] * k, c[2] * k]
}

fn mix(a: Rgb, b: Rgb, t: f32) -> Rgb {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;
    use rand::SeedableRng;
    use rand::rngs::StdRng;

    #[test]
    fn lanes_lie_on_their_road_and_carry_right_hand_traffic() {
        let mut rng = StdRng::seed_from_u64(11);
        let k = Matrix3::new(1000.0, 0.0, 480.0, 0.0, 1000.0, 270.0, 0.0, 0.0, 1.0);
        let cam = SynthCamera::from_pose(960, 540, k, 6.0, 0.2, 0.0, 0.0);
        for _ in 0..20 {
            let x = Intersection::sample(&mut rng, &cam);
            let (u, v) = x.to_local(x.to_road(3.0, -7.0).x, x.to_road(3.0, -7.0).y);
            assert!((u - 3.0).abs() < 1e-9 && (v + 7.0).abs() < 1e-9);
            for k in 0..x.lanes_a {
                for fwd in [true, false] {
                    let lat = x.lane_centre(true, fwd, k);
                    let s = x.half_b() + 40.0;
                    assert!(matches!(x.region(s, lat), Region::ArmA { .. }));
                    // Driving along the heading, the lane centre is to the right of the road axis.
                    let h = x.heading(true, fwd) - x.angle;
                    let right = Vector2::new(h.sin(), -h.cos());
                    assert!(Vector2::new(0.0, lat).dot(&right) > 0.0);
                }
            }
            for k in 0..x.lanes_b {
                for fwd in [true, false] {
                    let lat = x.lane_centre(false, fwd, k);
                    assert!(matches!(
                        x.region(lat, x.half_a() + 40.0),
                        Region::ArmB { .. }
                    ));
                    let h = x.heading(false, fwd) - x.angle;
                    let right = Vector2::new(h.sin(), -h.cos());
                    assert!(Vector2::new(lat, 0.0).dot(&right) > 0.0);
                }
            }
            assert_eq!(x.region(0.0, 0.0), Region::Junction);
            assert_eq!(
                x.region(x.half_b() + 0.5 * x.sidewalk_w, x.half_a() + 50.0),
                Region::Sidewalk
            );
            assert_eq!(
                x.region(
                    x.half_b() + x.sidewalk_w + 1.0,
                    x.half_a() + x.sidewalk_w + 1.0
                ),
                Region::Lot
            );
        }
    }
}
