//! The tracker process: wiring to iceoryx2 and the tick protocol (ARCHITECTURE.md). `main` only calls [`run`].

use crate::stats::LatencyHist;
use crate::{Policy, PolicySpec, Tracker, TrackerOptions};
use anyhow::{bail, Context};
use rt_common::config::Mode;
use rt_common::ipc::{self, Heartbeat, Pub, Sub};
use rt_common::time::{monotonic_ns, Backoff};
use rt_common::topics;
use rt_common::ServiceArgs;
use rt_low_config::CommandSource;
use rt_pipeline::Pipeline;
use shared_types::{
    state_flags, Control, ControlKind, FsmState, JointGains, JointTargets, MotionGoal, PdStatus, RobotInfo, RobotState, ServiceKind,
    ServiceState,
};
use std::ops::ControlFlow;
use std::time::Duration;

/// Whether the tick loop goes on (`Break`: END, STOP or a signal; `RunStats::stop_reason` says which).
type Flow = ControlFlow<()>;

/// Heartbeat period.
pub const HEARTBEAT_NS: u64 = 500_000_000;
/// The skill layer's output step (25 Hz), ns.
pub const HIT_STEP_NS: u64 = 40_000_000;
/// Lockstep: longest wait for the skill layer's q_ref.
pub const GOAL_WAIT: Duration = Duration::from_secs(20);

/// Counters for the report.
#[derive(Default)]
pub struct RunStats {
    /// Policy ticks answered.
    pub ticks: u64,
    /// Ticks the policy ran.
    pub inferences: u64,
    /// Inference latency.
    pub hist: LatencyHist,
    /// Σ inference time, ns.
    pub inference_ns_total: u64,
    /// Σ per-tick mean |q − q_ref|.
    pub q_ref_err_sum: f64,
    /// Ticks with a reference.
    pub q_ref_ticks: u64,
    /// SET_COMMAND messages applied.
    pub command_overrides: u64,
    /// Why the loop stopped.
    pub stop_reason: &'static str,
    /// Policy ticks that applied an external motion goal (the skill layer's q_ref).
    pub goal_ticks: u64,
    /// Scheduling of the policy loop ("fifo:60", "other", or "other (why)").
    pub sched: String,
    /// Control messages of a kind this build does not know (ignored).
    pub unknown_kinds: u64,
    /// Policy ticks on which another policy was active (this one stood by).
    pub standby_ticks: u64,
    /// Times the policy (re)started driving.
    pub starts: u64,
    /// Policy ticks with NaN targets injected (`inject_nan_at_s`).
    pub injected_nan_ticks: u64,
}

impl RunStats {
    /// The report JSON.
    pub fn report(&self, tracker: &Tracker, mode: Mode) -> serde_json::Value {
        let p = &tracker.policy;
        serde_json::json!({
            "policy": p.spec.name,
            "spec": p.spec_path.display().to_string(),
            "model": p.model.path(),
            "mode": format!("{mode:?}").to_lowercase(),
            "ticks": self.ticks,
            "inferences": self.inferences,
            "inference_us_p50": self.hist.quantile_us(0.5),
            "inference_us_p99": self.hist.quantile_us(0.99),
            "inference_us_max": if self.hist.is_empty() { None } else { Some(self.hist.max_us()) },
            "inference_us_mean": self.hist.mean_us(),
            "inference_s": self.inference_ns_total as f64 * 1e-9,
            "q_ref_err_mean_rad": if self.q_ref_ticks > 0 { Some(self.q_ref_err_sum / self.q_ref_ticks as f64) } else { None },
            "obs_size": p.obs_size(),
            "obs_layout": p.layout(),
            "policy_joints": tracker.n_policy(),
            "command_overrides": self.command_overrides,
            "stop_reason": self.stop_reason,
            "sched": self.sched,
            "goal_ticks": self.goal_ticks,
            "unknown_kinds": self.unknown_kinds,
            "standby_ticks": self.standby_ticks,
            "starts": self.starts,
            "injected_nan_ticks": self.injected_nan_ticks,
        })
    }
}

/// The tracker's iceoryx2 ports.
struct Ports {
    state: Sub<RobotState>,
    control: Sub<Control>,
    goal: Sub<MotionGoal>,
    /// The skill layer's arm gains (scripted skills with arm_kp/kd; published before each q_ref step).
    gains: Option<Sub<JointGains>>,
    targets: Pub<JointTargets>,
    motion_goal: Pub<MotionGoal>,
    /// The PD's status: its safety state machine's state (outside `policy` the tracker sends the default pose).
    pd_status: Sub<PdStatus>,
}

impl Ports {
    fn open(node: &ipc::RtNode, run: &str, pipeline: &Pipeline, epoch: u32) -> anyhow::Result<Self> {
        let with_gains = pipeline.hit.is_some() && !pipeline.tracker.external_joints.is_empty();
        Ok(Self {
            state: topics::ROBOT_STATE.subscriber(node, run, 16)?,
            control: topics::CONTROL.subscriber(node, run, 16)?,
            // The external motion-goal input (decoupled upper body): the skill layer's q_ref.
            goal: topics::HIT_Q_REF.subscriber(node, run, 4)?,
            gains: if with_gains { Some(topics::HIT_GAINS.subscriber(node, run, 4)?) } else { None },
            targets: topics::JOINT_TARGETS.publisher(node, run, epoch)?,
            motion_goal: topics::MOTION_GOAL.publisher(node, run, epoch)?,
            pd_status: topics::PD_STATUS.subscriber(node, run, 8)?,
        })
    }
}

/// The start of the 25 Hz skill-layer step that sim time `sim_ns` falls in, ns.
pub fn hit_step_start_ns(sim_ns: u64) -> u64 {
    sim_ns / HIT_STEP_NS * HIT_STEP_NS
}

/// The velocity command a motion goal carries (`tracker.command_source = "skill"`): zero without a goal or
/// when any component is not finite.
pub fn skill_command(goal: Option<&MotionGoal>) -> [f64; 3] {
    goal.map_or([0.0; 3], |g| {
        let c = [g.vx_m_s, g.vy_m_s, g.yaw_rate_rad_s];
        if c.iter().all(|v| v.is_finite()) {
            c
        } else {
            [0.0; 3]
        }
    })
}

/// The velocity command of a policy tick at sim time `t_s`: a SET_COMMAND override, else the configured source.
pub fn command_at(override_cmd: Option<[f64; 3]>, pipeline: &Pipeline, goal: Option<&MotionGoal>, t_s: f64) -> [f64; 3] {
    override_cmd.unwrap_or_else(|| match pipeline.tracker.command_source {
        CommandSource::Schedule => pipeline.command.at(t_s),
        CommandSource::Skill => skill_command(goal),
    })
}

/// The tick loop's state: the tracker, its counters and what the control and skill-layer channels said last.
struct TickLoop<'a> {
    pipeline: &'a Pipeline,
    tracker: Tracker,
    stats: RunStats,
    heartbeat: Heartbeat,
    backoff: Backoff,
    override_cmd: Option<[f64; 3]>,
    last_goal: Option<MotionGoal>,
    /// Lockstep with a skill layer driving external joints: wait for each step's q_ref.
    wait_goal: bool,
    /// `[tracker.dart]`: noise on what is executed (demonstrations).
    dart: Option<crate::dart::Dart>,
    running: bool,
    /// The robot side asked for the default pose on the last policy tick (a bridge's start sequence).
    holding_default: bool,
    /// Sim time at which the policy (re)started after a hold; the command schedule counts from it, s.
    policy_t0_s: f64,
    /// The PD's state machine as its last status said (assumed `policy`, slot 0 active, until the first).
    pd: PdView,
    /// This tracker's policy slot (0: `[tracker]`'s policy; k: `[[policies]]` k − 1).
    slot: usize,
    /// `inject_nan_at_s` of this policy: NaN targets from this long after the policy started, s.
    inject_nan_at_s: Option<f64>,
    /// Realtime: when to look for the next policy-tick state.
    wake: crate::wake::PolicyWake,
    /// Lockstep: one sleep between policy ticks.
    idle: crate::wake::LockstepIdle,
    /// Realtime with a skill layer driving external joints: the q_ref's watchdog (hold, release, take back).
    goal_watch: Option<crate::goal_watch::GoalWatch>,
}

/// What the tracker needs of the PD's status: the state machine's state, the active policy, the switch phase.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PdView {
    /// The state machine is in `policy`.
    pub fsm_policy: bool,
    /// The active policy's slot.
    pub active: usize,
    /// A switch's prepare is under way (the active policy does not drive yet).
    pub preparing: bool,
}

impl PdView {
    /// Before the PD's first status: `policy`, slot 0.
    pub const START: PdView = PdView { fsm_policy: true, active: 0, preparing: false };

    /// From a status.
    pub fn of(st: &PdStatus) -> PdView {
        PdView {
            fsm_policy: st.fsm_state == FsmState::Policy.code(),
            active: st.active_policy as usize,
            preparing: st.switch_phase == PdStatus::SWITCH_PREPARE,
        }
    }

    /// Whether policy `slot` stands by (another is active).
    pub fn standby(&self, slot: usize) -> bool {
        self.active != slot
    }

    /// Whether policy `slot` holds its default pose instead of running: standby, outside `policy`, or preparing.
    pub fn holds(&self, slot: usize) -> bool {
        self.standby(slot) || !self.fsm_policy || self.preparing
    }
}

impl TickLoop<'_> {
    /// Runs until END, STOP or a signal (`stats.stop_reason`).
    fn run(&mut self, ports: &mut Ports) -> anyhow::Result<()> {
        let lockstep = self.pipeline.mode == Mode::Lockstep;
        let mut next_beat = monotonic_ns() + HEARTBEAT_NS;
        loop {
            if rt_common::signals::stop_requested() {
                self.stats.stop_reason = "signal";
                return Ok(());
            }
            if self.drain_control(ports)?.is_break() {
                return Ok(());
            }
            if let Some(g) = ports.goal.latest()? {
                if let Some(w) = self.goal_watch.as_mut() {
                    w.on_goal(g.header.wall_time_ns, monotonic_ns(), g.header.sim_time_ns as f64 * 1e-9);
                }
                self.last_goal = Some(g);
            }
            let mut got = false;
            while let Some(s) = ports.state.recv()? {
                got = true;
                if self.on_state(ports, &s)?.is_break() {
                    return Ok(());
                }
            }
            let now = monotonic_ns();
            if now >= next_beat {
                next_beat = now + HEARTBEAT_NS;
                let state = if self.running { ServiceState::Running } else { ServiceState::Ready };
                self.heartbeat.beat(state, self.stats.ticks);
                ports.targets.refresh();
            }
            if got {
                self.backoff.reset();
            } else if lockstep {
                match self.idle.sleep_until_ns(now) {
                    Some(t) => rt_common::time::sleep_until_ns(t),
                    None => self.backoff.snooze(),
                }
            } else {
                rt_common::time::sleep_until_ns(self.wake.sleep_until_ns(monotonic_ns()));
            }
        }
    }

    /// STOP ends the loop; SET_COMMAND overrides the velocity command.
    fn drain_control(&mut self, ports: &Ports) -> anyhow::Result<Flow> {
        while let Some(c) = ports.control.recv()? {
            if !c.is_for(ServiceKind::Tracker) {
                continue;
            }
            match c.kind() {
                Ok(ControlKind::Stop) => {
                    self.stats.stop_reason = "control_stop";
                    return Ok(Flow::Break(()));
                }
                Ok(ControlKind::SetCommand) => {
                    self.override_cmd = Some([c.args[0], c.args[1], c.args[2]]);
                    self.stats.command_overrides += 1;
                }
                Ok(_) => {}
                Err(_) => self.stats.unknown_kinds += 1,
            }
        }
        Ok(Flow::Continue(()))
    }

    /// One state: RESET resets the policy, a policy tick is answered, END ends the loop.
    fn on_state(&mut self, ports: &mut Ports, s: &RobotState) -> anyhow::Result<Flow> {
        if s.flags & state_flags::RESET != 0 {
            self.tracker.reset();
        }
        if s.flags & state_flags::POLICY_TICK != 0 {
            self.wake.on_policy_state(s.header.wall_time_ns);
        }
        if s.flags & state_flags::POLICY_TICK != 0 {
            if self.policy_tick(ports, s)?.is_break() {
                return Ok(Flow::Break(()));
            }
            self.idle.on_policy_tick(monotonic_ns());
        }
        if s.flags & state_flags::END != 0 {
            self.stats.stop_reason = "end_of_run";
            return Ok(Flow::Break(()));
        }
        Ok(Flow::Continue(()))
    }

    /// Lockstep with a skill layer: the q_ref for this tick's 25 Hz step first (deterministic runs); the skill
    /// layer publishes it on the same state. A signal ends the wait (and the loop); 20 s without it is an error.
    fn wait_for_goal(&mut self, ports: &Ports, sim_ns: u64) -> anyhow::Result<Flow> {
        let step_ns = hit_step_start_ns(sim_ns);
        let t0 = std::time::Instant::now();
        while self.last_goal.is_none_or(|g| g.header.sim_time_ns < step_ns) {
            if let Some(g) = ports.goal.latest()? {
                self.last_goal = Some(g);
                continue;
            }
            if rt_common::signals::stop_requested() {
                return Ok(Flow::Break(()));
            }
            if t0.elapsed() > GOAL_WAIT {
                bail!(
                    "lockstep: no q_ref from the skill layer (hit) for sim time {:.3} s after {} s: is the hit service running?",
                    step_ns as f64 * 1e-9,
                    GOAL_WAIT.as_secs()
                );
            }
            self.backoff.snooze();
        }
        Ok(Flow::Continue(()))
    }

    /// A policy tick: external goal and gains, command, inference, targets and motion goal out, counters.
    fn policy_tick(&mut self, ports: &mut Ports, s: &RobotState) -> anyhow::Result<Flow> {
        if let Some(st) = ports.pd_status.latest()? {
            self.pd = PdView::of(&st);
        }
        // The robot side's start sequence (a bridge), the PD's state machine outside `policy`, another policy
        // active or a switch to this one preparing: the default pose.
        let standby = self.pd.standby(self.slot);
        let hold = s.flags & state_flags::HOLD_DEFAULT != 0 || self.pd.holds(self.slot);
        if self.holding_default && !hold {
            // The policy starts afresh (history, phase, yaw offsets) when the robot side lets it drive.
            self.tracker.reset();
            self.policy_t0_s = s.header.sim_time_ns as f64 * 1e-9;
            self.stats.starts += 1;
        }
        self.holding_default = hold;
        if standby {
            self.stats.standby_ticks += 1;
        }
        let t_s = s.header.sim_time_ns as f64 * 1e-9;
        if self.wait_goal && self.wait_for_goal(ports, s.header.sim_time_ns)?.is_break() {
            // The signal ends the loop; its reason is already "signal".
            return Ok(Flow::Break(()));
        }
        // Realtime: a q_ref silent past tracker.goal_timeout_ms is released (the policy alone drives).
        let (in_force, weight) = match self.goal_watch.as_mut() {
            Some(w) => {
                let weight = w.tick(monotonic_ns(), t_s);
                (w.goal_in_force(), weight)
            }
            None => (true, 1.0),
        };
        self.tracker.set_external_weight(weight);
        let mut goal = if in_force { self.last_goal } else { None };
        let mut cmd = command_at(self.override_cmd, self.pipeline, goal.as_ref(), t_s - self.policy_t0_s);
        if let Some(d) = self.dart.as_mut() {
            cmd = d.perturb(t_s, cmd, goal.as_mut());
        }
        if let Some(g) = goal.as_ref() {
            self.tracker.set_external_goal_at(g, t_s, HIT_STEP_NS as f64 * 1e-9);
            self.stats.goal_ticks += 1;
        }
        if let Some(gs) = ports.gains.as_ref() {
            // Sent just before the q_ref of the same step: in lockstep it is here by now.
            if let Some(g) = gs.latest()? {
                self.tracker.set_external_gains(&g);
            }
            if !in_force {
                self.tracker.clear_external_gains();
            }
        }
        let run_policy = !hold && (self.pipeline.tracker.run_at_start || s.header.seq != 0);
        let info = self.tracker.tick(s, cmd, run_policy)?;
        let inject = run_policy && self.inject_nan_at_s.is_some_and(|t| t_s - self.policy_t0_s >= t);
        self.stats.injected_nan_ticks += inject as u64;
        let tracker = &self.tracker;
        let slot = self.slot as u32;
        let flags = if standby { JointTargets::STANDBY } else { 0 } | if run_policy { 0 } else { JointTargets::HOLDING };
        ports.targets.send_with(|t| {
            tracker.fill_targets(t);
            t.policy_slot = slot;
            t.flags |= flags;
            if inject {
                // Fault injection (tests): the policy's outputs turn NaN.
                t.q_rad.iter_mut().for_each(|q| *q = f64::NAN);
            }
            t.header.sim_time_ns = s.header.sim_time_ns;
            t.header.source_seq = s.header.seq;
            t.header.source_wall_ns = s.header.wall_time_ns;
        })?;
        if self.pipeline.mode == Mode::Lockstep {
            // The PD (on this core with `schedule.lockstep_pin`) waits for exactly these targets: hand it the
            // core now, the motion goal and the counters below can wait until the sim steps.
            std::thread::yield_now();
        }
        if !standby {
            ports.motion_goal.send_with(|g| {
                tracker.fill_motion_goal(g);
                g.header.sim_time_ns = s.header.sim_time_ns;
                g.header.source_seq = s.header.seq;
                g.header.source_wall_ns = s.header.wall_time_ns;
            })?;
        }
        self.stats.ticks += 1;
        if info.ran {
            self.stats.inferences += 1;
            self.stats.hist.record_ns(info.inference_ns);
            self.stats.inference_ns_total += info.inference_ns;
        }
        if let Some(e) = info.q_ref_err {
            self.stats.q_ref_err_sum += e;
            self.stats.q_ref_ticks += 1;
        }
        if !self.running {
            self.running = true;
            self.heartbeat.beat(ServiceState::Running, self.stats.ticks);
        }
        Ok(Flow::Continue(()))
    }
}

/// Waits for the sim's robot description and binds the policy to its joints.
fn bind_to_robot(node: &ipc::RtNode, run: &str, policy: Policy, tc: &rt_low_config::TrackerConfig) -> anyhow::Result<Tracker> {
    let info_sub: Sub<RobotInfo> = topics::ROBOT_INFO.subscriber(node, run, 1)?;
    let info = ipc::wait_latched(&info_sub, ipc::ROBOT_INFO_WAIT, ipc::ROBOT_INFO_HINT)?;
    let n_robot = info.n_joints as usize;
    shared_types::check_joint_count(n_robot).map_err(anyhow::Error::msg)?;
    let robot_joints: Vec<String> = (0..n_robot).map(|i| info.joint_name(i).to_string()).collect();
    let opts = TrackerOptions { external_joints: tc.external_joints.clone(), external_obs_nominal: tc.external_obs_nominal };
    Ok(Tracker::new(policy, &robot_joints, Some(&info.q_init_rad[..n_robot]), &opts)?)
}

/// Pinning, timer slack and (realtime) SCHED_FIFO — only after loading and warm-up, so a swapped-in or
/// restarted instance loads at normal priority and cannot delay the running loops. Returns the scheduling.
fn go_realtime(pipeline: &Pipeline) -> String {
    let tc = &pipeline.tracker;
    let realtime = pipeline.mode == Mode::Realtime;
    if let Some(cpu) = tc.cpu {
        if realtime {
            rt_common::time::pin_to_cpu(cpu);
        }
    }
    rt_common::time::set_timer_slack_ns(1);
    if let Some(cpu) = pipeline.pin_for_lockstep(rt_pipeline::LockstepRole::Control) {
        return format!("other, cpu {cpu}");
    }
    if realtime && tc.sched_fifo {
        match rt_common::time::try_sched_fifo(tc.priority) {
            rt_common::time::SchedOutcome::Fifo(pr) => format!("fifo:{pr}"),
            rt_common::time::SchedOutcome::Other(e) => format!("other ({e})"),
        }
    } else {
        "other".into()
    }
}

/// This process's policy slot: `G1RT_POLICY_SLOT` (set by the supervisor for `tracker-NAME`), else 0.
pub fn policy_slot(pipeline: &Pipeline) -> anyhow::Result<usize> {
    let Ok(v) = std::env::var("G1RT_POLICY_SLOT") else { return Ok(0) };
    let slot: usize = v.trim().parse().with_context(|| format!("G1RT_POLICY_SLOT={v:?} is not a number"))?;
    let n = pipeline.policy_names().len();
    if slot >= n {
        bail!("G1RT_POLICY_SLOT={slot}: the pipeline has {n} policies ([tracker] and {} [[policies]])", n - 1);
    }
    Ok(slot)
}

/// The process body: load and warm up the policy, bind it to the sim's robot, answer policy ticks until END,
/// STOP or a signal, write the report.
pub fn run(args: &ServiceArgs) -> anyhow::Result<()> {
    let pipeline = Pipeline::load(&args.pipeline)?;
    let tc = &pipeline.tracker;
    let run = args.run_id.as_str();
    let slot = policy_slot(&pipeline)?;
    let service = pipeline.tracker_service(slot);
    let (spec_path, model, inject_nan_at_s) = pipeline.policy_of_slot(slot);
    let spec = PolicySpec::load(spec_path)?;

    let node = ipc::node(run, &service)?;
    let mut heartbeat = Heartbeat::new(&node, run, ServiceKind::Tracker, args.epoch)?.with_instance(slot as u32);
    heartbeat.beat(ServiceState::Starting, 0);

    // Model: load, contract, warm-up inference.
    let policy = Policy::load(spec, spec_path, model).with_context(|| format!("policy {}", spec_path.display()))?;
    heartbeat.beat(ServiceState::Warming, 0);
    let tracker = bind_to_robot(&node, run, policy, tc)?;
    let mut ports = Ports::open(&node, run, &pipeline, args.epoch)?;
    let sched = go_realtime(&pipeline);
    heartbeat.beat(ServiceState::Ready, 0);

    let mut tl = TickLoop {
        pipeline: &pipeline,
        tracker,
        stats: RunStats { stop_reason: "signal", ..Default::default() },
        heartbeat,
        backoff: Backoff::new(),
        override_cmd: None,
        last_goal: None,
        wait_goal: pipeline.mode == Mode::Lockstep && pipeline.hit.is_some() && !tc.external_joints.is_empty(),
        dart: tc.dart.clone().map(crate::dart::Dart::new),
        running: false,
        holding_default: false,
        policy_t0_s: 0.0,
        pd: PdView::START,
        slot,
        inject_nan_at_s,
        wake: crate::wake::PolicyWake::new(pipeline.schedule.shared(), pipeline.physics_dt_ns() * tc.decimation as u64),
        idle: crate::wake::LockstepIdle::default(),
        goal_watch: (pipeline.mode == Mode::Realtime && pipeline.hit.is_some() && !tc.external_joints.is_empty())
            .then(|| crate::goal_watch::GoalWatch::new(tc.goal_timeout_ms, tc.goal_blend_ms)),
    };
    tl.run(&mut ports)?;
    rt_common::time::sched_other();
    tl.heartbeat.beat(ServiceState::Stopping, tl.stats.ticks);
    tl.stats.sched = sched;
    let mut report = tl.stats.report(&tl.tracker, pipeline.mode);
    report["dart"] = tl.dart.as_ref().map_or(serde_json::Value::Null, crate::dart::Dart::report);
    report["slot"] = slot.into();
    if let (Some(w), Some(r)) = (tl.goal_watch.as_ref(), report.as_object_mut()) {
        if let serde_json::Value::Object(g) = w.report() {
            r.extend(g);
        }
    }
    report["name"] = pipeline.policy_names()[slot].clone().into();
    rt_common::report::write_report(&args.run_dir, &service, args.epoch, &report)
        .with_context(|| format!("writing the report into {}", args.run_dir.display()))?;
    Ok(())
}

/// `rt-tracker --check-spec SPEC.toml [--model M.onnx] [--robot ROBOT.toml | --robot-joints NAME... | --profile PROFILE.toml]`:
/// validates a spec and its model without a sim (load, contract, warm-up, joint map); with a DDS robot profile,
/// refuses a policy whose joints the profile does not drive (naming the policy, the profile and the joints);
/// prints a JSON summary.
pub fn check_spec(argv: &[String]) -> anyhow::Result<serde_json::Value> {
    let mut spec_path = None;
    let mut model = None;
    let mut joints: Option<Vec<String>> = None;
    let mut profile: Option<rt_io_config::RobotProfile> = None;
    let mut it = argv.iter().peekable();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--check-spec" => spec_path = it.next().cloned(),
            "--model" => model = it.next().cloned(),
            "--robot" => {
                let p = it.next().context("--robot needs a file")?;
                let r: rt_common::config::RobotConfig = rt_common::config::load_toml(std::path::Path::new(p))?;
                joints = Some(r.joints);
            }
            "--profile" => {
                let p = it.next().context("--profile needs a robot profile (config/robots/*.toml)")?;
                let pr = rt_io_config::RobotProfile::load(std::path::Path::new(p))?;
                joints = Some(pr.ordered().into_iter().map(|(n, _)| n.to_string()).collect());
                profile = Some(pr);
            }
            "--robot-joints" => {
                let mut v = Vec::new();
                while let Some(n) = it.next_if(|n| !n.starts_with("--")) {
                    v.extend(n.split(',').filter(|s| !s.is_empty()).map(String::from));
                }
                joints = Some(v);
            }
            o => bail!(
                "unknown argument '{o}' (usage: --check-spec SPEC.toml [--model M.onnx] [--robot ROBOT.toml | --robot-joints NAME... | --profile PROFILE.toml])"
            ),
        }
    }
    let spec_path = std::path::PathBuf::from(spec_path.context("--check-spec needs a spec file")?);
    let spec = PolicySpec::load(&spec_path)?;
    let policy = Policy::load(spec, &spec_path, model.as_deref().map(std::path::Path::new))?;
    let mut out = serde_json::json!({
        "ok": true,
        "policy": policy.spec.name,
        "model": policy.model.path(),
        "obs_size": policy.obs_size(),
        "obs_layout": policy.layout(),
        "policy_joints": policy.joint_names,
    });
    if let Some(pr) = &profile {
        let held = pr.check_policy(&policy.spec.name, &policy.joint_names)?;
        out["held_joints"] = held.iter().map(|h| h.name.clone()).collect::<Vec<_>>().into();
    }
    if let Some(j) = joints {
        let t = Tracker::new(policy, &j, None, &TrackerOptions::default())?;
        out["joint_map"] = serde_json::json!(t.joint_map());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::Payload;

    fn pipeline(command_source: &str) -> Pipeline {
        let text = format!(
            r#"name = "t"
mode = "lockstep"
duration_s = 1.0
[sim]
robot = "config/robots/g1_12dof.toml"
timestep_s = 0.002
[pd]
[tracker]
policy = "config/policies/unitree_rlgym_g1_walk.toml"
decimation = 10
command_source = "{command_source}"
[command]
schedule = [[0.0, 0.1, 0.0, 0.0], [2.0, 0.5, -0.2, 0.3]]
"#
        );
        rt_common::config::parse_toml(std::path::Path::new("t.toml"), &text).unwrap()
    }

    fn goal(v: [f64; 3]) -> MotionGoal {
        let mut g = MotionGoal::zeroed();
        (g.vx_m_s, g.vy_m_s, g.yaw_rate_rad_s) = (v[0], v[1], v[2]);
        g
    }

    #[test]
    fn hit_step_start_rounds_down_to_the_25hz_step() {
        assert_eq!(hit_step_start_ns(0), 0);
        assert_eq!(hit_step_start_ns(39_999_999), 0);
        assert_eq!(hit_step_start_ns(40_000_000), 40_000_000);
        assert_eq!(hit_step_start_ns(1_234_000_000), 1_200_000_000);
    }

    #[test]
    fn skill_command_is_zero_without_a_goal_or_with_a_non_finite_component() {
        assert_eq!(skill_command(None), [0.0; 3]);
        assert_eq!(skill_command(Some(&goal([0.4, -0.1, 0.2]))), [0.4, -0.1, 0.2]);
        assert_eq!(skill_command(Some(&goal([0.4, f64::NAN, 0.2]))), [0.0; 3]);
        assert_eq!(skill_command(Some(&goal([f64::INFINITY, 0.0, 0.0]))), [0.0; 3]);
    }

    #[test]
    fn command_is_the_override_else_the_schedule_or_the_skill() {
        let sched = pipeline("schedule");
        let g = goal([0.7, 0.0, 0.0]);
        assert_eq!(command_at(None, &sched, Some(&g), 1.0), [0.1, 0.0, 0.0]);
        assert_eq!(command_at(None, &sched, Some(&g), 2.5), [0.5, -0.2, 0.3]);
        assert_eq!(command_at(Some([0.0, 0.3, 0.0]), &sched, Some(&g), 2.5), [0.0, 0.3, 0.0]);
        let skill = pipeline("skill");
        assert_eq!(command_at(None, &skill, Some(&g), 2.5), [0.7, 0.0, 0.0]);
        assert_eq!(command_at(None, &skill, None, 2.5), [0.0; 3]);
        assert_eq!(command_at(Some([0.2, 0.0, 0.0]), &skill, Some(&g), 2.5), [0.2, 0.0, 0.0]);
    }
}
