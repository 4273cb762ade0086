//! The `hit` process: loads every skill of `[hit] skills` (contract checked against the robot and
//! the cameras), warms each up, then plays q_ref at 25 Hz on `/hit/q_ref` for the tracker. Each step
//! is [`Layer::step`] ([`crate::layer`]); this module wires it to iceoryx2 with two thin drivers:
//!
//! * Lockstep (`run_lockstep`): at each new 25 Hz step of the sim's states the step runs inline
//!   (the skill is queried at that step, on the frame due at it and the objects published for it);
//!   the tracker waits for each step's q_ref, so runs repeat bitwise.
//! * Realtime (`run_realtime`): an inference thread (normal priority) computes chunks from the
//!   newest frames and joint state while the 25 Hz loop (absolute deadlines, SCHED_FIFO where
//!   permitted) keeps playing the chunk in hand — slow inference never starves the tracker.

use crate::executor::ExecConfig;
use crate::inputs::{Inputs, LockstepInputs};
use crate::layer::{
    ActionJoints, Answer, ChunkSource, Done, InlineSource, Layer, LayerConfig, MonotonicClock, Outputs, Query, SkillHost, Stepped,
};
use crate::scripted::ScriptedSkill;
use crate::skill::{OnnxSkill, Skill};
use anyhow::{bail, Context};
use crossbeam_channel::{bounded, Receiver, Sender};
use rt_common::config::{Mode, RobotConfig};
use rt_common::ipc::{self, Heartbeat, Pub, Sub};
use rt_common::time::{monotonic_ns, Backoff, Periodic};
use rt_common::topics;
use rt_common::ServiceArgs;
use rt_mid_config::{HitConfig, SkillBackend};
use rt_pipeline::Pipeline;
use shared_types::{
    state_flags, Control, JointGains, MotionGoal, ObjectStates, RobotInfo, RobotState, ServiceKind, ServiceState, MAX_JOINTS,
};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

pub use crate::inputs::INPUT_WAIT;
pub use crate::layer::{cams_due_ns, STEP_NS};

/// A loaded skill: an ONNX HIT model or a scripted expert ([`crate::scripted`]).
pub enum AnySkill {
    /// HIT (boxed like the scripted one: the enum stays pointer-sized).
    Onnx(Box<OnnxSkill>),
    /// Scripted (privileged object poses, IK).
    Scripted(Box<ScriptedSkill>),
}

impl AnySkill {
    /// Name from the pipeline.
    pub fn name(&self) -> &str {
        match self {
            AnySkill::Onnx(s) => &s.name,
            AnySkill::Scripted(s) => &s.name,
        }
    }
    /// Robot index of each action joint.
    pub fn action_index(&self) -> &[usize] {
        match self {
            AnySkill::Onnx(s) => &s.action_index,
            AnySkill::Scripted(s) => &s.action_index,
        }
    }
    /// Action joint names.
    pub fn action_joints(&self) -> Vec<String> {
        match self {
            AnySkill::Onnx(s) => s.contract.action_joints.clone(),
            AnySkill::Scripted(_) => crate::scripted::arm_joint_names(),
        }
    }
    /// Steps per chunk.
    pub fn chunk(&self) -> usize {
        match self {
            AnySkill::Onnx(s) => s.contract.chunk,
            AnySkill::Scripted(_) => crate::scripted::CHUNK,
        }
    }
    /// The arm joints it drives from its chunks (action order; the waist of a HIT model may be masked off).
    fn joint_mask(&self) -> Vec<bool> {
        match self {
            AnySkill::Onnx(s) => s.contract.joint_mask.iter().map(|&m| m != 0).collect(),
            AnySkill::Scripted(_) => vec![true; crate::scripted::arm_joint_names().len()],
        }
    }
    /// The skill behind the [`Skill`] trait.
    pub fn into_skill(self) -> Box<dyn Skill> {
        match self {
            AnySkill::Onnx(s) => s,
            AnySkill::Scripted(s) => s,
        }
    }
    /// What it is (errors).
    fn what(&self) -> String {
        match self {
            AnySkill::Onnx(s) => s.contract.model.clone(),
            AnySkill::Scripted(s) => format!("scripted {}", s.script.name()),
        }
    }
}

/// Loads and checks every skill. ONNX skills need `[cameras]`; scripted ones the robot's MJCF
/// (kinematics) and, at run time, the sim's `[scene]` objects.
pub fn load_skills(hc: &HitConfig, pipeline: &Pipeline, robot_joints: &[String], q_init: &[f64]) -> anyhow::Result<Vec<AnySkill>> {
    if hc.skills.is_empty() {
        bail!("[hit] skills is empty: name at least one skill model");
    }
    const NO_CAMERAS: &str = "[hit] needs [cameras]: the skills take camera images (add a [cameras] section to the pipeline)";
    let any_onnx = hc.skills.iter().any(|s| s.backend == SkillBackend::Onnx);
    let cams = if any_onnx {
        let cams = pipeline.cameras.as_ref().context(NO_CAMERAS)?;
        if !cams.enabled {
            bail!("[hit] needs the cameras, but [cameras] enabled = false");
        }
        Some(cams)
    } else {
        None
    };
    let mut robot_mjcf: Option<std::path::PathBuf> = None;
    let mut skills: Vec<AnySkill> = Vec::new();
    for sc in &hc.skills {
        let s = match sc.backend {
            SkillBackend::Onnx => {
                let cams = cams.context(NO_CAMERAS)?;
                let model = sc
                    .model
                    .as_ref()
                    .with_context(|| format!("skill '{}': an ONNX skill needs model = \"….onnx\" (or backend = \"scripted\")", sc.name))?;
                if sc.script.is_some() || !sc.params.is_empty() {
                    bail!("skill '{}': script and params belong to backend = \"scripted\"", sc.name);
                }
                let s = OnnxSkill::load(
                    &sc.name,
                    model,
                    hc.intra_threads as usize,
                    robot_joints,
                    &cams.names,
                    (cams.width_px, cams.height_px),
                )?;
                if (s.contract.rate_hz - 1e9 / STEP_NS as f64).abs() > 1e-6 {
                    bail!(
                        "skill '{}' ({}): g1rt.rate_hz {} — this runtime plays skills at 25 Hz",
                        s.name,
                        s.contract.model,
                        s.contract.rate_hz
                    );
                }
                AnySkill::Onnx(Box::new(s))
            }
            SkillBackend::Scripted => {
                let mjcf = match &robot_mjcf {
                    Some(m) => m.clone(),
                    None => {
                        let rc: RobotConfig = rt_common::config::load_toml(&pipeline.sim().robot)?;
                        robot_mjcf = Some(rc.mjcf.clone());
                        rc.mjcf
                    }
                };
                AnySkill::Scripted(Box::new(ScriptedSkill::new(sc, &mjcf, robot_joints, q_init)?))
            }
        };
        if let Some(first) = skills.first() {
            if s.action_joints() != first.action_joints() || s.chunk() != first.chunk() {
                bail!(
                    "skill '{}' ({}) drives joints {:?} with chunk {}, skill '{}' ({}) drives {:?} with chunk {}: every skill of one pipeline must share action joints and chunk length",
                    s.name(), s.what(), s.action_joints(), s.chunk(), first.name(), first.what(), first.action_joints(), first.chunk()
                );
            }
        }
        skills.push(s);
    }
    Ok(skills)
}

/// `/hit/q_ref` and `/hit/gains`.
struct QrefOutputs {
    qref: Pub<MotionGoal>,
    gains: Pub<JointGains>,
    joints: ActionJoints,
    /// Per skill: the arm gains it asks for while active, (robot index, kp, kd).
    skill_gains: Vec<Option<Vec<(usize, f64, f64)>>>,
    /// The skill whose gains hold the q_ref now (see [`gains_owner`]).
    gains_from: Option<usize>,
}

/// Whose arm gains apply at a step: the active skill's, and after a skill stopped (none active: the
/// q_ref held, e.g. during the task layer's final check or a replan) still the last one's — a held
/// pose under the locomotion policy's softer arm gains sags several cm onto whatever the hands are
/// near. None until a skill has run.
fn gains_owner(active: Option<usize>, last: &mut Option<usize>) -> Option<usize> {
    if active.is_some() {
        *last = active;
    }
    *last
}

impl Outputs for QrefOutputs {
    fn publish(&mut self, step: u64, active: Option<usize>, q_ref: &[f64], q_ref_next: &[f64], command: [f64; 3]) -> anyhow::Result<()> {
        let gains = gains_owner(active, &mut self.gains_from).and_then(|a| self.skill_gains[a].as_ref());
        let n_robot = self.joints.n_robot;
        self.gains.send_with(|g| {
            g.header.sim_time_ns = step * STEP_NS;
            g.n_joints = n_robot as u32;
            g.mask = [0; MAX_JOINTS];
            if let Some(gs) = gains {
                for &(r, kp, kd) in gs {
                    if r < MAX_JOINTS {
                        g.kp_nm_rad[r] = kp;
                        g.kd_nm_s_rad[r] = kd;
                        g.mask[r] = 1;
                    }
                }
            }
        })?;
        let joints = &self.joints;
        self.qref.send_with(|g| joints.fill_q_ref(g, step, q_ref, q_ref_next, command))?;
        Ok(())
    }
}

/// Cameras of the first ONNX skill (none for scripted-only pipelines): (camera id per contract slot,
/// frame byte limit, rate Hz).
fn skill_cameras(skills: &[AnySkill], pipeline: &Pipeline) -> anyhow::Result<(Vec<usize>, usize, f64)> {
    let first_onnx = skills.iter().find_map(|s| if let AnySkill::Onnx(o) = s { Some(o) } else { None });
    Ok(match (first_onnx, pipeline.cameras.as_ref()) {
        (Some(o), Some(cams)) => (
            o.contract.check_cameras(&cams.names, cams.width_px, cams.height_px)?,
            (cams.width_px * cams.height_px * 3) as usize + 4096,
            cams.rate_hz,
        ),
        _ => (Vec::new(), 4096, 25.0),
    })
}

/// Warm-up: one inference per ONNX skill on zero inputs (first-run allocations happen now); (name, ms).
fn warm_up(skills: &mut [AnySkill], chunk_values: usize) -> anyhow::Result<Vec<(String, f64)>> {
    let mut warm_ms = Vec::new();
    let mut buf = vec![0.0; chunk_values];
    for s in skills.iter_mut() {
        if let AnySkill::Onnx(s) = s {
            let t0 = monotonic_ns();
            s.run(&mut buf)?;
            warm_ms.push((s.name.clone(), (monotonic_ns() - t0) as f64 * 1e-6));
        }
    }
    Ok(warm_ms)
}

/// The iceoryx2 ends both drivers share.
struct Io {
    heartbeat: Heartbeat,
    control: Sub<Control>,
    state: Sub<RobotState>,
    outputs: QrefOutputs,
}

/// What the inference thread (or the lockstep driver) needs for the inputs.
struct InputSpec {
    /// Camera id per contract slot of the first ONNX skill.
    slot_camera: Vec<usize>,
    /// Frame byte limit.
    frame_limit: usize,
    /// Frame rate (lockstep: the frame due at a step), Hz.
    cams_rate_hz: f64,
    /// Whether a skill needs the sim's objects.
    objects: bool,
    /// Values per chunk buffer (joints, then 3 commands per step).
    chunk_values: usize,
    /// Joint values per chunk (`chunk × action_dim`).
    joint_values: usize,
}

/// The process body; returns the report.
pub fn run(args: &ServiceArgs) -> anyhow::Result<serde_json::Value> {
    let pipeline = Pipeline::load(&args.pipeline)?;
    let hc = pipeline.hit.clone().context("the pipeline has no [hit] section")?;
    let run = args.run_id.as_str();
    let node = ipc::node(run, "hit")?;
    let mut heartbeat = Heartbeat::new(&node, run, ServiceKind::Hit, args.epoch)?;
    heartbeat.beat(ServiceState::Starting, 0);
    let info_sub: Sub<RobotInfo> = topics::ROBOT_INFO.subscriber(&node, run, 1)?;
    let info = ipc::wait_latched(&info_sub, ipc::ROBOT_INFO_WAIT, ipc::ROBOT_INFO_HINT)?;
    let n_robot = info.n_joints as usize;
    let robot_joints: Vec<String> = (0..n_robot).map(|i| info.joint_name(i).to_string()).collect();
    let mut skills = load_skills(&hc, &pipeline, &robot_joints, &info.q_init_rad[..n_robot])?;
    heartbeat.beat(ServiceState::Warming, 0);
    let (chunk_len, dim) = (skills[0].chunk(), skills[0].action_joints().len());
    let warm_ms = warm_up(&mut skills, chunk_len * (dim + 3))?;
    let action_index = skills[0].action_index().to_vec();
    let mask = skills[0].joint_mask();
    let (slot_camera, frame_limit, cams_rate_hz) = skill_cameras(&skills, &pipeline)?;
    // Per skill: the arm gains it asks for while active (action order), published on /hit/gains.
    // Any backend: a learned skill imitates an expert that ran with these gains.
    let skill_gains: Vec<Option<Vec<(usize, f64, f64)>>> =
        hc.skills.iter().map(|sc| crate::scripted::arm_gains(sc, &robot_joints)).collect::<anyhow::Result<_>>()?;
    let skill_names: Vec<String> = skills.iter().map(|s| s.name().to_string()).collect();
    let sequence = crate::layer::sequence_controls(&hc.sequence, &skill_names)?;
    let active: Option<usize> = match &hc.active {
        Some(n) => Some(
            skill_names
                .iter()
                .position(|s| s == n)
                .with_context(|| format!("[hit] active = '{n}' is not one of the skills {skill_names:?}"))?,
        ),
        None => None,
    };
    let skills: Vec<Box<dyn Skill>> = skills.into_iter().map(AnySkill::into_skill).collect();
    let objects = skills.iter().any(|s| s.needs_objects());
    let steps_every_tick = skills.iter().map(|s| s.steps_every_tick()).collect();
    let chunk_commands = skills.iter().map(|s| s.chunk_commands()).collect();
    let io = Io {
        heartbeat,
        control: topics::CONTROL.subscriber(&node, run, 16)?,
        state: topics::ROBOT_STATE.subscriber(&node, run, 64)?,
        outputs: QrefOutputs {
            qref: topics::HIT_Q_REF.publisher(&node, run, args.epoch)?,
            gains: topics::HIT_GAINS.publisher(&node, run, args.epoch)?,
            joints: ActionJoints { n_robot, action_index: action_index.clone(), mask },
            skill_gains,
            gains_from: None,
        },
    };
    // The hold pose: the sim's initial joint positions (action order) — no state flows before GO.
    let hold: Vec<f64> = action_index.iter().map(|&r| info.q_init_rad[r]).collect();
    let exec = ExecConfig {
        mode: hc.mode,
        chunk_len,
        dim,
        ensemble_k: hc.ensemble_k,
        blend_steps: hc.blend_steps,
        switch_blend_steps: hc.switch_blend_steps,
    };
    let cfg = LayerConfig { exec, hold, names: skill_names.clone(), steps_every_tick, chunk_commands, active, sequence };
    let mut layer = Layer::new(cfg, Box::new(MonotonicClock));
    let spec =
        InputSpec { slot_camera, frame_limit, cams_rate_hz, objects, chunk_values: chunk_len * (dim + 3), joint_values: chunk_len * dim };
    let (mut io, stop_reason, inputs) = if pipeline.mode == Mode::Lockstep {
        run_lockstep(&node, run, io, &mut layer, SkillHost::new(skills, spec.joint_values), spec)?
    } else {
        run_realtime(run, io, &mut layer, SkillHost::new(skills, spec.joint_values), spec, &hc)?
    };
    io.heartbeat.beat(ServiceState::Stopping, layer.stats().steps);
    let mut report = layer.report();
    let extra = serde_json::json!({
        "mode": pipeline.mode.as_str(),
        "chunk_mode": hc.mode,
        "skills": skill_names,
        "warmup_ms": warm_ms,
        "inputs": inputs,
        "stop_reason": stop_reason,
    });
    if let (Some(r), serde_json::Value::Object(e)) = (report.as_object_mut(), extra) {
        r.extend(e);
    }
    Ok(report)
}

/// Lockstep: the step runs inline at each new 25 Hz step of the sim's states; returns the stop
/// reason and the inputs report.
fn run_lockstep(
    node: &ipc::RtNode,
    run: &str,
    mut io: Io,
    layer: &mut Layer,
    host: SkillHost,
    spec: InputSpec,
) -> anyhow::Result<(Io, &'static str, serde_json::Value)> {
    // Inline inference at each query step; frames and state from this thread's subscribers.
    let frames = Inputs::new(node, run, spec.slot_camera, spec.frame_limit)?;
    let inputs = LockstepInputs::new(node, run, frames, spec.objects)?;
    let mut src = InlineSource::new(host, inputs, spec.chunk_values, spec.cams_rate_hz, Box::new(MonotonicClock));
    io.heartbeat.beat(ServiceState::Ready, 0);
    let stop_reason = lockstep_loop(&mut io, layer, &mut src)?;
    let report = src.inputs.frames.report(src.host.report());
    Ok((io, stop_reason, report))
}

fn lockstep_loop(io: &mut Io, layer: &mut Layer, src: &mut InlineSource<LockstepInputs>) -> anyhow::Result<&'static str> {
    let mut backoff = Backoff::new();
    loop {
        if rt_common::signals::stop_requested() {
            return Ok("signal");
        }
        while let Some(c) = io.control.recv()? {
            if layer.control(&c, true) {
                return Ok("control_stop");
            }
        }
        let mut progressed = false;
        while let Some(s) = io.state.recv()? {
            progressed = true;
            if s.flags & state_flags::RESET != 0 {
                layer.reset();
            }
            let k = s.header.sim_time_ns / STEP_NS;
            let end = s.flags & state_flags::END != 0;
            if layer.last_step().is_some_and(|l| k <= l) {
                if end {
                    return Ok("end_of_run");
                }
                continue;
            }
            src.set_state(&s);
            if layer.step(k, Some(k), src, &mut io.outputs)? == Stepped::Stopped {
                return Ok("signal");
            }
            if end {
                return Ok("end_of_run");
            }
        }
        if progressed {
            backoff.reset();
        } else {
            backoff.snooze();
        }
    }
}

/// Realtime's [`ChunkSource`]: queries go to the inference thread, chunks come back from it.
struct ThreadSource {
    q_tx: Sender<Query>,
    d_rx: Receiver<Done>,
    pool_tx: Sender<Vec<f64>>,
    /// The inference thread has its first inputs.
    ready: Arc<AtomicBool>,
}

impl ChunkSource for ThreadSource {
    fn inline(&self) -> bool {
        false
    }

    fn ready(&self) -> bool {
        self.ready.load(Ordering::Acquire)
    }

    fn query(&mut self, q: Query) -> anyhow::Result<Answer<'_>> {
        Ok(if self.q_tx.try_send(q).is_ok() { Answer::Sent } else { Answer::Refused })
    }

    fn arrived(&mut self) -> Option<Done> {
        self.d_rx.try_recv().ok()
    }

    fn recycle(&mut self, buf: Vec<f64>) {
        let _ = self.pool_tx.try_send(buf);
    }
}

/// Realtime: the inference thread and the 25 Hz loop; returns the stop reason and the inputs report
/// (with the loop's scheduling and deadline misses).
fn run_realtime(
    run: &str,
    mut io: Io,
    layer: &mut Layer,
    host: SkillHost,
    spec: InputSpec,
    hc: &HitConfig,
) -> anyhow::Result<(Io, &'static str, serde_json::Value)> {
    let (q_tx, q_rx) = bounded::<Query>(1);
    let (d_tx, d_rx) = bounded::<Done>(2);
    let (pool_tx, pool_rx) = bounded::<Vec<f64>>(3);
    for _ in 0..2 {
        pool_tx.try_send(vec![0.0; spec.chunk_values]).context("filling the chunk pool")?;
    }
    let stop = Arc::new(AtomicBool::new(false));
    let ready = Arc::new(AtomicBool::new(false));
    let thread = InferenceThread { run: run.to_string(), host, spec, q_rx, d_tx, pool_rx, stop: stop.clone(), ready: ready.clone() };
    let th =
        std::thread::Builder::new().name("hit-inference".into()).spawn(move || thread.run()).context("spawning the inference thread")?;
    // Warm = models loaded and run once. Frames and state only flow after GO: until the inference
    // thread has both, no query is made and q_ref holds the start pose.
    let sched = if hc.sched_fifo {
        match rt_common::time::try_sched_fifo(hc.priority) {
            rt_common::time::SchedOutcome::Fifo(p) => format!("fifo:{p}"),
            rt_common::time::SchedOutcome::Other(e) => format!("other ({e})"),
        }
    } else {
        "other".into()
    };
    if let Some(cpu) = hc.cpu {
        rt_common::time::pin_to_cpu(cpu);
    }
    io.heartbeat.beat(ServiceState::Ready, 0);
    let mut src = ThreadSource { q_tx, d_rx, pool_tx, ready };
    let mut clock = Periodic::new(STEP_NS, monotonic_ns() + STEP_NS);
    let stop_reason = realtime_loop(&mut io, layer, &mut src, &mut clock, &th, (hc.pause_after_ms.max(0.0) * 1e6) as u64);
    rt_common::time::sched_other();
    stop.store(true, Ordering::Release);
    drop(src);
    let stop_reason = stop_reason?;
    let mut report = th.join().map_err(|_| anyhow::anyhow!("the inference thread panicked"))?;
    report["sched"] = serde_json::json!(sched);
    report["deadline_misses"] = serde_json::json!(clock.misses);
    Ok((io, stop_reason, report))
}

fn realtime_loop(
    io: &mut Io,
    layer: &mut Layer,
    src: &mut ThreadSource,
    clock: &mut Periodic,
    th: &std::thread::JoinHandle<serde_json::Value>,
    pause_ns: u64,
) -> anyhow::Result<&'static str> {
    let mut beat = monotonic_ns();
    let mut running = false;
    let mut last_state_ns = monotonic_ns();
    let mut paused = false;
    loop {
        clock.wait();
        if rt_common::signals::stop_requested() || th.is_finished() {
            return Ok("signal");
        }
        while let Some(c) = io.control.recv()? {
            if layer.control(&c, false) {
                return Ok("control_stop");
            }
        }
        let mut sim_ns = None;
        let mut ended = false;
        while let Some(s) = io.state.recv()? {
            if s.flags & state_flags::END != 0 {
                ended = true;
            }
            sim_ns = Some(s.header.sim_time_ns);
        }
        if ended {
            return Ok("end_of_run");
        }
        // No robot state within hit.pause_after_ms (the link to the robot lost): pause; resume on the next state.
        let now = monotonic_ns();
        if sim_ns.is_some() {
            last_state_ns = now;
        } else if !paused && layer.last_step().is_some() && now - last_state_ns > pause_ns {
            paused = true;
            layer.pause(now, layer.last_step().map_or(0.0, |k| (k * STEP_NS) as f64 * 1e-9));
        }
        if paused && sim_ns.is_none() {
            continue;
        }
        let Some(t) = sim_ns.or(layer.last_step().map(|k| (k + 1) * STEP_NS)) else { continue };
        let k = (t / STEP_NS).max(layer.last_step().map_or(0, |l| l + 1));
        if paused {
            paused = false;
            layer.resume(k, now);
        }
        layer.step(k, sim_ns.map(|t| t / STEP_NS), src, &mut io.outputs)?;
        if !running {
            running = true;
            io.heartbeat.beat(ServiceState::Running, layer.stats().steps);
        }
        let now = monotonic_ns();
        if now - beat > 500_000_000 {
            beat = now;
            io.heartbeat.beat(ServiceState::Running, layer.stats().steps);
        }
    }
}

/// The realtime inference thread: answers each query from the newest frames, state (and objects),
/// hands the chunk back, keeps the frame queues drained while idle.
struct InferenceThread {
    run: String,
    host: SkillHost,
    spec: InputSpec,
    q_rx: Receiver<Query>,
    d_tx: Sender<Done>,
    pool_rx: Receiver<Vec<f64>>,
    stop: Arc<AtomicBool>,
    ready: Arc<AtomicBool>,
}

/// The thread's inputs.
struct ThreadInputs {
    frames: Inputs,
    objects_sub: Option<Sub<ObjectStates>>,
    objects: Option<ObjectStates>,
    /// The skill whose image tensor takes the frames drained while idle.
    cam_skill: Option<usize>,
}

impl ThreadInputs {
    /// Drains frames (into the first camera skill's tensor) and the state.
    fn drain(&mut self, host: &mut SkillHost) -> anyhow::Result<()> {
        match self.cam_skill {
            Some(i) => self.frames.fill(host.skill_mut(i).camera_image()).map(|_| ()),
            None => self.frames.poll_state().map(|_| ()),
        }
    }

    fn poll_objects(&mut self) -> anyhow::Result<()> {
        if let Some(o) = self.objects_sub.as_ref().map(|s| s.latest()).transpose()?.flatten() {
            self.objects = Some(o);
        }
        Ok(())
    }
}

impl InferenceThread {
    fn run(self) -> serde_json::Value {
        match self.body() {
            Ok(v) => v,
            Err(e) => serde_json::json!({"error": format!("{e:#}")}),
        }
    }

    fn body(mut self) -> anyhow::Result<serde_json::Value> {
        let node = ipc::node(&self.run, "hit-inference")?;
        let frames = Inputs::new(&node, &self.run, self.spec.slot_camera.clone(), self.spec.frame_limit)?;
        let objects_sub = if self.spec.objects { Some(topics::SIM_OBJECTS.subscriber(&node, &self.run, 16)?) } else { None };
        let cam_skill = self.host.first_with_cameras();
        let mut inp = ThreadInputs { frames, objects_sub, objects: None, cam_skill };
        // Inputs received: one frame per camera and a state (and objects for scripted skills).
        while !self.stop.load(Ordering::Acquire) {
            inp.drain(&mut self.host)?;
            inp.poll_objects()?;
            if inp.frames.have_frames_since() && inp.frames.last_state().is_some() && (inp.objects_sub.is_none() || inp.objects.is_some()) {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        self.ready.store(true, Ordering::Release);
        loop {
            let q = match self.q_rx.recv_timeout(Duration::from_millis(100)) {
                Ok(q) => q,
                Err(crossbeam_channel::RecvTimeoutError::Timeout) => {
                    if self.stop.load(Ordering::Acquire) {
                        break;
                    }
                    // Keep the frame queues drained while idle.
                    inp.drain(&mut self.host)?;
                    continue;
                }
                Err(_) => break,
            };
            let Ok(mut buf) = self.pool_rx.try_recv() else { continue };
            let t0 = monotonic_ns();
            let (query_step, command, error) = Self::answer(&mut self.host, &mut inp, &q, &mut buf)?;
            let inference_ns = monotonic_ns() - t0;
            if self.d_tx.send(Done { skill: q.skill, query_step, buf, inference_ns, error, command }).is_err() {
                break;
            }
        }
        Ok(inp.frames.report(self.host.report()))
    }

    /// One query on the newest inputs: (output step of the state used, command, why no chunk).
    fn answer(host: &mut SkillHost, inp: &mut ThreadInputs, q: &Query, buf: &mut [f64]) -> anyhow::Result<(u64, [f64; 3], Option<String>)> {
        let needs_objects = host.skill_mut(q.skill).needs_objects();
        if needs_objects {
            inp.poll_objects()?;
        }
        match host.skill_mut(q.skill).camera_image() {
            Some(image) => {
                if let Err(e) = inp.frames.fill(Some(image)) {
                    return Ok((0, [0.0; 3], Some(format!("{e:#}"))));
                }
            }
            None => {
                inp.frames.poll_state()?;
            }
        }
        let state = inp.frames.last_state().copied();
        let (Some(s), false) = (state, needs_objects && inp.objects.is_none()) else {
            let what = if needs_objects { "no robot state or objects" } else { "no robot state" };
            return Ok((0, [0.0; 3], Some(what.into())));
        };
        let k = s.header.sim_time_ns / STEP_NS;
        Ok(match host.answer(q, &s, inp.objects.as_ref(), Some(buf)) {
            Ok(c) => (k, c, None),
            Err(e) => (k, [0.0; 3], Some(format!("{e:#}"))),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::gains_owner;

    #[test]
    fn a_held_q_ref_keeps_the_last_skills_gains_and_none_ran_means_the_policys() {
        let mut last = None;
        assert_eq!(gains_owner(None, &mut last), None, "before any skill: the policy's gains");
        assert_eq!(gains_owner(Some(1), &mut last), Some(1));
        assert_eq!(gains_owner(None, &mut last), Some(1), "skill off, q_ref held: still skill 1's gains");
        assert_eq!(gains_owner(Some(2), &mut last), Some(2));
        assert_eq!(gains_owner(None, &mut last), Some(2));
    }
}
