//! The coordinator's clock: milliseconds on the Unix epoch's scale, read from the wall clock
//! once, when the process first asks, and counted on the monotonic clock from there.
//!
//! Lease deadlines are compared with this clock while the coordinator runs. The wall clock can
//! step (NTP correcting a drifted host, an operator setting the date, a VM resumed): a step
//! forward of a lease time would expire every lease at once and charge each shard an attempt,
//! a step back would keep dead workers' leases alive. The monotonic clock does neither. The
//! values stay close to Unix time, so what is stored (deadlines, the heartbeat the restart grace
//! is measured from) still means something to the next coordinator, which anchors its own
//! clock afresh; `Coordinator::open` bounds what a step between the two can do.

use std::sync::OnceLock;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// Milliseconds since the Unix epoch on the wall clock now (0 before the epoch).
pub fn wall_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
}

/// A clock that reads the wall clock once and counts monotonic time from then.
#[derive(Debug, Clone, Copy)]
pub struct Clock {
    /// The wall clock's reading at `anchor`.
    wall_at_anchor_ms: u64,
    anchor: Instant,
}

impl Clock {
    /// A clock anchored now, on `wall` (the wall clock, or a test's).
    pub fn anchored(wall: impl FnOnce() -> u64) -> Self {
        Self {
            wall_at_anchor_ms: wall(),
            anchor: Instant::now(),
        }
    }

    /// The time now, in milliseconds on the Unix epoch's scale.
    pub fn now_ms(&self) -> u64 {
        self.wall_at_anchor_ms + self.anchor.elapsed().as_millis() as u64
    }
}

/// The process's clock, anchored at its first reading: every deadline of a running
/// coordinator is on it.
pub fn now_ms() -> u64 {
    static CLOCK: OnceLock<Clock> = OnceLock::new();
    CLOCK.get_or_init(|| Clock::anchored(wall_ms)).now_ms()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicU64, Ordering};

    #[test]
    fn a_wall_clock_step_moves_no_deadline() {
        static WALL: AtomicU64 = AtomicU64::new(1_700_000_000_000);
        let wall = || WALL.load(Ordering::SeqCst);
        let clock = Clock::anchored(wall);
        let before = clock.now_ms();
        assert!(before >= 1_700_000_000_000);
        // An hour forward (an NTP correction of a drifted host): a lease of a minute granted
        // before the step has not run out after it.
        WALL.fetch_add(3_600_000, Ordering::SeqCst);
        let deadline = before + 60_000;
        assert!(
            clock.now_ms() < deadline,
            "a forward step expired the lease"
        );
        // And back: time does not run backwards either.
        WALL.fetch_sub(7_200_000, Ordering::SeqCst);
        let later = clock.now_ms();
        assert!(later >= before && later < deadline);
        // The process clock never goes back between readings.
        let (a, b) = (now_ms(), now_ms());
        assert!(b >= a);
        assert!(
            now_ms().abs_diff(wall_ms()) < 60_000,
            "anchored on Unix time"
        );
    }
}
