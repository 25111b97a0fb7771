//! DAIR-V2X-I label records and how they are computed from the render.
//!
//! - 2D box: bounds of the object's visible pixels in the id buffer (pixel `x` spans `[x, x+1)`, so
//!   `xmax = last column + 1`), inside the image by construction.
//! - Truncation: the fraction of the projected 3D box (convex hull of its 8 corners) outside the
//!   image: 0 → state 0, up to 50 % → 1, more → 2.
//! - Occlusion: visible pixels / pixels of the object's unoccluded render inside the image:
//!   > 80 % → 0, 30–80 % → 1, less → 2.
//! - `alpha`: KITTI observation angle, `rotation_y − atan2(x, z)` of the bottom centre in the
//!   camera frame, with `rotation_y` from the camera-frame heading (`atan2(−dz, dx)`).

use nalgebra::{Point2, Vector3};
use serde::{Deserialize, Serialize};

use super::camera::SynthCamera;
use super::decimal::{LABEL_DP, round_dp};
use super::layout::wrap;
use super::polygon::{area, clip_to_rect, convex_hull};
use super::raster::{Buffers, coverage};
use super::scene::SynthObject;

/// `2d_box` of a DAIR label (pixels).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DairBox2d {
    /// Left edge.
    pub xmin: f64,
    /// Top edge.
    pub ymin: f64,
    /// Right edge.
    pub xmax: f64,
    /// Bottom edge.
    pub ymax: f64,
}

/// `3d_dimensions` of a DAIR label (metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DairDimensions {
    /// Height.
    pub h: f64,
    /// Width.
    pub w: f64,
    /// Length.
    pub l: f64,
}

/// `3d_location` of a DAIR label: box centre in virtual-LiDAR coordinates (metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DairLocation {
    /// Forward.
    pub x: f64,
    /// Left.
    pub y: f64,
    /// Up.
    pub z: f64,
}

/// One object of `label/camera/{id}.json` (field names and order as DAIR-V2X-I writes them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DairLabel {
    /// Class name (`Car`, `Van`, `Truck`, `Bus`, `Pedestrian`, `Cyclist`).
    #[serde(rename = "type")]
    pub kind: String,
    /// 0 visible, 1 partly occluded, 2 mostly occluded.
    pub occluded_state: u8,
    /// 0 inside the image, 1 up to half outside, 2 more.
    pub truncated_state: u8,
    /// KITTI observation angle (rad).
    pub alpha: f64,
    /// 2D box of the visible pixels.
    #[serde(rename = "2d_box")]
    pub box_2d: DairBox2d,
    /// Box size.
    #[serde(rename = "3d_dimensions")]
    pub dimensions: DairDimensions,
    /// Box centre.
    #[serde(rename = "3d_location")]
    pub location: DairLocation,
    /// Yaw about virtual-LiDAR +z (rad, 0 = length along +x, CCW).
    pub rotation: f64,
}

/// What the render says about one object.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectStats {
    /// Pixels showing the object in the final z-buffer.
    pub visible_px: usize,
    /// Pixels of the object rendered alone, inside the image.
    pub solo_px: usize,
    /// Visible bounds `[xmin, ymin, xmax, ymax]` with exclusive max, `None` when not visible.
    pub bounds: Option<[u32; 4]>,
    /// `visible_px / solo_px` (0 when `solo_px` is 0).
    pub visible_fraction: f64,
    /// Fraction of the projected 3D box area outside the image.
    pub truncated_fraction: f64,
}

/// A label with the object it describes and the numbers it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthLabel {
    /// Index into the scene's objects.
    pub object: usize,
    /// The DAIR record.
    pub label: DairLabel,
    /// The render statistics behind it.
    pub stats: ObjectStats,
}

/// Truncation state from the outside fraction of the projected box.
pub fn truncation_state(outside: f64) -> u8 {
    if outside <= 1e-9 {
        0
    } else if outside <= 0.5 {
        1
    } else {
        2
    }
}

/// Occlusion state from the visible fraction.
pub fn occlusion_state(visible: f64) -> u8 {
    if visible > 0.8 {
        0
    } else if visible >= 0.3 {
        1
    } else {
        2
    }
}

/// Image-plane convex hull of the object's 8 box corners.
pub fn projected_hull(cam: &SynthCamera, obj: &SynthObject) -> Vec<Point2<f64>> {
    let pts: Vec<Point2<f64>> = obj
        .corners()
        .iter()
        .filter_map(|p| cam.project(p))
        .collect();
    convex_hull(&pts)
}

/// Fraction of the projected box outside `[0, W] × [0, H]`.
pub fn truncated_fraction(cam: &SynthCamera, obj: &SynthObject) -> f64 {
    let hull = projected_hull(cam, obj);
    let full = area(&hull);
    if full <= 0.0 {
        return 1.0;
    }
    let inside = area(&clip_to_rect(
        &hull,
        f64::from(cam.width),
        f64::from(cam.height),
    ));
    (1.0 - inside / full).clamp(0.0, 1.0)
}

/// KITTI `alpha` of an object: camera-frame heading angle minus the viewing-ray angle.
pub fn kitti_alpha(cam: &SynthCamera, obj: &SynthObject) -> f64 {
    let heading = cam.r * Vector3::new(obj.yaw.cos(), obj.yaw.sin(), 0.0);
    let rotation_y = (-heading.z).atan2(heading.x);
    let bottom = cam.to_cam(&Vector3::new(obj.centre.x, obj.centre.y, 0.0));
    wrap(rotation_y - bottom.x.atan2(bottom.z))
}

/// Render statistics of every object.
pub fn object_stats(cam: &SynthCamera, buf: &Buffers, objects: &[SynthObject]) -> Vec<ObjectStats> {
    let n = objects.len();
    let mut visible = vec![0usize; n];
    let mut bounds: Vec<Option<[u32; 4]>> = vec![None; n];
    for (i, &id) in buf.ids.iter().enumerate() {
        if id == 0 || id as usize > n {
            continue;
        }
        let k = id as usize - 1;
        visible[k] += 1;
        let (x, y) = ((i % buf.width) as u32, (i / buf.width) as u32);
        let b = bounds[k].get_or_insert([x, y, x + 1, y + 1]);
        *b = [b[0].min(x), b[1].min(y), b[2].max(x + 1), b[3].max(y + 1)];
    }
    objects
        .iter()
        .enumerate()
        .map(|(k, o)| {
            let solo = coverage(cam, &o.triangles()).len();
            ObjectStats {
                visible_px: visible[k],
                solo_px: solo,
                bounds: bounds[k],
                visible_fraction: if solo > 0 {
                    visible[k] as f64 / solo as f64
                } else {
                    0.0
                },
                truncated_fraction: truncated_fraction(cam, o),
            }
        })
        .collect()
}

/// Labels for every object with at least `min_visible_px` visible pixels.
pub fn make_labels(
    cam: &SynthCamera,
    objects: &[SynthObject],
    stats: &[ObjectStats],
    min_visible_px: usize,
) -> Vec<SynthLabel> {
    objects
        .iter()
        .zip(stats)
        .enumerate()
        .filter(|(_, (_, s))| s.visible_px >= min_visible_px.max(1))
        .filter_map(|(k, (o, s))| {
            let b = s.bounds?;
            let label = DairLabel {
                kind: o.class.name().to_string(),
                occluded_state: occlusion_state(s.visible_fraction),
                truncated_state: truncation_state(s.truncated_fraction),
                alpha: round_dp(kitti_alpha(cam, o), LABEL_DP),
                box_2d: DairBox2d {
                    xmin: f64::from(b[0]),
                    ymin: f64::from(b[1]),
                    xmax: f64::from(b[2]),
                    ymax: f64::from(b[3]),
                },
                dimensions: DairDimensions {
                    h: o.dims.h,
                    w: o.dims.w,
                    l: o.dims.l,
                },
                location: DairLocation {
                    x: o.centre.x,
                    y: o.centre.y,
                    z: o.centre.z,
                },
                rotation: o.yaw,
            };
            Some(SynthLabel {
                object: k,
                label,
                stats: s.clone(),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synth::shapes::{Dims, SynthClass};
    use nalgebra::Matrix3;

    fn obj_at(x: f64, y: f64, yaw: f64) -> SynthObject {
        SynthObject {
            class: SynthClass::Car,
            dims: Dims {
                l: 4.0,
                w: 2.0,
                h: 1.5,
            },
            centre: Vector3::new(x, y, 0.75),
            yaw,
            parts: Vec::new(),
        }
    }

    #[test]
    fn states_follow_thresholds() {
        assert_eq!(truncation_state(0.0), 0);
        assert_eq!(truncation_state(0.2), 1);
        assert_eq!(truncation_state(0.5), 1);
        assert_eq!(truncation_state(0.51), 2);
        assert_eq!(occlusion_state(0.81), 0);
        assert_eq!(occlusion_state(0.8), 1);
        assert_eq!(occlusion_state(0.3), 1);
        assert_eq!(occlusion_state(0.29), 2);
    }

    #[test]
    fn alpha_matches_kitti_for_a_level_camera() {
        // Level camera looking along +x: KITTI rotation_y = −π/2 − yaw, alpha = ry − atan2(x_c, z_c).
        let k = Matrix3::new(1000.0, 0.0, 960.0, 0.0, 1000.0, 540.0, 0.0, 0.0, 1.0);
        let cam = SynthCamera::from_pose(1920, 1080, k, 0.0, 0.0, 0.0, 0.0);
        for (x, y, yaw) in [
            (20.0, 0.0, 0.0),
            (20.0, -5.0, 0.3),
            (30.0, 8.0, -2.0),
            (15.0, 3.0, 3.0),
        ] {
            let o = obj_at(x, y, yaw);
            let ry = wrap(-std::f64::consts::FRAC_PI_2 - yaw);
            let want = wrap(ry - (-y).atan2(x));
            assert!((wrap(kitti_alpha(&cam, &o) - want)).abs() < 1e-9);
        }
        // Straight ahead, driving away (yaw 0): alpha = −π/2 as in KITTI.
        assert!(
            (kitti_alpha(&cam, &obj_at(20.0, 0.0, 0.0)) + std::f64::consts::FRAC_PI_2).abs() < 1e-9
        );
    }

    #[test]
    fn truncation_grows_as_the_box_leaves_the_image() {
        let k = Matrix3::new(1000.0, 0.0, 960.0, 0.0, 1000.0, 540.0, 0.0, 0.0, 1.0);
        let cam = SynthCamera::from_pose(1920, 1080, k, 0.0, 0.0, 0.0, 0.0);
        assert_eq!(truncated_fraction(&cam, &obj_at(20.0, 0.0, 0.0)), 0.0);
        // Image half-width at 20 m is 19.2 m: a car centred there is about half outside.
        let half = truncated_fraction(&cam, &obj_at(20.0, -19.2, 0.0));
        assert!((0.3..0.7).contains(&half), "{half}");
        assert!(truncated_fraction(&cam, &obj_at(20.0, -21.0, 0.0)) > 0.5);
    }
}
