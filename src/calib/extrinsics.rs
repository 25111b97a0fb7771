//! Camera extrinsics: the rigid transform between the camera optical frame and the road frame.
//!
//! Frames: the camera optical frame is x right, y down, z forward. The road (ego) frame is
//! x forward, y left, z up with z = 0 the reference plane (for DAIR-V2X-I the virtual-LiDAR
//! plane). A camera pose `(x, y, z, roll, pitch, yaw)` places the camera *body* frame
//! (REP-103: x forward, y left, z up) in the road frame with `R = Rz(yaw)·Ry(pitch)·Rx(roll)`;
//! positive pitch looks down. The optical frame is fixed to the body frame.

use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Tolerance on `max |RᵀR − I|` for a matrix to count as a rotation.
pub const ORTHONORMAL_TOLERANCE: f64 = 1e-4;

/// Rotation from the optical frame to the body frame: columns are the optical axes in body
/// coordinates (x_opt = −y_body, y_opt = −z_body, z_opt = x_body).
pub fn optical_to_body() -> Matrix3<f64> {
    Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0)
}

/// A camera pose in the road frame as position plus roll/pitch/yaw in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraPose {
    /// Camera position x (forward) in metres.
    pub x: f64,
    /// Camera position y (left) in metres.
    pub y: f64,
    /// Camera height above the reference plane in metres.
    pub z: f64,
    /// Roll about the body x axis, degrees.
    pub roll_deg: f64,
    /// Pitch about the body y axis, degrees; positive looks down.
    pub pitch_deg: f64,
    /// Yaw about the road z axis, degrees.
    pub yaw_deg: f64,
}

/// Camera extrinsics: where the camera sits in the road frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Extrinsics {
    /// Transform taking camera optical coordinates to road coordinates (`sensor2ego`).
    pub camera_to_road: Isometry3<f64>,
}

impl Extrinsics {
    /// Extrinsics from a camera-to-road rotation (must already be orthonormal) and translation.
    pub fn from_rotation_translation(rotation: &Matrix3<f64>, translation: &Vector3<f64>) -> Self {
        let rotation = Rotation3::from_matrix_unchecked(*rotation);
        let camera_to_road = Isometry3::from_parts(
            Translation3::from(*translation),
            UnitQuaternion::from_rotation_matrix(&rotation),
        );
        Self { camera_to_road }
    }

    /// Extrinsics from a pose (position and roll/pitch/yaw in degrees).
    pub fn from_pose(pose: &CameraPose) -> Self {
        let body = Rotation3::from_euler_angles(
            pose.roll_deg.to_radians(),
            pose.pitch_deg.to_radians(),
            pose.yaw_deg.to_radians(),
        );
        let rotation = body.matrix() * optical_to_body();
        Self::from_rotation_translation(&rotation, &Vector3::new(pose.x, pose.y, pose.z))
    }

    /// The pose (position and roll/pitch/yaw in degrees) of these extrinsics.
    pub fn pose(&self) -> CameraPose {
        let body = self.rotation() * optical_to_body().transpose();
        let (roll, pitch, yaw) = Rotation3::from_matrix_unchecked(body).euler_angles();
        let t = self.camera_to_road.translation.vector;
        CameraPose {
            x: t.x,
            y: t.y,
            z: t.z,
            roll_deg: roll.to_degrees(),
            pitch_deg: pitch.to_degrees(),
            yaw_deg: yaw.to_degrees(),
        }
    }

    /// Camera-to-road rotation matrix (columns: optical axes in road coordinates).
    pub fn rotation(&self) -> Matrix3<f64> {
        *self.camera_to_road.rotation.to_rotation_matrix().matrix()
    }

    /// Camera centre in road coordinates.
    pub fn camera_centre(&self) -> Vector3<f64> {
        self.camera_to_road.translation.vector
    }

    /// Camera height above the reference plane z = 0, in metres.
    pub fn camera_height(&self) -> f64 {
        self.camera_centre().z
    }

    /// The 4×4 homogeneous camera-to-road matrix (`sensor2ego`).
    pub fn camera_to_road_matrix(&self) -> Matrix4<f64> {
        self.camera_to_road.to_homogeneous()
    }

    /// The road +z (up) axis in camera optical coordinates.
    pub fn up_in_camera(&self) -> Vector3<f64> {
        self.rotation().transpose() * Vector3::z()
    }

    /// Pitch of the optical axis below the horizontal plane, degrees (positive = down).
    pub fn optical_axis_pitch_deg(&self) -> f64 {
        let forward = self.rotation().column(2).into_owned();
        (-forward.z).clamp(-1.0, 1.0).asin().to_degrees()
    }
}
