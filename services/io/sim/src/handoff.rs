//! Lockstep hand-off figures: where a step's wall time goes outside MuJoCo. For every physics step the sim waits
//! for the PD's command computed from the state it just published; the wait splits into the PD's response (state
//! published → command published: the PD's wake-up, its law, and at policy ticks the tracker's inference) and the
//! sim's own wake-up (command published → taken). Recorded without allocating.

use serde::Serialize;

/// One hand-off hop's figures.
#[derive(Debug, Default, Clone, Serialize)]
pub struct HopReport {
    /// Hand-offs measured.
    pub samples: u64,
    /// Mean, ns.
    pub mean_ns: f64,
    /// Median, ns.
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
}

/// The sim's lockstep hand-off report (`sim.lockstep_handoff` in the summary).
#[derive(Debug, Default, Clone, Serialize)]
pub struct HandoffReport {
    /// State published → the PD's command published, at steps without a policy tick.
    pub pd_response: HopReport,
    /// The same at policy ticks (includes the tracker's wake-up and inference).
    pub pd_response_policy_tick: HopReport,
    /// The PD's command published → taken by the sim.
    pub sim_wake: HopReport,
}

struct Hop {
    hist: hdrhistogram::Histogram<u64>,
    sum_ns: f64,
}

impl Hop {
    fn new() -> Self {
        Self { hist: hdrhistogram::Histogram::new_with_bounds(1, 10_000_000_000, 2).expect("bounds"), sum_ns: 0.0 }
    }

    #[inline]
    fn record(&mut self, ns: u64) {
        let _ = self.hist.record(ns.max(1));
        self.sum_ns += ns as f64;
    }

    fn report(&self) -> HopReport {
        let n = self.hist.len();
        if n == 0 {
            return HopReport::default();
        }
        HopReport {
            samples: n,
            mean_ns: self.sum_ns / n as f64,
            p50_ns: self.hist.value_at_quantile(0.5),
            p99_ns: self.hist.value_at_quantile(0.99),
        }
    }
}

/// Records the lockstep hand-offs.
pub struct HandoffMeter {
    pd: Hop,
    pd_policy: Hop,
    sim: Hop,
}

impl Default for HandoffMeter {
    fn default() -> Self {
        Self::new()
    }
}

impl HandoffMeter {
    /// An empty meter.
    pub fn new() -> Self {
        Self { pd: Hop::new(), pd_policy: Hop::new(), sim: Hop::new() }
    }

    /// The command for a state published at `state_ns` was published at `cmd_ns` and taken at `taken_ns`.
    #[inline]
    pub fn record(&mut self, state_ns: u64, cmd_ns: u64, taken_ns: u64, policy_tick: bool) {
        if state_ns == 0 || cmd_ns < state_ns || taken_ns < cmd_ns {
            return;
        }
        if policy_tick {
            self.pd_policy.record(cmd_ns - state_ns);
        } else {
            self.pd.record(cmd_ns - state_ns);
        }
        self.sim.record(taken_ns - cmd_ns);
    }

    /// The figures.
    pub fn report(&self) -> HandoffReport {
        HandoffReport { pd_response: self.pd.report(), pd_response_policy_tick: self.pd_policy.report(), sim_wake: self.sim.report() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hops_split_by_policy_tick_and_ignore_clock_inversions() {
        let mut m = HandoffMeter::new();
        m.record(1_000, 4_000, 5_000, false);
        m.record(1_000, 21_000, 22_000, true);
        m.record(1_000, 500, 600, false); // command stamped before the state: not a hand-off of this state
        let r = m.report();
        assert_eq!((r.pd_response.samples, r.pd_response_policy_tick.samples, r.sim_wake.samples), (1, 1, 2));
        assert_eq!(r.pd_response.mean_ns, 3_000.0);
        assert_eq!(r.pd_response_policy_tick.mean_ns, 20_000.0);
        assert_eq!(r.sim_wake.mean_ns, 1_000.0);
    }
}
