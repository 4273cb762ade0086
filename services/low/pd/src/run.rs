//! The PD process: lockstep (driven by the sim's states) and realtime (own absolute-deadline loop).

use crate::controller::{Limits, PdController, Timing, Transition};
use crate::fsm::Request;
use crate::safety::{FsmReport, Safety};
use hdrhistogram::Histogram;
use rt_common::config::Mode;
use rt_common::ipc::{self, Heartbeat, Pub, Sub};
use rt_common::time::{monotonic_ns, Backoff, Periodic};
use rt_common::topics;
use rt_common::{signals, ServiceArgs};
use rt_pipeline::Pipeline;
use serde::Serialize;
use shared_types::{
    state_flags, Control, ControlKind, FsmState, JointTargets, MotorCommand, Payload, PdStage, PdStatus, RobotInfo, RobotState,
    ServiceKind, ServiceState, MAX_POLICIES,
};

/// What the PD reports at exit.
#[derive(Debug, Default, Clone, Serialize)]
pub struct PdReport {
    /// "lockstep" | "realtime".
    pub mode: String,
    /// PD ticks.
    pub ticks: u64,
    /// Realtime: ticks started more than one period late.
    pub deadline_misses: u64,
    /// Realtime: |actual − nominal period| p50, µs.
    pub period_err_p50_us: Option<f64>,
    /// Realtime: p99, µs.
    pub period_err_p99_us: Option<f64>,
    /// Realtime: max, µs.
    pub period_err_max_us: Option<f64>,
    /// Targets rejected (NaN/inf, wrong size, negative gains).
    pub rejected_targets: u64,
    /// Non-finite torques zeroed (must be 0).
    pub nonfinite_torques: u64,
    /// Largest gap between fresh targets, ms.
    pub max_target_gap_ms: f64,
    /// Times the hold stage was entered.
    pub hold_entries: u64,
    /// Times the damping stage was entered.
    pub damp_entries: u64,
    /// Stage changes (time base: sim ns in lockstep, monotonic ns in realtime).
    pub transitions: Vec<Transition>,
    /// SCHED_FIFO obtained.
    pub sched: String,
    /// PD period, ms.
    pub period_ms: f64,
    /// Period-error histogram (HdrHistogram V2 + deflate, base64) for merging across instances.
    pub period_err_hist_b64: Option<String>,
    /// Lockstep: ticks whose targets did not arrive within `lockstep_wait_ms`.
    pub lockstep_missing_targets: u64,
    /// Realtime: `/dev/cpu_dma_latency` was held at 0.
    pub cpu_dma_latency_zero: bool,
    /// Realtime: a damping command was sent at exit (end of run, STOP, or SIGTERM after the supervisor died).
    pub exit_damping_sent: bool,
    /// Control messages of a kind this build does not know (ignored).
    pub unknown_kinds: u64,
    /// The safety state machine: start, end state, transitions and refusals.
    pub fsm: FsmReport,
    /// Realtime: where the ticks lay (the shared schedule's offsets and waits).
    pub schedule: Option<crate::schedule::ScheduleReport>,
}

struct Ports {
    state: Sub<RobotState>,
    targets: Sub<JointTargets>,
    control: Sub<Control>,
    cmd: Pub<MotorCommand>,
    pd_status: Pub<PdStatus>,
    heartbeat: Heartbeat,
    window_mark: u64,
    /// Realtime: longest tick and latest wake-up since the window mark, ns.
    win_tick_ns: u64,
    win_late_ns: u64,
    /// Control messages of an unknown kind, ignored.
    unknown_kinds: u64,
}

fn publish_status(ports: &mut Ports, pd: &PdController, safety: &Safety, now_ns: u64, misses: u64, sim_ns: u64, epoch: u32) {
    let mut st = PdStatus::zeroed();
    st.fsm_state = safety.fsm.state().code();
    st.fsm_transitions = safety.fsm.transitions;
    st.active_policy = safety.fsm.active() as u32;
    st.switch_phase = safety.fsm.phase().code();
    st.header.sim_time_ns = sim_ns;
    st.set_stage(pd.stage());
    st.active_targets_epoch = epoch;
    st.ticks = pd.ticks;
    st.deadline_misses = misses;
    st.rejected_targets = pd.rejected;
    st.target_age_ns = pd.target_age_ns(now_ns);
    st.max_target_gap_ns = pd.max_gap_ns;
    st.window_max_target_gap_ns = pd.window_max_gap_ns;
    st.window_mark = ports.window_mark;
    st.window_max_tick_ns = ports.win_tick_ns;
    st.window_max_wake_late_ns = ports.win_late_ns;
    let _ = ports.pd_status.send(&st);
}

/// Runs the PD process.
pub fn run(args: &ServiceArgs) -> anyhow::Result<PdReport> {
    let p = Pipeline::load(&args.pipeline)?;
    let node = ipc::node(&args.run_id, "pd")?;
    let run = &args.run_id;
    let info_sub: Sub<RobotInfo> = topics::ROBOT_INFO.subscriber(&node, run, 2)?;
    let info = ipc::wait_latched(&info_sub, ipc::ROBOT_INFO_WAIT, ipc::ROBOT_INFO_HINT)?;
    let mut ports = Ports {
        // Targets first, then state: by the time a state arrives we can receive its targets.
        targets: topics::JOINT_TARGETS.subscriber(&node, run, 16)?,
        control: topics::CONTROL.subscriber(&node, run, 16)?,
        cmd: topics::MOTOR_COMMAND.publisher(&node, run, args.epoch)?,
        pd_status: topics::PD_STATUS.publisher(&node, run, args.epoch)?,
        heartbeat: Heartbeat::new(&node, run, ServiceKind::Pd, args.epoch)?,
        state: topics::ROBOT_STATE.subscriber(&node, run, 64)?,
        window_mark: 0,
        win_tick_ns: 0,
        win_late_ns: 0,
        unknown_kinds: 0,
    };
    let lim = Limits::from_info(&info);
    let tm = Timing::new(&p.pd.watchdog, p.pd.start_ramp_s);
    let mut pd = PdController::with_output(lim.clone(), tm, p.pd.output);
    let mut safety = Safety::new(&p, &info, lim, topics::FSM_EVENTS.publisher(&node, run, args.epoch)?);
    // A PD joining late (restart) may get the latest targets from the service's history. Lockstep
    // drops them (the sim's next state brings its own); realtime keeps them, aged by their own stamp,
    // so a restarted PD takes over at once if they are fresh and holds/damps if they are not.
    if p.mode == Mode::Lockstep {
        while ports.targets.recv()?.is_some() {}
    }
    ports.heartbeat.beat(ServiceState::Ready, 0);
    let period_ns = info.physics_dt_ns * p.pd.decimation as u64;
    let report = match p.mode {
        Mode::Lockstep => lockstep(&p, &mut pd, &mut safety, &mut ports),
        Mode::Realtime => realtime(&p, &mut pd, &mut safety, &mut ports, period_ns, info.physics_dt_ns),
    }?;
    Ok(PdReport { period_ms: period_ns as f64 * 1e-6, fsm: safety.report(), ..report })
}

/// One targets message from any policy's tracker, received at `stamp_ns` (the PD's time base) while the
/// robot is at `sim_ns`: every policy's pose and liveness go to the state machine; the driving policy's
/// (active, not standby) are offered to the PD controller, a rejection reported as the policy's fault.
fn take_targets(t: &JointTargets, stamp_ns: u64, sim_ns: u64, pd: &mut PdController, safety: &mut Safety, f: &mut Filters) -> Took {
    let Some(filt) = f.get_mut(t.policy_slot as usize) else { return Took::Other };
    if !filt.accept(t.header.epoch) {
        return Took::Other;
    }
    safety.fsm.set_pose(t);
    if !safety.drives_from(t) {
        return Took::Other;
    }
    match pd.offer(t, stamp_ns) {
        Ok(()) => {
            safety.accepted(t, stamp_ns, sim_ns);
            Took::Taken
        }
        Err(_) => {
            safety.rejected(stamp_ns);
            Took::Rejected
        }
    }
}

/// What [`take_targets`] did with a message.
#[derive(Clone, Copy, PartialEq)]
enum Took {
    /// The driving policy's, offered and taken.
    Taken,
    /// The driving policy's, rejected (its fault).
    Rejected,
    /// Another policy's (a standby), or an older instance's: pose and liveness only.
    Other,
}

/// Follows the newest tracker instance (epoch) of one policy slot unless told otherwise.
#[derive(Clone, Copy)]
struct EpochFilter {
    follow: Option<u32>,
    newest: u32,
}

impl EpochFilter {
    #[inline]
    fn accept(&mut self, epoch: u32) -> bool {
        match self.follow {
            Some(e) => epoch == e,
            None => {
                if epoch >= self.newest {
                    self.newest = epoch;
                    true
                } else {
                    false
                }
            }
        }
    }
}

/// One epoch filter per policy slot.
type Filters = [EpochFilter; MAX_POLICIES];
const FILTERS: Filters = [EpochFilter { follow: None, newest: 0 }; MAX_POLICIES];

/// One control message; true on STOP. A kind this build does not know is counted in `unknown` and ignored.
/// DAMP, RESUME, FSM and SWITCH are state machine requests, applied at the next tick.
fn handle_control(c: &Control, pd: &mut PdController, safety: &mut Safety, f: &mut Filters, mark: &mut u64, unknown: &mut u64) -> bool {
    let Ok(kind) = c.kind() else {
        *unknown += 1;
        return false;
    };
    if !c.is_for(ServiceKind::Pd) && kind != ControlKind::FollowEpoch {
        return false;
    }
    match kind {
        ControlKind::MarkWindow => {
            pd.mark_window();
            *mark = c.args[0] as u64;
        }
        ControlKind::Stop => return true,
        ControlKind::Damp => safety.queue(Request::Damp, c.arg_epoch),
        ControlKind::Resume => safety.queue(Request::SoftStart, c.arg_epoch),
        ControlKind::Fsm => match FsmState::try_from(c.args[0] as u32) {
            Ok(st) => safety.queue(Request::to(st), c.arg_epoch),
            Err(_) => *unknown += 1,
        },
        ControlKind::Switch if c.args[1] == 1.0 => safety.queue(Request::Fallback, c.arg_epoch),
        ControlKind::Switch => safety.queue(Request::Switch(c.args[0] as usize), c.arg_epoch),
        // args[1]: the tracker's policy slot.
        ControlKind::FollowEpoch if c.target() == Ok(Some(ServiceKind::Tracker)) => {
            f[(c.args[1] as usize).min(MAX_POLICIES - 1)].follow = Some(c.arg_epoch)
        }
        _ => {}
    }
    false
}

fn lockstep(p: &Pipeline, pd: &mut PdController, safety: &mut Safety, ports: &mut Ports) -> anyhow::Result<PdReport> {
    let sched = match p.pin_for_lockstep(rt_pipeline::LockstepRole::Control) {
        Some(cpu) => format!("other, cpu {cpu}"),
        None => "other".into(),
    };
    let mut out = MotorCommand::zeroed();
    let mut filt = FILTERS;
    let wait_ns = p.pd.lockstep_wait_ms * 1_000_000;
    let mut missing = 0u64;
    let mut last_stage = pd.stage();
    let mut beat = monotonic_ns();
    let mut b = Backoff::new();
    let mut targets_for: u64 = u64::MAX; // source_seq of the newest accepted targets
    let mut used = shared_types::Header::default(); // header of the targets in use
    ports.heartbeat.beat(ServiceState::Running, 0);
    'outer: loop {
        let Some(s) = ports.state.recv()? else {
            if signals::stop_requested() {
                break;
            }
            if let Some(c) = ports.control.recv()? {
                if handle_control(&c, pd, safety, &mut filt, &mut ports.window_mark, &mut ports.unknown_kinds) {
                    break;
                }
            }
            let now = monotonic_ns();
            if now - beat > 500_000_000 {
                ports.heartbeat.beat(ServiceState::Running, pd.ticks);
                beat = now;
            }
            b.snooze();
            continue;
        };
        b.reset();
        if s.flags & state_flags::END != 0 {
            break;
        }
        if s.flags & state_flags::RESET != 0 {
            safety.reset(s.header.sim_time_ns, s.header.sim_time_ns);
        }
        if s.flags & state_flags::PD_TICK == 0 {
            continue;
        }
        let sim_ns = s.header.sim_time_ns;
        // Take targets; on a policy tick wait for the ones computed from this very state.
        let need = s.flags & state_flags::POLICY_TICK != 0;
        let w0 = monotonic_ns();
        let mut wb = Backoff::new();
        loop {
            while let Some(t) = ports.targets.recv()? {
                // Freshness in sim time: the targets are as old as the state they were computed from.
                let took = take_targets(&t, t.header.sim_time_ns, sim_ns, pd, safety, &mut filt);
                if took != Took::Other {
                    // Answered (taken, or rejected: the wait is over either way).
                    targets_for = t.header.source_seq;
                }
                if took == Took::Taken {
                    used = t.header;
                }
            }
            if !need || targets_for == s.header.seq {
                break;
            }
            if monotonic_ns() - w0 > wait_ns {
                missing += 1;
                break;
            }
            if signals::stop_requested() {
                break 'outer;
            }
            wb.snooze();
        }
        pd.compute(&s, sim_ns, &mut out);
        safety.step(&s, sim_ns, pd.target_age_ns(sim_ns), &mut out);
        if safety.changed {
            // Before the command: the trackers read the state before their next policy tick.
            publish_status(ports, pd, safety, sim_ns, 0, sim_ns, filt[safety.fsm.active()].newest);
        }
        send_command(ports, &mut out, &s, &used)?;
        if pd.stage() != last_stage || pd.ticks % p.pd.status_every as u64 == 0 {
            last_stage = pd.stage();
            publish_status(ports, pd, safety, sim_ns, 0, sim_ns, filt[safety.fsm.active()].newest);
        }
    }
    Ok(PdReport {
        mode: "lockstep".into(),
        ticks: pd.ticks,
        rejected_targets: pd.rejected,
        nonfinite_torques: pd.nonfinite_out,
        max_target_gap_ms: pd.max_gap_ns as f64 * 1e-6,
        hold_entries: pd.hold_entries,
        damp_entries: pd.damp_entries,
        transitions: pd.transitions.clone(),
        sched,
        lockstep_missing_targets: missing,
        unknown_kinds: ports.unknown_kinds,
        ..Default::default()
    })
}

fn realtime(
    p: &Pipeline,
    pd: &mut PdController,
    safety: &mut Safety,
    ports: &mut Ports,
    period_ns: u64,
    dt_ns: u64,
) -> anyhow::Result<PdReport> {
    // `dma_qos` is kept open for the whole loop: the kernel drops the request when the file closes.
    let (sched, dma_qos) = go_realtime(p);
    let mut hist = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3).expect("histogram bounds");
    let mut out = MotorCommand::zeroed();
    let mut filt = FILTERS;
    let mut last_state: Option<RobotState> = None;
    let mut used = shared_types::Header::default();
    let mut last_stage = pd.stage();
    let mut clock = Periodic::new(period_ns, monotonic_ns() + period_ns);
    let mut by_state = StateClock { period_ns, last_tick_ns: 0, next_state_ns: 0, misses: 0, last_late_ns: 0 };
    let tick_on_state = p.pd.tick_on == rt_low_config::PdTickOn::State;
    // The shared schedule: the run epoch's grid (a bridge's PD is phase-locked to the states instead, and waits
    // for the policy-tick targets the same way).
    let shared = p.schedule.shared();
    let mut plan = crate::schedule::TickPlan::new(period_ns, dt_ns, p.schedule.margin_ns());
    if let Some(e) = rt_common::schedule::epoch_from_env() {
        plan.set_epoch(e);
    }
    let mut beat = monotonic_ns();
    ports.heartbeat.beat(ServiceState::Running, 0);
    let mut ended = false;
    let mut exit_damping_sent = false;
    loop {
        let (now, err) = if tick_on_state {
            by_state.wait(ports, &mut last_state, &mut ended)?
        } else if shared && plan.epoch_ns().is_some() {
            by_state.wait_planned(&mut plan, ports, &mut last_state, &mut ended)?
        } else {
            clock.wait()
        };
        if let Some(e) = err {
            let _ = hist.record(e.max(1));
        }
        if signals::stop_requested() {
            // SIGTERM (also sent by the kernel when the supervisor dies): damping, then exit.
            ended = true;
        }
        let mark = ports.window_mark;
        while let Some(c) = ports.control.recv()? {
            if c.kind() == Ok(ControlKind::Go) {
                if let Some(e) = rt_common::schedule::epoch_from_go_arg(c.args[0]) {
                    plan.set_epoch(e);
                }
            }
            if handle_control(&c, pd, safety, &mut filt, &mut ports.window_mark, &mut ports.unknown_kinds) {
                ended = true;
            }
        }
        if ports.window_mark != mark {
            ports.win_tick_ns = 0;
            ports.win_late_ns = 0;
        }
        ports.win_late_ns = ports.win_late_ns.max(by_state.last_late_ns.max(clock.last_late_ns));
        while let Some(s) = ports.state.recv()? {
            if s.flags & state_flags::END != 0 {
                ended = true;
            }
            if s.flags & state_flags::RESET != 0 {
                safety.reset(s.header.sim_time_ns, now);
            }
            last_state = Some(s);
        }
        let sim_ns = last_state.as_ref().map_or(0, |s| s.header.sim_time_ns);
        drain_targets(ports, &mut plan, now, sim_ns, pd, safety, &mut filt, &mut used)?;
        if let Some(s) = last_state.as_ref() {
            // A policy tick: its targets, computed from this very state, are worth a bounded wait.
            if (shared || tick_on_state) && s.flags & state_flags::POLICY_TICK != 0 && used.source_seq != s.header.seq {
                await_policy_targets(ports, &mut plan, s, pd, safety, &mut filt, &mut used)?;
            }
        }
        // The torque is computed now (the wait above may have moved it): the watchdog ages targets from here.
        let now = if shared || tick_on_state { monotonic_ns() } else { now };
        if ended {
            if let Some(s) = last_state.as_ref() {
                pd.damping_command(s, &mut out);
                out.header.sim_time_ns = s.header.sim_time_ns;
                out.header.wall_time_ns = 0;
                exit_damping_sent = ports.cmd.send(&out).is_ok();
            }
            break;
        }
        let Some(s) = last_state.as_ref() else { continue };
        pd.compute(s, now, &mut out);
        safety.step(s, now, pd.target_age_ns(now), &mut out);
        if pd.stage() == PdStage::Waiting && safety.fsm.state() == FsmState::Policy {
            // No targets yet (e.g. restarted after a crash): publish nothing, so the sim keeps the
            // last command of the previous instance instead of a zero torque.
            continue;
        }
        if safety.changed {
            let misses = by_state.misses + clock.misses;
            publish_status(ports, pd, safety, now, misses, s.header.sim_time_ns, filt[safety.fsm.active()].newest);
        }
        send_command(ports, &mut out, s, &used)?;
        ports.win_tick_ns = ports.win_tick_ns.max(monotonic_ns() - now);
        if pd.stage() != last_stage || pd.ticks % p.pd.status_every as u64 == 0 {
            last_stage = pd.stage();
            let misses = by_state.misses + clock.misses;
            publish_status(ports, pd, safety, now, misses, s.header.sim_time_ns, filt[safety.fsm.active()].newest);
        }
        if now - beat > 500_000_000 {
            ports.heartbeat.beat(ServiceState::Running, pd.ticks);
            beat = now;
        }
    }
    rt_common::time::sched_other();
    let q = |x: f64| if hist.is_empty() { None } else { Some(hist.value_at_quantile(x) as f64 * 1e-3) };
    let mut ser = Vec::new();
    let b64 = {
        use hdrhistogram::serialization::Serializer;
        let mut s = hdrhistogram::serialization::V2DeflateSerializer::new();
        s.serialize(&hist, &mut ser).ok().map(|_| base64_encode(&ser))
    };
    Ok(PdReport {
        mode: "realtime".into(),
        ticks: pd.ticks,
        deadline_misses: by_state.misses + clock.misses,
        period_err_p50_us: q(0.5),
        period_err_p99_us: q(0.99),
        period_err_max_us: if hist.is_empty() { None } else { Some(hist.max() as f64 * 1e-3) },
        rejected_targets: pd.rejected,
        nonfinite_torques: pd.nonfinite_out,
        max_target_gap_ms: pd.max_gap_ns as f64 * 1e-6,
        hold_entries: pd.hold_entries,
        damp_entries: pd.damp_entries,
        transitions: pd.transitions.clone(),
        sched,
        period_err_hist_b64: b64,
        exit_damping_sent,
        cpu_dma_latency_zero: dma_qos.is_some(),
        unknown_kinds: ports.unknown_kinds,
        schedule: Some(plan.report(if tick_on_state {
            "state"
        } else if shared {
            "shared"
        } else {
            "independent"
        })),
        ..Default::default()
    })
}

/// The realtime PD's process setup: SCHED_FIFO where permitted (the outcome as text), the CPU pin, 1 ns timer
/// slack, locked memory, and the `/dev/cpu_dma_latency` = 0 request (held while the returned file is open).
fn go_realtime(p: &Pipeline) -> (String, Option<std::fs::File>) {
    let sched = if p.pd.sched_fifo {
        match rt_common::time::try_sched_fifo(p.pd.priority) {
            rt_common::time::SchedOutcome::Fifo(pr) => format!("fifo:{pr}"),
            rt_common::time::SchedOutcome::Other(e) => format!("other ({e})"),
        }
    } else {
        "other".into()
    };
    if let Some(cpu) = p.pd.cpu {
        rt_common::time::pin_to_cpu(cpu);
    }
    rt_common::time::set_timer_slack_ns(1);
    rt_common::time::lock_memory();
    let dma_qos = if p.pd.cpu_dma_latency_zero { rt_common::time::hold_cpu_dma_latency_zero().ok() } else { None };
    (sched, dma_qos)
}

/// At a policy tick on state `s` whose targets are not in yet: polls every [`crate::schedule::POLL_NS`] until the
/// driving policy's targets computed from `s` arrive or the plan's targets deadline passes (counted).
#[allow(clippy::too_many_arguments)]
fn await_policy_targets(
    ports: &mut Ports,
    plan: &mut crate::schedule::TickPlan,
    s: &RobotState,
    pd: &mut PdController,
    safety: &mut Safety,
    filt: &mut Filters,
    used: &mut shared_types::Header,
) -> anyhow::Result<()> {
    let deadline = plan.targets_deadline_ns(s.header.wall_time_ns);
    plan.policy_tick_waits += 1;
    loop {
        let t = monotonic_ns();
        if t >= deadline {
            plan.policy_tick_timeouts += 1;
            return Ok(());
        }
        rt_common::time::sleep_until_ns((t + crate::schedule::POLL_NS).min(deadline));
        drain_targets(ports, plan, monotonic_ns(), s.header.sim_time_ns, pd, safety, filt, used)?;
        if used.source_seq == s.header.seq {
            return Ok(());
        }
    }
}

/// Takes every targets message waiting (fresh as of its publication: the same monotonic clock in every
/// process), the driving policy's feeding the schedule's tracker delay.
#[allow(clippy::too_many_arguments)]
#[inline]
fn drain_targets(
    ports: &mut Ports,
    plan: &mut crate::schedule::TickPlan,
    now: u64,
    sim_ns: u64,
    pd: &mut PdController,
    safety: &mut Safety,
    filt: &mut Filters,
    used: &mut shared_types::Header,
) -> anyhow::Result<()> {
    while let Some(t) = ports.targets.recv()? {
        let stamp = if t.header.wall_time_ns > 0 && t.header.wall_time_ns <= now { t.header.wall_time_ns } else { now };
        if take_targets(&t, stamp, sim_ns, pd, safety, filt) == Took::Taken {
            *used = t.header;
            plan.on_targets(t.header.source_wall_ns, t.header.wall_time_ns);
        }
    }
    Ok(())
}

/// `pd.tick_on = "state"`: a tick per new robot state (polled every [`STATE_POLL_NS`]); with none for 1.5
/// periods, a tick on the last state anyway (the watchdog keeps working), counted as a miss.
struct StateClock {
    period_ns: u64,
    last_tick_ns: u64,
    /// When the next state is expected: one period after the last state's own stamp (its publication),
    /// not after this PD's tick — anchoring on the tick would add the PD's reaction time every period and
    /// drift the wake-up past the state.
    next_state_ns: u64,
    misses: u64,
    last_late_ns: u64,
}

/// How often a state-clocked PD looks for a new state while one is due, ns.
const STATE_POLL_NS: u64 = 20_000;
/// A state-clocked PD starts looking this long before the next state is due, ns.
const STATE_EARLY_NS: u64 = 600_000;

impl StateClock {
    /// The shared schedule: sleeps to the plan's next wake-up, then looks for a new state every
    /// [`crate::schedule::POLL_NS`] until the plan's state deadline (then ticks on the last state, counted late).
    /// Returns (now, |interval − period|, from the second tick on); a tick more than a period late is a miss.
    fn wait_planned(
        &mut self,
        plan: &mut crate::schedule::TickPlan,
        ports: &mut Ports,
        last: &mut Option<RobotState>,
        ended: &mut bool,
    ) -> anyhow::Result<(u64, Option<u64>)> {
        let wake = plan.next_wake_ns().unwrap_or_else(monotonic_ns);
        rt_common::time::sleep_until_ns(wake);
        let until = plan.state_deadline_ns(wake);
        let last_seq = last.as_ref().map(|s| s.header.seq);
        loop {
            let mut fresh = false;
            while let Some(s) = ports.state.recv()? {
                if s.flags & state_flags::END != 0 {
                    *ended = true;
                }
                plan.on_state(s.header.wall_time_ns);
                fresh |= Some(s.header.seq) != last_seq;
                *last = Some(s);
            }
            let now = monotonic_ns();
            if fresh || signals::stop_requested() || *ended {
                break;
            }
            if now >= until {
                plan.late_state_ticks += 1;
                break;
            }
            rt_common::time::sleep_until_ns((now + crate::schedule::POLL_NS).min(until));
        }
        let now = monotonic_ns();
        if now > wake + self.period_ns {
            self.misses += 1;
        }
        let err = (self.last_tick_ns > 0).then(|| now.saturating_sub(self.last_tick_ns).abs_diff(self.period_ns));
        self.last_late_ns = now.saturating_sub(wake);
        self.last_tick_ns = now;
        Ok((now, err))
    }

    /// Waits for the next tick: (now, |interval − period|, from the second tick on).
    fn wait(&mut self, ports: &mut Ports, last: &mut Option<RobotState>, ended: &mut bool) -> anyhow::Result<(u64, Option<u64>)> {
        loop {
            if let Some(s) = ports.state.recv()? {
                if s.flags & state_flags::END != 0 {
                    *ended = true;
                }
                let stamp = s.header.wall_time_ns;
                let now = monotonic_ns();
                self.next_state_ns = if stamp > 0 && stamp <= now { stamp } else { now } + self.period_ns;
                *last = Some(s);
                break;
            }
            let now = monotonic_ns();
            if self.last_tick_ns > 0 && now >= self.last_tick_ns + self.period_ns * 3 / 2 {
                self.misses += 1;
                self.next_state_ns = now + self.period_ns / 2;
                break;
            }
            if signals::stop_requested() {
                break;
            }
            let due = self.next_state_ns;
            if due > now + STATE_EARLY_NS + STATE_POLL_NS {
                rt_common::time::sleep_until_ns(due - STATE_EARLY_NS);
            } else {
                rt_common::time::sleep_relative_ns(STATE_POLL_NS);
            }
        }
        let now = monotonic_ns();
        let err = (self.last_tick_ns > 0).then(|| now.saturating_sub(self.last_tick_ns).abs_diff(self.period_ns));
        self.last_late_ns = err.unwrap_or(0);
        self.last_tick_ns = now;
        Ok((now, err))
    }
}

/// Stamps a computed command with the state and targets it came from, and publishes it.
#[inline]
fn send_command(ports: &mut Ports, out: &mut MotorCommand, s: &RobotState, used: &shared_types::Header) -> anyhow::Result<()> {
    stamp_targets(out, used);
    out.header.sim_time_ns = s.header.sim_time_ns;
    out.header.source_seq = s.header.seq;
    out.header.source_wall_ns = s.header.wall_time_ns;
    out.header.wall_time_ns = 0;
    ports.cmd.send(out)?;
    Ok(())
}

/// Which targets the command was computed from (for pipeline latency and swap accounting).
#[inline]
fn stamp_targets(out: &mut MotorCommand, used: &shared_types::Header) {
    out.targets_seq = used.seq;
    out.targets_epoch = used.epoch;
    out.targets_source_seq = used.source_seq;
    out.targets_source_wall_ns = used.source_wall_ns;
    out.targets_wall_ns = used.wall_time_ns;
}

fn base64_encode(data: &[u8]) -> String {
    const T: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(data.len().div_ceil(3) * 4);
    for ch in data.chunks(3) {
        let b = [ch[0], *ch.get(1).unwrap_or(&0), *ch.get(2).unwrap_or(&0)];
        let v = ((b[0] as u32) << 16) | ((b[1] as u32) << 8) | b[2] as u32;
        out.push(T[(v >> 18) as usize & 63] as char);
        out.push(T[(v >> 12) as usize & 63] as char);
        out.push(if ch.len() > 1 { T[(v >> 6) as usize & 63] as char } else { '=' });
        out.push(if ch.len() > 2 { T[v as usize & 63] as char } else { '=' });
    }
    out
}
