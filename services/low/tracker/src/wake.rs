//! When the realtime tracker looks for its next policy-tick state (`[schedule] mode = "shared"`): phase-locked
//! to the policy-tick states it has seen (each one period after the last), it sleeps until just before the next
//! is due, then polls closely until it comes — instead of polling every 150 µs all the time (the independent
//! schedule), which wakes it late by up to a poll interval. Pure: the caller passes its clock.

/// Start polling this long before a policy-tick state is due, ns.
pub const EARLY_NS: u64 = 200_000;
/// Poll interval while a policy-tick state is due, ns.
pub const DUE_POLL_NS: u64 = 20_000;
/// Poll interval when nothing is expected (the independent schedule, no state yet, or one missing), ns.
pub const IDLE_POLL_NS: u64 = 150_000;
/// Longest sleep before a due state (control messages and heartbeats stay timely), ns.
pub const MAX_SLEEP_NS: u64 = 1_000_000;

/// The tracker's wake-up plan.
#[derive(Debug, Clone, Copy)]
pub struct PolicyWake {
    phase_locked: bool,
    period_ns: u64,
    next_ns: u64,
}

impl PolicyWake {
    /// A plan for policy ticks every `period_ns`; `phase_locked` false polls every [`IDLE_POLL_NS`].
    pub fn new(phase_locked: bool, period_ns: u64) -> Self {
        Self { phase_locked, period_ns, next_ns: 0 }
    }

    /// A policy-tick state published at `stamp_ns` was seen: the next is due one period later.
    pub fn on_policy_state(&mut self, stamp_ns: u64) {
        self.next_ns = stamp_ns + self.period_ns;
    }

    /// Until when to sleep at `now_ns` when no state was waiting (absolute, monotonic ns).
    pub fn sleep_until_ns(&self, now_ns: u64) -> u64 {
        if !self.phase_locked || self.next_ns == 0 {
            return now_ns + IDLE_POLL_NS;
        }
        if now_ns + EARLY_NS < self.next_ns {
            return (self.next_ns - EARLY_NS).min(now_ns + MAX_SLEEP_NS);
        }
        if now_ns <= self.next_ns + self.period_ns {
            return now_ns + DUE_POLL_NS;
        }
        now_ns + IDLE_POLL_NS
    }
}

/// Lockstep: the tracker only acts on policy-tick states, but polling (yielding) for every state takes CPU
/// from the PD it shares a core with (`schedule.lockstep_pin`). After each policy tick it sleeps once, for half
/// the measured wall interval between policy ticks, then polls again: the next policy tick cannot come sooner
/// than the physics steps between them, and a late wake-up only costs wall time, never the trajectory (the PD
/// waits for the targets of the exact state).
#[derive(Debug, Clone, Copy, Default)]
pub struct LockstepIdle {
    interval_ns: f64,
    last_ns: u64,
    slept: bool,
}

impl LockstepIdle {
    /// A policy tick was answered at `now_ns`.
    pub fn on_policy_tick(&mut self, now_ns: u64) {
        if self.last_ns > 0 && now_ns > self.last_ns {
            let d = (now_ns - self.last_ns) as f64;
            self.interval_ns = if self.interval_ns == 0.0 { d } else { 0.9 * self.interval_ns + 0.1 * d };
        }
        self.last_ns = now_ns;
        self.slept = false;
    }

    /// With nothing to read at `now_ns`: Some(deadline) to sleep until once after a policy tick, else None
    /// (poll on).
    pub fn sleep_until_ns(&mut self, now_ns: u64) -> Option<u64> {
        if self.slept || self.interval_ns == 0.0 {
            return None;
        }
        self.slept = true;
        let t = self.last_ns + (self.interval_ns / 2.0) as u64;
        (t > now_ns + DUE_POLL_NS).then_some(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn sleeps_until_just_before_the_next_policy_state_then_polls_closely() {
        let mut w = PolicyWake::new(true, 20 * MS);
        assert_eq!(w.sleep_until_ns(5 * MS), 5 * MS + IDLE_POLL_NS, "nothing seen yet");
        w.on_policy_state(100 * MS);
        assert_eq!(w.sleep_until_ns(101 * MS), 102 * MS, "long before: at most 1 ms per sleep");
        assert_eq!(w.sleep_until_ns(119 * MS), 120 * MS - EARLY_NS);
        assert_eq!(w.sleep_until_ns(120 * MS - 100_000), 120 * MS - 100_000 + DUE_POLL_NS, "due: close polls");
        assert_eq!(w.sleep_until_ns(125 * MS), 125 * MS + DUE_POLL_NS, "late: still close");
        assert_eq!(w.sleep_until_ns(141 * MS), 141 * MS + IDLE_POLL_NS, "a period overdue: missing, idle polls");
        let free = PolicyWake::new(false, 20 * MS);
        let mut idle = LockstepIdle::default();
        idle.on_policy_tick(MS);
        assert_eq!(idle.sleep_until_ns(MS), None, "one tick: no interval yet");
        idle.on_policy_tick(MS + 400_000);
        assert_eq!(idle.sleep_until_ns(MS + 410_000), Some(MS + 600_000), "half the interval after the tick");
        assert_eq!(idle.sleep_until_ns(MS + 420_000), None, "once per policy tick");
        assert_eq!(free.sleep_until_ns(119 * MS), 119 * MS + IDLE_POLL_NS, "independent schedule: always idle polls");
    }
}
