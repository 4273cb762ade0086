//! The supervisor of one run as a state machine: service slots ([`SlotState`]), the live swap
//! ([`SwapPhase`]), restart backoff, the ctl requests, the watchdog and fall counting. It owns a
//! [`Clock`], the [`Children`] and an [`Outbox`]; [`crate::supervise::run`] feeds it what iceoryx2 brings
//! (service status, PD status, robot state, ctl requests) and calls [`Supervisor::step`] every
//! millisecond. Unit tests drive it with a fake clock and fake children.

use crate::ports::{ChildProc, Children, Clock, ExitHow, Outbox, SpawnRequest};
use crate::slot::{Slot, SlotState};
use crate::swap::{close_window, precheck, OldInstance, Swap, SwapPhase, SwapRefused, SwapStep, SwapWindow, WINDOW_AFTER_NS};
use rt_common::config::Mode;
use rt_pipeline::hosts::Host;
use rt_pipeline::Pipeline;
use serde_json::{json, Value};
use shared_types::{
    ControlKind, CtlKind, CtlRequest, FsmCause, FsmEvent, FsmState, PdStage, PdStatus, ServiceKind, ServiceStatus, UnknownKind,
};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What the supervisor of one run works from.
#[derive(Debug, Clone)]
pub struct Settings {
    /// Run id (namespace).
    pub run_id: String,
    /// Run folder (instance logs, swapped configs).
    pub run_dir: PathBuf,
    /// The resolved pipeline file every first instance reads.
    pub pipeline_file: PathBuf,
    /// The pipeline.
    pub pipeline: Pipeline,
    /// The resolved pipeline as TOML (a swap's `--set`s apply to it).
    pub base_toml: toml::Value,
    /// A recorder runs (recording to an MCAP).
    pub recording: bool,
    /// Monotonic ns when the supervisor process started (start-up time).
    pub t0_ns: u64,
    /// A two-host run: this supervisor's host (it starts that host's services and the gateway); None: one host.
    pub host: Option<Host>,
}

/// The services of a run in start order: `supervisor.start_order`, the skill layer before the tracker
/// (after the sim: it needs the robot description and the frames), the recorder first when recording. On one
/// host of a two-host run: that host's services only (`[hosts]`), the gateway first.
pub fn start_order_on(p: &Pipeline, recording: bool, host: Option<Host>) -> Vec<String> {
    let mut order = start_order(p, recording);
    if let (Some(h), Some(hosts)) = (host, p.hosts.as_ref()) {
        order.retain(|s| hosts.host_of(s.strip_prefix("tracker-").map_or(s, |_| "tracker")) == h);
        order.insert(0, GATEWAY.into());
    }
    order
}

/// The service name of a two-host run's gateway.
pub const GATEWAY: &str = "gateway";

/// [`start_order_on`] for one host.
pub fn start_order(p: &Pipeline, recording: bool) -> Vec<String> {
    let mut order: Vec<String> = p.supervisor.start_order.clone();
    order.retain(|s| s != "recorder");
    if p.hit.is_some() && !order.iter().any(|s| s == "hit") {
        let at = order.iter().position(|s| s == "tracker").unwrap_or(order.len());
        order.insert(at, "hit".into());
    }
    // The further policies' trackers right after the first.
    if let Some(at) = order.iter().position(|s| s == "tracker") {
        for k in (1..p.policy_names().len()).rev() {
            order.insert(at + 1, p.tracker_service(k));
        }
    }
    if recording {
        order.insert(0, "recorder".into());
    }
    order
}

/// Why the run could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartupError {
    /// A service exited before every service was READY.
    #[error("{service} exited during start-up ({how}); its log ({}) ends:\n{tail}", log.display())]
    Exited {
        /// The service.
        service: String,
        /// How it ended.
        how: &'static str,
        /// Its instance log.
        log: PathBuf,
        /// The log's last lines (with a hint for a missing shared library).
        tail: String,
    },
    /// Not every service was READY within `supervisor.ready_timeout_s`.
    #[error("not ready after {timeout_s} s: {}", waiting.join(", "))]
    NotReady {
        /// The timeout, s.
        timeout_s: f64,
        /// The services not READY.
        waiting: Vec<String>,
    },
}

/// What the watch loop does after a [`Supervisor::step`].
#[derive(Debug, Clone, PartialEq)]
pub enum Flow {
    /// Keep watching.
    Continue,
    /// The sim exited cleanly: the run is over.
    SimFinished,
    /// A service the run cannot do without (sim, pd) was given up: the reason.
    Failed(String),
}

/// The supervisor's own figures for the summary.
#[derive(Debug, Clone, PartialEq)]
pub struct Figures {
    /// Restarts per service.
    pub restarts: BTreeMap<String, u32>,
    /// One entry per swap (with its window's PD figures).
    pub swaps: Vec<Value>,
    /// From noticing a crash to the restarted instance's READY, ms, per service.
    pub restart_ms: BTreeMap<String, Vec<f64>>,
    /// Falls seen (base below `sim.fall_z_m`, counted again after rising 0.1 m above it).
    pub falls: u32,
    /// Times the PD's watchdog reached DAMP.
    pub damping_episodes: u32,
    /// When GO was sent, monotonic ns (0: never).
    pub go_ns: u64,
}

/// What the supervisor has seen of the robot and the PD.
#[derive(Debug, Clone, Copy)]
struct Watch {
    last_stage: PdStage,
    last_pd: Option<PdStatus>,
    /// Status messages with a kind code this build does not know (ignored).
    unknown_kinds: u64,
    falls: u32,
    damping_episodes: u32,
    upright: bool,
    base: [f64; 3],
}

/// The supervisor of one run.
pub struct Supervisor<C: Clock, K: Children, O: Outbox> {
    /// The clock.
    pub clock: C,
    /// The child processes.
    pub children: K,
    /// Where control messages, replies and log lines go.
    pub out: O,
    cfg: Settings,
    slots: Vec<Slot<K::Child>>,
    swap: Option<Swap<K::Child>>,
    windows: Vec<SwapWindow>,
    swaps_done: Vec<Value>,
    command: Option<[f64; 3]>,
    mark_seq: u64,
    restart_ms: BTreeMap<String, Vec<f64>>,
    /// A two-host run: the epoch of the other host's skill layer last seen ready (its statuses cross).
    remote_hit_epoch: Option<u32>,
    watch: Watch,
    ready_deadline_ns: u64,
    go_ns: u64,
    /// The run epoch sent with GO (monotonic ns; 0: none, lockstep or the independent schedule).
    run_epoch_ns: u64,
    fsm: FsmRequests,
    /// Velocity commands from input devices: the latest request and its shaper (rate limit; the tracker
    /// clamps to its policy's ranges).
    input_cmd: Option<[f64; 3]>,
    shaper: rt_input::CommandShaper,
    /// The newest robot state's wireless-remote bytes, until the watch loop takes them.
    remote_bytes: Option<[u8; 40]>,
}

/// Input devices' velocity commands: at most these, m/s, m/s, rad/s (the tracker clamps further to its
/// policy's `[command] clamp`), changing by at most these per second.
const INPUT_COMMAND_MAX: [f64; 3] = [1.5, 1.0, 2.0];
const INPUT_COMMAND_RATES: rt_input::CommandRates = rt_input::CommandRates { vx_m_s2: 1.0, vy_m_s2: 1.0, yaw_rad_s2: 2.0 };

/// How long a state machine request waits for the PD's answer, ns.
const FSM_ANSWER_NS: u64 = 1_000_000_000;

/// State machine requests sent to the PD and not answered yet.
#[derive(Debug, Default)]
struct FsmRequests {
    next_id: u32,
    /// (id sent to the PD, ctl request id, answer deadline, what was asked: a state or `switch NAME`).
    pending: Vec<(u32, u64, u64, String)>,
}

fn log_tail(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

impl<C: Clock, K: Children, O: Outbox> Supervisor<C, K, O> {
    /// A supervisor with one slot per service of [`start_order`]; nothing started yet.
    pub fn new(cfg: Settings, clock: C, children: K, out: O) -> Self {
        let p = &cfg.pipeline;
        let slots = start_order_on(p, cfg.recording, cfg.host)
            .iter()
            .map(|n| Slot::new(n, cfg.pipeline_file.clone(), p.supervisor.binaries.get(n.as_str()).cloned()))
            .collect();
        Supervisor {
            clock,
            children,
            out,
            slots,
            swap: None,
            windows: Vec::new(),
            swaps_done: Vec::new(),
            command: None,
            mark_seq: 0,
            restart_ms: BTreeMap::new(),
            remote_hit_epoch: None,
            watch: Watch {
                last_stage: PdStage::Waiting,
                last_pd: None,
                unknown_kinds: 0,
                falls: 0,
                damping_episodes: 0,
                upright: true,
                base: [0.0; 3],
            },
            ready_deadline_ns: 0,
            go_ns: 0,
            run_epoch_ns: 0,
            fsm: FsmRequests::default(),
            input_cmd: None,
            remote_bytes: None,
            shaper: rt_input::CommandShaper::new(rt_input::CommandRanges::symmetric(INPUT_COMMAND_MAX), INPUT_COMMAND_RATES)
                .expect("the input command limits are valid constants"),
            cfg,
        }
    }

    /// The service slots, in start order.
    pub fn slots(&self) -> &[Slot<K::Child>] {
        &self.slots
    }

    /// The slot of `service`.
    pub fn slot(&self, service: &str) -> Option<&Slot<K::Child>> {
        self.slots.iter().find(|s| s.name == service)
    }

    /// The swap in progress, if any.
    pub fn swap_phase(&self) -> Option<SwapPhase> {
        self.swap.as_ref().map(|s| s.phase)
    }

    /// Sim time of the newest PD status, s (0 before any).
    pub fn sim_s(&self) -> f64 {
        self.watch.last_pd.map(|s| s.header.sim_time_ns as f64 * 1e-9).unwrap_or(0.0)
    }

    /// Starts an instance in slot `i` under its next epoch.
    fn spawn_slot(&mut self, i: usize) -> anyhow::Result<()> {
        let s = &mut self.slots[i];
        s.epochs_used += 1;
        s.epoch = s.epochs_used;
        let fsm_resume = if s.name == "pd" {
            self.watch.last_pd.and_then(|st| FsmState::try_from(st.fsm_state).ok()).map(FsmState::as_str)
        } else {
            None
        };
        let policy_slot = self.cfg.pipeline.slot_of_service(&s.name).filter(|&k| k > 0);
        let resume_policy = if s.name == "pd" { self.watch.last_pd.map(|st| st.active_policy as usize) } else { None };
        let req = SpawnRequest {
            service: &s.name,
            epoch: s.epoch,
            pipeline_file: &s.pipeline_file,
            binary: s.binary.as_deref(),
            fsm_resume,
            policy_slot,
            resume_policy,
            run_epoch_ns: (self.run_epoch_ns > 0).then_some(self.run_epoch_ns),
        };
        let child = self.children.spawn(&req)?;
        s.started_ns = self.clock.now_ns();
        s.pid = child.pid();
        s.child = Some(child);
        s.state = SlotState::Starting;
        self.out.info(&format!("started {} (pid {}, epoch {})", s.name, s.pid, s.epoch));
        Ok(())
    }

    /// Starts every service in order and logs the `start` event; the READY deadline starts now.
    pub fn spawn_all(&mut self) -> anyhow::Result<()> {
        for i in 0..self.slots.len() {
            self.spawn_slot(i)?;
        }
        let p = &self.cfg.pipeline;
        let services: Vec<Value> = self.slots.iter().map(|s| json!({"name": s.name, "pid": s.pid, "epoch": s.epoch})).collect();
        let ev = json!({"event": "start", "pipeline": p.name, "mode": p.mode.as_str(), "run_id": self.cfg.run_id, "services": services});
        self.ready_deadline_ns = self.clock.now_ns() + (p.supervisor.ready_timeout_s * 1e9) as u64;
        self.out.event(ev);
        Ok(())
    }

    /// Start-up: `Ok(true)` once every service is READY; an error when one exited or the READY deadline passed.
    pub fn poll_startup(&mut self) -> Result<bool, StartupError> {
        for i in 0..self.slots.len() {
            let Some(how) = self.slots[i].child.as_mut().and_then(|c| c.try_exit()) else { continue };
            let s = &mut self.slots[i];
            s.child = None;
            let log = self.cfg.run_dir.join(format!("{}.{}.log", s.name, s.epoch));
            let mut tail = log_tail(&log, 6);
            if tail.contains("error while loading shared libraries") {
                tail.push_str(
                    "\n(hint: libmujoco.so.3.17.0 and libonnxruntime.so.1.31.1 come from the PyPI wheels in .venv: run scripts/setup, \
                     and start through scripts/start, which sets LD_LIBRARY_PATH and ORT_DYLIB_PATH to build/lib)",
                );
            }
            let how = if how.is_clean() { "exited" } else { how.describe() };
            return Err(StartupError::Exited { service: s.name.clone(), how, log, tail });
        }
        if self.slots.iter().all(|s| s.state.is_ready()) {
            return Ok(true);
        }
        if self.clock.now_ns() > self.ready_deadline_ns {
            let waiting = self.slots.iter().filter(|s| !s.state.is_ready()).map(|s| s.name.clone()).collect();
            return Err(StartupError::NotReady { timeout_s: self.cfg.pipeline.supervisor.ready_timeout_s, waiting });
        }
        Ok(false)
    }

    /// GO's arguments: the run epoch (monotonic ns) in `args[0]` on the shared realtime schedule, else 0.
    fn go_args(&self) -> [f64; 4] {
        [self.run_epoch_ns as f64, 0.0, 0.0, 0.0]
    }

    /// Every service READY: all run, GO to all.
    pub fn go(&mut self) {
        for s in self.slots.iter_mut() {
            s.state = SlotState::Running;
        }
        let now = self.clock.now_ns();
        self.out.info(&format!("all services ready after {:.3} s; GO", now.saturating_sub(self.cfg.t0_ns) as f64 * 1e-9));
        let p = &self.cfg.pipeline;
        if p.mode == rt_common::config::Mode::Realtime && p.schedule.shared() {
            // The run epoch: every realtime process's deadlines are derived from it (rt_common::schedule).
            self.run_epoch_ns = now + (p.schedule.lead_ms * 1e6) as u64;
        }
        self.out.control(ControlKind::Go, None, 0, self.go_args());
        self.go_ns = now;
    }

    /// A service instance's status report (only its slot's current epoch counts).
    pub fn on_status(&mut self, st: &ServiceStatus) {
        let (kind, state) = match (st.kind(), st.state()) {
            (Ok(k), Ok(s)) => (k, s),
            (Err(e), _) | (_, Err(e)) => return self.unknown_kind("service status", e),
        };
        let name = if kind == ServiceKind::Tracker && (st.instance as usize) < self.cfg.pipeline.policy_names().len() {
            self.cfg.pipeline.tracker_service(st.instance as usize)
        } else {
            kind.as_str().to_string()
        };
        if self.cfg.host.is_some() && !self.slots.iter().any(|s| s.name == name) {
            return self.on_remote_status(kind, state, st.header.epoch);
        }
        // Both hosts run a gateway: the other host's (its statuses cross with the skill layer's) is not ours.
        let ours = |s: &Slot<K::Child>| kind != ServiceKind::Gateway || s.pid == st.pid;
        if let Some(s) = self.slots.iter_mut().find(|s| s.name == name && s.epoch == st.header.epoch && s.child.is_some() && ours(s)) {
            s.state = s.state.on_report(state);
        }
    }

    /// A status of a service on the other host of a two-host run: its skill layer ready (first start, restart)
    /// gets the top layer's active skill, as a local one would.
    fn on_remote_status(&mut self, kind: ServiceKind, state: shared_types::ServiceState, epoch: u32) {
        use shared_types::ServiceState::{Ready, Running};
        if kind == ServiceKind::Hit && matches!(state, Ready | Running) && self.remote_hit_epoch != Some(epoch) {
            self.remote_hit_epoch = Some(epoch);
            self.out.resend_skill();
            let sim_s = self.sim_s();
            self.out.event(json!({"event": "remote_ready", "service": "hit", "epoch": epoch, "sim_time_s": sim_s}));
        }
    }

    /// A message with a kind code this build does not know: counted (`ctl status`: `unknown_kinds`) and
    /// ignored; the first one is logged.
    fn unknown_kind(&mut self, what: &str, e: UnknownKind) {
        self.watch.unknown_kinds += 1;
        if self.watch.unknown_kinds == 1 {
            self.out.info(&format!("ignoring a {what} message: {e} (further ones are only counted)"));
        }
    }

    /// The newest robot state's wireless-remote bytes (a bridge's; all zero in MuJoCo), kept for
    /// [`Supervisor::take_remote_bytes`].
    pub fn on_remote_bytes(&mut self, bytes: [u8; 40]) {
        self.remote_bytes = Some(bytes);
    }

    /// The wireless-remote bytes of the newest robot state since the last call.
    pub fn take_remote_bytes(&mut self) -> Option<[u8; 40]> {
        self.remote_bytes.take()
    }

    /// The newest robot state: counts falls (below `sim.fall_z_m`; upright again 0.1 m above it).
    pub fn on_robot_state(&mut self, base_in_world_m: [f64; 3], sim_time_ns: u64) {
        let w = &mut self.watch;
        w.base = base_in_world_m;
        let z = base_in_world_m[2];
        // A bridge has no ground-truth base pose (NaN): nothing to count.
        let Some(fall_z) = self.cfg.pipeline.fall_z_m() else { return };
        if w.upright && z < fall_z {
            w.upright = false;
            w.falls += 1;
            let ev = json!({"event": "fall", "sim_time_s": sim_time_ns as f64 * 1e-9, "base": base_in_world_m, "falls": w.falls});
            self.out.event(ev);
        } else if !w.upright && z > fall_z + 0.1 {
            w.upright = true;
        }
    }

    /// A PD status: watchdog stage changes are logged, DAMP counted; the newest one is kept.
    pub fn on_pd_status(&mut self, st: &PdStatus) {
        let stage = match st.stage() {
            Ok(stage) => stage,
            Err(e) => return self.unknown_kind("PD status", e),
        };
        if stage != self.watch.last_stage {
            self.watch.last_stage = stage;
            if stage == PdStage::Damp {
                self.watch.damping_episodes += 1;
            }
            self.out.event(json!({"event": "watchdog_stage", "stage": stage.as_str(),
                "sim_time_s": st.header.sim_time_ns as f64 * 1e-9, "target_age_ms": st.target_age_ns as f64 * 1e-6}));
        }
        self.watch.last_pd = Some(*st);
    }

    /// One watch-loop step: follow-ups for instances that became READY, exits (restart with backoff,
    /// give up, end of run), the swap in progress, swap windows, due restarts.
    pub fn step(&mut self) -> anyhow::Result<Flow> {
        self.follow_ups();
        self.fsm_timeouts();
        self.shape_input_command();
        let flow = self.reap_and_handle();
        if flow != Flow::Continue {
            return Ok(flow);
        }
        self.advance_swap();
        let now = self.clock.now_ns();
        let (open, closed): (Vec<SwapWindow>, Vec<SwapWindow>) = self.windows.drain(..).partition(|w| now < w.close_ns);
        self.windows = open;
        for w in closed {
            self.swaps_done.push(close_window(w, self.watch.last_pd.as_ref()));
        }
        self.restart_due()?;
        Ok(Flow::Continue)
    }

    /// READY instances not yet followed up: a restarted sim gets GO, a restarted or swapped-in tracker
    /// the current command, a restarted or swapped-in skill layer the active skill (from the top layer).
    fn follow_ups(&mut self) {
        let warming_swap = self.swap.as_ref().filter(|s| s.phase == SwapPhase::Warming).map(|s| s.slot);
        let sim_s = self.sim_s();
        for i in 0..self.slots.len() {
            if self.slots[i].state != SlotState::Ready || warming_swap == Some(i) {
                continue;
            }
            let now = self.clock.now_ns();
            let s = &mut self.slots[i];
            s.state = SlotState::Running;
            if let Some(t) = s.crash_noticed_ns.take() {
                let ms = now.saturating_sub(t) as f64 * 1e-6;
                self.restart_ms.entry(s.name.clone()).or_default().push(ms);
                let ev =
                    json!({"event": "restarted", "service": s.name, "pid": s.pid, "epoch": s.epoch, "restart_ms": ms, "sim_time_s": sim_s});
                self.out.event(ev);
            }
            match self.slots[i].name.as_str() {
                "sim" => self.out.control(ControlKind::Go, Some(ServiceKind::Sim), 0, self.go_args()),
                "bridge" => self.out.control(ControlKind::Go, Some(ServiceKind::Bridge), 0, self.go_args()),
                n if n == "tracker" || n.starts_with("tracker-") => {
                    if let Some(c) = self.command {
                        self.out.control(ControlKind::SetCommand, Some(ServiceKind::Tracker), 0, [c[0], c[1], c[2], 0.0]);
                    }
                }
                "hit" => self.out.resend_skill(),
                _ => {}
            }
        }
    }

    /// Reaps every ended instance and decides: the sim's clean exit ends the run; a swap's new instance
    /// that ends before it is followed fails the swap; a clean exit stays down; a crash restarts after
    /// the backoff, or is given up after `max_restarts` (the run fails when that is the sim or the PD).
    fn reap_and_handle(&mut self) -> Flow {
        for i in 0..self.slots.len() {
            let Some(how) = self.slots[i].child.as_mut().and_then(|c| c.try_exit()) else { continue };
            self.slots[i].child = None;
            if (self.slots[i].name == "sim" || self.slots[i].name == "bridge") && how.is_clean() {
                return Flow::SimFinished;
            }
            let swapping = self.swap.as_ref().filter(|sw| sw.slot == i && sw.phase != SwapPhase::Stopping).map(|sw| sw.new_epoch);
            if let Some(new_epoch) = swapping {
                let name = &self.slots[i].name;
                let log = self.cfg.run_dir.join(format!("{name}.{new_epoch}.log"));
                let why = format!("the new {name} (epoch {new_epoch}) exited while warming: {}", log_tail(&log, 3).trim());
                self.end_swap(false, why);
            } else if how.is_clean() {
                self.slots[i].state = SlotState::Exited;
                if self.peer_run_over(i) {
                    // The off-board host: its services stopped at the robot's end of the run (its STOP crossed).
                    return Flow::SimFinished;
                }
            } else if let Some(msg) = self.on_crash(i, how) {
                return Flow::Failed(msg);
            }
        }
        Flow::Continue
    }

    /// The off-board host of a two-host run, slot `i` just exited cleanly and every other service but the
    /// gateway has exited too: the run is over here.
    fn peer_run_over(&self, i: usize) -> bool {
        self.cfg.host == Some(Host::Offboard)
            && self.slots.iter().enumerate().all(|(k, s)| k == i || s.name == GATEWAY || s.child.is_none())
    }

    /// A crash of slot `i`'s instance: restart after the backoff, or give up (the reason, when the run
    /// cannot go on without this service).
    fn on_crash(&mut self, i: usize, how: ExitHow) -> Option<String> {
        let now = self.clock.now_ns();
        let sim_s = self.sim_s();
        let sup = &self.cfg.pipeline.supervisor;
        let s = &mut self.slots[i];
        if s.restarts >= sup.max_restarts {
            let msg = format!("{} crashed {} times; giving up on it ({})", s.name, s.restarts + 1, how.describe());
            s.state = SlotState::Failed;
            let ev = json!({"event": "gave_up", "service": s.name, "restarts": s.restarts, "how": how.describe()});
            let fatal = s.name == "sim" || s.name == "bridge" || s.name == "pd";
            self.out.info(&msg);
            self.out.event(ev);
            return fatal.then_some(msg);
        }
        let backoff_ms = s.next_restart_delay_ms(sup, now);
        s.state = SlotState::Restarting { at_ns: now + backoff_ms * 1_000_000 };
        s.crash_noticed_ns = Some(now);
        let line = format!("{} exited ({}) at sim t = {sim_s:.2} s; restarting in {backoff_ms} ms", s.name, how.describe());
        let ev = json!({"event": "exited", "service": s.name, "how": how.describe(), "sim_time_s": sim_s});
        self.out.info(&line);
        self.out.event(ev);
        None
    }

    /// Restarts whose backoff is over: dead nodes cleaned through iceoryx2, the next epoch spawned.
    fn restart_due(&mut self) -> anyhow::Result<()> {
        for i in 0..self.slots.len() {
            let SlotState::Restarting { at_ns } = self.slots[i].state else { continue };
            if self.clock.now_ns() < at_ns {
                continue;
            }
            let (found, cleaned) = self.children.cleanup_dead_nodes();
            self.slots[i].restarts += 1;
            self.spawn_slot(i)?;
            let s = &self.slots[i];
            let ev = json!({"event": "restart", "service": s.name, "pid": s.pid, "epoch": s.epoch, "restarts": s.restarts,
                "stale_nodes_cleaned": cleaned, "stale_nodes_found": found});
            self.out.event(ev);
        }
        Ok(())
    }

    /// The swap in progress, one step.
    fn advance_swap(&mut self) {
        let Some(sw) = self.swap.as_mut() else { return };
        let now = self.clock.now_ns();
        let slot = &self.slots[sw.slot];
        // A tracker's new instance is followed when the PD drives from it; a standby policy's (not the active
        // one) drives nothing, so it is followed once READY.
        let followed = self
            .cfg
            .pipeline
            .slot_of_service(&slot.name)
            .map(|k| self.watch.last_pd.is_some_and(|s| s.active_policy as usize != k || s.active_targets_epoch >= sw.new_epoch));
        let old_exited = sw.phase == SwapPhase::Stopping && sw.old.child.try_exit().is_some();
        let timeout_s = self.cfg.pipeline.supervisor.ready_timeout_s;
        let not_ready = || format!("the new {} was not ready within {timeout_s} s", slot.name);
        match sw.next(now, slot.state, followed, old_exited, &not_ready) {
            SwapStep::Wait => {}
            SwapStep::Follow => sw.phase = SwapPhase::Following { since_ns: now },
            SwapStep::StopOld => {
                sw.old.child.terminate();
                sw.phase = SwapPhase::Stopping;
            }
            SwapStep::KillOld => {
                sw.old.child.kill();
                self.end_swap(true, "old instance needed SIGKILL".into());
            }
            SwapStep::End { ok, why } => self.end_swap(ok, why),
        }
    }

    /// Ends the swap in progress: on failure the new instance is killed and the old one (with its config)
    /// kept; the reply, the `swap` event and the measurement window either way.
    fn end_swap(&mut self, ok: bool, why: String) {
        let Some(sw) = self.swap.take() else { return };
        let now = self.clock.now_ns();
        let took_ms = now.saturating_sub(sw.started_ns) as f64 * 1e-6;
        let (old_pid, old_epoch) = (sw.old.pid, sw.old.epoch);
        let slot = &mut self.slots[sw.slot];
        if ok {
            let mut old = sw.old.child;
            let _ = old.try_exit();
        } else {
            if let Some(c) = slot.child.as_mut() {
                c.kill();
            }
            slot.restore(sw.old);
        }
        let error = if ok { Value::Null } else { Value::String(why) };
        let reply = json!({"service": slot.name, "ok": ok, "at_s": sw.at_s, "took_ms": took_ms, "old_pid": old_pid,
            "new_pid": if ok { slot.pid } else { 0 }, "old_epoch": old_epoch, "new_epoch": sw.new_epoch, "error": error});
        let ev = json!({"event": "swap", "service": slot.name, "ok": ok, "at_s": sw.at_s, "took_ms": took_ms,
            "old_pid": old_pid, "new_pid": slot.pid, "new_epoch": sw.new_epoch});
        let entry = json!({"service": slot.name, "at_s": sw.at_s, "took_ms": took_ms, "ok": ok});
        self.out.event(ev);
        self.out.reply(sw.request_id, ok, &reply);
        self.windows.push(SwapWindow { entry, close_ns: now + WINDOW_AFTER_NS, mark: sw.mark, misses_at_start: sw.misses_at_start });
    }

    /// One `scripts/ctl` request; the reply goes to the outbox (a swap's when it ends).
    pub fn on_ctl(&mut self, req: &CtlRequest) {
        let kind = match req.kind() {
            Ok(k) => k,
            Err(e) => {
                let error = format!("unknown ctl request kind {}", e.value);
                return self.out.reply(req.request_id, false, &json!({"ok": false, "error": error}));
            }
        };
        if kind == CtlKind::Swap && self.swap.is_none() {
            // The PD keeps one measurement window: close any still-open one (< 1 s) now.
            for w in std::mem::take(&mut self.windows) {
                self.swaps_done.push(close_window(w, self.watch.last_pd.as_ref()));
            }
        }
        let reply = match kind {
            CtlKind::Status => Ok(self.status()),
            CtlKind::Cmd => self.ctl_command(req),
            CtlKind::Skill => self.ctl_skill(shared_types::name_from_bytes(&req.service)),
            CtlKind::State => Ok(self.ctl_state()),
            CtlKind::Hoist => self.ctl_hoist(req.args[0] > 0.5),
            CtlKind::Passive => return self.fsm_request(FsmState::Passive, req.request_id),
            CtlKind::SoftStart | CtlKind::Resume => return self.fsm_request(FsmState::SoftStart, req.request_id),
            CtlKind::Stand => return self.fsm_request(FsmState::Stand, req.request_id),
            CtlKind::Engage => return self.fsm_request(FsmState::Policy, req.request_id),
            CtlKind::Damp => return self.fsm_request(FsmState::Damping, req.request_id),
            CtlKind::Switch => match self.switch_request(shared_types::name_from_bytes(&req.service), req.request_id) {
                Ok(()) => return,
                Err(e) => Err(e),
            },
            CtlKind::Fallback => match self.fallback_request(req.request_id) {
                Ok(()) => return,
                Err(e) => Err(e),
            },
            CtlKind::Reset if self.cfg.pipeline.is_bridge() => Err(
                "reset is for MuJoCo pipelines: a bridge drives a real robot (or Unitree's simulator), which the runtime cannot put back"
                    .into(),
            ),
            CtlKind::Reset => {
                let sim_s = self.sim_s();
                self.out.control(ControlKind::Reset, Some(ServiceKind::Sim), 0, [0.0; 4]);
                self.out.event(json!({"event": "reset", "sim_time_s": sim_s}));
                Ok(json!({"ok": true, "sent": "reset", "at_s": sim_s}))
            }
            CtlKind::Swap => match self.start_swap(req) {
                Ok(()) => return,
                Err(e) => Err(e.to_string()),
            },
        };
        match reply {
            Ok(v) => self.out.reply(req.request_id, true, &v),
            Err(m) => self.out.reply(req.request_id, false, &json!({"ok": false, "error": m})),
        }
    }

    /// `ctl status`.
    fn status(&self) -> Value {
        let p = &self.cfg.pipeline;
        let services: Vec<Value> = self
            .slots
            .iter()
            .map(|s| json!({"name": s.name, "pid": s.pid, "state": s.state.name(), "restarts": s.restarts, "epoch": s.epoch}))
            .collect();
        let w = &self.watch;
        json!({"pipeline": p.name, "run_id": self.cfg.run_id, "sim_time_s": self.sim_s(), "mode": p.mode.as_str(),
            "pd_stage": w.last_pd.map(|s| PdStage::name_of(s.stage)), "services": services,
            "base": w.base, "falls": w.falls, "upright": w.upright, "swaps": self.swaps_done.len(), "unknown_kinds": w.unknown_kinds})
    }

    /// `ctl cmd VX VY YAW_RATE`: the tracker's command, reached at the inputs' rate limit (and sent to every later
    /// tracker instance).
    fn ctl_command(&mut self, req: &CtlRequest) -> Result<Value, String> {
        let c = [req.args[0], req.args[1], req.args[2]];
        if c.iter().any(|v| !v.is_finite()) {
            return Err(format!("command {c:?} is not finite"));
        }
        let sim_s = self.sim_s();
        // As every input's: rate limited towards the request by the shaper (the tracker clamps to its policy's ranges).
        self.input_cmd = Some(c);
        self.shape_input_command();
        self.out.event(json!({"event": "command", "vx": c[0], "vy": c[1], "yaw_rate": c[2], "sim_time_s": sim_s}));
        Ok(json!({"ok": true, "command": c, "rate_limited": true, "at_s": sim_s}))
    }

    /// The run's pipeline.
    pub fn pipeline(&self) -> &Pipeline {
        &self.cfg.pipeline
    }

    /// `ctl hoist engage|release`: a MuJoCo pipeline's `[sim.hoist]`.
    fn ctl_hoist(&mut self, engage: bool) -> Result<Value, String> {
        if self.cfg.pipeline.sim.as_ref().is_none_or(|s| s.hoist.is_none()) {
            return Err("this pipeline has no hoist ([sim.hoist]); a real robot's hoist is a person's job".into());
        }
        let sim_s = self.sim_s();
        self.out.control(ControlKind::Hoist, Some(ServiceKind::Sim), 0, [if engage { 1.0 } else { 0.0 }, 0.0, 0.0, 0.0]);
        let what = if engage { "engage" } else { "release" };
        self.out.event(json!({"event": "hoist", "hoist": what, "sim_time_s": sim_s}));
        Ok(json!({"ok": true, "hoist": what, "at_s": sim_s}))
    }

    /// The name of policy slot `slot` (`"?"` for one the pipeline does not have).
    fn policy_name(&self, slot: u32) -> String {
        self.cfg.pipeline.policy_names().get(slot as usize).cloned().unwrap_or_else(|| "?".into())
    }

    /// `ctl state`: the state machine's state (the PD's last status; null before one), the active policy,
    /// the switch phase and the run's policies.
    fn ctl_state(&self) -> Value {
        let pd = self.watch.last_pd;
        let state = pd.map(|st| FsmState::name_of(st.fsm_state));
        let policy = pd.map_or_else(|| self.policy_name(0), |st| self.policy_name(st.active_policy));
        let switch = pd.map(|st| match st.switch_phase {
            PdStatus::SWITCH_PREPARE => "prepare",
            PdStatus::SWITCH_COOLDOWN => "cooldown",
            _ => "none",
        });
        json!({"ok": true, "state": state, "policy": policy, "switch": switch, "policies": self.cfg.pipeline.policy_names(),
            "fallback": self.cfg.pipeline.switch.fallback, "pd_stage": pd.map(|s| PdStage::name_of(s.stage)), "at_s": self.sim_s()})
    }

    /// A state machine request (`ctl passive|soft_start|resume|stand|engage|damp`): sent to the PD, which
    /// decides; the reply comes with its answer ([`Supervisor::on_fsm_event`]) or after 1 s without one.
    fn fsm_request(&mut self, want: FsmState, ctl_id: u64) {
        self.send_to_pd(ControlKind::Fsm, [want.code() as f64, 0.0, 0.0, 0.0], want.as_str().into(), ctl_id);
    }

    /// Sends a state machine request of `kind` to the PD; `what` names it in the event and a timeout's error.
    fn send_to_pd(&mut self, kind: ControlKind, args: [f64; 4], what: String, ctl_id: u64) {
        self.fsm.next_id = self.fsm.next_id.wrapping_add(1).max(1);
        let id = self.fsm.next_id;
        let deadline = self.clock.now_ns() + FSM_ANSWER_NS;
        self.out.control(kind, Some(ServiceKind::Pd), id, args);
        self.out.event(json!({"event": "fsm_request", "want": what, "sim_time_s": self.sim_s()}));
        self.fsm.pending.push((id, ctl_id, deadline, what));
    }

    /// `ctl switch NAME` (and the inputs' policy keys): the PD prepares, switches and cools down, or refuses.
    fn switch_request(&mut self, name: &str, ctl_id: u64) -> Result<(), String> {
        let names = self.cfg.pipeline.policy_names();
        let Some(slot) = self.cfg.pipeline.policy_slot(name) else {
            return Err(format!("no policy '{name}' in this run (policies: {}; a pipeline lists more in [[policies]])", names.join(", ")));
        };
        self.send_to_pd(ControlKind::Switch, [slot as f64, 0.0, 0.0, 0.0], format!("switch {name}"), ctl_id);
        Ok(())
    }

    /// `ctl fallback` (and the inputs' fallback key): the fallback policy takes over now.
    fn fallback_request(&mut self, ctl_id: u64) -> Result<(), String> {
        let Some(slot) = self.cfg.pipeline.fallback_slot() else {
            return Err("this pipeline names no fallback policy ([switch] fallback = \"NAME\")".into());
        };
        self.send_to_pd(ControlKind::Switch, [slot as f64, 1.0, 0.0, 0.0], "fallback".into(), ctl_id);
        Ok(())
    }

    /// A state machine transition or refusal from the PD: an event, and the reply to the request it answers.
    /// Entering `policy` in a bridge pipeline also lets the bridge's start sequence hand over to the policy.
    pub fn on_fsm_event(&mut self, ev: &FsmEvent) {
        let ok = ev.accepted != 0;
        let (from, to, cause) = (FsmState::name_of(ev.from), FsmState::name_of(ev.to), FsmCause::name_of(ev.cause));
        let reason = shared_types::read_text(&ev.text, ev.text_len as usize).to_string();
        let at_s = ev.header.sim_time_ns as f64 * 1e-9;
        let (from_policy, to_policy) = (self.policy_name(ev.from_policy), self.policy_name(ev.to_policy));
        let switched = from_policy != to_policy;
        let kind = match (ok, switched) {
            (true, true) => "policy_switch",
            (true, false) => "fsm_transition",
            (false, _) => "fsm_refusal",
        };
        self.out.event(json!({"event": kind, "from": from, "to": to, "cause": cause, "reason": reason, "at_s": at_s,
            "policy": [from_policy, to_policy]}));
        if ok && ev.to == FsmState::Policy.code() && self.cfg.pipeline.is_bridge() {
            self.out.control(ControlKind::Engage, Some(ServiceKind::Bridge), 0, [0.0; 4]);
        }
        if let Some(k) = self.fsm.pending.iter().position(|p| p.0 == ev.request_id && ev.request_id != 0) {
            let (_, ctl_id, _, _) = self.fsm.pending.remove(k);
            let state = if ok { to } else { from };
            let policy = if ok { to_policy } else { from_policy };
            let v = json!({"ok": ok, "state": state, "policy": policy, "from": from, "to": to, "cause": cause, "at_s": at_s,
                "error": if ok { Value::Null } else { Value::String(reason) }});
            self.out.reply(ctl_id, ok, &v);
        }
    }

    /// An action from an input device (keyboard, gamepad, remote): state machine requests as `scripts/ctl`'s
    /// (answered by events, not replies), velocity commands shaped, the rest refused with a log line. Returns
    /// true for [`rt_input::Action::Quit`] (the run ends in order).
    pub fn on_input(&mut self, source: &str, a: &rt_input::Action) -> bool {
        use rt_input::Action;
        self.out.event(json!({"event": "input", "source": source, "action": a, "sim_time_s": self.sim_s()}));
        match a {
            Action::Passive => self.fsm_request(FsmState::Passive, 0),
            Action::SoftStart => self.fsm_request(FsmState::SoftStart, 0),
            Action::Stand => self.fsm_request(FsmState::Stand, 0),
            Action::Engage => self.fsm_request(FsmState::Policy, 0),
            Action::Damp => self.fsm_request(FsmState::Damping, 0),
            Action::Command { vx_m_s, vy_m_s, yaw_rad_s } => self.input_cmd = Some([*vx_m_s, *vy_m_s, *yaw_rad_s]),
            Action::ReleaseHoist => {
                if let Err(e) = self.ctl_hoist(false) {
                    self.out.info(&format!("{source}: release hoist: {e}"));
                }
            }
            Action::Quit => {
                self.fsm_request(FsmState::Damping, 0);
                return true;
            }
            Action::SwitchPolicy { slot } => {
                let name = self.cfg.pipeline.policy_names().get((*slot as usize).wrapping_sub(1)).cloned();
                let r = name.ok_or_else(|| format!("no policy {slot} (keys 1…{})", self.cfg.pipeline.policy_names().len()));
                if let Err(e) = r.and_then(|n| self.switch_request(&n, 0)) {
                    self.out.info(&format!("{source}: {a}: {e}"));
                }
            }
            Action::NextPolicy => {
                let names = self.cfg.pipeline.policy_names();
                let active = self.watch.last_pd.map_or(0, |st| st.active_policy as usize);
                let next = names[(active + 1) % names.len()].clone();
                if let Err(e) = self.switch_request(&next, 0) {
                    self.out.info(&format!("{source}: {a}: {e}"));
                }
            }
            Action::Fallback => {
                if let Err(e) = self.fallback_request(0) {
                    self.out.info(&format!("{source}: {a}: {e}"));
                }
            }
        }
        false
    }

    /// The input devices' velocity command, rate-limited: sent to the tracker when it changes.
    fn shape_input_command(&mut self) {
        let Some(req) = self.input_cmd else { return };
        let before = self.shaper.current();
        let c = self.shaper.shape(req, self.clock.now_ns());
        if c != before {
            self.command = Some(c);
            self.out.control(ControlKind::SetCommand, Some(ServiceKind::Tracker), 0, [c[0], c[1], c[2], 0.0]);
        }
    }

    /// Requests the PD did not answer in time get an error reply.
    fn fsm_timeouts(&mut self) {
        let now = self.clock.now_ns();
        let (late, keep): (Vec<_>, Vec<_>) = self.fsm.pending.drain(..).partition(|p| now >= p.2);
        self.fsm.pending = keep;
        for (_, ctl_id, _, what) in late {
            let error = format!("the PD did not answer the {what} request within 1 s: is it running?");
            self.out.reply(ctl_id, false, &json!({"ok": false, "error": error}));
        }
    }

    /// `ctl skill NAME|none`.
    fn ctl_skill(&mut self, name: &str) -> Result<Value, String> {
        let Some(hc) = self.cfg.pipeline.hit.as_ref() else {
            return Err("this pipeline has no skill layer ([hit])".into());
        };
        let (idx, none) = if name == "none" {
            (0.0, 1.0)
        } else {
            match hc.skills.iter().position(|s| s.name == name) {
                Some(i) => (i as f64, 0.0),
                None => {
                    return Err(format!(
                        "no skill '{name}' (skills: {})",
                        hc.skills.iter().map(|s| s.name.as_str()).collect::<Vec<_>>().join(", ")
                    ))
                }
            }
        };
        let sim_s = self.sim_s();
        self.out.control(ControlKind::SetSkill, Some(ServiceKind::Hit), 0, [idx, none, 0.0, 0.0]);
        self.out.event(json!({"event": "skill", "skill": name, "sim_time_s": sim_s}));
        Ok(json!({"ok": true, "skill": name, "at_s": sim_s}))
    }

    /// The new instance's config: the run's resolved pipeline plus the request's `--set`s, parsed and
    /// validated; returns it with its binary override.
    fn swap_config(&self, service: &str, req: &CtlRequest) -> Result<(toml::Value, Option<PathBuf>), SwapRefused> {
        let text = shared_types::read_text(&req.text, req.text_len as usize);
        let sets: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
        let mut value = self.cfg.base_toml.clone();
        for s in &sets {
            rt_pipeline::apply_set(&mut value, s).map_err(SwapRefused::Config)?;
        }
        let label = format!("swap {service} --set {}", sets.join(" "));
        let pl: Pipeline =
            rt_common::config::from_value(Path::new(&label), value.clone()).map_err(|e| SwapRefused::Config(e.to_string()))?;
        pl.validate(Path::new(&label)).map_err(|e| SwapRefused::Config(e.to_string()))?;
        Ok((value, pl.supervisor.binaries.get(service).cloned()))
    }

    /// Starts a swap (the reply comes when it ends), or refuses it.
    fn start_swap(&mut self, req: &CtlRequest) -> Result<(), SwapRefused> {
        let service = shared_types::name_from_bytes(&req.service).to_string();
        let view: Vec<(&str, SlotState, bool)> = self.slots.iter().map(|s| (s.name.as_str(), s.state, s.child.is_some())).collect();
        let idx = precheck(&service, self.swap.is_some(), &view)?;
        let (value, new_binary) = self.swap_config(&service, req)?;
        let epoch = self.slots[idx].epochs_used + 1;
        let file = self.cfg.run_dir.join(format!("pipeline.{service}.e{epoch}.toml"));
        std::fs::write(&file, toml::to_string_pretty(&value).unwrap_or_default())
            .map_err(|e| SwapRefused::Write { file: file.clone(), error: e.to_string() })?;
        self.mark_seq += 1;
        self.out.control(ControlKind::MarkWindow, Some(ServiceKind::Pd), 0, [self.mark_seq as f64, 0.0, 0.0, 0.0]);
        let slot = &mut self.slots[idx];
        let Some(child) = slot.child.take() else { return Err(SwapRefused::NotRunning { service, state: slot.state.name() }) };
        let old = OldInstance {
            child,
            pid: slot.pid,
            epoch: slot.epoch,
            pipeline_file: std::mem::replace(&mut slot.pipeline_file, file),
            binary: std::mem::replace(&mut slot.binary, new_binary),
            started_ns: slot.started_ns,
        };
        if let Err(e) = self.spawn_slot(idx) {
            self.slots[idx].restore(old);
            return Err(SwapRefused::Spawn { service, error: e.to_string() });
        }
        let now = self.clock.now_ns();
        let at_s = self.sim_s();
        let slot = &mut self.slots[idx];
        slot.state = SlotState::Warming;
        let line = format!("swap {service}: old pid {} → new pid {} (epoch {})", old.pid, slot.pid, slot.epoch);
        self.swap = Some(Swap {
            request_id: req.request_id,
            slot: idx,
            started_ns: now,
            at_s,
            new_epoch: slot.epoch,
            old,
            phase: SwapPhase::Warming,
            mark: self.mark_seq,
            misses_at_start: self.watch.last_pd.map(|s| s.deadline_misses).unwrap_or(0),
            deadline_ns: now + (self.cfg.pipeline.supervisor.ready_timeout_s * 1e9) as u64,
        });
        self.out.info(&line);
        Ok(())
    }

    /// The run ended during a swap: the old instance is killed (the new one stops with the others) and
    /// the request answered.
    pub fn abort_swap(&mut self) {
        if let Some(mut sw) = self.swap.take() {
            sw.old.child.kill();
            self.out.reply(sw.request_id, false, &json!({"ok": false, "error": "the run ended during the swap"}));
        }
    }

    fn reap_quietly(&mut self) {
        for s in self.slots.iter_mut() {
            if let Some(how) = s.child.as_mut().and_then(|c| c.try_exit()) {
                s.child = None;
                s.state = if how.is_clean() { SlotState::Exited } else { SlotState::Failed };
            }
        }
    }

    /// Orderly stop. At the normal end of a run every service has seen the sim's END state and exits by
    /// itself (the recorder after draining): they get `grace_ns` for it; then STOP goes to all, SIGTERM
    /// 3 s later, SIGKILL 3 s after that.
    pub fn stop_all(&mut self, grace_ns: u64) {
        let t_grace = self.clock.now_ns();
        loop {
            self.reap_quietly();
            if self.slots.iter().all(|s| s.child.is_none()) || self.clock.now_ns().saturating_sub(t_grace) >= grace_ns {
                break;
            }
            self.clock.sleep_ns(1_000_000);
        }
        self.out.control(ControlKind::Stop, None, 0, [0.0; 4]);
        let t0 = self.clock.now_ns();
        let mut termed = false;
        let mut gateway_termed = false;
        loop {
            self.reap_quietly();
            if self.slots.iter().all(|s| s.child.is_none()) {
                break;
            }
            if !gateway_termed && self.slots.iter().all(|s| s.name == GATEWAY || s.child.is_none()) {
                // The gateway last (it carried the STOP to the other host): it ends on SIGTERM.
                for s in self.slots.iter_mut().filter(|s| s.name == GATEWAY) {
                    if let Some(c) = s.child.as_mut() {
                        c.terminate();
                    }
                }
                gateway_termed = true;
            }
            let el = self.clock.now_ns().saturating_sub(t0);
            if el > 3_000_000_000 && !termed {
                for s in self.slots.iter_mut().filter(|s| s.child.is_some()) {
                    self.out.info(&format!("{} did not stop within 3 s; SIGTERM", s.name));
                    if let Some(c) = s.child.as_mut() {
                        c.terminate();
                    }
                }
                termed = true;
            }
            if el > 6_000_000_000 {
                for s in self.slots.iter_mut().filter(|s| s.child.is_some()) {
                    self.out.info(&format!("{} did not stop; SIGKILL", s.name));
                    if let Some(mut c) = s.child.take() {
                        c.kill();
                    }
                }
                break;
            }
            self.clock.sleep_ns(1_000_000);
        }
    }

    /// The end of the run: everybody stopped (after `grace_ns` to drain), the open swap windows closed,
    /// the `end` event logged.
    pub fn end(&mut self, grace_ns: u64, interrupted: bool) {
        self.stop_all(grace_ns);
        for w in std::mem::take(&mut self.windows) {
            self.swaps_done.push(close_window(w, self.watch.last_pd.as_ref()));
        }
        self.out.event(json!({"event": "end", "interrupted": interrupted}));
    }

    /// The supervisor's figures for the summary.
    pub fn figures(&self) -> Figures {
        Figures {
            restarts: self.slots.iter().map(|s| (s.name.clone(), s.restarts)).collect(),
            swaps: self.swaps_done.clone(),
            restart_ms: self.restart_ms.clone(),
            falls: self.watch.falls,
            damping_episodes: self.watch.damping_episodes,
            go_ns: self.go_ns,
        }
    }

    /// Lockstep or realtime.
    pub fn mode(&self) -> Mode {
        self.cfg.pipeline.mode
    }
}

#[cfg(test)]
#[path = "machine_tests.rs"]
mod tests;
