//! The run's one clock. The loop, the frame source and the vehicle are all handed the same clock,
//! so a frame's capture time, a telemetry sample's time and the loop's `now` are comparable.
//!
//! Live runs use [`MonotonicClock`] (wall time that never goes backwards); the simulator is its
//! own clock (simulated time), which is what keeps simulated runs deterministic.

use std::time::{Duration, Instant};

use crate::types::Timestamp;

/// A source of the run's time.
pub trait Clock {
    /// Now, as time since the run started.
    fn now(&self) -> Timestamp;
}

/// Monotonic wall time since the clock was made. `Copy`, so a backend's reader thread stamps
/// with the same clock as the loop.
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock {
    start: Instant,
}

impl MonotonicClock {
    /// A clock whose zero is now.
    pub fn start() -> Self {
        MonotonicClock {
            start: Instant::now(),
        }
    }

    /// The wall instant of `t`, for waiting until a deadline.
    pub fn instant_at(&self, t: Timestamp) -> Instant {
        self.start + t.since_start()
    }

    /// How long from now until `t` (zero when `t` has passed).
    pub fn until(&self, t: Timestamp) -> Duration {
        self.instant_at(t).saturating_duration_since(Instant::now())
    }
}

impl Clock for MonotonicClock {
    fn now(&self) -> Timestamp {
        Timestamp::ZERO + self.start.elapsed()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_never_goes_backwards_and_maps_deadlines_back() {
        let c = MonotonicClock::start();
        let a = c.now();
        let b = c.now();
        assert!(b >= a);
        let later = b + Duration::from_secs(3600);
        assert!(c.until(later) > Duration::from_secs(3500));
        assert_eq!(c.until(Timestamp::ZERO), Duration::ZERO);
    }
}
