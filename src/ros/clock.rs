//! The node's clock: the wall clock, or with `use_sim_time: true` the newest `/clock`
//! (`rosgraph_msgs/Clock`), as rclcpp's ROS time source does. Latency, frame age, the
//! diagnostics windows and stamps all read it, so a replayed bag reports on the bag's time line.

use std::sync::atomic::{AtomicI64, Ordering};

/// No `/clock` received yet.
const NO_TIME: i64 = i64::MIN;

/// Wall clock in nanoseconds since the epoch (the clock live image stamps are in).
pub fn wall_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}

/// The time source of the node.
#[derive(Debug)]
pub struct NodeClock {
    /// The newest `/clock`, nanoseconds; `None` on the wall clock.
    sim: Option<AtomicI64>,
}

impl NodeClock {
    /// The wall clock.
    pub fn wall() -> Self {
        Self { sim: None }
    }

    /// A simulated clock, without a time until the first [`set_sim_ns`](Self::set_sim_ns).
    pub fn simulated() -> Self {
        Self {
            sim: Some(AtomicI64::new(NO_TIME)),
        }
    }

    /// The clock `use_sim_time` asks for.
    pub fn for_sim_time(use_sim_time: bool) -> Self {
        if use_sim_time {
            Self::simulated()
        } else {
            Self::wall()
        }
    }

    /// `"sim"` or `"wall"` (diagnostics).
    pub fn name(&self) -> &'static str {
        if self.sim.is_some() { "sim" } else { "wall" }
    }

    /// True for a simulated clock.
    pub fn is_simulated(&self) -> bool {
        self.sim.is_some()
    }

    /// True once the clock has a time (always for the wall clock).
    pub fn has_time(&self) -> bool {
        self.sim
            .as_ref()
            .is_none_or(|t| t.load(Ordering::Acquire) != NO_TIME)
    }

    /// Now, nanoseconds since the epoch: 0 on a simulated clock before its first `/clock` (as
    /// rclcpp's ROS time).
    pub fn now_ns(&self) -> i64 {
        match &self.sim {
            None => wall_ns(),
            Some(t) => match t.load(Ordering::Acquire) {
                NO_TIME => 0,
                ns => ns,
            },
        }
    }

    /// Takes a `/clock` time; ignored on the wall clock. A clock going back (a bag played again)
    /// is followed, as ROS time is.
    pub fn set_sim_ns(&self, ns: i64) {
        if let Some(t) = &self.sim {
            t.store(ns, Ordering::Release);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_simulated_clock_follows_clock_messages_and_the_wall_clock_runs() {
        let sim = NodeClock::for_sim_time(true);
        assert!(!sim.has_time());
        assert_eq!(sim.now_ns(), 0);
        sim.set_sim_ns(42_000_000_000);
        assert!(sim.has_time());
        assert_eq!(sim.now_ns(), 42_000_000_000);
        sim.set_sim_ns(7);
        assert_eq!(sim.now_ns(), 7, "a replay started again goes back");
        let wall = NodeClock::wall();
        wall.set_sim_ns(7);
        assert!(wall.has_time() && wall.now_ns() > 1_700_000_000_000_000_000);
        assert_eq!((sim.name(), wall.name()), ("sim", "wall"));
    }
}
