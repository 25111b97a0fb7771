//! DAIR-V2X-I dataset files: camera labels (`label/camera/{id}.json`), the raw calibration
//! pair as the official scripts read it, and the nuScenes classes the types are trained as.
//!
//! Missing or non-numeric fields are errors naming the file, object and field (numbers
//! written as strings, as some DAIR files do, are accepted like Python `float`).

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use serde_json::Value;

use super::error::{LabelError, Result};
use crate::calib::formats::dair::{frame_calib_paths, load_pair};

/// The 10 nuScenes detection classes the model predicts.
pub const NUSCENES_CLASSES: [&str; 10] = [
    "car",
    "truck",
    "construction_vehicle",
    "bus",
    "trailer",
    "barrier",
    "motorcycle",
    "bicycle",
    "pedestrian",
    "traffic_cone",
];

/// The calibration of one DAIR frame, as the official scripts use it: the raw `cam_K` and
/// the raw virtual-LiDAR → camera rotation and translation (not re-orthonormalised).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DairCalib {
    /// Camera matrix.
    pub k: Matrix3<f64>,
    /// Rotation, virtual LiDAR → camera.
    pub r: Matrix3<f64>,
    /// Translation, virtual LiDAR → camera.
    pub t: Vector3<f64>,
}

impl DairCalib {
    /// Loads `calib/camera_intrinsic/{id}.json` and `calib/virtuallidar_to_camera/{id}.json`
    /// under `root`. The pair is validated by [`load_pair`]; the raw numbers are kept.
    pub fn load(root: &Path, id: &str) -> Result<Self> {
        let (intr, extr) = frame_calib_paths(root, id);
        load_pair(&intr, &extr)?;
        let k = read_json(&intr)?;
        let e = read_json(&extr)?;
        let k = flat_numbers(&k["cam_K"], &intr, "cam_K", 9)?;
        let r = flat_numbers(&e["rotation"], &extr, "rotation", 9)?;
        let t = flat_numbers(&e["translation"], &extr, "translation", 3)?;
        Ok(Self {
            k: Matrix3::from_row_slice(&k),
            r: Matrix3::from_row_slice(&r),
            t: Vector3::new(t[0], t[1], t[2]),
        })
    }

    /// A road-frame point in camera coordinates.
    pub fn to_camera(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.r * p + self.t
    }
}

fn read_json(path: &Path) -> Result<Value> {
    let text = std::fs::read_to_string(path).map_err(|source| LabelError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|source| LabelError::JsonParse {
        path: path.to_path_buf(),
        source,
    })
}

/// Flattens a (nested) list of numbers and checks its length.
fn flat_numbers(v: &Value, path: &Path, field: &str, n: usize) -> Result<Vec<f64>> {
    fn walk(v: &Value, out: &mut Vec<f64>) -> bool {
        match v {
            Value::Array(items) => items.iter().all(|i| walk(i, out)),
            Value::Number(x) => x.as_f64().map(|x| out.push(x)).is_some(),
            _ => false,
        }
    }
    let mut out = Vec::new();
    if !walk(v, &mut out) || out.len() != n {
        return Err(LabelError::DairField {
            path: path.to_path_buf(),
            object: None,
            field: field.to_string(),
            message: format!("expected {n} numbers"),
        });
    }
    Ok(out)
}

/// One object of a DAIR `label/camera/{id}.json`, with the fields the conversion reads.
#[derive(Debug, Clone, PartialEq)]
pub struct DairLabel {
    /// `type` as written (`Car`, `Van`, `Trafficcone`, …).
    pub type_name: String,
    /// `truncated_state` (0/1/2).
    pub truncated_state: f64,
    /// `occluded_state` (0/1/2).
    pub occluded_state: f64,
    /// `2d_box` `[xmin, ymin, xmax, ymax]` in pixels.
    pub bbox: [f64; 4],
    /// `3d_dimensions.l`.
    pub l: f64,
    /// `3d_dimensions.w`.
    pub w: f64,
    /// `3d_dimensions.h`.
    pub h: f64,
    /// `3d_location`: the box centre in virtual-LiDAR coordinates.
    pub centre: [f64; 3],
    /// `rotation`: yaw about virtual-LiDAR +z.
    pub rotation: f64,
}

/// Parses the text of a DAIR camera label file (a JSON list of objects).
/// Errors name `path`, the object index and the field.
pub fn parse_dair_labels(text: &str, path: &Path) -> Result<Vec<DairLabel>> {
    let doc: Value = serde_json::from_str(text).map_err(|source| LabelError::JsonParse {
        path: path.to_path_buf(),
        source,
    })?;
    let Value::Array(items) = doc else {
        return Err(LabelError::DairField {
            path: path.to_path_buf(),
            object: None,
            field: "(root)".into(),
            message: "expected a list of objects".into(),
        });
    };
    items
        .iter()
        .enumerate()
        .map(|(i, item)| parse_dair_object(item, path, i))
        .collect()
}

fn parse_dair_object(item: &Value, path: &Path, index: usize) -> Result<DairLabel> {
    let err = |field: &str, message: String| LabelError::DairField {
        path: path.to_path_buf(),
        object: Some(index),
        field: field.to_string(),
        message,
    };
    let lookup = |field: &str| -> Result<&Value> {
        let mut v = item;
        for key in field.split('.') {
            v = v
                .get(key)
                .ok_or_else(|| err(field, "missing".to_string()))?;
        }
        Ok(v)
    };
    let num = |field: &str| -> Result<f64> {
        let v = lookup(field)?;
        let x = match v {
            Value::Number(n) => n.as_f64(),
            Value::String(s) => s.trim().parse::<f64>().ok(),
            _ => None,
        };
        match x {
            Some(x) if x.is_finite() => Ok(x),
            _ => Err(err(field, format!("expected a finite number, found {v}"))),
        }
    };
    let type_name = match lookup("type")? {
        Value::String(s) => s.clone(),
        v => return Err(err("type", format!("expected a string, found {v}"))),
    };
    Ok(DairLabel {
        type_name,
        truncated_state: num("truncated_state")?,
        occluded_state: num("occluded_state")?,
        bbox: [
            num("2d_box.xmin")?,
            num("2d_box.ymin")?,
            num("2d_box.xmax")?,
            num("2d_box.ymax")?,
        ],
        l: num("3d_dimensions.l")?,
        w: num("3d_dimensions.w")?,
        h: num("3d_dimensions.h")?,
        centre: [
            num("3d_location.x")?,
            num("3d_location.y")?,
            num("3d_location.z")?,
        ],
        rotation: num("rotation")?,
    })
}

/// The nuScenes class a DAIR `type` is trained as (`gen_info_dair.name2nuscenceclass`),
/// or `None` for types that are not trained (Trafficcone, …).
pub fn nuscenes_class_of_dair(dair_type: &str) -> Option<&'static str> {
    Some(match dair_type.to_lowercase().as_str() {
        "car" | "van" => "car",
        "truck" => "truck",
        "bus" => "bus",
        "cyclist" | "bicycle" | "tricyclist" | "motorcycle" | "motorcyclist" | "barrowlist"
        | "barrow" => "bicycle",
        "pedestrian" => "pedestrian",
        "traffic_cone" => "traffic_cone",
        _ => return None,
    })
}

/// The label file of frame `id`.
pub fn label_path(root: &Path, id: &str) -> PathBuf {
    root.join("label").join("camera").join(format!("{id}.json"))
}

/// Reads `label/camera/{id}.json` under `root` as DAIR labels.
pub fn read_dair_labels(root: &Path, id: &str) -> Result<Vec<DairLabel>> {
    let path = label_path(root, id);
    let text = std::fs::read_to_string(&path).map_err(|source| LabelError::Io {
        path: path.clone(),
        source,
    })?;
    parse_dair_labels(&text, &path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trained_classes_of_dair_types() {
        assert_eq!(nuscenes_class_of_dair("Trafficcone"), None);
        assert_eq!(nuscenes_class_of_dair("Barrowlist"), Some("bicycle"));
        assert_eq!(nuscenes_class_of_dair("Van"), Some("car"));
    }

    #[test]
    fn a_bad_label_field_is_named_with_its_object() {
        let err = parse_dair_labels(r#"[{"type": "Car"}]"#, Path::new("x.json")).unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("x.json") && text.contains("object 0"),
            "{text}"
        );
    }
}
