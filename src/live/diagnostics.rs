//! [`Diagnostics`]: what the node reports on `/diagnostics`, accumulated without a clock.
//!
//! Every method takes the current time, so the accumulator is deterministic and testable; the
//! node passes its clock. [`Diagnostics::report`] produces a plain level + message + key/value
//! list that maps 1:1 onto `diagnostic_msgs/DiagnosticStatus`.

use std::collections::{BTreeMap, VecDeque};

use super::store::StoreStatus;

/// `diagnostic_msgs/DiagnosticStatus` levels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    /// `OK = 0`.
    Ok = 0,
    /// `WARN = 1`.
    Warn = 1,
    /// `ERROR = 2`.
    Error = 2,
    /// `STALE = 3`.
    Stale = 3,
}

/// One diagnostics status: level, message and key/value pairs.
#[derive(Debug, Clone, PartialEq)]
pub struct DiagnosticReport {
    /// Severity.
    pub level: Level,
    /// One-line summary.
    pub message: String,
    /// `KeyValue` pairs, in a stable order.
    pub values: Vec<(String, String)>,
}

impl DiagnosticReport {
    /// The value of a key, if present.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.values
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
}

/// Running counters and windows of the node's health.
#[derive(Debug, Clone)]
pub struct Diagnostics {
    window_ns: i64,
    latency_samples: usize,
    inputs: VecDeque<i64>,
    inputs_total: u64,
    processed_total: u64,
    latencies: VecDeque<i64>,
    drops: BTreeMap<&'static str, u64>,
    malformed: BTreeMap<&'static str, u64>,
    not_at_stamp: BTreeMap<&'static str, u64>,
    recent_problems: VecDeque<i64>,
    calibration: Option<StoreStatus>,
    qos_mismatch: BTreeMap<String, String>,
}

impl Diagnostics {
    /// An accumulator with a rate window (`window_ns`, e.g. 5 s) and the number of latency
    /// samples kept for the percentiles (e.g. 200).
    pub fn new(window_ns: i64, latency_samples: usize) -> Self {
        Self {
            window_ns: window_ns.max(1),
            latency_samples: latency_samples.max(1),
            inputs: VecDeque::new(),
            inputs_total: 0,
            processed_total: 0,
            latencies: VecDeque::new(),
            drops: BTreeMap::new(),
            malformed: BTreeMap::new(),
            not_at_stamp: BTreeMap::new(),
            recent_problems: VecDeque::new(),
            calibration: None,
            qos_mismatch: BTreeMap::new(),
        }
    }

    fn expire(&mut self, now_ns: i64) {
        let from = now_ns.saturating_sub(self.window_ns);
        while self.inputs.front().is_some_and(|t| *t < from) {
            self.inputs.pop_front();
        }
        while self.recent_problems.front().is_some_and(|t| *t < from) {
            self.recent_problems.pop_front();
        }
    }

    /// An input frame arrived (received time).
    pub fn record_input(&mut self, now_ns: i64) {
        self.inputs.push_back(now_ns);
        self.inputs_total += 1;
        self.expire(now_ns);
    }

    /// A frame was dropped (a [`crate::live::DropCause`] name or any other stable key).
    pub fn record_drop(&mut self, cause: &'static str) {
        *self.drops.entry(cause).or_default() += 1;
    }

    /// Sets a drop counter to an absolute value (e.g. from [`crate::live::LatestSlot::drops`]).
    pub fn set_drops(&mut self, cause: &'static str, count: u64) {
        self.drops.insert(cause, count);
    }

    /// A malformed input was refused (a `FrameError`, `TfError` or `Rejection` cause).
    pub fn record_malformed(&mut self, cause: &'static str, now_ns: i64) {
        *self.malformed.entry(cause).or_default() += 1;
        self.recent_problems.push_back(now_ns);
        self.expire(now_ns);
    }

    /// A frame ran with the newest calibration instead of its stamp's, because `what` (its
    /// `camera_info`, TF or geometry rebuild) did not come within the sync timeout.
    pub fn record_calibration_not_at_stamp(&mut self, what: &'static str) {
        *self.not_at_stamp.entry(what).or_default() += 1;
    }

    /// A frame was processed end to end with this latency (stamp → detections published).
    pub fn record_latency(&mut self, latency_ns: i64) {
        self.processed_total += 1;
        self.latencies.push_back(latency_ns);
        while self.latencies.len() > self.latency_samples {
            self.latencies.pop_front();
        }
    }

    /// The calibration store's state (generation, sources, what it waits for).
    pub fn set_calibration(&mut self, status: StoreStatus) {
        self.calibration = Some(status);
    }

    /// Marks a topic's QoS as incompatible with its peers (`detail`), or clears it (`None`).
    pub fn set_qos_mismatch(&mut self, topic: &str, detail: Option<String>) {
        match detail {
            Some(d) => self.qos_mismatch.insert(topic.to_owned(), d),
            None => self.qos_mismatch.remove(topic),
        };
    }

    /// Input rate over the window, Hz (0 with fewer than two inputs).
    pub fn input_rate_hz(&mut self, now_ns: i64) -> f64 {
        self.expire(now_ns);
        match (self.inputs.front(), self.inputs.back()) {
            (Some(a), Some(b)) if b > a => (self.inputs.len() - 1) as f64 * 1e9 / (b - a) as f64,
            _ => 0.0,
        }
    }

    /// Latency percentile `p ∈ [0, 100]` over the kept samples, nanoseconds (nearest rank).
    pub fn latency_percentile_ns(&self, p: f64) -> Option<i64> {
        if self.latencies.is_empty() {
            return None;
        }
        let mut sorted: Vec<i64> = self.latencies.iter().copied().collect();
        sorted.sort_unstable();
        let rank = ((p.clamp(0.0, 100.0) / 100.0) * sorted.len() as f64).ceil() as usize;
        sorted.get(rank.saturating_sub(1)).copied()
    }

    /// What the node waits for before it can produce detections.
    pub fn waiting_for(&mut self, now_ns: i64) -> Vec<String> {
        let mut out: Vec<String> = match &self.calibration {
            Some(s) => s.waiting_for.iter().map(|w| (*w).to_owned()).collect(),
            None => vec!["calibration status".to_owned()],
        };
        self.expire(now_ns);
        if self.inputs.is_empty() {
            out.push("images (none in the window)".to_owned());
        }
        out
    }

    /// The status to publish now.
    ///
    /// Level: `ERROR` while waiting for calibration or images; `WARN` with a QoS mismatch,
    /// malformed inputs in the window or a failed geometry build; else `OK`.
    pub fn report(&mut self, now_ns: i64) -> DiagnosticReport {
        let rate = self.input_rate_hz(now_ns);
        let waiting = self.waiting_for(now_ns);
        let mut values: Vec<(String, String)> = Vec::new();
        let mut put = |k: &str, v: String| values.push((k.to_owned(), v));
        put("input_rate_hz", format!("{rate:.2}"));
        put("frames_received", self.inputs_total.to_string());
        put("frames_processed", self.processed_total.to_string());
        let ms = |p: f64| {
            self.latency_percentile_ns(p)
                .map_or_else(|| "n/a".to_owned(), |v| format!("{:.1}", v as f64 / 1e6))
        };
        put("latency_p50_ms", ms(50.0));
        put("latency_p95_ms", ms(95.0));
        for (cause, n) in &self.drops {
            put(&format!("dropped.{cause}"), n.to_string());
        }
        for (cause, n) in &self.malformed {
            put(&format!("malformed.{cause}"), n.to_string());
        }
        for (what, n) in &self.not_at_stamp {
            put(&format!("calibration_not_at_stamp.{what}"), n.to_string());
        }
        let mut build_error = None;
        if let Some(s) = &self.calibration {
            put("calibration_generation", s.generation.to_string());
            put(
                "calibration_published_generation",
                s.published_generation
                    .map_or_else(|| "none".to_owned(), |g| g.to_string()),
            );
            let name = |s: Option<crate::live::Source>| s.map_or("none", |s| s.name()).to_owned();
            put("intrinsics_source", name(s.intrinsics_source));
            put("extrinsics_source", name(s.extrinsics_source));
            for (cause, n) in &s.rejected {
                put(&format!("calibration_rejected.{cause}"), n.to_string());
            }
            if let Some((g, e)) = &s.last_build_error {
                put("geometry_build_error", format!("generation {g}: {e}"));
                build_error = Some(e.clone());
            }
        }
        put(
            "waiting_for",
            if waiting.is_empty() {
                "nothing".to_owned()
            } else {
                waiting.join("; ")
            },
        );
        put("qos_mismatch", (!self.qos_mismatch.is_empty()).to_string());
        for (topic, detail) in &self.qos_mismatch {
            put(&format!("qos_mismatch.{topic}"), detail.clone());
        }
        let (level, message) = if !waiting.is_empty() {
            (Level::Error, format!("waiting for {}", waiting.join("; ")))
        } else if !self.qos_mismatch.is_empty() {
            let topics: Vec<&str> = self.qos_mismatch.keys().map(String::as_str).collect();
            (
                Level::Warn,
                format!("QoS mismatch on {}", topics.join(", ")),
            )
        } else if let Some(e) = build_error {
            (Level::Warn, format!("geometry rebuild failed: {e}"))
        } else if !self.recent_problems.is_empty() {
            (
                Level::Warn,
                format!(
                    "{} malformed inputs in the window",
                    self.recent_problems.len()
                ),
            )
        } else {
            (Level::Ok, format!("running at {rate:.1} Hz"))
        };
        DiagnosticReport {
            level,
            message,
            values,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: i64 = 1_000_000_000;

    #[test]
    fn rate_and_percentiles_over_the_window() {
        let mut d = Diagnostics::new(5 * S, 100);
        for i in 0..=50 {
            d.record_input(i * S / 10); // 10 Hz for 5 s
        }
        assert!((d.input_rate_hz(5 * S) - 10.0).abs() < 1e-9);
        assert_eq!(d.input_rate_hz(20 * S), 0.0, "inputs age out of the window");
        for ms in 1..=100 {
            d.record_latency(ms * 1_000_000);
        }
        assert_eq!(d.latency_percentile_ns(50.0), Some(50_000_000));
        assert_eq!(d.latency_percentile_ns(95.0), Some(95_000_000));
        d.record_latency(1_000_000_000);
        assert_eq!(d.latency_percentile_ns(100.0), Some(1_000_000_000));
        assert_eq!(
            d.latency_percentile_ns(1.0),
            Some(2_000_000),
            "oldest sample evicted"
        );
    }

    #[test]
    fn level_follows_the_worst_condition() {
        let mut d = Diagnostics::new(5 * S, 10);
        let r = d.report(0);
        assert_eq!(r.level, Level::Error);
        assert!(r.message.contains("calibration status"), "{}", r.message);
        d.set_calibration(StoreStatus {
            generation: 3,
            published_generation: Some(3),
            intrinsics_source: Some(crate::live::Source::CameraInfo),
            extrinsics_source: Some(crate::live::Source::Tf),
            waiting_for: vec![],
            last_build_error: None,
            builds: 3,
            coalesced: 0,
            rejected: BTreeMap::new(),
        });
        d.record_input(S);
        d.record_input(2 * S);
        let r = d.report(2 * S);
        assert_eq!(
            (r.level, r.get("extrinsics_source")),
            (Level::Ok, Some("tf"))
        );
        d.record_malformed("unknown_encoding", 2 * S);
        d.record_drop("superseded");
        let r = d.report(2 * S);
        assert_eq!(r.level, Level::Warn);
        assert_eq!(r.get("malformed.unknown_encoding"), Some("1"));
        assert_eq!(r.get("dropped.superseded"), Some("1"));
        d.set_qos_mismatch(
            "image",
            Some("publisher best effort, reader reliable".into()),
        );
        let r = d.report(2 * S);
        assert!(r.message.contains("QoS mismatch on image"), "{}", r.message);
        assert_eq!(r.get("qos_mismatch"), Some("true"));
    }
}
