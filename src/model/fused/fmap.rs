//! A feature map as one owned, contiguous NCHW `f32` buffer: what the fused kernels read and
//! write between layers, without a burn tensor (and its per-op bookkeeping) in between.

use burn::tensor::{Device, Tensor, TensorData};
use rayon::prelude::*;

/// `n` zeros, filled by every thread for a large buffer: the allocator hands back reused
/// (dirty) memory, so a feature map's zero fill is a real memory pass, and a serial one would
/// cap the speed-up of two threads.
pub fn zeroed(n: usize) -> Vec<f32> {
    if n < 1 << 16 {
        return vec![0.0; n];
    }
    let mut v = Vec::with_capacity(n);
    v.par_extend(rayon::iter::repeat_n(0.0f32, n));
    v
}

/// `[batch, channels, height, width]` in row-major (NCHW) order.
#[derive(Debug, Clone, PartialEq)]
pub struct Fmap {
    /// Images in the batch.
    pub batch: usize,
    /// Channels.
    pub channels: usize,
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// `batch · channels · height · width` values.
    pub data: Vec<f32>,
}

impl Fmap {
    /// A zero-filled map.
    pub fn zeros(batch: usize, channels: usize, height: usize, width: usize) -> Self {
        Self {
            batch,
            channels,
            height,
            width,
            data: zeroed(batch * channels * height * width),
        }
    }

    /// Values per channel plane.
    pub fn plane(&self) -> usize {
        self.height * self.width
    }

    /// Values per image.
    pub fn image_len(&self) -> usize {
        self.channels * self.plane()
    }

    /// Image `b`'s values.
    pub fn image(&self, b: usize) -> &[f32] {
        let n = self.image_len();
        &self.data[b * n..(b + 1) * n]
    }

    /// Image `b`'s values, mutable.
    pub fn image_mut(&mut self, b: usize) -> &mut [f32] {
        let n = self.image_len();
        &mut self.data[b * n..(b + 1) * n]
    }

    /// Reads a float tensor back to the host (zero-copy on flex when the tensor is unique).
    ///
    /// # Panics
    /// If the tensor does not hold `f32` values.
    pub fn from_tensor(t: Tensor<4>) -> Self {
        let [batch, channels, height, width] = t.dims();
        let data = t
            .into_data()
            .try_into_vec::<f32>()
            .expect("invariant: f32 feature map");
        Self {
            batch,
            channels,
            height,
            width,
            data,
        }
    }

    /// The map as a burn tensor on `device` (the buffer moves, no copy on flex).
    pub fn into_tensor(self, device: &Device) -> Tensor<4> {
        let shape = [self.batch, self.channels, self.height, self.width];
        Tensor::from_data(TensorData::new(self.data, shape), device)
    }

    /// A copy of the map as a burn tensor on `device`.
    pub fn to_tensor(&self, device: &Device) -> Tensor<4> {
        self.clone().into_tensor(device)
    }

    /// Channels `start .. start + len` of every image, as a new map.
    pub fn channel_slice(&self, start: usize, len: usize) -> Self {
        assert!(start + len <= self.channels, "channel slice inside the map");
        let plane = self.plane();
        let mut out = Self::zeros(self.batch, len, self.height, self.width);
        for b in 0..self.batch {
            let src = &self.image(b)[start * plane..(start + len) * plane];
            out.image_mut(b).copy_from_slice(src);
        }
        out
    }

    /// The channel concatenation of maps of equal batch and size.
    ///
    /// # Panics
    /// If the maps differ in batch or spatial size, or `maps` is empty.
    pub fn concat_channels(maps: &[&Fmap]) -> Self {
        let first = maps.first().expect("at least one map to concatenate");
        let (batch, height, width) = (first.batch, first.height, first.width);
        assert!(
            maps.iter()
                .all(|m| (m.batch, m.height, m.width) == (batch, height, width)),
            "concatenated maps share batch and size"
        );
        let channels = maps.iter().map(|m| m.channels).sum();
        let mut data = Vec::with_capacity(batch * channels * height * width);
        for b in 0..batch {
            for m in maps {
                data.extend_from_slice(m.image(b));
            }
        }
        Self {
            batch,
            channels,
            height,
            width,
            data,
        }
    }

    /// Multiplies every channel `c` of image `b` by `gates[b · channels + c]`.
    pub fn scale_channels(&mut self, gates: &[f32]) {
        assert_eq!(
            gates.len(),
            self.batch * self.channels,
            "one gate per channel"
        );
        let plane = self.plane();
        for (chunk, &g) in self.data.chunks_mut(plane).zip(gates) {
            chunk.iter_mut().for_each(|v| *v *= g);
        }
    }

    /// The mean of every channel of every image, `[batch · channels]`, summed in f64.
    pub fn channel_means(&self) -> Vec<f64> {
        let plane = self.plane();
        self.data
            .chunks(plane)
            .map(|c| c.iter().map(|&v| f64::from(v)).sum::<f64>() / plane as f64)
            .collect()
    }
}
