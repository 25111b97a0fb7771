//! The frustum over the feature map: pixel grid × bins, in network-input pixel coordinates.

use serde::{Deserialize, Serialize};

use super::bins::BinSpec;
use super::lift_table::FrustumShape;

/// Pixel coordinates of the feature-map samples and the bins lifted at each.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Frustum {
    /// Sample x coordinates: `linspace(0, W − 1, W / stride)` (not cell centres).
    pub xs: Vec<f64>,
    /// Sample y coordinates: `linspace(0, H − 1, H / stride)`.
    pub ys: Vec<f64>,
    /// Bin values (heights or depths).
    pub bins: Vec<f64>,
}

/// `torch.linspace(start, end, n)` in float64.
pub fn linspace(start: f64, end: f64, n: usize) -> Vec<f64> {
    match n {
        0 => Vec::new(),
        1 => vec![start],
        _ => {
            let step = (end - start) / (n - 1) as f64;
            (0..n).map(|i| start + step * i as f64).collect()
        }
    }
}

impl Frustum {
    /// The official frustum for an input of `width × height` pixels at `stride` (the
    /// `downsample_factor`), with the given bins.
    pub fn new(width: u32, height: u32, stride: u32, bins: &BinSpec) -> Self {
        let fw = (width / stride) as usize;
        let fh = (height / stride) as usize;
        Self {
            xs: linspace(0.0, width as f64 - 1.0, fw),
            ys: linspace(0.0, height as f64 - 1.0, fh),
            bins: bins.values(),
        }
    }

    /// The shape `bins × rows × cols`.
    pub fn shape(&self) -> FrustumShape {
        FrustumShape {
            bins: self.bins.len(),
            rows: self.ys.len(),
            cols: self.xs.len(),
        }
    }

    /// The official `frustum` buffer `[D, fH, fW, 4]` of `(x, y, bin, 1)`, flattened row-major.
    pub fn to_official_buffer(&self) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.shape().len() * 4);
        for &b in &self.bins {
            for &y in &self.ys {
                for &x in &self.xs {
                    out.extend_from_slice(&[x as f32, y as f32, b as f32, 1.0]);
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dair_frustum_spacing_matches_the_official_grid() {
        let f = Frustum::new(1536, 864, 16, &BinSpec::dair_height());
        assert_eq!(
            f.shape(),
            FrustumShape {
                bins: 90,
                rows: 54,
                cols: 96
            }
        );
        assert!((f.xs[1] - f.xs[0] - 16.1579).abs() < 1e-4, "{}", f.xs[1]);
        assert!((f.ys[1] - f.ys[0] - 16.283).abs() < 1e-3, "{}", f.ys[1]);
        assert_eq!(*f.xs.last().unwrap(), 1535.0);
        assert_eq!(*f.ys.last().unwrap(), 863.0);
        let buf = f.to_official_buffer();
        assert_eq!(buf.len(), 90 * 54 * 96 * 4);
        assert_eq!(&buf[4..8], &[f.xs[1] as f32, 0.0, -2.0, 1.0]);
    }
}
