//! HdrHistogram helpers: preallocated histograms (recording never allocates), the summary fields of
//! `latest.json` and ~40 quantile points for the plots.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// 1 ns .. 100 s at 3 significant digits; allocated once, so recording never allocates.
pub fn new_hist() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("histogram bounds")
}

/// Percentile summary of one histogram (ns).
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
pub struct Summary {
    /// Recorded values.
    pub samples: u64,
    /// Median.
    pub p50_ns: u64,
    /// 90th percentile.
    pub p90_ns: u64,
    /// 99th percentile.
    pub p99_ns: u64,
    /// 99.9th percentile.
    pub p999_ns: u64,
    /// Largest.
    pub max_ns: u64,
}

impl Summary {
    /// From a histogram (all zero when empty).
    pub fn of(h: &Histogram<u64>) -> Self {
        if h.is_empty() {
            return Self::default();
        }
        Self {
            samples: h.len(),
            p50_ns: h.value_at_quantile(0.5),
            p90_ns: h.value_at_quantile(0.9),
            p99_ns: h.value_at_quantile(0.99),
            p999_ns: h.value_at_quantile(0.999),
            max_ns: h.max(),
        }
    }
}

/// The quantiles plotted: 0.05..0.90 linearly, then 1 − 10^−x for x = 1.0..5.0 (step 0.2), then 1.
pub fn quantile_points() -> Vec<f64> {
    let mut q: Vec<f64> = (1..=18).map(|i| i as f64 * 0.05).collect();
    q.extend((0..=20).map(|i| 1.0 - 10f64.powf(-(1.0 + i as f64 * 0.2))));
    q.push(1.0);
    q.dedup_by(|a, b| (*a - *b).abs() < 1e-12);
    q
}

/// `[[quantile, ns], …]` at [`quantile_points`].
pub fn quantiles(h: &Histogram<u64>) -> Vec<[f64; 2]> {
    if h.is_empty() {
        return Vec::new();
    }
    quantile_points().into_iter().map(|q| [q, h.value_at_quantile(q) as f64]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn about_forty_points_increasing() {
        let q = quantile_points();
        assert!((38..=42).contains(&q.len()), "{}", q.len());
        assert!(q.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn summary_is_ordered() {
        let mut h = new_hist();
        for v in 1..=10_000u64 {
            h.record(v * 7).unwrap();
        }
        let s = Summary::of(&h);
        assert_eq!(s.samples, 10_000);
        assert!(s.p50_ns <= s.p90_ns && s.p90_ns <= s.p99_ns && s.p99_ns <= s.p999_ns && s.p999_ns <= s.max_ns);
    }
}
