//! Height-bin labels per image-feature cell, the targets of the height loss.
//!
//! The official rule ([BHP] `get_height_loss`, after BEVDepth's `get_downsampled_gt_depth`):
//! per `downsample × downsample` patch of the network input, take the lowest surface height
//! seen in it; its bin is the label, and a patch with no surface or a lowest height outside the
//! bins' span has none. The bins here may be non-uniform (α ≠ 1), so the label is the bin whose
//! value is nearest to the height instead of the official `floor` of a uniform index.

use crate::data::height_map::HeightMap;
use crate::geometry::ImageTransform;

/// Label of a cell without one.
pub const NO_LABEL: i32 = -1;

/// The height-bin label of every feature cell, row-major `fH × fW`; [`NO_LABEL`] where there is
/// none.
///
/// * `map`: the frame's height map, at the original image size;
/// * `ida`: the transform from the original image to the network input;
/// * `bins`: the height bin values (metres, increasing), `max` their excluded upper bound.
///
/// Each input pixel reads the map at the original pixel its centre comes from.
pub fn height_labels(
    map: &HeightMap,
    ida: &ImageTransform,
    downsample: usize,
    bins: &[f64],
    max: f64,
) -> Vec<i32> {
    let (w, h) = (ida.input_width as usize, ida.input_height as usize);
    let (fw, fh) = (w / downsample, h / downsample);
    let mut labels = vec![NO_LABEL; fw * fh];
    let Some(&lo) = bins.first() else {
        return labels;
    };
    let mut lowest = vec![f32::INFINITY; fw * fh];
    for y in 0..fh * downsample {
        for x in 0..fw * downsample {
            let (u, v) = ida.to_original(x as f64 + 0.5, y as f64 + 0.5);
            if let Some(height) = map.at(u.floor() as i64, v.floor() as i64) {
                let cell = (y / downsample) * fw + x / downsample;
                lowest[cell] = lowest[cell].min(height);
            }
        }
    }
    for (label, &height) in labels.iter_mut().zip(&lowest) {
        let height = f64::from(height);
        if height.is_finite() && height >= lo && height < max {
            *label = nearest_bin(bins, height) as i32;
        }
    }
    labels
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
        let labels = height_labels(&map, &ida, 4, &bins, 4.0);
        assert_eq!(labels, vec![0, 1, NO_LABEL, 0, NO_LABEL, 2]);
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
        let labels = height_labels(&map, &ida, 4, &[0.0, 1.0], 4.0);
        assert_eq!(labels, vec![0, 1]);
    }
}
