//! Allocation-free latency histogram (1 µs buckets up to 100 ms) for the report's percentiles.

/// Buckets of 1 µs; the last one takes everything above.
const BUCKETS: usize = 100_000;

/// A fixed histogram of microsecond values.
pub struct LatencyHist {
    counts: Box<[u32]>,
    n: u64,
    max_us: u64,
    sum_us: u64,
}

impl Default for LatencyHist {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHist {
    /// Empty histogram (allocated once).
    pub fn new() -> Self {
        Self { counts: vec![0u32; BUCKETS].into_boxed_slice(), n: 0, max_us: 0, sum_us: 0 }
    }
    /// Records a value in ns.
    #[inline]
    pub fn record_ns(&mut self, ns: u64) {
        let us = ns / 1000;
        self.counts[(us as usize).min(BUCKETS - 1)] += 1;
        self.n += 1;
        self.max_us = self.max_us.max(us);
        self.sum_us += us;
    }
    /// Samples.
    pub fn len(&self) -> u64 {
        self.n
    }
    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }
    /// The `p` quantile (0..1), µs; None when empty.
    pub fn quantile_us(&self, p: f64) -> Option<u64> {
        if self.n == 0 {
            return None;
        }
        let rank = ((p * self.n as f64).ceil() as u64).clamp(1, self.n);
        let mut acc = 0u64;
        for (i, c) in self.counts.iter().enumerate() {
            acc += *c as u64;
            if acc >= rank {
                return Some(i as u64);
            }
        }
        Some(self.max_us)
    }
    /// Largest value, µs.
    pub fn max_us(&self) -> u64 {
        self.max_us
    }
    /// Mean, µs.
    pub fn mean_us(&self) -> Option<f64> {
        (self.n > 0).then(|| self.sum_us as f64 / self.n as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn quantiles() {
        let mut h = LatencyHist::new();
        for us in 1..=100u64 {
            h.record_ns(us * 1000);
        }
        assert_eq!(h.quantile_us(0.5), Some(50));
        assert_eq!(h.quantile_us(0.99), Some(99));
        assert_eq!(h.max_us(), 100);
    }
}
