//! The host clock every stamp in radarmap is taken from.
//!
//! `CLOCK_MONOTONIC` in nanoseconds: it never jumps with NTP, and it is the same clock in every process on the
//! machine, so a subscriber can compute latency from a publisher's stamp.

/// Now, in nanoseconds of `CLOCK_MONOTONIC`.
pub fn monotonic_ns() -> u64 {
    match nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC) {
        Ok(t) => (t.tv_sec() as u64).saturating_mul(1_000_000_000).saturating_add(t.tv_nsec() as u64),
        // clock_gettime(CLOCK_MONOTONIC) cannot fail on Linux; 0 keeps the type total.
        Err(_) => 0,
    }
}
