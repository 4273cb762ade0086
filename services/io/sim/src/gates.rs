//! Lockstep gates: what the sim waits for between publishing state `S_n` and integrating step `n`.
//!
//! Three peers can hold a lockstep step, each through one *gate*. Which gates apply to a state is decided once,
//! when the state is published ([`Needs::for_state`]: its flags and whether the recorder gate is on); the sim
//! loop then asks [`LockstepGates::poll`] "may I step n?" until the answer is [`Verdict::Step`] or
//! [`Verdict::Stop`], snoozing (spin → yield → sleep) while it is [`Verdict::Wait`]. Gates are passed in
//! order; a released gate hands over to the next one in the same poll.
//!
//! | gate | applies to | released when | peer gone (no publisher) | signal (SIGTERM/SIGINT) | STOP control |
//! |---|---|---|---|---|---|
//! | [`Gate::Recorder`] | every state | unacked states `n + 1 − (acked + 1) ≤ max_lag` | released | released, run goes on | not read |
//! | [`Gate::Supervisor`] | states flagged for the supervisor's decisions | acked through `≥ n` | released | released, run goes on | stops |
//! | [`Gate::Pd`] | PD ticks | the command with `source_seq = n` was taken | keeps waiting (a crashed PD is restarted) | stops | stops |
//!
//! States of one step: `Armed(n)` → `Waiting(Recorder)` → `Waiting(Supervisor)` → `Waiting(Pd)` → `Open`, each
//! `Waiting` skipped when its gate does not apply, or left at once when it is already released; from any
//! `Waiting` a stop leads to `Stopped`. No gate times out: the PD gate reports [`Verdict::Stalled`] once per
//! wait after [`PD_STALL_NS`] (the sim logs it) and goes on waiting. "Acked through n" survives from step to
//! step (acks only raise it), so an ack that came early releases later states at once. A STOP stamped with a
//! sim time is not a stop here: the peers' [`Peers::stop_now`] remembers it and the run ends at that time.
//!
//! The wall time spent in each gate is summed ([`LockstepGates::waited_ns`]) for the sim's report. The machine
//! reads its peers only through [`Peers`] and the clock only through `now_ns`: unit tests drive it with fakes.

/// One thing a lockstep step can wait for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Gate {
    /// The recorder's ack (flow control: the recording stays lossless).
    Recorder,
    /// The supervisor's ack that it has taken its decisions on this state (deterministic top layer).
    Supervisor,
    /// The PD's command computed from this state.
    Pd,
}

impl Gate {
    /// All gates, in the order they are passed.
    pub const ALL: [Gate; 3] = [Gate::Recorder, Gate::Supervisor, Gate::Pd];

    fn index(self) -> usize {
        match self {
            Gate::Recorder => 0,
            Gate::Supervisor => 1,
            Gate::Pd => 2,
        }
    }
}

/// What the sim loop does next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Every gate that applies is released: take step n.
    Step,
    /// Held by this gate: snooze, then poll again.
    Wait(Gate),
    /// Held by this gate for longer than its stall limit (once per wait): log it, then as `Wait`.
    Stalled(Gate),
    /// Stop the run (a signal or a STOP while waiting).
    Stop,
}

/// The gates that apply to one state.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Needs {
    /// Recorder flow control.
    pub recorder: bool,
    /// The supervisor's decisions on this state.
    pub supervisor: bool,
    /// The PD's command for this state.
    pub pd: bool,
}

impl Needs {
    /// The gates of a lockstep state with `flags` (`shared_types::state_flags`): the recorder gate always
    /// (released at once when no recorder runs), the supervisor's on TASK_TICK states, the PD's on PD ticks.
    pub fn for_state(flags: u32) -> Self {
        use shared_types::state_flags::{PD_TICK, TASK_TICK};
        Self { recorder: true, supervisor: flags & TASK_TICK != 0, pd: flags & PD_TICK != 0 }
    }

    fn get(self, g: Gate) -> bool {
        match g {
            Gate::Recorder => self.recorder,
            Gate::Supervisor => self.supervisor,
            Gate::Pd => self.pd,
        }
    }
}

/// What the gates read from their peers: iceoryx2 subscribers in the sim, fakes in the tests.
pub trait Peers {
    /// Drains the acks of `gate` (Recorder or Supervisor): the highest "acked through" received, if any.
    fn acked_through(&mut self, gate: Gate) -> anyhow::Result<Option<u64>>;
    /// Somebody publishes the acks of `gate`.
    fn present(&self, gate: Gate) -> bool;
    /// Drains the PD's commands; true when the one computed from state `n` was among them (and was taken).
    fn take_command(&mut self, n: u64) -> anyhow::Result<bool>;
    /// SIGTERM/SIGINT arrived.
    fn signal(&self) -> bool;
    /// Reads the control channel while waiting: true on a STOP that ends the run now.
    fn stop_now(&mut self) -> anyhow::Result<bool>;
}

/// How long the PD gate waits before it reports [`Verdict::Stalled`], ns.
pub const PD_STALL_NS: u64 = 5_000_000_000;

/// The lockstep gates of the sim loop (see the module doc for states and transitions).
#[derive(Debug, Clone)]
pub struct LockstepGates {
    /// Largest number of unacked states the recorder may lag.
    recorder_max_lag: u64,
    /// Highest "acked through" of the recorder and of the supervisor so far.
    acked: [Option<u64>; 2],
    /// The state being gated.
    n: u64,
    needs: Needs,
    /// The gate being waited on (None: open, or not armed).
    current: Option<Gate>,
    /// When the current gate was entered, ns.
    since_ns: u64,
    stall_reported: bool,
    waited_ns: [u64; 3],
}

impl LockstepGates {
    /// Gates with the recorder allowed to lag `recorder_max_lag` states.
    pub fn new(recorder_max_lag: u64) -> Self {
        Self {
            recorder_max_lag,
            acked: [None; 2],
            n: 0,
            needs: Needs::default(),
            current: None,
            since_ns: 0,
            stall_reported: false,
            waited_ns: [0; 3],
        }
    }

    /// Arms the gates `needs` for state `n` (the sequence number of the state just published).
    pub fn arm(&mut self, n: u64, needs: Needs) {
        self.n = n;
        self.needs = needs;
        self.current = None;
    }

    /// "May I step n?": reads the peers of the gate held and of those after it until one holds or all are
    /// released. `now_ns` is the monotonic clock (wait times and the PD stall report).
    pub fn poll(&mut self, peers: &mut impl Peers, now_ns: u64) -> anyhow::Result<Verdict> {
        loop {
            let gate = match self.current {
                Some(g) => g,
                None => match self.next_after(None) {
                    Some(g) => self.enter(g, now_ns),
                    None => return Ok(Verdict::Step),
                },
            };
            let verdict = self.check(gate, peers, now_ns)?;
            match verdict {
                Some(v) => return Ok(v),
                None => {
                    self.waited_ns[gate.index()] += now_ns.saturating_sub(self.since_ns);
                    match self.next_after(Some(gate)) {
                        Some(g) => {
                            self.enter(g, now_ns);
                        }
                        None => {
                            self.needs = Needs::default();
                            self.current = None;
                            return Ok(Verdict::Step);
                        }
                    }
                }
            }
        }
    }

    /// Wall time spent waiting in `gate` so far, ns.
    pub fn waited_ns(&self, gate: Gate) -> u64 {
        self.waited_ns[gate.index()]
    }

    /// The highest "acked through" seen from the peer of `gate` (Recorder or Supervisor).
    pub fn acked(&self, gate: Gate) -> Option<u64> {
        match gate {
            Gate::Recorder => self.acked[0],
            Gate::Supervisor => self.acked[1],
            Gate::Pd => None,
        }
    }

    fn next_after(&self, g: Option<Gate>) -> Option<Gate> {
        let from = g.map_or(0, |g| g.index() + 1);
        Gate::ALL[from..].iter().copied().find(|&g| self.needs.get(g))
    }

    fn enter(&mut self, g: Gate, now_ns: u64) -> Gate {
        self.current = Some(g);
        self.since_ns = now_ns;
        self.stall_reported = false;
        g
    }

    /// One look at `gate`: None when it is released, else what the loop does.
    fn check(&mut self, gate: Gate, peers: &mut impl Peers, now_ns: u64) -> anyhow::Result<Option<Verdict>> {
        match gate {
            Gate::Recorder | Gate::Supervisor => {
                let k = gate.index();
                if let Some(a) = peers.acked_through(gate)? {
                    self.acked[k] = Some(self.acked[k].map_or(a, |x| x.max(a)));
                }
                let max_lag = if gate == Gate::Recorder { self.recorder_max_lag } else { 0 };
                let lag = (self.n + 1).saturating_sub(self.acked[k].map_or(0, |a| a + 1));
                if lag <= max_lag || !peers.present(gate) || peers.signal() {
                    return Ok(None);
                }
                if gate == Gate::Supervisor && peers.stop_now()? {
                    return Ok(Some(self.stop(gate, now_ns)));
                }
                Ok(Some(Verdict::Wait(gate)))
            }
            Gate::Pd => {
                if peers.take_command(self.n)? {
                    return Ok(None);
                }
                if peers.signal() {
                    return Ok(Some(self.stop(gate, now_ns)));
                }
                let stalled = !self.stall_reported && now_ns.saturating_sub(self.since_ns) > PD_STALL_NS;
                if peers.stop_now()? {
                    return Ok(Some(self.stop(gate, now_ns)));
                }
                if stalled {
                    self.stall_reported = true;
                    return Ok(Some(Verdict::Stalled(gate)));
                }
                Ok(Some(Verdict::Wait(gate)))
            }
        }
    }

    fn stop(&mut self, gate: Gate, now_ns: u64) -> Verdict {
        self.waited_ns[gate.index()] += now_ns.saturating_sub(self.since_ns);
        self.current = None;
        self.needs = Needs::default();
        Verdict::Stop
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::state_flags;
    use std::collections::VecDeque;

    /// Peers scripted by the test: acks and commands arrive when pushed.
    #[derive(Default)]
    struct Fake {
        recorder_acks: VecDeque<u64>,
        supervisor_acks: VecDeque<u64>,
        recorder_present: bool,
        supervisor_present: bool,
        /// `source_seq` of the commands that arrive.
        commands: VecDeque<u64>,
        signal: bool,
        stop: bool,
        stop_reads: u32,
    }

    impl Peers for Fake {
        fn acked_through(&mut self, gate: Gate) -> anyhow::Result<Option<u64>> {
            let q = if gate == Gate::Recorder { &mut self.recorder_acks } else { &mut self.supervisor_acks };
            Ok(q.drain(..).max())
        }
        fn present(&self, gate: Gate) -> bool {
            if gate == Gate::Recorder {
                self.recorder_present
            } else {
                self.supervisor_present
            }
        }
        fn take_command(&mut self, n: u64) -> anyhow::Result<bool> {
            Ok(self.commands.drain(..).any(|s| s == n))
        }
        fn signal(&self) -> bool {
            self.signal
        }
        fn stop_now(&mut self) -> anyhow::Result<bool> {
            self.stop_reads += 1;
            Ok(self.stop)
        }
    }

    fn peers() -> Fake {
        Fake { recorder_present: true, supervisor_present: true, ..Default::default() }
    }

    const ALL: Needs = Needs { recorder: true, supervisor: true, pd: true };

    #[test]
    fn needs_follow_the_state_flags() {
        assert_eq!(Needs::for_state(0), Needs { recorder: true, supervisor: false, pd: false });
        assert_eq!(Needs::for_state(state_flags::PD_TICK), Needs { recorder: true, supervisor: false, pd: true });
        assert_eq!(Needs::for_state(state_flags::TASK_TICK | state_flags::PD_TICK | state_flags::POLICY_TICK), ALL);
    }

    #[test]
    fn no_gate_is_open_at_once() {
        let mut g = LockstepGates::new(4);
        let mut p = peers();
        g.arm(7, Needs::default());
        assert_eq!(g.poll(&mut p, 100).unwrap(), Verdict::Step);
        assert_eq!(Gate::ALL.map(|x| g.waited_ns(x)), [0, 0, 0]);
    }

    #[test]
    fn recorder_gate_holds_while_more_than_max_lag_states_are_unacked() {
        let mut g = LockstepGates::new(4);
        let mut p = peers();
        g.arm(10, Needs { recorder: true, ..Default::default() });
        // Nothing acked: 11 states unacked.
        assert_eq!(g.poll(&mut p, 1_000).unwrap(), Verdict::Wait(Gate::Recorder));
        p.recorder_acks.extend([3, 5]);
        // Through 5: 10 + 1 − 6 = 5 > 4.
        assert_eq!(g.poll(&mut p, 2_000).unwrap(), Verdict::Wait(Gate::Recorder));
        assert_eq!(g.acked(Gate::Recorder), Some(5));
        p.recorder_acks.push_back(6);
        assert_eq!(g.poll(&mut p, 3_500).unwrap(), Verdict::Step);
        assert_eq!(g.waited_ns(Gate::Recorder), 2_500);
        // The ack persists: state 10 again passes, state 11 (lag 5) waits.
        g.arm(11, Needs { recorder: true, ..Default::default() });
        assert_eq!(g.poll(&mut p, 4_000).unwrap(), Verdict::Wait(Gate::Recorder));
        // An older ack does not lower it.
        p.recorder_acks.push_back(2);
        assert_eq!(g.poll(&mut p, 4_100).unwrap(), Verdict::Wait(Gate::Recorder));
        assert_eq!(g.acked(Gate::Recorder), Some(6));
    }

    #[test]
    fn recorder_gate_opens_when_the_recorder_is_gone_or_a_signal_came() {
        let mut g = LockstepGates::new(0);
        let mut p = peers();
        g.arm(3, Needs { recorder: true, ..Default::default() });
        assert_eq!(g.poll(&mut p, 0).unwrap(), Verdict::Wait(Gate::Recorder));
        p.recorder_present = false;
        assert_eq!(g.poll(&mut p, 10).unwrap(), Verdict::Step);
        p.recorder_present = true;
        g.arm(4, Needs { recorder: true, ..Default::default() });
        assert_eq!(g.poll(&mut p, 20).unwrap(), Verdict::Wait(Gate::Recorder));
        p.signal = true;
        // A signal lets the recorder gate go (the PD gate or the next step stops the run).
        assert_eq!(g.poll(&mut p, 30).unwrap(), Verdict::Step);
        // The recorder gate never reads the control channel.
        p.stop = true;
        p.signal = false;
        g.arm(5, Needs { recorder: true, ..Default::default() });
        assert_eq!(g.poll(&mut p, 40).unwrap(), Verdict::Wait(Gate::Recorder));
        assert_eq!(p.stop_reads, 0);
    }

    #[test]
    fn supervisor_gate_needs_an_ack_through_this_state() {
        let mut g = LockstepGates::new(100);
        let mut p = peers();
        g.arm(50, Needs { supervisor: true, ..Default::default() });
        p.supervisor_acks.push_back(49);
        assert_eq!(g.poll(&mut p, 0).unwrap(), Verdict::Wait(Gate::Supervisor));
        p.supervisor_acks.push_back(50);
        assert_eq!(g.poll(&mut p, 70).unwrap(), Verdict::Step);
        assert_eq!(g.waited_ns(Gate::Supervisor), 70);
        assert_eq!(g.waited_ns(Gate::Recorder), 0);
    }

    #[test]
    fn supervisor_gate_stops_on_stop_and_lets_a_signal_through() {
        let mut g = LockstepGates::new(100);
        let mut p = peers();
        g.arm(8, Needs { supervisor: true, pd: true, ..Default::default() });
        assert_eq!(g.poll(&mut p, 0).unwrap(), Verdict::Wait(Gate::Supervisor));
        p.stop = true;
        assert_eq!(g.poll(&mut p, 5).unwrap(), Verdict::Stop);
        assert_eq!(g.waited_ns(Gate::Supervisor), 5);
        // A signal releases the supervisor gate; the PD gate then stops on it.
        p.stop = false;
        p.signal = true;
        g.arm(9, Needs { supervisor: true, pd: true, ..Default::default() });
        assert_eq!(g.poll(&mut p, 10).unwrap(), Verdict::Stop);
        // Without a PD tick the step goes on.
        g.arm(10, Needs { supervisor: true, ..Default::default() });
        assert_eq!(g.poll(&mut p, 20).unwrap(), Verdict::Step);
    }

    #[test]
    fn supervisor_gate_opens_without_a_supervisor() {
        let mut g = LockstepGates::new(100);
        let mut p = Fake { supervisor_present: false, ..peers() };
        g.arm(8, Needs { supervisor: true, ..Default::default() });
        assert_eq!(g.poll(&mut p, 0).unwrap(), Verdict::Step);
    }

    #[test]
    fn pd_gate_waits_for_the_command_of_this_state() {
        let mut g = LockstepGates::new(100);
        let mut p = peers();
        g.arm(20, Needs { pd: true, ..Default::default() });
        p.commands.extend([18, 19]);
        assert_eq!(g.poll(&mut p, 0).unwrap(), Verdict::Wait(Gate::Pd));
        p.commands.extend([21]);
        assert_eq!(g.poll(&mut p, 10).unwrap(), Verdict::Wait(Gate::Pd));
        p.commands.extend([20]);
        assert_eq!(g.poll(&mut p, 30).unwrap(), Verdict::Step);
        assert_eq!(g.waited_ns(Gate::Pd), 30);
    }

    #[test]
    fn pd_gate_never_times_out_and_reports_a_stall_once() {
        let mut g = LockstepGates::new(100);
        let mut p = peers();
        g.arm(2, Needs { pd: true, ..Default::default() });
        assert_eq!(g.poll(&mut p, 0).unwrap(), Verdict::Wait(Gate::Pd));
        assert_eq!(g.poll(&mut p, PD_STALL_NS).unwrap(), Verdict::Wait(Gate::Pd));
        assert_eq!(g.poll(&mut p, PD_STALL_NS + 1).unwrap(), Verdict::Stalled(Gate::Pd));
        for t in [PD_STALL_NS + 2, 10 * PD_STALL_NS, 100 * PD_STALL_NS] {
            assert_eq!(g.poll(&mut p, t).unwrap(), Verdict::Wait(Gate::Pd));
        }
        p.commands.push_back(2);
        assert_eq!(g.poll(&mut p, 100 * PD_STALL_NS + 1).unwrap(), Verdict::Step);
        // The next wait may report its own stall.
        g.arm(3, Needs { pd: true, ..Default::default() });
        assert_eq!(g.poll(&mut p, 200 * PD_STALL_NS).unwrap(), Verdict::Wait(Gate::Pd));
        assert_eq!(g.poll(&mut p, 202 * PD_STALL_NS).unwrap(), Verdict::Stalled(Gate::Pd));
    }

    #[test]
    fn pd_gate_stops_on_a_signal_or_a_stop() {
        let mut g = LockstepGates::new(100);
        let mut p = peers();
        g.arm(2, Needs { pd: true, ..Default::default() });
        p.signal = true;
        assert_eq!(g.poll(&mut p, 0).unwrap(), Verdict::Stop);
        assert_eq!(p.stop_reads, 0, "a signal stops before the control channel is read");
        p.signal = false;
        g.arm(3, Needs { pd: true, ..Default::default() });
        assert_eq!(g.poll(&mut p, 0).unwrap(), Verdict::Wait(Gate::Pd));
        p.stop = true;
        assert_eq!(g.poll(&mut p, 40).unwrap(), Verdict::Stop);
        assert_eq!(g.waited_ns(Gate::Pd), 40);
        // A command that is there wins over a pending STOP.
        g.arm(4, Needs { pd: true, ..Default::default() });
        p.commands.push_back(4);
        assert_eq!(g.poll(&mut p, 50).unwrap(), Verdict::Step);
    }

    #[test]
    fn gates_are_passed_in_order_and_time_is_charged_to_each() {
        let mut g = LockstepGates::new(0);
        let mut p = peers();
        g.arm(5, ALL);
        // The PD's command and the supervisor's ack are already there: only the recorder holds.
        p.commands.push_back(5);
        p.supervisor_acks.push_back(5);
        assert_eq!(g.poll(&mut p, 0).unwrap(), Verdict::Wait(Gate::Recorder));
        // A later gate is not read before its turn.
        assert_eq!((p.commands.len(), p.supervisor_acks.len()), (1, 1));
        p.recorder_acks.push_back(5);
        assert_eq!(g.poll(&mut p, 100).unwrap(), Verdict::Step);
        assert_eq!(Gate::ALL.map(|x| g.waited_ns(x)), [100, 0, 0]);
        // Next state: recorder fine (max lag 0 needs ack 6), supervisor holds, then the PD.
        g.arm(6, ALL);
        p.recorder_acks.push_back(6);
        assert_eq!(g.poll(&mut p, 200).unwrap(), Verdict::Wait(Gate::Supervisor));
        p.supervisor_acks.push_back(6);
        assert_eq!(g.poll(&mut p, 250).unwrap(), Verdict::Wait(Gate::Pd));
        p.commands.push_back(6);
        assert_eq!(g.poll(&mut p, 400).unwrap(), Verdict::Step);
        assert_eq!(Gate::ALL.map(|x| g.waited_ns(x)), [100, 50, 150]);
        // Stepped: polling again without arming says Step.
        assert_eq!(g.poll(&mut p, 500).unwrap(), Verdict::Step);
    }
}
