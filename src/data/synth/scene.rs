//! Object placement: classes, sizes and lane-aligned poses on the sampled intersection.

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::{Vector2, Vector3};
use rand::Rng;
use rand_distr::{Distribution, Normal};

use super::camera::SynthCamera;
use super::decimal::{LABEL_DP, round_dp};
use super::footprint::Footprint;
use super::layout::{Intersection, Region, wrap};
use super::mesh::{Part, Pose, Tri, box_corners, push_part};
use super::shapes::{self, Dims, SynthClass};

/// One placed object: its labelled 3D box and the parts it is drawn with.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthObject {
    /// Class.
    pub class: SynthClass,
    /// Box dimensions.
    pub dims: Dims,
    /// Box centre in the road frame (z = h/2: the box rests on the road).
    pub centre: Vector3<f64>,
    /// Yaw about +z in `(−π, π]` (0 = length along road +x, CCW).
    pub yaw: f64,
    /// Drawn parts in the object's local frame, all inside the box.
    pub parts: Vec<Part>,
}

impl SynthObject {
    /// Local frame placement (origin at the footprint centre on the road).
    pub fn pose(&self) -> Pose {
        Pose {
            origin: Vector3::new(self.centre.x, self.centre.y, 0.0),
            yaw: self.yaw,
        }
    }

    /// The 8 corners of the labelled box in the road frame (bottom face first).
    pub fn corners(&self) -> [Vector3<f64>; 8] {
        let (l, w, h) = (self.dims.l / 2.0, self.dims.w / 2.0, self.dims.h);
        box_corners(
            &Vector3::new(-l, -w, 0.0),
            &Vector3::new(l, w, h),
            &self.pose(),
        )
    }

    /// The BEV footprint of the labelled box.
    pub fn footprint(&self) -> Footprint {
        Footprint {
            centre: Vector2::new(self.centre.x, self.centre.y),
            half_l: self.dims.l / 2.0,
            half_w: self.dims.w / 2.0,
            yaw: self.yaw,
        }
    }

    /// The road-frame triangles of all parts.
    pub fn triangles(&self) -> Vec<Tri> {
        let pose = self.pose();
        let mut tris = Vec::with_capacity(self.parts.len() * 12);
        for p in &self.parts {
            push_part(p, &pose, &mut tris);
        }
        tris
    }
}

/// Placement limits.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacementConfig {
    /// Objects per scene, `[min, max]` (fewer when the layout has no room).
    pub count: [usize; 2],
    /// Camera-to-centre distance range (m).
    pub distance_m: [f64; 2],
    /// Clearance kept between footprints (m).
    pub clearance_m: f64,
}

impl Default for PlacementConfig {
    fn default() -> Self {
        Self {
            count: [6, 40],
            distance_m: [5.0, 100.0],
            clearance_m: 0.3,
        }
    }
}

/// A candidate pose before the size check.
struct Candidate {
    class: SynthClass,
    /// Local (u, v) of the footprint centre.
    at: (f64, f64),
    yaw: f64,
}

/// Places objects on the road: vehicles in lanes (plus turning traffic in the junction), cyclists
/// near the kerb and on crossings, pedestrians on sidewalks and zebras. Footprints keep clear of
/// each other and of `obstacles`; each object's centre is 5–100 m from the camera and its ground
/// point is near or inside the image.
pub fn place_objects<R: Rng>(
    rng: &mut R,
    cam: &SynthCamera,
    layout: &Intersection,
    obstacles: &[Footprint],
    cfg: &PlacementConfig,
) -> Vec<SynthObject> {
    let target = rng.random_range(cfg.count[0]..=cfg.count[1].max(cfg.count[0]));
    let mut out: Vec<SynthObject> = Vec::with_capacity(target);
    let (w, h) = (f64::from(cam.width), f64::from(cam.height));
    let mut attempts = 0;
    while out.len() < target && attempts < 40 * target.max(1) {
        attempts += 1;
        let px = rng.random_range(-0.05..1.05) * w;
        let py = rng.random_range(0.0..1.05) * h;
        let Some((g, _)) = cam.lift_to_plane(px, py, 0.0) else {
            continue;
        };
        let (u, v) = layout.to_local(g.x, g.y);
        let Some(c) = candidate(rng, layout, u, v) else {
            continue;
        };
        // Sizes and poses are rounded as the label files will hold them, before anything is drawn.
        let d = c.class.sample_dims(rng);
        let dims = Dims {
            l: round_dp(d.l, LABEL_DP),
            w: round_dp(d.w, LABEL_DP),
            h: round_dp(d.h, LABEL_DP),
        };
        let at = layout.to_road(c.at.0, c.at.1);
        let centre = Vector3::new(
            round_dp(at.x, LABEL_DP),
            round_dp(at.y, LABEL_DP),
            dims.h / 2.0,
        );
        let dist = (centre - cam.centre()).norm();
        if dist < cfg.distance_m[0] || dist > cfg.distance_m[1] {
            continue;
        }
        let mut obj = SynthObject {
            class: c.class,
            dims,
            centre,
            yaw: rounded_yaw(c.yaw),
            parts: Vec::new(),
        };
        // Keep every corner well in front of the camera so projections are finite.
        if obj.corners().iter().any(|p| cam.to_cam(p).z < 1.0) {
            continue;
        }
        let fp = obj.footprint();
        let clear = |o: &Footprint| !fp.overlaps(o, cfg.clearance_m / 2.0);
        if !out.iter().all(|o| clear(&o.footprint())) || !obstacles.iter().all(clear) {
            continue;
        }
        obj.parts = shapes::parts(obj.class, dims, rng);
        out.push(obj);
    }
    out
}

/// `yaw` wrapped into `(−π, π]` and rounded to `LABEL_DP` decimals, staying inside the range.
fn rounded_yaw(yaw: f64) -> f64 {
    let r = round_dp(wrap(yaw), LABEL_DP);
    let step = 10f64.powi(-LABEL_DP);
    if r > PI {
        round_dp(r - step, LABEL_DP)
    } else if r <= -PI {
        round_dp(r + step, LABEL_DP)
    } else {
        r
    }
}

fn candidate<R: Rng>(rng: &mut R, x: &Intersection, u: f64, v: f64) -> Option<Candidate> {
    let jitter = Normal::new(0.0, 0.04).expect("sigma");
    let region = x.region(u, v);
    match region {
        Region::Lot => None,
        // Sidewalks cover much of the image; thin them so vehicles stay the majority, as on real
        // roadside data.
        Region::Sidewalk if !rng.random_bool(0.35) => None,
        Region::Sidewalk => {
            let class = if rng.random_bool(0.85) {
                SynthClass::Pedestrian
            } else {
                SynthClass::Cyclist
            };
            let yaw = if rng.random_bool(0.7) {
                let along_a = (v.abs() - x.half_a()) < (u.abs() - x.half_b());
                let base = if along_a {
                    x.angle
                } else {
                    x.angle + FRAC_PI_2
                };
                base + if rng.random_bool(0.5) { 0.0 } else { PI } + 3.0 * jitter.sample(rng)
            } else {
                rng.random_range(-PI..PI)
            };
            Some(Candidate {
                class,
                at: (u, v),
                yaw,
            })
        }
        Region::ArmA { s } | Region::ArmB { s } if x.in_zebra(s) && rng.random_bool(0.6) => {
            let road_a = matches!(region, Region::ArmA { .. });
            let class = if rng.random_bool(0.85) {
                SynthClass::Pedestrian
            } else {
                SynthClass::Cyclist
            };
            let across = if road_a { x.angle + FRAC_PI_2 } else { x.angle };
            let flip = if rng.random_bool(0.5) { 0.0 } else { PI };
            Some(Candidate {
                class,
                at: (u, v),
                yaw: across + flip + 4.0 * jitter.sample(rng),
            })
        }
        Region::ArmA { .. } | Region::ArmB { .. } | Region::Junction => {
            let road_a = match region {
                Region::ArmA { .. } => true,
                Region::ArmB { .. } => false,
                _ => rng.random_bool(0.5),
            };
            let (lat, lanes, lane_w) = if road_a {
                (v, x.lanes_a, x.lane_w_a)
            } else {
                (u, x.lanes_b, x.lane_w_b)
            };
            // Road A: +u traffic on −v. Road B: +v traffic on +u.
            let forward = if road_a { lat < 0.0 } else { lat > 0.0 };
            let k = ((lat.abs() / lane_w) as u32).min(lanes - 1);
            let heading = x.heading(road_a, forward);
            let r: f64 = rng.random();
            let class = match r {
                r if r < 0.06 => SynthClass::Cyclist,
                r if r < 0.68 => SynthClass::Car,
                r if r < 0.8 => SynthClass::Van,
                r if r < 0.92 => SynthClass::Truck,
                _ => SynthClass::Bus,
            };
            if matches!(region, Region::Junction)
                && class != SynthClass::Cyclist
                && rng.random_bool(0.3)
            {
                // Turning traffic: anywhere in the junction, heading part-way through a turn.
                let turn =
                    rng.random_range(0.2..1.35) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                return Some(Candidate {
                    class,
                    at: (u, v),
                    yaw: heading + turn,
                });
            }
            let mut centre_lat = x.lane_centre(road_a, forward, k) + 4.0 * jitter.sample(rng);
            if class == SynthClass::Cyclist {
                // Ride in the outermost lane, near the kerb.
                let edge = x.lane_centre(road_a, forward, lanes - 1);
                centre_lat = edge + edge.signum() * (lane_w / 2.0 - 0.9);
            }
            let along = if road_a { u } else { v };
            let at = if road_a {
                (along, centre_lat)
            } else {
                (centre_lat, along)
            };
            Some(Candidate {
                class,
                at,
                yaw: heading + jitter.sample(rng),
            })
        }
    }
}
