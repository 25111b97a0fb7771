//! KITTI label / prediction text files: one object per line,
//! `type trunc occ alpha x1 y1 x2 y2 h w l x y z ry [score]`.
//!
//! Parsing follows `kitti_common.get_label_anno` of the official evaluator where that code
//! gives an answer, and returns an error naming the file, line and field where it would crash
//! or silently guess (see [`parse_labels`]).

use std::path::Path;

use super::error::{LabelError, Result};

/// Names of the 16 KITTI columns, in file order (used in error messages).
const FIELD_NAMES: [&str; 16] = [
    "type",
    "truncated",
    "occluded",
    "alpha",
    "bbox_left",
    "bbox_top",
    "bbox_right",
    "bbox_bottom",
    "height",
    "width",
    "length",
    "location_x",
    "location_y",
    "location_z",
    "rotation_y",
    "score",
];

/// What kind of file is parsed: ground truth (score optional, ignored) or prediction
/// (score required).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LabelKind {
    /// Ground-truth label: 15 fields, or 16 with an ignored score.
    GroundTruth,
    /// Detection: 16 fields, the last is the score.
    Prediction,
}

/// One object of a KITTI label or prediction line (camera frame, y down).
#[derive(Debug, Clone, PartialEq)]
pub struct KittiObject {
    /// Class name as written (`Car`, `Van`, `DontCare`, …).
    pub name: String,
    /// Truncation (DAIR writes integer states 0/1/2).
    pub truncated: f64,
    /// Occlusion state 0..3.
    pub occluded: f64,
    /// Observation angle in radians.
    pub alpha: f64,
    /// 2D box `[x1, y1, x2, y2]` in pixels.
    pub bbox: [f64; 4],
    /// Box height `h` (along camera y) in metres.
    pub height: f64,
    /// Box width `w` in metres.
    pub width: f64,
    /// Box length `l` (along the object heading) in metres.
    pub length: f64,
    /// Bottom centre `[x, y, z]` in the camera frame; the box spans `y − h … y`.
    pub location: [f64; 3],
    /// Yaw around camera y in radians.
    pub rotation_y: f64,
    /// Detection score (0 for ground truth).
    pub score: f64,
}

impl KittiObject {
    /// Height of the 2D box in pixels (`y2 − y1`).
    pub fn bbox_height(&self) -> f64 {
        self.bbox[3] - self.bbox[1]
    }
}

/// Parses the text of one label file. `path` is only used in messages.
///
/// Rules (official behaviour first):
/// - An empty file, or one whose first line (with its newline) is shorter than 15 characters,
///   has no objects (`get_label_anno`: `len(lines[0]) < 15`). A warning is logged when such a
///   file still has other non-blank lines, since the official code drops them.
/// - Fields are separated by whitespace; blank lines are skipped (the official code crashes).
/// - Ground truth needs 15 or 16 fields (a 16th is ignored); predictions need exactly 16
///   (the official code silently uses score 0 when the first line has 15).
/// - Every numeric field must be a finite number; `occluded` may be written `1` or `1.0`.
pub fn parse_labels(text: &str, path: &Path, kind: LabelKind) -> Result<Vec<KittiObject>> {
    let first_len = text.split_inclusive('\n').next().map_or(0, str::len);
    if first_len < 15 {
        let others = text.lines().skip(1).any(|l| !l.trim().is_empty());
        let first_blank = text.lines().next().is_none_or(|l| l.trim().is_empty());
        if others || !first_blank {
            tracing::warn!(
                file = %path.display(),
                "first line is shorter than 15 characters: the official evaluator reads this \
                 file as empty, and so does this one"
            );
        }
        return Ok(Vec::new());
    }
    let mut objects = Vec::new();
    for (index, line) in text.lines().enumerate() {
        let line_no = index + 1;
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.is_empty() {
            continue;
        }
        let (ok, expected) = match kind {
            LabelKind::GroundTruth => (fields.len() == 15 || fields.len() == 16, "15 or 16"),
            LabelKind::Prediction => (fields.len() == 16, "16 (with a score)"),
        };
        if !ok {
            return Err(LabelError::FieldCount {
                path: path.to_path_buf(),
                line: line_no,
                expected,
                found: fields.len(),
            });
        }
        let num = |col: usize| -> Result<f64> {
            let raw = fields[col];
            match raw.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => Err(LabelError::BadField {
                    path: path.to_path_buf(),
                    line: line_no,
                    field: FIELD_NAMES[col],
                    column: col + 1,
                    value: raw.to_string(),
                }),
            }
        };
        objects.push(KittiObject {
            name: fields[0].to_string(),
            truncated: num(1)?,
            occluded: num(2)?,
            alpha: num(3)?,
            bbox: [num(4)?, num(5)?, num(6)?, num(7)?],
            height: num(8)?,
            width: num(9)?,
            length: num(10)?,
            location: [num(11)?, num(12)?, num(13)?],
            rotation_y: num(14)?,
            score: match kind {
                LabelKind::Prediction => num(15)?,
                LabelKind::GroundTruth => 0.0,
            },
        });
    }
    Ok(objects)
}

/// Reads and parses one label file (see [`parse_labels`]).
pub fn read_labels(path: &Path, kind: LabelKind) -> Result<Vec<KittiObject>> {
    let text = std::fs::read_to_string(path).map_err(|source| LabelError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_labels(&text, path, kind)
}

#[cfg(test)]
mod tests {
    use super::*;

    const GT: &str = "Car 0 1 -1.5 10 20 110 80 1.5 1.8 4.2 1.0 1.6 20.0 0.3\n";

    #[test]
    fn parses_gt_line() {
        let objs = parse_labels(GT, Path::new("a.txt"), LabelKind::GroundTruth).unwrap();
        assert_eq!(objs.len(), 1);
        let o = &objs[0];
        assert_eq!(o.name, "Car");
        assert_eq!(o.occluded, 1.0);
        assert_eq!(o.bbox, [10.0, 20.0, 110.0, 80.0]);
        assert_eq!((o.height, o.width, o.length), (1.5, 1.8, 4.2));
        assert_eq!(o.location, [1.0, 1.6, 20.0]);
        assert_eq!(o.rotation_y, 0.3);
        assert_eq!(o.bbox_height(), 60.0);
    }

    #[test]
    fn prediction_needs_score() {
        let err = parse_labels(GT, Path::new("p.txt"), LabelKind::Prediction).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("p.txt:1") && msg.contains("16"), "{msg}");
        let line = GT.trim_end().to_string() + " 0.9\n";
        let objs = parse_labels(&line, Path::new("p.txt"), LabelKind::Prediction).unwrap();
        assert_eq!(objs[0].score, 0.9);
    }

    #[test]
    fn bad_field_names_file_line_field() {
        let text = format!("{GT}Car 0 0 x 1 2 3 4 1 1 1 0 0 0 0\n");
        let err = parse_labels(&text, Path::new("g.txt"), LabelKind::GroundTruth).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("g.txt:2") && msg.contains("alpha"), "{msg}");
        let text = format!("{GT}Car 0 0 0 1 2 3 4 1 1 1 0 0 nan 0\n");
        let err = parse_labels(&text, Path::new("g.txt"), LabelKind::GroundTruth).unwrap_err();
        assert!(err.to_string().contains("location_z"), "{err}");
    }

    #[test]
    fn empty_blank_and_short_first_line() {
        let p = Path::new("e.txt");
        assert!(
            parse_labels("", p, LabelKind::Prediction)
                .unwrap()
                .is_empty()
        );
        assert!(
            parse_labels("\n", p, LabelKind::Prediction)
                .unwrap()
                .is_empty()
        );
        // Official quirk: a short first line makes the whole file empty.
        let text = format!("\n{GT}");
        assert!(
            parse_labels(&text, p, LabelKind::GroundTruth)
                .unwrap()
                .is_empty()
        );
        // Blank lines after the first are skipped.
        let text = format!("{GT}\n{GT}\n");
        assert_eq!(
            parse_labels(&text, p, LabelKind::GroundTruth)
                .unwrap()
                .len(),
            2
        );
    }

    #[test]
    fn wrong_field_count() {
        let err = parse_labels(
            "Car 0 0 0 1 2 3 4 1 1 1 0 0 0\n",
            Path::new("g.txt"),
            LabelKind::GroundTruth,
        )
        .unwrap_err();
        assert!(err.to_string().contains("found 14"), "{err}");
    }
}
