//! Height-bin labels per image-feature cell, the targets of the height loss.
//!
//! The official rule ([BHP] `get_height_loss`, after BEVDepth's `get_downsampled_gt_depth`):
//! per `downsample × downsample` patch of the network input, take the lowest surface height
//! seen in it; its bin is the label, and a patch with no surface or a lowest height outside the
//! bins' span has none. The bins here may be non-uniform (α ≠ 1), so the label is the bin whose
//! value is nearest to the height instead of the official `floor` of a uniform index.
//! [`HeightRule::Mix`] trains towards each patch's share of pixels per bin instead.

use crate::data::height_map::HeightMap;
use crate::geometry::ImageTransform;

/// Label of a cell without one (see [`HeightTargets::labels`]).
pub const NO_LABEL: i32 = -1;

/// Which height a feature cell is trained towards.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum HeightRule {
    /// The official rule: a one-hot label at the bin of the patch's lowest surface.
    #[default]
    Lowest,
    /// The share of the patch's pixels in each bin (pixels without a surface or outside the
    /// bins left out): the distribution that lifts the cell's features to every surface it
    /// shows, objects included, where the lowest surface is mostly the road.
    Mix,
}

/// Height-bin targets of one frame: per bin and feature cell the target probability; every
/// labelled cell's shares sum to 1, an unlabelled cell's are 0.
#[derive(Debug, Clone, PartialEq)]
pub struct HeightTargets {
    /// Number of bins `D`.
    pub bins: usize,
    /// Number of feature cells `fH · fW`.
    pub cells: usize,
    /// `share[bin · cells + cell]`.
    pub share: Vec<f32>,
}

impl HeightTargets {
    /// True when `cell` has a target.
    pub fn is_labelled(&self, cell: usize) -> bool {
        (0..self.bins).any(|b| self.share[b * self.cells + cell] > 0.0)
    }

    /// Per cell the bin of largest share (the only one under [`HeightRule::Lowest`]),
    /// [`NO_LABEL`] where there is none.
    pub fn labels(&self) -> Vec<i32> {
        (0..self.cells)
            .map(|cell| {
                let (best, share) = (0..self.bins)
                    .map(|b| (b, self.share[b * self.cells + cell]))
                    .fold((0, 0.0f32), |a, x| if x.1 > a.1 { x } else { a });
                if share > 0.0 { best as i32 } else { NO_LABEL }
            })
            .collect()
    }
}

/// The height targets of every feature cell (row-major `fH × fW`) under `rule`.
///
/// * `map`: the frame's height map, at the original image size;
/// * `ida`: the transform from the original image to the network input;
/// * `bins`: the height bin values (metres, increasing), `max` their excluded upper bound.
///
/// Each input pixel reads the map at the original pixel its centre comes from.
pub fn height_targets(
    map: &HeightMap,
    ida: &ImageTransform,
    downsample: usize,
    bins: &[f64],
    max: f64,
    rule: HeightRule,
) -> HeightTargets {
    let (w, h) = (ida.input_width as usize, ida.input_height as usize);
    let (fw, fh) = (w / downsample, h / downsample);
    let cells = fw * fh;
    let mut targets = HeightTargets {
        bins: bins.len(),
        cells,
        share: vec![0.0; bins.len() * cells],
    };
    let Some(&lo) = bins.first() else {
        return targets;
    };
    let in_range = |height: f32| {
        let height = f64::from(height);
        height >= lo && height < max
    };
    let mut lowest = vec![f32::INFINITY; cells];
    let mut counted = vec![0u32; cells];
    for y in 0..fh * downsample {
        for x in 0..fw * downsample {
            let (u, v) = ida.to_original(x as f64 + 0.5, y as f64 + 0.5);
            let Some(height) = map.at(u.floor() as i64, v.floor() as i64) else {
                continue;
            };
            let cell = (y / downsample) * fw + x / downsample;
            lowest[cell] = lowest[cell].min(height);
            if rule == HeightRule::Mix && in_range(height) {
                let bin = nearest_bin(bins, f64::from(height));
                targets.share[bin * cells + cell] += 1.0;
                counted[cell] += 1;
            }
        }
    }
    for cell in 0..cells {
        match rule {
            HeightRule::Lowest => {
                if lowest[cell].is_finite() && in_range(lowest[cell]) {
                    let bin = nearest_bin(bins, f64::from(lowest[cell]));
                    targets.share[bin * cells + cell] = 1.0;
                }
            }
            HeightRule::Mix => {
                if counted[cell] > 0 {
                    let n = counted[cell] as f32;
                    for b in 0..bins.len() {
                        targets.share[b * cells + cell] /= n;
                    }
                }
            }
        }
    }
    targets
}

/// Index of the bin value nearest to `h` (`bins` increasing, not empty).
fn nearest_bin(bins: &[f64], h: f64) -> usize {
    let above = bins.partition_point(|&b| b <= h);
    match above {
        0 => 0,
        i if i == bins.len() => i - 1,
        i if h - bins[i - 1] <= bins[i] - h => i - 1,
        i => i,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_bin_splits_at_midpoints() {
        let bins = [0.0, 0.1, 0.4, 1.0];
        assert_eq!(nearest_bin(&bins, 0.0), 0);
        assert_eq!(nearest_bin(&bins, 0.04), 0);
        assert_eq!(nearest_bin(&bins, 0.06), 1);
        assert_eq!(nearest_bin(&bins, 0.26), 2);
        assert_eq!(nearest_bin(&bins, 0.69), 2);
        assert_eq!(nearest_bin(&bins, 0.71), 3);
        assert_eq!(nearest_bin(&bins, 3.0), 3);
    }

    /// An 8×4 map at the input size: each 4×4 patch's label is the bin of its lowest surface;
    /// a patch of sky only, or whose lowest point is above the bins, has none.
    #[test]
    fn each_patch_takes_its_lowest_surface() {
        let (w, h) = (12u32, 8u32);
        let mut metres = vec![f32::NAN; (w * h) as usize];
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) as usize;
                metres[i] = match x / 4 {
                    // Patch column 0: a car roof (1.5 m) over the road (0 m) in the last row.
                    0 => {
                        if y == 3 || y == 7 {
                            0.0
                        } else {
                            1.5
                        }
                    }
                    // Column 1: a 0.45 m surface above; sky below.
                    1 => {
                        if y < 4 {
                            0.45
                        } else {
                            f32::NAN
                        }
                    }
                    // Column 2: a building 6 m up above; a 1.0 m step and sky below.
                    _ => {
                        if y < 4 {
                            6.0
                        } else if y == 5 {
                            1.0
                        } else {
                            f32::NAN
                        }
                    }
                };
            }
        }
        let map = HeightMap::from_metres(w, h, &metres);
        let ida = ImageTransform::identity(w, h);
        let bins = [0.0, 0.5, 1.0, 2.0];
        let t = height_targets(&map, &ida, 4, &bins, 4.0, HeightRule::Lowest);
        assert_eq!(t.labels(), vec![0, 1, NO_LABEL, 0, NO_LABEL, 2]);
        assert!(!t.is_labelled(2) && t.is_labelled(5));
        // Mix: the roof patch is 3/4 at 1.5 m and 1/4 road; the building patch has no
        // pixel inside the bins; the step patch is all 1.0 m.
        let m = height_targets(&map, &ida, 4, &bins, 4.0, HeightRule::Mix);
        let share = |bin: usize, cell: usize| m.share[bin * 6 + cell];
        // (1.5 m is as near to 1.0 as to 2.0: the lower bin, 2.)
        assert_eq!((share(0, 0), share(2, 0)), (0.25, 0.75));
        assert_eq!(m.labels(), vec![2, 1, NO_LABEL, 2, NO_LABEL, 2]);
        assert_eq!(share(2, 5), 1.0);
    }

    /// A map at twice the input size: the input pixel centres read every other original pixel.
    #[test]
    fn labels_follow_the_input_transform() {
        let (w, h) = (16u32, 8u32);
        let metres: Vec<f32> = (0..w * h)
            .map(|i| if (i % w) < 8 { 0.0 } else { 1.0 })
            .collect();
        let map = HeightMap::from_metres(w, h, &metres);
        let ida = ImageTransform::official_test(w, h, 8, 4);
        let t = height_targets(&map, &ida, 4, &[0.0, 1.0], 4.0, HeightRule::Lowest);
        assert_eq!(t.labels(), vec![0, 1]);
    }
}
