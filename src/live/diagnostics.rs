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

/// What the health check expects of a camera's streams: the input-rate bounds (as
/// diagnostic_updater's `FrequencyStatusParam`) and when missing outputs become an error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HealthConfig {
    /// Lowest acceptable input rate, Hz; 0 = no lower bound.
    pub min_rate_hz: f64,
    /// Highest acceptable input rate, Hz; 0 = no upper bound.
    pub max_rate_hz: f64,
    /// Fraction the rate may go past a bound before it is reported (0.1 = 10 %).
    pub rate_tolerance: f64,
    /// ERROR when frames arrive but nothing is published for this many expected periods (the
    /// longest of the input period, the recent latency and `1 / min_rate_hz`).
    pub stall_periods: f64,
    /// The stall check never fires sooner than this, seconds (the first frames load the model).
    pub stall_min_s: f64,
}

impl Default for HealthConfig {
    fn default() -> Self {
        Self {
            min_rate_hz: 0.0,
            max_rate_hz: 0.0,
            rate_tolerance: 0.1,
            stall_periods: 10.0,
            stall_min_s: 2.0,
        }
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
    health: HealthConfig,
    outputs: VecDeque<i64>,
    last_output_ns: Option<i64>,
    /// The first input after the last output: how long the node has owed an answer.
    unanswered_since_ns: Option<i64>,
    detector_errors: VecDeque<i64>,
    detector_errors_total: u64,
    last_detector_error: Option<String>,
    transport: Vec<(String, String)>,
    unsubscribed: BTreeMap<String, String>,
    clock: Option<(&'static str, bool)>,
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
            health: HealthConfig::default(),
            outputs: VecDeque::new(),
            last_output_ns: None,
            unanswered_since_ns: None,
            detector_errors: VecDeque::new(),
            detector_errors_total: 0,
            last_detector_error: None,
            transport: Vec::new(),
            unsubscribed: BTreeMap::new(),
            clock: None,
        }
    }

    /// Sets what the health check expects.
    pub fn set_health(&mut self, health: HealthConfig) {
        self.health = health;
    }

    /// Reports which image transport is subscribed (`image_transport`, topics), as values.
    pub fn set_transport(&mut self, values: Vec<(String, String)>) {
        self.transport = values;
    }

    /// Marks a topic that has publishers but is not subscribed under the chosen transport
    /// (`detail` says how to fix it), or clears it (`None`).
    pub fn set_unsubscribed_publishers(&mut self, topic: &str, detail: Option<String>) {
        match detail {
            Some(d) => self.unsubscribed.insert(topic.to_owned(), d),
            None => self.unsubscribed.remove(topic),
        };
    }

    /// The clock the node runs on (`"wall"` or `"sim"`) and whether it has a time yet (a
    /// simulated clock has none before the first `/clock`).
    pub fn set_clock(&mut self, name: &'static str, ready: bool) {
        self.clock = Some((name, ready));
    }

    fn expire(&mut self, now_ns: i64) {
        let from = now_ns.saturating_sub(self.window_ns);
        while self.inputs.front().is_some_and(|t| *t < from) {
            self.inputs.pop_front();
        }
        while self.recent_problems.front().is_some_and(|t| *t < from) {
            self.recent_problems.pop_front();
        }
        while self.outputs.front().is_some_and(|t| *t < from) {
            self.outputs.pop_front();
        }
        while self.detector_errors.front().is_some_and(|t| *t < from) {
            self.detector_errors.pop_front();
        }
    }

    /// An input frame arrived (received time).
    pub fn record_input(&mut self, now_ns: i64) {
        self.inputs.push_back(now_ns);
        self.inputs_total += 1;
        self.unanswered_since_ns.get_or_insert(now_ns);
        self.expire(now_ns);
    }

    /// The detector failed on a frame (`error` is kept as the last one's text). The frame is
    /// counted as dropped with cause `detector_error` too.
    pub fn record_detector_error(&mut self, now_ns: i64, error: String) {
        self.detector_errors.push_back(now_ns);
        self.detector_errors_total += 1;
        self.last_detector_error = Some(error);
        self.record_drop("detector_error");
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

    /// A frame was processed end to end and its detections published at `now_ns`, with this
    /// latency (stamp → detections published; `None` when the clock had no time).
    pub fn record_output(&mut self, now_ns: i64, latency_ns: Option<i64>) {
        self.processed_total += 1;
        self.outputs.push_back(now_ns);
        self.last_output_ns = Some(now_ns);
        self.unanswered_since_ns = None;
        if let Some(latency_ns) = latency_ns {
            self.latencies.push_back(latency_ns);
            while self.latencies.len() > self.latency_samples {
                self.latencies.pop_front();
            }
        }
        self.expire(now_ns);
    }

    /// How long frames have arrived without an output, when that exceeds the stall limit:
    /// `(seconds without output, the limit)`.
    fn stalled(&self, now_ns: i64, input_rate_hz: f64) -> Option<(f64, f64)> {
        let since = self.unanswered_since_ns?;
        if input_rate_hz <= 0.0 {
            return None;
        }
        let h = &self.health;
        let latency_s = self.latency_percentile_ns(50.0).unwrap_or(0) as f64 / 1e9;
        let mut period = (1.0 / input_rate_hz).max(latency_s);
        if h.min_rate_hz > 0.0 {
            period = period.max(1.0 / h.min_rate_hz);
        }
        let limit = (h.stall_periods * period).max(h.stall_min_s);
        let waited = (now_ns - since) as f64 / 1e9;
        (waited > limit).then_some((waited, limit))
    }

    /// The input rate against the configured bounds: a message when it is out of them.
    fn rate_out_of_bounds(&self, rate: f64) -> Option<String> {
        let h = &self.health;
        if h.min_rate_hz > 0.0 && rate < h.min_rate_hz * (1.0 - h.rate_tolerance) {
            Some(format!(
                "input rate {rate:.1} Hz is below the expected {:.1} Hz",
                h.min_rate_hz
            ))
        } else if h.max_rate_hz > 0.0 && rate > h.max_rate_hz * (1.0 + h.rate_tolerance) {
            Some(format!(
                "input rate {rate:.1} Hz is above the expected {:.1} Hz",
                h.max_rate_hz
            ))
        } else {
            None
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
        if let Some((name, false)) = self.clock {
            out.push(format!(
                "/clock (use_sim_time: the {name} clock has no time yet)"
            ));
        }
        if self.inputs.is_empty() {
            out.push("images (none in the window)".to_owned());
        }
        out
    }

    /// The status to publish now.
    ///
    /// Level: `ERROR` while waiting for calibration or images, when frames arrive but nothing
    /// is published for longer than the stall limit, or when the detector failed on as many
    /// frames as it answered in the window; `WARN` for fewer detector errors, a QoS mismatch,
    /// publishers on an unsubscribed image topic, a failed geometry build, malformed inputs in
    /// the window or an input rate out of its bounds; else `OK`.
    pub fn report(&mut self, now_ns: i64) -> DiagnosticReport {
        let rate = self.input_rate_hz(now_ns);
        let output_rate = match (self.outputs.front(), self.outputs.back()) {
            (Some(a), Some(b)) if b > a => (self.outputs.len() - 1) as f64 * 1e9 / (b - a) as f64,
            _ => 0.0,
        };
        let stalled = self.stalled(now_ns, rate);
        let off_rate = self.rate_out_of_bounds(rate);
        let waiting = self.waiting_for(now_ns);
        let mut values: Vec<(String, String)> = Vec::new();
        let mut put = |k: &str, v: String| values.push((k.to_owned(), v));
        put("input_rate_hz", format!("{rate:.2}"));
        put("frames_received", self.inputs_total.to_string());
        put("frames_processed", self.processed_total.to_string());
        put("output_rate_hz", format!("{output_rate:.2}"));
        put(
            "last_output_age_s",
            self.last_output_ns.map_or_else(
                || "never".to_owned(),
                |t| format!("{:.2}", (now_ns - t) as f64 / 1e9),
            ),
        );
        put("detector_errors", self.detector_errors_total.to_string());
        if let Some(e) = &self.last_detector_error {
            put("last_detector_error", e.clone());
        }
        let bound = |b: f64| {
            if b > 0.0 {
                format!("{b}")
            } else {
                "none".to_owned()
            }
        };
        put("expected_rate_hz.min", bound(self.health.min_rate_hz));
        put("expected_rate_hz.max", bound(self.health.max_rate_hz));
        if let Some((name, _)) = self.clock {
            put("clock", name.to_owned());
        }
        for (k, v) in &self.transport {
            put(k, v.clone());
        }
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
        for (topic, detail) in &self.unsubscribed {
            put(&format!("unsubscribed_publishers.{topic}"), detail.clone());
        }
        let errors = self.detector_errors.len();
        let detector_message = |n: usize| {
            format!(
                "detector failed on {n} frame(s) in the window: {}",
                self.last_detector_error.as_deref().unwrap_or("")
            )
        };
        let (level, message) = if !waiting.is_empty() {
            let mut m = format!("waiting for {}", waiting.join("; "));
            // Nothing arrives because the camera sends the other stream: say so.
            if let Some(detail) = self.unsubscribed.values().next() {
                m = format!("{m}: {detail}");
            }
            (Level::Error, m)
        } else if errors > 0 && errors >= self.outputs.len() {
            (Level::Error, detector_message(errors))
        } else if let Some((waited, limit)) = stalled {
            (
                Level::Error,
                format!(
                    "frames arrive at {rate:.1} Hz but nothing was published for {waited:.1} s \
                     (limit {limit:.1} s)"
                ),
            )
        } else if errors > 0 {
            (Level::Warn, detector_message(errors))
        } else if !self.qos_mismatch.is_empty() {
            let topics: Vec<&str> = self.qos_mismatch.keys().map(String::as_str).collect();
            (
                Level::Warn,
                format!("QoS mismatch on {}", topics.join(", ")),
            )
        } else if let Some(detail) = self.unsubscribed.values().next() {
            (Level::Warn, detail.clone())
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
        } else if let Some(m) = off_rate {
            (Level::Warn, m)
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
            d.record_output(5 * S, Some(ms * 1_000_000));
        }
        assert_eq!(d.latency_percentile_ns(50.0), Some(50_000_000));
        assert_eq!(d.latency_percentile_ns(95.0), Some(95_000_000));
        d.record_output(5 * S, Some(1_000_000_000));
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

    fn ready() -> Diagnostics {
        let mut d = Diagnostics::new(5 * S, 10);
        d.set_calibration(StoreStatus {
            generation: 1,
            published_generation: Some(1),
            intrinsics_source: Some(crate::live::Source::File),
            extrinsics_source: Some(crate::live::Source::File),
            waiting_for: vec![],
            last_build_error: None,
            builds: 1,
            coalesced: 0,
            rejected: BTreeMap::new(),
        });
        d
    }

    #[test]
    fn frames_without_outputs_become_an_error_after_the_stall_limit() {
        let mut d = ready();
        let ms = |t: i64| t * 1_000_000;
        // 10 Hz in, answered with 50 ms latency: OK.
        for i in 0..20 {
            d.record_input(ms(100 * i));
            d.record_output(ms(100 * i + 50), Some(ms(50)));
        }
        assert_eq!(d.report(ms(1_960)).level, Level::Ok);
        // Inputs go on, outputs stop: 10 periods = 1 s, but never under stall_min_s = 2 s.
        for i in 20..60 {
            d.record_input(ms(100 * i));
        }
        let r = d.report(ms(3_950));
        assert_eq!(r.level, Level::Ok, "1.95 s without output: {}", r.message);
        let r = d.report(ms(4_100));
        assert_eq!(r.level, Level::Error, "{r:?}");
        assert!(
            r.message.contains("nothing was published for 2.1 s"),
            "{}",
            r.message
        );
        // One output clears it; a slow model (1.5 s latency) stretches the limit to 15 s.
        for i in 42..50 {
            d.record_output(ms(100 * i), Some(ms(1_500)));
        }
        for i in 50..100 {
            d.record_input(ms(100 * i));
        }
        assert_eq!(d.report(ms(9_900)).level, Level::Ok);
        d.set_health(HealthConfig {
            stall_periods: 2.0,
            stall_min_s: 0.5,
            ..HealthConfig::default()
        });
        assert_eq!(d.report(ms(9_900)).level, Level::Error, "limit 3 s");
    }

    #[test]
    fn detector_errors_warn_and_become_an_error_when_they_outnumber_outputs() {
        let mut d = ready();
        for i in 0..10 {
            d.record_input(i * S / 10);
            d.record_output(i * S / 10, Some(1));
        }
        d.record_detector_error(S, "out of memory".into());
        let r = d.report(S);
        assert_eq!(r.level, Level::Warn);
        assert!(r.message.contains("out of memory"), "{}", r.message);
        assert_eq!(r.get("detector_errors"), Some("1"));
        assert_eq!(r.get("dropped.detector_error"), Some("1"));
        for i in 0..10 {
            d.record_detector_error(S + i, "out of memory".into());
        }
        assert_eq!(d.report(S).level, Level::Error);
        // Out of the window, the errors no longer set the level; the total stays.
        d.record_input(7 * S);
        d.record_input(8 * S);
        d.record_output(8 * S, Some(1));
        let r = d.report(8 * S);
        assert_eq!(r.level, Level::Ok, "{}", r.message);
        assert_eq!(r.get("detector_errors"), Some("11"));
    }

    #[test]
    fn an_input_rate_out_of_its_bounds_warns_within_the_tolerance() {
        let mut d = ready();
        d.set_health(HealthConfig {
            min_rate_hz: 10.0,
            max_rate_hz: 10.0,
            rate_tolerance: 0.1,
            ..HealthConfig::default()
        });
        let feed = |d: &mut Diagnostics, hz: f64| {
            let mut last = 0;
            for i in 0..20 {
                last = 100 * S + (i as f64 * 1e9 / hz) as i64;
                d.record_input(last);
                d.record_output(last, Some(1));
            }
            last
        };
        let t = feed(&mut d, 9.5);
        assert_eq!(d.report(t).level, Level::Ok, "9.5 Hz is within 10 %");
        let mut d2 = ready();
        d2.set_health(d.health);
        let t = feed(&mut d2, 8.0);
        let r = d2.report(t);
        assert_eq!(r.level, Level::Warn);
        assert!(
            r.message.contains("below the expected 10.0 Hz"),
            "{}",
            r.message
        );
        let mut d3 = ready();
        d3.set_health(d.health);
        let t = feed(&mut d3, 12.0);
        assert!(d3.report(t).message.contains("above"));
    }

    #[test]
    fn a_sim_clock_without_time_is_waited_for() {
        let mut d = ready();
        d.record_input(S);
        d.record_input(2 * S);
        d.set_clock("sim", false);
        let r = d.report(2 * S);
        assert_eq!(r.level, Level::Error);
        assert!(r.message.contains("/clock"), "{}", r.message);
        d.set_clock("sim", true);
        assert_eq!(d.report(2 * S).level, Level::Ok);
        assert_eq!(d.report(2 * S).get("clock"), Some("sim"));
    }
}
