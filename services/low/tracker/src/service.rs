//! The tracker process: wiring to iceoryx2 and the tick protocol (ARCHITECTURE.md). `main` only calls [`run`].

use crate::stats::LatencyHist;
use crate::{Policy, PolicySpec, Tracker, TrackerOptions};
use anyhow::{bail, Context};
use rt_common::config::{CommandSource, Mode, Pipeline};
use rt_common::ipc::{self, Pub, Qos, Sub};
use rt_common::time::{monotonic_ns, Backoff};
use rt_common::ServiceArgs;
use shared_types::{
    control_kind, names, service_kind, service_state, state_flags, Control, JointGains,
    JointTargets, MotionGoal, Payload, RobotInfo, RobotState, ServiceStatus,
};
use std::time::Duration;

/// Heartbeat period.
pub const HEARTBEAT_NS: u64 = 500_000_000;
/// The skill layer's output step (25 Hz), ns.
pub const HIT_STEP_NS: u64 = 40_000_000;
/// Lockstep: longest wait for the skill layer's q_ref.
pub const GOAL_WAIT: Duration = Duration::from_secs(20);
/// Realtime polling sleep.
pub const REALTIME_POLL: Duration = Duration::from_micros(150);

/// Service name of the external motion-goal input (decoupled upper body).
pub fn goal_input(run: &str) -> String {
    shared_types::names::hit_q_ref(run)
}

/// Counters for the report.
#[derive(Default)]
pub struct RunStats {
    /// Policy ticks answered.
    pub ticks: u64,
    /// Ticks the policy ran.
    pub inferences: u64,
    /// Inference latency.
    pub hist: LatencyHist,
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
            "q_ref_err_mean_rad": if self.q_ref_ticks > 0 { Some(self.q_ref_err_sum / self.q_ref_ticks as f64) } else { None },
            "obs_size": p.obs_size(),
            "obs_layout": p.layout(),
            "policy_joints": tracker.n_policy(),
            "command_overrides": self.command_overrides,
            "stop_reason": self.stop_reason,
            "sched": self.sched,
            "goal_ticks": self.goal_ticks,
        })
    }
}

fn status(pubr: &mut Pub<ServiceStatus>, state: u32, counter: u64) {
    let _ = pubr.send_with(|s| {
        s.kind = service_kind::TRACKER;
        s.state = state;
        s.pid = std::process::id();
        s.counter = counter;
    });
}

/// The process body.
pub fn run(args: &ServiceArgs) -> anyhow::Result<()> {
    let pipeline = Pipeline::load(&args.pipeline)?;
    let tc = &pipeline.tracker;
    let run = args.run_id.as_str();
    let spec = PolicySpec::load(&tc.policy)?;

    let node = ipc::node(run, "tracker")?;
    let mut status_pub =
        Pub::<ServiceStatus>::new(&node, &names::service_status(run), Qos::STATUS, args.epoch)?;
    status(&mut status_pub, service_state::STARTING, 0);

    // Model: load, contract, warm-up inference.
    let policy = Policy::load(spec, &tc.policy, tc.model.as_deref())
        .with_context(|| format!("policy {}", tc.policy.display()))?;
    status(&mut status_pub, service_state::WARMING, 0);

    let info_name = names::robot_info(run);
    let info_sub = Sub::<RobotInfo>::new(&node, &info_name, Qos::LATCHED, 1)?;
    let info = ipc::wait_latched(&info_sub, ipc::ROBOT_INFO_WAIT, ipc::ROBOT_INFO_HINT)?;
    let n_robot = info.n_joints as usize;
    shared_types::check_joint_count(n_robot).map_err(anyhow::Error::msg)?;
    let robot_joints: Vec<String> = (0..n_robot)
        .map(|i| info.joint_name(i).to_string())
        .collect();
    let opts = TrackerOptions {
        external_joints: tc.external_joints.clone(),
        external_obs_nominal: tc.external_obs_nominal,
    };
    let mut tracker = Tracker::new(
        policy,
        &robot_joints,
        Some(&info.q_init_rad[..n_robot]),
        &opts,
    )?;

    let state_sub = Sub::<RobotState>::new(&node, &names::robot_state(run), Qos::STREAM, 16)?;
    let control_sub = Sub::<Control>::new(&node, &names::control(run), Qos::STATUS, 16)?;
    let goal_sub = Sub::<MotionGoal>::new(&node, &goal_input(run), Qos::POLICY, 4)?;
    // The skill layer's arm gains (scripted skills with arm_kp/kd; published before each q_ref step).
    let gains_sub = if pipeline.hit.is_some() && !tc.external_joints.is_empty() {
        Some(Sub::<JointGains>::new(&node, &names::hit_gains(run), Qos::POLICY, 4)?)
    } else {
        None
    };
    let mut targets_pub =
        Pub::<JointTargets>::new(&node, &names::joint_targets(run), Qos::POLICY, args.epoch)?;
    let mut goal_pub =
        Pub::<MotionGoal>::new(&node, &names::motion_goal(run), Qos::POLICY, args.epoch)?;

    if let Some(cpu) = tc.cpu {
        if pipeline.mode == Mode::Realtime {
            rt_common::time::pin_to_cpu(cpu);
        }
    }
    rt_common::time::set_timer_slack_ns(1);
    // Real-time priority only now, after loading and warm-up: a swapped-in or restarted instance
    // loads at normal priority and cannot delay the running loops.
    let sched = if pipeline.mode == Mode::Realtime && tc.sched_fifo {
        match rt_common::time::try_sched_fifo(tc.priority) {
            rt_common::time::SchedOutcome::Fifo(pr) => format!("fifo:{pr}"),
            rt_common::time::SchedOutcome::Other(e) => format!("other ({e})"),
        }
    } else {
        "other".into()
    };
    status(&mut status_pub, service_state::READY, 0);

    let lockstep = pipeline.mode == Mode::Lockstep;
    let mut stats = RunStats {
        stop_reason: "signal",
        ..Default::default()
    };
    let mut backoff = Backoff::new();
    let mut override_cmd: Option<[f64; 3]> = None;
    let mut last_goal: Option<MotionGoal> = None;
    let wait_goal = lockstep && pipeline.hit.is_some() && !tc.external_joints.is_empty();
    let mut next_beat = monotonic_ns() + HEARTBEAT_NS;
    let mut running = false;
    'outer: loop {
        if rt_common::signals::stop_requested() {
            stats.stop_reason = "signal";
            break;
        }
        while let Some(c) = control_sub.recv()? {
            if c.target_kind != u32::MAX && c.target_kind != service_kind::TRACKER {
                continue;
            }
            match c.kind {
                control_kind::STOP => {
                    stats.stop_reason = "control_stop";
                    break 'outer;
                }
                control_kind::SET_COMMAND => {
                    override_cmd = Some([c.args[0], c.args[1], c.args[2]]);
                    stats.command_overrides += 1;
                }
                _ => {}
            }
        }
        if let Some(g) = goal_sub.latest()? {
            last_goal = Some(g);
        }
        let mut got = false;
        while let Some(s) = state_sub.recv()? {
            got = true;
            if s.flags & state_flags::RESET != 0 {
                tracker.reset();
            }
            if s.flags & state_flags::POLICY_TICK != 0 {
                let t_s = s.header.sim_time_ns as f64 * 1e-9;
                if wait_goal {
                    // Lockstep with a skill layer: the q_ref for this tick's 25 Hz step first
                    // (deterministic runs); the skill layer publishes it on the same state.
                    let step_ns = s.header.sim_time_ns / HIT_STEP_NS * HIT_STEP_NS;
                    let t0 = std::time::Instant::now();
                    while last_goal.map_or(true, |g| g.header.sim_time_ns < step_ns) {
                        if let Some(g) = goal_sub.latest()? {
                            last_goal = Some(g);
                            continue;
                        }
                        if rt_common::signals::stop_requested() {
                            break 'outer;
                        }
                        if t0.elapsed() > GOAL_WAIT {
                            bail!("lockstep: no q_ref from the skill layer (hit) for sim time {:.3} s after {} s: is the hit service running?", step_ns as f64 * 1e-9, GOAL_WAIT.as_secs());
                        }
                        backoff.snooze();
                    }
                }
                if let Some(g) = last_goal.as_ref() {
                    tracker.set_external_goal_at(g, t_s, HIT_STEP_NS as f64 * 1e-9);
                    stats.goal_ticks += 1;
                }
                if let Some(gs) = gains_sub.as_ref() {
                    // Sent just before the q_ref of the same step: in lockstep it is here by now.
                    if let Some(g) = gs.latest()? {
                        tracker.set_external_gains(&g);
                    }
                }
                let cmd = override_cmd.unwrap_or_else(|| match tc.command_source {
                    CommandSource::Schedule => pipeline.command.at(t_s),
                    CommandSource::Skill => last_goal.map_or([0.0; 3], |g| {
                        let c = [g.vx_m_s, g.vy_m_s, g.yaw_rate_rad_s];
                        if c.iter().all(|v| v.is_finite()) { c } else { [0.0; 3] }
                    }),
                });
                let run_policy = tc.run_at_start || s.header.seq != 0;
                let info = tracker.tick(&s, cmd, run_policy)?;
                targets_pub.send_with(|t| {
                    tracker.fill_targets(t);
                    t.header.sim_time_ns = s.header.sim_time_ns;
                    t.header.source_seq = s.header.seq;
                    t.header.source_wall_ns = s.header.wall_time_ns;
                })?;
                goal_pub.send_with(|g| {
                    tracker.fill_motion_goal(g);
                    g.header.sim_time_ns = s.header.sim_time_ns;
                    g.header.source_seq = s.header.seq;
                    g.header.source_wall_ns = s.header.wall_time_ns;
                })?;
                stats.ticks += 1;
                if info.ran {
                    stats.inferences += 1;
                    stats.hist.record_ns(info.inference_ns);
                }
                if let Some(e) = info.q_ref_err {
                    stats.q_ref_err_sum += e;
                    stats.q_ref_ticks += 1;
                }
                if !running {
                    running = true;
                    status(&mut status_pub, service_state::RUNNING, stats.ticks);
                }
            }
            if s.flags & state_flags::END != 0 {
                stats.stop_reason = "end_of_run";
                break 'outer;
            }
        }
        let now = monotonic_ns();
        if now >= next_beat {
            next_beat = now + HEARTBEAT_NS;
            status(
                &mut status_pub,
                if running {
                    service_state::RUNNING
                } else {
                    service_state::READY
                },
                stats.ticks,
            );
            targets_pub.refresh();
        }
        if got {
            backoff.reset();
        } else if lockstep {
            backoff.snooze();
        } else {
            std::thread::sleep(REALTIME_POLL);
        }
    }
    rt_common::time::sched_other();
    status(&mut status_pub, service_state::STOPPING, stats.ticks);
    stats.sched = sched;
    let report = stats.report(&tracker, pipeline.mode);
    rt_common::report::write_report(&args.run_dir, "tracker", args.epoch, &report)
        .with_context(|| format!("writing the report into {}", args.run_dir.display()))?;
    let _ = RobotState::zeroed;
    Ok(())
}

/// `rt-tracker --check-spec SPEC.toml [--model M.onnx] [--robot ROBOT.toml | --robot-joints NAME...]`: validates a spec and its
/// model without a sim (load, contract, warm-up, joint map); prints a JSON summary.
pub fn check_spec(argv: &[String]) -> anyhow::Result<serde_json::Value> {
    let mut spec_path = None;
    let mut model = None;
    let mut joints: Option<Vec<String>> = None;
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
            "--robot-joints" => {
                let mut v = Vec::new();
                while let Some(n) = it.peek() {
                    if n.starts_with("--") {
                        break;
                    }
                    v.extend(it.next().unwrap().split(',').filter(|s| !s.is_empty()).map(String::from));
                }
                joints = Some(v);
            }
            o => bail!("unknown argument '{o}' (usage: --check-spec SPEC.toml [--model M.onnx] [--robot ROBOT.toml | --robot-joints NAME...])"),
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
    if let Some(j) = joints {
        let t = Tracker::new(policy, &j, None, &TrackerOptions::default())?;
        out["joint_map"] = serde_json::json!(t.joint_map());
    }
    Ok(out)
}
