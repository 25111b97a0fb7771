//! Lifting network-input pixels to road-frame points, by height (BEVHeight) or depth (BEVDepth).
//!
//! Height lift: the point on the pixel ray whose height above the reference plane is `h`,
//! i.e. the intersection of the ray with the plane `z = h` (spec §1.7 C; the official
//! virtual-frame formula gives the same point). Rays that meet the plane only behind the
//! camera (at or above the horizon) have no solution and are dropped explicitly.
//! Depth lift: `C + d·R·K⁻¹·(u, v, 1)` with `d` the camera z-depth (spec §1.7, BEVDepth).

use nalgebra::{Matrix3, Matrix4, Vector3};

use super::image_transform::ImageTransform;
use crate::calib::Calibration;

/// Everything needed to lift an input pixel: intrinsics, pose, input transform and BEV augmentation.
#[derive(Debug, Clone, PartialEq)]
pub struct LiftCamera {
    k_inv: Matrix3<f64>,
    rotation: Matrix3<f64>,
    centre: Vector3<f64>,
    ida: ImageTransform,
    bda: Matrix3<f64>,
}

impl LiftCamera {
    /// A lift camera from a camera matrix, a 4×4 camera→road matrix, the input transform and
    /// a BEV augmentation (identity at test time).
    pub fn new(
        k: &Matrix3<f64>,
        camera_to_road: &Matrix4<f64>,
        ida: ImageTransform,
        bda: Matrix3<f64>,
    ) -> Self {
        let k_inv = k
            .try_inverse()
            .unwrap_or_else(|| Matrix3::from_element(f64::NAN));
        Self {
            k_inv,
            rotation: camera_to_road.fixed_view::<3, 3>(0, 0).into_owned(),
            centre: camera_to_road.fixed_view::<3, 1>(0, 3).into_owned(),
            ida,
            bda,
        }
    }

    /// A lift camera from a validated calibration and the input transform.
    pub fn from_calibration(calib: &Calibration, ida: ImageTransform) -> Self {
        Self::new(
            &calib.intrinsics.k,
            &calib.extrinsics.camera_to_road_matrix(),
            ida,
            Matrix3::identity(),
        )
    }

    /// Camera centre in the road frame.
    pub fn centre(&self) -> Vector3<f64> {
        self.centre
    }

    /// True when a non-identity BEV augmentation is set.
    pub fn has_bda(&self) -> bool {
        !is_identity(&self.bda)
    }

    /// Applies the BEV augmentation (skipped when it is the identity).
    pub fn apply_bda(&self, p: Vector3<f64>) -> Vector3<f64> {
        if is_identity(&self.bda) {
            p
        } else {
            self.bda * p
        }
    }

    /// The road-frame ray direction (camera z component 1) of an input pixel.
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        let (u0, v0) = self.ida.to_original(u, v);
        self.rotation * (self.k_inv * Vector3::new(u0, v0, 1.0))
    }

    /// The road-frame point of input pixel `(u, v)` at height `h`, or `None` if the ray meets
    /// the plane `z = h` only behind the camera, never, or at a non-finite point.
    pub fn lift_height(&self, u: f64, v: f64, h: f64) -> Option<Vector3<f64>> {
        lift_ray_height(&self.centre, &self.ray(u, v), h).map(|p| self.apply_bda(p))
    }

    /// The road-frame point of input pixel `(u, v)` at camera depth `d`, or `None` if `d ≤ 0`.
    pub fn lift_depth(&self, u: f64, v: f64, d: f64) -> Option<Vector3<f64>> {
        if d <= 0.0 || !d.is_finite() {
            return None;
        }
        let p = self.apply_bda(self.centre + self.ray(u, v) * d);
        p.iter().all(|c| c.is_finite()).then_some(p)
    }
}

/// Intersection of the ray `centre + t·ray` (t > 0) with the plane `z = h`.
pub fn lift_ray_height(centre: &Vector3<f64>, ray: &Vector3<f64>, h: f64) -> Option<Vector3<f64>> {
    lift_ray_height_inv(centre, ray, 1.0 / ray.z, h)
}

/// [`lift_ray_height`] with `1 / ray.z` precomputed (the table builder hoists it per pixel).
#[inline]
pub fn lift_ray_height_inv(
    centre: &Vector3<f64>,
    ray: &Vector3<f64>,
    inv_ray_z: f64,
    h: f64,
) -> Option<Vector3<f64>> {
    let t = (h - centre.z) * inv_ray_z;
    // Rejects NaN, ±∞ and t ≤ 0 (behind the camera or never meeting the plane).
    if !(t > 0.0 && t < f64::INFINITY) {
        return None;
    }
    Some(Vector3::new(
        centre.x + ray.x * t,
        centre.y + ray.y * t,
        centre.z + ray.z * t,
    ))
}
/// True when `m` is exactly the identity (skips the BEV-augmentation multiply).
fn is_identity(m: &Matrix3<f64>) -> bool {
    *m == Matrix3::identity()
}
