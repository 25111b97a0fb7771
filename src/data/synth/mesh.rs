//! Cuboid primitives and their triangles.

use nalgebra::{Rotation3, Vector3};

/// Linear RGB colour, components in `[0, 1]`.
pub type Rgb = [f32; 3];

/// An axis-aligned box in an object's local frame (x along the length, y left, z up, origin at the
/// centre of the object's footprint on the road).
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    /// Minimum corner (local metres).
    pub min: Vector3<f64>,
    /// Maximum corner (local metres).
    pub max: Vector3<f64>,
    /// Albedo.
    pub colour: Rgb,
}

impl Part {
    /// A part from its corners and colour.
    pub fn new(min: [f64; 3], max: [f64; 3], colour: Rgb) -> Self {
        Self {
            min: Vector3::from(min),
            max: Vector3::from(max),
            colour,
        }
    }
}

/// A rigid placement on the road: yaw about +z (CCW, 0 = local x along road x) and a translation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Translation of the local origin in the road frame.
    pub origin: Vector3<f64>,
    /// Yaw about +z in radians.
    pub yaw: f64,
}

impl Pose {
    /// Maps a local point into the road frame.
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw) * p + self.origin
    }
}

/// One flat-shaded triangle in the road frame with its outward unit normal.
#[derive(Debug, Clone, PartialEq)]
pub struct Tri {
    /// Vertices in the road frame.
    pub v: [Vector3<f64>; 3],
    /// Outward unit normal in the road frame.
    pub normal: Vector3<f64>,
    /// Albedo.
    pub colour: Rgb,
}

/// The 8 corners of the local box `[min, max]`, placed by `pose`. Order: bottom face
/// (−x−y, +x−y, +x+y, −x+y) then the top face in the same order.
pub fn box_corners(min: &Vector3<f64>, max: &Vector3<f64>, pose: &Pose) -> [Vector3<f64>; 8] {
    let c = |x: f64, y: f64, z: f64| pose.apply(&Vector3::new(x, y, z));
    [
        c(min.x, min.y, min.z),
        c(max.x, min.y, min.z),
        c(max.x, max.y, min.z),
        c(min.x, max.y, min.z),
        c(min.x, min.y, max.z),
        c(max.x, min.y, max.z),
        c(max.x, max.y, max.z),
        c(min.x, max.y, max.z),
    ]
}

/// Appends the 12 triangles of `part` placed by `pose` to `out`.
pub fn push_part(part: &Part, pose: &Pose, out: &mut Vec<Tri>) {
    let k = box_corners(&part.min, &part.max, pose);
    let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), pose.yaw);
    // (quad corner indices, local outward normal)
    let faces: [([usize; 4], [f64; 3]); 6] = [
        ([0, 1, 2, 3], [0.0, 0.0, -1.0]),
        ([4, 5, 6, 7], [0.0, 0.0, 1.0]),
        ([0, 1, 5, 4], [0.0, -1.0, 0.0]),
        ([3, 2, 6, 7], [0.0, 1.0, 0.0]),
        ([0, 3, 7, 4], [-1.0, 0.0, 0.0]),
        ([1, 2, 6, 5], [1.0, 0.0, 0.0]),
    ];
    for (q, n) in faces {
        let normal = rot * Vector3::from(n);
        out.push(Tri {
            v: [k[q[0]], k[q[1]], k[q[2]]],
            normal,
            colour: part.colour,
        });
        out.push(Tri {
            v: [k[q[0]], k[q[2]], k[q[3]]],
            normal,
            colour: part.colour,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_triangles_cover_the_corners_with_outward_normals() {
        let part = Part::new([-2.0, -1.0, 0.0], [2.0, 1.0, 1.5], [0.5; 3]);
        let pose = Pose {
            origin: Vector3::new(10.0, 3.0, 0.0),
            yaw: 0.7,
        };
        let mut tris = Vec::new();
        push_part(&part, &pose, &mut tris);
        assert_eq!(tris.len(), 12);
        let centre = pose.apply(&Vector3::new(0.0, 0.0, 0.75));
        for t in &tris {
            let mid = (t.v[0] + t.v[1] + t.v[2]) / 3.0;
            assert!((mid - centre).dot(&t.normal) > 0.0, "normal points inward");
            let n = (t.v[1] - t.v[0]).cross(&(t.v[2] - t.v[0]));
            assert!(
                n.normalize().cross(&t.normal).norm() < 1e-9,
                "normal not face normal"
            );
        }
    }
}
