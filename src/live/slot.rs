//! [`LatestSlot`]: a one-place mailbox where the newest frame wins and every drop is counted.
//!
//! The subscription callback puts, the inference thread takes. A slow network therefore never
//! builds a backlog: at most one frame waits, and it is always the newest.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Condvar, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

/// Why a frame was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum DropCause {
    /// A newer frame arrived before this one was taken.
    Superseded,
    /// Older than the maximum age when it would have been taken.
    Stale,
    /// Its stamp is not newer than a frame already accepted (reordered or duplicate).
    OutOfOrder,
}

impl DropCause {
    /// Stable diagnostics key.
    pub fn name(self) -> &'static str {
        match self {
            Self::Superseded => "superseded",
            Self::Stale => "stale",
            Self::OutOfOrder => "out_of_order",
        }
    }
}

/// Drop counts by cause.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DropCounts {
    /// [`DropCause::Superseded`].
    pub superseded: u64,
    /// [`DropCause::Stale`].
    pub stale: u64,
    /// [`DropCause::OutOfOrder`].
    pub out_of_order: u64,
}

impl DropCounts {
    /// `(cause, count)` pairs.
    pub fn pairs(&self) -> [(&'static str, u64); 3] {
        [
            (DropCause::Superseded.name(), self.superseded),
            (DropCause::Stale.name(), self.stale),
            (DropCause::OutOfOrder.name(), self.out_of_order),
        ]
    }
}

/// What a blocking take returned.
#[derive(Debug, PartialEq)]
pub enum Taken<T> {
    /// A frame and its stamp.
    Item(i64, T),
    /// Nothing arrived in time.
    Timeout,
    /// The slot was closed (shutdown).
    Closed,
}

struct Inner<T> {
    item: Option<(i64, T)>,
    newest_stamp: Option<i64>,
    closed: bool,
}

/// A one-place, newest-wins mailbox for stamped items.
pub struct LatestSlot<T> {
    inner: Mutex<Inner<T>>,
    ready: Condvar,
    max_age_ns: Option<i64>,
    superseded: AtomicU64,
    stale: AtomicU64,
    out_of_order: AtomicU64,
    accepted: AtomicU64,
}

impl<T> std::fmt::Debug for LatestSlot<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LatestSlot")
            .field("max_age_ns", &self.max_age_ns)
            .field("drops", &self.drops())
            .finish()
    }
}

impl<T> LatestSlot<T> {
    /// An empty slot; items older than `max_age_ns` (stamp vs. the `now_ns` given to a take)
    /// are dropped as stale, `None` keeps every item regardless of age.
    pub fn new(max_age_ns: Option<i64>) -> Self {
        Self {
            inner: Mutex::new(Inner {
                item: None,
                newest_stamp: None,
                closed: false,
            }),
            ready: Condvar::new(),
            max_age_ns,
            superseded: AtomicU64::new(0),
            stale: AtomicU64::new(0),
            out_of_order: AtomicU64::new(0),
            accepted: AtomicU64::new(0),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Inner<T>> {
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn drop_one(&self, cause: DropCause) {
        let counter = match cause {
            DropCause::Superseded => &self.superseded,
            DropCause::Stale => &self.stale,
            DropCause::OutOfOrder => &self.out_of_order,
        };
        counter.fetch_add(1, Ordering::Relaxed);
    }

    /// Offers an item; returns what was dropped, if anything: the waiting item
    /// ([`DropCause::Superseded`]) or this one ([`DropCause::OutOfOrder`], when its stamp is
    /// not newer than the newest accepted stamp). Never blocks on the consumer.
    pub fn put(&self, stamp_ns: i64, item: T) -> Option<DropCause> {
        let mut inner = self.lock();
        if inner.newest_stamp.is_some_and(|s| stamp_ns <= s) {
            drop(inner);
            self.drop_one(DropCause::OutOfOrder);
            return Some(DropCause::OutOfOrder);
        }
        inner.newest_stamp = Some(stamp_ns);
        let replaced = inner.item.replace((stamp_ns, item)).is_some();
        drop(inner);
        self.accepted.fetch_add(1, Ordering::Relaxed);
        self.ready.notify_one();
        if replaced {
            self.drop_one(DropCause::Superseded);
            Some(DropCause::Superseded)
        } else {
            None
        }
    }

    /// Takes the waiting item without blocking, unless it is stale at `now_ns`.
    pub fn try_take(&self, now_ns: i64) -> Option<(i64, T)> {
        let item = self.lock().item.take()?;
        self.fresh(item, now_ns)
    }

    fn fresh(&self, (stamp, item): (i64, T), now_ns: i64) -> Option<(i64, T)> {
        if self
            .max_age_ns
            .is_some_and(|max| now_ns.saturating_sub(stamp) > max)
        {
            self.drop_one(DropCause::Stale);
            None
        } else {
            Some((stamp, item))
        }
    }

    /// Waits up to `timeout` for a fresh item; `now_ns` reads the clock the stamps are in.
    pub fn take_timeout(&self, timeout: Duration, now_ns: impl Fn() -> i64) -> Taken<T> {
        let deadline = Instant::now() + timeout;
        let mut inner = self.lock();
        loop {
            if let Some(item) = inner.item.take() {
                drop(inner);
                if let Some((stamp, item)) = self.fresh(item, now_ns()) {
                    return Taken::Item(stamp, item);
                }
                inner = self.lock();
                continue;
            }
            if inner.closed {
                return Taken::Closed;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Taken::Timeout;
            }
            inner = self
                .ready
                .wait_timeout(inner, left)
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
    }

    /// Closes the slot: blocked and later takes return [`Taken::Closed`] once it is empty.
    pub fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_all();
    }

    /// Items accepted by [`LatestSlot::put`] so far.
    pub fn accepted(&self) -> u64 {
        self.accepted.load(Ordering::Relaxed)
    }

    /// Drops so far, by cause.
    pub fn drops(&self) -> DropCounts {
        DropCounts {
            superseded: self.superseded.load(Ordering::Relaxed),
            stale: self.stale.load(Ordering::Relaxed),
            out_of_order: self.out_of_order.load(Ordering::Relaxed),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn newest_wins_and_drops_are_counted_by_cause() {
        let slot = LatestSlot::new(Some(100));
        assert_eq!(slot.put(10, "a"), None);
        assert_eq!(slot.put(20, "b"), Some(DropCause::Superseded));
        assert_eq!(slot.put(15, "late"), Some(DropCause::OutOfOrder));
        assert_eq!(slot.try_take(50), Some((20, "b")));
        assert_eq!(slot.try_take(50), None);
        assert_eq!(slot.put(30, "c"), None);
        assert_eq!(slot.try_take(131), None, "30 is 101 ns old at 131: stale");
        let d = slot.drops();
        assert_eq!((d.superseded, d.stale, d.out_of_order), (1, 1, 1));
        assert_eq!(slot.accepted(), 3);
    }

    #[test]
    fn a_blocked_consumer_gets_the_newest_or_closed() {
        let slot = std::sync::Arc::new(LatestSlot::new(None));
        let producer = {
            let slot = slot.clone();
            std::thread::spawn(move || {
                for i in 1..=1000 {
                    slot.put(i, i);
                }
                slot.close();
            })
        };
        let mut last = 0;
        let mut got = 0u64;
        loop {
            match slot.take_timeout(Duration::from_secs(10), || 0) {
                Taken::Item(stamp, v) => {
                    assert_eq!(stamp, v);
                    assert!(v > last, "items come in stamp order");
                    last = v;
                    got += 1;
                }
                Taken::Closed => break,
                Taken::Timeout => panic!("producer stalled"),
            }
        }
        producer.join().unwrap();
        assert_eq!(last, 1000, "the newest item is never lost");
        assert_eq!(got + slot.drops().superseded, 1000);
    }
}
