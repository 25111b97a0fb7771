//! Frames derived from the extrinsics: the ground plane in camera coordinates ("denorm"), the
//! virtual frame (+y along the downward plane normal), the reference height and the horizon.

use nalgebra::{Matrix3, Vector3};

use crate::calib::{Extrinsics, Intrinsics, formats::rope3d::rotation_onto};

/// The reference plane `n·p + d = 0` in camera coordinates; `n` is the road +z axis (up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundPlane {
    /// Unit up-normal in camera coordinates.
    pub normal: Vector3<f64>,
    /// Offset: the camera's height above the plane when positive.
    pub d: f64,
}

impl GroundPlane {
    /// The road z = 0 plane in camera coordinates (official `get_denorm` from three ego points).
    pub fn from_extrinsics(extr: &Extrinsics) -> Self {
        let normal = extr.up_in_camera();
        // The plane passes through the road origin, at camera coordinates R⁻¹·(0 − C).
        let origin_cam = extr.rotation().transpose() * (-extr.camera_centre());
        Self {
            normal,
            d: -normal.dot(&origin_cam),
        }
    }

    /// The plane as the 4-vector `(a, b, c, d)`.
    pub fn denorm(&self) -> [f64; 4] {
        [self.normal.x, self.normal.y, self.normal.z, self.d]
    }

    /// Camera height above the plane (official `reference_height = |d| / |n|`).
    pub fn reference_height(&self) -> f64 {
        self.d.abs() / self.normal.norm()
    }

    /// Rotation camera → virtual frame: turns the downward normal onto +y (official
    /// `get_sensor2virtual`, Rodrigues). Parallel case (camera already level) → identity.
    pub fn sensor_to_virtual(&self) -> Matrix3<f64> {
        let down = -self.normal / self.normal.norm();
        rotation_onto(&down, &Vector3::y())
    }
}

/// The image row where the horizon crosses column `u`, or `None` if the horizon is vertical
/// there (camera looking straight down or rolled 90°).
pub fn horizon_row(intr: &Intrinsics, extr: &Extrinsics, u: f64) -> Option<f64> {
    let n = extr.up_in_camera();
    // Points on the horizon satisfy n · K⁻¹ (u, v, 1) = 0; solve for v.
    let k_inv = intr.k.try_inverse()?;
    let a = k_inv * Vector3::new(u, 0.0, 1.0);
    let b = k_inv * Vector3::new(0.0, 1.0, 0.0);
    let denom = n.dot(&b);
    if denom.abs() < 1e-12 {
        return None;
    }
    Some(-n.dot(&a) / denom)
}
