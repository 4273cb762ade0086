//! The sim process: lockstep and realtime loops over iceoryx2. What a lockstep step waits for (recorder,
//! supervisor, PD) is one state machine, [`crate::gates`]; this module wires its peers to iceoryx2.

use crate::camera::CameraReport;
use crate::gates::{Gate, LockstepGates, Needs, Peers, Verdict};
use crate::render::Renderers;
use crate::SimCore;
use iceoryx2::prelude::ZeroCopySend;
use rt_common::config::Mode;
use rt_common::ipc::{self, Heartbeat, IpcError, Pub, Qos, Sub};
use rt_common::time::{monotonic_ns, Backoff, Periodic};
use rt_common::topics;
use rt_common::{signals, ServiceArgs};
use rt_pipeline::Pipeline;
use serde::Serialize;
use shared_types::{state_flags, Control, ControlKind, MotorCommand, Payload, RecorderAck, RobotState, ServiceKind, ServiceState, TaskAck};

/// A hoist change in [`SimReport::hoist`].
#[derive(Debug, Default, Clone, Copy, Serialize)]
pub struct HoistChange {
    /// Sim time, s.
    pub at_s: f64,
    /// Engaged (true) or released.
    pub engaged: bool,
}

/// What the sim reports at exit (merged into the run summary by the supervisor).
#[derive(Debug, Default, Clone, Serialize)]
pub struct SimReport {
    /// Pipeline.
    pub pipeline: String,
    /// "lockstep" | "realtime".
    pub mode: String,
    /// Physics steps taken.
    pub steps: u64,
    /// Sim time reached, s.
    pub sim_time_s: f64,
    /// Monotonic ns of the first physics step.
    pub first_step_wall_ns: u64,
    /// Monotonic ns of the last physics step.
    pub last_step_wall_ns: u64,
    /// Pelvis position at the first physics step.
    pub base_start: [f64; 3],
    /// Pelvis position at the last physics step.
    pub base_end: [f64; 3],
    /// Lowest pelvis height, m.
    pub min_base_z: f64,
    /// Pelvis below the fall height at any time.
    pub fell: bool,
    /// Sim time of the first fall, s.
    pub fell_at_s: Option<f64>,
    /// Realtime: physics steps that started more than one period late.
    pub step_deadline_misses: u64,
    /// Realtime: scheduling of the physics loop ("fifo:70", or "other (why)").
    pub sched: String,
    /// Steps taken with no fresh command (realtime: the last command held).
    pub steps_without_new_command: u64,
    /// Realtime: steps in which the command was older than `sim.stale_command_ms` and the sim
    /// emulated the motor drivers holding it.
    pub steps_motor_hold: u64,
    /// Non-finite torques replaced by zero (must be 0).
    pub nonfinite_torques: u64,
    /// Lockstep: total wall time spent waiting for the PD, s.
    pub wait_pd_s: f64,
    /// Lockstep: total wall time spent waiting for the recorder, s.
    pub wait_recorder_s: f64,
    /// Lockstep: wall time waiting for the task layer's decisions (planner, monitor), s.
    pub wait_task_s: f64,
    /// Wall time in MuJoCo, s.
    pub physics_s: f64,
    /// Resets done.
    pub resets: u64,
    /// The hoist's changes `[{at_s, engaged}]` (sim time; empty without `[sim.hoist]`).
    pub hoist: Vec<HoistChange>,
    /// Stopped early (STOP/signal) rather than at the end of the duration.
    pub stopped_early: bool,
    /// Pipeline latency: from the stamp of the state a tracker output was computed from to this
    /// process applying the first torque computed from that output.
    pub pipeline_latency: LatencyReport,
    /// Lockstep: where the wait for the PD went (absent in realtime).
    pub lockstep_handoff: Option<crate::handoff::HandoffReport>,
    /// Head cameras (absent without `[cameras]`).
    pub cameras: Option<CameraReport>,
    /// Chase-camera video (absent without `--video`).
    pub video: Option<crate::video::VideoReport>,
    /// Task scene: seed, initial and final poses of the tracked bodies (absent without `[scene]`).
    pub scene: Option<crate::scene::SceneReport>,
    /// Control messages of a kind this build does not know (ignored).
    pub unknown_kinds: u64,
}

/// Pipeline latency figures, with the mean of each hop.
#[derive(Debug, Default, Clone, Serialize)]
pub struct LatencyReport {
    /// Tracker outputs whose first torque was applied.
    pub samples: u64,
    /// Median, ns.
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// Maximum, ns.
    pub max_ns: u64,
    /// Mean state stamp → targets published (tracker wake-up + observation + inference), ns.
    pub mean_tracker_ns: f64,
    /// Mean targets published → PD command published (the PD's wait for its next tick), ns.
    pub mean_pd_ns: f64,
    /// Mean PD command published → applied by the sim (the sim's wait for its next step), ns.
    pub mean_sim_ns: f64,
    /// Age of the robot state each PD command was computed from (state published → command published), over
    /// every command the sim took; median, ns.
    pub state_age_at_pd_p50_ns: Option<u64>,
    /// The same, 99th percentile, ns.
    pub state_age_at_pd_p99_ns: Option<u64>,
    /// A tracker output's publication → the first PD command computed from it; median, ns.
    pub target_to_pd_p50_ns: Option<u64>,
    /// The same, 99th percentile, ns.
    pub target_to_pd_p99_ns: Option<u64>,
    /// Share of tracker outputs whose first torque was applied at the first physics step after their state.
    pub first_step_share: Option<f64>,
}

/// Records pipeline latency without allocating.
pub struct LatencyMeter {
    hist: hdrhistogram::Histogram<u64>,
    state_age: hdrhistogram::Histogram<u64>,
    target_to_pd: hdrhistogram::Histogram<u64>,
    first_step: u64,
    last_source_seq: u64,
    sums: [f64; 3],
}

impl Default for LatencyMeter {
    fn default() -> Self {
        Self::new()
    }
}

fn latency_hist() -> hdrhistogram::Histogram<u64> {
    hdrhistogram::Histogram::new_with_bounds(1, 10_000_000_000, 3).expect("bounds")
}

impl LatencyMeter {
    /// A meter for latencies from 1 ns to 10 s.
    pub fn new() -> Self {
        Self {
            hist: latency_hist(),
            state_age: latency_hist(),
            target_to_pd: latency_hist(),
            first_step: 0,
            last_source_seq: u64::MAX,
            sums: [0.0; 3],
        }
    }
    /// Called when the sim applies `c` at `now_ns`, the newest state it had published being `last_state_seq`:
    /// the state's age at the PD for every command; for the first application of each tracker output, the
    /// end-to-end latency, its hops, and whether this is the first physics step after the output's state.
    #[inline]
    pub fn applied(&mut self, c: &MotorCommand, now_ns: u64, last_state_seq: u64) {
        if c.header.source_wall_ns > 0 && c.header.wall_time_ns >= c.header.source_wall_ns {
            let _ = self.state_age.record((c.header.wall_time_ns - c.header.source_wall_ns).max(1));
        }
        if c.targets_source_wall_ns == 0 || c.targets_source_seq == self.last_source_seq {
            return;
        }
        self.last_source_seq = c.targets_source_seq;
        let _ = self.hist.record(now_ns.saturating_sub(c.targets_source_wall_ns).max(1));
        let _ = self.target_to_pd.record(c.header.wall_time_ns.saturating_sub(c.targets_wall_ns).max(1));
        self.first_step += u64::from(c.targets_source_seq == last_state_seq);
        self.sums[0] += c.targets_wall_ns.saturating_sub(c.targets_source_wall_ns) as f64;
        self.sums[1] += c.header.wall_time_ns.saturating_sub(c.targets_wall_ns) as f64;
        self.sums[2] += now_ns.saturating_sub(c.header.wall_time_ns) as f64;
    }
    /// The figures.
    pub fn report(&self) -> LatencyReport {
        let q = |h: &hdrhistogram::Histogram<u64>, x: f64| (!h.is_empty()).then(|| h.value_at_quantile(x));
        let n = self.hist.len();
        let mut r = LatencyReport {
            state_age_at_pd_p50_ns: q(&self.state_age, 0.5),
            state_age_at_pd_p99_ns: q(&self.state_age, 0.99),
            ..Default::default()
        };
        if n == 0 {
            return r;
        }
        r.samples = n;
        r.p50_ns = self.hist.value_at_quantile(0.5);
        r.p99_ns = self.hist.value_at_quantile(0.99);
        r.max_ns = self.hist.max();
        r.mean_tracker_ns = self.sums[0] / n as f64;
        r.mean_pd_ns = self.sums[1] / n as f64;
        r.mean_sim_ns = self.sums[2] / n as f64;
        r.target_to_pd_p50_ns = q(&self.target_to_pd, 0.5);
        r.target_to_pd_p99_ns = q(&self.target_to_pd, 0.99);
        r.first_step_share = Some(self.first_step as f64 / n as f64);
        r
    }
}

/// A payload that acks "everything through sequence number n" (a lockstep gate's release).
pub trait AckedThrough {
    /// The sequence number acked through.
    fn acked_through(&self) -> u64;
}

impl AckedThrough for RecorderAck {
    fn acked_through(&self) -> u64 {
        self.taken_through_seq
    }
}

impl AckedThrough for TaskAck {
    fn acked_through(&self) -> u64 {
        self.decided_through_seq
    }
}

/// The payload of the supervisor's acks on `<run>/supervisor/task_ack` (decisions taken through a state).
pub type SupervisorAck = TaskAck;

/// Drains `sub`: the highest "acked through" received, if any.
fn drain_acks<T: AckedThrough + Payload + ZeroCopySend + core::fmt::Debug>(sub: &Sub<T>) -> Result<Option<u64>, IpcError> {
    let mut max: Option<u64> = None;
    while let Some(a) = sub.recv()? {
        max = Some(max.map_or(a.acked_through(), |m| m.max(a.acked_through())));
    }
    Ok(max)
}

struct Ports {
    state: Pub<RobotState>,
    heartbeat: Heartbeat,
    cmd: Sub<MotorCommand>,
    control: Sub<Control>,
    ack: Sub<RecorderAck>,
    /// Supervisor → sim: decisions taken through this state (lockstep gate).
    supervisor_ack: Sub<SupervisorAck>,
    info: Pub<shared_types::RobotInfo>,
    /// A STOP stamped with a sim time (`args[0]` s > 0, the task layer's in lockstep): the run ends at
    /// the first step at or after it, whenever the message was read — so runs repeat exactly.
    stop_at_ns: Option<u64>,
    /// Control messages read while waiting (only STOP acts there), handled at the next step.
    deferred: [Option<Control>; 4],
    /// Control messages of an unknown kind, ignored.
    unknown_kinds: u64,
}

impl Ports {
    /// A STOP: true when it ends the run now; a stamped one is remembered instead.
    fn stop_now(&mut self, c: &Control) -> bool {
        if c.args[0] > 0.0 && c.args[0].is_finite() {
            self.stop_at_ns = Some((c.args[0] * 1e9).round() as u64);
            false
        } else {
            true
        }
    }
}

/// Recorder flow control: wait when more than this many states are unacknowledged — half the
/// recorder's per-step buffer, and few enough that the policy-rate streams (one message per
/// `decimation` states) stay within half of theirs.
fn recorder_max_lag(decimation: u32) -> u64 {
    let per_step = Qos::STREAM.max_buffer as u64 / 2;
    let policy = Qos::POLICY.max_buffer as u64 / 2 * decimation.max(1) as u64;
    per_step.min(policy)
}

/// Writes checkpoints of the physics state off the real-time thread, so a restarted sim (after a
/// crash) continues the run where it was instead of starting the world over.
struct Checkpointer {
    full: std::sync::mpsc::SyncSender<(u64, Vec<f64>)>,
    free: std::sync::mpsc::Receiver<Vec<f64>>,
}

impl Checkpointer {
    fn new(path: std::path::PathBuf) -> Self {
        let (full_tx, full_rx) = std::sync::mpsc::sync_channel::<(u64, Vec<f64>)>(2);
        let (free_tx, free_rx) = std::sync::mpsc::sync_channel::<Vec<f64>>(2);
        for _ in 0..2 {
            let _ = free_tx.send(Vec::with_capacity(512));
        }
        std::thread::spawn(move || {
            for (_, buf) in full_rx.iter() {
                let bytes: Vec<u8> = buf.iter().flat_map(|v| v.to_le_bytes()).collect();
                let tmp = path.with_extension("tmp");
                if std::fs::write(&tmp, &bytes).is_ok() {
                    let _ = std::fs::rename(&tmp, &path);
                }
                if free_tx.send(buf).is_err() {
                    break;
                }
            }
        });
        Self { full: full_tx, free: free_rx }
    }

    /// Hands the current state to the writer thread when a buffer is free (never blocks).
    #[inline]
    fn offer(&self, core: &SimCore, n: u64, steps: u64) {
        if let Ok(mut buf) = self.free.try_recv() {
            core.checkpoint(n, steps, &mut buf);
            let _ = self.full.try_send((n, buf));
        }
    }
}

fn read_checkpoint(path: &std::path::Path) -> Option<Vec<f64>> {
    let bytes = std::fs::read(path).ok()?;
    Some(bytes.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes"))).collect())
}

/// Runs the sim process to completion.
pub fn run(args: &ServiceArgs) -> anyhow::Result<SimReport> {
    let p = Pipeline::load(&args.pipeline)?;
    let mut core = SimCore::from_pipeline(&p)?;
    let ckpt_path = args.run_dir.join("sim.checkpoint");
    let mut start_n = (0, 0);
    if args.epoch > 1 {
        match read_checkpoint(&ckpt_path).and_then(|c| core.restore(&c)) {
            Some((n, steps)) => {
                start_n = (n, steps);
                eprintln!("sim: restarted (epoch {}); continuing from the checkpoint at step {n}, t = {:.3} s", args.epoch, core.time_s());
            }
            None => eprintln!("sim: restarted (epoch {}) without a usable checkpoint: starting from the initial state", args.epoch),
        }
    }
    // Cameras first: the render thread is spawned before this thread turns SCHED_FIFO (realtime),
    // and a missing EGL or mesh folder fails the start with its reason.
    let mut cams = Renderers::start(&p, &core, args)?;
    let node = ipc::node(&args.run_id, "sim")?;
    let run = &args.run_id;
    let mut ports = Ports {
        info: topics::ROBOT_INFO.publisher(&node, run, args.epoch)?,
        state: topics::ROBOT_STATE.publisher(&node, run, args.epoch)?,
        heartbeat: Heartbeat::new(&node, run, ServiceKind::Sim, args.epoch)?,
        cmd: topics::MOTOR_COMMAND.subscriber(&node, run, 64)?,
        control: topics::CONTROL.subscriber(&node, run, 16)?,
        ack: topics::RECORDER_ACK.subscriber(&node, run, 16)?,
        supervisor_ack: topics::TASK_ACK.subscriber(&node, run, 16)?,
        stop_at_ns: None,
        deferred: [None; 4],
        unknown_kinds: 0,
    };
    let info = core.robot_info();
    ports.info.send(&info)?;
    if let Some(s) = core.scene.as_mut() {
        // Object states on <run>/sim/objects at policy (and task) ticks.
        s.open_publisher(&node, run, args.epoch)?;
    }
    // Every body's pose at policy ticks (the recorder's /tf).
    core.body_poses = Some(crate::bodies::BodyPosePub::open(&node, run, args.epoch)?);
    ports.heartbeat.beat(ServiceState::Ready, 0);
    eprintln!("sim: {} joints, dt {} s, mode {}; waiting for GO", core.n_joints(), core.dt_s, p.mode.as_str());

    // Wait for GO from the supervisor (every consumer is subscribed and warm by then).
    let mut last_beat = monotonic_ns();
    // The run epoch (shared realtime schedule): from GO, or handed over to a restarted sim.
    let mut run_epoch = rt_common::schedule::epoch_from_env();
    'wait_go: loop {
        while let Some(c) = ports.control.recv()? {
            match c.kind() {
                Ok(ControlKind::Go) => {
                    run_epoch = rt_common::schedule::epoch_from_go_arg(c.args[0]).or(run_epoch);
                    break 'wait_go;
                }
                Ok(ControlKind::Stop) => return Ok(SimReport { stopped_early: true, ..Default::default() }),
                Ok(_) => {}
                Err(_) => ports.unknown_kinds += 1,
            }
        }
        if signals::stop_requested() {
            return Ok(SimReport { stopped_early: true, ..Default::default() });
        }
        if monotonic_ns() - last_beat > 500_000_000 {
            ports.info.refresh();
            ports.heartbeat.beat(ServiceState::Ready, 0);
            last_beat = monotonic_ns();
        }
        std::thread::sleep(std::time::Duration::from_micros(200));
    }
    ports.heartbeat.beat(ServiceState::Running, 0);
    let mut r = match p.mode {
        Mode::Lockstep => lockstep(&p, &mut core, &mut ports, cams.as_mut()),
        Mode::Realtime => {
            let epoch = run_epoch.filter(|_| p.schedule.shared());
            realtime(&p, &mut core, &mut ports, Start { n: start_n, epoch_ns: epoch }, Checkpointer::new(ckpt_path), cams.as_ref())
        }
    }?;
    (r.cameras, r.video) = cams.map(Renderers::finish).unwrap_or_default();
    r.scene = core.scene.as_ref().map(|s| s.report(&core.data));
    r.unknown_kinds = ports.unknown_kinds;
    Ok(r)
}

fn flags_for(p: &Pipeline, n: u64, lockstep: bool) -> u32 {
    let mut f = 0;
    if n % p.tracker.decimation as u64 == 0 {
        f |= state_flags::POLICY_TICK;
    }
    if n % p.pd.decimation as u64 == 0 {
        f |= state_flags::PD_TICK;
    }
    if lockstep {
        f |= state_flags::LOCKSTEP;
    }
    if let Some(every) = task_tick_steps(p) {
        if n % every == 0 {
            f |= state_flags::TASK_TICK;
        }
    }
    f
}

/// Physics steps between task-layer checks (`task.monitor_rate_hz`, which the supervisor's resolve
/// sets to the top layer's effective rate; 1 Hz if absent), or None without `[task]`.
fn task_tick_steps(p: &Pipeline) -> Option<u64> {
    let t = p.task.as_ref()?;
    let rate_hz = t.monitor_rate_hz.unwrap_or(1.0);
    Some(((1.0 / (rate_hz * p.sim().timestep_s)).round() as u64).max(1))
}

struct Track {
    r: SimReport,
    fall_z: f64,
}

impl Track {
    #[inline]
    fn after_step(&mut self, core: &SimCore, now: u64) {
        let b = core.base_pos();
        if self.r.first_step_wall_ns == 0 {
            self.r.first_step_wall_ns = now;
            self.r.base_start = b;
        }
        self.r.steps += 1;
        self.r.last_step_wall_ns = now;
        self.r.base_end = b;
        if b[2] < self.r.min_base_z {
            self.r.min_base_z = b[2];
        }
        if b[2] < self.fall_z && !self.r.fell {
            self.r.fell = true;
            self.r.fell_at_s = Some(core.time_s());
        }
    }
}

fn new_track(p: &Pipeline, core: &SimCore) -> Track {
    Track {
        r: SimReport { pipeline: p.name.clone(), mode: p.mode.as_str().into(), min_base_z: core.base_pos()[2], ..Default::default() },
        fall_z: p.sim().fall_z_m,
    }
}

/// Handles control messages; returns true on STOP.
fn handle_control(core: &mut SimCore, ports: &mut Ports, t: &mut Track, n: &mut u64, reset_flag: &mut u32) -> anyhow::Result<bool> {
    loop {
        let c = match ports.deferred.iter_mut().find_map(|d| d.take()) {
            Some(c) => c,
            None => match ports.control.recv()? {
                Some(c) => c,
                None => break,
            },
        };
        if !c.is_for(ServiceKind::Sim) {
            continue;
        }
        match c.kind() {
            // A timed STOP (`stop_now` false) only arms the stop time.
            Ok(ControlKind::Stop) if ports.stop_now(&c) => return Ok(true),
            Ok(ControlKind::Hoist) => {
                core.set_hoist(c.args[0] > 0.5);
            }
            Ok(ControlKind::Reset) => {
                core.reset();
                *n = 0;
                *reset_flag = state_flags::RESET;
                t.r.resets += 1;
            }
            Ok(_) => {}
            Err(_) => ports.unknown_kinds += 1,
        }
    }
    Ok(signals::stop_requested())
}

/// One physics step; adds its wall time to `phys_ns` and returns the clock after it.
#[inline]
fn timed_step(core: &mut SimCore, phys_ns: &mut u64) -> u64 {
    let p0 = monotonic_ns();
    core.step();
    let now = monotonic_ns();
    *phys_ns += now - p0;
    now
}

/// The PD's side of a lockstep step: the torque taken for it, the newest PD epoch, pipeline latency.
struct PdInput {
    tau: [f64; shared_types::MAX_JOINTS],
    /// During a PD swap two instances publish: commands of older epochs are ignored.
    epoch: u32,
    meter: LatencyMeter,
    handoff: crate::handoff::HandoffMeter,
    /// The state being waited for: (its publication, a policy tick).
    state: (u64, bool),
}

/// The gates' peers over iceoryx2 (see [`crate::gates`] for what each gate does with them).
struct LockstepPeers<'a> {
    ports: &'a mut Ports,
    pd: &'a mut PdInput,
}

impl Peers for LockstepPeers<'_> {
    fn acked_through(&mut self, gate: Gate) -> anyhow::Result<Option<u64>> {
        Ok(match gate {
            Gate::Recorder => drain_acks(&self.ports.ack)?,
            Gate::Supervisor => drain_acks(&self.ports.supervisor_ack)?,
            Gate::Pd => None,
        })
    }

    fn present(&self, gate: Gate) -> bool {
        match gate {
            Gate::Recorder => self.ports.ack.publishers() > 0,
            Gate::Supervisor => self.ports.supervisor_ack.publishers() > 0,
            Gate::Pd => true,
        }
    }

    fn take_command(&mut self, n: u64) -> anyhow::Result<bool> {
        let mut got = false;
        while let Some(c) = self.ports.cmd.recv()? {
            if c.header.epoch < self.pd.epoch {
                continue;
            }
            self.pd.epoch = c.header.epoch;
            if c.header.source_seq == n {
                self.pd.tau[..c.n_joints as usize].copy_from_slice(&c.tau_nm[..c.n_joints as usize]);
                got = true;
                let now = monotonic_ns();
                self.pd.meter.applied(&c, now, n);
                self.pd.handoff.record(self.pd.state.0, c.header.wall_time_ns, now, self.pd.state.1);
            }
        }
        Ok(got)
    }

    fn signal(&self) -> bool {
        signals::stop_requested()
    }

    fn stop_now(&mut self) -> anyhow::Result<bool> {
        check_control_while_waiting(self.ports)
    }
}

/// Polls the gates of step `n` until it may be taken (false) or the run stops (true); snoozes while a gate
/// holds (a fresh backoff for each gate, as each wait starts from spinning).
fn wait_gates(gates: &mut LockstepGates, peers: &mut LockstepPeers, n: u64) -> anyhow::Result<bool> {
    let mut held = None;
    let mut b = Backoff::new();
    loop {
        match gates.poll(peers, monotonic_ns())? {
            Verdict::Step => return Ok(false),
            Verdict::Stop => return Ok(true),
            Verdict::Stalled(_) => {
                eprintln!("sim: lockstep step {n}: no PD command for 5 s (is the PD running?); still waiting");
                b.snooze();
            }
            Verdict::Wait(g) => {
                if held != Some(g) {
                    held = Some(g);
                    b = Backoff::new();
                }
                b.snooze();
            }
        }
    }
}

fn lockstep(p: &Pipeline, core: &mut SimCore, ports: &mut Ports, mut cams: Option<&mut Renderers>) -> anyhow::Result<SimReport> {
    let total = (p.duration_s / core.dt_s).round() as u64;
    let mut t = new_track(p, core);
    // The physics alone on a CPU: the PD's and trackers' waits never take it (schedule.lockstep_pin).
    t.r.sched = match p.pin_for_lockstep(rt_pipeline::LockstepRole::Sim) {
        Some(cpu) => format!("other, cpu {cpu}"),
        None => "other".into(),
    };
    let mut st = RobotState::zeroed();
    let mut n: u64 = 0;
    let mut seq: u64 = 0;
    // With cameras, the recorder's frame backlog must also stay within the frame buffer.
    let max_lag = recorder_max_lag(p.tracker.decimation).min(cams.as_ref().map_or(u64::MAX, |c| c.max_recorder_lag_states));
    let mut gates = LockstepGates::new(max_lag);
    let mut pd = PdInput {
        tau: [0.0; shared_types::MAX_JOINTS],
        epoch: 0,
        meter: LatencyMeter::new(),
        handoff: crate::handoff::HandoffMeter::new(),
        state: (0, false),
    };
    let mut reset_flag = 0u32;
    let mut phys_ns = 0u64;
    let mut stopped = false;
    while t.r.steps < total {
        if ports.stop_at_ns.is_some_and(|at| (core.time_s() * 1e9).round() as u64 >= at) {
            stopped = true;
            break;
        }
        // Control is checked every 64 steps (cheap) so STOP/RESET take effect promptly.
        if seq % 64 == 0 {
            // A restarted or swapped-in service subscribes late: re-reading the subscriber list
            // delivers the latched robot description to it (iceoryx2 #923).
            ports.info.refresh();
            if handle_control(core, ports, &mut t, &mut n, &mut reset_flag)? {
                stopped = true;
                break;
            }
        }
        let flags = flags_for(p, n, true) | std::mem::take(&mut reset_flag);
        core.fill_state(&mut st, seq, flags);
        st.header.wall_time_ns = monotonic_ns();
        ports.state.send(&st)?;
        pd.state = (st.header.wall_time_ns, flags & state_flags::POLICY_TICK != 0);
        core.publish_objects(&st)?;
        let state_seq = seq;
        seq += 1;
        if let Some(c) = cams.as_deref_mut() {
            // Frames at k / rate_hz of sim time, of exactly this state.
            c.lockstep_state(core, state_seq);
        }
        // Recorder backlog, the supervisor's decisions, the PD's command: see crate::gates.
        gates.arm(state_seq, Needs::for_state(flags));
        if wait_gates(&mut gates, &mut LockstepPeers { ports, pd: &mut pd }, n)? {
            stopped = true;
            break;
        }
        if flags & state_flags::PD_TICK != 0 {
            core.apply_torques(&pd.tau);
        }
        let now = timed_step(core, &mut phys_ns);
        n += 1;
        t.after_step(core, now);
    }
    if let Some(c) = cams {
        // Every requested frame is published before END (the recorder drains them).
        c.drain();
    }
    // Final state, flagged END: everybody drains and stops.
    core.fill_state(&mut st, seq, flags_for(p, n, true) | state_flags::END);
    st.header.wall_time_ns = monotonic_ns();
    ports.state.send(&st)?;
    t.r.sim_time_s = core.time_s();
    t.r.nonfinite_torques = core.nonfinite_torques;
    t.r.wait_pd_s = gates.waited_ns(Gate::Pd) as f64 * 1e-9;
    t.r.pipeline_latency = pd.meter.report();
    t.r.lockstep_handoff = Some(pd.handoff.report());
    t.r.wait_recorder_s = gates.waited_ns(Gate::Recorder) as f64 * 1e-9;
    t.r.wait_task_s = gates.waited_ns(Gate::Supervisor) as f64 * 1e-9;
    t.r.physics_s = phys_ns as f64 * 1e-9;
    rt_common::time::sched_other();
    t.r.stopped_early = stopped;
    t.r.hoist = core.hoist_events.iter().map(|&(at_s, engaged)| HoistChange { at_s, engaged }).collect();
    ports.heartbeat.beat(ServiceState::Stopping, t.r.steps);
    Ok(t.r)
}

/// Reads one control message while a gate holds: true on a STOP that ends the run now (a STOP stamped with a
/// sim time is remembered instead); other messages are deferred to the next step's control check.
fn check_control_while_waiting(ports: &mut Ports) -> anyhow::Result<bool> {
    if ports.control.publishers() == 0 {
        return Ok(false);
    }
    if let Some(c) = ports.control.recv()? {
        if c.kind() == Ok(ControlKind::Stop) && c.is_for(ServiceKind::Sim) {
            if ports.stop_now(&c) {
                return Ok(true);
            }
        } else if let Some(slot) = ports.deferred.iter_mut().find(|d| d.is_none()) {
            *slot = Some(c);
        }
    }
    Ok(false)
}

/// Where a realtime run starts: (physics step, steps taken) from a checkpoint, and the run epoch of the shared
/// schedule (None: the independent schedule, stepping from now).
struct Start {
    n: (u64, u64),
    epoch_ns: Option<u64>,
}

/// The realtime step grid: with a run epoch, step k is due at `epoch + k·dt` (a restarted sim joins the grid
/// at its next point); without, the first step is one period from now. Sleeps until the epoch when it lies ahead.
fn step_clock(epoch_ns: Option<u64>, dt_ns: u64) -> Periodic {
    let now = monotonic_ns();
    match epoch_ns {
        Some(e) if e > now => {
            rt_common::time::sleep_until_ns(e);
            Periodic::new(dt_ns, e + dt_ns)
        }
        Some(e) => Periodic::new(dt_ns, rt_common::schedule::next_on_grid(e, dt_ns, 0, now)),
        None => Periodic::new(dt_ns, now + dt_ns),
    }
}

fn realtime(
    p: &Pipeline,
    core: &mut SimCore,
    ports: &mut Ports,
    start: Start,
    ckpt: Checkpointer,
    cams: Option<&Renderers>,
) -> anyhow::Result<SimReport> {
    let sched = if p.sim().sched_fifo {
        match rt_common::time::try_sched_fifo(p.sim().priority) {
            rt_common::time::SchedOutcome::Fifo(pr) => format!("fifo:{pr}"),
            rt_common::time::SchedOutcome::Other(e) => format!("other ({e})"),
        }
    } else {
        "other".into()
    };
    if let Some(cpu) = p.sim().cpu {
        rt_common::time::pin_to_cpu(cpu);
    }
    rt_common::time::set_timer_slack_ns(1);
    let total = (p.duration_s / core.dt_s).round() as u64;
    let dt_ns = (core.dt_s * 1e9).round() as u64;
    let mut t = new_track(p, core);
    let mut st = RobotState::zeroed();
    let mut n: u64 = start.n.0;
    let mut seq: u64 = 0;
    t.r.steps = start.n.1;
    t.r.sched = sched;
    let mut tau = [0.0f64; shared_types::MAX_JOINTS];
    let mut reset_flag = 0u32;
    let mut phys_ns = 0u64;
    let mut stopped = false;
    let mut last_beat = monotonic_ns();
    // Publish the initial state (at the epoch on the shared schedule), then step on absolute deadlines.
    let mut clock = step_clock(start.epoch_ns, dt_ns);
    core.fill_state(&mut st, seq, flags_for(p, n, false));
    st.header.wall_time_ns = monotonic_ns();
    ports.state.send(&st)?;
    core.publish_objects(&st)?;
    if let Some(c) = cams {
        c.offer(core, seq);
    }
    seq += 1;
    let mut meter = LatencyMeter::new();
    let mut pd_epoch = 0u32;
    let mut last_cmd: Option<MotorCommand> = None;
    let mut last_cmd_ns = 0u64;
    let stale_ns = (p.sim().stale_command_ms * 1e6) as u64;
    while t.r.steps < total {
        clock.wait();
        if handle_control(core, ports, &mut t, &mut n, &mut reset_flag)?
            || ports.stop_at_ns.is_some_and(|at| (core.time_s() * 1e9).round() as u64 >= at)
        {
            stopped = true;
            break;
        }
        // The newest command holds until a newer one arrives.
        let mut fresh = None;
        while let Some(c) = ports.cmd.recv()? {
            // During a PD swap two instances publish: follow the newest.
            if c.header.epoch < pd_epoch {
                continue;
            }
            pd_epoch = c.header.epoch;
            let k = c.n_joints as usize;
            tau[..k].copy_from_slice(&c.tau_nm[..k]);
            fresh = Some(c);
        }
        let now = monotonic_ns();
        match fresh {
            Some(c) => {
                last_cmd = Some(c);
                last_cmd_ns = now;
            }
            None => {
                t.r.steps_without_new_command += 1;
                if let Some(c) = last_cmd.as_ref() {
                    if now - last_cmd_ns > stale_ns {
                        core.hold_command(c, &mut tau);
                        t.r.steps_motor_hold += 1;
                    }
                }
            }
        }
        core.apply_torques(&tau);
        if let Some(c) = fresh {
            // The newest state published is seq − 1: this step is the first after it.
            meter.applied(&c, monotonic_ns(), seq.wrapping_sub(1));
        }
        let now = timed_step(core, &mut phys_ns);
        n += 1;
        t.after_step(core, now);
        let flags = flags_for(p, n, false) | std::mem::take(&mut reset_flag);
        core.fill_state(&mut st, seq, flags);
        st.header.wall_time_ns = monotonic_ns();
        ports.state.send(&st)?;
        core.publish_objects(&st)?;
        if let Some(c) = cams {
            // Wait-free hand-over to the render thread (a seqlock write of qpos).
            c.offer(core, seq);
        }
        seq += 1;
        if n % 20 == 0 {
            ckpt.offer(core, n, t.r.steps);
        }
        if seq % 8 == 0 {
            // Late subscribers (restarts, swaps) get the latched robot description (iceoryx2 #923).
            ports.info.refresh();
        }
        if now - last_beat > 500_000_000 {
            ports.heartbeat.beat(ServiceState::Running, t.r.steps);
            last_beat = now;
        }
    }
    core.fill_state(&mut st, seq, flags_for(p, n, false) | state_flags::END);
    st.header.wall_time_ns = monotonic_ns();
    ports.state.send(&st)?;
    t.r.sim_time_s = core.time_s();
    t.r.step_deadline_misses = clock.misses;
    t.r.pipeline_latency = meter.report();
    t.r.nonfinite_torques = core.nonfinite_torques;
    t.r.physics_s = phys_ns as f64 * 1e-9;
    t.r.stopped_early = stopped;
    t.r.hoist = core.hoist_events.iter().map(|&(at_s, engaged)| HoistChange { at_s, engaged }).collect();
    ports.heartbeat.beat(ServiceState::Stopping, t.r.steps);
    Ok(t.r)
}
