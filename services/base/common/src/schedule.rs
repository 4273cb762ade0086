//! The run's shared realtime schedule: one epoch (monotonic ns) from the supervisor's GO, from which every
//! realtime process derives its own absolute deadlines, and the adaptive offsets that place a tick just after
//! what it consumes is expected (a state after its physics step, a tracker output after its state).
//!
//! Nobody waits for anybody: each process keeps its own deadline loop; an offset only says *where* in the
//! period its deadline lies, and a wait for an input always has an absolute deadline of its own.

/// Environment variable through which the supervisor hands the run epoch to a process it starts after GO
/// (a restart or a swap), so that the newcomer joins the same grid.
pub const EPOCH_ENV: &str = "G1RT_RUN_EPOCH_NS";

/// The run epoch in a GO message's `args[0]` (monotonic ns; 0 or absent: GO carries none).
pub fn epoch_from_go_arg(arg0: f64) -> Option<u64> {
    (arg0.is_finite() && arg0 >= 1.0).then(|| arg0.round() as u64)
}

/// The run epoch handed over in [`EPOCH_ENV`], if any.
pub fn epoch_from_env() -> Option<u64> {
    std::env::var(EPOCH_ENV).ok()?.trim().parse().ok().filter(|&e| e > 0)
}

/// The first grid point `epoch + k·period + offset` (k ≥ 0) strictly after `after_ns`.
pub fn next_on_grid(epoch_ns: u64, period_ns: u64, offset_ns: u64, after_ns: u64) -> u64 {
    let first = epoch_ns + offset_ns;
    if after_ns < first || period_ns == 0 {
        return first;
    }
    let k = (after_ns - first) / period_ns + 1;
    first + k * period_ns
}

/// Position of `t_ns` within its period of the grid `epoch + k·period` (how long after the last grid point).
pub fn phase_ns(epoch_ns: u64, period_ns: u64, t_ns: u64) -> u64 {
    if t_ns < epoch_ns || period_ns == 0 {
        return 0;
    }
    (t_ns - epoch_ns) % period_ns
}

/// A high quantile of the last [`LagWindow::LEN`] samples of a delay (e.g. how long after its physics
/// deadline a state is published), recomputed every [`LagWindow::EVERY`] samples: robust to a single spike
/// (unlike a running maximum) and follows a drift within a window. Fixed size: no allocation.
#[derive(Debug, Clone)]
pub struct LagWindow {
    ring: [u64; Self::LEN],
    n: usize,
    quantile: f64,
    estimate_ns: u64,
}

impl LagWindow {
    /// Samples kept.
    pub const LEN: usize = 64;
    /// The estimate is recomputed every this many samples.
    pub const EVERY: usize = 8;

    /// A window whose estimate is `initial_ns` until the first [`EVERY`](Self::EVERY) samples came in, and then
    /// the `quantile` (0..=1) of the samples kept.
    pub fn new(initial_ns: u64, quantile: f64) -> Self {
        Self { ring: [0; Self::LEN], n: 0, quantile: quantile.clamp(0.0, 1.0), estimate_ns: initial_ns }
    }

    /// Adds a sample.
    #[inline]
    pub fn push(&mut self, ns: u64) {
        self.ring[self.n % Self::LEN] = ns;
        self.n += 1;
        if self.n % Self::EVERY == 0 {
            let len = self.n.min(Self::LEN);
            let mut v = self.ring;
            let s = &mut v[..len];
            let i = ((len - 1) as f64 * self.quantile).round() as usize;
            let (_, q, _) = s.select_nth_unstable(i);
            self.estimate_ns = *q;
        }
    }

    /// The current estimate, ns.
    #[inline]
    pub fn estimate_ns(&self) -> u64 {
        self.estimate_ns
    }

    /// Samples seen.
    pub fn samples(&self) -> usize {
        self.n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_points_are_strictly_after_and_on_the_epoch_grid() {
        assert_eq!(next_on_grid(1_000, 100, 10, 0), 1_010);
        assert_eq!(next_on_grid(1_000, 100, 10, 1_009), 1_010);
        assert_eq!(next_on_grid(1_000, 100, 10, 1_010), 1_110, "strictly after");
        assert_eq!(next_on_grid(1_000, 100, 10, 1_555), 1_610);
        assert_eq!(phase_ns(1_000, 100, 1_555), 55);
        assert_eq!(phase_ns(1_000, 100, 900), 0);
    }

    #[test]
    fn epochs_come_from_go_or_the_environment() {
        assert_eq!(epoch_from_go_arg(12_345_678_901_234.0), Some(12_345_678_901_234));
        assert_eq!(epoch_from_go_arg(0.0), None);
        assert_eq!(epoch_from_go_arg(f64::NAN), None);
    }

    #[test]
    fn the_window_follows_a_high_quantile_and_ignores_one_spike() {
        let mut w = LagWindow::new(500, 0.95);
        assert_eq!(w.estimate_ns(), 500);
        for i in 0..64 {
            w.push(if i == 30 { 3_000_000 } else { 100 + i });
        }
        assert!(w.estimate_ns() < 200, "one spike in 64 is above the 95th percentile: {}", w.estimate_ns());
        for _ in 0..64 {
            w.push(1_000);
        }
        assert_eq!(w.estimate_ns(), 1_000, "a drift is followed within a window");
    }
}
