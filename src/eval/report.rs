//! AP numbers from the curves: the JSON (keyed like the golden `results.json` set objects)
//! and the tables printed on stdout.

use std::fmt::Write as _;

use serde_json::{Map, Value, json};

use super::kitti::{Class, DIFFICULTIES, Evaluation, Metric, Overlap, map_r11, map_r40};

/// Recall sampling of the AP.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sampling {
    /// 40 recall points (`get_mAP_R40`, the DAIR-V2X-I protocol).
    R40,
    /// 11 recall points (`get_mAP`).
    R11,
}

impl Sampling {
    /// Both samplings, R40 first.
    pub const ALL: [Sampling; 2] = [Sampling::R40, Sampling::R11];

    /// JSON key.
    pub fn key(self) -> &'static str {
        match self {
            Sampling::R40 => "R40",
            Sampling::R11 => "R11",
        }
    }
}

/// What an AP measures: one of the three overlaps, or the orientation (AOS on 2D matches).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ApKind {
    /// An overlap metric.
    Metric(Metric),
    /// Average orientation similarity (on the 2D matching).
    Aos,
}

impl ApKind {
    /// All kinds in JSON order.
    pub const ALL: [ApKind; 4] = [
        ApKind::Metric(Metric::Bbox),
        ApKind::Metric(Metric::Bev),
        ApKind::Metric(Metric::Box3d),
        ApKind::Aos,
    ];

    /// JSON key (`bbox`, `bev`, `3d`, `aos`).
    pub fn key(self) -> &'static str {
        match self {
            ApKind::Metric(m) => m.key(),
            ApKind::Aos => "aos",
        }
    }
}

/// The name of the key that holds `kitti_evaluation`'s return value in `results.json`.
pub const RETURN_VALUE_KEY: &str = "kitti_evaluation_return_value (Car_3D_moderate_strict R40)";

/// AP values of an [`Evaluation`].
#[derive(Debug, Clone)]
pub struct Report {
    /// The curves the APs come from.
    pub evaluation: Evaluation,
}

impl Report {
    /// Wraps an evaluation.
    pub fn new(evaluation: Evaluation) -> Self {
        Self { evaluation }
    }

    /// AP in percent, or `None` for AOS when it was not computed.
    pub fn ap(
        &self,
        sampling: Sampling,
        kind: ApKind,
        class: usize,
        difficulty: usize,
        overlap: Overlap,
    ) -> Option<f64> {
        let ev = &self.evaluation;
        let prec = match kind {
            ApKind::Metric(m) => ev.curve(m, class, difficulty, overlap).precision,
            ApKind::Aos => ev.curve(Metric::Bbox, class, difficulty, overlap).aos?,
        };
        Some(match sampling {
            Sampling::R40 => map_r40(&prec),
            Sampling::R11 => map_r11(&prec),
        })
    }

    /// Mean over the classes of a strict AP (the official `Overall` row).
    pub fn overall_strict(&self, sampling: Sampling, metric: Metric, difficulty: usize) -> f64 {
        let n = self.evaluation.classes.len();
        let sum: f64 = (0..n)
            .filter_map(|c| {
                self.ap(
                    sampling,
                    ApKind::Metric(metric),
                    c,
                    difficulty,
                    Overlap::Strict,
                )
            })
            .sum();
        sum / n as f64
    }

    /// `kitti_evaluation`'s return value: Car 3D moderate strict R40 (when Car is evaluated).
    pub fn car_3d_moderate_strict(&self) -> Option<f64> {
        let car = self
            .evaluation
            .classes
            .iter()
            .position(|&c| c == Class::Car)?;
        self.ap(
            Sampling::R40,
            ApKind::Metric(Metric::Box3d),
            car,
            1,
            Overlap::Strict,
        )
    }

    /// The JSON object, keyed like a set of the golden `results.json`:
    /// `[R40|R11][bbox|bev|3d|aos][class][easy|moderate|hard][strict|loose]`, plus
    /// `overall_strict_mean_over_classes` (more than one class), `num_frames` and the
    /// return value of `kitti_evaluation`. AP is in percent; a NaN AP is `null`.
    pub fn to_json(&self) -> Value {
        let ev = &self.evaluation;
        let mut root = Map::new();
        root.insert("num_frames".into(), json!(ev.num_frames));
        if let Some(v) = self.car_3d_moderate_strict() {
            root.insert(RETURN_VALUE_KEY.into(), json!(v));
        }
        for sampling in Sampling::ALL {
            let mut per_kind = Map::new();
            for kind in ApKind::ALL {
                if kind == ApKind::Aos && !ev.has_aos {
                    continue;
                }
                let mut per_class = Map::new();
                for (c, class) in ev.classes.iter().enumerate() {
                    let mut per_diff = Map::new();
                    for (d, diff) in DIFFICULTIES.iter().enumerate() {
                        let mut per_overlap = Map::new();
                        for o in Overlap::ALL {
                            let ap = self.ap(sampling, kind, c, d, o);
                            per_overlap.insert(o.key().into(), json!(ap));
                        }
                        per_diff.insert((*diff).into(), Value::Object(per_overlap));
                    }
                    per_class.insert(class.name().into(), Value::Object(per_diff));
                }
                per_kind.insert(kind.key().into(), Value::Object(per_class));
            }
            if ev.classes.len() > 1 {
                let mut overall = Map::new();
                for (d, diff) in DIFFICULTIES.iter().enumerate() {
                    for (metric, name) in [
                        (Metric::Box3d, "3D"),
                        (Metric::Bev, "BEV"),
                        (Metric::Bbox, "2D"),
                    ] {
                        let v = self.overall_strict(sampling, metric, d);
                        overall.insert(format!("{name}_{diff}"), json!(v));
                    }
                }
                per_kind.insert(
                    "overall_strict_mean_over_classes".into(),
                    Value::Object(overall),
                );
            }
            root.insert(sampling.key().into(), Value::Object(per_kind));
        }
        Value::Object(root)
    }

    /// The per-class tables in the official layout (one block per class and overlap set),
    /// for one sampling.
    pub fn format_tables(&self, sampling: Sampling) -> String {
        let ev = &self.evaluation;
        let mut out = String::new();
        for (c, class) in ev.classes.iter().enumerate() {
            for o in Overlap::ALL {
                let th = Metric::ALL.map(|m| o.min_overlap(m, *class));
                let _ = writeln!(
                    out,
                    "{class} AP|{s}@{:.2}, {:.2}, {:.2} ({o}):",
                    th[0],
                    th[1],
                    th[2],
                    class = class.name(),
                    s = sampling.key(),
                    o = o.key()
                );
                let _ = writeln!(out, "        {:>9} {:>9} {:>9}", "easy", "moderate", "hard");
                for kind in ApKind::ALL {
                    if kind == ApKind::Aos && !ev.has_aos {
                        continue;
                    }
                    let _ = write!(out, "  {:<5}", kind.key());
                    for d in 0..3 {
                        let ap = self.ap(sampling, kind, c, d, o).unwrap_or(f64::NAN);
                        let _ = write!(out, " {ap:>9.4}");
                    }
                    out.push('\n');
                }
            }
        }
        if ev.classes.len() > 1 {
            let _ = writeln!(
                out,
                "Overall (mean over classes, strict) AP|{}:",
                sampling.key()
            );
            let _ = writeln!(out, "        {:>9} {:>9} {:>9}", "easy", "moderate", "hard");
            for metric in Metric::ALL {
                let _ = write!(out, "  {:<5}", metric.key());
                for d in 0..3 {
                    let _ = write!(out, " {:>9.4}", self.overall_strict(sampling, metric, d));
                }
                out.push('\n');
            }
        }
        out
    }

    /// The BEVHeight paper's DAIR-V2X-I table: 3D AP|R40 at the loose overlaps
    /// (Car 0.5, Pedestrian 0.25, Cyclist 0.25), easy / moderate / hard per class.
    pub fn format_paper_table(&self) -> String {
        let ev = &self.evaluation;
        let mut out = String::from("3D AP|R40 (loose IoU, BEVHeight paper table)\n");
        let mut header = String::new();
        let mut sub = String::new();
        let mut row = String::new();
        for (c, class) in ev.classes.iter().enumerate() {
            let th = Overlap::Loose.min_overlap(Metric::Box3d, *class);
            let _ = write!(header, " | {:^23}", format!("{} @{th}", class.name()));
            let _ = write!(sub, " | {:>7} {:>7} {:>7}", "Easy", "Mod.", "Hard");
            row.push_str(" |");
            for d in 0..3 {
                let ap = self
                    .ap(
                        Sampling::R40,
                        ApKind::Metric(Metric::Box3d),
                        c,
                        d,
                        Overlap::Loose,
                    )
                    .unwrap_or(f64::NAN);
                let _ = write!(row, " {ap:>7.2}");
            }
        }
        let _ = writeln!(out, "{}", header.trim_start_matches(" | "));
        let _ = writeln!(out, "{}", sub.trim_start_matches(" | "));
        let _ = writeln!(out, "{}", row.trim_start_matches(" | "));
        out
    }
}
