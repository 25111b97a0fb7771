//! Where a piece of calibration came from, and which source wins.

use super::rejection::Rejection;

/// A source of intrinsics or extrinsics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Source {
    /// A calibration file (`calib::load`), given at start-up or reloaded.
    File,
    /// A `sensor_msgs/CameraInfo` message (intrinsics only).
    CameraInfo,
    /// The TF tree: road frame ← camera optical frame (extrinsics only).
    Tf,
    /// The `camera.pose.*` parameters set at runtime (extrinsics only).
    Parameters,
}

impl Source {
    /// The name used in parameters, diagnostics and logs.
    pub fn name(self) -> &'static str {
        match self {
            Self::File => "file",
            Self::CameraInfo => "camera_info",
            Self::Tf => "tf",
            Self::Parameters => "parameters",
        }
    }

    /// Parses a source name.
    pub fn from_name(name: &str) -> Option<Self> {
        match name.trim() {
            "file" => Some(Self::File),
            "camera_info" => Some(Self::CameraInfo),
            "tf" => Some(Self::Tf),
            "parameters" => Some(Self::Parameters),
            _ => None,
        }
    }

    /// True when the source can provide intrinsics.
    pub fn gives_intrinsics(self) -> bool {
        matches!(self, Self::File | Self::CameraInfo)
    }

    /// True when the source can provide extrinsics.
    pub fn gives_extrinsics(self) -> bool {
        matches!(self, Self::File | Self::Tf | Self::Parameters)
    }
}

/// Which source wins, highest first, separately for intrinsics and extrinsics.
///
/// Default:
/// - intrinsics: `camera_info` > `file` — the live driver knows the current lens and
///   resolution; the file is the fallback until the first CameraInfo arrives;
/// - extrinsics: `parameters` > `tf` > `file` — a pose an operator sets at runtime is a
///   deliberate override of the TF tree; TF (a surveyed or auto-calibrated tree) overrides the
///   file given at start-up.
///
/// Every source keeps its own latest validated value, so when a higher source is cleared
/// ([`crate::live::CalibrationStore::clear_extrinsics`]) the next one takes over at once. A
/// source left out of a list is still validated and stored but never used.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Precedence {
    /// Intrinsics sources, highest first.
    pub intrinsics: Vec<Source>,
    /// Extrinsics sources, highest first.
    pub extrinsics: Vec<Source>,
}

impl Default for Precedence {
    fn default() -> Self {
        Self {
            intrinsics: vec![Source::CameraInfo, Source::File],
            extrinsics: vec![Source::Parameters, Source::Tf, Source::File],
        }
    }
}

impl Precedence {
    /// Precedence from lists of names (the `calibration.precedence.*` parameters).
    pub fn from_names(intrinsics: &[&str], extrinsics: &[&str]) -> Result<Self, Rejection> {
        Ok(Self {
            intrinsics: parse_list("intrinsics", intrinsics, Source::gives_intrinsics)?,
            extrinsics: parse_list("extrinsics", extrinsics, Source::gives_extrinsics)?,
        })
    }

    /// Rank of a source for intrinsics (0 = highest), `None` if unused.
    pub fn intrinsics_rank(&self, source: Source) -> Option<usize> {
        self.intrinsics.iter().position(|s| *s == source)
    }

    /// Rank of a source for extrinsics (0 = highest), `None` if unused.
    pub fn extrinsics_rank(&self, source: Source) -> Option<usize> {
        self.extrinsics.iter().position(|s| *s == source)
    }
}

fn parse_list(
    kind: &str,
    names: &[&str],
    allowed: fn(Source) -> bool,
) -> Result<Vec<Source>, Rejection> {
    let mut out = Vec::new();
    for name in names {
        let source = Source::from_name(name)
            .filter(|s| allowed(*s))
            .ok_or_else(|| {
                Rejection::new(
                    "precedence_invalid",
                    format!(
                        "calibration.precedence.{kind}: `{name}` is not a {kind} source (use {})",
                        if kind == "intrinsics" {
                            "camera_info, file"
                        } else {
                            "parameters, tf, file"
                        }
                    ),
                )
            })?;
        if out.contains(&source) {
            return Err(Rejection::new(
                "precedence_invalid",
                format!("calibration.precedence.{kind}: `{name}` is listed twice"),
            ));
        }
        out.push(source);
    }
    if out.is_empty() {
        return Err(Rejection::new(
            "precedence_invalid",
            format!("calibration.precedence.{kind} is empty: list at least one source"),
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_lists_are_checked() {
        for s in [
            Source::File,
            Source::CameraInfo,
            Source::Tf,
            Source::Parameters,
        ] {
            assert_eq!(Source::from_name(s.name()), Some(s));
        }
        let p = Precedence::from_names(&["camera_info", "file"], &["tf", "parameters"]).unwrap();
        assert_eq!(p.extrinsics_rank(Source::Tf), Some(0));
        assert_eq!(p.extrinsics_rank(Source::File), None);
        for (i, e) in [
            (vec!["tf"], vec!["tf"]),
            (vec!["file"], vec!["camera_info"]),
            (vec!["file"], vec!["tf", "tf"]),
            (vec![], vec!["tf"]),
        ] {
            let err = Precedence::from_names(&i, &e).unwrap_err();
            assert_eq!(err.cause, "precedence_invalid");
        }
    }
}
