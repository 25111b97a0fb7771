//! Overlaps used by the KITTI evaluator: 2D image boxes, rotated bird's-eye-view boxes and
//! camera-frame 3D boxes, all in `f64`.
//!
//! The rotated overlap is exact: Sutherland–Hodgman clipping of one rectangle by the other,
//! then the shoelace area. The rectangle convention is the official `rotate_iou.py` one
//! (`rbbox_to_corners`): a box `(cx, cy, dx, dy, angle)` has corners
//! `(cos·u + sin·v + cx, −sin·u + cos·v + cy)` for `u = ±dx/2, v = ±dy/2`, which in the camera
//! frame with `(cx, cy) = (x, z)`, `(dx, dy) = (l, w)` and `angle = ry` is the KITTI footprint.
//! Unlike the official float32 kernel, two identical boxes give IoU 1.

use crate::data::labels::kitti::KittiObject;

/// A rotated rectangle in a plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotatedRect {
    /// Centre, first coordinate.
    pub cx: f64,
    /// Centre, second coordinate.
    pub cy: f64,
    /// Size along the rectangle's own first axis.
    pub dx: f64,
    /// Size along the rectangle's own second axis.
    pub dy: f64,
    /// Rotation in radians (official `rotate_iou` sense).
    pub angle: f64,
}

type Pt = (f64, f64);

impl RotatedRect {
    /// The bird's-eye-view footprint of a KITTI object: `(x, z, l, w, ry)`.
    pub fn bev(obj: &KittiObject) -> Self {
        Self {
            cx: obj.location[0],
            cy: obj.location[2],
            dx: obj.length,
            dy: obj.width,
            angle: obj.rotation_y,
        }
    }

    /// Area `dx · dy` (as the official kernel computes it).
    pub fn area(&self) -> f64 {
        self.dx * self.dy
    }

    /// The four corners, counter-clockwise (positive signed area).
    pub fn corners(&self) -> [Pt; 4] {
        let (s, c) = self.angle.sin_cos();
        let (hx, hy) = (self.dx / 2.0, self.dy / 2.0);
        let local = [(-hx, -hy), (-hx, hy), (hx, hy), (hx, -hy)];
        let mut pts = local.map(|(u, v)| (c * u + s * v + self.cx, -s * u + c * v + self.cy));
        if signed_area(&pts) < 0.0 {
            pts.reverse();
        }
        pts
    }
}

/// Signed shoelace area of a polygon (positive when counter-clockwise).
fn signed_area(pts: &[Pt]) -> f64 {
    let n = pts.len();
    let mut sum = 0.0;
    for i in 0..n {
        let (x0, y0) = pts[i];
        let (x1, y1) = pts[(i + 1) % n];
        sum += x0 * y1 - x1 * y0;
    }
    sum / 2.0
}

/// Cross product of `b − a` and `p − a`: positive when `p` is left of the directed edge `a → b`.
fn side(a: Pt, b: Pt, p: Pt) -> f64 {
    (b.0 - a.0) * (p.1 - a.1) - (b.1 - a.1) * (p.0 - a.0)
}

/// Area of the intersection of two convex polygons given counter-clockwise
/// (Sutherland–Hodgman clipping of `subject` by every edge of `clip`).
pub fn convex_intersection_area(subject: &[Pt], clip: &[Pt]) -> f64 {
    let mut poly: Vec<Pt> = subject.to_vec();
    let m = clip.len();
    for k in 0..m {
        if poly.is_empty() {
            return 0.0;
        }
        let (a, b) = (clip[k], clip[(k + 1) % m]);
        let input = std::mem::take(&mut poly);
        let n = input.len();
        for i in 0..n {
            let p = input[(i + n - 1) % n];
            let q = input[i];
            let sp = side(a, b, p);
            let sq = side(a, b, q);
            let p_in = sp >= 0.0;
            let q_in = sq >= 0.0;
            if p_in != q_in {
                // Signs differ, so sp − sq is not zero.
                let t = sp / (sp - sq);
                poly.push((p.0 + t * (q.0 - p.0), p.1 + t * (q.1 - p.1)));
            }
            if q_in {
                poly.push(q);
            }
        }
    }
    if poly.len() < 3 {
        return 0.0;
    }
    signed_area(&poly).abs()
}

/// Area of the intersection of two rotated rectangles.
pub fn rotated_intersection(a: &RotatedRect, b: &RotatedRect) -> f64 {
    if a.area() <= 0.0 || b.area() <= 0.0 {
        return 0.0;
    }
    convex_intersection_area(&a.corners(), &b.corners())
}

/// Intersection over union of two rotated rectangles, in `[0, 1]`
/// (0 when the union is empty).
pub fn rotated_iou(a: &RotatedRect, b: &RotatedRect) -> f64 {
    let inter = rotated_intersection(a, b);
    ratio(inter, a.area() + b.area() - inter)
}

/// `num / den` clamped to `[0, 1]`, 0 when `den ≤ 0` or the result is not finite.
fn ratio(num: f64, den: f64) -> f64 {
    if den <= 0.0 {
        return 0.0;
    }
    let r = num / den;
    if r.is_finite() {
        r.clamp(0.0, 1.0)
    } else {
        0.0
    }
}

/// 2D image-box overlap as `image_box_overlap(criterion = -1)`: IoU of `[x1, y1, x2, y2]`
/// boxes, 0 unless the boxes overlap with positive width and height.
pub fn image_iou(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let iw = a[2].min(b[2]) - a[0].max(b[0]);
    let ih = a[3].min(b[3]) - a[1].max(b[1]);
    if iw <= 0.0 || ih <= 0.0 {
        return 0.0;
    }
    let inter = iw * ih;
    let area_a = (a[2] - a[0]) * (a[3] - a[1]);
    let area_b = (b[2] - b[0]) * (b[3] - b[1]);
    ratio(inter, area_a + area_b - inter)
}

/// 2D overlap as `image_box_overlap(criterion = 0)`: intersection over the area of `a`
/// (used for detections against DontCare regions). Not clamped, like the official code.
pub fn image_overlap_over_first(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let iw = a[2].min(b[2]) - a[0].max(b[0]);
    let ih = a[3].min(b[3]) - a[1].max(b[1]);
    if iw <= 0.0 || ih <= 0.0 {
        return 0.0;
    }
    let area_a = (a[2] - a[0]) * (a[3] - a[1]);
    if area_a == 0.0 {
        return 0.0;
    }
    iw * ih / area_a
}

/// Bird's-eye-view IoU of two KITTI objects: rotated footprint `(x, z, l, w, ry)`.
pub fn bev_iou(a: &KittiObject, b: &KittiObject) -> f64 {
    rotated_iou(&RotatedRect::bev(a), &RotatedRect::bev(b))
}

/// 3D IoU of two KITTI objects in the camera frame (`d3_box_overlap`): rotated footprint
/// intersection times the overlap along y, where a box spans `y − h … y`, over the union of
/// the volumes `l · h · w`.
pub fn iou_3d(a: &KittiObject, b: &KittiObject) -> f64 {
    let inter_bev = rotated_intersection(&RotatedRect::bev(a), &RotatedRect::bev(b));
    if inter_bev <= 0.0 {
        return 0.0;
    }
    let (ya, yb) = (a.location[1], b.location[1]);
    let iy = ya.min(yb) - (ya - a.height).max(yb - b.height);
    if iy <= 0.0 {
        return 0.0;
    }
    let inter = inter_bev * iy;
    let vol_a = a.length * a.height * a.width;
    let vol_b = b.length * b.height * b.width;
    ratio(inter, vol_a + vol_b - inter)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

    fn rect(cx: f64, cy: f64, dx: f64, dy: f64, angle: f64) -> RotatedRect {
        RotatedRect {
            cx,
            cy,
            dx,
            dy,
            angle,
        }
    }

    fn obj(x: f64, y: f64, z: f64, h: f64, w: f64, l: f64, ry: f64) -> KittiObject {
        KittiObject {
            name: "Car".into(),
            truncated: 0.0,
            occluded: 0.0,
            alpha: 0.0,
            bbox: [0.0, 0.0, 1.0, 1.0],
            height: h,
            width: w,
            length: l,
            location: [x, y, z],
            rotation_y: ry,
            score: 0.0,
        }
    }

    #[track_caller]
    fn close(a: f64, b: f64) {
        assert!((a - b).abs() < 1e-12, "{a} != {b}");
    }

    #[test]
    fn dyadic_axis_aligned() {
        // Half overlap of two 2x2 squares: inter 2, union 6.
        assert_eq!(
            rotated_iou(&rect(0., 0., 2., 2., 0.), &rect(1., 0., 2., 2., 0.)),
            1.0 / 3.0
        );
        // 2x1 inside 2x2: 2 / 4.
        assert_eq!(
            rotated_iou(&rect(0., 0., 2., 2., 0.), &rect(0., 0.5, 2., 1., 0.)),
            0.5
        );
        // 1x1 inside 2x2: 1 / 4.
        assert_eq!(
            rotated_iou(&rect(0., 0., 2., 2., 0.), &rect(0.5, 0.5, 1., 1., 0.)),
            0.25
        );
        // Diagonal shift: inter 1, union 7.
        close(
            rotated_iou(&rect(0., 0., 2., 2., 0.), &rect(1., 1., 2., 2., 0.)),
            1.0 / 7.0,
        );
    }

    #[test]
    fn identical_boxes_give_one() {
        for angle in [0.0, 0.3, FRAC_PI_2, -2.5, PI] {
            let r = rect(3.0, -7.0, 4.2, 1.8, angle);
            close(rotated_iou(&r, &r), 1.0);
        }
        let o = obj(1.0, 1.5, 20.0, 1.5, 1.8, 4.0, 0.7);
        close(bev_iou(&o, &o), 1.0);
        close(iou_3d(&o, &o), 1.0);
        assert_eq!(image_iou(&[1., 2., 5., 9.], &[1., 2., 5., 9.]), 1.0);
    }

    #[test]
    fn disjoint_and_touching() {
        assert_eq!(
            rotated_iou(&rect(0., 0., 2., 2., 0.3), &rect(10., 0., 2., 2., 1.0)),
            0.0
        );
        // Sharing an edge only: zero area.
        assert_eq!(
            rotated_iou(&rect(0., 0., 2., 2., 0.), &rect(2., 0., 2., 2., 0.)),
            0.0
        );
        assert_eq!(image_iou(&[0., 0., 1., 1.], &[1., 0., 2., 1.]), 0.0);
        assert_eq!(image_iou(&[0., 0., 1., 1.], &[3., 3., 4., 4.]), 0.0);
    }

    #[test]
    fn contained_rotated_box() {
        // A 1x1 square at 0.6 rad well inside a 10x10 square: 1 / 100.
        close(
            rotated_iou(&rect(0., 0., 10., 10., 0.), &rect(1., -2., 1., 1., 0.6)),
            0.01,
        );
    }

    #[test]
    fn ninety_degree_rotations() {
        // A 2x1 box and the same box turned 90°: inter 1, union 3.
        close(
            rotated_iou(&rect(0., 0., 2., 1., 0.), &rect(0., 0., 2., 1., FRAC_PI_2)),
            1.0 / 3.0,
        );
        // A 2x1 box turned 90° equals a 1x2 box.
        close(
            rotated_iou(&rect(0., 0., 2., 1., FRAC_PI_2), &rect(0., 0., 1., 2., 0.)),
            1.0,
        );
        close(
            rotated_iou(&rect(0., 0., 2., 1., -FRAC_PI_2), &rect(0., 0., 1., 2., PI)),
            1.0,
        );
    }

    #[test]
    fn forty_five_degrees() {
        // A 2x2 square and the same square at 45°: the octagon gives IoU 1/sqrt(2).
        let iou = rotated_iou(&rect(0., 0., 2., 2., 0.), &rect(0., 0., 2., 2., FRAC_PI_4));
        close(iou, std::f64::consts::FRAC_1_SQRT_2);
    }

    #[test]
    fn yaw_near_pi() {
        // ry = π − ε and −π + ε are almost the same heading; a box is point-symmetric, so
        // ry and ry + π give the same footprint.
        let eps = 1e-9;
        let a = rect(5., 30., 4.5, 1.9, PI - eps);
        let b = rect(5., 30., 4.5, 1.9, -PI + eps);
        assert!(rotated_iou(&a, &b) > 1.0 - 1e-8);
        close(
            rotated_iou(&rect(5., 30., 4.5, 1.9, 0.0), &rect(5., 30., 4.5, 1.9, PI)),
            1.0,
        );
        close(
            rotated_iou(
                &rect(5., 30., 4.5, 1.9, 0.2),
                &rect(5., 30., 4.5, 1.9, 0.2 - PI),
            ),
            1.0,
        );
    }

    #[test]
    fn rotation_sense_matches_official() {
        // A long box turned by +0.5 rad: its +x end lies at negative z (official corners).
        let c = rect(0., 0., 4., 0.001, 0.5).corners();
        let far = c
            .iter()
            .copied()
            .fold((0.0, 0.0), |m: Pt, p| if p.0 > m.0 { p } else { m });
        assert!(far.1 < 0.0, "{far:?}");
        // Hence the overlap with an offset box depends on the sense, not only on |angle|.
        let probe = rect(1.5, -0.8, 1.0, 1.0, 0.0);
        let plus = rotated_iou(&rect(0., 0., 4., 1., 0.5), &probe);
        let minus = rotated_iou(&rect(0., 0., 4., 1., -0.5), &probe);
        assert!(plus > minus + 0.05, "{plus} vs {minus}");
    }

    #[test]
    fn iou_3d_height_overlap() {
        // Same footprint; boxes span y in [-2, 0] and [-3, -1]: inter 1·A, union 3·A.
        let a = obj(0., 0., 10., 2., 2., 4., 0.3);
        let b = obj(0., -1., 10., 2., 2., 4., 0.3);
        close(iou_3d(&a, &b), 1.0 / 3.0);
        // No vertical overlap.
        let c = obj(0., -2.0, 10., 2., 2., 4., 0.3);
        assert_eq!(iou_3d(&a, &c), 0.0);
        // Half the footprint and full height: inter 4, union 12 per unit height.
        let d = obj(2., 0., 10., 2., 2., 4., 0.0);
        let e = obj(0., 0., 10., 2., 2., 4., 0.0);
        close(iou_3d(&d, &e), 1.0 / 3.0);
        close(bev_iou(&d, &e), 1.0 / 3.0);
    }

    #[test]
    fn image_boxes() {
        assert_eq!(image_iou(&[0., 0., 2., 2.], &[1., 0., 3., 2.]), 1.0 / 3.0);
        assert_eq!(image_iou(&[0., 0., 2., 2.], &[0., 0., 1., 1.]), 0.25);
        assert_eq!(
            image_overlap_over_first(&[0., 0., 1., 1.], &[0., 0., 2., 2.]),
            1.0
        );
        assert_eq!(
            image_overlap_over_first(&[0., 0., 2., 2.], &[0., 0., 1., 1.]),
            0.25
        );
    }

    fn arb_rect() -> impl Strategy<Value = RotatedRect> {
        (
            -5.0..5.0f64,
            -5.0..5.0f64,
            0.1..8.0f64,
            0.1..8.0f64,
            -4.0..4.0f64,
        )
            .prop_map(|(cx, cy, dx, dy, angle)| rect(cx, cy, dx, dy, angle))
    }

    proptest! {
        #[test]
        fn iou_symmetric_bounded_reflexive(a in arb_rect(), b in arb_rect()) {
            let ab = rotated_iou(&a, &b);
            let ba = rotated_iou(&b, &a);
            prop_assert!((0.0..=1.0).contains(&ab));
            prop_assert!((ab - ba).abs() < 1e-9, "{} vs {}", ab, ba);
            prop_assert!((rotated_iou(&a, &a) - 1.0).abs() < 1e-12);
            // The intersection never exceeds the smaller box.
            let inter = rotated_intersection(&a, &b);
            prop_assert!(inter <= a.area().min(b.area()) * (1.0 + 1e-9) + 1e-12);
        }

        #[test]
        fn iou_invariant_under_rigid_motion(a in arb_rect(), b in arb_rect(),
                                            tx in -20.0..20.0f64, ty in -20.0..20.0f64,
                                            turn in -3.0..3.0f64) {
            // Move both boxes by the same rotation (about the origin) and translation.
            let (s, c) = turn.sin_cos();
            let mv = |r: &RotatedRect| {
                // The official corner map rotates by −angle, so a rigid turn by −turn
                // adds `turn` to every box angle.
                let x = c * r.cx + s * r.cy + tx;
                let y = -s * r.cx + c * r.cy + ty;
                rect(x, y, r.dx, r.dy, r.angle + turn)
            };
            let before = rotated_iou(&a, &b);
            let after = rotated_iou(&mv(&a), &mv(&b));
            prop_assert!((before - after).abs() < 1e-9, "{} vs {}", before, after);
        }
    }
}
