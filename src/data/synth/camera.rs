//! Roadside camera model and its random sampling.
//!
//! Frames (DESIGN.md §2): the road / virtual-LiDAR frame has x forward, y left, z up and the road at
//! z = 0; the camera optical frame has x right, y down, z forward. The extrinsic is stored the DAIR
//! way, virtual-LiDAR → camera: `p_cam = R·p_road + t`.

use nalgebra::{Matrix3, Point2, Rotation3, Vector3};
use rand::Rng;

use super::decimal::{EXTRINSIC_DP, LABEL_DP, round_dp};

/// Ranges the camera sampler draws from.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraRanges {
    /// Mounting height above the road in metres, `[min, max]`.
    pub height_m: [f64; 2],
    /// Downward pitch of the optical axis in degrees, `[min, max]`.
    pub pitch_deg: [f64; 2],
    /// Absolute roll about the optical axis in degrees (sampled in `[-max, max]`).
    pub roll_max_deg: f64,
    /// Absolute yaw of the optical axis from road +x in degrees (sampled in `[-max, max]`).
    pub yaw_max_deg: f64,
    /// Focal length as a multiple of the image width, `[min, max]`.
    pub focal_over_width: [f64; 2],
}

impl Default for CameraRanges {
    fn default() -> Self {
        Self {
            height_m: [4.0, 10.0],
            pitch_deg: [8.0, 25.0],
            roll_max_deg: 3.0,
            yaw_max_deg: 12.0,
            focal_over_width: [0.95, 1.35],
        }
    }
}

/// A pinhole camera with a road-frame pose, DAIR conventions.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthCamera {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Intrinsic matrix K.
    pub k: Matrix3<f64>,
    /// Rotation road (virtual LiDAR) → camera.
    pub r: Matrix3<f64>,
    /// Translation road → camera: `p_cam = r·p_road + t`.
    pub t: Vector3<f64>,
    /// Mounting height above the road (m), as sampled.
    pub height_m: f64,
    /// Downward pitch (rad), as sampled.
    pub pitch: f64,
    /// Roll about the optical axis (rad), as sampled.
    pub roll: f64,
    /// Yaw of the optical axis from road +x (rad, CCW), as sampled.
    pub yaw: f64,
}

impl SynthCamera {
    /// Builds a camera at road position `(0, 0, height_m)` looking along `yaw`, pitched down by
    /// `pitch` and rolled by `roll` (all radians), with intrinsics `k`.
    pub fn from_pose(
        width: u32,
        height: u32,
        k: Matrix3<f64>,
        height_m: f64,
        pitch: f64,
        roll: f64,
        yaw: f64,
    ) -> Self {
        // Columns: camera x, y, z axes expressed in the road frame, for a level camera along +x.
        let base = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
        let yaw_r = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
        // Pitch down: rotate about camera x so the optical axis gains a −z (down) component.
        let pitch_r = Rotation3::from_axis_angle(&Vector3::x_axis(), -pitch);
        let roll_r = Rotation3::from_axis_angle(&Vector3::z_axis(), roll);
        let cam_to_road = yaw_r.matrix() * base * pitch_r.matrix() * roll_r.matrix();
        let r = cam_to_road.transpose();
        let centre = Vector3::new(0.0, 0.0, height_m);
        let t = -(r * centre);
        Self {
            width,
            height,
            k,
            r,
            t,
            height_m,
            pitch,
            roll,
            yaw,
        }
    }

    /// Samples a camera for a `width`×`height` image from `ranges`.
    pub fn sample<R: Rng>(rng: &mut R, width: u32, height: u32, ranges: &CameraRanges) -> Self {
        let w = f64::from(width);
        let h = f64::from(height);
        let f = w * uniform(rng, ranges.focal_over_width);
        let fy = f * rng.random_range(0.99..1.01);
        let cx = w * (0.5 + rng.random_range(-0.01..0.01));
        let cy = h * (0.5 + rng.random_range(-0.01..0.01));
        let k = Matrix3::new(f, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0);
        let height_m = uniform(rng, ranges.height_m);
        let pitch = uniform(rng, ranges.pitch_deg).to_radians();
        let roll = symmetric(rng, ranges.roll_max_deg).to_radians();
        let yaw = symmetric(rng, ranges.yaw_max_deg).to_radians();
        Self::from_pose(width, height, k, height_m, pitch, roll, yaw).quantised()
    }

    /// The camera with K rounded to `LABEL_DP` and R, t to `EXTRINSIC_DP` decimals, so that the
    /// calibration files describe it exactly (see [`super::decimal`]).
    pub fn quantised(mut self) -> Self {
        self.k = self.k.map(|x| round_dp(x, LABEL_DP));
        self.r = self.r.map(|x| round_dp(x, EXTRINSIC_DP));
        self.t = self.t.map(|x| round_dp(x, EXTRINSIC_DP));
        self
    }

    /// The camera centre in the road frame.
    pub fn centre(&self) -> Vector3<f64> {
        -(self.r.transpose() * self.t)
    }

    /// Road-frame point → camera frame.
    pub fn to_cam(&self, p_road: &Vector3<f64>) -> Vector3<f64> {
        self.r * p_road + self.t
    }

    /// Camera-frame point → pixel coordinates (continuous; pixel `i` spans `[i, i+1)`).
    /// `None` when the point is not in front of the camera.
    pub fn project_cam(&self, p_cam: &Vector3<f64>) -> Option<Point2<f64>> {
        if p_cam.z <= 1e-9 {
            return None;
        }
        let q = self.k * p_cam;
        Some(Point2::new(q.x / q.z, q.y / q.z))
    }

    /// Road-frame point → pixel coordinates, `None` behind the camera.
    pub fn project(&self, p_road: &Vector3<f64>) -> Option<Point2<f64>> {
        self.project_cam(&self.to_cam(p_road))
    }

    /// The camera-frame ray direction through pixel position `(u, v)`, scaled so its z is 1.
    pub fn ray_cam(&self, u: f64, v: f64) -> Vector3<f64> {
        let (fx, fy, cx, cy) = (
            self.k[(0, 0)],
            self.k[(1, 1)],
            self.k[(0, 2)],
            self.k[(1, 2)],
        );
        Vector3::new((u - cx) / fx, (v - cy) / fy, 1.0)
    }

    /// Intersects the ray through `(u, v)` with the road plane z = `z`; returns the road-frame point
    /// and its camera depth, or `None` for rays at or above the horizon of that plane.
    pub fn lift_to_plane(&self, u: f64, v: f64, z: f64) -> Option<(Vector3<f64>, f64)> {
        let d = self.r.transpose() * self.ray_cam(u, v);
        let c = self.centre();
        if d.z >= -1e-12 {
            return None;
        }
        let s = (z - c.z) / d.z;
        (s > 0.0).then(|| (c + d * s, s))
    }
}

fn uniform<R: Rng>(rng: &mut R, range: [f64; 2]) -> f64 {
    if range[1] > range[0] {
        rng.random_range(range[0]..range[1])
    } else {
        range[0]
    }
}

fn symmetric<R: Rng>(rng: &mut R, max: f64) -> f64 {
    if max > 0.0 {
        rng.random_range(-max..max)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::rngs::StdRng;

    #[test]
    fn pose_matches_sampled_angles() {
        let mut rng = StdRng::seed_from_u64(7);
        let ranges = CameraRanges::default();
        for _ in 0..50 {
            let cam = SynthCamera::sample(&mut rng, 960, 540, &ranges);
            let c = cam.centre();
            assert!((c.z - cam.height_m).abs() < 1e-9 && c.x.abs() < 1e-9 && c.y.abs() < 1e-9);
            // The optical axis in the road frame points down by the pitch angle.
            let axis = cam.r.transpose() * Vector3::z();
            assert!(
                (axis.z + cam.pitch.sin()).abs() < 1e-9,
                "{axis:?} vs {}",
                cam.pitch
            );
            assert!((axis.y.atan2(axis.x) - cam.yaw).abs() < 1e-9);
            assert!((8.0..=25.0).contains(&cam.pitch.to_degrees()));
            assert!(cam.roll.to_degrees().abs() <= 3.0);
            // The camera x axis (right) tilts by the roll: road z = −sin(roll)·cos(pitch).
            let right = cam.r.transpose() * Vector3::x();
            let want = -cam.roll.sin() * cam.pitch.cos();
            assert!((right.z - want).abs() < 1e-9, "{right:?} {}", cam.roll);
            // Lifting a pixel to the road and projecting it back is the identity.
            let (p, depth) = cam
                .lift_to_plane(400.5, 500.25, 0.0)
                .expect("below horizon");
            assert!(p.z.abs() < 1e-9);
            let q = cam.project(&p).unwrap();
            assert!((q.x - 400.5).abs() < 1e-6 && (q.y - 500.25).abs() < 1e-6);
            assert!((cam.to_cam(&p).z - depth).abs() < 1e-9);
        }
    }

    #[test]
    fn rays_above_horizon_have_no_road_point() {
        let k = Matrix3::new(1000.0, 0.0, 480.0, 0.0, 1000.0, 270.0, 0.0, 0.0, 1.0);
        let cam = SynthCamera::from_pose(960, 540, k, 6.0, 10f64.to_radians(), 0.0, 0.0);
        // Horizon row: v = cy − f·tan(pitch).
        let horizon = 270.0 - 1000.0 * 10f64.to_radians().tan();
        assert!(cam.lift_to_plane(480.0, horizon - 1.0, 0.0).is_none());
        assert!(cam.lift_to_plane(480.0, horizon + 1.0, 0.0).is_some());
    }
}
