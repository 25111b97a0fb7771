//! Image-plane polygon helpers: convex hull, area, clipping to the image, point distance.

use nalgebra::Point2;

/// Convex hull (counter-clockwise in a y-up sense; orientation-agnostic users only) of `pts`,
/// Andrew's monotone chain. Collinear points are dropped.
pub fn convex_hull(pts: &[Point2<f64>]) -> Vec<Point2<f64>> {
    let mut p: Vec<Point2<f64>> = pts.to_vec();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: &Point2<f64>, a: &Point2<f64>, b: &Point2<f64>| {
        (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
    };
    let mut hull: Vec<Point2<f64>> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Point2<f64>>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for q in iter {
            while hull.len() >= start + 2
                && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], q) <= 0.0
            {
                hull.pop();
            }
            hull.push(*q);
        }
        hull.pop();
    }
    hull
}

/// Absolute area of a simple polygon (shoelace).
pub fn area(poly: &[Point2<f64>]) -> f64 {
    let n = poly.len();
    if n < 3 {
        return 0.0;
    }
    let s: f64 = (0..n)
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            a.x * b.y - b.x * a.y
        })
        .sum();
    s.abs() / 2.0
}

/// Clips a convex polygon to the rectangle `[0, w] × [0, h]` (Sutherland–Hodgman).
pub fn clip_to_rect(poly: &[Point2<f64>], w: f64, h: f64) -> Vec<Point2<f64>> {
    // Each edge: keep points with f(p) >= 0.
    let planes: [(f64, f64, f64); 4] = [
        (1.0, 0.0, 0.0),
        (-1.0, 0.0, w),
        (0.0, 1.0, 0.0),
        (0.0, -1.0, h),
    ];
    let mut out = poly.to_vec();
    for (a, b, c) in planes {
        let input = std::mem::take(&mut out);
        let f = |p: &Point2<f64>| a * p.x + b * p.y + c;
        for i in 0..input.len() {
            let (p, q) = (input[i], input[(i + 1) % input.len()]);
            let (fp, fq) = (f(&p), f(&q));
            if fp >= 0.0 {
                out.push(p);
            }
            if (fp >= 0.0) != (fq >= 0.0) {
                let t = fp / (fp - fq);
                out.push(Point2::new(p.x + (q.x - p.x) * t, p.y + (q.y - p.y) * t));
            }
        }
    }
    out
}

/// Distance from `p` to the convex polygon `poly` (0 inside or on the boundary).
pub fn distance_outside(poly: &[Point2<f64>], p: &Point2<f64>) -> f64 {
    let n = poly.len();
    if n == 0 {
        return f64::INFINITY;
    }
    if n >= 3 {
        // Inside when p is on the same side of every edge.
        let sides: Vec<f64> = (0..n)
            .map(|i| {
                let (a, b) = (poly[i], poly[(i + 1) % n]);
                (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
            })
            .collect();
        if sides.iter().all(|&s| s >= 0.0) || sides.iter().all(|&s| s <= 0.0) {
            return 0.0;
        }
    }
    (0..n)
        .map(|i| segment_distance(&poly[i], &poly[(i + 1) % n], p))
        .fold(f64::INFINITY, f64::min)
}

fn segment_distance(a: &Point2<f64>, b: &Point2<f64>, p: &Point2<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * t - p).norm()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_area_clip_and_distance() {
        let pts: Vec<Point2<f64>> = [
            (0.0, 0.0),
            (4.0, 0.0),
            (4.0, 2.0),
            (0.0, 2.0),
            (2.0, 1.0),
            (1.0, 1.5),
        ]
        .iter()
        .map(|&(x, y)| Point2::new(x, y))
        .collect();
        let hull = convex_hull(&pts);
        assert_eq!(hull.len(), 4);
        assert!((area(&hull) - 8.0).abs() < 1e-12);
        // Half of the rectangle lies left of x = 2 … clip to [0, 2] × [0, 10].
        let clipped = clip_to_rect(&hull, 2.0, 10.0);
        assert!((area(&clipped) - 4.0).abs() < 1e-12);
        // Shift the rectangle: x ∈ [-1, 3] clipped to [0, 10] keeps 3/4.
        let shifted: Vec<_> = hull.iter().map(|p| Point2::new(p.x - 1.0, p.y)).collect();
        assert!((area(&clip_to_rect(&shifted, 10.0, 10.0)) - 6.0).abs() < 1e-12);
        assert_eq!(distance_outside(&hull, &Point2::new(1.0, 1.0)), 0.0);
        assert!((distance_outside(&hull, &Point2::new(5.0, 1.0)) - 1.0).abs() < 1e-12);
        assert!((distance_outside(&hull, &Point2::new(7.0, 6.0)) - 5.0).abs() < 1e-12);
    }
}
