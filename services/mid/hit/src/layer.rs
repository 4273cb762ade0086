//! The skill layer's step function: one output step (25 Hz) of [`Layer::step`], the same in lockstep
//! and in realtime. It applies the skill switches that are due (`[hit] sequence`, SET_SKILL stamped
//! with a sim time), takes the chunks that arrived, asks the active skill for a chunk when the chunk
//! executor wants one, plays the executor's output for the step and publishes it (q_ref, dq_ref = the
//! slope to the next step, the locomotion command, the active skill's arm gains).
//!
//! Where chunks come from is a [`ChunkSource`]: the lockstep driver answers a query inline (the skill
//! runs at the step it was queried, on the inputs due at that step), the realtime driver hands it to
//! the inference thread and gets the chunk some steps later. Both run the skills through a
//! [`SkillHost`] (activation, the handover between scripted skills) behind the [`Skill`] trait.
//! Everything here is plain code: no I/O, no allocation per step, a [`Clock`] for the latency figures.

use crate::executor::{ExecConfig, Executor, Source};
use crate::scripted::Handover;
use crate::skill::{CameraImage, Skill};
use hdrhistogram::Histogram;
use shared_types::{Control, ControlKind, MotionGoal, ObjectStates, RobotState, ServiceKind, MAX_JOINTS};

/// Output step, ns (25 Hz).
pub const STEP_NS: u64 = 40_000_000;

/// Wall time for the latency figures of the report.
pub trait Clock {
    /// Monotonic now, ns.
    fn now_ns(&self) -> u64;
}

/// `CLOCK_MONOTONIC`.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        rt_common::time::monotonic_ns()
    }
}

/// A request to the active skill: a step (and, with `chunk`, a chunk) at the current output step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Query {
    /// Skill index in the pipeline's `[hit] skills`.
    pub skill: usize,
    /// Switch count when the skill was made active: a skill whose last query had another one starts
    /// over ([`Skill::activate`]).
    pub activation: u64,
    /// Whether a chunk is wanted (false: a skill that steps every tick, stepped between chunks).
    pub chunk: bool,
    /// The command published at the previous step (a learned skill's `last_command` input).
    pub last_command: [f64; 3],
}

/// A chunk the inference thread computed (realtime).
#[derive(Debug)]
pub struct Done {
    /// Skill it was queried for.
    pub skill: usize,
    /// Output step of the state it was computed from.
    pub query_step: u64,
    /// The chunk (`chunk × action_dim`, step-major, rad, then `chunk × 3` commands for a skill whose
    /// [`Skill::chunk_commands`]); back to the pool with [`ChunkSource::recycle`].
    pub buf: Vec<f64>,
    /// How long the skill took, ns.
    pub inference_ns: u64,
    /// Why there is no chunk.
    pub error: Option<String>,
    /// Locomotion command of the skill (zero for a skill whose chunk carries its commands).
    pub command: [f64; 3],
}

/// A chunk answered inline.
#[derive(Debug)]
pub struct InlineChunk<'a> {
    /// The chunk (`chunk × action_dim`, step-major, rad), queried at the current step.
    pub data: &'a [f64],
    /// How long the skill took, ns.
    pub inference_ns: u64,
}

/// What became of a [`Query`].
#[derive(Debug)]
pub enum Answer<'a> {
    /// Handed to the inference thread: the chunk arrives later through [`ChunkSource::arrived`].
    Sent,
    /// Not taken now (the inference thread still has the last one).
    Refused,
    /// Answered at once: the skill's command and, for a chunk query, the chunk.
    Inline {
        /// Locomotion command (vx m/s, vy m/s, yaw rate rad/s).
        command: [f64; 3],
        /// The chunk, when one was asked for.
        chunk: Option<InlineChunk<'a>>,
    },
    /// A stop was requested while the source waited for the inputs of the step.
    Stopped,
}

/// Where chunks come from (see the module docs).
pub trait ChunkSource {
    /// Whether queries are answered inline (lockstep): a chunk is then taken at the step it was
    /// queried, the executor plans with no inference latency, and a skill that steps every tick is
    /// stepped at every step.
    fn inline(&self) -> bool;
    /// Whether a query can be made now (realtime: the inference thread has its first inputs).
    fn ready(&self) -> bool {
        true
    }
    /// Asks the skill of `q` for a step (and a chunk).
    fn query(&mut self, q: Query) -> anyhow::Result<Answer<'_>>;
    /// A chunk that arrived since the last call, oldest first (realtime).
    fn arrived(&mut self) -> Option<Done> {
        None
    }
    /// Gives the buffer of an arrived chunk back.
    fn recycle(&mut self, _buf: Vec<f64>) {}
}

/// Where each step's output goes.
pub trait Outputs {
    /// Publishes step `step`: the active skill's arm gains first (the tracker reads them once the
    /// q_ref of the step is in), then `q_ref` and `q_ref_next` (action order, rad) with `command`.
    fn publish(&mut self, step: u64, active: Option<usize>, q_ref: &[f64], q_ref_next: &[f64], command: [f64; 3]) -> anyhow::Result<()>;
}

/// How the action joints map onto the robot's.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ActionJoints {
    /// Robot joints.
    pub n_robot: usize,
    /// Robot index of each action joint.
    pub action_index: Vec<usize>,
    /// Action joints driven (a HIT model may mask the waist off).
    pub mask: Vec<bool>,
}

impl ActionJoints {
    /// Writes one q_ref step into a (zeroed) `MotionGoal`: q_ref and dq_ref = (q_ref_next − q_ref) /
    /// 40 ms for the driven action joints (robot order), and the locomotion command.
    pub fn fill_q_ref(&self, g: &mut MotionGoal, step: u64, q_ref: &[f64], q_ref_next: &[f64], command: [f64; 3]) {
        g.header.sim_time_ns = step * STEP_NS;
        g.n_joints = self.n_robot as u32;
        g.vx_m_s = command[0];
        g.vy_m_s = command[1];
        g.yaw_rate_rad_s = command[2];
        for (i, &r) in self.action_index.iter().enumerate() {
            if self.mask[i] && r < MAX_JOINTS {
                g.q_ref_rad[r] = q_ref[i];
                g.dq_ref_rad_s[r] = (q_ref_next[i] - q_ref[i]) / (STEP_NS as f64 * 1e-9);
                g.q_ref_mask[r] = 1;
            }
        }
    }
}

/// The skills, as whoever runs them holds them (the lockstep driver, or the inference thread):
/// each skill's activation and the newest [`Handover`], which the host owns and gives to the next
/// skill it activates.
pub struct SkillHost {
    skills: Vec<Box<dyn Skill>>,
    activation: Vec<Option<u64>>,
    handover: Option<Handover>,
    /// Joint values of a chunk (`chunk × action_dim`): what a skill without chunk commands writes.
    joint_values: usize,
}

impl SkillHost {
    /// Hosts `skills` (pipeline order) whose chunks hold `joint_values` joint values (`chunk ×
    /// action_dim`; then `chunk × 3` commands from the skills whose [`Skill::chunk_commands`]).
    pub fn new(skills: Vec<Box<dyn Skill>>, joint_values: usize) -> Self {
        let n = skills.len();
        Self { skills, activation: vec![None; n], handover: None, joint_values }
    }

    /// Values of a whole chunk buffer: joints, then 3 commands per step.
    pub fn chunk_values(&self, chunk_len: usize) -> usize {
        self.joint_values + 3 * chunk_len
    }

    /// Skill `i`.
    pub fn skill_mut(&mut self, i: usize) -> &mut dyn Skill {
        self.skills[i].as_mut()
    }

    /// The first skill that takes camera images (its tensor receives frames while nobody queries).
    pub fn first_with_cameras(&mut self) -> Option<usize> {
        (0..self.skills.len()).find(|&i| self.skills[i].camera_image().is_some())
    }

    /// The newest handover (what the last scripted step left).
    pub fn handover(&self) -> Option<Handover> {
        self.handover
    }

    /// Steps skill `q.skill` at the step of `state` (activating it first when `q.activation` is new
    /// to it: it starts over with the newest handover), chunk into `chunk` when given; keeps what
    /// it hands over. Returns its locomotion command.
    pub fn answer(
        &mut self,
        q: &Query,
        state: &RobotState,
        objects: Option<&ObjectStates>,
        chunk: Option<&mut [f64]>,
    ) -> anyhow::Result<[f64; 3]> {
        let skill = self.skills[q.skill].as_mut();
        if self.activation[q.skill] != Some(q.activation) {
            self.activation[q.skill] = Some(q.activation);
            skill.activate(self.handover);
        }
        let k = state.header.sim_time_ns / STEP_NS;
        skill.set_last_command(q.last_command);
        let n = if skill.chunk_commands() { usize::MAX } else { self.joint_values };
        let chunk = chunk.map(|c| {
            let n = n.min(c.len());
            &mut c[..n]
        });
        let r = skill.step(k, state, objects, chunk);
        if let Some(h) = skill.handover() {
            self.handover = Some(h);
        }
        r
    }

    /// `{name: report}` of the skills that report (the scripted ones).
    pub fn report(&self) -> serde_json::Map<String, serde_json::Value> {
        self.skills.iter().filter_map(|s| s.report().map(|r| (s.name().to_string(), r))).collect()
    }
}

/// Sim time of the newest frame due at or before `sim_ns` at `rate_hz` (lockstep renders frames at
/// k / rate of sim time, each before the state of its step).
pub fn cams_due_ns(sim_ns: u64, rate_hz: f64) -> u64 {
    let period = (1e9 / rate_hz).round() as u64;
    sim_ns / period * period
}

/// The inputs of a lockstep step, waited for (iceoryx2 in [`crate::inputs::LockstepInputs`]).
pub trait StepInputs {
    /// The objects the sim published for state `seq`; None: a stop was requested while waiting.
    fn objects_for(&mut self, seq: u64) -> anyhow::Result<Option<ObjectStates>>;
    /// Converts every camera's frame due at `due_ns` into `image`; false: a stop was requested.
    fn frames_due(&mut self, image: CameraImage<'_>, due_ns: u64) -> anyhow::Result<bool>;
}

/// Lockstep's [`ChunkSource`]: answers each query at once, on the state of the step
/// ([`InlineSource::set_state`]), the objects published for it and the frames due at it.
pub struct InlineSource<I: StepInputs> {
    /// The skills.
    pub host: SkillHost,
    /// Where the step's inputs come from.
    pub inputs: I,
    state: RobotState,
    buf: Vec<f64>,
    cams_rate_hz: f64,
    clock: Box<dyn Clock>,
}

impl<I: StepInputs> InlineSource<I> {
    /// Skills of `host` answering with chunks of `chunk_values` values, frames at `cams_rate_hz`.
    pub fn new(host: SkillHost, inputs: I, chunk_values: usize, cams_rate_hz: f64, clock: Box<dyn Clock>) -> Self {
        use shared_types::Payload;
        Self { host, inputs, state: RobotState::zeroed(), buf: vec![0.0; chunk_values], cams_rate_hz, clock }
    }

    /// The state of the step about to be stepped.
    pub fn set_state(&mut self, s: &RobotState) {
        self.state = *s;
    }
}

impl<I: StepInputs> ChunkSource for InlineSource<I> {
    fn inline(&self) -> bool {
        true
    }

    fn query(&mut self, q: Query) -> anyhow::Result<Answer<'_>> {
        let objects = if self.host.skill_mut(q.skill).needs_objects() {
            match self.inputs.objects_for(self.state.header.seq)? {
                Some(o) => Some(o),
                None => return Ok(Answer::Stopped),
            }
        } else {
            None
        };
        if q.chunk {
            if let Some(image) = self.host.skill_mut(q.skill).camera_image() {
                // The frame due at this step (the sim publishes frames before the state of their step).
                let due_ns = cams_due_ns(self.state.header.sim_time_ns, self.cams_rate_hz);
                if !self.inputs.frames_due(image, due_ns)? {
                    return Ok(Answer::Stopped);
                }
            }
        }
        let t0 = self.clock.now_ns();
        let chunk = if q.chunk { Some(&mut self.buf[..]) } else { None };
        let command = self.host.answer(&q, &self.state, objects.as_ref(), chunk)?;
        let inference_ns = self.clock.now_ns().saturating_sub(t0);
        Ok(Answer::Inline { command, chunk: q.chunk.then_some(InlineChunk { data: &self.buf, inference_ns }) })
    }
}

/// `[hit] sequence` resolved: (sim time ns, SET_SKILL control), in time order.
pub fn sequence_controls(sequence: &[(f64, String)], names: &[String]) -> anyhow::Result<Vec<(u64, Control)>> {
    use anyhow::{bail, Context};
    let mut v = Vec::new();
    for (t, n) in sequence {
        if !t.is_finite() || *t < 0.0 {
            bail!("[hit] sequence: time {t} must be ≥ 0");
        }
        let mut c = Control::new(ControlKind::SetSkill, Some(ServiceKind::Hit));
        if n == "none" {
            c.args[1] = 1.0;
        } else {
            c.args[0] = names
                .iter()
                .position(|s| s == n)
                .with_context(|| format!("[hit] sequence: '{n}' is not one of the skills {names:?} (or \"none\")"))?
                as f64;
        }
        v.push(((t * 1e9).round() as u64, c));
    }
    v.sort_by_key(|(t, _)| *t);
    Ok(v)
}

/// The report's figures.
pub struct Stats {
    gap_hist: Histogram<u64>,
    infer_hist: Histogram<u64>,
    /// Per skill (pipeline order): (inference, q_ref gap while it is active).
    by_skill: Vec<(Histogram<u64>, Histogram<u64>)>,
    /// Steps published.
    pub steps: u64,
    /// Chunks taken.
    pub chunks: u64,
    /// Steps the executor ran out of chunks.
    pub starved_steps: u64,
    /// Steps holding (no chunk yet).
    pub hold_steps: u64,
    /// Skill switches.
    pub switches: u64,
    switch_to_first_chunk_ms: Vec<f64>,
    /// Largest |Δq_ref| between consecutive steps, rad.
    pub max_step_jump_rad: f64,
    /// Supervisor's SET_SKILL stamp → first q_ref published with the switch applied, ms.
    switch_to_output_ms: Vec<f64>,
    /// Largest |Δq_ref| from a switch until the new skill has faded in, rad.
    pub switch_max_step_jump_rad: f64,
    /// Pending: stamp of the SET_SKILL not yet reflected in an output.
    switch_sent_ns: Option<u64>,
    /// Steps of the switch window left after the first new chunk (None: not in a window).
    switch_window: SwitchWindow,
    switch_blend_steps: u64,
    /// Chunks that came back with an error.
    pub inference_errors: u64,
    last_error: Option<String>,
    /// Control messages of a kind this build does not know (ignored).
    pub unknown_kinds: u64,
    /// Realtime pauses (no robot state within `hit.pause_after_ms`).
    pub pauses: Vec<Pause>,
}

/// A pause of the skill layer.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Pause {
    /// Sim time of the last state before it, s.
    pub at_sim_s: f64,
    /// This host's monotonic ns.
    #[serde(skip)]
    pub at_ns: u64,
    /// States again after this long, ms (None: the run ended paused).
    pub resumed_after_ms: Option<f64>,
}

/// Where the switch window (the fade of a new skill, measured for `switch_max_step_jump_rad`) is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SwitchWindow {
    /// No switch being measured.
    Closed,
    /// A switch happened; its first chunk has not arrived.
    AwaitingChunk,
    /// Steps left until the fade is over.
    Left(u64),
}

impl Stats {
    fn new(n_skills: usize) -> Self {
        let hist = || Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("constant bounds 1 ns … 100 s, 3 digits are valid");
        Self {
            gap_hist: hist(),
            infer_hist: hist(),
            by_skill: (0..n_skills).map(|_| (hist(), hist())).collect(),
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
            switch_window: SwitchWindow::Closed,
            switch_blend_steps: 0,
            inference_errors: 0,
            last_error: None,
            unknown_kinds: 0,
            pauses: Vec::new(),
        }
    }

    /// One step's jump |Δq_ref| (after the first step).
    fn jump(&mut self, j: f64) {
        self.max_step_jump_rad = self.max_step_jump_rad.max(j);
        if self.switch_window != SwitchWindow::Closed {
            self.switch_max_step_jump_rad = self.switch_max_step_jump_rad.max(j);
        }
        if let SwitchWindow::Left(n) = self.switch_window {
            self.switch_window = if n <= 1 { SwitchWindow::Closed } else { SwitchWindow::Left(n - 1) };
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

fn max_ms(h: &Histogram<u64>) -> Option<f64> {
    if h.is_empty() {
        None
    } else {
        Some(h.max() as f64 * 1e-6)
    }
}

/// What the layer is set up with.
pub struct LayerConfig {
    /// Chunk executor settings.
    pub exec: ExecConfig,
    /// The hold pose until the first chunk (action order, rad).
    pub hold: Vec<f64>,
    /// Skill names (pipeline order).
    pub names: Vec<String>,
    /// Per skill: whether it steps every tick ([`Skill::steps_every_tick`]).
    pub steps_every_tick: Vec<bool>,
    /// Per skill: whether its chunks carry its commands ([`Skill::chunk_commands`]).
    pub chunk_commands: Vec<bool>,
    /// The active skill at the start.
    pub active: Option<usize>,
    /// `[hit] sequence` ([`sequence_controls`]).
    pub sequence: Vec<(u64, Control)>,
}

/// Why [`Layer::step`] did not publish.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stepped {
    /// The step was published.
    Published,
    /// A stop was requested while waiting for the step's inputs.
    Stopped,
}

/// The skill layer's state between steps (see the module docs).
pub struct Layer {
    exec: Executor,
    /// Plays the commands of chunks that carry them, as `exec` plays the joints.
    cmd_exec: Executor,
    chunk_commands: Vec<bool>,
    stats: Stats,
    names: Vec<String>,
    steps_every_tick: Vec<bool>,
    active: Option<usize>,
    last_step: Option<u64>,
    /// Wall time of the last switch whose first chunk has not been taken.
    switch_at_ns: Option<u64>,
    /// A SET_SKILL stamped with a sim time (lockstep), and the sim time it applies after, ns.
    pending_switch: Option<(Control, u64)>,
    sequence: Vec<(u64, Control)>,
    seq_next: usize,
    /// Switch count the command and activations were last reset at.
    seen_switches: u64,
    command: [f64; 3],
    /// Expected inference latency, steps (realtime: from the last chunk).
    latency_steps: u64,
    /// A query is with the inference thread.
    busy: bool,
    out: Vec<f64>,
    next: Vec<f64>,
    prev_out: Vec<f64>,
    have_prev: bool,
    last_pub_ns: u64,
    clock: Box<dyn Clock>,
}

impl Layer {
    /// A layer holding `cfg.hold` until the first chunk.
    pub fn new(cfg: LayerConfig, clock: Box<dyn Clock>) -> Self {
        let dim = cfg.exec.dim;
        let cmd_cfg = ExecConfig { dim: 3, ..cfg.exec };
        Self {
            exec: Executor::new(cfg.exec, &cfg.hold),
            cmd_exec: Executor::new(cmd_cfg, &[0.0; 3]),
            chunk_commands: cfg.chunk_commands,
            stats: Stats::new(cfg.names.len()),
            names: cfg.names,
            steps_every_tick: cfg.steps_every_tick,
            active: cfg.active,
            last_step: None,
            switch_at_ns: None,
            pending_switch: None,
            sequence: cfg.sequence,
            seq_next: 0,
            seen_switches: 0,
            command: [0.0; 3],
            latency_steps: 1,
            busy: false,
            out: vec![0.0; dim],
            next: vec![0.0; dim],
            prev_out: vec![0.0; dim],
            have_prev: false,
            last_pub_ns: 0,
            clock,
        }
    }

    /// The active skill.
    pub fn active(&self) -> Option<usize> {
        self.active
    }

    /// The last step published.
    pub fn last_step(&self) -> Option<u64> {
        self.last_step
    }

    /// The figures so far.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// The last q_ref published (action order, rad).
    pub fn q_ref(&self) -> &[f64] {
        &self.out
    }

    /// The locomotion command of the last step.
    pub fn command(&self) -> [f64; 3] {
        self.command
    }

    /// The sim was reset: the next state's step counts as new whatever its time.
    pub fn reset(&mut self) {
        self.last_step = None;
    }

    /// Realtime: the robot's state stopped coming at `at_ns` (this host's clock): no steps until [`Self::resume`].
    pub fn pause(&mut self, at_ns: u64, sim_s: f64) {
        self.stats.pauses.push(Pause { at_sim_s: sim_s, at_ns, resumed_after_ms: None });
    }

    /// States again at output step `step`: the chunks of before the pause are dropped, the q_ref being output
    /// is held and the next chunk (from the newest inputs) fades in, as at a skill switch.
    pub fn resume(&mut self, step: u64, now_ns: u64) {
        self.exec.switch_skill(step);
        self.cmd_exec.switch_skill(step);
        if let Some(p) = self.stats.pauses.last_mut() {
            p.resumed_after_ms = Some(now_ns.saturating_sub(p.at_ns) as f64 * 1e-6);
        }
    }

    /// One control message: STOP for hit or all (returns true), SET_SKILL (applies at the next step;
    /// with `defer_stamped`, one stamped with a sim time `args[2]` s > 0 — the task layer's, in
    /// lockstep — waits for the first step after that time, so its switches are deterministic).
    /// A kind this build does not know is counted (`unknown_kinds`) and ignored.
    pub fn control(&mut self, c: &Control, defer_stamped: bool) -> bool {
        match c.kind() {
            Ok(ControlKind::Stop) if c.is_for(ServiceKind::Hit) => return true,
            Ok(ControlKind::SetSkill) if c.target() == Ok(Some(ServiceKind::Hit)) => {
                if defer_stamped && c.args[2] > 0.0 {
                    self.pending_switch = Some((*c, (c.args[2] * 1e9).round() as u64));
                    return false;
                }
                let k = self.last_step.map_or(0, |k| k + 1);
                self.apply_switch(c, k);
            }
            Ok(_) => {}
            Err(_) => self.stats.unknown_kinds += 1,
        }
        false
    }

    fn apply_switch(&mut self, c: &Control, step: u64) {
        let now = self.clock.now_ns();
        let st = &mut self.stats;
        st.switches += 1;
        st.switch_sent_ns = Some(if c.header.wall_time_ns > 0 { c.header.wall_time_ns } else { now });
        st.switch_window = SwitchWindow::AwaitingChunk;
        st.switch_blend_steps = self.exec.config().switch_blend_steps as u64;
        self.exec.switch_skill(step);
        self.cmd_exec.switch_skill(step);
        let i = c.args[0];
        self.active = if c.args[1] == 0.0 && i >= 0.0 && (i as usize) < self.names.len() { Some(i as usize) } else { None };
        self.switch_at_ns = Some(self.clock.now_ns());
    }

    /// The switches due at the step of the newest state, `sim_step`: a stamped one whose time has
    /// passed, then `[hit] sequence` entries at or before it.
    fn due_switches(&mut self, sim_step: u64, k: u64) {
        if let Some((c, after_ns)) = self.pending_switch {
            if sim_step * STEP_NS > after_ns {
                self.pending_switch = None;
                self.apply_switch(&c, k);
            }
        }
        while let Some(&(t_ns, c)) = self.sequence.get(self.seq_next) {
            if sim_step * STEP_NS < t_ns {
                break;
            }
            self.apply_switch(&c, k);
            self.seq_next += 1;
        }
    }

    /// A chunk of the active skill taken at output step `now_step` (its joints, and its commands
    /// when the active skill's chunks carry them).
    fn take_chunk(&mut self, query_step: u64, chunk: &[f64], now_step: u64, inference_ns: u64) {
        let (l, nq) = (self.exec.config().chunk_len, self.exec.config().chunk_len * self.exec.config().dim);
        self.exec.push(query_step, &chunk[..nq], now_step);
        if self.active.is_some_and(|a| self.chunk_commands[a]) && chunk.len() >= nq + 3 * l {
            self.cmd_exec.push(query_step, &chunk[nq..nq + 3 * l], now_step);
        }
        let _ = self.stats.infer_hist.record(inference_ns.max(1));
        if let Some((h, _)) = self.active.and_then(|a| self.stats.by_skill.get_mut(a)) {
            let _ = h.record(inference_ns.max(1));
        }
        self.stats.chunks += 1;
        if let Some(t) = self.switch_at_ns.take() {
            self.stats.switch_to_first_chunk_ms.push(self.clock.now_ns().saturating_sub(t) as f64 * 1e-6);
            self.stats.switch_window = SwitchWindow::Left(self.stats.switch_blend_steps + 1);
        }
    }

    /// A chunk from the inference thread: taken when it is the active skill's (a chunk of a skill no
    /// longer active is dropped), counted when it failed.
    fn arrived(&mut self, d: &Done) {
        self.busy = false;
        if let Some(e) = &d.error {
            self.stats.inference_errors += 1;
            self.stats.last_error = Some(e.clone());
        } else if Some(d.skill) == self.active {
            self.command = d.command;
            let now_step = self.last_step.map_or(d.query_step, |k| k + 1).max(d.query_step);
            self.take_chunk(d.query_step, &d.buf, now_step, d.inference_ns);
            self.latency_steps = d.inference_ns.div_ceil(STEP_NS);
        }
    }

    /// Output step `k` (the step of the newest state is `sim_step`, when one arrived): due
    /// switches, arrived chunks, a query when the executor wants a chunk (or the active skill steps
    /// every tick and the source answers inline), then the step's output to `out`.
    pub fn step(&mut self, k: u64, sim_step: Option<u64>, src: &mut dyn ChunkSource, out: &mut dyn Outputs) -> anyhow::Result<Stepped> {
        if let Some(ks) = sim_step {
            self.due_switches(ks, k);
        }
        if self.stats.switches != self.seen_switches {
            self.seen_switches = self.stats.switches;
            self.command = [0.0; 3];
        }
        while let Some(d) = src.arrived() {
            self.arrived(&d);
            src.recycle(d.buf);
        }
        if let Some(a) = self.active {
            let inline = src.inline();
            let want = self.exec.wants_query(k, if inline { 0 } else { self.latency_steps });
            if (want && !self.busy && src.ready()) || (inline && self.steps_every_tick[a]) {
                let q = Query { skill: a, activation: self.seen_switches, chunk: want, last_command: self.command };
                match src.query(q)? {
                    Answer::Sent => self.busy = true,
                    Answer::Refused => {}
                    Answer::Stopped => return Ok(Stepped::Stopped),
                    Answer::Inline { command, chunk } => {
                        self.command = command;
                        if let Some(c) = chunk {
                            self.take_chunk(k, c.data, k, c.inference_ns);
                        }
                    }
                }
            }
        }
        if self.active.is_none() {
            self.command = [0.0; 3];
        }
        self.emit(k, out)?;
        Ok(Stepped::Published)
    }

    /// Plays step `k` and publishes it. A skill whose chunks carry commands gets the chunk's
    /// command of the step (zero while holding or starved: no chunk, no motion).
    fn emit(&mut self, k: u64, out: &mut dyn Outputs) -> anyhow::Result<()> {
        let src = self.exec.output(k, &mut self.out);
        match src {
            Source::Hold => self.stats.hold_steps += 1,
            Source::Starved => self.stats.starved_steps += 1,
            Source::Chunk { .. } => {}
        }
        if self.active.is_some_and(|a| self.chunk_commands[a]) {
            let mut c = [0.0; 3];
            let playing = matches!(self.cmd_exec.output(k, &mut c), Source::Chunk { .. });
            self.command = if playing && matches!(src, Source::Chunk { .. }) { c } else { [0.0; 3] };
        }
        self.exec.eval(k + 1, &mut self.next);
        if self.have_prev {
            let j = self.prev_out.iter().zip(&self.out).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            self.stats.jump(j);
        }
        self.prev_out.copy_from_slice(&self.out);
        self.have_prev = true;
        self.stats.steps += 1;
        out.publish(k, self.active, &self.out, &self.next, self.command)?;
        let now = self.clock.now_ns();
        if let Some(t) = self.stats.switch_sent_ns.take() {
            self.stats.switch_to_output_ms.push(now.saturating_sub(t) as f64 * 1e-6);
        }
        if self.last_pub_ns > 0 {
            let gap = now.saturating_sub(self.last_pub_ns).max(1);
            let _ = self.stats.gap_hist.record(gap);
            if let Some((_, h)) = self.active.and_then(|a| self.stats.by_skill.get_mut(a)) {
                let _ = h.record(gap);
            }
        }
        self.last_pub_ns = now;
        self.last_step = Some(k);
        Ok(())
    }

    /// The report's skill-layer figures.
    pub fn report(&self) -> serde_json::Value {
        let st = &self.stats;
        serde_json::json!({
            "active": self.active.map(|a| self.names[a].clone()),
            "steps": st.steps,
            "pauses": st.pauses,
            "chunks": st.chunks,
            "hold_steps": st.hold_steps,
            "starved_steps": st.starved_steps,
            "switches": st.switches,
            "switch_to_first_chunk_ms": st.switch_to_first_chunk_ms,
            "switch_to_output_ms": st.switch_to_output_ms,
            "switch_max_step_jump_rad": st.switch_max_step_jump_rad,
            "inference_ms_p50": q_ms(&st.infer_hist, 0.5),
            "inference_ms_p99": q_ms(&st.infer_hist, 0.99),
            "inference_ms_max": max_ms(&st.infer_hist),
            "inference_errors": st.inference_errors,
            "last_inference_error": st.last_error,
            "q_ref_gap_ms_p50": q_ms(&st.gap_hist, 0.5),
            "q_ref_gap_ms_p99": q_ms(&st.gap_hist, 0.99),
            "q_ref_gap_ms_max": max_ms(&st.gap_hist),
            "max_step_jump_rad": st.max_step_jump_rad,
            "unknown_kinds": st.unknown_kinds,
            "by_skill": self.names.iter().zip(&st.by_skill).map(|(n, (inf, gap))| (n.clone(), serde_json::json!({
                "chunks": inf.len(),
                "inference_ms_p50": q_ms(inf, 0.5),
                "inference_ms_p99": q_ms(inf, 0.99),
                "inference_ms_max": max_ms(inf),
                "q_ref_gap_ms_p50": q_ms(gap, 0.5),
                "q_ref_gap_ms_p99": q_ms(gap, 0.99),
                "q_ref_gap_ms_max": max_ms(gap),
            }))).collect::<serde_json::Map<_, _>>(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::executor::ChunkMode;
    use shared_types::Payload;
    use std::cell::{Cell, RefCell};
    use std::collections::VecDeque;
    use std::rc::Rc;
    use std::sync::{Arc, Mutex};

    const L: usize = 50;
    const D: usize = 2;

    /// A clock the test moves; every read advances it by `tick_ns` (so each measured span is known).
    #[derive(Clone)]
    struct FakeClock {
        now: Rc<Cell<u64>>,
        tick_ns: u64,
    }

    impl Clock for FakeClock {
        fn now_ns(&self) -> u64 {
            let t = self.now.get() + self.tick_ns;
            self.now.set(t);
            t
        }
    }

    fn clock(tick_ns: u64) -> FakeClock {
        FakeClock { now: Rc::new(Cell::new(1_000_000_000)), tick_ns }
    }

    /// What a fake skill saw.
    #[derive(Debug, Default)]
    struct Log {
        /// (step, chunk wanted) of every step.
        steps: Vec<(u64, bool)>,
        /// Handover given at each activation.
        activations: Vec<Option<Handover>>,
    }

    /// A skill whose chunk queried at step q is `value(q + i, j) + offset(q)` (consecutive chunks
    /// disagree where the offset changes), with a fixed command and, once stepped, a handover marking it.
    struct FakeSkill {
        name: String,
        offset: Box<dyn Fn(u64) -> f64 + Send>,
        every_tick: bool,
        command: [f64; 3],
        mark: f64,
        stepped: bool,
        log: Arc<Mutex<Log>>,
    }

    fn value(step: u64, j: usize) -> f64 {
        0.01 * step as f64 + 0.5 * j as f64
    }

    fn chunk_of(q: u64, offset: f64, out: &mut [f64]) {
        for i in 0..L {
            for j in 0..D {
                out[i * D + j] = value(q + i as u64, j) + offset;
            }
        }
    }

    impl Skill for FakeSkill {
        fn name(&self) -> &str {
            &self.name
        }
        fn steps_every_tick(&self) -> bool {
            self.every_tick
        }
        fn activate(&mut self, handover: Option<Handover>) {
            self.stepped = false;
            self.log.lock().expect("log").activations.push(handover);
        }
        fn step(
            &mut self,
            k: u64,
            _state: &RobotState,
            _objects: Option<&ObjectStates>,
            chunk: Option<&mut [f64]>,
        ) -> anyhow::Result<[f64; 3]> {
            self.log.lock().expect("log").steps.push((k, chunk.is_some()));
            if let Some(out) = chunk {
                chunk_of(k, (self.offset)(k), out);
            }
            self.stepped = true;
            Ok(self.command)
        }
        fn handover(&self) -> Option<Handover> {
            let m = crate::scripted::V3::new(self.mark, 0.0, 0.0);
            self.stepped.then_some(Handover { bias_in_pelvis_m: [m, m], grip_targets_in_pelvis_m: None })
        }
    }

    /// A fake whose chunk queried at q is offset by `per_step · q`.
    fn fake(name: &str, per_step: f64, every_tick: bool, command: [f64; 3], mark: f64) -> (Box<dyn Skill>, Arc<Mutex<Log>>) {
        fake_with(name, Box::new(move |q| per_step * q as f64), every_tick, command, mark)
    }

    fn fake_with(
        name: &str,
        offset: Box<dyn Fn(u64) -> f64 + Send>,
        every_tick: bool,
        command: [f64; 3],
        mark: f64,
    ) -> (Box<dyn Skill>, Arc<Mutex<Log>>) {
        let log = Arc::new(Mutex::new(Log::default()));
        (Box::new(FakeSkill { name: name.into(), offset, every_tick, command, mark, stepped: false, log: log.clone() }), log)
    }

    /// Objects and frames always there (or a stop, when `stop` is set).
    #[derive(Default)]
    struct FakeInputs {
        objects_asked: Vec<u64>,
        frames_asked: Vec<u64>,
        stop: bool,
    }

    impl StepInputs for FakeInputs {
        fn objects_for(&mut self, seq: u64) -> anyhow::Result<Option<ObjectStates>> {
            self.objects_asked.push(seq);
            Ok((!self.stop).then(ObjectStates::zeroed))
        }
        fn frames_due(&mut self, _image: CameraImage<'_>, due_ns: u64) -> anyhow::Result<bool> {
            self.frames_asked.push(due_ns);
            Ok(!self.stop)
        }
    }

    /// One published step: (step, active skill, q_ref, q_ref_next, command).
    type Published = (u64, Option<usize>, Vec<f64>, Vec<f64>, [f64; 3]);

    /// Every published step and the MotionGoal it makes.
    #[derive(Default)]
    struct Recorder {
        steps: Vec<Published>,
        goals: Vec<MotionGoal>,
    }

    impl Outputs for Recorder {
        fn publish(
            &mut self,
            step: u64,
            active: Option<usize>,
            q_ref: &[f64],
            q_ref_next: &[f64],
            command: [f64; 3],
        ) -> anyhow::Result<()> {
            let mut g = MotionGoal::zeroed();
            // Action joints 0, 1 are robot joints 15, 22; joint 1 masked off.
            ActionJoints { n_robot: 29, action_index: vec![15, 22], mask: vec![true, false] }
                .fill_q_ref(&mut g, step, q_ref, q_ref_next, command);
            self.goals.push(g);
            self.steps.push((step, active, q_ref.to_vec(), q_ref_next.to_vec(), command));
            Ok(())
        }
    }

    fn config(mode: ChunkMode, names: &[&str], every: &[bool], active: Option<usize>, sequence: Vec<(u64, Control)>) -> LayerConfig {
        LayerConfig {
            exec: ExecConfig { mode, chunk_len: L, dim: D, ensemble_k: 0.01, blend_steps: 10, switch_blend_steps: 10 },
            hold: vec![-1.0, -2.0],
            names: names.iter().map(|s| s.to_string()).collect(),
            steps_every_tick: every.to_vec(),
            chunk_commands: vec![false; names.len()],
            active,
            sequence,
        }
    }

    /// Lockstep: the layer with an inline source over `skills`.
    fn lockstep(cfg: LayerConfig, skills: Vec<Box<dyn Skill>>, c: &FakeClock) -> (Layer, InlineSource<FakeInputs>) {
        let layer = Layer::new(cfg, Box::new(c.clone()));
        let src = InlineSource::new(SkillHost::new(skills, L * D), FakeInputs::default(), L * (D + 3), 25.0, Box::new(c.clone()));
        (layer, src)
    }

    /// Runs lockstep steps `steps` (state k at sim time k × 40 ms).
    fn run_lockstep(layer: &mut Layer, src: &mut InlineSource<FakeInputs>, out: &mut Recorder, steps: std::ops::Range<u64>) {
        for k in steps {
            let mut s = RobotState::zeroed();
            s.header.sim_time_ns = k * STEP_NS;
            s.header.seq = k * 8;
            src.set_state(&s);
            assert_eq!(layer.step(k, Some(k), src, out).expect("step"), Stepped::Published);
        }
    }

    fn set_skill(skill: Option<usize>, at_sim_s: f64) -> Control {
        let mut c = Control::new(ControlKind::SetSkill, Some(ServiceKind::Hit));
        match skill {
            Some(i) => c.args[0] = i as f64,
            None => c.args[1] = 1.0,
        }
        c.args[2] = at_sim_s;
        c
    }

    #[test]
    fn lockstep_plays_one_chunk_entry_per_25hz_step_with_dq_ref_the_slope_to_the_next() {
        let c = clock(1000);
        let (s, log) = fake("a", 0.0, false, [0.0; 3], 0.0);
        let (mut layer, mut src) = lockstep(config(ChunkMode::OpenLoop, &["a"], &[false], Some(0), vec![]), vec![s], &c);
        let mut out = Recorder::default();
        run_lockstep(&mut layer, &mut src, &mut out, 0..10);
        // The first chunk is computed at step 0: no hold step.
        assert_eq!(layer.stats().hold_steps, 0);
        assert_eq!(log.lock().expect("log").steps, vec![(0, true)]);
        for (k, (step, active, q, next, _)) in out.steps.iter().enumerate() {
            let k = k as u64;
            assert_eq!((*step, *active), (k, Some(0)));
            assert_eq!(q, &vec![value(k, 0), value(k, 1)]);
            assert_eq!(next, &vec![value(k + 1, 0), value(k + 1, 1)]);
            let g = &out.goals[k as usize];
            assert_eq!(g.header.sim_time_ns, k * 40_000_000);
            assert_eq!((g.q_ref_rad[15], g.q_ref_mask[15]), (value(k, 0), 1));
            // dq_ref = (q_ref(k+1) − q_ref(k)) / 0.04 s = 0.01 / 0.04 rad/s.
            assert!((g.dq_ref_rad_s[15] - 0.25).abs() < 1e-9, "{}", g.dq_ref_rad_s[15]);
            assert_eq!((g.q_ref_mask[22], g.q_ref_rad[22], g.dq_ref_rad_s[22]), (0, 0.0, 0.0), "masked-off joint");
        }
        // Inference time measured on the fake clock: two reads 1 µs apart around the skill.
        assert_eq!(layer.report()["inference_ms_p50"], serde_json::json!(0.001));
    }

    #[test]
    fn open_loop_queries_once_per_chunk_and_plays_each_chunk_to_its_end() {
        let c = clock(1000);
        let (s, log) = fake("a", 1.0, false, [0.0; 3], 0.0);
        let (mut layer, mut src) = lockstep(config(ChunkMode::OpenLoop, &["a"], &[false], Some(0), vec![]), vec![s], &c);
        let mut out = Recorder::default();
        run_lockstep(&mut layer, &mut src, &mut out, 0..120);
        // Latency 0 inline: a chunk covering 0..49 asks for the next at 49 (in hand when it ends).
        assert_eq!(log.lock().expect("log").steps, vec![(0, true), (49, true), (98, true)]);
        assert_eq!(layer.stats().chunks, 3);
        // Step 49 still plays the first chunk (offset 0), step 50 the second (offset 49) from its entry for 50.
        assert_eq!(out.steps[49].2[0], value(49, 0));
        assert_eq!(out.steps[50].2[0], value(50, 0) + 49.0);
        assert!(layer.stats().max_step_jump_rad > 48.0, "the positional reset at the boundary");
    }

    #[test]
    fn temporal_ensemble_queries_every_step_and_averages_oldest_heaviest() {
        let c = clock(1000);
        let (s, log) = fake("a", 1.0, false, [0.0; 3], 0.0);
        let (mut layer, mut src) = lockstep(config(ChunkMode::TemporalEnsemble, &["a"], &[false], Some(0), vec![]), vec![s], &c);
        let mut out = Recorder::default();
        run_lockstep(&mut layer, &mut src, &mut out, 0..3);
        assert_eq!(log.lock().expect("log").steps.len(), 3);
        // Step 2: chunks of 0, 1, 2 (offsets 0, 1, 2), weights exp(−0.01·i), i = 0 the oldest.
        let w: Vec<f64> = (0..3).map(|i| (-0.01 * i as f64).exp()).collect();
        let expect = value(2, 0) + (w[1] + 2.0 * w[2]) / w.iter().sum::<f64>();
        assert!((out.steps[2].2[0] - expect).abs() < 1e-12, "{} vs {expect}", out.steps[2].2[0]);
    }

    #[test]
    fn blend_takes_each_new_chunk_at_once_and_fades_the_disagreement_out() {
        let c = clock(1000);
        // Chunks that agree: blend plays them exactly, one per step.
        let (s, _) = fake("a", 0.0, false, [0.0; 3], 0.0);
        let (mut layer, mut src) = lockstep(config(ChunkMode::Blend, &["a"], &[false], Some(0), vec![]), vec![s], &c);
        let mut out = Recorder::default();
        run_lockstep(&mut layer, &mut src, &mut out, 0..20);
        assert_eq!(layer.stats().chunks, 20, "a chunk per step");
        assert!(out.steps.iter().enumerate().all(|(k, st)| (st.2[0] - value(k as u64, 0)).abs() < 1e-12));
        // Chunks 1 rad apart every other step: without a fade (blend_steps 1) q_ref jumps by ~1 rad,
        // with blend_steps 10 by far less (the new chunk starts from the blended output).
        let jump = |blend_steps: u32| {
            let (s, _) = fake_with("a", Box::new(|q| (q % 2) as f64), false, [0.0; 3], 0.0);
            let mut cfg = config(ChunkMode::Blend, &["a"], &[false], Some(0), vec![]);
            cfg.exec.blend_steps = blend_steps;
            let (mut layer, mut src) = lockstep(cfg, vec![s], &c);
            run_lockstep(&mut layer, &mut src, &mut Recorder::default(), 0..60);
            layer.stats().max_step_jump_rad
        };
        let (hard, faded) = (jump(1), jump(10));
        assert!(hard > 0.99, "{hard}");
        assert!(faded < hard / 5.0, "{faded} vs {hard}");
    }

    #[test]
    fn a_switch_holds_the_q_ref_then_fades_into_the_new_skill_with_the_handover() {
        let c = clock(1000);
        let (a, log_a) = fake("a", 0.0, false, [0.0; 3], 7.0);
        // b's chunks are offset by 0.1 per query step: 1 rad at step 10, a step without the fade.
        let (b, log_b) = fake("b", 0.1, false, [0.0; 3], 0.0);
        let (mut layer, mut src) = lockstep(config(ChunkMode::OpenLoop, &["a", "b"], &[false, false], Some(0), vec![]), vec![a, b], &c);
        let mut out = Recorder::default();
        run_lockstep(&mut layer, &mut src, &mut out, 0..10);
        let held = out.steps[9].2.clone();
        assert!(!layer.control(&set_skill(Some(1), 0.0), true), "a switch is not a stop");
        assert_eq!(layer.active(), Some(1));
        run_lockstep(&mut layer, &mut src, &mut out, 10..30);
        // b is activated once, with what a handed over; a was activated once at the start.
        let la = log_a.lock().expect("log");
        let lb = log_b.lock().expect("log");
        assert_eq!(la.activations, vec![None]);
        assert_eq!(lb.activations.len(), 1);
        let h = lb.activations[0].expect("a's handover");
        assert_eq!(h.bias_in_pelvis_m[0].x, 7.0);
        // b's first chunk (queried at 10) starts from the held q_ref and fades over 10 steps.
        assert_eq!(lb.steps[0], (10, true));
        assert!(out.steps[10].2.iter().zip(&held).all(|(a, b)| (a - b).abs() < 1e-12), "the first step after the switch is the held q_ref");
        for k in 10..21u64 {
            let w = 1.0 - (k - 10) as f64 / 10.0;
            let expect = value(k, 0) + 1.0 + w * (held[0] - value(10, 0) - 1.0);
            assert!((out.steps[k as usize].2[0] - expect).abs() < 1e-12, "step {k}");
        }
        let st = layer.stats();
        assert_eq!((st.switches, st.chunks), (1, 2));
        // Fake clock: switch → first chunk of b = the reads in between (1 µs each).
        let r = layer.report();
        assert_eq!(r["active"], "b");
        assert!(r["switch_to_first_chunk_ms"][0].as_f64().expect("measured") > 0.0);
    }

    #[test]
    fn a_sequence_entry_switches_at_the_first_step_at_or_after_its_time() {
        let c = clock(1000);
        let (a, _) = fake("a", 0.0, false, [0.0; 3], 0.0);
        let (b, log_b) = fake("b", 0.0, false, [0.0; 3], 0.0);
        let names: Vec<String> = vec!["a".into(), "b".into()];
        let seq = sequence_controls(&[(1.0, "b".into()), (2.02, "none".into())], &names).expect("sequence");
        let (mut layer, mut src) = lockstep(config(ChunkMode::OpenLoop, &["a", "b"], &[false, false], Some(0), seq), vec![a, b], &c);
        let mut out = Recorder::default();
        run_lockstep(&mut layer, &mut src, &mut out, 0..60);
        assert_eq!(out.steps[24].1, Some(0));
        assert_eq!(out.steps[25].1, Some(1), "1.0 s = step 25");
        assert_eq!(log_b.lock().expect("log").steps[0], (25, true));
        // 2.02 s lies between steps 50 (2.00 s) and 51 (2.04 s): none from step 51 on, holding.
        assert_eq!(out.steps[50].1, Some(1));
        assert_eq!((out.steps[51].1, out.steps[51].2.clone()), (None, out.steps[50].2.clone()));
        assert_eq!(layer.stats().switches, 2);
        let e = sequence_controls(&[(1.0, "c".into())], &names).expect_err("refused").to_string();
        assert!(e.contains("'c'") && e.contains("[\"a\", \"b\"]"), "{e}");
    }

    #[test]
    fn a_stamped_switch_waits_in_lockstep_for_the_first_step_after_its_sim_time_and_applies_at_once_otherwise() {
        let c = clock(1000);
        let (a, _) = fake("a", 0.0, false, [0.0; 3], 0.0);
        let (b, _) = fake("b", 0.0, false, [0.0; 3], 0.0);
        let (mut layer, mut src) = lockstep(config(ChunkMode::OpenLoop, &["a", "b"], &[false, false], Some(0), vec![]), vec![a, b], &c);
        let mut out = Recorder::default();
        run_lockstep(&mut layer, &mut src, &mut out, 0..3);
        layer.control(&set_skill(Some(1), 0.5), true);
        assert_eq!(layer.active(), Some(0), "deferred");
        run_lockstep(&mut layer, &mut src, &mut out, 3..14);
        // Step 12 is 0.48 s, step 13 0.52 s > 0.5 s.
        assert_eq!((out.steps[12].1, out.steps[13].1), (Some(0), Some(1)));
        // Without deferral (realtime) the same control applies at the next step.
        layer.control(&set_skill(Some(0), 99.0), false);
        assert_eq!(layer.active(), Some(0));
    }

    #[test]
    fn stop_for_hit_or_for_all_stops_and_a_stop_for_another_service_does_not() {
        let c = clock(1000);
        let (a, _) = fake("a", 0.0, false, [0.0; 3], 0.0);
        let (mut layer, _) = lockstep(config(ChunkMode::OpenLoop, &["a"], &[false], Some(0), vec![]), vec![a], &c);
        for (target, stops) in [(Some(ServiceKind::Hit), true), (None, true), (Some(ServiceKind::Pd), false)] {
            assert_eq!(layer.control(&Control::new(ControlKind::Stop, target), true), stops, "target {target:?}");
        }
        // SET_SKILL for another service is not ours.
        let mut other = set_skill(None, 0.0);
        other.set_target(Some(ServiceKind::Pd));
        layer.control(&other, false);
        assert_eq!((layer.active(), layer.stats().switches), (Some(0), 0));
        // A kind from a newer build is counted and ignored.
        let mut unknown = set_skill(None, 0.0);
        unknown.kind = 99;
        assert!(!layer.control(&unknown, false));
        assert_eq!((layer.active(), layer.stats().switches, layer.stats().unknown_kinds), (Some(0), 0, 1));
    }

    #[test]
    fn none_holds_the_q_ref_queries_nothing_and_zeroes_the_command() {
        let c = clock(1000);
        let (a, log) = fake("a", 0.0, true, [0.3, 0.1, -0.2], 0.0);
        let (mut layer, mut src) = lockstep(config(ChunkMode::OpenLoop, &["a"], &[true], Some(0), vec![]), vec![a], &c);
        let mut out = Recorder::default();
        run_lockstep(&mut layer, &mut src, &mut out, 0..5);
        assert_eq!(out.steps[4].4, [0.3, 0.1, -0.2]);
        layer.control(&set_skill(None, 0.0), true);
        run_lockstep(&mut layer, &mut src, &mut out, 5..10);
        assert_eq!(log.lock().expect("log").steps.len(), 5, "no step of any skill after none");
        for k in 5..10 {
            assert_eq!((out.steps[k].1, out.steps[k].4, out.steps[k].2.clone()), (None, [0.0; 3], out.steps[4].2.clone()));
        }
    }

    #[test]
    fn a_skill_stepping_every_tick_is_stepped_between_chunks_inline_and_its_command_is_published() {
        let c = clock(1000);
        let (a, log) = fake("a", 0.0, true, [0.1, 0.0, 0.05], 0.0);
        let (mut layer, mut src) = lockstep(config(ChunkMode::OpenLoop, &["a"], &[true], Some(0), vec![]), vec![a], &c);
        let mut out = Recorder::default();
        run_lockstep(&mut layer, &mut src, &mut out, 0..60);
        let steps = log.lock().expect("log").steps.clone();
        assert_eq!(steps.len(), 60);
        assert_eq!(steps.iter().filter(|s| s.1).map(|s| s.0).collect::<Vec<_>>(), vec![0, 49]);
        assert_eq!(layer.stats().chunks, 2, "a chunk only where the executor wants one");
        assert!(out.steps.iter().all(|s| s.4 == [0.1, 0.0, 0.05]));
        assert!(out.goals.iter().all(|g| (g.vx_m_s, g.vy_m_s, g.yaw_rate_rad_s) == (0.1, 0.0, 0.05)));
        // It needs no objects: none were waited for.
        assert!(src.inputs.objects_asked.is_empty());
    }

    #[test]
    fn a_stop_while_waiting_for_the_steps_inputs_publishes_nothing() {
        let c = clock(1000);
        struct Cams(Vec<f32>);
        impl Skill for Cams {
            fn name(&self) -> &str {
                "cams"
            }
            fn camera_image(&mut self) -> Option<CameraImage<'_>> {
                Some(CameraImage { width_px: 1, height_px: 1, data: &mut self.0 })
            }
            fn step(&mut self, _k: u64, _s: &RobotState, _o: Option<&ObjectStates>, chunk: Option<&mut [f64]>) -> anyhow::Result<[f64; 3]> {
                if let Some(c) = chunk {
                    c.iter_mut().for_each(|x| *x = 0.0);
                }
                Ok([0.0; 3])
            }
        }
        let (mut layer, mut src) =
            lockstep(config(ChunkMode::OpenLoop, &["cams"], &[false], Some(0), vec![]), vec![Box::new(Cams(vec![0.0; 6]))], &c);
        let mut out = Recorder::default();
        let mut s = RobotState::zeroed();
        s.header.sim_time_ns = 3 * STEP_NS + 1_000_000;
        src.set_state(&s);
        src.inputs.stop = true;
        assert_eq!(layer.step(3, Some(3), &mut src, &mut out).expect("step"), Stepped::Stopped);
        assert!(out.steps.is_empty());
        // It waited for the frame due at that step (25 Hz: the one at 0.12 s).
        assert_eq!(src.inputs.frames_asked, vec![120_000_000]);
        src.inputs.stop = false;
        assert_eq!(layer.step(3, Some(3), &mut src, &mut out).expect("step"), Stepped::Published);
        assert_eq!(out.steps.len(), 1);
    }

    /// Realtime's source, faked: a query is computed `latency` steps after it was sent.
    struct Async {
        ready: bool,
        latency: u64,
        pending: VecDeque<(Query, u64)>,
        arrived: VecDeque<Done>,
        sent: Vec<u64>,
        now: Rc<RefCell<u64>>,
        fail_next: bool,
    }

    impl Async {
        fn advance(&mut self, k: u64) {
            while let Some(&(q, at)) = self.pending.front() {
                if k < at + self.latency {
                    break;
                }
                self.pending.pop_front();
                let mut buf = vec![0.0; L * D];
                chunk_of(at, at as f64, &mut buf);
                let error = std::mem::take(&mut self.fail_next).then(|| "inference failed".to_string());
                self.arrived.push_back(Done {
                    skill: q.skill,
                    query_step: at,
                    buf,
                    inference_ns: self.latency * STEP_NS,
                    error,
                    command: [0.0; 3],
                });
            }
        }
    }

    impl ChunkSource for Async {
        fn inline(&self) -> bool {
            false
        }
        fn ready(&self) -> bool {
            self.ready
        }
        fn query(&mut self, q: Query) -> anyhow::Result<Answer<'_>> {
            if !self.pending.is_empty() {
                return Ok(Answer::Refused);
            }
            let k = *self.now.borrow();
            self.sent.push(k);
            self.pending.push_back((q, k));
            Ok(Answer::Sent)
        }
        fn arrived(&mut self) -> Option<Done> {
            self.arrived.pop_front()
        }
    }

    fn realtime(mode: ChunkMode, latency: u64) -> (Layer, Async, Recorder) {
        let c = clock(1000);
        let layer = Layer::new(config(mode, &["a", "b"], &[false, false], Some(0), vec![]), Box::new(c));
        let src = Async {
            ready: true,
            latency,
            pending: VecDeque::new(),
            arrived: VecDeque::new(),
            sent: vec![],
            now: Rc::new(RefCell::new(0)),
            fail_next: false,
        };
        (layer, src, Recorder::default())
    }

    fn run_realtime(layer: &mut Layer, src: &mut Async, out: &mut Recorder, steps: std::ops::Range<u64>) {
        for k in steps {
            *src.now.borrow_mut() = k;
            src.advance(k);
            layer.step(k, Some(k), src, out).expect("step");
        }
    }

    #[test]
    fn realtime_a_late_chunk_is_played_aligned_in_time_and_its_latency_schedules_the_next_query() {
        let (mut layer, mut src, mut out) = realtime(ChunkMode::OpenLoop, 3);
        run_realtime(&mut layer, &mut src, &mut out, 0..60);
        // Held until the chunk queried at 0 arrives at 3; step 3 plays its entry for step 3.
        assert_eq!(layer.stats().hold_steps, 3);
        assert_eq!(out.steps[2].2, vec![-1.0, -2.0]);
        assert_eq!(out.steps[3].2[0], value(3, 0));
        // Latency 3 steps: the next query at 46 (46 + 3 + 1 ≥ 50), in hand at 49, played from 50.
        assert_eq!(src.sent, vec![0, 46]);
        assert_eq!(out.steps[49].2[0], value(49, 0));
        assert_eq!(out.steps[50].2[0], value(50, 0) + 46.0);
        assert_eq!(layer.report()["inference_ms_p50"].as_f64().map(|v| (v - 120.0).abs() < 0.1), Some(true));
    }

    #[test]
    fn realtime_queries_only_once_the_inference_thread_has_inputs_and_never_while_one_is_out() {
        let (mut layer, mut src, mut out) = realtime(ChunkMode::TemporalEnsemble, 4);
        src.ready = false;
        run_realtime(&mut layer, &mut src, &mut out, 0..5);
        assert!(src.sent.is_empty());
        assert_eq!(layer.stats().hold_steps, 5);
        src.ready = true;
        run_realtime(&mut layer, &mut src, &mut out, 5..20);
        // Temporal ensemble asks as often as inference allows: one out at a time, 4 steps each.
        assert_eq!(src.sent, vec![5, 9, 13, 17]);
    }

    #[test]
    fn realtime_a_failed_chunk_is_counted_and_a_chunk_of_a_skill_no_longer_active_is_dropped() {
        let (mut layer, mut src, mut out) = realtime(ChunkMode::OpenLoop, 2);
        src.fail_next = true;
        run_realtime(&mut layer, &mut src, &mut out, 0..3);
        assert_eq!((layer.stats().inference_errors, layer.stats().chunks), (1, 0));
        assert_eq!(layer.report()["last_inference_error"], "inference failed");
        // A query for a is out (sent at 2); switching to b before it arrives drops it.
        layer.control(&set_skill(Some(1), 0.0), false);
        run_realtime(&mut layer, &mut src, &mut out, 3..5);
        assert_eq!(layer.stats().chunks, 0, "a's chunk dropped");
        run_realtime(&mut layer, &mut src, &mut out, 5..10);
        assert_eq!(layer.stats().chunks, 1, "b's first chunk taken");
    }

    #[test]
    fn the_host_activates_once_per_switch_and_hands_the_newest_handover_to_the_next_skill() {
        let (a, log_a) = fake("a", 0.0, true, [0.0; 3], 1.0);
        let (b, log_b) = fake("b", 0.0, true, [0.0; 3], 2.0);
        let mut host = SkillHost::new(vec![a, b], L * D);
        let s = RobotState::zeroed();
        for _ in 0..3 {
            host.answer(&Query { skill: 0, activation: 0, chunk: false, last_command: [0.0; 3] }, &s, None, None).expect("a");
        }
        assert_eq!(log_a.lock().expect("log").activations, vec![None]);
        assert_eq!(host.handover().map(|h| h.bias_in_pelvis_m[0].x), Some(1.0));
        host.answer(&Query { skill: 1, activation: 1, chunk: false, last_command: [0.0; 3] }, &s, None, None).expect("b");
        assert_eq!(log_b.lock().expect("log").activations[0].map(|h| h.bias_in_pelvis_m[0].x), Some(1.0));
        assert_eq!(host.handover().map(|h| h.bias_in_pelvis_m[0].x), Some(2.0));
        // Back to a under a new activation: it starts over with b's handover.
        host.answer(&Query { skill: 0, activation: 2, chunk: false, last_command: [0.0; 3] }, &s, None, None).expect("a again");
        assert_eq!(log_a.lock().expect("log").activations[1].map(|h| h.bias_in_pelvis_m[0].x), Some(2.0));
    }

    /// A learned-style skill: its chunk queried at q holds the joints of `chunk_of(q, 0)` and the
    /// command (0.1·(q+i), 0, last yaw-rate command + 1) for step q+i; it logs the last commands it got.
    struct CmdSkill {
        last: Arc<Mutex<Vec<[f64; 3]>>>,
        got: [f64; 3],
    }

    impl Skill for CmdSkill {
        fn name(&self) -> &str {
            "learned"
        }
        fn steps_every_tick(&self) -> bool {
            true
        }
        fn chunk_commands(&self) -> bool {
            true
        }
        fn set_last_command(&mut self, c: [f64; 3]) {
            self.got = c;
            self.last.lock().expect("log").push(c);
        }
        fn step(&mut self, k: u64, _s: &RobotState, _o: Option<&ObjectStates>, chunk: Option<&mut [f64]>) -> anyhow::Result<[f64; 3]> {
            if let Some(out) = chunk {
                assert_eq!(out.len(), L * (D + 3), "the whole chunk buffer");
                chunk_of(k, 0.0, &mut out[..L * D]);
                for i in 0..L {
                    out[L * D + 3 * i..L * D + 3 * i + 3].copy_from_slice(&[0.1 * (k + i as u64) as f64, 0.0, self.got[2] + 1.0]);
                }
            }
            Ok([9.0; 3])
        }
    }

    #[test]
    fn a_skill_whose_chunks_carry_commands_gets_each_steps_command_played_and_its_last_command_back() {
        let c = clock(1000);
        let last = Arc::new(Mutex::new(Vec::new()));
        let skill: Box<dyn Skill> = Box::new(CmdSkill { last: last.clone(), got: [0.0; 3] });
        let mut cfg = config(ChunkMode::OpenLoop, &["learned"], &[true], None, vec![]);
        cfg.chunk_commands = vec![true];
        let (mut layer, mut src) = lockstep(cfg, vec![skill], &c);
        let mut out = Recorder::default();
        run_lockstep(&mut layer, &mut src, &mut out, 0..3);
        // No skill active: no command.
        assert!(out.steps.iter().all(|p| p.4 == [0.0; 3]));
        layer.control(&set_skill(Some(0), 0.0), false);
        run_lockstep(&mut layer, &mut src, &mut out, 3..12);
        // Open loop: one chunk queried at 3; step k plays its command for k, not the 9s step returns.
        for p in &out.steps[3..] {
            let k = p.0;
            assert!((p.4[0] - 0.1 * k as f64).abs() < 1e-12 && p.4[1] == 0.0 && p.4[2] == 1.0, "step {k}: {:?}", p.4);
        }
        // The skill got the command published at the step before each of its steps: 0 at its first.
        let got = last.lock().expect("log").clone();
        assert_eq!(got[0], [0.0; 3]);
        assert!((got[1][0] - 0.3).abs() < 1e-12 && got[1][2] == 1.0, "{:?}", got[1]);
        // Switched off: the command drops to zero at once.
        layer.control(&set_skill(None, 0.0), false);
        run_lockstep(&mut layer, &mut src, &mut out, 12..14);
        assert_eq!(out.steps.last().map(|p| p.4), Some([0.0; 3]));
        // Its own figures in the report: one chunk, inference timed by the fake clock.
        let r = layer.report();
        assert_eq!(r["by_skill"]["learned"]["chunks"], 1, "{r}");
        assert!(r["by_skill"]["learned"]["inference_ms_p50"].as_f64().is_some_and(|v| v > 0.0), "{r}");
    }
}
