//! Writes scenes in the DAIR-V2X-I `single-infrastructure-side` layout:
//!
//! ```text
//! DIR/image/{id}.jpg
//! DIR/calib/camera_intrinsic/{id}.json       {"cam_D": [5 floats], "cam_K": [9 floats, row-major]}
//! DIR/calib/virtuallidar_to_camera/{id}.json {"rotation": 3×3, "translation": 3×1}, p_cam = R·p + t
//! DIR/label/camera/{id}.json                 [DairLabel, …]
//! DIR/label/virtuallidar/{id}.json           the same boxes (there is no point cloud to refit to)
//! DIR/height/{id}.png                        surface height above the road per pixel (16-bit, mm)
//! DIR/data_info.json                         one entry of relative paths per frame
//! DIR/single-infrastructure-split-data.json  {"train": [ids], "val": [ids], "test": []}
//! ```
//! No `velodyne/` point clouds are written, so `data_info.json` has no `pointcloud_path`.

use std::fs;
use std::io::BufWriter;
use std::path::Path;

use anyhow::{Context, Result};
use image::{Rgb, RgbImage};
use serde::{Deserialize, Serialize};

use super::SynthScene;
use super::labels::DairLabel;
use crate::data::height_map::{HeightMap, height_map_path};

/// `calib/camera_intrinsic/{id}.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraIntrinsicJson {
    /// Distortion (zero: the synthetic camera is a pinhole).
    #[serde(rename = "cam_D")]
    pub cam_d: Vec<f64>,
    /// K, 9 floats row-major.
    #[serde(rename = "cam_K")]
    pub cam_k: Vec<f64>,
}

/// `calib/virtuallidar_to_camera/{id}.json`: `p_cam = rotation · p_lidar + translation`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VirtualLidarToCameraJson {
    /// 3×3 rotation, rows.
    pub rotation: [[f64; 3]; 3],
    /// 3×1 translation.
    pub translation: [[f64; 1]; 3],
}

/// One entry of `data_info.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DataInfoEntry {
    /// `image/{id}.jpg`.
    pub image_path: String,
    /// `label/virtuallidar/{id}.json`.
    pub label_virtuallidar_path: String,
    /// `label/camera/{id}.json`.
    pub label_camera_path: String,
    /// `calib/virtuallidar_to_camera/{id}.json`.
    pub calib_virtuallidar_to_camera_path: String,
    /// `calib/camera_intrinsic/{id}.json`.
    pub calib_camera_intrinsic_path: String,
}

/// `single-infrastructure-split-data.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitJson {
    /// Training frame ids.
    pub train: Vec<String>,
    /// Validation frame ids.
    pub val: Vec<String>,
    /// Test frame ids (none).
    pub test: Vec<String>,
}

/// The 6-digit frame id of scene `index`.
pub fn frame_id(index: usize) -> String {
    format!("{index:06}")
}

/// The intrinsic record of a scene's camera.
pub fn intrinsic_json(scene: &SynthScene) -> CameraIntrinsicJson {
    let k = &scene.camera.k;
    CameraIntrinsicJson {
        cam_d: vec![0.0; 5],
        cam_k: (0..3)
            .flat_map(|r| (0..3).map(move |c| k[(r, c)]))
            .collect(),
    }
}

/// The extrinsic record of a scene's camera.
pub fn extrinsic_json(scene: &SynthScene) -> VirtualLidarToCameraJson {
    let (r, t) = (&scene.camera.r, &scene.camera.t);
    VirtualLidarToCameraJson {
        rotation: std::array::from_fn(|i| std::array::from_fn(|j| r[(i, j)])),
        translation: std::array::from_fn(|i| [t[i]]),
    }
}

/// The DAIR label records of a scene.
pub fn label_json(scene: &SynthScene) -> Vec<DairLabel> {
    scene.labels.iter().map(|l| l.label.clone()).collect()
}

/// Creates the folder tree under `root`.
pub fn create_layout(root: &Path) -> Result<()> {
    for d in [
        "image",
        "calib/camera_intrinsic",
        "calib/virtuallidar_to_camera",
        "label/camera",
        "label/virtuallidar",
        "height",
    ] {
        fs::create_dir_all(root.join(d))
            .with_context(|| format!("creating {}", root.join(d).display()))?;
    }
    Ok(())
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let bytes = serde_json::to_vec(value)?;
    fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// Writes one scene's image, calibration, labels and height map under `root` (created by [`create_layout`]).
pub fn write_scene(
    root: &Path,
    id: &str,
    scene: &SynthScene,
    jpeg_quality: u8,
) -> Result<DataInfoEntry> {
    let entry = DataInfoEntry {
        image_path: format!("image/{id}.jpg"),
        label_virtuallidar_path: format!("label/virtuallidar/{id}.json"),
        label_camera_path: format!("label/camera/{id}.json"),
        calib_virtuallidar_to_camera_path: format!("calib/virtuallidar_to_camera/{id}.json"),
        calib_camera_intrinsic_path: format!("calib/camera_intrinsic/{id}.json"),
    };
    let img_path = root.join(&entry.image_path);
    let file =
        fs::File::create(&img_path).with_context(|| format!("creating {}", img_path.display()))?;
    let mut enc =
        image::codecs::jpeg::JpegEncoder::new_with_quality(BufWriter::new(file), jpeg_quality);
    enc.encode_image(&scene.image)
        .with_context(|| format!("encoding {}", img_path.display()))?;
    write_json(
        &root.join(&entry.calib_camera_intrinsic_path),
        &intrinsic_json(scene),
    )?;
    write_json(
        &root.join(&entry.calib_virtuallidar_to_camera_path),
        &extrinsic_json(scene),
    )?;
    let labels = label_json(scene);
    write_json(&root.join(&entry.label_camera_path), &labels)?;
    write_json(&root.join(&entry.label_virtuallidar_path), &labels)?;
    let heights = scene.buffers.surface_heights(&scene.camera);
    let (w, h) = scene.image.dimensions();
    let path = height_map_path(root, id);
    HeightMap::from_metres(w, h, &heights)
        .write_png(&path)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(entry)
}

/// Writes `data_info.json` and the split file.
pub fn write_index(root: &Path, entries: &[DataInfoEntry], split: &SplitJson) -> Result<()> {
    write_json(&root.join("data_info.json"), &entries)?;
    write_json(&root.join("single-infrastructure-split-data.json"), split)
}

/// Splits `n` frame ids into train and val with about `val_fraction` of them, spread evenly.
pub fn split_ids(n: usize, val_fraction: f64) -> SplitJson {
    let f = val_fraction.clamp(0.0, 1.0);
    let (mut train, mut val) = (Vec::new(), Vec::new());
    for i in 0..n {
        let is_val = ((i + 1) as f64 * f).floor() > (i as f64 * f).floor();
        if is_val {
            val.push(frame_id(i))
        } else {
            train.push(frame_id(i))
        }
    }
    SplitJson {
        train,
        val,
        test: Vec::new(),
    }
}

/// A copy of the image with each label's 2D box (green) and projected 3D box (class colour).
pub fn preview(scene: &SynthScene) -> RgbImage {
    let mut img = scene.image.clone();
    for l in &scene.labels {
        let o = &scene.objects[l.object];
        let colour = match o.class.name() {
            "Car" => Rgb([255, 60, 60]),
            "Van" => Rgb([255, 160, 0]),
            "Truck" => Rgb([200, 0, 255]),
            "Bus" => Rgb([0, 160, 255]),
            "Pedestrian" => Rgb([255, 255, 0]),
            _ => Rgb([0, 255, 255]),
        };
        let c: Vec<_> = o
            .corners()
            .iter()
            .map(|p| scene.camera.project(p))
            .collect();
        for (a, b) in crate::viz::overlay::BOX_EDGES {
            if let (Some(p), Some(q)) = (c[a], c[b]) {
                line(&mut img, (p.x, p.y), (q.x, q.y), colour);
            }
        }
        let b = &l.label.box_2d;
        let g = Rgb([0, 255, 0]);
        let (x0, y0, x1, y1) = (b.xmin, b.ymin, b.xmax - 1.0, b.ymax - 1.0);
        for (p, q) in [
            ((x0, y0), (x1, y0)),
            ((x1, y0), (x1, y1)),
            ((x1, y1), (x0, y1)),
            ((x0, y1), (x0, y0)),
        ] {
            line(&mut img, (p.0 + 0.5, p.1 + 0.5), (q.0 + 0.5, q.1 + 0.5), g);
        }
    }
    img
}

fn line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), c: Rgb<u8>) {
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).clamp(1, 20_000);
    for i in 0..=n {
        let t = i as f64 / n as f64;
        let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
        if x >= 0.0 && y >= 0.0 && (x as u32) < img.width() && (y as u32) < img.height() {
            img.put_pixel(x as u32, y as u32, c);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_spreads_val_evenly() {
        let s = split_ids(10, 0.2);
        assert_eq!(s.val, vec!["000004".to_string(), "000009".to_string()]);
        assert_eq!(s.train.len(), 8);
        assert!(split_ids(3, 0.0).val.is_empty());
        assert_eq!(split_ids(3, 1.0).train.len(), 0);
    }
}
