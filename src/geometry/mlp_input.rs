//! The 27-value camera-aware MLP input of HeightNet (spec §1.5).

use nalgebra::{Matrix3, Matrix4};

use super::image_transform::ImageTransform;

/// `[K00, K11, K02, K12, ida00, ida01, ida03, ida10, ida11, ida13, bda00, bda01, bda10, bda11,
/// bda22, sensor2ego[0..3, 0..4] row-major]`, with the raw (native-resolution) K.
pub fn mlp_input(
    k: &Matrix3<f64>,
    ida: &ImageTransform,
    bda: &Matrix3<f64>,
    camera_to_road: &Matrix4<f64>,
) -> [f32; 27] {
    let i = ida.matrix();
    let mut v = vec![
        k[(0, 0)],
        k[(1, 1)],
        k[(0, 2)],
        k[(1, 2)],
        i[(0, 0)],
        i[(0, 1)],
        i[(0, 3)],
        i[(1, 0)],
        i[(1, 1)],
        i[(1, 3)],
        bda[(0, 0)],
        bda[(0, 1)],
        bda[(1, 0)],
        bda[(1, 1)],
        bda[(2, 2)],
    ];
    for r in 0..3 {
        for c in 0..4 {
            v.push(camera_to_road[(r, c)]);
        }
    }
    let mut out = [0f32; 27];
    for (o, x) in out.iter_mut().zip(v) {
        *o = x as f32;
    }
    out
}
