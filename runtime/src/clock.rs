//! Clocks. [`LockstepClock`] hands out simulated cycle times (the time stages see);
//! [`TimeSource`]s measure how long stages take (the executor's business, never a stage's).

use crate::message::CYCLE_NS;
use crate::stage::Cycle;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// Simulated time: cycle k is at `k * period_ns`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LockstepClock {
    period_ns: u64,
    next_k: u64,
}

impl Default for LockstepClock {
    fn default() -> Self {
        Self::new(CYCLE_NS)
    }
}

impl LockstepClock {
    /// A clock with cycles of `period_ns` (100 ms at 10 Hz), starting at cycle 0.
    pub const fn new(period_ns: u64) -> Self {
        Self { period_ns, next_k: 0 }
    }
    /// The cycle period, ns.
    pub const fn period_ns(&self) -> u64 {
        self.period_ns
    }
    /// The next cycle (and advances).
    pub fn tick(&mut self) -> Cycle {
        let k = self.next_k;
        self.next_k += 1;
        Cycle { k, t_ns: k.saturating_mul(self.period_ns) }
    }
    /// The cycle the next [`Self::tick`] returns.
    pub const fn peek(&self) -> Cycle {
        Cycle { k: self.next_k, t_ns: self.next_k.saturating_mul(self.period_ns) }
    }
}

/// A monotonic time source used to measure stage durations.
pub trait TimeSource {
    /// Now, ns from an arbitrary fixed origin; never decreases.
    fn now_ns(&mut self) -> u64;
}

/// The machine's monotonic clock.
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock {
    epoch: Instant,
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self { epoch: Instant::now() }
    }
}

impl TimeSource for MonotonicClock {
    fn now_ns(&mut self) -> u64 {
        self.epoch.elapsed().as_nanos() as u64
    }
}

/// A clock that only moves when told to, shared through [`FakeClockHandle`]s (tests make a toy stage
/// "take" a given time by advancing it).
#[derive(Debug, Clone, Default)]
pub struct FakeClock {
    now: Arc<AtomicU64>,
}

/// Advances a [`FakeClock`].
#[derive(Debug, Clone)]
pub struct FakeClockHandle {
    now: Arc<AtomicU64>,
}

impl FakeClock {
    /// A clock at 0 and a handle to move it.
    pub fn new() -> (Self, FakeClockHandle) {
        let now = Arc::new(AtomicU64::new(0));
        (Self { now: now.clone() }, FakeClockHandle { now })
    }
}

impl FakeClockHandle {
    /// Moves the clock forward by `ns`.
    pub fn advance(&self, ns: u64) {
        self.now.fetch_add(ns, Ordering::Relaxed);
    }
}

impl TimeSource for FakeClock {
    fn now_ns(&mut self) -> u64 {
        self.now.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lockstep_clock_counts_100ms_cycles() {
        let mut c = LockstepClock::default();
        assert_eq!(c.tick(), Cycle { k: 0, t_ns: 0 });
        assert_eq!(c.tick(), Cycle { k: 1, t_ns: 100_000_000 });
        assert_eq!(c.peek().t_ns, 200_000_000);
        let (mut f, h) = FakeClock::new();
        h.advance(5);
        assert_eq!(f.now_ns(), 5);
    }
}
