//! [`TfBuffer`]: static and dynamic transforms, looked up by chaining through the tree.
//!
//! Semantics follow tf2: each child frame has one parent per sample; `/tf_static` transforms
//! are valid at every time; `/tf` transforms are kept for [`TfBuffer::cache_ns`] (default
//! 10 s) behind the newest sample of their frame and interpolated (translation linearly,
//! rotation by slerp) between the neighbours of the requested stamp. A stamp beyond the newest
//! (or before the oldest) sample by at most [`TfBuffer::tolerance_ns`] takes that sample;
//! further out is an extrapolation error. Stamp 0 means "latest": the newest time every
//! dynamic edge of the chain has data for (tf2's latest common time).

use std::collections::{HashMap, VecDeque};

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

/// Largest accepted `|‖q‖² − 1|` of a received quaternion (tf2's
/// `QUATERNION_NORMALIZATION_TOLERANCE`); accepted quaternions are normalised.
pub const QUATERNION_TOLERANCE: f64 = 1e-2;

/// Longest parent chain followed before a lookup reports a loop.
const MAX_DEPTH: usize = 64;

/// One `geometry_msgs/TransformStamped`: `parent ← child` (maps child coordinates to parent
/// coordinates).
#[derive(Debug, Clone, PartialEq)]
pub struct StampedTransform {
    /// `header.frame_id`.
    pub parent: String,
    /// `child_frame_id`.
    pub child: String,
    /// `header.stamp` in nanoseconds.
    pub stamp_ns: i64,
    /// `transform.translation` (x, y, z), metres.
    pub translation: [f64; 3],
    /// `transform.rotation` (x, y, z, w).
    pub rotation: [f64; 4],
}

/// A refused transform or a failed lookup; [`TfError::cause`] is the diagnostics key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TfError {
    /// `header.frame_id` or `child_frame_id` is empty.
    #[error("transform {parent:?} ← {child:?}: frame ids must not be empty")]
    EmptyFrameId {
        /// Parent as received.
        parent: String,
        /// Child as received.
        child: String,
    },
    /// Parent and child are the same frame.
    #[error("transform {frame} ← {frame}: a frame cannot be its own parent")]
    SelfTransform {
        /// The frame.
        frame: String,
    },
    /// A translation or rotation component is NaN or infinite.
    #[error("transform {parent} ← {child}: {field} is not finite ({values:?})")]
    NotFinite {
        /// Parent frame.
        parent: String,
        /// Child frame.
        child: String,
        /// `translation` or `rotation`.
        field: &'static str,
        /// The offending values.
        values: Vec<f64>,
    },
    /// The rotation is not a unit quaternion.
    #[error(
        "transform {parent} ← {child}: rotation has ‖q‖² = {norm2:.6}, not 1 ± \
         {QUATERNION_TOLERANCE}; publish a normalised quaternion (x, y, z, w)"
    )]
    NonUnitQuaternion {
        /// Parent frame.
        parent: String,
        /// Child frame.
        child: String,
        /// `‖q‖²`.
        norm2: f64,
    },
    /// A dynamic sample older than the kept history.
    #[error(
        "transform {parent} ← {child} at {stamp_ns} ns is older than the kept history (from \
         {oldest_ns} ns); check the publisher's clock"
    )]
    OldData {
        /// Parent frame.
        parent: String,
        /// Child frame.
        child: String,
        /// The sample's stamp.
        stamp_ns: i64,
        /// Oldest stamp still accepted.
        oldest_ns: i64,
    },
    /// A dynamic transform for a frame that `/tf_static` defines.
    #[error(
        "frame {child} is static (from /tf_static); the dynamic transform from {parent} is \
         ignored — publish it on one topic only"
    )]
    StaticConflict {
        /// Parent frame of the dynamic transform.
        parent: String,
        /// The static child frame.
        child: String,
    },
    /// A lookup named a frame no transform mentions.
    #[error("frame {frame} does not exist in the TF tree (yet)")]
    UnknownFrame {
        /// The frame.
        frame: String,
    },
    /// The two frames are in different trees.
    #[error("frames {target} and {source_frame} are not connected in the TF tree")]
    NotConnected {
        /// Target frame.
        target: String,
        /// Source frame.
        source_frame: String,
    },
    /// No data for an edge at the requested stamp.
    #[error(
        "transform {parent} ← {child} at {stamp_ns} ns would need extrapolation: data from \
         {earliest_ns} to {latest_ns} ns"
    )]
    Extrapolation {
        /// Parent frame.
        parent: String,
        /// Child frame.
        child: String,
        /// Requested stamp.
        stamp_ns: i64,
        /// Oldest kept sample.
        earliest_ns: i64,
        /// Newest kept sample.
        latest_ns: i64,
    },
    /// Following parents never reached a root.
    #[error("the TF tree has a loop through frame {frame}")]
    Loop {
        /// A frame on the loop.
        frame: String,
    },
}

impl TfError {
    /// Stable diagnostics key.
    pub fn cause(&self) -> &'static str {
        match self {
            Self::EmptyFrameId { .. } => "tf_empty_frame_id",
            Self::SelfTransform { .. } => "tf_self_transform",
            Self::NotFinite { .. } => "tf_not_finite",
            Self::NonUnitQuaternion { .. } => "tf_non_unit_quaternion",
            Self::OldData { .. } => "tf_old_data",
            Self::StaticConflict { .. } => "tf_static_conflict",
            Self::UnknownFrame { .. } => "tf_unknown_frame",
            Self::NotConnected { .. } => "tf_not_connected",
            Self::Extrapolation { .. } => "tf_extrapolation",
            Self::Loop { .. } => "tf_loop",
        }
    }
}

#[derive(Debug, Clone)]
struct Sample {
    parent: String,
    stamp_ns: i64,
    transform: Isometry3<f64>,
}

#[derive(Debug, Clone)]
enum Entry {
    Static(Sample),
    Dynamic(VecDeque<Sample>),
}

/// A TF buffer: the transforms received on `/tf` and `/tf_static`.
#[derive(Debug, Clone)]
pub struct TfBuffer {
    frames: HashMap<String, Entry>,
    cache_ns: i64,
    tolerance_ns: i64,
}

impl Default for TfBuffer {
    fn default() -> Self {
        Self::new(10_000_000_000, 100_000_000)
    }
}

fn strip(id: &str) -> &str {
    id.trim().trim_start_matches('/')
}

impl TfBuffer {
    /// A buffer keeping `cache_ns` of dynamic history per frame and accepting stamps up to
    /// `tolerance_ns` outside a frame's data. Default: 10 s and 100 ms.
    pub fn new(cache_ns: i64, tolerance_ns: i64) -> Self {
        Self {
            frames: HashMap::new(),
            cache_ns: cache_ns.max(0),
            tolerance_ns: tolerance_ns.max(0),
        }
    }

    /// Dynamic history kept per frame, nanoseconds.
    pub fn cache_ns(&self) -> i64 {
        self.cache_ns
    }

    /// Stamp tolerance at either end of a frame's data, nanoseconds.
    pub fn tolerance_ns(&self) -> i64 {
        self.tolerance_ns
    }

    /// Adds a transform from `/tf` (`is_static = false`) or `/tf_static` (`true`).
    ///
    /// A static transform replaces whatever its child had (a late static wins); a dynamic one
    /// for a static child is refused. Leading `/` of frame ids are ignored (tf2 does the same).
    pub fn set_transform(&mut self, t: &StampedTransform, is_static: bool) -> Result<(), TfError> {
        let (parent, child) = (strip(&t.parent), strip(&t.child));
        if parent.is_empty() || child.is_empty() {
            return Err(TfError::EmptyFrameId {
                parent: t.parent.clone(),
                child: t.child.clone(),
            });
        }
        if parent == child {
            return Err(TfError::SelfTransform {
                frame: child.to_owned(),
            });
        }
        let names = || (parent.to_owned(), child.to_owned());
        for (field, values) in [
            ("translation", &t.translation[..]),
            ("rotation", &t.rotation[..]),
        ] {
            if values.iter().any(|v| !v.is_finite()) {
                let (parent, child) = names();
                return Err(TfError::NotFinite {
                    parent,
                    child,
                    field,
                    values: values.to_vec(),
                });
            }
        }
        let [x, y, z, w] = t.rotation;
        let q = Quaternion::new(w, x, y, z);
        let norm2 = q.norm_squared();
        if (norm2 - 1.0).abs() > QUATERNION_TOLERANCE {
            let (parent, child) = names();
            return Err(TfError::NonUnitQuaternion {
                parent,
                child,
                norm2,
            });
        }
        let sample = Sample {
            parent: parent.to_owned(),
            stamp_ns: t.stamp_ns,
            transform: Isometry3::from_parts(
                Translation3::from(Vector3::from(t.translation)),
                UnitQuaternion::from_quaternion(q),
            ),
        };
        if is_static {
            self.frames.insert(child.to_owned(), Entry::Static(sample));
            return Ok(());
        }
        let entry = self
            .frames
            .entry(child.to_owned())
            .or_insert_with(|| Entry::Dynamic(VecDeque::new()));
        let history = match entry {
            Entry::Static(_) => {
                let (parent, child) = names();
                return Err(TfError::StaticConflict { parent, child });
            }
            Entry::Dynamic(h) => h,
        };
        let newest = history.back().map_or(i64::MIN, |s| s.stamp_ns);
        let oldest_ns = newest.saturating_sub(self.cache_ns);
        if t.stamp_ns < oldest_ns {
            let (parent, child) = names();
            return Err(TfError::OldData {
                parent,
                child,
                stamp_ns: t.stamp_ns,
                oldest_ns,
            });
        }
        // Sorted by stamp; an equal stamp replaces the sample.
        let at = history.partition_point(|s| s.stamp_ns < t.stamp_ns);
        if history.get(at).is_some_and(|s| s.stamp_ns == t.stamp_ns) {
            history[at] = sample;
        } else {
            history.insert(at, sample);
        }
        let newest = history.back().map_or(t.stamp_ns, |s| s.stamp_ns);
        let keep_from = newest.saturating_sub(self.cache_ns);
        while history.front().is_some_and(|s| s.stamp_ns < keep_from) {
            history.pop_front();
        }
        Ok(())
    }

    /// True when some transform names the frame (as child or parent).
    pub fn has_frame(&self, frame: &str) -> bool {
        let frame = strip(frame);
        self.frames.contains_key(frame)
            || self.frames.values().any(|e| match e {
                Entry::Static(s) => s.parent == frame,
                Entry::Dynamic(h) => h.iter().any(|s| s.parent == frame),
            })
    }

    /// The transform `target ← source` at `stamp_ns` (0 = latest): maps source coordinates to
    /// target coordinates. For the camera: `lookup(road_frame, camera_optical_frame, stamp)` is
    /// the camera-to-road extrinsics.
    pub fn lookup(
        &self,
        target: &str,
        source: &str,
        stamp_ns: i64,
    ) -> Result<Isometry3<f64>, TfError> {
        let Some(path) = self.path(target, source, stamp_ns)? else {
            return Ok(Isometry3::identity());
        };
        let stamp = if stamp_ns == 0 {
            self.latest_common(&path.edges())
        } else {
            stamp_ns
        };
        let mut anc_from_source = Isometry3::identity();
        for frame in path.source_side() {
            anc_from_source = self.edge(frame, stamp)?.transform * anc_from_source;
        }
        let mut anc_from_target = Isometry3::identity();
        for frame in path.target_side() {
            anc_from_target = self.edge(frame, stamp)?.transform * anc_from_target;
        }
        Ok(anc_from_target.inverse() * anc_from_source)
    }

    /// The newest stamp the chain `target ← source` has data for near `stamp_ns`: tf2's
    /// latest common time of its dynamic edges, or `None` when every edge is static (the
    /// chain holds at any stamp). A frame stamped later than this would be looked up on
    /// older data, so a node waits for TF to reach the frame's stamp.
    ///
    /// # Errors
    /// As [`Self::lookup`]: unknown frames, no common ancestor, a loop.
    pub fn latest_time(
        &self,
        target: &str,
        source: &str,
        stamp_ns: i64,
    ) -> Result<Option<i64>, TfError> {
        let Some(path) = self.path(target, source, stamp_ns)? else {
            return Ok(None);
        };
        let edges = path.edges();
        let dynamic = edges
            .iter()
            .any(|f| matches!(self.frames.get(*f), Some(Entry::Dynamic(_))));
        Ok(dynamic.then(|| self.latest_common(&edges)))
    }

    /// The frames from `source` and from `target` up to (not including) their common
    /// ancestor near `stamp_ns`; `None` when `target == source`.
    fn path(&self, target: &str, source: &str, stamp_ns: i64) -> Result<Option<Path>, TfError> {
        let (target, source) = (strip(target), strip(source));
        for frame in [target, source] {
            if !self.has_frame(frame) {
                return Err(TfError::UnknownFrame {
                    frame: frame.to_owned(),
                });
            }
        }
        if target == source {
            return Ok(None);
        }
        let up_source = self.ancestors(source, stamp_ns)?;
        let up_target = self.ancestors(target, stamp_ns)?;
        // The common ancestor: the first frame of the target's chain also on the source's.
        let Some((ti, si)) = up_target
            .iter()
            .enumerate()
            .find_map(|(ti, f)| up_source.iter().position(|g| g == f).map(|si| (ti, si)))
        else {
            return Err(TfError::NotConnected {
                target: target.to_owned(),
                source_frame: source.to_owned(),
            });
        };
        Ok(Some(Path {
            up_source,
            si,
            up_target,
            ti,
        }))
    }

    /// The chain of frames from `frame` up to its root, `frame` first.
    fn ancestors(&self, frame: &str, stamp_ns: i64) -> Result<Vec<String>, TfError> {
        let mut chain = vec![frame.to_owned()];
        let mut current = frame.to_owned();
        while let Some(parent) = self.parent_of(&current, stamp_ns) {
            if chain.len() > MAX_DEPTH || chain.contains(&parent) {
                return Err(TfError::Loop { frame: parent });
            }
            chain.push(parent.clone());
            current = parent;
        }
        Ok(chain)
    }

    /// The parent of a frame near a stamp (the sample at or before it, else the first).
    fn parent_of(&self, frame: &str, stamp_ns: i64) -> Option<String> {
        match self.frames.get(frame)? {
            Entry::Static(s) => Some(s.parent.clone()),
            Entry::Dynamic(h) => {
                let at = h.partition_point(|s| s.stamp_ns <= stamp_ns || stamp_ns == 0);
                h.get(at.saturating_sub(1)).map(|s| s.parent.clone())
            }
        }
    }

    /// tf2's latest common time: the smallest newest-stamp of the dynamic edges (0 if none).
    fn latest_common(&self, frames: &[&str]) -> i64 {
        frames
            .iter()
            .filter_map(|f| match self.frames.get(*f) {
                Some(Entry::Dynamic(h)) => h.back().map(|s| s.stamp_ns),
                _ => None,
            })
            .min()
            .unwrap_or(0)
    }

    /// The transform parent ← frame at a stamp.
    fn edge(&self, frame: &str, stamp_ns: i64) -> Result<Sample, TfError> {
        let Some(entry) = self.frames.get(frame) else {
            return Err(TfError::UnknownFrame {
                frame: frame.to_owned(),
            });
        };
        let history = match entry {
            Entry::Static(s) => return Ok(s.clone()),
            Entry::Dynamic(h) => h,
        };
        let (Some(first), Some(last)) = (history.front(), history.back()) else {
            return Err(TfError::UnknownFrame {
                frame: frame.to_owned(),
            });
        };
        if stamp_ns >= last.stamp_ns {
            if stamp_ns - last.stamp_ns <= self.tolerance_ns || stamp_ns == 0 {
                return Ok(last.clone());
            }
        } else if stamp_ns <= first.stamp_ns {
            if first.stamp_ns - stamp_ns <= self.tolerance_ns {
                return Ok(first.clone());
            }
        } else {
            let i = history.partition_point(|s| s.stamp_ns <= stamp_ns);
            let (a, b) = (&history[i - 1], &history[i]);
            if a.parent != b.parent {
                return Ok(a.clone());
            }
            let r = (stamp_ns - a.stamp_ns) as f64 / (b.stamp_ns - a.stamp_ns) as f64;
            return Ok(Sample {
                parent: a.parent.clone(),
                stamp_ns,
                transform: interpolate(&a.transform, &b.transform, r),
            });
        }
        Err(TfError::Extrapolation {
            parent: last.parent.clone(),
            child: frame.to_owned(),
            stamp_ns,
            earliest_ns: first.stamp_ns,
            latest_ns: last.stamp_ns,
        })
    }
}

/// Two chains up to their common ancestor (at `si` on the source's, `ti` on the target's).
struct Path {
    up_source: Vec<String>,
    si: usize,
    up_target: Vec<String>,
    ti: usize,
}

impl Path {
    fn source_side(&self) -> &[String] {
        &self.up_source[..self.si]
    }

    fn target_side(&self) -> &[String] {
        &self.up_target[..self.ti]
    }

    fn edges(&self) -> Vec<&str> {
        self.source_side()
            .iter()
            .chain(self.target_side())
            .map(String::as_str)
            .collect()
    }
}

/// Linear translation and slerp rotation between two transforms, `r ∈ [0, 1]`.
pub fn interpolate(a: &Isometry3<f64>, b: &Isometry3<f64>, r: f64) -> Isometry3<f64> {
    let t = a.translation.vector.lerp(&b.translation.vector, r);
    let q = a
        .rotation
        .try_slerp(&b.rotation, r, 1e-12)
        .unwrap_or(a.rotation);
    Isometry3::from_parts(Translation3::from(t), q)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tf(parent: &str, child: &str, stamp_ns: i64, t: [f64; 3], q: [f64; 4]) -> StampedTransform {
        StampedTransform {
            parent: parent.into(),
            child: child.into(),
            stamp_ns,
            translation: t,
            rotation: q,
        }
    }

    #[test]
    fn latest_time_is_the_dynamic_edges_newest_common_stamp() {
        let id = [0.0, 0.0, 0.0, 1.0];
        let mut buf = TfBuffer::default();
        buf.set_transform(&tf("road", "pole", 0, [0.0, 0.0, 6.0], id), true)
            .unwrap();
        buf.set_transform(&tf("pole", "cam", 0, [0.1, 0.0, 0.0], id), true)
            .unwrap();
        assert_eq!(
            buf.latest_time("road", "cam", 0).unwrap(),
            None,
            "static only"
        );
        assert_eq!(buf.latest_time("cam", "cam", 0).unwrap(), None);
        buf.set_transform(&tf("cam", "optical", 100, [0.0; 3], id), false)
            .unwrap();
        buf.set_transform(&tf("cam", "optical", 200, [0.0; 3], id), false)
            .unwrap();
        buf.set_transform(&tf("road", "map", 150, [0.0; 3], id), false)
            .unwrap();
        assert_eq!(buf.latest_time("road", "optical", 0).unwrap(), Some(200));
        assert_eq!(buf.latest_time("map", "optical", 180).unwrap(), Some(150));
        assert!(matches!(
            buf.latest_time("road", "nowhere", 0),
            Err(TfError::UnknownFrame { .. })
        ));
    }

    #[test]
    fn refusals_have_causes() {
        let mut buf = TfBuffer::default();
        let id = [0.0, 0.0, 0.0, 1.0];
        let cause = |b: &mut TfBuffer, t: StampedTransform, s: bool| {
            b.set_transform(&t, s).unwrap_err().cause()
        };
        assert_eq!(
            cause(&mut buf, tf("", "a", 1, [0.0; 3], id), false),
            "tf_empty_frame_id"
        );
        assert_eq!(
            cause(&mut buf, tf("a", "/a", 1, [0.0; 3], id), false),
            "tf_self_transform"
        );
        assert_eq!(
            cause(&mut buf, tf("a", "b", 1, [f64::NAN, 0.0, 0.0], id), false),
            "tf_not_finite"
        );
        assert_eq!(
            cause(
                &mut buf,
                tf("a", "b", 1, [0.0; 3], [0.0, 0.0, 0.0, 1.1]),
                false
            ),
            "tf_non_unit_quaternion"
        );
        buf.set_transform(&tf("a", "b", 20_000_000_000, [0.0; 3], id), false)
            .unwrap();
        assert_eq!(
            cause(&mut buf, tf("a", "b", 1, [0.0; 3], id), false),
            "tf_old_data"
        );
        buf.set_transform(&tf("a", "s", 0, [0.0; 3], id), true)
            .unwrap();
        assert_eq!(
            cause(&mut buf, tf("a", "s", 5, [0.0; 3], id), false),
            "tf_static_conflict"
        );
    }

    #[test]
    fn history_is_bounded() {
        let mut buf = TfBuffer::new(1_000, 0);
        let id = [0.0, 0.0, 0.0, 1.0];
        for s in (0..=5_000).step_by(100) {
            buf.set_transform(&tf("a", "b", s, [s as f64, 0.0, 0.0], id), false)
                .unwrap();
        }
        let Some(Entry::Dynamic(h)) = buf.frames.get("b") else {
            panic!("b is dynamic")
        };
        assert_eq!(h.len(), 11);
        assert_eq!(h.front().map(|s| s.stamp_ns), Some(4_000));
        assert_eq!(
            buf.lookup("a", "b", 3_000).unwrap_err().cause(),
            "tf_extrapolation"
        );
    }
}
