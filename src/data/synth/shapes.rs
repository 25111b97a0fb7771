//! Object classes, their size distributions and their shapes as stacks of coloured boxes.
//!
//! Every part of an object lies inside its labelled box `[−l/2, l/2] × [−w/2, w/2] × [0, h]`
//! (local frame: x along the length, y left, z up from the road), and every object touches z = 0.

use rand::Rng;
use rand_distr::{Distribution, Normal};

use super::mesh::{Part, Rgb};

/// Classes the generator places (DAIR-V2X-I `type` names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum SynthClass {
    /// Passenger car.
    Car,
    /// Van / minibus.
    Van,
    /// Truck (cab + cargo box).
    Truck,
    /// Bus.
    Bus,
    /// Pedestrian.
    Pedestrian,
    /// Cyclist (rider on a bicycle).
    Cyclist,
}

/// Box dimensions in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dims {
    /// Length (along the heading).
    pub l: f64,
    /// Width.
    pub w: f64,
    /// Height.
    pub h: f64,
}

impl SynthClass {
    /// All classes.
    pub const ALL: [SynthClass; 6] = [
        Self::Car,
        Self::Van,
        Self::Truck,
        Self::Bus,
        Self::Pedestrian,
        Self::Cyclist,
    ];

    /// The DAIR-V2X-I `type` string.
    pub fn name(self) -> &'static str {
        match self {
            Self::Car => "Car",
            Self::Van => "Van",
            Self::Truck => "Truck",
            Self::Bus => "Bus",
            Self::Pedestrian => "Pedestrian",
            Self::Cyclist => "Cyclist",
        }
    }

    /// Parses a DAIR-V2X-I `type` string (case-insensitive).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|c| c.name().eq_ignore_ascii_case(name))
    }

    /// True for motor vehicles (Car, Van, Truck, Bus).
    pub fn is_vehicle(self) -> bool {
        matches!(self, Self::Car | Self::Van | Self::Truck | Self::Bus)
    }

    /// Mean and standard deviation of (l, w, h) in metres.
    pub fn size_stats(self) -> [(f64, f64); 3] {
        match self {
            Self::Car => [(4.5, 0.3), (1.85, 0.1), (1.5, 0.1)],
            Self::Van => [(5.0, 0.4), (1.95, 0.1), (2.0, 0.15)],
            Self::Truck => [(8.0, 1.6), (2.45, 0.1), (3.1, 0.35)],
            Self::Bus => [(11.0, 1.0), (2.55, 0.05), (3.2, 0.15)],
            Self::Pedestrian => [(0.5, 0.08), (0.6, 0.08), (1.7, 0.1)],
            Self::Cyclist => [(1.75, 0.12), (0.65, 0.08), (1.7, 0.1)],
        }
    }

    /// Samples dimensions from a normal per axis, clamped to ±2.5 σ.
    pub fn sample_dims<R: Rng>(self, rng: &mut R) -> Dims {
        let [l, w, h] = self.size_stats().map(|(m, s)| {
            let x: f64 = Normal::new(m, s).expect("positive sigma").sample(rng);
            x.clamp(m - 2.5 * s, m + 2.5 * s)
        });
        Dims { l, w, h }
    }
}

const GLASS: Rgb = [0.1, 0.13, 0.17];
const TYRE: Rgb = [0.05, 0.05, 0.05];

/// A random vehicle paint colour.
fn paint<R: Rng>(rng: &mut R) -> Rgb {
    const PALETTE: [Rgb; 10] = [
        [0.85, 0.85, 0.85],
        [0.05, 0.05, 0.06],
        [0.55, 0.56, 0.58],
        [0.3, 0.31, 0.33],
        [0.6, 0.06, 0.05],
        [0.08, 0.16, 0.45],
        [0.05, 0.08, 0.2],
        [0.1, 0.3, 0.15],
        [0.8, 0.65, 0.1],
        [0.35, 0.22, 0.12],
    ];
    let c = PALETTE[rng.random_range(0..PALETTE.len())];
    let k = rng.random_range(0.85..1.15f32);
    [
        (c[0] * k).min(1.0),
        (c[1] * k).min(1.0),
        (c[2] * k).min(1.0),
    ]
}

fn random_rgb<R: Rng>(rng: &mut R, lo: f32, hi: f32) -> Rgb {
    [
        rng.random_range(lo..hi),
        rng.random_range(lo..hi),
        rng.random_range(lo..hi),
    ]
}

/// Builds the parts of one object of `class` with box `d`.
pub fn parts<R: Rng>(class: SynthClass, d: Dims, rng: &mut R) -> Vec<Part> {
    match class {
        SynthClass::Car => car(d, rng),
        SynthClass::Van => van(d, rng),
        SynthClass::Truck => truck(d, rng),
        SynthClass::Bus => bus(d, rng),
        SynthClass::Pedestrian => pedestrian(d, rng),
        SynthClass::Cyclist => cyclist(d, rng),
    }
}

/// Four (or more) wheels: `axles` are x positions; wheels reach the sides of the box.
fn wheels(d: Dims, axles: &[f64], radius: f64, out: &mut Vec<Part>) {
    let (hw, tw) = (d.w / 2.0, 0.25_f64.min(d.w * 0.15));
    for &x in axles {
        for (y0, y1) in [(-hw, -hw + tw), (hw - tw, hw)] {
            out.push(Part::new(
                [x - radius, y0, 0.0],
                [x + radius, y1, 2.0 * radius],
                TYRE,
            ));
        }
    }
}

fn car<R: Rng>(d: Dims, rng: &mut R) -> Vec<Part> {
    let (hl, hw, h) = (d.l / 2.0, d.w / 2.0, d.h);
    let body = paint(rng);
    let r = 0.21 * h;
    let mut p = Vec::new();
    wheels(d, &[hl - 0.19 * d.l, -hl + 0.19 * d.l], r, &mut p);
    let belt = rng.random_range(0.58..0.66) * h;
    p.push(Part::new(
        [-hl, -hw + 0.03, 0.17 * h],
        [hl, hw - 0.03, belt],
        body,
    ));
    let front = hl - rng.random_range(0.26..0.34) * d.l;
    let rear = -hl + rng.random_range(0.12..0.22) * d.l;
    p.push(Part::new(
        [rear, -hw + 0.12, belt],
        [front, hw - 0.12, 0.94 * h],
        GLASS,
    ));
    p.push(Part::new(
        [rear + 0.1, -hw + 0.15, 0.94 * h],
        [front - 0.1, hw - 0.15, h],
        body,
    ));
    p
}

fn van<R: Rng>(d: Dims, rng: &mut R) -> Vec<Part> {
    let (hl, hw, h) = (d.l / 2.0, d.w / 2.0, d.h);
    let body = paint(rng);
    let r = 0.17 * h;
    let mut p = Vec::new();
    wheels(d, &[hl - 0.17 * d.l, -hl + 0.17 * d.l], r, &mut p);
    p.push(Part::new(
        [-hl, -hw + 0.03, 0.15 * h],
        [hl, hw - 0.03, 0.55 * h],
        body,
    ));
    let nose = hl - 0.12 * d.l;
    p.push(Part::new(
        [-hl, -hw + 0.05, 0.55 * h],
        [nose, hw - 0.05, h],
        body,
    ));
    p.push(Part::new(
        [nose, -hw + 0.1, 0.55 * h],
        [nose + 0.05 * d.l, hw - 0.1, 0.92 * h],
        GLASS,
    ));
    p.push(Part::new(
        [-hl + 0.1 * d.l, -hw + 0.03, 0.6 * h],
        [nose - 0.05, hw - 0.03, 0.85 * h],
        GLASS,
    ));
    p
}

fn truck<R: Rng>(d: Dims, rng: &mut R) -> Vec<Part> {
    let (hl, hw, h) = (d.l / 2.0, d.w / 2.0, d.h);
    let (cab, cargo) = (paint(rng), random_rgb(rng, 0.2, 0.85));
    let r = 0.5_f64.min(0.16 * h);
    let mut p = Vec::new();
    let mut axles = vec![hl - 1.1, -hl + 1.2];
    if d.l > 8.0 {
        axles.push(-hl + 1.2 + 2.2 * r + 0.1);
    }
    wheels(d, &axles, r, &mut p);
    let cab_len = 2.2_f64.min(0.35 * d.l);
    let cab_h = rng.random_range(0.75..0.9) * h;
    p.push(Part::new(
        [hl - cab_len, -hw + 0.05, 1.6 * r],
        [hl, hw - 0.05, cab_h],
        cab,
    ));
    p.push(Part::new(
        [hl - 0.08, -hw + 0.2, 0.55 * cab_h],
        [hl, hw - 0.2, 0.9 * cab_h],
        GLASS,
    ));
    p.push(Part::new(
        [-hl, -hw + 0.02, 1.8 * r],
        [hl - cab_len - 0.15, hw - 0.02, h],
        cargo,
    ));
    p
}

fn bus<R: Rng>(d: Dims, rng: &mut R) -> Vec<Part> {
    let (hl, hw, h) = (d.l / 2.0, d.w / 2.0, d.h);
    let body = paint(rng);
    let r = 0.15 * h;
    let mut p = Vec::new();
    wheels(d, &[hl - 2.6, -hl + 3.0], r, &mut p);
    p.push(Part::new(
        [-hl, -hw + 0.04, 0.1 * h],
        [hl, hw - 0.04, 0.95 * h],
        body,
    ));
    p.push(Part::new(
        [-hl + 0.3, -hw, 0.5 * h],
        [hl - 0.05, hw, 0.86 * h],
        GLASS,
    ));
    p.push(Part::new(
        [hl - 0.06, -hw + 0.15, 0.3 * h],
        [hl, hw - 0.15, 0.86 * h],
        GLASS,
    ));
    let roof = [
        body[0] * 0.8 + 0.15,
        body[1] * 0.8 + 0.15,
        body[2] * 0.8 + 0.15,
    ];
    p.push(Part::new(
        [-hl + 0.5, -hw + 0.2, 0.95 * h],
        [hl - 1.0, hw - 0.2, h],
        roof,
    ));
    p
}

fn person<R: Rng>(hl: f64, hw: f64, z0: f64, h: f64, rng: &mut R, walking: bool) -> Vec<Part> {
    let shirt = random_rgb(rng, 0.1, 0.9);
    let trousers = random_rgb(rng, 0.05, 0.45);
    let s = rng.random_range(0.35..0.6f32);
    let skin = [s, s * 0.78, s * 0.62];
    let leg_top = z0 + 0.47 * (h - z0);
    let (lx, ly) = (0.3 * hl, 0.4 * hw);
    let stride = if walking {
        rng.random_range(0.0..(hl - lx))
    } else {
        0.0
    };
    let mut p = Vec::new();
    if walking {
        p.push(Part::new(
            [stride - lx, -0.9 * ly - ly, z0],
            [stride + lx, -0.1 * ly, leg_top],
            trousers,
        ));
        p.push(Part::new(
            [-stride - lx, 0.1 * ly, z0],
            [-stride + lx, 0.9 * ly + ly, leg_top],
            trousers,
        ));
    }
    let torso_top = z0 + 0.82 * (h - z0);
    let torso_bottom = if walking { leg_top } else { z0 };
    p.push(Part::new(
        [-0.55 * hl, -0.75 * hw, torso_bottom],
        [0.55 * hl, 0.75 * hw, torso_top],
        shirt,
    ));
    let swing = if walking { 0.4 * stride } else { 0.0 };
    let arm_bottom = z0 + 0.5 * (h - z0);
    p.push(Part::new(
        [-swing - 0.2 * hl, -hw, arm_bottom],
        [-swing + 0.2 * hl, -0.75 * hw, torso_top],
        shirt,
    ));
    p.push(Part::new(
        [swing - 0.2 * hl, 0.75 * hw, arm_bottom],
        [swing + 0.2 * hl, hw, torso_top],
        shirt,
    ));
    p.push(Part::new(
        [-0.35 * hl, -0.3 * hw, h - 0.13 * (h - z0)],
        [0.35 * hl, 0.3 * hw, h],
        skin,
    ));
    p.push(Part::new(
        [-0.25 * hl, -0.2 * hw, torso_top],
        [0.25 * hl, 0.2 * hw, h - 0.13 * (h - z0)],
        skin,
    ));
    p
}

fn pedestrian<R: Rng>(d: Dims, rng: &mut R) -> Vec<Part> {
    person(d.l / 2.0, d.w / 2.0, 0.0, d.h, rng, true)
}

fn cyclist<R: Rng>(d: Dims, rng: &mut R) -> Vec<Part> {
    let (hl, hw, h) = (d.l / 2.0, d.w / 2.0, d.h);
    let frame = random_rgb(rng, 0.05, 0.8);
    let wr = 0.2 * d.l;
    let mut p = vec![
        Part::new([-hl, -0.03, 0.0], [-hl + 2.0 * wr, 0.03, 2.0 * wr], TYRE),
        Part::new([hl - 2.0 * wr, -0.03, 0.0], [hl, 0.03, 2.0 * wr], TYRE),
        Part::new(
            [-hl + wr, -0.03, 0.9 * wr],
            [hl - wr, 0.03, 1.4 * wr],
            frame,
        ),
        Part::new(
            [hl - wr - 0.06, -0.85 * hw, 0.55 * h],
            [hl - wr, 0.85 * hw, 0.58 * h],
            frame,
        ),
    ];
    // Rider: legs to the pedals, then a torso leaning forward over the frame.
    let trousers = random_rgb(rng, 0.05, 0.45);
    p.push(Part::new(
        [-0.15 * hl, -0.35 * hw, 0.25 * h],
        [0.1 * hl, -0.1 * hw, 0.55 * h],
        trousers,
    ));
    p.push(Part::new(
        [-0.15 * hl, 0.1 * hw, 0.25 * h],
        [0.1 * hl, 0.35 * hw, 0.55 * h],
        trousers,
    ));
    let mut rider = person(0.35 * hl, 0.8 * hw, 0.55 * h, h, rng, false);
    for part in &mut rider {
        part.min.x -= 0.1 * hl;
        part.max.x -= 0.1 * hl;
    }
    p.extend(rider);
    p
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::rngs::StdRng;

    #[test]
    fn parts_stay_inside_their_box_and_touch_the_road() {
        let mut rng = StdRng::seed_from_u64(5);
        for class in SynthClass::ALL {
            for _ in 0..200 {
                let d = class.sample_dims(&mut rng);
                let [(ml, sl), (mw, sw), (mh, sh)] = class.size_stats();
                assert!(
                    (d.l - ml).abs() <= 2.5 * sl + 1e-12 && (d.w - mw).abs() <= 2.5 * sw + 1e-12
                );
                assert!((d.h - mh).abs() <= 2.5 * sh + 1e-12);
                let ps = parts(class, d, &mut rng);
                let tol = 1e-9;
                let mut bottom = f64::INFINITY;
                for p in &ps {
                    assert!(
                        p.min.x >= -d.l / 2.0 - tol && p.max.x <= d.l / 2.0 + tol,
                        "{class:?} x {p:?} {d:?}"
                    );
                    assert!(
                        p.min.y >= -d.w / 2.0 - tol && p.max.y <= d.w / 2.0 + tol,
                        "{class:?} y {p:?} {d:?}"
                    );
                    assert!(p.min.z >= -tol && p.max.z <= d.h + tol, "{class:?} z {p:?}");
                    assert!(
                        p.min.x < p.max.x && p.min.y < p.max.y && p.min.z < p.max.z,
                        "{class:?} empty {p:?}"
                    );
                    bottom = bottom.min(p.min.z);
                }
                assert_eq!(bottom, 0.0, "{class:?} floats");
                let top = ps.iter().map(|p| p.max.z).fold(0.0, f64::max);
                assert!((top - d.h).abs() < 1e-9, "{class:?} top {top} vs {}", d.h);
            }
        }
        assert_eq!(SynthClass::from_name("truck"), Some(SynthClass::Truck));
    }
}
