//! The top layer, hosted by the supervisor (pipelines with `[task]`): the VLM planner turns the task
//! sentence and a head-camera image into a plan; the skill selector makes each step's skill active in
//! the skill layer (SET_SKILL to `hit`); the monitor checks at `monitor_rate_hz` on frames sampled
//! evenly from the last `window_s` of the camera stream whether the step is done; `failed` verdicts and
//! step timeouts replan from the current image (bounded). Every plan, prompt, reply, verdict (with its
//! latency), step start/end and replan is an event on `/supervisor/events` (sent to the supervisor's
//! log over [`TaskThreads::rx`]).
//!
//! Two threads, each with its own iceoryx2 node: the frame grabber keeps a ring of the last frames of
//! one camera (so a slow VLM reply loses no frames), the task thread runs planner, monitor and selector.
//! Lockstep: the sim waits at every TASK_TICK state (one per monitor period) until this thread acks it,
//! so each decision is taken on exactly that state and the same seed gives the same run, whatever the
//! backends' latency; the skill switch is stamped with the tick's sim time and the skill layer applies
//! it at the first step after it. Realtime: nobody waits; checks follow the wall clock.

use rt_common::config::Mode;
use rt_common::frames::FrameSub;
use rt_common::ipc::{self, Pub, Sub};
use rt_common::time::monotonic_ns;
use rt_common::topics;
use rt_pipeline::Pipeline;
use rt_top_config::{FinalCheckSkill, TaskConfig, TopConfig};
use rt_vlm::checks::{Conditions, SkillChecks, Truth, World};
use rt_vlm::oracle::OracleWorld;
use rt_vlm::plan::{Facts, State};
use rt_vlm::selector::{failure_layer, Action, Selector, SelectorConfig};
use rt_vlm::skills::Literal;
use rt_vlm::{ask_verdict, make_backend, FrameRing, Jpeg, Library, OracleBackend, Planner, VlmBackend, VlmConfig};
use serde_json::{json, Value};
use shared_types::{state_flags, Control, ControlKind, Payload, RobotState, ServiceKind, TaskAck};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::{Arc, Mutex};

/// Everything the task layer needs, resolved and checked before any process starts.
pub struct TaskSetup {
    /// The pipeline's `[task]`.
    pub cfg: TaskConfig,
    /// `task.vlm_config` with the pipeline's overrides applied.
    pub vlm: VlmConfig,
    /// The skill library the planner plans over.
    pub library: Arc<Library>,
    /// Scene facts for the oracle planner (`task.facts`).
    pub facts: Option<Facts>,
    /// Planner backend name (`openai` | `gemini` | `oracle`).
    pub planner_backend: String,
    /// Monitor backend name (`openai` | `gemini` | `oracle`).
    pub monitor_backend: String,
    /// Privileged ground-truth checks per skill.
    pub checks: SkillChecks,
    /// The selector's confirmations, step timeout and replanning limits.
    pub selector: SelectorConfig,
    /// Monitor checks per second (of sim time in lockstep, of wall time in realtime).
    pub rate_hz: f64,
    /// `[hit] skills` names in order (SET_SKILL sends the index); empty without a skill layer.
    pub hit_skills: Vec<String>,
    /// The pipeline renders head cameras (the monitor gets frames).
    pub cameras: bool,
    /// Lockstep (the task gate) or realtime.
    pub mode: Mode,
}

impl TaskSetup {
    /// Loads the library and facts of the top layer's settings `top` (the pipeline's `[task]` merged with
    /// its VLM file when the pipeline was resolved) and checks that every plan skill maps to a skill of
    /// the skill layer and every condition parses.
    pub fn new(p: &Pipeline, top: &TopConfig) -> anyhow::Result<TaskSetup> {
        let (cfg, vlm) = (top.task.clone(), top.vlm.clone());
        if cfg.sentence.trim().is_empty() {
            anyhow::bail!("task: no task sentence: give one with `scripts/start {} --task \"…\"` (or task.sentence)", p.name);
        }
        let library = Arc::new(Library::load(Path::new(&vlm.planner.library))?);
        let facts = cfg.facts.as_ref().map(|f| Facts::load(f).map_err(|e| anyhow::anyhow!(e))).transpose()?;
        let planner_backend = vlm.planner.backend.clone();
        let monitor_backend = vlm.monitor.backend.clone();
        if planner_backend == "oracle" && facts.is_none() {
            anyhow::bail!("task: the oracle planner needs scene facts: set task.facts to a facts file (types, init, goal)");
        }
        let conditions = Conditions::parse(&cfg.conditions)?;
        let checks = SkillChecks::new(conditions, cfg.done_when.clone(), cfg.failed_when.clone(), cfg.atoms.clone())?;
        for g in &cfg.goal {
            if !checks.conditions.contains(g) {
                anyhow::bail!("task.goal: `{g}` is not a condition of [task.conditions] ({})", checks.conditions.names().join(", "));
            }
        }
        if monitor_backend == "oracle" {
            for s in library.names() {
                if !checks.has_skill(s) {
                    anyhow::bail!("task: the oracle monitor answers from [task.done_when]; skill `{s}` of the library has no entry there");
                }
            }
            if cfg.final_checks > 0 && cfg.goal.is_empty() {
                anyhow::bail!(
                    "task.final_checks = {}: the oracle monitor answers the final check from task.goal, which is empty",
                    cfg.final_checks
                );
            }
        }
        for a in cfg.atoms.keys() {
            Literal::parse(a).map_err(|e| anyhow::anyhow!("task.atoms: {e}"))?;
        }
        let hit_skills: Vec<String> = p.hit.as_ref().map(|h| h.skills.iter().map(|s| s.name.clone()).collect()).unwrap_or_default();
        if !hit_skills.is_empty() {
            for s in library.names() {
                let target = cfg.skill_map.get(s).map(String::as_str).unwrap_or(s);
                if !hit_skills.iter().any(|h| h == target) {
                    anyhow::bail!(
                        "task: plan skill `{s}` runs the skill layer's `{target}`, which [hit] skills does not have ({}); map it with task.skill_map.{s} = \"…\"",
                        hit_skills.join(", ")
                    );
                }
            }
        }
        let selector = SelectorConfig {
            confirmations: vlm.monitor.confirmations,
            step_timeout_s: vlm.monitor.step_timeout_s,
            max_replans: cfg.max_replans,
            use_failed: cfg.use_failed_verdict,
            final_checks: cfg.final_checks,
        };
        Ok(TaskSetup {
            rate_hz: vlm.monitor.rate_hz,
            cfg,
            vlm,
            library,
            facts,
            planner_backend,
            monitor_backend,
            checks,
            selector,
            hit_skills,
            cameras: p.cameras.as_ref().is_some_and(|c| c.enabled),
            mode: p.mode,
        })
    }
}

/// The monitor's "skill" name of the final check (events, the oracle's expectations).
const FINAL_CHECK: &str = "final_check";

/// What the task thread tells the supervisor's loop.
pub enum TaskMsg {
    /// A machine event for /supervisor/events.
    Event(Value),
    /// A human line.
    Info(String),
}

/// An RGB8 frame copied out of shared memory.
pub struct RgbFrame {
    /// Width, pixels.
    pub width_px: u32,
    /// Height, pixels.
    pub height_px: u32,
    /// Rows of `width_px` × 3 bytes, no padding.
    pub rgb: Vec<u8>,
}

type Ring = Arc<Mutex<FrameRing<Arc<RgbFrame>>>>;

/// The two threads of the task layer.
pub struct TaskThreads {
    /// What the task thread says (events, human lines), for the supervisor's log.
    pub rx: Receiver<TaskMsg>,
    stop: Arc<AtomicBool>,
    resend: Arc<AtomicBool>,
    task: std::thread::JoinHandle<Value>,
    grab: Option<std::thread::JoinHandle<()>>,
}

impl TaskThreads {
    /// Starts both threads and returns once their ports exist (before GO: the sim's first task gate
    /// must see the ack publisher).
    pub fn spawn(setup: TaskSetup, run: &str) -> anyhow::Result<TaskThreads> {
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = channel();
        let horizon_s = setup.vlm.monitor.window_s + 1.0;
        let ring: Ring = Arc::new(Mutex::new(FrameRing::new(horizon_s)));
        let newest = Arc::new(AtomicU64::new(0));
        let (ready_tx, ready_rx) = channel::<Result<(), String>>();
        let grab = if setup.cameras {
            let (run, ring, newest, stop, ready) = (run.to_string(), ring.clone(), newest.clone(), stop.clone(), ready_tx.clone());
            let cam = setup.cfg.camera;
            Some(std::thread::Builder::new().name("task-frames".into()).spawn(move || grab_frames(&run, cam, ring, newest, stop, ready))?)
        } else {
            None
        };
        let resend = Arc::new(AtomicBool::new(false));
        let (run_s, stop_t, resend_t) = (run.to_string(), stop.clone(), resend.clone());
        let task = std::thread::Builder::new().name("task".into()).spawn(move || {
            let mut t = match Task::new(setup, &run_s, tx.clone(), ring, newest) {
                Ok(t) => {
                    let _ = ready_tx.send(Ok(()));
                    t
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(format!("{e:#}")));
                    return json!({"error": format!("{e:#}")});
                }
            };
            t.run(&stop_t, &resend_t)
        })?;
        let waiting = if grab.is_some() { 2 } else { 1 };
        for _ in 0..waiting {
            match ready_rx.recv_timeout(std::time::Duration::from_secs(30)) {
                Ok(Ok(())) => {}
                Ok(Err(e)) => anyhow::bail!("task layer: {e}"),
                Err(_) => anyhow::bail!("task layer: its threads did not start within 30 s"),
            }
        }
        Ok(TaskThreads { rx, stop, resend, task, grab })
    }

    /// The skill layer restarted (or was swapped): send it the active step's skill again.
    pub fn resend_skill(&self) {
        self.resend.store(true, Ordering::SeqCst);
    }

    /// Stops both threads; returns the channel (with what they said last) and the summary's `task`.
    pub fn finish_with_rx(self) -> (Receiver<TaskMsg>, Value) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(g) = self.grab {
            let _ = g.join();
        }
        let v = self.task.join().unwrap_or_else(|_| json!({"error": "the task thread panicked"}));
        (self.rx, v)
    }
}

fn grab_frames(run: &str, camera: u32, ring: Ring, newest: Arc<AtomicU64>, stop: Arc<AtomicBool>, ready: Sender<Result<(), String>>) {
    let setup = || -> anyhow::Result<(ipc::RtNode, FrameSub)> {
        let node = ipc::node(run, "supervisor-frames")?;
        let sub = topics::CAMERA.subscriber(&node, run, camera, topics::CAMERA.qos().max_buffer, 64 << 20)?;
        Ok((node, sub))
    };
    let (_node, mut sub) = match setup() {
        Ok(x) => {
            let _ = ready.send(Ok(()));
            x
        }
        Err(e) => {
            let _ = ready.send(Err(format!("frame grabber: {e:#}")));
            return;
        }
    };
    while !stop.load(Ordering::Relaxed) {
        let got = sub.recv_with(|h, data| {
            if h.encoding != shared_types::frame::encoding::RGB8 {
                return None;
            }
            let (w, hpx, stride) = (h.width_px as usize, h.height_px as usize, h.stride_bytes as usize);
            let mut rgb = Vec::with_capacity(w * hpx * 3);
            for row in 0..hpx {
                rgb.extend_from_slice(&data[row * stride..row * stride + w * 3]);
            }
            Some((h.header.sim_time_ns, RgbFrame { width_px: h.width_px, height_px: h.height_px, rgb }))
        });
        match got {
            Ok(Some(Some((stamp_ns, f)))) => {
                ring.lock().unwrap_or_else(|p| p.into_inner()).push(stamp_ns, Arc::new(f));
                newest.fetch_max(stamp_ns, Ordering::SeqCst);
            }
            Ok(Some(None)) => {}
            Ok(None) | Err(_) => std::thread::sleep(std::time::Duration::from_millis(2)),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// Before `start_after_s`.
    Waiting,
    /// Planning, running steps, checking them.
    Running,
    /// A replan waits for the scene to settle (`task.replan_settle_s`): the skill is off, no checks;
    /// the planner is asked at this sim time.
    Settling(f64),
    /// Task over at this sim time.
    Done(f64),
}

struct Task {
    s: TaskSetup,
    tx: Sender<TaskMsg>,
    ring: Ring,
    newest_frame_ns: Arc<AtomicU64>,
    planner: Planner,
    monitor: Arc<dyn VlmBackend>,
    oracle_monitor: Option<Arc<OracleBackend>>,
    oracle_planner: Option<Arc<OracleBackend>>,
    sel: Selector,
    phase: Phase,
    _node: ipc::RtNode,
    state_sub: Sub<RobotState>,
    objects_sub: Sub<shared_types::ObjectStates>,
    ack: Pub<TaskAck>,
    control: Pub<Control>,
    world: Option<World>,
    world_checked: bool,
    emitted_ends: usize,
    /// Per ended step (records order): the conditions of `[task.conditions]` that held when it ended.
    step_facts: Vec<Vec<String>>,
    monitor_ms: Vec<f64>,
    plan_ms: Vec<f64>,
    verdict_errors: u32,
    disagreements: u32,
    stop_sent: bool,
    reason: String,
    error: Option<String>,
}

fn oracle(s: &TaskSetup, premature: bool) -> Arc<OracleBackend> {
    let o = OracleBackend::new((*s.library).clone(), s.facts.clone(), s.vlm.planner.oracle_max_steps);
    Arc::new(if premature { o.with_premature_rate(s.cfg.oracle_premature_rate, s.cfg.seed) } else { o })
}

impl Task {
    fn new(s: TaskSetup, run: &str, tx: Sender<TaskMsg>, ring: Ring, newest_frame_ns: Arc<AtomicU64>) -> anyhow::Result<Task> {
        let (planner_be, oracle_planner): (Arc<dyn VlmBackend>, _) = if s.planner_backend == "oracle" {
            let o = oracle(&s, false);
            (o.clone(), Some(o))
        } else {
            (make_backend(&s.planner_backend, &s.vlm, &s.library, s.facts.clone())?, None)
        };
        let (monitor, oracle_monitor): (Arc<dyn VlmBackend>, _) = if s.monitor_backend == "oracle" {
            let o = oracle(&s, true);
            (o.clone(), Some(o))
        } else {
            (make_backend(&s.monitor_backend, &s.vlm, &s.library, None)?, None)
        };
        let node = ipc::node(run, "supervisor-task")?;
        let state_sub = topics::ROBOT_STATE.subscriber_max_buffer(&node, run)?;
        let objects_sub = topics::SIM_OBJECTS.subscriber_max_buffer(&node, run)?;
        let ack = topics::TASK_ACK.publisher(&node, run, 1)?;
        let control = topics::CONTROL.publisher(&node, run, 1)?;
        let planner = Planner::new(planner_be, s.library.clone(), s.vlm.planner.max_attempts);
        Ok(Task {
            sel: Selector::new(s.selector.clone()),
            s,
            tx,
            ring,
            newest_frame_ns,
            planner,
            monitor,
            oracle_monitor,
            oracle_planner,
            phase: Phase::Waiting,
            _node: node,
            state_sub,
            objects_sub,
            ack,
            control,
            world: None,
            world_checked: false,
            emitted_ends: 0,
            step_facts: Vec::new(),
            monitor_ms: Vec::new(),
            plan_ms: Vec::new(),
            verdict_errors: 0,
            disagreements: 0,
            stop_sent: false,
            reason: String::new(),
            error: None,
        })
    }

    fn event(&self, v: Value) {
        let _ = self.tx.send(TaskMsg::Event(v));
    }
    fn info(&self, m: String) {
        let _ = self.tx.send(TaskMsg::Info(m));
    }

    fn run(&mut self, stop: &AtomicBool, resend: &AtomicBool) -> Value {
        let lockstep = self.s.mode == Mode::Lockstep;
        let period_ns = (1e9 / self.s.rate_hz) as u64;
        let mut next_wall_ns = 0u64;
        let mut last_state: Option<RobotState> = None;
        let mut pending_tick: Option<RobotState> = None;
        let mut last_tick_seq: Option<u64> = None;
        let mut ended = false;
        let mut backoff = rt_common::time::Backoff::new();
        self.info(format!(
            "task: \"{}\" — planner {}, monitor {} at {} Hz{}",
            self.s.cfg.sentence,
            self.s.planner_backend,
            self.s.monitor_backend,
            self.s.rate_hz,
            if self.s.monitor_backend == "oracle" && self.s.cfg.oracle_premature_rate > 0.0 {
                format!(" (noisy: {:.0} % premature completed)", self.s.cfg.oracle_premature_rate * 100.0)
            } else {
                String::new()
            }
        ));
        while !stop.load(Ordering::Relaxed) {
            let mut progressed = false;
            loop {
                match self.state_sub.recv() {
                    Ok(Some(st)) => {
                        progressed = true;
                        if st.flags & state_flags::END != 0 {
                            ended = true;
                        }
                        if st.flags & state_flags::TASK_TICK != 0 && last_tick_seq.is_none_or(|l| st.header.seq > l) {
                            pending_tick = Some(st);
                        }
                        last_state = Some(st);
                    }
                    Ok(None) => break,
                    Err(e) => {
                        self.error = Some(format!("state subscription: {e}"));
                        break;
                    }
                }
            }
            self.drain_objects();
            if resend.swap(false, Ordering::SeqCst) {
                let hit = self
                    .sel
                    .active()
                    .map(|(_, s)| self.s.cfg.skill_map.get(&s.skill_name).cloned().unwrap_or_else(|| s.skill_name.clone()));
                let t_s = last_state.map_or(0.0, |s| s.header.sim_time_ns as f64 * 1e-9);
                // At once (args[2] = 0): the new instance has no step to wait for.
                self.set_skill_at(hit.as_deref(), 0.0);
                self.event(json!({"event": "skill_resent", "hit_skill": hit, "sim_time_s": t_s}));
            }
            if lockstep {
                if let Some(st) = pending_tick.take() {
                    last_tick_seq = Some(st.header.seq);
                    let t_ns = st.header.sim_time_ns;
                    self.wait_inputs(t_ns, stop);
                    self.tick(t_ns as f64 * 1e-9);
                    // Before the ack: the sim then stops at the same step in every run.
                    self.maybe_stop(t_ns as f64 * 1e-9);
                    let mut a = TaskAck::zeroed();
                    a.header.seq = st.header.seq;
                    a.header.sim_time_ns = t_ns;
                    a.decided_through_seq = st.header.seq;
                    let _ = self.ack.send(&a);
                    progressed = true;
                }
            } else if let Some(st) = last_state {
                let now = monotonic_ns();
                if now >= next_wall_ns {
                    next_wall_ns = if next_wall_ns == 0 { now + period_ns } else { (next_wall_ns + period_ns).max(now) };
                    self.tick(st.header.sim_time_ns as f64 * 1e-9);
                }
            }
            if let (false, Some(st)) = (lockstep, last_state) {
                self.maybe_stop(st.header.sim_time_ns as f64 * 1e-9);
            }
            if ended {
                break;
            }
            if progressed {
                backoff = rt_common::time::Backoff::new();
            } else if lockstep {
                backoff.snooze();
            } else {
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
        }
        self.drain_objects();
        let t_end = last_state.map_or(0.0, |s| s.header.sim_time_ns as f64 * 1e-9);
        self.summary(t_end)
    }

    /// `linger_s` after the task ended the outcome has settled: end the run (the sim publishes END and
    /// everybody drains). Lockstep: checked at task ticks only, before their ack.
    fn maybe_stop(&mut self, t_s: f64) {
        if let Phase::Done(at) = self.phase {
            if !self.stop_sent && t_s + 1e-9 >= at + self.s.cfg.linger_s {
                // Lockstep: stamped half a second ahead (the sim reads control at least every 64
                // steps), so it ends at the same step in every run.
                let at_s = if self.s.mode == Mode::Lockstep { t_s + 0.5 } else { 0.0 };
                self.send_control(ControlKind::Stop, ServiceKind::Sim, [at_s, 0.0, 0.0, 0.0]);
                self.stop_sent = true;
            }
        }
    }

    fn drain_objects(&mut self) {
        let mut newest = None;
        while let Ok(Some(o)) = self.objects_sub.recv() {
            newest = Some(o);
        }
        if let Some(o) = newest {
            self.world = Some(world_of(&o));
        }
    }

    /// Lockstep: the frame and object state of the tick's instant (rendered and published while the sim
    /// waits); gives up after 10 s with an error event rather than deadlocking the run.
    fn wait_inputs(&mut self, t_ns: u64, stop: &AtomicBool) {
        let t0 = monotonic_ns();
        let mut b = rt_common::time::Backoff::new();
        loop {
            self.drain_objects();
            let frame_ok = !self.s.cameras || self.newest_frame_ns.load(Ordering::SeqCst) >= t_ns;
            let world_ok =
                self.objects_sub.publishers() == 0 || self.world.as_ref().is_some_and(|w| w.sim_time_s * 1e9 + 0.5 >= t_ns as f64);
            if (frame_ok && world_ok) || stop.load(Ordering::Relaxed) {
                return;
            }
            if monotonic_ns() - t0 > 10_000_000_000 {
                self.event(json!({"event": "task_error", "sim_time_s": t_ns as f64 * 1e-9,
                    "error": format!("no {} for sim time {:.3} s after 10 s", if frame_ok { "object state" } else { "camera frame" }, t_ns as f64 * 1e-9)}));
                return;
            }
            b.snooze();
        }
    }

    fn truth_of(&self, skill: &str) -> Option<Truth> {
        self.world.as_ref().and_then(|w| self.s.checks.truth(skill, w))
    }

    /// Ground truth of the whole task (`task.goal`): done or not yet; None without a goal or a world.
    fn goal_truth(&self) -> Option<Truth> {
        if self.s.cfg.goal.is_empty() {
            return None;
        }
        let w = self.world.as_ref()?;
        Some(if self.s.cfg.goal.iter().all(|g| self.s.checks.conditions.holds(g, w)) { Truth::Done } else { Truth::NotYet })
    }

    fn tick(&mut self, t_s: f64) {
        if !self.world_checked {
            if let Some(w) = &self.world {
                self.world_checked = true;
                if let Err(e) = self.s.checks.conditions.validate_against(w) {
                    let msg = format!("task: {e}");
                    self.event(json!({"event": "task_error", "sim_time_s": t_s, "error": msg}));
                    self.info(msg.clone());
                    self.error = Some(msg.clone());
                    let a = self.sel.planning_failed(&msg);
                    self.act(a, t_s);
                    return;
                }
            }
        }
        match self.phase {
            Phase::Waiting if t_s + 1e-9 >= self.s.cfg.start_after_s => {
                self.phase = Phase::Running;
                self.plan(t_s);
            }
            Phase::Settling(at) if t_s + 1e-9 >= at => {
                self.phase = Phase::Running;
                self.plan(t_s);
            }
            Phase::Running if self.sel.verifying() => {
                let question = format!("Is this task complete: {}", self.s.cfg.sentence.trim());
                let truth = self.goal_truth();
                self.check(t_s, FINAL_CHECK, &question, truth);
            }
            Phase::Running => {
                let Some((_, step)) = self.sel.active() else { return };
                let skill = step.skill_name.clone();
                let question = step.question.clone();
                let truth = self.truth_of(&skill);
                let a = self.sel.on_tick(t_s, truth);
                if a != Action::Wait {
                    self.act(a, t_s);
                    return;
                }
                self.check(t_s, &skill, &question, truth);
            }
            _ => {}
        }
    }

    fn newest_image(&self) -> Vec<Jpeg> {
        let newest = self.ring.lock().unwrap_or_else(|p| p.into_inner()).newest().map(|f| f.frame.clone());
        newest
            .and_then(|f| {
                Jpeg::from_rgb8_scaled(&f.rgb, f.width_px, f.height_px, self.s.vlm.monitor.max_width_px, self.s.vlm.monitor.jpeg_quality)
                    .ok()
            })
            .into_iter()
            .collect()
    }

    fn plan(&mut self, t_s: f64) {
        if let Some(o) = &self.oracle_planner {
            // The oracle plans from the state the sim shows now (the facts file's atoms, updated by
            // the conditions that define atoms).
            let mut facts = self.s.facts.clone().unwrap_or_default();
            if let Some(w) = &self.world {
                let now = self.s.checks.atoms_now(w);
                for atom in self.s.checks.atoms.keys() {
                    facts.init.retain(|a| a != atom && a != &format!("not {atom}"));
                    facts.init.push(if now.contains(atom) { atom.clone() } else { format!("not {atom}") });
                }
            }
            o.set_facts(facts);
        }
        let images = self.newest_image();
        let t0 = std::time::Instant::now();
        let out = self.planner.plan(&self.s.cfg.sentence, &images);
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        self.plan_ms.push(ms);
        let transcript = match &out {
            Ok(o) => o.transcript.clone(),
            Err(e) => e.transcript().to_vec(),
        };
        for mut ev in transcript {
            ev["sim_time_s"] = json!(t_s);
            ev["plan_no"] = json!(self.sel.plans() + 1);
            self.event(ev);
        }
        match out {
            Ok(o) => {
                let lines: Vec<String> =
                    o.plan.iter().enumerate().map(|(i, s)| format!("  {}. {} — {}", i + 1, s.skill_name, s.description)).collect();
                self.info(format!("task: plan {} ({} attempts, {ms:.0} ms):\n{}", self.sel.plans() + 1, o.attempts, lines.join("\n")));
                let a = self.sel.set_plan(o.plan, t_s);
                self.act(a, t_s);
            }
            Err(e) => {
                self.event(json!({"event": "plan_failed", "sim_time_s": t_s, "attempts": e.attempts(), "error": e.to_string()}));
                self.info(format!("task: {e}"));
                let a = self.sel.planning_failed(&e.to_string());
                self.act(a, t_s);
            }
        }
    }

    fn check(&mut self, t_s: f64, skill: &str, question: &str, truth: Option<Truth>) {
        let m = &self.s.vlm.monitor;
        let frames: Vec<Arc<RgbFrame>> = {
            let mut ring = self.ring.lock().unwrap_or_else(|p| p.into_inner());
            ring.sample_even(m.window_s, m.frames_max).into_iter().map(|f| f.frame.clone()).collect()
        };
        if self.s.cameras && frames.len() < m.frames_min {
            self.event(json!({"event": "monitor_skipped", "sim_time_s": t_s, "frames": frames.len(),
                "reason": format!("fewer than monitor.frames_min = {} frames in the last {} s", m.frames_min, m.window_s)}));
            return;
        }
        let jpegs: Vec<Jpeg> = frames
            .iter()
            .filter_map(|f| Jpeg::from_rgb8_scaled(&f.rgb, f.width_px, f.height_px, m.max_width_px, m.jpeg_quality).ok())
            .collect();
        if let Some(o) = &self.oracle_monitor {
            let w = self.world.clone().unwrap_or_default();
            let holding = self.s.checks.conditions.holding(&w);
            let lits = |names: Option<&Vec<String>>| {
                names.map(|v| v.iter().map(|n| Literal { positive: true, name: n.clone(), args: vec![] }).collect())
            };
            o.set_world(OracleWorld {
                state: State::from_literals(
                    &holding.iter().map(|n| Literal { positive: true, name: n.clone(), args: vec![] }).collect::<Vec<_>>(),
                ),
                // The final check: done when the goal holds; no failure predicate, so a goal not yet met
                // is `in_progress` and the noisy oracle can answer it prematurely like any step.
                expect: if skill == FINAL_CHECK { lits(Some(&self.s.cfg.goal)) } else { lits(self.s.checks.done.get(skill)) },
                failure: Some(if skill == FINAL_CHECK { Vec::new() } else { lits(self.s.checks.failed.get(skill)).unwrap_or_default() }),
            });
        }
        match ask_verdict(&*self.monitor, question, &jpegs) {
            Ok(o) => {
                self.monitor_ms.push(o.latency_ms);
                let mut ev = o.event;
                let step = self.sel.active().map(|(i, _)| i + 1);
                ev["sim_time_s"] = json!(t_s);
                ev["step"] = json!(step);
                ev["skill"] = json!(skill);
                ev["ground_truth"] = json!(truth.map(Truth::as_str));
                if truth.is_some_and(|t| t.as_str() != o.verdict.as_str()) {
                    self.disagreements += 1;
                }
                self.info(format!(
                    "task: t = {t_s:.1} s step {} ({skill}): {} ({:.0} ms; ground truth {})",
                    step.unwrap_or(0),
                    o.verdict.as_str(),
                    o.latency_ms,
                    truth.map_or("n/a", Truth::as_str)
                ));
                self.event(ev);
                let a = self.sel.on_verdict(t_s, o.verdict, truth);
                self.act(a, t_s);
            }
            Err(e) => {
                self.verdict_errors += 1;
                self.event(json!({"event": "verdict_error", "sim_time_s": t_s, "skill": skill, "error": e.to_string()}));
            }
        }
    }

    fn send_control(&mut self, kind: ControlKind, target: ServiceKind, args: [f64; 4]) {
        let mut c = Control::new(kind, Some(target));
        c.args = args;
        c.header.wall_time_ns = monotonic_ns();
        let _ = self.control.send(&c);
    }

    /// SET_SKILL to the skill layer (`None`: hold the current q_ref). Lockstep: stamped with the tick's
    /// sim time, applied at the skill layer's first step after it.
    fn set_skill(&mut self, hit_skill: Option<&str>, t_s: f64) {
        let after_s = if self.s.mode == Mode::Lockstep { t_s.max(1e-9) } else { 0.0 };
        self.set_skill_at(hit_skill, after_s);
    }

    fn set_skill_at(&mut self, hit_skill: Option<&str>, after_s: f64) {
        if self.s.hit_skills.is_empty() {
            return;
        }
        let idx = hit_skill.and_then(|n| self.s.hit_skills.iter().position(|h| h == n));
        self.send_control(
            ControlKind::SetSkill,
            ServiceKind::Hit,
            [idx.map_or(0.0, |i| i as f64), if idx.is_none() { 1.0 } else { 0.0 }, after_s, 0.0],
        );
    }

    fn emit_step_ends(&mut self) {
        while self.emitted_ends < self.sel.records.len() {
            let r = &self.sel.records[self.emitted_ends];
            if r.ended_s.is_none() {
                break;
            }
            let facts = self.world.as_ref().map(|w| self.s.checks.conditions.holding(w)).unwrap_or_default();
            let ev = json!({"event": "step_end", "plan_no": r.plan, "step": r.index + 1, "skill": r.skill, "verdict": r.verdict,
                "ground_truth": r.ground_truth, "duration_s": r.duration_s, "sim_time_s": r.ended_s, "verdicts": r.verdicts,
                "facts": facts});
            self.info(format!(
                "task: step {} ({}) → {:?} after {:.1} s (ground truth: {})",
                r.index + 1,
                r.skill,
                r.verdict,
                r.duration_s.unwrap_or(0.0),
                r.ground_truth.unwrap_or("n/a")
            ));
            self.event(ev);
            self.step_facts.push(facts);
            self.emitted_ends += 1;
        }
    }

    fn act(&mut self, a: Action, t_s: f64) {
        self.emit_step_ends();
        match a {
            Action::Wait => {}
            Action::Start { index, skill } => {
                let hit = self.s.cfg.skill_map.get(&skill).cloned().unwrap_or_else(|| skill.clone());
                self.set_skill(Some(&hit), t_s);
                let question = self.sel.plan()[index].question.clone();
                self.event(json!({"event": "step_start", "plan_no": self.sel.plans(), "step": index + 1, "skill": skill,
                    "hit_skill": hit, "question": question, "sim_time_s": t_s}));
                self.info(format!("task: step {} → {skill} (hit skill `{hit}`) at t = {t_s:.2} s", index + 1));
            }
            Action::Replan { reason } => {
                self.set_skill(None, t_s);
                self.event(json!({"event": "replan", "reason": reason, "replans": self.sel.replans, "sim_time_s": t_s}));
                self.info(format!("task: replanning ({reason})"));
                let settle_s = self.s.cfg.replan_settle_s;
                if settle_s > 0.0 {
                    self.phase = Phase::Settling(t_s + settle_s);
                } else {
                    self.plan(t_s);
                }
            }
            Action::Verify => {
                if self.s.cfg.final_check_skill == FinalCheckSkill::Hold {
                    self.set_skill(None, t_s);
                }
                self.event(json!({"event": "final_check", "plan_no": self.sel.plans(), "sim_time_s": t_s}));
                self.info(format!("task: every step done; checking the goal at t = {t_s:.2} s"));
            }
            Action::Finish { success, reason } => {
                self.set_skill(None, t_s);
                self.reason = reason.clone();
                self.phase = Phase::Done(t_s);
                self.event(json!({"event": "task_end", "monitor_success": success, "reason": reason, "sim_time_s": t_s}));
                self.info(format!("task: over at t = {t_s:.2} s: {reason}"));
            }
        }
    }

    fn summary(&mut self, t_end: f64) -> Value {
        let last_skill = self.sel.active().map(|(_, s)| s.skill_name.clone());
        let truth = last_skill.as_deref().and_then(|s| self.truth_of(s));
        self.sel.run_ended(t_end, truth);
        self.emit_step_ends();
        let goal_met = if self.s.cfg.goal.is_empty() {
            None
        } else {
            self.world.as_ref().map(|w| self.s.cfg.goal.iter().all(|g| self.s.checks.conditions.holds(g, w)))
        };
        let monitor_success = self.sel.finished() == Some(true);
        // Success is the ground truth at the end; a task without one (no `goal`) is judged by nobody:
        // never a success, reported as such (`judged_by_ground_truth` false).
        let success = goal_met == Some(true) && self.error.is_none();
        let planned = self.sel.plans() > 0;
        let goal = &self.s.cfg.goal;
        let goal_held_at_a_step_end = !goal.is_empty() && self.step_facts.iter().any(|f| goal.iter().all(|g| f.contains(g)));
        let failure = failure_layer(&self.sel.records, success, planned, goal_held_at_a_step_end);
        let steps: Vec<Value> = self
            .sel
            .records
            .iter()
            .zip(self.step_facts.iter().map(Some).chain(std::iter::repeat(None)))
            .map(|(r, facts)| {
                json!({"skill": r.skill, "verdict": r.verdict, "ground_truth": r.ground_truth, "duration_s": r.duration_s,
                "plan": r.plan, "step": r.index + 1, "started_s": r.started_s, "verdicts": r.verdicts, "facts_at_end": facts})
            })
            .collect();
        let final_facts = self.world.as_ref().map(|w| self.s.checks.conditions.holding(w));
        let pct = |v: &Vec<f64>, q: f64| -> Value {
            if v.is_empty() {
                return Value::Null;
            }
            let mut s = v.clone();
            s.sort_by(f64::total_cmp);
            json!(s[((s.len() - 1) as f64 * q).round() as usize])
        };
        let v = json!({
            "sentence": self.s.cfg.sentence,
            "success": success,
            "monitor_success": monitor_success,
            "goal_met": goal_met,
            "judged_by_ground_truth": goal_met.is_some(),
            "goal_held_at_a_step_end": goal_held_at_a_step_end,
            "final_facts": final_facts,
            "failure": failure,
            "reason": if self.reason.is_empty() { "the run ended before the task did".to_string() } else { self.reason.clone() },
            "error": self.error,
            "plans": self.sel.plans(),
            "replans": self.sel.replans,
            "plan": self.sel.plan(),
            "steps": steps,
            "planner_backend": self.s.planner_backend,
            "monitor_backend": self.s.monitor_backend,
            "use_failed_verdict": self.s.cfg.use_failed_verdict,
            "final_checks": self.s.cfg.final_checks,
            "final_check_skill": self.s.cfg.final_check_skill,
            "final_check_verdicts": self.sel.final_verdicts,
            "final_check_rejections": self.sel.final_rejections,
            "oracle_premature_rate": self.s.cfg.oracle_premature_rate,
            "premature_verdicts": self.oracle_monitor.as_ref().map(|o| o.premature_verdicts()),
            "verdicts": self.monitor_ms.len(),
            "verdict_errors": self.verdict_errors,
            "verdicts_disagreeing_with_ground_truth": self.disagreements,
            "monitor_latency_ms": {"p50": pct(&self.monitor_ms, 0.5), "p95": pct(&self.monitor_ms, 0.95)},
            "plan_latency_ms": self.plan_ms,
            "sim_time_s": t_end,
        });
        v
    }
}

fn world_of(o: &shared_types::ObjectStates) -> World {
    let n = (o.n_objects as usize).min(shared_types::MAX_OBJECTS);
    let p = (o.n_pairs as usize).min(shared_types::MAX_CONTACT_PAIRS);
    World {
        sim_time_s: o.header.sim_time_ns as f64 * 1e-9,
        bodies: (0..n)
            .map(|i| rt_vlm::checks::BodyState {
                name: o.object_name(i).to_string(),
                pos_in_world_m: o.pos_in_world_m[i],
                quat_wxyz: o.quat_wxyz[i],
                lin_vel_in_world_m_s: o.lin_vel_in_world_m_s[i],
                half_extents_m: o.half_extents_m[i],
            })
            .collect(),
        contacts: (0..p)
            .map(|i| {
                let (a, b) = o.pair_name(i);
                (a.to_string(), b.to_string(), o.contact_force_n[i])
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn world_of_copies_the_used_bodies_and_pairs_only() {
        let mut o = shared_types::ObjectStates::zeroed();
        o.header.sim_time_ns = 2_500_000_000;
        o.n_objects = 2;
        o.names[0] = shared_types::object_name_to_bytes("bag").expect("fits");
        o.names[1] = shared_types::object_name_to_bytes("table_b").expect("fits");
        o.names[2] = shared_types::object_name_to_bytes("unused").expect("fits");
        o.pos_in_world_m[1] = [0.5, -1.0, 0.75];
        o.half_extents_m[0] = [0.1, 0.05, 0.02];
        o.n_pairs = 1;
        o.pair_names[0] =
            [shared_types::object_name_to_bytes("bag").expect("fits"), shared_types::object_name_to_bytes("table_b").expect("fits")];
        o.contact_force_n[0] = 12.5;
        let w = world_of(&o);
        assert_eq!(w.sim_time_s, 2.5);
        assert_eq!(w.bodies.len(), 2);
        assert_eq!((w.bodies[0].name.as_str(), w.bodies[1].name.as_str()), ("bag", "table_b"));
        assert_eq!(w.bodies[1].pos_in_world_m, [0.5, -1.0, 0.75]);
        assert_eq!(w.bodies[0].half_extents_m, [0.1, 0.05, 0.02]);
        assert_eq!(w.contacts, vec![("bag".to_string(), "table_b".to_string(), 12.5)]);
    }
}
