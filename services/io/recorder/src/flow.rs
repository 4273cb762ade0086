//! Lockstep flow control: which state sequence number the recorder may acknowledge.
//!
//! The ack `taken_through_seq = n` promises that state `S_n` and every `MotorCommand` with
//! `source_seq ≤ n` have been taken out of the shared-memory queues. In lockstep the sim publishes
//! `S_{n+1}` only after the PD's command for `S_n` (or after giving up waiting for it), so once the
//! recorder has taken `S_m` **and then** drained the command queue, every command that will ever
//! exist for a state before `S_m` has been taken. `S_m` itself is covered when it is no PD tick or
//! its command has already arrived. The order matters: drain states, then commands, then call
//! [`AckTracker::commands_drained`]. A missing command (PD restarted, sim timed out) never stalls
//! the ack: it is only ever waited for on the newest state.

/// Computes the ack.
#[derive(Debug, Clone, Default)]
pub struct AckTracker {
    /// Newest state taken: (seq, is a PD tick).
    newest: Option<(u64, bool)>,
    /// Newest state as of the last command drain.
    at_drain: Option<(u64, bool)>,
    /// Largest command `source_seq` taken since the states' sequence last restarted.
    cmd_max: Option<u64>,
    /// What may be acked now.
    confirmed: Option<u64>,
    /// What was last published.
    published: Option<u64>,
}

impl AckTracker {
    /// A state was taken.
    pub fn on_state(&mut self, seq: u64, pd_tick: bool) {
        if let Some((prev, _)) = self.newest {
            if seq < prev {
                // A new sim instance (or a reset of its counter): start over.
                *self = Self { published: None, ..Default::default() };
            }
        }
        self.newest = Some((seq, pd_tick));
    }

    /// A command computed from state `source_seq` was taken.
    pub fn on_command(&mut self, source_seq: u64) {
        self.cmd_max = Some(self.cmd_max.map_or(source_seq, |m| m.max(source_seq)));
    }

    /// The command queue was drained after the states taken so far.
    pub fn commands_drained(&mut self) {
        self.at_drain = self.newest;
        let Some((m, pd)) = self.at_drain else { return };
        let covered = !pd || self.cmd_max.is_some_and(|c| c >= m);
        let through = if covered { Some(m) } else { m.checked_sub(1) };
        if through > self.confirmed || self.confirmed.is_none() {
            self.confirmed = through;
        }
    }

    /// The ack that may be sent now.
    pub fn confirmed(&self) -> Option<u64> {
        self.confirmed
    }

    /// The ack to publish, if it advanced by at least `min_step` since the last one published (or at
    /// all, when `min_step` is 0); marks it published.
    pub fn take(&mut self, min_step: u64) -> Option<u64> {
        let c = self.confirmed?;
        let due = match self.published {
            None => true,
            Some(p) => c > p && c - p >= min_step.max(1),
        };
        if due {
            self.published = Some(c);
            Some(c)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn waits_for_the_command_of_the_newest_pd_tick_only() {
        let mut a = AckTracker::default();
        a.on_state(0, true);
        a.commands_drained();
        assert_eq!(a.confirmed(), None, "S_0 is a PD tick without its command yet");
        a.on_command(0);
        a.on_state(1, true);
        a.commands_drained();
        assert_eq!(a.confirmed(), Some(0));
        a.on_command(1);
        a.commands_drained();
        assert_eq!(a.confirmed(), Some(1));
    }

    #[test]
    fn a_missing_command_does_not_stall() {
        let mut a = AckTracker::default();
        for n in 0..10 {
            a.on_state(n, true);
            // The PD never answers.
        }
        a.commands_drained();
        assert_eq!(a.confirmed(), Some(8));
    }

    #[test]
    fn non_pd_ticks_are_acked_at_once() {
        let mut a = AckTracker::default();
        a.on_state(0, false);
        a.on_state(1, false);
        a.commands_drained();
        assert_eq!(a.confirmed(), Some(1));
    }

    #[test]
    fn publishing_honours_the_step_and_never_goes_back() {
        let mut a = AckTracker::default();
        a.on_state(10, false);
        a.commands_drained();
        assert_eq!(a.take(64), Some(10));
        a.on_state(20, false);
        a.commands_drained();
        assert_eq!(a.take(64), None);
        assert_eq!(a.take(0), Some(20));
        assert_eq!(a.take(0), None);
        // Restarted sim: the counter starts over.
        a.on_state(0, false);
        a.commands_drained();
        assert_eq!(a.take(64), Some(0));
    }
}
