//! Oriented rectangles on the road plane (bird's-eye view) and their overlap test.

use nalgebra::Vector2;

/// An oriented rectangle in the road plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    /// Centre (road x, y).
    pub centre: Vector2<f64>,
    /// Half length along the heading.
    pub half_l: f64,
    /// Half width across the heading.
    pub half_w: f64,
    /// Heading (yaw about +z, CCW from road +x).
    pub yaw: f64,
}

impl Footprint {
    /// The 4 corners, counter-clockwise.
    pub fn corners(&self) -> [Vector2<f64>; 4] {
        let (s, c) = self.yaw.sin_cos();
        let ax = Vector2::new(c, s) * self.half_l;
        let ay = Vector2::new(-s, c) * self.half_w;
        let o = self.centre;
        [o - ax - ay, o + ax - ay, o + ax + ay, o - ax + ay]
    }

    /// True when the rectangles, each grown by `margin` on every side, overlap (separating-axis test).
    pub fn overlaps(&self, other: &Footprint, margin: f64) -> bool {
        let grow = |f: &Footprint| Footprint {
            half_l: f.half_l + margin,
            half_w: f.half_w + margin,
            ..*f
        };
        let (a, b) = (grow(self), grow(other));
        let (ca, cb) = (a.corners(), b.corners());
        for f in [&a, &b] {
            let (s, c) = f.yaw.sin_cos();
            for axis in [Vector2::new(c, s), Vector2::new(-s, c)] {
                let (amin, amax) = extent(&ca, &axis);
                let (bmin, bmax) = extent(&cb, &axis);
                if amax <= bmin || bmax <= amin {
                    return false;
                }
            }
        }
        true
    }
}

fn extent(corners: &[Vector2<f64>; 4], axis: &Vector2<f64>) -> (f64, f64) {
    corners
        .iter()
        .map(|p| p.dot(axis))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), d| {
            (lo.min(d), hi.max(d))
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fp(x: f64, y: f64, yaw: f64) -> Footprint {
        Footprint {
            centre: Vector2::new(x, y),
            half_l: 2.0,
            half_w: 1.0,
            yaw,
        }
    }

    #[test]
    fn separating_axis_cases() {
        assert!(fp(0.0, 0.0, 0.0).overlaps(&fp(3.9, 0.0, 0.0), 0.0));
        assert!(!fp(0.0, 0.0, 0.0).overlaps(&fp(4.1, 0.0, 0.0), 0.0));
        assert!(fp(0.0, 0.0, 0.0).overlaps(&fp(4.1, 0.0, 0.0), 0.1));
        // Rotated 90°: length now along y, reach along x is 1 + 2 = 3.
        assert!(!fp(0.0, 0.0, 0.0).overlaps(&fp(3.1, 0.0, std::f64::consts::FRAC_PI_2), 0.0));
        assert!(fp(0.0, 0.0, 0.0).overlaps(&fp(2.9, 0.0, std::f64::consts::FRAC_PI_2), 0.0));
        // Diagonal boxes whose bounding boxes overlap but the boxes do not.
        let a = fp(0.0, 0.0, std::f64::consts::FRAC_PI_4);
        let b = fp(2.2, -2.2, std::f64::consts::FRAC_PI_4);
        assert!(!a.overlaps(&b, 0.0));
    }
}
