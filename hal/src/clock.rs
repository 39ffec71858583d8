//! Time as every part of dribble-rt reads it: one [`Clock`] trait and its three clocks.
//!
//! * [`MonotonicClock`]: `CLOCK_MONOTONIC`, the robot computer's clock. Hardware backends stamp
//!   states with it and the wall-clock daemon sleeps on it; every process on the robot computer
//!   shares it (the ball detector stamps its images with it).
//! * [`VirtualClock`]: simulated time that moves only when the scheduler sleeps (the simulator
//!   steps physics over the interval), so a sim run is as fast as the host allows and seeded runs
//!   repeat exactly.
//! * [`ManualClock`]: set by hand and shared between clones, for tests and for the simulated
//!   motor bench, where something else decides what time it is.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// A monotonic time line in ns, and a way to wait on it.
pub trait Clock {
    /// Now, ns.
    fn now_ns(&self) -> u64;
    /// Block until `deadline_ns` (absolute). Returns at once when it has passed.
    fn sleep_until(&mut self, deadline_ns: u64);
}

/// `CLOCK_MONOTONIC` in ns.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The host's monotonic clock, sleeping to absolute deadlines so sleep errors never accumulate
/// from one period to the next.
#[derive(Clone, Copy, Debug, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        monotonic_ns()
    }

    fn sleep_until(&mut self, deadline_ns: u64) {
        let ts = libc::timespec {
            tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
        };
        loop {
            // SAFETY: `ts` is a valid timespec; the remainder pointer may be null with
            // TIMER_ABSTIME (the deadline itself is the remainder).
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &ts,
                    std::ptr::null_mut(),
                )
            };
            // Only EINTR (a signal) interrupts an absolute sleep; sleep again to the same time.
            if rc != libc::EINTR {
                break;
            }
        }
    }
}

/// A clock that only moves when it sleeps: `sleep_until` calls `advance(from_ns, to_ns)` (the
/// simulator steps physics over that interval) and then jumps.
pub struct VirtualClock<F: FnMut(u64, u64)> {
    now_ns: u64,
    advance: F,
}

impl<F: FnMut(u64, u64)> VirtualClock<F> {
    /// A virtual clock at `start_ns` that calls `advance` on every sleep.
    pub fn new(start_ns: u64, advance: F) -> Self {
        Self {
            now_ns: start_ns,
            advance,
        }
    }
}

impl<F: FnMut(u64, u64)> Clock for VirtualClock<F> {
    fn now_ns(&self) -> u64 {
        self.now_ns
    }

    fn sleep_until(&mut self, deadline_ns: u64) {
        if deadline_ns > self.now_ns {
            (self.advance)(self.now_ns, deadline_ns);
            self.now_ns = deadline_ns;
        }
    }
}

/// A clock set by hand; clones share one time.
#[derive(Clone, Debug, Default)]
pub struct ManualClock(Arc<AtomicU64>);

impl ManualClock {
    /// A clock at 0.
    pub fn new() -> Self {
        Self::default()
    }

    /// Set the time, ns.
    pub fn set_ns(&self, t_ns: u64) {
        self.0.store(t_ns, Ordering::Relaxed);
    }
}

impl Clock for ManualClock {
    fn now_ns(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }

    /// Nothing to wait for: the time jumps to the deadline (never backwards).
    fn sleep_until(&mut self, deadline_ns: u64) {
        self.0.fetch_max(deadline_ns, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn virtual_time_moves_only_by_sleeping_and_reports_each_interval() {
        let mut intervals = Vec::new();
        let mut clock = VirtualClock::new(5, |from, to| intervals.push((from, to)));
        clock.sleep_until(10);
        clock.sleep_until(7);
        clock.sleep_until(12);
        assert_eq!(clock.now_ns(), 12);
        assert_eq!(intervals, [(5, 10), (10, 12)]);
    }

    #[test]
    fn manual_clones_share_one_time_that_never_goes_back_by_sleeping() {
        let a = ManualClock::new();
        let mut b = a.clone();
        a.set_ns(40);
        b.sleep_until(30);
        assert_eq!(b.now_ns(), 40);
        b.sleep_until(50);
        assert_eq!(a.now_ns(), 50);
    }

    #[test]
    fn the_monotonic_clock_sleeps_to_an_absolute_deadline() {
        let mut clock = MonotonicClock;
        let deadline = clock.now_ns() + 2_000_000;
        clock.sleep_until(deadline);
        assert!(clock.now_ns() >= deadline);
    }
}
