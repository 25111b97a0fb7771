//! Camera intrinsics: pinhole matrix, distortion and image size.

use nalgebra::{Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Lens distortion models named as ROS `camera_info` names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistortionModel {
    /// No distortion coefficients (rectified image).
    None,
    /// Brown–Conrady `k1 k2 p1 p2 k3` (ROS `plumb_bob`).
    PlumbBob,
    /// OpenCV rational polynomial, 8 coefficients (ROS `rational_polynomial`).
    RationalPolynomial,
    /// Fisheye `k1..k4` (ROS `equidistant`).
    Equidistant,
}

impl DistortionModel {
    /// Parses a ROS distortion model name.
    pub fn from_ros_name(name: &str) -> Option<Self> {
        match name.trim() {
            "" | "none" => Some(Self::None),
            "plumb_bob" => Some(Self::PlumbBob),
            "rational_polynomial" => Some(Self::RationalPolynomial),
            "equidistant" | "fisheye" => Some(Self::Equidistant),
            _ => None,
        }
    }

    /// The ROS name of the model.
    pub fn ros_name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::PlumbBob => "plumb_bob",
            Self::RationalPolynomial => "rational_polynomial",
            Self::Equidistant => "equidistant",
        }
    }

    /// Accepted coefficient counts for the model.
    pub fn accepted_counts(self) -> &'static [usize] {
        match self {
            Self::None => &[0],
            Self::PlumbBob => &[4, 5],
            Self::RationalPolynomial => &[8, 12, 14],
            Self::Equidistant => &[4],
        }
    }
}

/// Distortion model with its coefficients.
///
/// BEVHeight (like the official code, which ignores DAIR's `cam_D`) assumes rectified images;
/// the coefficients are carried so that a caller can rectify or warn.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Distortion {
    /// The model the coefficients belong to.
    pub model: DistortionModel,
    /// The coefficients, in ROS order.
    pub coefficients: Vec<f64>,
}

impl Distortion {
    /// No distortion.
    pub fn none() -> Self {
        Self {
            model: DistortionModel::None,
            coefficients: Vec::new(),
        }
    }

    /// True when every coefficient is zero (or there are none).
    pub fn is_zero(&self) -> bool {
        self.coefficients.iter().all(|c| *c == 0.0)
    }
}

/// Pinhole intrinsics of one camera at its native resolution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// 3×3 camera matrix `[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`.
    pub k: Matrix3<f64>,
    /// Lens distortion.
    pub distortion: Distortion,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
}

impl Intrinsics {
    /// Intrinsics from focal lengths and principal point, no skew, no distortion.
    pub fn pinhole(fx: f64, fy: f64, cx: f64, cy: f64, width: u32, height: u32) -> Self {
        let k = Matrix3::new(fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0);
        Self {
            k,
            distortion: Distortion::none(),
            width,
            height,
        }
    }

    /// Focal length along x in pixels.
    pub fn fx(&self) -> f64 {
        self.k[(0, 0)]
    }

    /// Focal length along y in pixels.
    pub fn fy(&self) -> f64 {
        self.k[(1, 1)]
    }

    /// Principal point x.
    pub fn cx(&self) -> f64 {
        self.k[(0, 2)]
    }

    /// Principal point y.
    pub fn cy(&self) -> f64 {
        self.k[(1, 2)]
    }

    /// Projects a point in the camera optical frame to a pixel; `None` at or behind the camera.
    pub fn project(&self, p_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
        if p_cam.z <= 0.0 {
            return None;
        }
        let q = self.k * p_cam;
        Some(Vector2::new(q.x / q.z, q.y / q.z))
    }

    /// The viewing ray of a pixel in the camera optical frame (z component 1).
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        let fx = self.fx();
        let fy = self.fy();
        let s = self.k[(0, 1)];
        let y = (v - self.cy()) / fy;
        let x = (u - self.cx() - s * y) / fx;
        Vector3::new(x, y, 1.0)
    }
}
