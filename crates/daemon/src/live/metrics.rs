//! Bounded measurements for a daemon that runs for days: a log-spaced histogram of durations (fixed size,
//! whatever the run length) and the calling thread's CPU clock.

/// Buckets per factor of ten.
const PER_DECADE: usize = 20;
/// Decades covered from 100 ns: 100 ns .. 1000 s.
const DECADES: usize = 10;
/// Smallest value resolved, ns.
const FLOOR_NS: f64 = 100.0;

/// A histogram of durations in ns: 20 log-spaced buckets per decade (quantiles to within 12 %) from 100 ns
/// to 1000 s, plus exact count, sum and max. 1.6 KiB whatever the number of samples.
#[derive(Debug, Clone, PartialEq)]
pub struct Histogram {
    buckets: Vec<u64>,
    count: u64,
    sum_ns: u64,
    max_ns: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self {
            buckets: vec![0; PER_DECADE * DECADES + 1],
            count: 0,
            sum_ns: 0,
            max_ns: 0,
        }
    }
}

impl Histogram {
    /// Adds one duration.
    pub fn record(&mut self, ns: u64) {
        let i = if (ns as f64) < FLOOR_NS {
            0
        } else {
            (((ns as f64 / FLOOR_NS).log10() * PER_DECADE as f64).floor() as usize + 1)
                .min(self.buckets.len() - 1)
        };
        if let Some(b) = self.buckets.get_mut(i) {
            *b += 1;
        }
        self.count += 1;
        self.sum_ns = self.sum_ns.saturating_add(ns);
        self.max_ns = self.max_ns.max(ns);
    }

    /// Samples recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Mean, ns (0 when empty).
    pub fn mean_ns(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum_ns as f64 / self.count as f64
        }
    }

    /// Largest sample, ns.
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// The `q` quantile (0..=1), ns: the upper edge of the bucket that holds it (capped by the max), so it
    /// never understates. 0 when empty.
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &n) in self.buckets.iter().enumerate() {
            seen += n;
            if seen >= rank {
                let upper = FLOOR_NS * 10f64.powf(i as f64 / PER_DECADE as f64);
                return (upper as u64).min(self.max_ns);
            }
        }
        self.max_ns
    }

    /// `p50 a µs, p99 b µs, max c µs (n samples)`.
    pub fn summary_us(&self) -> String {
        format!(
            "p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs, mean {:.1} µs ({} samples)",
            self.quantile_ns(0.5) as f64 / 1e3,
            self.quantile_ns(0.99) as f64 / 1e3,
            self.max_ns as f64 / 1e3,
            self.mean_ns() / 1e3,
            self.count
        )
    }
}

/// CPU time of the calling thread, ns (`CLOCK_THREAD_CPUTIME_ID`; 0 if unavailable).
pub fn thread_cpu_ns() -> u64 {
    match nix::time::clock_gettime(nix::time::ClockId::CLOCK_THREAD_CPUTIME_ID) {
        Ok(t) => (t.tv_sec() as u64)
            .saturating_mul(1_000_000_000)
            .saturating_add(t.tv_nsec() as u64),
        Err(_) => 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_bracket_the_samples() {
        let mut h = Histogram::default();
        for v in 1..=1000u64 {
            h.record(v * 1000); // 1 µs .. 1 ms
        }
        assert_eq!(h.count(), 1000);
        let p50 = h.quantile_ns(0.5);
        assert!((500_000..=570_000).contains(&p50), "{p50}");
        let p99 = h.quantile_ns(0.99);
        assert!((990_000..=1_000_000).contains(&p99), "{p99}");
        assert_eq!(h.max_ns(), 1_000_000);
        assert_eq!(Histogram::default().quantile_ns(0.5), 0);
        h.record(u64::MAX / 4);
        assert_eq!(h.max_ns(), u64::MAX / 4);
    }
}
