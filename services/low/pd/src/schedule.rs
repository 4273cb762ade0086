//! Where the realtime PD's ticks lie (`[schedule] mode = "shared"`): on the run epoch's grid, just after the
//! state each tick uses is published, and at policy ticks just after the tracker's output is expected.
//!
//! Pure bookkeeping over times the caller passes in (unit tests drive it with made-up clocks): the run loop in
//! [`crate::run`] sleeps to [`TickPlan::next_wake_ns`], polls briefly for the state, and at a policy tick polls
//! for the targets until they come (the tick is then placed just after the tracker's output) or until
//! [`TickPlan::targets_deadline_ns`]. The offsets follow the measured 95th (state) and 99th (tracker) percentile
//! of their delay ([`rt_common::schedule::LagWindow`]) plus `schedule.margin_us`; the tracker's is reported.

use rt_common::schedule::{next_on_grid, phase_ns, LagWindow};
use serde::Serialize;

/// Before any state was seen: assume it is published this long after its physics deadline, ns.
const INITIAL_STATE_LAG_NS: u64 = 300_000;
/// Before any targets were seen: assume the tracker answers this long after its state, ns.
const INITIAL_TRACKER_LAG_NS: u64 = 1_000_000;
/// The quantile the state offset follows (a late state costs little: the tick polls on for it).
const STATE_QUANTILE: f64 = 0.95;
/// The quantile the tracker's expected delay follows.
const TRACKER_QUANTILE: f64 = 0.99;
/// How often the loop looks again while it waits for a state or targets, ns.
pub const POLL_NS: u64 = 20_000;

/// The PD's schedule in one realtime run.
#[derive(Debug, Clone)]
pub struct TickPlan {
    period_ns: u64,
    dt_ns: u64,
    margin_ns: u64,
    epoch_ns: Option<u64>,
    state_lag: LagWindow,
    tracker_lag: LagWindow,
    last_wake_ns: u64,
    /// Ticks that found no new state by their state deadline (ticked on the last one).
    pub late_state_ticks: u64,
    /// Policy ticks whose targets were not there at the state and were waited for.
    pub policy_tick_waits: u64,
    /// Policy ticks that reached their targets deadline without them (ticked with the previous targets).
    pub policy_tick_timeouts: u64,
}

/// The schedule's figures in the PD's report (`pd_instances[].schedule` in the summary).
#[derive(Debug, Default, Clone, Serialize)]
pub struct ScheduleReport {
    /// `shared` (run epoch), `state` (each state's arrival, a bridge) or `independent` (own clock).
    pub mode: String,
    /// The run epoch, monotonic ns (None: not on the shared schedule, or GO never came).
    pub epoch_ns: Option<u64>,
    /// Where the state deadline lay in the period at the end, µs after the physics deadline.
    pub state_offset_us: Option<f64>,
    /// How long after its state the tracker's output was expected at the end, µs.
    pub tracker_offset_us: Option<f64>,
    /// See [`TickPlan::late_state_ticks`].
    pub late_state_ticks: u64,
    /// See [`TickPlan::policy_tick_waits`].
    pub policy_tick_waits: u64,
    /// See [`TickPlan::policy_tick_timeouts`].
    pub policy_tick_timeouts: u64,
}

impl TickPlan {
    /// A plan for a PD ticking every `period_ns` over physics steps of `dt_ns`.
    pub fn new(period_ns: u64, dt_ns: u64, margin_ns: u64) -> Self {
        Self {
            period_ns,
            dt_ns: dt_ns.max(1),
            margin_ns,
            epoch_ns: None,
            state_lag: LagWindow::new(INITIAL_STATE_LAG_NS, STATE_QUANTILE),
            tracker_lag: LagWindow::new(INITIAL_TRACKER_LAG_NS, TRACKER_QUANTILE),
            last_wake_ns: 0,
            late_state_ticks: 0,
            policy_tick_waits: 0,
            policy_tick_timeouts: 0,
        }
    }

    /// The run epoch (from GO, or handed to a restarted PD).
    pub fn set_epoch(&mut self, epoch_ns: u64) {
        self.epoch_ns = Some(epoch_ns);
    }

    /// The run epoch, if known.
    pub fn epoch_ns(&self) -> Option<u64> {
        self.epoch_ns
    }

    /// Offset of the state deadline after each physics deadline: the states' lag plus the margin, at most
    /// half a period.
    pub fn state_offset_ns(&self) -> u64 {
        (self.state_lag.estimate_ns() + self.margin_ns).min(self.period_ns / 2)
    }

    /// The next tick's wake-up on the grid `epoch + k·period + state offset`, at least half a period after the
    /// previous one (so a shifting offset never gives two ticks for one state). None before the epoch is known.
    pub fn next_wake_ns(&mut self) -> Option<u64> {
        let e = self.epoch_ns?;
        let after = if self.last_wake_ns == 0 { e } else { self.last_wake_ns + self.period_ns / 2 };
        let wake = next_on_grid(e, self.period_ns, self.state_offset_ns(), after);
        self.last_wake_ns = wake;
        Some(wake)
    }

    /// Until when a tick that woke at `wake_ns` polls for a new state before ticking on the last one.
    pub fn state_deadline_ns(&self, wake_ns: u64) -> u64 {
        wake_ns + self.period_ns / 4
    }

    /// A state published at `stamp_ns` arrived: its lag behind its physics deadline feeds the state offset.
    pub fn on_state(&mut self, stamp_ns: u64) {
        if let Some(e) = self.epoch_ns {
            if stamp_ns >= e {
                self.state_lag.push(phase_ns(e, self.dt_ns, stamp_ns));
            }
        }
    }

    /// The driving policy's targets computed from a state published at `source_wall_ns` were published at
    /// `wall_ns`: the tracker's delay feeds the policy-tick offset.
    pub fn on_targets(&mut self, source_wall_ns: u64, wall_ns: u64) {
        if source_wall_ns > 0 && wall_ns >= source_wall_ns {
            self.tracker_lag.push(wall_ns - source_wall_ns);
        }
    }

    /// The latest a policy tick may wait for its targets after its state: `period − max(period/4, 0.5 ms)` (the
    /// command must still reach the sim, or the robot, before its next step).
    fn targets_cap_ns(&self) -> u64 {
        self.period_ns.saturating_sub((self.period_ns / 4).max(500_000))
    }

    /// When the tracker's output is expected after its state: its 99th-percentile delay plus the margin (at most
    /// the cap).
    pub fn tracker_offset_ns(&self) -> u64 {
        (self.tracker_lag.estimate_ns() + self.margin_ns).min(self.targets_cap_ns())
    }

    /// At a policy tick on a state published at `state_ns`: the latest time to wait for its targets (the cap: a
    /// late output is still worth the wait, because the torque computed from it is applied at the same next
    /// step; an output that never comes costs this tick's placement only).
    pub fn targets_deadline_ns(&self, state_ns: u64) -> u64 {
        state_ns + self.targets_cap_ns()
    }

    /// The figures for the report.
    pub fn report(&self, mode: &str) -> ScheduleReport {
        let seen = |w: &LagWindow, v: u64| (w.samples() > 0).then_some(v as f64 * 1e-3);
        ScheduleReport {
            mode: mode.into(),
            epoch_ns: self.epoch_ns,
            state_offset_us: seen(&self.state_lag, self.state_offset_ns()),
            tracker_offset_us: seen(&self.tracker_lag, self.tracker_offset_ns()),
            late_state_ticks: self.late_state_ticks,
            policy_tick_waits: self.policy_tick_waits,
            policy_tick_timeouts: self.policy_tick_timeouts,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;
    const US: u64 = 1_000;

    #[test]
    fn wakes_follow_the_epoch_grid_just_after_the_measured_state_lag() {
        let mut p = TickPlan::new(5 * MS, 5 * MS, 40 * US);
        assert_eq!(p.next_wake_ns(), None, "no epoch: no grid");
        let e = 1_000 * MS;
        p.set_epoch(e);
        // Before any state: the initial lag guess (300 µs) + margin.
        assert_eq!(p.next_wake_ns(), Some(e + 340 * US));
        for k in 1..=64 {
            p.on_state(e + k * 5 * MS + 120 * US); // states 120 µs after their physics deadline
        }
        assert_eq!(p.state_offset_ns(), 160 * US);
        assert_eq!(p.next_wake_ns(), Some(e + 5 * MS + 160 * US), "the next tick on the grid, after the state");
        assert_eq!(p.next_wake_ns(), Some(e + 10 * MS + 160 * US));
        assert_eq!(p.state_deadline_ns(e + 10 * MS), e + 10 * MS + 1_250 * US);
    }

    #[test]
    fn a_late_loop_skips_to_the_next_grid_point_without_double_ticks() {
        let mut p = TickPlan::new(2 * MS, 2 * MS, 40 * US);
        p.set_epoch(0);
        let w0 = p.next_wake_ns().unwrap();
        // The offset shrinks after the first wake: the next wake is still at least half a period later.
        for k in 0..64 {
            p.on_state(k * 2 * MS + 10 * US);
        }
        let w1 = p.next_wake_ns().unwrap();
        assert!(w1 >= w0 + MS, "{w0} → {w1}");
        assert_eq!(w1, 2 * MS + 50 * US);
    }

    #[test]
    fn policy_ticks_wait_for_the_tracker_at_most_until_before_the_next_step() {
        let mut p = TickPlan::new(5 * MS, 5 * MS, 40 * US);
        assert_eq!(p.tracker_offset_ns(), 1_040 * US, "initial guess 1 ms + margin");
        assert_eq!(p.targets_deadline_ns(100 * MS), 100 * MS + 3_750 * US, "the cap: period − period/4");
        for _ in 0..64 {
            p.on_targets(10 * MS, 10 * MS + 200 * US);
        }
        assert_eq!(p.tracker_offset_ns(), 240 * US);
        for _ in 0..64 {
            p.on_targets(10 * MS, 19 * MS); // a tracker slower than the period
        }
        assert_eq!(p.tracker_offset_ns(), 3_750 * US, "capped");
        assert_eq!(p.report("shared").tracker_offset_us, Some(3_750.0));
        let fast = TickPlan::new(2 * MS, 2 * MS, 40 * US);
        assert_eq!(fast.targets_deadline_ns(0), 1_500 * US, "500 Hz: period − 0.5 ms");
    }
}
