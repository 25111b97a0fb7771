//! Extrinsic perturbation with the matching image warp (robustness protocol, augmentation),
//! and the official training-time intrinsic/extrinsic augmentation (spec §4.6).
//!
//! A perturbation rotates the camera about its own optical axes: roll about z (optical
//! axis), pitch about x (positive looks further down), yaw about y. The image is re-rendered
//! for the rotated camera with the homography `K·R·K⁻¹`, so image and calibration stay
//! consistent: the perturbed camera sees road point P at `K·R·p_cam(P)`.

use image::{Rgb, RgbImage};
use nalgebra::{Matrix3, Vector3};

use crate::calib::{Extrinsics, Intrinsics};

/// Roll about the optical axis (official `Rz_cam`), radians.
pub fn rz_cam(roll: f64) -> Matrix3<f64> {
    let (s, c) = roll.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// Pitch about the optical x axis (official `Rx_cam`), radians.
pub fn rx_cam(pitch: f64) -> Matrix3<f64> {
    let (s, c) = pitch.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

/// Yaw about the optical y axis, radians.
pub fn ry_cam(yaw: f64) -> Matrix3<f64> {
    let (s, c) = yaw.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

/// A camera rotation offset in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Perturbation {
    /// Roll about the optical axis, degrees.
    pub roll_deg: f64,
    /// Pitch about the optical x axis, degrees (positive looks down).
    pub pitch_deg: f64,
    /// Yaw about the optical y axis, degrees.
    pub yaw_deg: f64,
}

impl Perturbation {
    /// The rotation taking old camera coordinates to perturbed camera coordinates
    /// (`ego2sensor' = R · ego2sensor`, roll applied first as in the official code).
    pub fn rotation(&self) -> Matrix3<f64> {
        ry_cam(self.yaw_deg.to_radians())
            * rx_cam(self.pitch_deg.to_radians())
            * rz_cam(self.roll_deg.to_radians())
    }

    /// The perturbed extrinsics: same camera centre, rotated optical axes.
    pub fn apply(&self, extr: &Extrinsics) -> Extrinsics {
        let r = extr.rotation() * self.rotation().transpose();
        Extrinsics::from_rotation_translation(&r, &extr.camera_centre())
    }

    /// The pixel homography old image → perturbed image, `K·R·K⁻¹`.
    pub fn homography(&self, intr: &Intrinsics) -> Matrix3<f64> {
        let k_inv = intr.k.try_inverse().unwrap_or_else(Matrix3::identity);
        intr.k * self.rotation() * k_inv
    }
}

/// Bilinear sample of `img` at continuous pixel coordinates (integer = pixel centre); black
/// outside the image.
pub fn sample_bilinear(img: &RgbImage, x: f64, y: f64) -> Rgb<u8> {
    let (w, h) = (img.width() as i64, img.height() as i64);
    if !(x.is_finite() && y.is_finite()) || x < -1.0 || y < -1.0 || x > w as f64 || y > h as f64 {
        return Rgb([0, 0, 0]);
    }
    let (x0, y0) = (x.floor() as i64, y.floor() as i64);
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let mut acc = [0f64; 3];
    for (dy, wy) in [(0, 1.0 - fy), (1, fy)] {
        for (dx, wx) in [(0, 1.0 - fx), (1, fx)] {
            let (px, py) = (x0 + dx, y0 + dy);
            if px < 0 || py < 0 || px >= w || py >= h {
                continue;
            }
            let p = img.get_pixel(px as u32, py as u32);
            for c in 0..3 {
                acc[c] += wx * wy * p[c] as f64;
            }
        }
    }
    Rgb(acc.map(|v| v.round().clamp(0.0, 255.0) as u8))
}

/// Warps an image by a pixel homography `H` (old → new): each output pixel samples the input
/// at `H⁻¹·x`, bilinear, black fill.
pub fn warp_homography(img: &RgbImage, h: &Matrix3<f64>) -> RgbImage {
    let h_inv = h.try_inverse().unwrap_or_else(Matrix3::identity);
    let mut out = RgbImage::new(img.width(), img.height());
    for (x, y, pixel) in out.enumerate_pixels_mut() {
        let src = h_inv * Vector3::new(x as f64, y as f64, 1.0);
        *pixel = sample_bilinear(img, src.x / src.z, src.y / src.z);
    }
    out
}

/// Re-images a scene for a rotated camera: returns the warped image and perturbed extrinsics.
pub fn perturb_view(
    img: &RgbImage,
    intr: &Intrinsics,
    extr: &Extrinsics,
    p: &Perturbation,
) -> (RgbImage, Extrinsics) {
    (warp_homography(img, &p.homography(intr)), p.apply(extr))
}

/// The official training augmentation's draws (spec §4.6): focal ratio, roll and pitch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OfficialAugmentation {
    /// Focal-length ratio (`N(1, 0.2)` in training).
    pub ratio: f64,
    /// Roll, degrees (`N(0, 2)`).
    pub roll_deg: f64,
    /// Pitch, degrees (`N(0, 0.67)`).
    pub pitch_deg: f64,
}

/// `K` with its upper-left 2×2 block (the focal lengths and skew) scaled by `ratio`.
fn scaled_focal(intr: &Intrinsics, ratio: f64) -> Matrix3<f64> {
    let mut k = intr.k;
    for r in 0..2 {
        for c in 0..2 {
            k[(r, c)] *= ratio;
        }
    }
    k
}

/// Where each pixel of [`official_augmentation`]'s image comes from in the original image
/// (integer coordinates are pixel centres): the scale about the principal point, the roll about
/// its integer position and the integer pitch shift. Shared by the image and anything that must
/// follow it pixel for pixel (a height map).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AugmentationWarp {
    centre_x: f64,
    centre_y: f64,
    shift_y: f64,
    sin: f64,
    cos: f64,
    offset_x: f64,
    offset_y: f64,
    ratio: f64,
}

impl AugmentationWarp {
    /// The warp of `aug` for a camera of intrinsics `intr` (before the augmentation).
    pub fn new(intr: &Intrinsics, aug: &OfficialAugmentation) -> Self {
        let (roll, pitch) = (aug.roll_deg.to_radians(), aug.pitch_deg.to_radians());
        let k = scaled_focal(intr, aug.ratio);
        let (cx, cy) = (intr.cx(), intr.cy());
        let m = k * rx_cam(pitch) * k.try_inverse().unwrap_or_else(Matrix3::identity);
        let q = m * Vector3::new(cx, cy, 1.0);
        // Step 2: scale about the integer principal point (paste or crop at int offsets).
        let offset = |c: f64| {
            let o = (c * (1.0 - aug.ratio).abs()).trunc();
            if aug.ratio <= 1.0 { o } else { -o }
        };
        let (sin, cos) = roll.sin_cos();
        Self {
            centre_x: cx.trunc(),
            centre_y: cy.trunc(),
            shift_y: (q.y / q.z - cy).trunc(),
            sin,
            cos,
            offset_x: offset(cx),
            offset_y: offset(cy),
            ratio: aug.ratio,
        }
    }

    /// The original-image position of augmented pixel `(x, y)`. Step 3 is PIL
    /// `rotate(−roll, center, translate=(0, shift))`, which maps output → input by
    /// in = Rot(roll)·(out − centre − translate) + centre, Rot = [[cos, sin], [−sin, cos]].
    pub fn source(&self, x: f64, y: f64) -> (f64, f64) {
        let (dx, dy) = (x - self.centre_x, y - self.centre_y - self.shift_y);
        let x1 = self.cos * dx + self.sin * dy + self.centre_x;
        let y1 = -self.sin * dx + self.cos * dy + self.centre_y;
        (
            (x1 - self.offset_x) / self.ratio,
            (y1 - self.offset_y) / self.ratio,
        )
    }
}

/// The official `sample_intrin_extrin_augmentation` + `img_intrin_extrin_transform`
/// approximation: focal lengths scaled by `ratio` about the principal point, the image
/// rotated by the roll about the integer principal point and shifted vertically by the
/// integer pitch shift — not a full homography. Resampling is one bilinear pass (the official
/// chain is PIL antialias resize then bicubic rotate). Returns image, intrinsics, extrinsics.
pub fn official_augmentation(
    img: &RgbImage,
    intr: &Intrinsics,
    extr: &Extrinsics,
    aug: &OfficialAugmentation,
) -> (RgbImage, Intrinsics, Extrinsics) {
    let (roll, pitch) = (aug.roll_deg.to_radians(), aug.pitch_deg.to_radians());
    let k = scaled_focal(intr, aug.ratio);
    let new_intr = Intrinsics { k, ..intr.clone() };
    let r_delta = rx_cam(pitch) * rz_cam(roll);
    let new_extr = Extrinsics::from_rotation_translation(
        &(extr.rotation() * r_delta.transpose()),
        &extr.camera_centre(),
    );
    let warp = AugmentationWarp::new(intr, aug);
    let mut out = RgbImage::new(img.width(), img.height());
    for (x, y, pixel) in out.enumerate_pixels_mut() {
        let (xs, ys) = warp.source(f64::from(x), f64::from(y));
        *pixel = sample_bilinear(img, xs, ys);
    }
    (out, new_intr, new_extr)
}
