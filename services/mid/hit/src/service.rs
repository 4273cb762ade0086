//! The `hit` process: loads every skill of `[hit] skills` (contract checked against the robot and
//! the cameras), warms each up, then plays q_ref at 25 Hz on `/hit/q_ref` for the tracker.
//!
//! Realtime: an inference thread (normal priority) computes chunks from the newest frames and joint
//! state while the 25 Hz loop (absolute deadlines, SCHED_FIFO where permitted) keeps playing the
//! chunk in hand — slow inference never starves the tracker. Lockstep: inference runs inline at
//! the step it is queried (deterministic runs), and the tracker waits for each step's q_ref.

use crate::executor::{ExecConfig, Executor, Source};
use crate::frames::frame_into_chw;
use crate::scripted::ScriptedSkill;
use crate::skill::OnnxSkill;
use anyhow::{bail, Context};
use crossbeam_channel::{bounded, Receiver, Sender};
use hdrhistogram::Histogram;
use rt_common::config::{HitConfig, Mode, Pipeline, RobotConfig, SkillBackend};
use rt_common::frames::FrameSub;
use rt_common::ipc::{self, Pub, Qos, Sub};
use rt_common::time::{monotonic_ns, Backoff, Periodic};
use rt_common::ServiceArgs;
use shared_types::{
    control_kind, names, service_kind, service_state, state_flags, Control, JointGains, MotionGoal, ObjectStates, Payload, RobotInfo, RobotState, ServiceStatus, MAX_JOINTS,
};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Output step, ns (25 Hz).
pub const STEP_NS: u64 = 40_000_000;
/// How long to wait for the first frames and state.
pub const INPUT_WAIT: Duration = Duration::from_secs(30);

fn status(p: &mut Pub<ServiceStatus>, state: u32, counter: u64) {
    let _ = p.send_with(|s| {
        s.kind = service_kind::HIT;
        s.state = state;
        s.pid = std::process::id();
        s.counter = counter;
    });
}

/// The skill inputs: the newest frame of each contract camera and the newest joint state.
pub struct Inputs {
    cams: Vec<FrameSub>,
    /// Camera id of each contract slot.
    slot_camera: Vec<usize>,
    state: Sub<RobotState>,
    last_state: Option<RobotState>,
    /// Sim time of the newest frame used per slot, ns.
    pub frame_sim_ns: Vec<u64>,
    /// Frames converted.
    pub frames_used: u64,
}

impl Inputs {
    /// Subscribes to the cameras (ids `slot_camera`) and the state.
    pub fn new(node: &ipc::RtNode, run: &str, slot_camera: Vec<usize>, limit_bytes: usize) -> anyhow::Result<Self> {
        let mut cams = Vec::new();
        for &id in &slot_camera {
            cams.push(FrameSub::new(node, &names::camera(run, id as u32), 2, limit_bytes)?);
        }
        let state = Sub::<RobotState>::new(node, &names::robot_state(run), Qos::STREAM, 8)?;
        let n = slot_camera.len();
        Ok(Self { cams, slot_camera, state, last_state: None, frame_sim_ns: vec![0; n], frames_used: 0 })
    }

    /// Newest state (drains the queue).
    pub fn poll_state(&mut self) -> anyhow::Result<Option<&RobotState>> {
        while let Some(s) = self.state.recv()? {
            self.last_state = Some(s);
        }
        Ok(self.last_state.as_ref())
    }

    /// Converts the newest frame of every camera straight from shared memory into `skill`'s image
    /// tensor (the one copy) and writes its qpos. Returns the sim time of the state used.
    pub fn fill(&mut self, skill: &mut OnnxSkill) -> anyhow::Result<Option<u64>> {
        let (w, h) = (skill.contract.width_px, skill.contract.height_px);
        for slot in 0..self.cams.len() {
            let mut newest = None;
            while let Some(f) = self.cams[slot].recv()? {
                newest = Some(f);
            }
            if let Some(f) = newest {
                frame_into_chw(f.header(), f.data(), w, h, skill.image_slot_mut(slot)).with_context(|| format!("camera {}", self.slot_camera[slot]))?;
                self.frame_sim_ns[slot] = f.header().header.sim_time_ns;
                self.frames_used += 1;
            }
        }
        self.poll_state()?;
        let Some(s) = self.last_state.as_ref() else { return Ok(None) };
        skill.set_qpos(&s.q_rad);
        Ok(Some(s.header.sim_time_ns))
    }

    /// Frames received so far per slot (accepted), and rejected in all.
    pub fn frame_counts(&self) -> (Vec<u64>, u64) {
        (self.cams.iter().map(|c| c.stats().accepted).collect(), self.cams.iter().map(|c| c.stats().rejected.iter().sum::<u64>()).sum())
    }

    /// Waits until every camera has delivered a frame with sim time ≥ `min_sim_ns` (lockstep: the frame
    /// due at this step) — without consuming it.
    pub fn have_frames_since(&self) -> bool {
        self.frame_sim_ns.iter().all(|&t| t > 0)
    }
}

struct Query {
    skill: usize,
    /// Switch count when the skill was made active (a scripted skill starts over when it changes).
    activation: u64,
}

struct Done {
    skill: usize,
    query_step: u64,
    buf: Vec<f64>,
    inference_ns: u64,
    error: Option<String>,
    /// Locomotion command of a scripted skill (zero for HIT).
    command: [f64; 3],
}

/// A loaded skill: an ONNX HIT model or a scripted expert ([`crate::scripted`]).
pub enum AnySkill {
    /// HIT.
    Onnx(OnnxSkill),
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
    /// What it is (errors).
    fn what(&self) -> String {
        match self {
            AnySkill::Onnx(s) => s.contract.model.clone(),
            AnySkill::Scripted(s) => format!("scripted {:?}", s.script).to_lowercase(),
        }
    }
}

/// Loads and checks every skill. ONNX skills need `[cameras]`; scripted ones the robot's MJCF
/// (kinematics) and, at run time, the sim's `[scene]` objects.
pub fn load_skills(hc: &HitConfig, pipeline: &Pipeline, robot_joints: &[String], q_init: &[f64]) -> anyhow::Result<Vec<AnySkill>> {
    if hc.skills.is_empty() {
        bail!("[hit] skills is empty: name at least one skill model");
    }
    let any_onnx = hc.skills.iter().any(|s| s.backend == SkillBackend::Onnx);
    let cams = if any_onnx {
        let cams = pipeline.cameras.as_ref().context("[hit] needs [cameras]: the skills take camera images (add a [cameras] section to the pipeline)")?;
        if !cams.enabled {
            bail!("[hit] needs the cameras, but [cameras] enabled = false");
        }
        Some(cams)
    } else {
        None
    };
    let mut robot_mjcf = None;
    let mut skills: Vec<AnySkill> = Vec::new();
    for sc in &hc.skills {
        let s = match sc.backend {
            SkillBackend::Onnx => {
                let cams = cams.expect("checked");
                let model = sc.model.as_ref().with_context(|| format!("skill '{}': an ONNX skill needs model = \"….onnx\" (or backend = \"scripted\")", sc.name))?;
                if sc.script.is_some() || !sc.params.is_empty() {
                    bail!("skill '{}': script and params belong to backend = \"scripted\"", sc.name);
                }
                let s = OnnxSkill::load(&sc.name, model, hc.intra_threads as usize, robot_joints, &cams.names, (cams.width_px, cams.height_px))?;
                if (s.contract.rate_hz - 1e9 / STEP_NS as f64).abs() > 1e-6 {
                    bail!("skill '{}' ({}): g1rt.rate_hz {} — this runtime plays skills at 25 Hz", s.name, s.contract.model, s.contract.rate_hz);
                }
                AnySkill::Onnx(s)
            }
            SkillBackend::Scripted => {
                if robot_mjcf.is_none() {
                    let rc: RobotConfig = rt_common::config::load_toml(&pipeline.sim.robot)?;
                    robot_mjcf = Some(rc.mjcf);
                }
                AnySkill::Scripted(Box::new(ScriptedSkill::new(sc, robot_mjcf.as_ref().expect("set"), robot_joints, q_init)?))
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

/// Lockstep: the objects the sim published for state `seq` (sent right after it).
fn objects_for(sub: &Sub<ObjectStates>, last: &mut Option<ObjectStates>, seq: u64, backoff: &mut Backoff) -> anyhow::Result<Option<ObjectStates>> {
    let t0 = std::time::Instant::now();
    loop {
        if let Some(o) = sub.latest()? {
            *last = Some(o);
        }
        if last.is_some_and(|o| o.header.source_seq >= seq) {
            backoff.reset();
            return Ok(*last);
        }
        if rt_common::signals::stop_requested() {
            return Ok(None);
        }
        if t0.elapsed() > INPUT_WAIT {
            bail!("lockstep: no ObjectStates for state {seq} on <run>/sim/objects after {} s: scripted skills need the sim's [scene] (tracked_bodies with bag, obstacle, table_b)", INPUT_WAIT.as_secs());
        }
        backoff.snooze();
    }
}

/// `[hit] sequence` resolved: (sim time ns, SET_SKILL control), in time order.
fn sequence_controls(hc: &HitConfig, names: &[String]) -> anyhow::Result<Vec<(u64, Control)>> {
    let mut v = Vec::new();
    for (t, n) in &hc.sequence {
        if !t.is_finite() || *t < 0.0 {
            bail!("[hit] sequence: time {t} must be ≥ 0");
        }
        let mut c = Control::zeroed();
        c.kind = control_kind::SET_SKILL;
        c.target_kind = service_kind::HIT;
        if n == "none" {
            c.args[1] = 1.0;
        } else {
            c.args[0] = names.iter().position(|s| s == n).with_context(|| format!("[hit] sequence: '{n}' is not one of the skills {names:?} (or \"none\")"))? as f64;
        }
        v.push(((t * 1e9).round() as u64, c));
    }
    v.sort_by_key(|(t, _)| *t);
    Ok(v)
}

struct Stats {
    gap_hist: Histogram<u64>,
    infer_hist: Histogram<u64>,
    steps: u64,
    chunks: u64,
    starved_steps: u64,
    hold_steps: u64,
    switches: u64,
    switch_to_first_chunk_ms: Vec<f64>,
    max_step_jump_rad: f64,
    /// Supervisor's SET_SKILL stamp → first q_ref published with the switch applied, ms.
    switch_to_output_ms: Vec<f64>,
    /// Largest |Δq_ref| from a switch until the new skill has faded in, rad.
    switch_max_step_jump_rad: f64,
    /// Pending: stamp of the SET_SKILL not yet reflected in an output.
    switch_sent_ns: Option<u64>,
    /// Steps of the switch window left after the first new chunk (None: not in a window;
    /// Some(u64::MAX): waiting for the first chunk).
    switch_window_left: Option<u64>,
    switch_blend_steps: u64,
    inference_errors: u64,
    last_error: Option<String>,
}

impl Stats {
    fn new() -> Self {
        Self {
            gap_hist: Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("bounds"),
            infer_hist: Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("bounds"),
            steps: 0,
            chunks: 0,
            starved_steps: 0,
            hold_steps: 0,
            switches: 0,
            switch_to_first_chunk_ms: Vec::new(),
            max_step_jump_rad: 0.0,
            switch_to_output_ms: Vec::new(),
            switch_max_step_jump_rad: 0.0,
            switch_sent_ns: None,
            switch_window_left: None,
            switch_blend_steps: 0,
            inference_errors: 0,
            last_error: None,
        }
    }
}

impl Stats {
    /// Bookkeeping after a q_ref publication at `now`: gap since the last one, switch latency.
    fn published(&mut self, now: u64, last_pub_ns: &mut u64) {
        if let Some(t) = self.switch_sent_ns.take() {
            self.switch_to_output_ms.push(now.saturating_sub(t) as f64 * 1e-6);
        }
        if *last_pub_ns > 0 {
            let _ = self.gap_hist.record((now - *last_pub_ns).max(1));
        }
        *last_pub_ns = now;
    }

    /// A chunk of the active skill was taken: the first after a switch starts the fade window.
    fn chunk_taken(&mut self, switch_at_ns: &mut Option<u64>) {
        self.chunks += 1;
        if let Some(t) = switch_at_ns.take() {
            self.switch_to_first_chunk_ms.push((monotonic_ns() - t) as f64 * 1e-6);
            self.switch_window_left = Some(self.switch_blend_steps + 1);
        }
    }
}

fn q_ms(h: &Histogram<u64>, q: f64) -> Option<f64> {
    if h.is_empty() {
        None
    } else {
        Some(h.value_at_quantile(q) as f64 * 1e-6)
    }
}

/// The process body; returns the report.
pub fn run(args: &ServiceArgs) -> anyhow::Result<serde_json::Value> {
    let pipeline = Pipeline::load(&args.pipeline)?;
    let hc = pipeline.hit.clone().context("the pipeline has no [hit] section")?;
    let run = args.run_id.as_str();
    let node = ipc::node(run, "hit")?;
    let mut status_pub = Pub::<ServiceStatus>::new(&node, &names::service_status(run), Qos::STATUS, args.epoch)?;
    status(&mut status_pub, service_state::STARTING, 0);
    let info_sub = Sub::<RobotInfo>::new(&node, &names::robot_info(run), Qos::LATCHED, 1)?;
    let info = ipc::wait_latched(&info_sub, ipc::ROBOT_INFO_WAIT, ipc::ROBOT_INFO_HINT)?;
    let n_robot = info.n_joints as usize;
    let robot_joints: Vec<String> = (0..n_robot).map(|i| info.joint_name(i).to_string()).collect();
    let mut skills = load_skills(&hc, &pipeline, &robot_joints, &info.q_init_rad[..n_robot])?;
    status(&mut status_pub, service_state::WARMING, 0);

    // Warm-up: one inference per ONNX skill on zero inputs (first-run allocations happen now).
    let (chunk_len, dim) = (skills[0].chunk(), skills[0].action_joints().len());
    let mut warm_ms = Vec::new();
    let mut buf = vec![0.0; chunk_len * dim];
    for s in skills.iter_mut() {
        if let AnySkill::Onnx(s) = s {
            let t0 = monotonic_ns();
            s.run(&mut buf)?;
            warm_ms.push((s.name.clone(), (monotonic_ns() - t0) as f64 * 1e-6));
        }
    }
    let action_index = skills[0].action_index().to_vec();
    let mask: Vec<bool> = match &skills[0] {
        AnySkill::Onnx(s) => s.contract.joint_mask.iter().map(|&m| m != 0).collect(),
        AnySkill::Scripted(_) => vec![true; dim],
    };
    // Cameras: those of the first ONNX skill (none for scripted-only pipelines).
    let first_onnx = skills.iter().find_map(|s| if let AnySkill::Onnx(o) = s { Some(o) } else { None });
    let (slot_camera, frame_limit, cams_rate_hz) = match (first_onnx, pipeline.cameras.as_ref()) {
        (Some(o), Some(cams)) => (o.contract.check_cameras(&cams.names, cams.width_px, cams.height_px)?, (cams.width_px * cams.height_px * 3) as usize + 4096, cams.rate_hz),
        _ => (Vec::new(), 4096, 25.0),
    };
    let any_scripted = skills.iter().any(|s| matches!(s, AnySkill::Scripted(_)));
    // Per skill: the arm gains it asks for while active (action order), published on /hit/gains.
    // Any backend: a learned skill imitates an expert that ran with these gains.
    let skill_gains: Vec<Option<Vec<(usize, f64, f64)>>> =
        hc.skills.iter().map(|sc| crate::scripted::arm_gains(sc, &robot_joints)).collect::<anyhow::Result<_>>()?;
    let skill_names: Vec<String> = skills.iter().map(|s| s.name().to_string()).collect();
    let sequence = sequence_controls(&hc, &skill_names)?;
    let mut seq_next = 0usize;
    let mut active: Option<usize> = match &hc.active {
        Some(n) => Some(skill_names.iter().position(|s| s == n).with_context(|| format!("[hit] active = '{n}' is not one of the skills {skill_names:?}"))?),
        None => None,
    };

    let control_sub = Sub::<Control>::new(&node, &names::control(run), Qos::STATUS, 16)?;
    let mut qref_pub = Pub::<MotionGoal>::new(&node, &names::hit_q_ref(run), Qos::POLICY, args.epoch)?;
    let mut gains_pub = Pub::<JointGains>::new(&node, &names::hit_gains(run), Qos::POLICY, args.epoch)?;
    let state_sub = Sub::<RobotState>::new(&node, &names::robot_state(run), Qos::STREAM, 64)?;
    let lockstep = pipeline.mode == Mode::Lockstep;

    // The hold pose: the sim's initial joint positions (action order) — no state flows before GO.
    let hold: Vec<f64> = action_index.iter().map(|&r| info.q_init_rad[r]).collect();
    let mut exec = Executor::new(
        ExecConfig { mode: hc.mode, chunk_len, dim, ensemble_k: hc.ensemble_k, blend_steps: hc.blend_steps, switch_blend_steps: hc.switch_blend_steps },
        &hold,
    );

    let mut stats = Stats::new();
    let mut out = vec![0.0; dim];
    let mut next = vec![0.0; dim];
    let mut prev_out: Option<Vec<f64>> = None;
    let mut last_pub_ns = 0u64;
    let mut last_step: Option<u64> = None;
    let mut switch_at_ns: Option<u64> = None;
    // Lockstep: a SET_SKILL stamped with a sim time (args[2] > 0, the task layer's) waiting for its step.
    let mut pending_switch: Option<(Control, u64)> = None;
    let mut stop_reason = "signal";

    // The active skill's gains first (the tracker reads them once the q_ref of the step is in).
    let publish_gains = |gains_pub: &mut Pub<JointGains>, step: u64, active: Option<usize>| -> anyhow::Result<()> {
        let gains = active.and_then(|a| skill_gains[a].as_ref());
        gains_pub.send_with(|g| {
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
        Ok(())
    };
    let publish = |qref_pub: &mut Pub<MotionGoal>, step: u64, out: &[f64], next: &[f64], cmd: [f64; 3]| -> anyhow::Result<()> {
        qref_pub.send_with(|g| {
            g.header.sim_time_ns = step * STEP_NS;
            g.n_joints = n_robot as u32;
            g.vx_m_s = cmd[0];
            g.vy_m_s = cmd[1];
            g.yaw_rate_rad_s = cmd[2];
            for (i, &r) in action_index.iter().enumerate() {
                if mask[i] && r < MAX_JOINTS {
                    g.q_ref_rad[r] = out[i];
                    g.dq_ref_rad_s[r] = (next[i] - out[i]) / (STEP_NS as f64 * 1e-9);
                    g.q_ref_mask[r] = 1;
                }
            }
        })?;
        Ok(())
    };

    let frames_info;
    if lockstep {
        // Inline inference at each query step; frames and state from this thread's subscribers.
        let mut inputs = Inputs::new(&node, run, slot_camera.clone(), frame_limit)?;
        let objects_sub = if any_scripted { Some(Sub::<ObjectStates>::new(&node, &names::sim_objects(run), Qos::POLICY, 16)?) } else { None };
        let mut last_objects: Option<ObjectStates> = None;
        let mut seen_switches = stats.switches;
        let mut cmd = [0.0f64; 3];
        status(&mut status_pub, service_state::READY, 0);
        let mut backoff = Backoff::new();
        'ls: loop {
            if rt_common::signals::stop_requested() {
                break;
            }
            if drain_control(&control_sub, &skill_names, &mut exec, last_step, &mut stats, &mut active, &mut switch_at_ns, Some(&mut pending_switch))? {
                stop_reason = "control_stop";
                break 'ls;
            }
            let mut progressed = false;
            while let Some(s) = state_sub.recv()? {
                progressed = true;
                if s.flags & state_flags::RESET != 0 {
                    last_step = None;
                }
                let k = s.header.sim_time_ns / STEP_NS;
                if last_step.is_some_and(|l| k <= l) {
                    if s.flags & state_flags::END != 0 {
                        stop_reason = "end_of_run";
                        break 'ls;
                    }
                    continue;
                }
                // A switch stamped for a sim time applies at the first step after it, whenever it arrived.
                if pending_switch.is_some_and(|(_, after_ns)| k * STEP_NS > after_ns) {
                    let (c, _) = pending_switch.take().expect("pending");
                    active = apply_switch(&c, &skill_names, &mut exec, k, &mut stats);
                    switch_at_ns = Some(monotonic_ns());
                }
                // `[hit] sequence`: at the first step at or after each entry's time.
                while seq_next < sequence.len() && k * STEP_NS >= sequence[seq_next].0 {
                    active = apply_switch(&sequence[seq_next].1, &skill_names, &mut exec, k, &mut stats);
                    switch_at_ns = Some(monotonic_ns());
                    seq_next += 1;
                }
                if stats.switches != seen_switches {
                    seen_switches = stats.switches;
                    cmd = [0.0; 3];
                    if let Some(AnySkill::Scripted(sk)) = active.map(|a| &mut skills[a]) {
                        sk.activate();
                    }
                }
                if active.is_none_or(|a| !matches!(skills[a], AnySkill::Scripted(_))) {
                    cmd = [0.0; 3];
                }
                if let Some(AnySkill::Scripted(sk)) = active.map(|a| &mut skills[a]) {
                    let Some(o) = objects_for(objects_sub.as_ref().expect("scripted"), &mut last_objects, s.header.seq, &mut backoff)? else { break 'ls };
                    let want = exec.wants_query(k, 0);
                    let t1 = monotonic_ns();
                    cmd = sk.step(k, &s, &o, if want { Some(&mut buf[..]) } else { None })?;
                    if want {
                        let _ = stats.infer_hist.record((monotonic_ns() - t1).max(1));
                        exec.push(k, &buf, k);
                        stats.chunk_taken(&mut switch_at_ns);
                    }
                } else if let Some(a) = active {
                    if exec.wants_query(k, 0) {
                        // The frame due at this step (the sim publishes frames before the state of their step).
                        let due_ns = cams_due_ns(s.header.sim_time_ns, cams_rate_hz);
                        let t0 = std::time::Instant::now();
                        let AnySkill::Onnx(skill) = &mut skills[a] else { unreachable!("scripted handled above") };
                        loop {
                            // Converts each newly arrived frame once, straight into the tensor.
                            inputs.fill(skill)?;
                            if inputs.frame_sim_ns.iter().all(|&t| t >= due_ns && t > 0) {
                                break;
                            }
                            if t0.elapsed() > INPUT_WAIT {
                                bail!("lockstep: no frame for sim time {:.3} s from cameras {:?} after {} s (newest: {:?} ns): is the sim rendering [cameras]?", due_ns as f64 * 1e-9, slot_camera, INPUT_WAIT.as_secs(), inputs.frame_sim_ns);
                            }
                            if rt_common::signals::stop_requested() {
                                break 'ls;
                            }
                            backoff.snooze();
                        }
                        backoff.reset();
                        skill.set_qpos(&s.q_rad);
                        let t1 = monotonic_ns();
                        skill.run(&mut buf)?;
                        let _ = stats.infer_hist.record((monotonic_ns() - t1).max(1));
                        exec.push(k, &buf, k);
                        stats.chunk_taken(&mut switch_at_ns);
                    }
                }
                step_out(&mut exec, k, &mut out, &mut next, &mut prev_out, &mut stats);
                publish_gains(&mut gains_pub, k, active)?;
                publish(&mut qref_pub, k, &out, &next, cmd)?;
                let now = monotonic_ns();
                stats.published(now, &mut last_pub_ns);
                last_step = Some(k);
                if s.flags & state_flags::END != 0 {
                    stop_reason = "end_of_run";
                    break 'ls;
                }
            }
            if !progressed {
                backoff.snooze();
            } else {
                backoff.reset();
            }
        }
        let (acc, rej) = inputs.frame_counts();
        let scripted: serde_json::Map<String, serde_json::Value> =
            skills.iter().filter_map(|s| if let AnySkill::Scripted(s) = s { Some((s.name.clone(), s.report())) } else { None }).collect();
        frames_info = serde_json::json!({"accepted_per_camera": acc, "rejected": rej, "converted": inputs.frames_used, "scripted": scripted});
    } else {
        // Realtime: inference thread + 25 Hz loop.
        let (q_tx, q_rx) = bounded::<Query>(1);
        let (d_tx, d_rx) = bounded::<Done>(2);
        let (pool_tx, pool_rx) = bounded::<Vec<f64>>(3);
        for _ in 0..2 {
            pool_tx.send(vec![0.0; chunk_len * dim]).expect("pool");
        }
        let stop = Arc::new(AtomicBool::new(false));
        let inputs_ready = Arc::new(AtomicBool::new(false));
        let th = {
            let stop = stop.clone();
            let ready = inputs_ready.clone();
            let run = run.to_string();
            let slot_camera = slot_camera.clone();
            std::thread::Builder::new()
                .name("hit-inference".into())
                .spawn(move || inference_thread(run, skills, slot_camera, frame_limit, any_scripted, q_rx, d_tx, pool_rx, stop, ready))
                .context("spawning the inference thread")?
        };
        // Warm = models loaded and run once (above). Frames and state only flow after GO: until
        // the inference thread has both, no query is made and q_ref holds the start pose.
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
        status(&mut status_pub, service_state::READY, 0);
        let mut busy = false;
        let mut latency_steps = 1u64;
        let mut clock = Periodic::new(STEP_NS, monotonic_ns() + STEP_NS);
        let mut beat = monotonic_ns();
        let mut running = false;
        let mut rt_cmd = [0.0f64; 3];
        let mut seen_switches = stats.switches;
        'rt: loop {
            clock.wait();
            if rt_common::signals::stop_requested() || th.is_finished() {
                break;
            }
            if drain_control(&control_sub, &skill_names, &mut exec, last_step, &mut stats, &mut active, &mut switch_at_ns, None)? {
                stop_reason = "control_stop";
                break 'rt;
            }
            let mut sim_ns = None;
            let mut ended = false;
            while let Some(s) = state_sub.recv()? {
                if s.flags & state_flags::END != 0 {
                    ended = true;
                }
                sim_ns = Some(s.header.sim_time_ns);
            }
            if ended {
                stop_reason = "end_of_run";
                break;
            }
            if let Some(t) = sim_ns {
                while seq_next < sequence.len() && t / STEP_NS * STEP_NS >= sequence[seq_next].0 {
                    let k = last_step.map_or(0, |k| k + 1);
                    active = apply_switch(&sequence[seq_next].1, &skill_names, &mut exec, k, &mut stats);
                    switch_at_ns = Some(monotonic_ns());
                    seq_next += 1;
                }
            }
            if stats.switches != seen_switches {
                seen_switches = stats.switches;
                rt_cmd = [0.0; 3];
            }
            // Chunks that arrived (a chunk of a skill no longer active is dropped).
            while let Ok(d) = d_rx.try_recv() {
                busy = false;
                if let Some(e) = &d.error {
                    stats.inference_errors += 1;
                    stats.last_error = Some(e.clone());
                } else if Some(d.skill) == active {
                    rt_cmd = d.command;
                    let now_step = last_step.map_or(d.query_step, |k| k + 1).max(d.query_step);
                    exec.push(d.query_step, &d.buf, now_step);
                    let _ = stats.infer_hist.record(d.inference_ns.max(1));
                    latency_steps = d.inference_ns.div_ceil(STEP_NS);
                    stats.chunk_taken(&mut switch_at_ns);
                }
                let _ = pool_tx.try_send(d.buf);
            }
            let Some(sim_ns) = sim_ns.or(last_step.map(|k| (k + 1) * STEP_NS)) else { continue };
            let k = (sim_ns / STEP_NS).max(last_step.map_or(0, |l| l + 1));
            if let Some(a) = active {
                if !busy && inputs_ready.load(Ordering::Acquire) && exec.wants_query(k, latency_steps) && q_tx.try_send(Query { skill: a, activation: seen_switches }).is_ok() {
                    busy = true;
                }
            }
            if active.is_none() {
                rt_cmd = [0.0; 3];
            }
            step_out(&mut exec, k, &mut out, &mut next, &mut prev_out, &mut stats);
            publish_gains(&mut gains_pub, k, active)?;
            publish(&mut qref_pub, k, &out, &next, rt_cmd)?;
            let now = monotonic_ns();
            stats.published(now, &mut last_pub_ns);
            last_step = Some(k);
            if !running {
                running = true;
                status(&mut status_pub, service_state::RUNNING, stats.steps);
            }
            if now - beat > 500_000_000 {
                beat = now;
                status(&mut status_pub, service_state::RUNNING, stats.steps);
            }
        }
        rt_common::time::sched_other();
        stop.store(true, Ordering::Release);
        drop(q_tx);
        let mut inputs_report = th.join().map_err(|_| anyhow::anyhow!("the inference thread panicked"))?;
        inputs_report["sched"] = serde_json::json!(sched);
        inputs_report["deadline_misses"] = serde_json::json!(clock.misses);
        frames_info = inputs_report;
    }
    status(&mut status_pub, service_state::STOPPING, stats.steps);
    Ok(serde_json::json!({
        "mode": pipeline.mode.as_str(),
        "chunk_mode": hc.mode,
        "skills": skill_names,
        "active": active.map(|a| skill_names[a].clone()),
        "warmup_ms": warm_ms,
        "steps": stats.steps,
        "chunks": stats.chunks,
        "hold_steps": stats.hold_steps,
        "starved_steps": stats.starved_steps,
        "switches": stats.switches,
        "switch_to_first_chunk_ms": stats.switch_to_first_chunk_ms,
        "switch_to_output_ms": stats.switch_to_output_ms,
        "switch_max_step_jump_rad": stats.switch_max_step_jump_rad,
        "inference_ms_p50": q_ms(&stats.infer_hist, 0.5),
        "inference_ms_p99": q_ms(&stats.infer_hist, 0.99),
        "inference_ms_max": if stats.infer_hist.is_empty() { None } else { Some(stats.infer_hist.max() as f64 * 1e-6) },
        "inference_errors": stats.inference_errors,
        "last_inference_error": stats.last_error,
        "q_ref_gap_ms_p50": q_ms(&stats.gap_hist, 0.5),
        "q_ref_gap_ms_p99": q_ms(&stats.gap_hist, 0.99),
        "q_ref_gap_ms_max": if stats.gap_hist.is_empty() { None } else { Some(stats.gap_hist.max() as f64 * 1e-6) },
        "max_step_jump_rad": stats.max_step_jump_rad,
        "inputs": frames_info,
        "stop_reason": stop_reason,
    }))
}

/// Sim time of the newest frame due at or before `sim_ns` at `rate_hz`.
pub fn cams_due_ns(sim_ns: u64, rate_hz: f64) -> u64 {
    let period = (1e9 / rate_hz).round() as u64;
    sim_ns / period * period
}

/// Handles waiting control messages: STOP (returns true) and SET_SKILL (at the next output step; in
/// lockstep one with `args[2]` = a sim time in s > 0 goes to `pending` and applies at the first step after
/// that time, so the task layer's switches are deterministic).
#[allow(clippy::too_many_arguments)]
fn drain_control(
    control_sub: &Sub<Control>,
    skill_names: &[String],
    exec: &mut Executor,
    last_step: Option<u64>,
    stats: &mut Stats,
    active: &mut Option<usize>,
    switch_at_ns: &mut Option<u64>,
    mut pending: Option<&mut Option<(Control, u64)>>,
) -> anyhow::Result<bool> {
    while let Some(c) = control_sub.recv()? {
        if c.kind == control_kind::STOP && (c.target_kind == u32::MAX || c.target_kind == service_kind::HIT) {
            return Ok(true);
        }
        if c.kind == control_kind::SET_SKILL && c.target_kind == service_kind::HIT {
            if let Some(p) = pending.as_deref_mut().filter(|_| c.args[2] > 0.0) {
                *p = Some((c, (c.args[2] * 1e9).round() as u64));
                continue;
            }
            let k = last_step.map_or(0, |k| k + 1);
            *active = apply_switch(&c, skill_names, exec, k, stats);
            *switch_at_ns = Some(monotonic_ns());
        }
    }
    Ok(false)
}

fn apply_switch(c: &Control, names: &[String], exec: &mut Executor, step: u64, stats: &mut Stats) -> Option<usize> {
    stats.switches += 1;
    stats.switch_sent_ns = Some(if c.header.wall_time_ns > 0 { c.header.wall_time_ns } else { monotonic_ns() });
    stats.switch_window_left = Some(u64::MAX);
    stats.switch_blend_steps = exec.config().switch_blend_steps as u64;
    exec.switch_skill(step);
    if c.args[1] != 0.0 {
        return None;
    }
    let i = c.args[0];
    if i >= 0.0 && (i as usize) < names.len() {
        Some(i as usize)
    } else {
        None
    }
}

fn step_out(exec: &mut Executor, k: u64, out: &mut [f64], next: &mut [f64], prev: &mut Option<Vec<f64>>, stats: &mut Stats) {
    match exec.output(k, out) {
        Source::Hold => stats.hold_steps += 1,
        Source::Starved => stats.starved_steps += 1,
        Source::Chunk { .. } => {}
    }
    exec.eval(k + 1, next);
    if let Some(p) = prev.as_mut() {
        let j = p.iter().zip(out.iter()).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        stats.max_step_jump_rad = stats.max_step_jump_rad.max(j);
        if let Some(left) = stats.switch_window_left {
            stats.switch_max_step_jump_rad = stats.switch_max_step_jump_rad.max(j);
            stats.switch_window_left = match left {
                u64::MAX => Some(u64::MAX),
                0 | 1 => None,
                n => Some(n - 1),
            };
        }
        p.copy_from_slice(out);
    } else {
        *prev = Some(out.to_vec());
    }
    stats.steps += 1;
}

#[allow(clippy::too_many_arguments)]
fn inference_thread(
    run: String,
    mut skills: Vec<AnySkill>,
    slot_camera: Vec<usize>,
    frame_limit: usize,
    any_scripted: bool,
    q_rx: Receiver<Query>,
    d_tx: Sender<Done>,
    pool_rx: Receiver<Vec<f64>>,
    stop: Arc<AtomicBool>,
    ready: Arc<AtomicBool>,
) -> serde_json::Value {
    let body = || -> anyhow::Result<serde_json::Value> {
        let node = ipc::node(&run, "hit-inference")?;
        let mut inputs = Inputs::new(&node, &run, slot_camera, frame_limit)?;
        let objects_sub = if any_scripted { Some(Sub::<ObjectStates>::new(&node, &names::sim_objects(run.as_str()), Qos::POLICY, 16)?) } else { None };
        let mut objects: Option<ObjectStates> = None;
        let mut activation: Vec<Option<u64>> = vec![None; skills.len()];
        let onnx0 = skills.iter().position(|s| matches!(s, AnySkill::Onnx(_)));
        // Drains frames (into the first ONNX skill's tensor) and the state.
        let drain = |skills: &mut Vec<AnySkill>, inputs: &mut Inputs| -> anyhow::Result<()> {
            match onnx0.map(|i| &mut skills[i]) {
                Some(AnySkill::Onnx(s)) => {
                    inputs.fill(s)?;
                }
                _ => {
                    inputs.poll_state()?;
                }
            }
            Ok(())
        };
        // Inputs received: one frame per camera and a state (and objects for scripted skills).
        while !stop.load(Ordering::Acquire) {
            drain(&mut skills, &mut inputs)?;
            if let Some(o) = objects_sub.as_ref().map(|s| s.latest()).transpose()?.flatten() {
                objects = Some(o);
            }
            if inputs.have_frames_since() && inputs.last_state.is_some() && (objects_sub.is_none() || objects.is_some()) {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        ready.store(true, Ordering::Release);
        loop {
            let q = match q_rx.recv_timeout(Duration::from_millis(100)) {
                Ok(q) => q,
                Err(crossbeam_channel::RecvTimeoutError::Timeout) => {
                    if stop.load(Ordering::Acquire) {
                        break;
                    }
                    // Keep the frame queues drained while idle.
                    drain(&mut skills, &mut inputs)?;
                    continue;
                }
                Err(_) => break,
            };
            let Ok(mut buf) = pool_rx.try_recv() else { continue };
            let t0 = monotonic_ns();
            let mut command = [0.0; 3];
            let (query_step, error) = match &mut skills[q.skill] {
                AnySkill::Onnx(skill) => match inputs.fill(skill) {
                    Ok(Some(sim_ns)) => match skill.run(&mut buf) {
                        Ok(()) => (sim_ns / STEP_NS, None),
                        Err(e) => (sim_ns / STEP_NS, Some(e.to_string())),
                    },
                    Ok(None) => (0, Some("no robot state".into())),
                    Err(e) => (0, Some(format!("{e:#}"))),
                },
                AnySkill::Scripted(sk) => {
                    if activation[q.skill] != Some(q.activation) {
                        activation[q.skill] = Some(q.activation);
                        sk.activate();
                    }
                    if let Some(o) = objects_sub.as_ref().map(|s| s.latest()).transpose()?.flatten() {
                        objects = Some(o);
                    }
                    inputs.poll_state()?;
                    match (inputs.last_state, objects) {
                        (Some(s), Some(o)) => {
                            let k = s.header.sim_time_ns / STEP_NS;
                            match sk.step(k, &s, &o, Some(&mut buf[..])) {
                                Ok(c) => {
                                    command = c;
                                    (k, None)
                                }
                                Err(e) => (k, Some(format!("{e:#}"))),
                            }
                        }
                        _ => (0, Some("no robot state or objects".into())),
                    }
                }
            };
            let inference_ns = monotonic_ns() - t0;
            if d_tx.send(Done { skill: q.skill, query_step, buf, inference_ns, error, command }).is_err() {
                break;
            }
        }
        let (acc, rej) = inputs.frame_counts();
        let scripted: serde_json::Map<String, serde_json::Value> =
            skills.iter().filter_map(|s| if let AnySkill::Scripted(s) = s { Some((s.name.clone(), s.report())) } else { None }).collect();
        Ok(serde_json::json!({"accepted_per_camera": acc, "rejected": rej, "converted": inputs.frames_used, "scripted": scripted}))
    };
    match body() {
        Ok(v) => v,
        Err(e) => serde_json::json!({"error": format!("{e:#}")}),
    }
}
