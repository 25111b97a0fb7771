//! Test-time augmentation on the head maps: bringing a mirrored view's maps back to the real
//! view, and averaging several views (or several networks) before one decode.
//!
//! The views come from [`crate::detector::TestView`]; the mirror geometry is
//! [`crate::geometry::mirror`].

use super::decode::TaskMaps;

/// Logistic sigmoid in f32.
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

impl TaskMaps {
    /// The maps of the view mirrored about `y = 0` (a flipped image with the mirrored
    /// calibration, see [`crate::geometry::mirror`]) brought back to the real view: rows
    /// reversed, the y offset `reg₁ → 1 − reg₁` (a centre at row `r + reg₁` mirrors to
    /// `H − r − reg₁`), `sin yaw → −sin yaw` and `vy → −vy`.
    ///
    /// Exact for a head grid symmetric about `y = 0`, i.e. `pc_range[1] = −H·osf·vy / 2`
    /// ([`crate::model::config::DecodeConfig::is_symmetric_in_y`]).
    pub fn unmirrored(&self) -> TaskMaps {
        let hw = self.height * self.width;
        let flip = |map: &[f32], channels: usize, negate: &[usize], one_minus: &[usize]| {
            let mut out = vec![0.0; channels * hw];
            for c in 0..channels {
                for row in 0..self.height {
                    let src = c * hw + (self.height - 1 - row) * self.width;
                    let dst = c * hw + row * self.width;
                    for col in 0..self.width {
                        let v = map[src + col];
                        out[dst + col] = if negate.contains(&c) {
                            -v
                        } else if one_minus.contains(&c) {
                            1.0 - v
                        } else {
                            v
                        };
                    }
                }
            }
            out
        };
        TaskMaps {
            height: self.height,
            width: self.width,
            num_classes: self.num_classes,
            heatmap: flip(&self.heatmap, self.num_classes, &[], &[]),
            reg: flip(&self.reg, 2, &[], &[1]),
            z: flip(&self.z, 1, &[], &[]),
            dim: flip(&self.dim, 3, &[], &[]),
            rot: flip(&self.rot, 2, &[0], &[]),
            vel: flip(&self.vel, 2, &[1], &[]),
        }
    }
}

/// The mean of several views' maps of one task (test-time augmentation): heatmaps averaged
/// as probabilities (σ, mean, back to a logit), the regression maps as values, and the
/// heading as an axis: the mean of the doubled angles, pointed the way the first view points.
/// A box is the same box turned by π, and a network often leaves front and back undecided
/// (the views then disagree by π, and a mean of `(sin, cos)` would be a short vector at a
/// random angle).
///
/// # Panics
/// If `views` is empty or the views differ in shape.
pub fn average_views(views: &[&TaskMaps]) -> TaskMaps {
    let first = views.first().expect("at least one view");
    assert!(
        views.iter().all(|v| (v.height, v.width, v.num_classes)
            == (first.height, first.width, first.num_classes)),
        "views of one task share a shape"
    );
    let n = views.len() as f32;
    let mean = |pick: fn(&TaskMaps) -> &[f32]| -> Vec<f32> {
        let mut out = vec![0.0; pick(first).len()];
        for v in views {
            for (o, x) in out.iter_mut().zip(pick(v)) {
                *o += x / n;
            }
        }
        out
    };
    let mut heatmap = vec![0.0; first.heatmap.len()];
    for v in views {
        for (o, &x) in heatmap.iter_mut().zip(&v.heatmap) {
            *o += sigmoid(x) / n;
        }
    }
    for p in &mut heatmap {
        let q = p.clamp(1e-7, 1.0 - 1e-7);
        *p = (q / (1.0 - q)).ln();
    }
    TaskMaps {
        height: first.height,
        width: first.width,
        num_classes: first.num_classes,
        heatmap,
        reg: mean(|m| &m.reg),
        z: mean(|m| &m.z),
        dim: mean(|m| &m.dim),
        rot: mean_heading(views),
        vel: mean(|m| &m.vel),
    }
}

/// The `(sin, cos)` maps of the views' mean heading axis per cell, in the first view's
/// direction (see [`average_views`]).
fn mean_heading(views: &[&TaskMaps]) -> Vec<f32> {
    let hw = views[0].height * views[0].width;
    let mut rot = vec![0.0; 2 * hw];
    for cell in 0..hw {
        let (mut s2, mut c2) = (0.0f32, 0.0f32);
        for v in views {
            let yaw = v.rot[cell].atan2(v.rot[hw + cell]);
            s2 += (2.0 * yaw).sin();
            c2 += (2.0 * yaw).cos();
        }
        let mut yaw = 0.5 * s2.atan2(c2);
        let reference = views[0].rot[cell].atan2(views[0].rot[hw + cell]);
        if (yaw - reference).cos() < 0.0 {
            yaw += std::f32::consts::PI;
        }
        rot[cell] = yaw.sin();
        rot[hw + cell] = yaw.cos();
    }
    rot
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::config::DecodeConfig;
    use crate::model::decode::decode_task;
    use crate::model::decode::test_maps::{H, W, decode_config, maps, set};

    /// A head grid of 16 × 0.8 m rows centred on y = 0.
    fn symmetric_cfg() -> DecodeConfig {
        decode_config(-(H as f32) * 0.8 / 2.0)
    }

    #[test]
    fn a_box_of_the_mirrored_view_comes_back_with_y_and_yaw_negated() {
        let c = symmetric_cfg();
        let mut off_centre = c.clone();
        off_centre.pc_range[1] = -5.0;
        assert!(c.is_symmetric_in_y(H) && !off_centre.is_symmetric_in_y(H));
        let mut m = maps(1);
        set(&mut m.heatmap, 0, 3, 7, 2.0);
        set(&mut m.reg, 0, 3, 7, 0.3);
        set(&mut m.reg, 1, 3, 7, 0.8);
        set(&mut m.z, 0, 3, 7, 1.1);
        set(&mut m.rot, 0, 3, 7, 0.6);
        set(&mut m.rot, 1, 3, 7, 0.8);
        set(&mut m.vel, 1, 3, 7, 0.4);
        let seen = decode_task(&m, &c, 0)[0];
        let back = decode_task(&m.unmirrored(), &c, 0)[0];
        assert!((back.bbox[0] - seen.bbox[0]).abs() < 1e-5);
        assert!(
            (back.bbox[1] + seen.bbox[1]).abs() < 1e-5,
            "{seen:?} {back:?}"
        );
        assert!((back.bbox[2] - seen.bbox[2]).abs() < 1e-6);
        assert!((back.bbox[6] + seen.bbox[6]).abs() < 1e-6);
        assert!((back.bbox[8] + seen.bbox[8]).abs() < 1e-6);
        assert_eq!(back.score, seen.score);
        let twice = m.unmirrored().unmirrored();
        assert_eq!((twice.heatmap, twice.rot), (m.heatmap, m.rot));
        assert!(
            twice
                .reg
                .iter()
                .zip(&m.reg)
                .all(|(a, b)| (a - b).abs() < 1e-6)
        );
    }

    #[test]
    fn averaged_views_mean_the_probabilities_and_the_regressions() {
        let mut a = maps(1);
        let mut b = maps(1);
        set(&mut a.heatmap, 0, 5, 5, 0.0); // σ = 0.5
        set(&mut b.heatmap, 0, 5, 5, (0.9f32 / 0.1).ln()); // σ = 0.9
        set(&mut a.z, 0, 5, 5, 1.0);
        set(&mut b.z, 0, 5, 5, 2.0);
        let mean = average_views(&[&a, &b]);
        assert!((sigmoid(mean.heatmap[5 * W + 5]) - 0.7).abs() < 1e-5);
        assert!((mean.z[5 * W + 5] - 1.5).abs() < 1e-6);
        let same = average_views(&[&a, &a]);
        assert!(
            same.heatmap
                .iter()
                .zip(&a.heatmap)
                .all(|(x, y)| (x - y).abs() < 1e-3)
        );
        assert!(
            same.rot
                .iter()
                .zip(&a.rot)
                .all(|(x, y)| (x - y).abs() < 1e-6)
        );
    }

    #[test]
    fn headings_average_as_axes_in_the_first_views_direction() {
        let yaw_of = |m: &TaskMaps| m.rot[5 * W + 5].atan2(m.rot[H * W + 5 * W + 5]);
        let with_yaw = |yaw: f32| {
            let mut m = maps(1);
            set(&mut m.rot, 0, 5, 5, 0.2 * yaw.sin());
            set(&mut m.rot, 1, 5, 5, 0.2 * yaw.cos());
            m
        };
        // 0.3 and 0.5 rad: the mean 0.4.
        let near = average_views(&[&with_yaw(0.3), &with_yaw(0.5)]);
        assert!((yaw_of(&near) - 0.4).abs() < 1e-5);
        // 0.3 and 0.5 − π are the same axes: still 0.4, not the short vector a plain mean of
        // (sin, cos) gives (whose angle is 0.4 + π/2).
        let flipped = average_views(&[&with_yaw(0.3), &with_yaw(0.5 - std::f32::consts::PI)]);
        assert!(
            (yaw_of(&flipped) - 0.4).abs() < 1e-5,
            "{}",
            yaw_of(&flipped)
        );
        // The first view sets the direction.
        let back = average_views(&[&with_yaw(0.5 - std::f32::consts::PI), &with_yaw(0.3)]);
        assert!((yaw_of(&back) - (0.4 - std::f32::consts::PI)).abs() < 1e-5);
    }
}
