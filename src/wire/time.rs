//! Stamps on the wire: `builtin_interfaces/Time` ↔ nanoseconds since the epoch, and headers.
//!
//! One rule everywhere: nanoseconds split by floor division (a negative stamp keeps
//! `0 ≤ nanosec < 10⁹`); seconds beyond `i32` (ROS 2's `Time.sec`) saturate rather than wrap,
//! so an out-of-range stamp stays ordered; a received `nanosec ≥ 10⁹` is refused, not folded in.

use crate::msgs::builtin_interfaces::Time;
use crate::msgs::std_msgs::Header;

/// A received stamp whose `nanosec` is not below 10⁹.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("header.stamp.nanosec {nanosec} must be < 1e9 (sec {sec}): fix the publisher's clock")]
pub struct BadStamp {
    /// `sec` as received.
    pub sec: i32,
    /// `nanosec` as received.
    pub nanosec: u32,
}

impl BadStamp {
    /// The diagnostics counter key of the defect.
    pub const CAUSE: &'static str = "bad_stamp";
}

/// Nanoseconds as a `Time` (floor division; seconds saturate at the `i32` bounds).
pub fn time_from_ns(stamp_ns: i64) -> Time {
    let sec = stamp_ns.div_euclid(1_000_000_000);
    Time {
        sec: sec.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32,
        nanosec: stamp_ns.rem_euclid(1_000_000_000) as u32,
    }
}

/// A `Time` in nanoseconds.
///
/// # Errors
/// [`BadStamp`] when `nanosec ≥ 10⁹`.
pub fn time_to_ns(t: &Time) -> Result<i64, BadStamp> {
    if t.nanosec >= 1_000_000_000 {
        return Err(BadStamp {
            sec: t.sec,
            nanosec: t.nanosec,
        });
    }
    Ok(i64::from(t.sec) * 1_000_000_000 + i64::from(t.nanosec))
}

/// A header with `stamp_ns` and `frame_id`.
pub fn header(stamp_ns: i64, frame_id: &str) -> Header {
    Header {
        stamp: time_from_ns(stamp_ns),
        frame_id: frame_id.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamps_split_floor_and_round_trip() {
        let t = time_from_ns(1_700_000_000_100_000_007);
        assert_eq!((t.sec, t.nanosec), (1_700_000_000, 100_000_007));
        assert_eq!(time_to_ns(&t), Ok(1_700_000_000_100_000_007));
        let t = time_from_ns(-1);
        assert_eq!((t.sec, t.nanosec), (-1, 999_999_999));
        assert_eq!(time_to_ns(&t), Ok(-1));
    }

    #[test]
    fn out_of_range_seconds_saturate_and_bad_nanoseconds_are_refused() {
        let late = time_from_ns(i64::MAX);
        assert_eq!(late.sec, i32::MAX);
        let early = time_from_ns(i64::MIN);
        assert_eq!(early.sec, i32::MIN);
        let bad = Time {
            sec: 3,
            nanosec: 1_000_000_000,
        };
        let err = time_to_ns(&bad).unwrap_err();
        assert!(err.to_string().contains("nanosec 1000000000"), "{err}");
    }
}
