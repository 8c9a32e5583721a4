//! A lease's deadline as this worker sees it, on its own monotonic clock.
//!
//! The coordinator's deadline is its wall clock plus the lease length at the moment it granted
//! or renewed the lease; the worker counts the same length from the moment it *sent* that
//! request, which is never later. So when this clock says the lease has lapsed, the coordinator
//! may already have handed the shard to someone else, and the worker must not publish. The
//! monotonic clock keeps running while the process is frozen (SIGSTOP), so a thawed worker
//! knows at once that its lease is gone.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// The deadline of one lease.
#[derive(Debug)]
pub struct LeaseClock {
    /// When the request that granted the lease was sent.
    start: Instant,
    /// The lease length the job gives every grant and renewal.
    lease: Duration,
    /// The deadline, in milliseconds after `start`.
    deadline_ms: AtomicU64,
}

impl LeaseClock {
    /// A lease granted by a request sent at `sent`, lasting `lease`.
    pub fn new(sent: Instant, lease: Duration) -> LeaseClock {
        LeaseClock {
            start: sent,
            lease,
            deadline_ms: AtomicU64::new(lease.as_millis() as u64),
        }
    }

    /// A renewal sent at `sent` was accepted. An answer that arrives out of order never
    /// shortens the lease.
    pub fn renewed(&self, sent: Instant) {
        let at = sent.saturating_duration_since(self.start) + self.lease;
        self.deadline_ms
            .fetch_max(at.as_millis() as u64, Ordering::Relaxed);
    }

    /// Time left before the deadline (zero once it has passed).
    pub fn remaining(&self) -> Duration {
        let deadline = self.start + Duration::from_millis(self.deadline_ms.load(Ordering::Relaxed));
        deadline.saturating_duration_since(Instant::now())
    }

    /// Whether the deadline has passed without a renewal.
    pub fn lapsed(&self) -> bool {
        self.remaining().is_zero()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renewals_extend_from_when_they_were_sent() {
        let t0 = Instant::now();
        let c = LeaseClock::new(t0, Duration::from_millis(200));
        assert!(!c.lapsed());
        assert!(c.remaining() <= Duration::from_millis(200));
        // A renewal sent before the grant (out of order) does not shorten it.
        c.renewed(t0);
        std::thread::sleep(Duration::from_millis(250));
        assert!(c.lapsed());
        c.renewed(Instant::now());
        assert!(!c.lapsed());
        assert!(c.remaining() > Duration::from_millis(100));
    }
}
