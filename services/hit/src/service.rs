//! The `hit` process: loads every skill of `[hit] skills` (contract checked against the robot and
//! the cameras), warms each up, then plays q_ref at 25 Hz on `/hit/q_ref` for the tracker.
//!
//! Realtime: an inference thread (normal priority) computes chunks from the newest frames and joint
//! state while the 25 Hz loop (absolute deadlines, SCHED_FIFO where permitted) keeps playing the
//! chunk in hand — slow inference never starves the tracker. Lockstep: inference runs inline at
//! the step it is queried (deterministic runs), and the tracker waits for each step's q_ref.

use crate::executor::{ExecConfig, Executor, Source};
use crate::frames::frame_into_chw;
use crate::skill::OnnxSkill;
use anyhow::{bail, Context};
use crossbeam_channel::{bounded, Receiver, Sender};
use hdrhistogram::Histogram;
use rt_common::config::{HitConfig, Mode, Pipeline};
use rt_common::frames::FrameSub;
use rt_common::ipc::{self, Pub, Qos, Sub};
use rt_common::time::{monotonic_ns, Backoff, Periodic};
use rt_common::ServiceArgs;
use shared_types::{control_kind, names, service_kind, service_state, state_flags, Control, MotionGoal, RobotInfo, RobotState, ServiceStatus, MAX_JOINTS};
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
}

struct Done {
    skill: usize,
    query_step: u64,
    buf: Vec<f64>,
    inference_ns: u64,
    error: Option<String>,
}

/// Loads and checks every skill.
pub fn load_skills(hc: &HitConfig, pipeline: &Pipeline, robot_joints: &[String]) -> anyhow::Result<Vec<OnnxSkill>> {
    let cams = pipeline.cameras.as_ref().context("[hit] needs [cameras]: the skills take camera images (add a [cameras] section to the pipeline)")?;
    if !cams.enabled {
        bail!("[hit] needs the cameras, but [cameras] enabled = false");
    }
    if hc.skills.is_empty() {
        bail!("[hit] skills is empty: name at least one skill model");
    }
    let mut skills: Vec<OnnxSkill> = Vec::new();
    for sc in &hc.skills {
        let s = OnnxSkill::load(&sc.name, &sc.model, hc.intra_threads as usize, robot_joints, &cams.names, (cams.width_px, cams.height_px))?;
        if let Some(first) = skills.first() {
            if s.contract.action_joints != first.contract.action_joints || s.contract.chunk != first.contract.chunk {
                bail!(
                    "skill '{}' ({}) drives joints {:?} with chunk {}, skill '{}' drives {:?} with chunk {}: every skill of one pipeline must share action joints and chunk length",
                    s.name, s.contract.model, s.contract.action_joints, s.contract.chunk, first.name, first.contract.action_joints, first.contract.chunk
                );
            }
        }
        if (s.contract.rate_hz - 1e9 / STEP_NS as f64).abs() > 1e-6 {
            bail!("skill '{}' ({}): g1rt.rate_hz {} — this runtime plays skills at 25 Hz", s.name, s.contract.model, s.contract.rate_hz);
        }
        skills.push(s);
    }
    Ok(skills)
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
    let info = rt_tracker::service::wait_robot_info(&info_sub, &names::robot_info(run), Duration::from_secs(20))?;
    let n_robot = info.n_joints as usize;
    let robot_joints: Vec<String> = (0..n_robot).map(|i| info.joint_name(i).to_string()).collect();
    let mut skills = load_skills(&hc, &pipeline, &robot_joints)?;
    let cams = pipeline.cameras.clone().expect("checked");
    status(&mut status_pub, service_state::WARMING, 0);

    // Warm-up: one inference per skill on zero inputs (first-run allocations happen now).
    let c0 = skills[0].contract.clone();
    let (chunk_len, dim) = (c0.chunk, c0.action_joints.len());
    let mut warm_ms = Vec::new();
    let mut buf = vec![0.0; chunk_len * dim];
    for s in skills.iter_mut() {
        let t0 = monotonic_ns();
        s.run(&mut buf)?;
        warm_ms.push((s.name.clone(), (monotonic_ns() - t0) as f64 * 1e-6));
    }
    let action_index = skills[0].action_index.clone();
    let mask: Vec<bool> = c0.joint_mask.iter().map(|&m| m != 0).collect();
    let slot_camera = c0.check_cameras(&cams.names, cams.width_px, cams.height_px)?;
    let frame_limit = (cams.width_px * cams.height_px * 3) as usize + 4096;
    let skill_names: Vec<String> = skills.iter().map(|s| s.name.clone()).collect();
    let mut active: Option<usize> = match &hc.active {
        Some(n) => Some(skill_names.iter().position(|s| s == n).with_context(|| format!("[hit] active = '{n}' is not one of the skills {skill_names:?}"))?),
        None => None,
    };

    let control_sub = Sub::<Control>::new(&node, &names::control(run), Qos::STATUS, 16)?;
    let mut qref_pub = Pub::<MotionGoal>::new(&node, &names::hit_q_ref(run), Qos::POLICY, args.epoch)?;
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

    let publish = |qref_pub: &mut Pub<MotionGoal>, step: u64, out: &[f64], next: &[f64]| -> anyhow::Result<()> {
        qref_pub.send_with(|g| {
            g.header.sim_time_ns = step * STEP_NS;
            g.n_joints = n_robot as u32;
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
                if let Some(a) = active {
                    if exec.wants_query(k, 0) {
                        // The frame due at this step (the sim publishes frames before the state of their step).
                        let due_ns = cams_due_ns(s.header.sim_time_ns, cams.rate_hz);
                        let t0 = std::time::Instant::now();
                        let skill = &mut skills[a];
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
                publish(&mut qref_pub, k, &out, &next)?;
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
        frames_info = serde_json::json!({"accepted_per_camera": acc, "rejected": rej, "converted": inputs.frames_used});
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
                .spawn(move || inference_thread(run, skills, slot_camera, frame_limit, q_rx, d_tx, pool_rx, stop, ready))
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
            // Chunks that arrived (a chunk of a skill no longer active is dropped).
            while let Ok(d) = d_rx.try_recv() {
                busy = false;
                if let Some(e) = &d.error {
                    stats.inference_errors += 1;
                    stats.last_error = Some(e.clone());
                } else if Some(d.skill) == active {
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
                if !busy && inputs_ready.load(Ordering::Acquire) && exec.wants_query(k, latency_steps) && q_tx.try_send(Query { skill: a }).is_ok() {
                    busy = true;
                }
            }
            step_out(&mut exec, k, &mut out, &mut next, &mut prev_out, &mut stats);
            publish(&mut qref_pub, k, &out, &next)?;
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
    pending: Option<&mut Option<(Control, u64)>>,
) -> anyhow::Result<bool> {
    let mut pending = pending;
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
    mut skills: Vec<OnnxSkill>,
    slot_camera: Vec<usize>,
    frame_limit: usize,
    q_rx: Receiver<Query>,
    d_tx: Sender<Done>,
    pool_rx: Receiver<Vec<f64>>,
    stop: Arc<AtomicBool>,
    ready: Arc<AtomicBool>,
) -> serde_json::Value {
    let body = || -> anyhow::Result<serde_json::Value> {
        let node = ipc::node(&run, "hit-inference")?;
        let mut inputs = Inputs::new(&node, &run, slot_camera, frame_limit)?;
        // Inputs received: one frame per camera and a state (converted into skill 0's tensor).
        while !stop.load(Ordering::Acquire) {
            inputs.fill(&mut skills[0])?;
            if inputs.have_frames_since() && inputs.last_state.is_some() {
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
                    inputs.fill(&mut skills[0])?;
                    continue;
                }
                Err(_) => break,
            };
            let Ok(mut buf) = pool_rx.try_recv() else { continue };
            let skill = &mut skills[q.skill];
            let t0 = monotonic_ns();
            let (query_step, error) = match inputs.fill(skill) {
                Ok(Some(sim_ns)) => match skill.run(&mut buf) {
                    Ok(()) => (sim_ns / STEP_NS, None),
                    Err(e) => (sim_ns / STEP_NS, Some(e.to_string())),
                },
                Ok(None) => (0, Some("no robot state".into())),
                Err(e) => (0, Some(format!("{e:#}"))),
            };
            let inference_ns = monotonic_ns() - t0;
            if d_tx.send(Done { skill: q.skill, query_step, buf, inference_ns, error }).is_err() {
                break;
            }
        }
        let (acc, rej) = inputs.frame_counts();
        Ok(serde_json::json!({"accepted_per_camera": acc, "rejected": rej, "converted": inputs.frames_used}))
    };
    match body() {
        Ok(v) => v,
        Err(e) => serde_json::json!({"error": format!("{e:#}")}),
    }
}
