//! The `rt-recorder` process: subscribes to everything, writes the MCAP, acks lockstep progress,
//! heartbeats, and leaves a report.
//!
//! One thread. Each pass: control, robot info, **states, then commands** (the order the ack relies
//! on, see [`crate::flow`]), then the low-rate topics; publish the ack when it advanced (at least
//! every 64 states while busy, and at once when caught up); flush every `recorder.flush_ms`; a 2 Hz
//! heartbeat; sleep 200 µs when nothing came (2 ms once idle for 200 ms).

use crate::record::Recorder;
use crate::writer::{level, McapFile, RunMetadata};
use rt_common::config::Pipeline;
use rt_common::ipc::{self, Pub, Qos, Sub};
use rt_common::ServiceArgs;
use shared_types::{
    control_kind, names, service_kind, service_state, Control, Header, JointTargets, LogLine, MotionGoal, MotorCommand, PdStatus, RecorderAck,
    RobotInfo, RobotState, ServiceStatus,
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

/// Runs the recorder until END, STOP or a signal. Returns the report (also written to the run folder).
pub fn run(args: &RecorderArgs) -> anyhow::Result<Report> {
    let sa = &args.service;
    let pipeline = Pipeline::load(&sa.pipeline).map_err(io_err)?;
    let run = sa.run_id.as_str();
    let node = ipc::node(run, "recorder").map_err(io_err)?;

    // Subscribers with the QoS's largest buffer (lossless lockstep).
    let states = Sub::<RobotState>::new(&node, &names::robot_state(run), Qos::STREAM, Qos::STREAM.max_buffer).map_err(io_err)?;
    let commands = Sub::<MotorCommand>::new(&node, &names::motor_command(run), Qos::STREAM, Qos::STREAM.max_buffer).map_err(io_err)?;
    let targets = Sub::<JointTargets>::new(&node, &names::joint_targets(run), Qos::POLICY, Qos::POLICY.max_buffer).map_err(io_err)?;
    let goals = Sub::<MotionGoal>::new(&node, &names::motion_goal(run), Qos::POLICY, Qos::POLICY.max_buffer).map_err(io_err)?;
    let hit_q_ref = Sub::<MotionGoal>::new(&node, &names::hit_q_ref(run), Qos::POLICY, Qos::POLICY.max_buffer).map_err(io_err)?;
    let pd_status = Sub::<PdStatus>::new(&node, &names::pd_status(run), Qos::STATUS, Qos::STATUS.max_buffer).map_err(io_err)?;
    let logs = Sub::<LogLine>::new(&node, &names::supervisor_log(run), Qos::STATUS, Qos::STATUS.max_buffer).map_err(io_err)?;
    let info = Sub::<RobotInfo>::new(&node, &names::robot_info(run), Qos::LATCHED, Qos::LATCHED.max_buffer).map_err(io_err)?;
    let control = Sub::<Control>::new(&node, &names::control(run), Qos::STATUS, Qos::STATUS.max_buffer).map_err(io_err)?;
    // Camera frames (pipelines with [cameras]): validated, read straight from shared memory.
    let cams = pipeline.cameras.clone().filter(|c| c.enabled);
    let mut frame_subs = Vec::new();
    if let Some(c) = &cams {
        let limit = (c.width_px * c.height_px * 3) as usize;
        for id in 0..2u32 {
            frame_subs.push(rt_common::frames::FrameSub::new(&node, &names::camera(run, id), Qos::FRAMES.max_buffer, limit).map_err(io_err)?);
        }
    }
    // Object states of the task scene (pipelines with [scene]).
    let objects = match &pipeline.scene {
        Some(_) => Some(Sub::<shared_types::ObjectStates>::new(&node, &names::sim_objects(run), Qos::POLICY, Qos::POLICY.max_buffer).map_err(io_err)?),
        None => None,
    };
    let mut ack_pub = Pub::<RecorderAck>::new(&node, &names::recorder_ack(run), Qos::STATUS, sa.epoch).map_err(io_err)?;
    let mut status_pub = Pub::<ServiceStatus>::new(&node, &names::service_status(run), Qos::STATUS, sa.epoch).map_err(io_err)?;

    let mut meta = RunMetadata::gather(&sa.pipeline);
    meta.extra.insert("run_id".into(), run.to_string());
    meta.extra.insert("pipeline".into(), pipeline.name.clone());
    meta.extra.insert("mode".into(), pipeline.mode.as_str().into());
    meta.extra.insert("physics_dt_ns".into(), pipeline.physics_dt_ns().to_string());
    meta.extra.insert("recorder_epoch".into(), sa.epoch.to_string());
    meta.extra.insert("started_unix_ns".into(), crate::writer::realtime_ns().to_string());
    let file = McapFile::create_unclobbered(&args.out, sa.epoch, &meta)?;
    let out = file.path().to_path_buf();
    let mut rec = Recorder::new(file, pipeline.recorder.clone());
    if let Some(c) = &cams {
        rec.enable_cameras(c.record_rate_hz);
    }
    if objects.is_some() {
        rec.file.enable_objects();
    }
    rec.own_log(level::INFO, &format!("recorder: writing {} (git {})", out.display(), meta.git_commit));
    if out != args.out {
        rec.own_log(level::WARNING, &format!("recorder: {} is held by another live recorder; writing {} instead", args.out.display(), out.display()));
    }

    let pid = std::process::id();
    let mut state = service_state::READY;
    let mut send_status = |st: u32, sim_ns: u64, counter: u64| {
        let _ = status_pub.send_with(|s| {
            s.header = Header::new(0, sim_ns, 0, 0);
            s.kind = service_kind::RECORDER;
            s.state = st;
            s.pid = pid;
            s.counter = counter;
        });
    };
    send_status(state, 0, 0);

    let flush_every = Duration::from_millis(rec.config().flush_ms.max(1));
    let mut last_flush = Instant::now();
    let mut last_hb = Instant::now();
    let mut end_at: Option<Instant> = None;
    let mut first_state: Option<Instant> = None;
    let mut last_state: Option<Instant> = None;
    let mut last_data = Instant::now();
    let busy_sleep = match pipeline.mode {
        rt_common::config::Mode::Lockstep => Duration::from_micros(200),
        rt_common::config::Mode::Realtime => Duration::from_millis(1),
    };
    let mut acks = 0u64;
    let mut last_ack = None;
    let mut recv_errors = 0u64;
    let mut note_err = |rec: &mut Recorder, e: ipc::IpcError| {
        recv_errors += 1;
        if recv_errors <= 5 {
            rec.own_log(level::ERROR, &format!("recorder: {e}"));
        }
    };

    let reason = loop {
        let mut got = 0usize;
        let mut stop: Option<StopReason> = None;
        if rt_common::signals::stop_requested() {
            stop = Some(StopReason::Signal);
        }
        loop {
            match control.recv() {
                Ok(Some(c)) => {
                    if c.kind == control_kind::STOP && (c.target_kind == service_kind::RECORDER || c.target_kind == u32::MAX) {
                        stop = Some(StopReason::Control);
                    }
                }
                Ok(None) => break,
                Err(e) => note_err(&mut rec, e),
            }
        }
        loop {
            match info.recv() {
                Ok(Some(i)) => rec.on_robot_info(&i),
                Ok(None) => break,
                Err(e) => note_err(&mut rec, e),
            }
        }
        // States first, then commands (see crate::flow). On a stop, drain everything that is there.
        let budget = if stop.is_some() { usize::MAX } else { STATES_PER_PASS };
        let mut n_states = 0usize;
        while n_states < budget {
            match states.recv() {
                Ok(Some(s)) => {
                    if !rec.has_names() {
                        wait_for_info(&info, &mut rec);
                    }
                    first_state.get_or_insert_with(Instant::now);
                    rec.on_state(&s);
                    n_states += 1;
                }
                Ok(None) => break,
                Err(e) => note_err(&mut rec, e),
            }
        }
        got += n_states;
        if n_states > 0 {
            last_state = Some(Instant::now());
        }
        loop {
            match commands.recv() {
                Ok(Some(c)) => {
                    rec.on_command(&c);
                    got += 1;
                }
                Ok(None) => break,
                Err(e) => note_err(&mut rec, e),
            }
        }
        // Frames drained in every pass: in lockstep the sim keeps the unacked states below what
        // the frame buffer holds, so no frame is ever overwritten before it is taken.
        for fs in frame_subs.iter_mut() {
            loop {
                match fs.recv_with(|h, d| rec.on_frame(h, d)) {
                    Ok(Some(())) => got += 1,
                    Ok(None) => break,
                    Err(e) => {
                        note_err(&mut rec, e);
                        break;
                    }
                }
            }
        }
        rec.flow.commands_drained();
        macro_rules! drain {
            ($sub:expr, $f:ident) => {
                loop {
                    match $sub.recv() {
                        Ok(Some(v)) => {
                            rec.$f(&v);
                            got += 1;
                        }
                        Ok(None) => break,
                        Err(e) => note_err(&mut rec, e),
                    }
                }
            };
        }
        drain!(targets, on_targets);
        drain!(goals, on_motion_goal);
        drain!(hit_q_ref, on_hit_q_ref);
        if let Some(o) = &objects {
            drain!(o, on_objects);
        }
        drain!(pd_status, on_pd_status);
        drain!(logs, on_log_line);

        // Ack: every ACK_EVERY states while the queue still holds more, at once when caught up.
        let caught_up = n_states < STATES_PER_PASS;
        if let Some(a) = rec.flow.take(if caught_up { 0 } else { ACK_EVERY }) {
            let sim_ns = rec.sim_ns;
            if ack_pub
                .send_with(|m| {
                    m.header = Header::new(0, sim_ns, 0, 0);
                    m.header.source_seq = a;
                    m.taken_through_seq = a;
                })
                .is_ok()
            {
                acks += 1;
                last_ack = Some(a);
            }
        }
        if state == service_state::READY && first_state.is_some() {
            state = service_state::RUNNING;
            send_status(state, rec.sim_ns, rec.file.messages());
            last_hb = Instant::now();
        }

        let now = Instant::now();
        if now.duration_since(last_flush) >= flush_every {
            rec.file.flush()?;
            last_flush = Instant::now();
        }
        if now.duration_since(last_hb) >= Duration::from_millis(500) {
            send_status(state, rec.sim_ns, rec.file.messages());
            last_hb = now;
        }
        if rec.end_seen && end_at.is_none() {
            end_at = Some(now);
        }
        if let Some(r) = stop {
            break r;
        }
        if let Some(t) = end_at {
            if got == 0 && now.duration_since(t) >= END_LINGER {
                break StopReason::End;
            }
        }
        if got == 0 {
            // 200 µs while data flows in lockstep (1 ms in realtime: nobody waits for the recorder there); when nothing came for a while (before GO, paused), 2 ms, so an
            // idle recorder costs little CPU on a 2-core machine. Either is far below what fills half of
            // the 1024-sample buffer the sim waits on.
            let quiet = last_data.elapsed();
            std::thread::sleep(if quiet < IDLE_AFTER { busy_sleep } else { Duration::from_millis(2) });
        } else {
            last_data = Instant::now();
        }
    };

    rec.counts.frames_rejected = frame_subs.iter().map(|f| f.stats().rejected_total()).sum();
    send_status(service_state::STOPPING, rec.sim_ns, rec.file.messages());
    let recording_s = match (first_state, last_state) {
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
        last_ack,
        acks,
        receive_errors: recv_errors,
        recording_s,
        torques_every: cfg.torques_every,
        base_pose_every: cfg.base_pose_every,
        joint_states_every: cfg.joint_states_every,
    };
    if let Err(e) = rt_common::report::write_report(&sa.run_dir, "recorder", sa.epoch, &report) {
        eprintln!("recorder: cannot write the report into {}: {e}", sa.run_dir.display());
    }
    Ok(report)
}

/// A state came before the robot description: the description was published before it (or is
/// latched), so it is normally there already; wait a little, then fall back to generic names.
fn wait_for_info(info: &Sub<RobotInfo>, rec: &mut Recorder) {
    match ipc::wait_latched(info, INFO_WAIT, ipc::ROBOT_INFO_HINT) {
        Ok(i) => rec.on_robot_info(&i),
        Err(_) => rec.fallback_names(),
    }
}
