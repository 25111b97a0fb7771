//! Per-pixel height of the visible surface above the road, stored beside a DAIR-V2X-I frame as
//! `height/{id}.png`: a 16-bit grey PNG of the image's size holding millimetres, with
//! [`NO_SURFACE`] where the ray meets nothing (sky). `bevheight synth` writes it from its depth
//! buffer; it is the label of the height loss (`train --height-loss`), the supervision the
//! official BEVHeight++ draws from LiDAR points ([BHP] `get_height_loss`).

use std::path::{Path, PathBuf};

use image::{ImageBuffer, Luma};

/// The stored value of a pixel that shows no surface.
pub const NO_SURFACE: u16 = u16::MAX;

/// Surface heights of one image, row-major, in millimetres as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct HeightMap {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Millimetres above the road per pixel, [`NO_SURFACE`] where there is none.
    pub mm: Vec<u16>,
}

impl HeightMap {
    /// A map from heights in metres (`NaN` or infinite = no surface). Heights below the road
    /// are stored as 0 and heights above 65.534 m as 65.534 m.
    pub fn from_metres(width: u32, height: u32, metres: &[f32]) -> Self {
        assert_eq!(
            metres.len(),
            (width * height) as usize,
            "invariant: one height per pixel"
        );
        let mm = metres
            .iter()
            .map(|&h| {
                if h.is_finite() {
                    (h * 1000.0).round().clamp(0.0, f32::from(NO_SURFACE - 1)) as u16
                } else {
                    NO_SURFACE
                }
            })
            .collect();
        Self { width, height, mm }
    }

    /// The height in metres at pixel `(x, y)`, `None` outside the image or without a surface.
    pub fn at(&self, x: i64, y: i64) -> Option<f32> {
        self.stored(x, y)
            .filter(|&v| v != NO_SURFACE)
            .map(|v| f32::from(v) / 1000.0)
    }

    /// The stored value at pixel `(x, y)`, `None` outside the image.
    fn stored(&self, x: i64, y: i64) -> Option<u16> {
        if x < 0 || y < 0 || x >= i64::from(self.width) || y >= i64::from(self.height) {
            return None;
        }
        Some(self.mm[y as usize * self.width as usize + x as usize])
    }

    /// The map resampled to `width × height` by nearest neighbour: output pixel `(x, y)` takes
    /// the value at `source(x, y)` (integer coordinates are pixel centres), none outside.
    pub fn resampled(
        &self,
        width: u32,
        height: u32,
        source: impl Fn(u32, u32) -> (f64, f64),
    ) -> Self {
        let mut mm = Vec::with_capacity((width * height) as usize);
        for y in 0..height {
            for x in 0..width {
                let (xs, ys) = source(x, y);
                let inside = xs.is_finite() && ys.is_finite();
                let v = inside.then(|| self.stored(xs.round() as i64, ys.round() as i64));
                mm.push(v.flatten().unwrap_or(NO_SURFACE));
            }
        }
        Self { width, height, mm }
    }

    /// Writes the map as a 16-bit grey PNG.
    ///
    /// # Errors
    /// The encoder's or the file system's error.
    pub fn write_png(&self, path: &Path) -> Result<(), image::ImageError> {
        let img: ImageBuffer<Luma<u16>, Vec<u16>> =
            ImageBuffer::from_raw(self.width, self.height, self.mm.clone())
                .expect("invariant: one value per pixel");
        img.save_with_format(path, image::ImageFormat::Png)
    }

    /// Reads a map written by [`HeightMap::write_png`].
    ///
    /// # Errors
    /// A message naming the file when it cannot be read or is not a 16-bit grey image.
    pub fn read_png(path: &Path) -> Result<Self, String> {
        let img = image::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let image::DynamicImage::ImageLuma16(img) = img else {
            return Err(format!(
                "{}: a height map must be a 16-bit grey PNG (millimetres), found {:?}",
                path.display(),
                img.color()
            ));
        };
        let (width, height) = img.dimensions();
        Ok(Self {
            width,
            height,
            mm: img.into_raw(),
        })
    }
}

/// `root/height/{id}.png`.
pub fn height_map_path(root: &Path, id: &str) -> PathBuf {
    root.join("height").join(format!("{id}.png"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trip_keeps_millimetres_and_missing_surfaces() {
        let metres = [0.0, 1.2345, f32::NAN, -0.01, 70.0, f32::INFINITY];
        let map = HeightMap::from_metres(3, 2, &metres);
        assert_eq!(
            map.mm,
            vec![0, 1235, NO_SURFACE, 0, NO_SURFACE - 1, NO_SURFACE]
        );
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("h.png");
        map.write_png(&path).unwrap();
        let back = HeightMap::read_png(&path).unwrap();
        assert_eq!(back, map);
        assert_eq!(back.at(1, 0), Some(1.235));
        assert_eq!(back.at(2, 0), None);
        assert_eq!(back.at(3, 0), None);
        assert_eq!(back.at(0, -1), None);
    }

    #[test]
    fn resampling_takes_the_nearest_pixel_and_nothing_outside() {
        let map = HeightMap::from_metres(3, 1, &[0.1, 0.2, 0.3]);
        let shifted = map.resampled(3, 1, |x, _| (f64::from(x) + 0.6, 0.0));
        assert_eq!(shifted.mm, vec![200, 300, NO_SURFACE]);
    }

    #[test]
    fn an_eight_bit_png_is_refused_with_the_file_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("h8.png");
        image::GrayImage::new(2, 2).save(&path).unwrap();
        let err = HeightMap::read_png(&path).unwrap_err();
        assert!(err.contains("h8.png") && err.contains("16-bit"), "{err}");
    }
}
