//! The host clock every stamp in radarmap is taken from.
//!
//! `CLOCK_MONOTONIC` in nanoseconds: it never jumps with NTP, and it is the same clock in every process on the
//! machine, so a subscriber can compute latency from a publisher's stamp.

/// Now, in nanoseconds of `CLOCK_MONOTONIC`.
pub fn monotonic_ns() -> u64 {
    match nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC) {
        Ok(t) => (t.tv_sec() as u64)
            .saturating_mul(1_000_000_000)
            .saturating_add(t.tv_nsec() as u64),
        // clock_gettime(CLOCK_MONOTONIC) cannot fail on Linux; 0 keeps the type total.
        Err(_) => 0,
    }
}

/// [`monotonic_ns`] as the IMU driver's clock, so IMU and radar stamps share one time base.
#[derive(Debug, Clone, Copy, Default)]
pub struct HostClock;

impl bno055::Clock for HostClock {
    fn now_ns(&self) -> u64 {
        monotonic_ns()
    }
    fn sleep(&self, d: std::time::Duration) {
        std::thread::sleep(d)
    }
}
