//! The `rt-recorder` process: subscribes to everything, writes the MCAP, acks lockstep progress,
//! heartbeats, and leaves a report.
//!
//! One thread. Each pass: control, robot info, **states, then commands** (the order the ack relies
//! on, see [`crate::flow`]), then the low-rate topics; publish the ack when it advanced (at least
//! every 64 states while busy, and at once when caught up); flush every `recorder.flush_ms`; a 2 Hz
//! heartbeat; sleep 200 µs when nothing came (2 ms once idle for 200 ms).

use crate::record::Recorder;
use crate::writer::{level, McapFile, RunMetadata};
use rt_common::ipc::{self, Heartbeat, Pub, Sub};
use rt_common::topics;
use rt_common::ServiceArgs;
use rt_pipeline::Pipeline;
use shared_types::{
    Control, ControlKind, Header, JointTargets, LogLine, MotionGoal, MotorCommand, PdStatus, RecorderAck, RobotInfo, RobotState,
    ServiceKind, ServiceState,
};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Publish the ack at least every this many states while busy.
pub const ACK_EVERY: u64 = 64;
/// States taken in one pass at most (then commands are drained and the ack goes out).
pub const STATES_PER_PASS: usize = 256;
/// After the END state, keep draining this long (the PD's last command, the supervisor's last lines).
pub const END_LINGER: Duration = Duration::from_millis(150);
/// Without data this long, the idle sleep grows from 200 µs to 2 ms.
pub const IDLE_AFTER: Duration = Duration::from_millis(200);
/// Waiting for the robot description when a state comes first, at most.
pub const INFO_WAIT: Duration = Duration::from_secs(2);

/// The recorder's command line: the common service arguments plus `--out FILE.mcap`.
#[derive(Debug, Clone)]
pub struct RecorderArgs {
    /// Common arguments.
    pub service: ServiceArgs,
    /// Output file.
    pub out: PathBuf,
}

impl RecorderArgs {
    /// Parses the process arguments.
    pub fn from_env() -> Result<Self, String> {
        let args: Vec<String> = std::env::args().skip(1).collect();
        Self::parse(&args)
    }

    /// Parses an argument list: `--out FILE` is taken out, the rest goes to [`ServiceArgs::parse`].
    /// Without `--out`, the file is `<run-dir>/recording.mcap`.
    pub fn parse(args: &[String]) -> Result<Self, String> {
        let mut rest = Vec::new();
        let mut out = None;
        let mut it = args.iter();
        while let Some(a) = it.next() {
            if a == "--out" {
                out = Some(PathBuf::from(it.next().ok_or("--out needs a value")?));
            } else if let Some(v) = a.strip_prefix("--out=") {
                out = Some(PathBuf::from(v));
            } else {
                rest.push(a.clone());
            }
        }
        let service = ServiceArgs::parse(&rest).map_err(|e| format!("{e} (rt-recorder also takes --out FILE.mcap)"))?;
        let out = out.unwrap_or_else(|| service.run_dir.join("recording.mcap"));
        Ok(Self { service, out })
    }
}

/// Why the recording ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The END state was seen and drained.
    End,
    /// Control STOP.
    Control,
    /// SIGTERM/SIGINT.
    Signal,
}

/// The report left in the run folder.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Report {
    /// "recorder".
    pub service: &'static str,
    /// Instance epoch.
    pub epoch: u32,
    /// The file and its counts.
    #[serde(flatten)]
    pub writer: crate::writer::WriterStats,
    /// What was taken.
    pub taken: crate::record::Counts,
    /// Why it ended.
    pub stop_reason: StopReason,
    /// The file was finished (summary written).
    pub finished: bool,
    /// Last ack published.
    pub last_ack: Option<u64>,
    /// Acks published.
    pub acks: u64,
    /// Receive errors (layout mismatch...).
    pub receive_errors: u64,
    /// Control messages of a kind this build does not know (ignored).
    pub unknown_kinds: u64,
    /// Seconds from the first state taken to the last.
    pub recording_s: f64,
    /// Messages written per second of `recording_s`.
    pub messages_per_s: f64,
    /// Decimations used.
    pub torques_every: u32,
    /// Base pose decimation.
    pub base_pose_every: u32,
    /// Joint states decimation (0 = policy ticks).
    pub joint_states_every: u32,
}

fn io_err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("{e}")
}

/// Everything the recorder subscribes to, with the QoS's largest buffers (lossless lockstep).
struct Inputs {
    states: Sub<RobotState>,
    commands: Sub<MotorCommand>,
    targets: Sub<JointTargets>,
    goals: Sub<MotionGoal>,
    hit_q_ref: Sub<MotionGoal>,
    pd_status: Sub<PdStatus>,
    logs: Sub<LogLine>,
    info: Sub<RobotInfo>,
    control: Sub<Control>,
    /// Camera frames (pipelines with [cameras]): validated, read straight from shared memory.
    frames: Vec<rt_common::frames::FrameSub>,
    /// Object states of the task scene (pipelines with [scene]).
    objects: Option<Sub<shared_types::ObjectStates>>,
    /// Every body's pose (MuJoCo pipelines with `recorder.scene_meshes`).
    bodies: Option<Sub<shared_types::BodyPoses>>,
}

impl Inputs {
    fn open(node: &ipc::RtNode, run: &str, pipeline: &Pipeline) -> anyhow::Result<Self> {
        let mut frames = Vec::new();
        if let Some(c) = pipeline.cameras.as_ref().filter(|c| c.enabled) {
            let limit = (c.width_px * c.height_px * 3) as usize;
            for id in 0..2u32 {
                frames.push(topics::CAMERA.subscriber(node, run, id, topics::CAMERA.qos().max_buffer, limit).map_err(io_err)?);
            }
        }
        let objects = match &pipeline.scene {
            Some(_) => Some(topics::SIM_OBJECTS.subscriber_max_buffer(node, run).map_err(io_err)?),
            None => None,
        };
        let bodies = match pipeline.sim.is_some() && pipeline.recorder.scene_meshes {
            true => Some(topics::BODY_POSES.subscriber_max_buffer(node, run).map_err(io_err)?),
            false => None,
        };
        Ok(Self {
            states: topics::ROBOT_STATE.subscriber_max_buffer(node, run).map_err(io_err)?,
            commands: topics::MOTOR_COMMAND.subscriber_max_buffer(node, run).map_err(io_err)?,
            targets: topics::JOINT_TARGETS.subscriber_max_buffer(node, run).map_err(io_err)?,
            goals: topics::MOTION_GOAL.subscriber_max_buffer(node, run).map_err(io_err)?,
            hit_q_ref: topics::HIT_Q_REF.subscriber_max_buffer(node, run).map_err(io_err)?,
            pd_status: topics::PD_STATUS.subscriber_max_buffer(node, run).map_err(io_err)?,
            logs: topics::SUPERVISOR_LOG.subscriber_max_buffer(node, run).map_err(io_err)?,
            info: topics::ROBOT_INFO.subscriber_max_buffer(node, run).map_err(io_err)?,
            control: topics::CONTROL.subscriber_max_buffer(node, run).map_err(io_err)?,
            frames,
            objects,
            bodies,
        })
    }
}

/// The file's metadata: the run's identity and settings.
fn run_metadata(args: &RecorderArgs, pipeline: &Pipeline) -> RunMetadata {
    let sa = &args.service;
    let mut meta = RunMetadata::gather(&sa.pipeline);
    meta.extra.insert("run_id".into(), sa.run_id.clone());
    meta.extra.insert("pipeline".into(), pipeline.name.clone());
    meta.extra.insert("mode".into(), pipeline.mode.as_str().into());
    meta.extra.insert("physics_dt_ns".into(), pipeline.physics_dt_ns().to_string());
    meta.extra.insert("recorder_epoch".into(), sa.epoch.to_string());
    meta.extra.insert("started_unix_ns".into(), crate::writer::realtime_ns().to_string());
    meta
}

/// Creates the MCAP file (another name when a live recorder holds the requested one) and the recorder on it.
fn open_recording(args: &RecorderArgs, pipeline: &Pipeline, inputs: &Inputs) -> anyhow::Result<Recorder> {
    let meta = run_metadata(args, pipeline);
    let file = McapFile::create_unclobbered(&args.out, args.service.epoch, &meta)?;
    let out = file.path().to_path_buf();
    let mut rec = Recorder::new(file, pipeline.recorder.clone());
    if let Some(c) = pipeline.cameras.as_ref().filter(|c| c.enabled) {
        rec.enable_cameras(c.record_rate_hz);
    }
    if inputs.objects.is_some() {
        rec.file.enable_objects();
    }
    if inputs.bodies.is_some() {
        enable_bodies(&mut rec, pipeline);
    }
    rec.own_log(level::INFO, &format!("recorder: writing {} (git {})", out.display(), meta.git_commit));
    if out != args.out {
        rec.own_log(
            level::WARNING,
            &format!("recorder: {} is held by another live recorder; writing {} instead", args.out.display(), out.display()),
        );
    }
    Ok(rec)
}

/// `/tf` and `/scene/meshes`: the bodies and their decimated meshes from the pipeline's model (a model
/// that does not load is reported in the recording and on stderr; the rest is recorded as usual).
fn enable_bodies(rec: &mut Recorder, pipeline: &Pipeline) {
    let t0 = Instant::now();
    match rt_sim::bodies::scene_geometry(pipeline, &pipeline.recorder.render_meshes_dir) {
        Ok(g) => {
            rec.file.enable_bodies(&g);
            let line = format!(
                "recorder: /tf for {} bodies, /scene/meshes with {} meshes ({} decimated) in {:.2} s",
                g.bodies.len() - 1,
                g.mesh_count(),
                g.decimated_meshes,
                t0.elapsed().as_secs_f64()
            );
            rec.own_log(level::INFO, &line);
        }
        Err(e) => rec.own_log(level::WARNING, &format!("recorder: no /tf or /scene/meshes: {e:#}")),
    }
}

/// Drains subscriber `$sub` into the recorder's handler `$on` (receive errors noted in `$pr`); evaluates to
/// the messages taken.
macro_rules! drain {
    ($pr:expr, $rec:expr, $sub:expr, $on:ident) => {{
        let mut got = 0usize;
        loop {
            match $sub.recv() {
                Ok(Some(v)) => {
                    $rec.$on(&v);
                    got += 1;
                }
                Ok(None) => break got,
                Err(e) => $pr.note_err($rec, e),
            }
        }
    }};
}

/// What one pass took.
struct Pass {
    /// Messages taken (states, commands, frames, low-rate topics).
    got: usize,
    /// States taken.
    n_states: usize,
    /// STOP (control) or a signal arrived.
    stop: Option<StopReason>,
}

/// The loop's counters and times.
#[derive(Default)]
struct Progress {
    acks: u64,
    last_ack: Option<u64>,
    recv_errors: u64,
    unknown_kinds: u64,
    first_state: Option<Instant>,
    last_state: Option<Instant>,
}

impl Progress {
    /// A receive error: counted; the first five are logged into the recording.
    fn note_err(&mut self, rec: &mut Recorder, e: ipc::IpcError) {
        self.recv_errors += 1;
        if self.recv_errors <= 5 {
            rec.own_log(level::ERROR, &format!("recorder: {e}"));
        }
    }

    /// One pass over the inputs: control, robot info, **states, then commands** (the order the ack relies on,
    /// see [`crate::flow`]), frames, then the low-rate topics. On a stop, every state that is there is taken.
    fn pass(&mut self, inputs: &mut Inputs, rec: &mut Recorder) -> Pass {
        let mut stop = rt_common::signals::stop_requested().then_some(StopReason::Signal);
        loop {
            match inputs.control.recv() {
                Ok(Some(c)) => match c.kind() {
                    Ok(ControlKind::Stop) if c.is_for(ServiceKind::Recorder) => stop = Some(StopReason::Control),
                    Ok(_) => {}
                    Err(_) => self.unknown_kinds += 1,
                },
                Ok(None) => break,
                Err(e) => self.note_err(rec, e),
            }
        }
        drain!(self, rec, &inputs.info, on_robot_info);
        let budget = if stop.is_some() { usize::MAX } else { STATES_PER_PASS };
        let mut n_states = 0usize;
        while n_states < budget {
            match inputs.states.recv() {
                Ok(Some(s)) => {
                    if !rec.has_names() {
                        wait_for_info(&inputs.info, rec);
                    }
                    self.first_state.get_or_insert_with(Instant::now);
                    rec.on_state(&s);
                    n_states += 1;
                }
                Ok(None) => break,
                Err(e) => self.note_err(rec, e),
            }
        }
        if n_states > 0 {
            self.last_state = Some(Instant::now());
        }
        let mut got = n_states + drain!(self, rec, &inputs.commands, on_command);
        // Frames drained in every pass: in lockstep the sim keeps the unacked states below what
        // the frame buffer holds, so no frame is ever overwritten before it is taken.
        for fs in inputs.frames.iter_mut() {
            loop {
                match fs.recv_with(|h, d| rec.on_frame(h, d)) {
                    Ok(Some(())) => got += 1,
                    Ok(None) => break,
                    Err(e) => {
                        self.note_err(rec, e);
                        break;
                    }
                }
            }
        }
        rec.flow.commands_drained();
        got += drain!(self, rec, &inputs.targets, on_targets);
        got += drain!(self, rec, &inputs.goals, on_motion_goal);
        got += drain!(self, rec, &inputs.hit_q_ref, on_hit_q_ref);
        if let Some(o) = &inputs.objects {
            got += drain!(self, rec, o, on_objects);
        }
        if let Some(b) = &inputs.bodies {
            got += drain!(self, rec, b, on_body_poses);
        }
        got += drain!(self, rec, &inputs.pd_status, on_pd_status);
        got += drain!(self, rec, &inputs.logs, on_log_line);
        Pass { got, n_states, stop }
    }

    /// Ack: every [`ACK_EVERY`] states while the queue still holds more, at once when caught up.
    fn ack(&mut self, rec: &mut Recorder, ack_pub: &mut Pub<RecorderAck>, caught_up: bool) {
        let Some(a) = rec.flow.take(if caught_up { 0 } else { ACK_EVERY }) else { return };
        let sim_ns = rec.sim_ns;
        let sent = ack_pub.send_with(|m| {
            m.header = Header::new(0, sim_ns, 0, 0);
            m.header.source_seq = a;
            m.taken_through_seq = a;
        });
        if sent.is_ok() {
            self.acks += 1;
            self.last_ack = Some(a);
        }
    }
}

/// Runs the recorder until END, STOP or a signal. Returns the report (also written to the run folder).
pub fn run(args: &RecorderArgs) -> anyhow::Result<Report> {
    let sa = &args.service;
    let pipeline = Pipeline::load(&sa.pipeline).map_err(io_err)?;
    let run = sa.run_id.as_str();
    let node = ipc::node(run, "recorder").map_err(io_err)?;
    let mut inputs = Inputs::open(&node, run, &pipeline)?;
    let mut ack_pub = topics::RECORDER_ACK.publisher(&node, run, sa.epoch).map_err(io_err)?;
    let mut heartbeat = Heartbeat::new(&node, run, ServiceKind::Recorder, sa.epoch).map_err(io_err)?;
    let mut rec = open_recording(args, &pipeline, &inputs)?;
    let mut state = ServiceState::Ready;
    heartbeat.beat(state, 0);

    let flush_every = Duration::from_millis(rec.config().flush_ms.max(1));
    let busy_sleep = match pipeline.mode {
        rt_common::config::Mode::Lockstep => Duration::from_micros(200),
        rt_common::config::Mode::Realtime => Duration::from_millis(1),
    };
    let mut last_flush = Instant::now();
    let mut last_hb = Instant::now();
    let mut end_at: Option<Instant> = None;
    let mut last_data = Instant::now();
    let mut pr = Progress::default();
    let reason = loop {
        let pass = pr.pass(&mut inputs, &mut rec);
        pr.ack(&mut rec, &mut ack_pub, pass.n_states < STATES_PER_PASS);
        if state == ServiceState::Ready && pr.first_state.is_some() {
            state = ServiceState::Running;
            heartbeat.beat_at(state, rec.file.messages(), rec.sim_ns);
            last_hb = Instant::now();
        }
        let now = Instant::now();
        if now.duration_since(last_flush) >= flush_every {
            rec.file.flush()?;
            last_flush = Instant::now();
        }
        if now.duration_since(last_hb) >= Duration::from_millis(500) {
            heartbeat.beat_at(state, rec.file.messages(), rec.sim_ns);
            last_hb = now;
        }
        if rec.end_seen && end_at.is_none() {
            end_at = Some(now);
        }
        if let Some(r) = pass.stop {
            break r;
        }
        if end_at.is_some_and(|t| pass.got == 0 && now.duration_since(t) >= END_LINGER) {
            break StopReason::End;
        }
        if pass.got == 0 {
            // 200 µs while data flows in lockstep (1 ms in realtime: nobody waits for the recorder there); when
            // nothing came for a while (before GO, paused), 2 ms, so an idle recorder costs little CPU on a 2-core
            // machine. Either is far below what fills half of the buffer the sim waits on.
            std::thread::sleep(if last_data.elapsed() < IDLE_AFTER { busy_sleep } else { Duration::from_millis(2) });
        } else {
            last_data = Instant::now();
        }
    };
    rec.counts.frames_rejected = inputs.frames.iter().map(|f| f.stats().rejected_total()).sum();
    heartbeat.beat_at(ServiceState::Stopping, rec.file.messages(), rec.sim_ns);
    Ok(finish(rec, reason, &pr, sa))
}

/// Logs the stop, finishes the file and writes the report into the run folder.
fn finish(mut rec: Recorder, reason: StopReason, pr: &Progress, sa: &ServiceArgs) -> Report {
    let recording_s = match (pr.first_state, pr.last_state) {
        (Some(a), Some(b)) => b.duration_since(a).as_secs_f64(),
        _ => 0.0,
    };
    let stop_line = format!(
        "recorder: stopping ({:?}): {} states, {} commands taken, {} messages written, {} state gaps",
        reason,
        rec.counts.states,
        rec.counts.commands,
        rec.file.messages(),
        rec.counts.state_gaps
    );
    rec.own_log(level::INFO, &stop_line);
    let finished = rec.file.finish().map(|_| true).unwrap_or_else(|e| {
        eprintln!("recorder: {e}");
        false
    });
    let writer = rec.file.stats();
    let cfg = rec.config().clone();
    let report = Report {
        service: "recorder",
        epoch: sa.epoch,
        messages_per_s: if recording_s > 0.0 { writer.messages as f64 / recording_s } else { 0.0 },
        writer,
        taken: rec.counts.clone(),
        stop_reason: reason,
        finished,
        last_ack: pr.last_ack,
        acks: pr.acks,
        receive_errors: pr.recv_errors,
        unknown_kinds: pr.unknown_kinds,
        recording_s,
        torques_every: cfg.torques_every,
        base_pose_every: cfg.base_pose_every,
        joint_states_every: cfg.joint_states_every,
    };
    if let Err(e) = rt_common::report::write_report(&sa.run_dir, "recorder", sa.epoch, &report) {
        eprintln!("recorder: cannot write the report into {}: {e}", sa.run_dir.display());
    }
    report
}

/// A state came before the robot description: the description was published before it (or is
/// latched), so it is normally there already; wait a little, then fall back to generic names.
fn wait_for_info(info: &Sub<RobotInfo>, rec: &mut Recorder) {
    match ipc::wait_latched(info, INFO_WAIT, ipc::ROBOT_INFO_HINT) {
        Ok(i) => rec.on_robot_info(&i),
        Err(_) => rec.fallback_names(),
    }
}
