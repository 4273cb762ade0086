//! The supervisor state machine driven with a fake clock, fake children and a recording outbox.

use super::*;
use crate::ports::{ChildProc, Children, Clock, ExitHow, Outbox, SpawnRequest};
use shared_types::{Payload, ServiceState};
use std::cell::{Cell, RefCell};
use std::rc::Rc;

#[derive(Clone, Default)]
struct FakeClock(Rc<Cell<u64>>);

impl Clock for FakeClock {
    fn now_ns(&self) -> u64 {
        self.0.get()
    }
    fn sleep_ns(&self, ns: u64) {
        self.0.set(self.0.get() + ns);
    }
}

/// One fake process: what happened to it.
#[derive(Debug, Clone, Default)]
struct Proc {
    service: String,
    epoch: u32,
    pipeline_file: PathBuf,
    exit: Option<ExitHow>,
    termed: bool,
    killed: bool,
    /// `G1RT_FSM_RESUME` it was started with.
    fsm_resume: Option<&'static str>,
    /// `G1RT_POLICY_SLOT` it was started with.
    policy_slot: Option<usize>,
}

#[derive(Default)]
struct World {
    procs: Vec<Proc>,
    /// `spawn` of this service fails (a missing binary).
    fail_spawn: Option<String>,
    /// Processes ignore SIGTERM.
    ignore_term: bool,
    cleanups: u32,
}

const PID0: u32 = 1000;

#[derive(Clone, Default)]
struct Fakes(Rc<RefCell<World>>);

struct FakeChild {
    pid: u32,
    w: Fakes,
}

impl ChildProc for FakeChild {
    fn pid(&self) -> u32 {
        self.pid
    }
    fn try_exit(&mut self) -> Option<ExitHow> {
        self.w.0.borrow().procs[(self.pid - PID0) as usize].exit
    }
    fn terminate(&mut self) {
        let mut w = self.w.0.borrow_mut();
        let ignore = w.ignore_term;
        let p = &mut w.procs[(self.pid - PID0) as usize];
        p.termed = true;
        if !ignore && p.exit.is_none() {
            p.exit = Some(ExitHow::Clean);
        }
    }
    fn kill(&mut self) {
        let mut w = self.w.0.borrow_mut();
        let p = &mut w.procs[(self.pid - PID0) as usize];
        p.killed = true;
        p.exit.get_or_insert(ExitHow::Signal(9));
    }
}

impl Children for Fakes {
    type Child = FakeChild;
    fn spawn(&mut self, req: &SpawnRequest) -> anyhow::Result<FakeChild> {
        let mut w = self.0.borrow_mut();
        if w.fail_spawn.as_deref() == Some(req.service) {
            anyhow::bail!("service binary /nowhere/rt-{} not found: run scripts/setup (it builds the release binaries)", req.service);
        }
        w.procs.push(Proc {
            service: req.service.into(),
            epoch: req.epoch,
            pipeline_file: req.pipeline_file.into(),
            fsm_resume: req.fsm_resume,
            policy_slot: req.policy_slot,
            ..Default::default()
        });
        Ok(FakeChild { pid: PID0 + w.procs.len() as u32 - 1, w: self.clone() })
    }
    fn cleanup_dead_nodes(&mut self) -> (usize, usize) {
        self.0.borrow_mut().cleanups += 1;
        (1, 1)
    }
}

#[derive(Default)]
struct RecOut {
    controls: Vec<(ControlKind, Option<ServiceKind>, [f64; 4])>,
    replies: Vec<(u64, bool, Value)>,
    infos: Vec<String>,
    events: Vec<Value>,
    resends: u32,
}

impl Outbox for RecOut {
    fn control(&mut self, kind: ControlKind, target: Option<ServiceKind>, _epoch: u32, args: [f64; 4]) {
        self.controls.push((kind, target, args));
    }
    fn reply(&mut self, request_id: u64, ok: bool, v: &Value) {
        self.replies.push((request_id, ok, v.clone()));
    }
    fn info(&mut self, msg: &str) {
        self.infos.push(msg.to_string());
    }
    fn event(&mut self, v: Value) {
        self.events.push(v);
    }
    fn resend_skill(&mut self) {
        self.resends += 1;
    }
}

impl RecOut {
    fn events_named(&self, name: &str) -> Vec<&Value> {
        self.events.iter().filter(|e| e["event"] == name).collect()
    }
}

struct H {
    sup: Supervisor<FakeClock, Fakes, RecOut>,
    clock: FakeClock,
    w: Fakes,
    dir: PathBuf,
    next_id: u64,
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn harness(pipeline: &str, sets: &[&str]) -> H {
    harness_on(pipeline, sets, None)
}

/// The supervisor of one host of a two-host run (`host` Some), or of a one-host run.
fn harness_on(pipeline: &str, sets: &[&str], host: Option<Host>) -> H {
    static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let r = crate::resolve::resolve(&root(), pipeline, &sets, None, None).expect("pipeline resolves");
    let n = N.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let dir = std::env::temp_dir().join(format!("g1rt-machine-{}-{n}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let pipeline_file = dir.join("pipeline.resolved.toml");
    std::fs::write(&pipeline_file, &r.text).expect("write");
    let settings = Settings {
        run_id: "t".into(),
        run_dir: dir.clone(),
        pipeline_file,
        pipeline: r.pipeline,
        base_toml: toml::from_str(&r.text).expect("toml"),
        recording: false,
        t0_ns: 0,
        host,
    };
    let clock = FakeClock::default();
    clock.0.set(1_000_000_000);
    let w = Fakes::default();
    let sup = Supervisor::new(settings, clock.clone(), w.clone(), RecOut::default());
    H { sup, clock, w, dir, next_id: 0 }
}

impl Drop for H {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

impl H {
    fn advance_ms(&self, ms: u64) {
        self.clock.sleep_ns(ms * 1_000_000);
    }
    fn slot(&self, service: &str) -> &Slot<FakeChild> {
        self.sup.slot(service).expect("service of the run")
    }
    fn state(&self, service: &str) -> SlotState {
        self.slot(service).state
    }
    fn epoch(&self, service: &str) -> u32 {
        self.slot(service).epoch
    }
    fn pid(&self, service: &str) -> u32 {
        self.slot(service).pid
    }
    fn proc(&self, pid: u32) -> Proc {
        self.w.0.borrow().procs[(pid - PID0) as usize].clone()
    }
    fn spawned(&self) -> usize {
        self.w.0.borrow().procs.len()
    }
    fn report_epoch(&mut self, service: &str, epoch: u32, state: ServiceState) {
        let mut st = ServiceStatus::zeroed();
        let kind =
            if service.starts_with("tracker-") { ServiceKind::Tracker } else { ServiceKind::from_name(service).expect("a service kind") };
        st.set_kind(kind);
        st.instance = self.sup.pipeline().slot_of_service(service).unwrap_or(0) as u32;
        st.header.epoch = epoch;
        st.pid = self.sup.slot(service).map_or(0, |s| s.pid);
        st.set_state(state);
        self.sup.on_status(&st);
    }
    fn report(&mut self, service: &str, state: ServiceState) {
        let e = self.epoch(service);
        self.report_epoch(service, e, state);
    }
    fn start(&mut self) {
        self.sup.spawn_all().expect("spawns");
        let names: Vec<String> = self.sup.slots().iter().map(|s| s.name.clone()).collect();
        for n in &names {
            assert!(!self.sup.poll_startup().expect("starting"), "not all ready yet");
            self.report(n, ServiceState::Ready);
        }
        assert!(self.sup.poll_startup().expect("started"));
        self.sup.go();
    }
    fn exit(&self, service: &str, how: ExitHow) {
        let pid = self.pid(service);
        self.w.0.borrow_mut().procs[(pid - PID0) as usize].exit = Some(how);
    }
    fn step(&mut self) -> Flow {
        self.sup.step().expect("step")
    }
    fn ctl(&mut self, kind: CtlKind, service: &str, text: &str, args: [f64; 4]) -> u64 {
        self.ctl_code(kind.code(), service, text, args)
    }
    /// A request with kind code `kind` (also one that is no [`CtlKind`]).
    fn ctl_code(&mut self, kind: u32, service: &str, text: &str, args: [f64; 4]) -> u64 {
        self.next_id += 1;
        let mut r = CtlRequest::zeroed();
        r.request_id = self.next_id;
        r.kind = kind;
        r.service = shared_types::name_to_bytes(service).expect("short");
        r.text_len = shared_types::write_text(&mut r.text, text) as u32;
        r.args = args;
        self.sup.on_ctl(&r);
        self.next_id
    }
    fn swap(&mut self, service: &str, sets: &[&str]) -> u64 {
        self.ctl(CtlKind::Swap, service, &sets.join("\n"), [0.0; 4])
    }
    /// The reply to request `id` (ok, body).
    fn reply(&self, id: u64) -> Option<(bool, Value)> {
        self.sup.out.replies.iter().find(|(i, _, _)| *i == id).map(|(_, ok, v)| (*ok, v.clone()))
    }
    fn refusal(&self, id: u64) -> String {
        let (ok, v) = self.reply(id).expect("answered at once");
        assert!(!ok, "{v}");
        v["error"].as_str().expect("an error text").to_string()
    }
    fn pd_status(&mut self, f: impl FnOnce(&mut PdStatus)) {
        let mut s = PdStatus::zeroed();
        f(&mut s);
        self.sup.on_pd_status(&s);
    }
    fn controls(&self, kind: ControlKind) -> Vec<(Option<ServiceKind>, [f64; 4])> {
        self.sup.out.controls.iter().filter(|c| c.0 == kind).map(|c| (c.1, c.2)).collect()
    }
}

#[test]
fn start_order_puts_the_skill_layer_before_the_tracker_and_the_recorder_first() {
    let walk = crate::resolve::resolve(&root(), "walk-g1", &[], None, None).expect("walk-g1").pipeline;
    assert_eq!(start_order(&walk, false), ["sim", "pd", "tracker"]);
    assert_eq!(start_order(&walk, true), ["recorder", "sim", "pd", "tracker"]);
    let hit = crate::resolve::resolve(&root(), "hit-g1", &[], None, None).expect("hit-g1").pipeline;
    assert_eq!(start_order(&hit, true), ["recorder", "sim", "pd", "hit", "tracker"]);
}

#[test]
fn each_host_of_a_split_run_starts_its_own_services_after_its_gateway() {
    let hit = crate::resolve::resolve(&root(), "hit-g1", &[], None, None).expect("hit-g1").pipeline;
    assert_eq!(start_order_on(&hit, true, Some(Host::Robot)), ["gateway", "recorder", "sim", "pd", "tracker"]);
    assert_eq!(start_order_on(&hit, true, Some(Host::Offboard)), ["gateway", "hit"], "the recorder stays on the robot");
    assert_eq!(start_order_on(&hit, false, None), ["sim", "pd", "hit", "tracker"], "no --host: one host, no gateway");
}

#[test]
fn the_offboard_run_ends_with_its_skill_layer_and_its_gateway_stops_last() {
    let mut h = harness_on("hit-g1", &["mode=\"realtime\""], Some(Host::Offboard));
    h.start();
    let (gw, hit) = (h.pid("gateway"), h.pid("hit"));
    assert_eq!(h.step(), Flow::Continue);
    // The robot's STOP crossed: the skill layer ends cleanly, and with it the run on this host.
    h.exit("hit", ExitHow::Clean);
    assert_eq!(h.step(), Flow::SimFinished);
    h.sup.end(0, false);
    assert!(h.proc(gw).termed, "the gateway is terminated once every other service has stopped");
    assert!(!h.proc(hit).termed);
    // On the robot, a clean exit of the tracker does not end the run (only the sim's does).
    let mut r = harness_on("hit-g1", &["mode=\"realtime\""], Some(Host::Robot));
    r.start();
    r.exit("tracker", ExitHow::Clean);
    assert_eq!(r.step(), Flow::Continue);
}

#[test]
fn the_robot_supervisor_sends_the_active_skill_to_a_remote_skill_layer_once_per_instance() {
    let mut r = harness_on("hit-g1", &["mode=\"realtime\""], Some(Host::Robot));
    r.start();
    let status = |kind: ServiceKind, epoch: u32, state: ServiceState, pid: u32| {
        let mut st = ServiceStatus::zeroed();
        st.set_kind(kind);
        st.set_state(state);
        st.header.epoch = epoch;
        st.pid = pid;
        st
    };
    for (epoch, state) in [(1, ServiceState::Starting), (1, ServiceState::Ready), (1, ServiceState::Running), (2, ServiceState::Ready)] {
        r.sup.on_status(&status(ServiceKind::Hit, epoch, state, 7));
    }
    assert_eq!(r.sup.out.resends, 2, "epoch 1 when ready, epoch 2 (a restart there) when ready");
    // The other host's gateway (same name, same epoch) does not move ours.
    let gw = r.pid("gateway");
    r.sup.on_status(&status(ServiceKind::Gateway, 1, ServiceState::Stopping, gw + 1000));
    assert_eq!(r.state("gateway"), SlotState::Running);
}

#[test]
fn startup_waits_for_every_ready_then_go_runs_all() {
    let mut h = harness("walk-g1", &[]);
    h.sup.spawn_all().expect("spawns");
    assert_eq!(h.spawned(), 3);
    assert_eq!(h.sup.out.events_named("start").len(), 1);
    h.report("sim", ServiceState::Warming);
    assert_eq!(h.state("sim").name(), "warming");
    h.report("sim", ServiceState::Ready);
    h.report("pd", ServiceState::Ready);
    assert!(!h.sup.poll_startup().expect("still starting"));
    // A report of another epoch does not count.
    h.report_epoch("tracker", 7, ServiceState::Ready);
    assert!(!h.sup.poll_startup().expect("still starting"));
    h.report("tracker", ServiceState::Running);
    assert!(h.sup.poll_startup().expect("started"));
    h.sup.go();
    assert!(h.sup.slots().iter().all(|s| s.state == SlotState::Running));
    assert_eq!(h.controls(ControlKind::Go), vec![(None, [0.0; 4])]);
    assert!(h.sup.out.infos.iter().any(|l| l.starts_with("all services ready after 1.000 s; GO")), "{:?}", h.sup.out.infos);
}

#[test]
fn startup_fails_naming_the_service_that_exited_and_its_log_with_the_library_hint() {
    let mut h = harness("walk-g1", &[]);
    h.sup.spawn_all().expect("spawns");
    std::fs::write(h.dir.join("pd.1.log"), "loading\nrt-pd: error while loading shared libraries: libmujoco.so.3.17.0\n").expect("log");
    h.exit("pd", ExitHow::Error(127));
    let e = h.sup.poll_startup().expect_err("pd exited").to_string();
    assert!(e.starts_with("pd exited during start-up (exited with an error); its log ("), "{e}");
    assert!(e.contains("pd.1.log") && e.contains("error while loading shared libraries") && e.contains("hint: libmujoco.so.3.17.0"), "{e}");
}

#[test]
fn startup_times_out_naming_who_is_not_ready() {
    let mut h = harness("walk-g1", &["supervisor.ready_timeout_s=2.0"]);
    h.sup.spawn_all().expect("spawns");
    h.report("sim", ServiceState::Ready);
    h.report("pd", ServiceState::Ready);
    h.advance_ms(2000);
    assert!(!h.sup.poll_startup().expect("exactly at the deadline: still waiting"));
    h.advance_ms(1);
    assert_eq!(h.sup.poll_startup().expect_err("late").to_string(), "not ready after 2 s: tracker");
}

#[test]
fn crash_restarts_after_the_backoff_under_a_new_epoch() {
    let mut h = harness("walk-g1", &["supervisor.first_restart_delay_ms=30"]);
    h.start();
    h.ctl(CtlKind::Cmd, "", "", [0.3, 0.0, 0.1, 0.0]);
    h.advance_ms(1000);
    let old_pid = h.pid("tracker");
    h.exit("tracker", ExitHow::Signal(9));
    assert_eq!(h.step(), Flow::Continue);
    let t_crash = h.clock.now_ns();
    assert_eq!(h.state("tracker"), SlotState::Restarting { at_ns: t_crash + 30_000_000 });
    assert!(
        h.sup.out.infos.iter().any(|l| l == "tracker exited (killed (SIGKILL)) at sim t = 0.00 s; restarting in 30 ms"),
        "{:?}",
        h.sup.out.infos
    );
    assert_eq!(h.sup.out.events_named("exited")[0]["how"], "killed (SIGKILL)");
    // Not before the backoff.
    h.advance_ms(29);
    h.step();
    assert_eq!((h.spawned(), h.epoch("tracker")), (3, 1));
    h.advance_ms(1);
    h.step();
    assert_eq!((h.spawned(), h.epoch("tracker"), h.state("tracker"), h.slot("tracker").restarts), (4, 2, SlotState::Starting, 1));
    assert_ne!(h.pid("tracker"), old_pid);
    let p = h.proc(h.pid("tracker"));
    assert_eq!((p.service.as_str(), p.epoch), ("tracker", 2), "spawned as tracker epoch 2");
    assert_eq!(h.w.0.borrow().cleanups, 1, "dead nodes cleaned before the restart");
    let restart = h.sup.out.events_named("restart")[0].clone();
    assert_eq!(
        (restart["epoch"].as_u64(), restart["restarts"].as_u64(), restart["stale_nodes_cleaned"].as_u64()),
        (Some(2), Some(1), Some(1))
    );
    // The dead instance's late READY does not count; the new one's does, and it gets the command.
    h.report_epoch("tracker", 1, ServiceState::Ready);
    h.step();
    assert_eq!(h.state("tracker"), SlotState::Starting);
    h.advance_ms(40);
    let commands_before = h.controls(ControlKind::SetCommand).len();
    h.report("tracker", ServiceState::Ready);
    h.step();
    assert_eq!(h.state("tracker"), SlotState::Running);
    assert_eq!(h.controls(ControlKind::SetCommand).len(), commands_before + 1);
    assert_eq!(h.controls(ControlKind::SetCommand).last(), Some(&(Some(ServiceKind::Tracker), [0.3, 0.0, 0.1, 0.0])));
    let restart_ms = h.sup.figures().restart_ms["tracker"].clone();
    assert!(restart_ms.len() == 1 && close(restart_ms[0], 70.0), "crash noticed → READY: 30 + 40 ms, {restart_ms:?}");
    assert!(close(h.sup.out.events_named("restarted")[0]["restart_ms"].as_f64().expect("ms"), 70.0));
    // A crash again within 10 s of the start: restart_backoff_ms, then doubled.
    for (n, want_ms) in [(3u32, 50u64), (4, 100)] {
        h.advance_ms(500);
        h.exit("tracker", ExitHow::Signal(11));
        h.step();
        assert!(
            h.sup.out.infos.last().is_some_and(|l| l.ends_with(&format!("restarting in {want_ms} ms"))),
            "{:?}",
            h.sup.out.infos.last()
        );
        h.advance_ms(want_ms);
        h.step();
        assert_eq!(h.epoch("tracker"), n);
        h.report("tracker", ServiceState::Ready);
        h.step();
    }
    // After more than 10 s of running the streak starts over.
    h.advance_ms(10_001);
    h.exit("tracker", ExitHow::Signal(11));
    h.step();
    assert!(h.sup.out.infos.last().is_some_and(|l| l.ends_with("restarting in 30 ms")), "{:?}", h.sup.out.infos.last());
    assert_eq!(h.sup.figures().restarts["tracker"], 3);
}

#[test]
fn a_restarted_sim_gets_go_and_a_restarted_skill_layer_its_skill() {
    let mut h = harness("hit-g1", &[]);
    h.start();
    let gos = h.controls(ControlKind::Go).len();
    for service in ["sim", "hit"] {
        h.exit(service, ExitHow::Signal(9));
        h.step();
        h.step();
        assert_eq!(h.epoch(service), 2, "{service} restarted at once (first_restart_delay_ms = 0)");
        h.report(service, ServiceState::Ready);
        h.step();
    }
    assert_eq!(h.controls(ControlKind::Go).len(), gos + 1);
    assert_eq!(h.controls(ControlKind::Go).last(), Some(&(Some(ServiceKind::Sim), [0.0; 4])));
    assert_eq!(h.sup.out.resends, 1);
}

#[test]
fn crash_loop_gives_up_after_max_restarts_with_the_reason() {
    let mut h = harness("walk-g1", &["supervisor.max_restarts=2"]);
    h.start();
    for epoch in 2..=3 {
        h.exit("tracker", ExitHow::Signal(11));
        h.step();
        h.advance_ms(2000);
        h.step();
        assert_eq!(h.epoch("tracker"), epoch);
        h.report("tracker", ServiceState::Ready);
        h.step();
    }
    h.exit("tracker", ExitHow::Signal(11));
    assert_eq!(h.step(), Flow::Continue, "the run goes on without a tracker");
    assert_eq!(h.state("tracker"), SlotState::Failed);
    assert_eq!(h.sup.out.infos.last().map(String::as_str), Some("tracker crashed 3 times; giving up on it (killed by a signal)"));
    let gave_up = h.sup.out.events_named("gave_up");
    assert_eq!((gave_up.len(), gave_up[0]["restarts"].as_u64()), (1, Some(2)));
    h.advance_ms(10_000);
    h.step();
    assert_eq!(h.spawned(), 5, "no restart after giving up");
    let id = h.ctl(CtlKind::Status, "", "", [0.0; 4]);
    let (_, st) = h.reply(id).expect("status");
    let tracker = st["services"].as_array().expect("services").iter().find(|s| s["name"] == "tracker").cloned().expect("tracker");
    assert_eq!((tracker["state"].as_str(), tracker["restarts"].as_u64()), (Some("failed"), Some(2)));
}

#[test]
fn giving_up_on_the_pd_fails_the_run_with_the_reason() {
    let mut h = harness("walk-g1", &["supervisor.max_restarts=0"]);
    h.start();
    h.exit("pd", ExitHow::Error(1));
    assert_eq!(h.step(), Flow::Failed("pd crashed 1 times; giving up on it (exited with an error)".into()));
}

#[test]
fn the_sims_clean_exit_ends_the_run_and_another_clean_exit_is_not_restarted() {
    let mut h = harness("walk-g1", &[]);
    h.start();
    h.exit("tracker", ExitHow::Clean);
    assert_eq!(h.step(), Flow::Continue);
    h.advance_ms(5000);
    h.step();
    assert_eq!((h.state("tracker"), h.slot("tracker").restarts, h.spawned()), (SlotState::Exited, 0, 3));
    h.exit("sim", ExitHow::Clean);
    assert_eq!(h.step(), Flow::SimFinished);
}

#[test]
fn swap_refused_for_each_reason_with_the_same_messages() {
    let mut h = harness("walk-g1", &[]);
    h.start();
    let tracker_pid = h.pid("tracker");
    let id = h.swap("hit", &[]);
    assert_eq!(h.refusal(id), "no service 'hit' in this run (running: sim, pd, tracker)");
    let id = h.swap("sim", &[]);
    assert_eq!(h.refusal(id), "sim cannot be swapped (every service but sim, bridge and supervisor can)");
    let id = h.swap("supervisor", &[]);
    assert_eq!(h.refusal(id), "supervisor cannot be swapped (every service but sim, bridge and supervisor can)");
    let id = h.swap("tracker", &["tracker.no_such_key=1"]);
    assert!(h.refusal(id).contains("no_such_key"), "{}", h.refusal(id));
    let id = h.swap("tracker", &["pd.watchdog.hold_ms=\"soon\""]);
    assert!(h.refusal(id).contains("hold_ms"), "{}", h.refusal(id));
    assert_eq!(h.spawned(), 3, "nothing started for a refused request");
    // A new instance that cannot be started: refused with the reason, the old one keeps running as it was.
    h.w.0.borrow_mut().fail_spawn = Some("tracker".into());
    let id = h.swap("tracker", &["pd.watchdog.hold_ms=50"]);
    assert_eq!(
        h.refusal(id),
        "cannot start the new tracker: service binary /nowhere/rt-tracker not found: run scripts/setup (it builds the release binaries)"
    );
    let t = h.slot("tracker");
    assert_eq!((t.pid, t.epoch, t.state, t.child.is_some()), (tracker_pid, 1, SlotState::Running, true));
    assert_eq!(t.pipeline_file, h.dir.join("pipeline.resolved.toml"), "the old config kept");
    assert_eq!(h.sup.swap_phase(), None);
    h.w.0.borrow_mut().fail_spawn = None;
    // One at a time.
    let first = h.swap("tracker", &[]);
    assert_eq!(h.reply(first), None, "a started swap answers when it ends");
    let id = h.swap("pd", &[]);
    assert_eq!(h.refusal(id), "another swap is in progress");
    assert_eq!(h.spawned(), 4);
}

#[test]
fn swap_while_restarting_is_refused_and_the_restart_goes_on() {
    let mut h = harness("walk-g1", &["supervisor.first_restart_delay_ms=500"]);
    h.start();
    h.exit("tracker", ExitHow::Signal(9));
    h.step();
    let id = h.swap("tracker", &[]);
    assert_eq!(h.refusal(id), "tracker is not running (restarting); try again");
    h.advance_ms(500);
    h.step();
    assert_eq!((h.epoch("tracker"), h.state("tracker")), (2, SlotState::Starting));
    let id = h.swap("tracker", &[]);
    assert_eq!(h.refusal(id), "tracker is not running (starting); try again");
    h.report("tracker", ServiceState::Ready);
    h.step();
    let id = h.swap("tracker", &[]);
    assert_eq!(h.reply(id), None, "running again: the swap starts");
    assert_eq!((h.epoch("tracker"), h.sup.swap_phase()), (3, Some(SwapPhase::Warming)));
}

#[test]
fn happy_swap_new_ready_then_followers_told_then_old_sigtermed_and_window_measured() {
    let mut h = harness("walk-g1", &[]);
    h.start();
    h.ctl(CtlKind::Cmd, "", "", [0.5, 0.0, 0.0, 0.0]);
    h.pd_status(|s| {
        s.header.sim_time_ns = 2_000_000_000;
        s.deadline_misses = 4;
        s.active_targets_epoch = 1;
    });
    let old_pid = h.pid("tracker");
    let t0 = h.clock.now_ns();
    let id = h.swap("tracker", &["pd.watchdog.hold_ms=50"]);
    assert_eq!(h.reply(id), None);
    let new_pid = h.pid("tracker");
    assert_ne!(new_pid, old_pid);
    assert_eq!((h.epoch("tracker"), h.state("tracker").name()), (2, "warming"));
    let file = h.dir.join("pipeline.tracker.e2.toml");
    assert!(std::fs::read_to_string(&file).expect("new config written").contains("hold_ms = 50"));
    assert_eq!(h.proc(new_pid).pipeline_file, file);
    assert_eq!(h.controls(ControlKind::MarkWindow), vec![(Some(ServiceKind::Pd), [1.0, 0.0, 0.0, 0.0])]);
    assert!(h.sup.out.infos.iter().any(|l| *l == format!("swap tracker: old pid {old_pid} → new pid {new_pid} (epoch 2)")));
    // Warming: nothing happens to the old one.
    h.advance_ms(300);
    h.step();
    assert_eq!(h.sup.swap_phase(), Some(SwapPhase::Warming));
    let commands = h.controls(ControlKind::SetCommand).len();
    h.report("tracker", ServiceState::Ready);
    h.step();
    assert_eq!(h.sup.swap_phase(), Some(SwapPhase::Following { since_ns: t0 + 300_000_000 }));
    // Followers told: the new tracker gets the current command at the next step; the old one still runs.
    h.step();
    assert_eq!(h.state("tracker"), SlotState::Running);
    assert_eq!(h.controls(ControlKind::SetCommand).len(), commands + 1);
    assert!(!h.proc(old_pid).termed, "the old one runs until the PD follows the new epoch");
    h.advance_ms(20);
    h.pd_status(|s| {
        s.header.sim_time_ns = 2_400_000_000;
        s.deadline_misses = 4;
        s.active_targets_epoch = 2;
        s.window_mark = 1;
    });
    h.step();
    assert!(h.proc(old_pid).termed && !h.proc(old_pid).killed, "SIGTERM, not SIGKILL");
    assert_eq!(h.sup.swap_phase(), Some(SwapPhase::Stopping));
    h.advance_ms(5);
    h.step();
    assert_eq!(h.sup.swap_phase(), None);
    let (ok, r) = h.reply(id).expect("answered");
    assert!(ok, "{r}");
    assert_eq!((r["old_pid"].as_u64(), r["new_pid"].as_u64()), (Some(old_pid as u64), Some(new_pid as u64)));
    assert_eq!((r["old_epoch"].as_u64(), r["new_epoch"].as_u64()), (Some(1), Some(2)));
    assert!(close(r["at_s"].as_f64().expect("at_s"), 2.0), "{r}");
    assert!(close(r["took_ms"].as_f64().expect("took_ms"), 325.0), "300 warming + 20 following + 5 stopping: {r}");
    assert!(r["error"].is_null());
    assert_eq!(h.sup.out.events_named("swap")[0]["ok"], true);
    // The window closes 1 s after the swap ended, with the PD's figures over it.
    h.pd_status(|s| {
        s.deadline_misses = 5;
        s.window_mark = 1;
        s.window_max_target_gap_ns = 12_000_000;
        s.window_max_tick_ns = 80_000;
        s.active_targets_epoch = 2;
    });
    h.advance_ms(999);
    h.step();
    assert!(h.sup.figures().swaps.is_empty(), "window still open");
    h.advance_ms(1);
    h.step();
    let swaps = h.sup.figures().swaps;
    assert_eq!(swaps.len(), 1);
    assert_eq!((swaps[0]["service"].as_str(), swaps[0]["ok"].as_bool()), (Some("tracker"), Some(true)));
    assert_eq!(swaps[0]["pd_deadline_misses"].as_u64(), Some(1), "5 − 4 at the start");
    assert!(close(swaps[0]["max_target_gap_ms"].as_f64().expect("gap"), 12.0), "{}", swaps[0]);
    assert!(close(swaps[0]["pd_max_tick_us"].as_f64().expect("tick"), 80.0), "{}", swaps[0]);
    assert_eq!(h.slot("tracker").restarts, 0, "a swap is not a restart");
}

#[test]
fn a_swap_whose_new_instance_exits_while_warming_keeps_the_old_one_and_its_config() {
    let mut h = harness("walk-g1", &[]);
    h.start();
    let old_pid = h.pid("tracker");
    let id = h.swap("tracker", &["pd.watchdog.hold_ms=50"]);
    std::fs::write(h.dir.join("tracker.2.log"), "a\nb\nc\nrt-tracker: model no-such-model.onnx not found\n").expect("log");
    h.advance_ms(100);
    h.exit("tracker", ExitHow::Error(1));
    assert_eq!(h.step(), Flow::Continue);
    let (ok, r) = h.reply(id).expect("answered");
    assert!(!ok);
    assert_eq!(r["error"], "the new tracker (epoch 2) exited while warming: b\nc\nrt-tracker: model no-such-model.onnx not found");
    assert_eq!(r["new_pid"], 0);
    let t = h.slot("tracker");
    assert_eq!((t.pid, t.epoch, t.state, t.restarts), (old_pid, 1, SlotState::Running, 0));
    assert_eq!(t.pipeline_file, h.dir.join("pipeline.resolved.toml"));
    assert!(!h.proc(old_pid).termed);
    // The next instance of that slot still gets a fresh epoch.
    h.exit("tracker", ExitHow::Signal(9));
    h.step();
    assert_eq!(h.epoch("tracker"), 3);
    assert_eq!(h.proc(h.pid("tracker")).pipeline_file, h.dir.join("pipeline.resolved.toml"), "restarted with the run's config");
}

#[test]
fn a_swap_whose_new_instance_is_not_ready_in_time_kills_it() {
    let mut h = harness("walk-g1", &["supervisor.ready_timeout_s=5.0"]);
    h.start();
    let old_pid = h.pid("tracker");
    let id = h.swap("tracker", &[]);
    let new_pid = h.pid("tracker");
    h.advance_ms(5000);
    h.step();
    assert_eq!(h.reply(id), None);
    h.advance_ms(1);
    h.step();
    let (ok, r) = h.reply(id).expect("answered");
    assert!(!ok);
    assert_eq!(r["error"], "the new tracker was not ready within 5 s");
    assert!(h.proc(new_pid).killed && !h.proc(old_pid).termed);
    assert_eq!(h.pid("tracker"), old_pid);
}

#[test]
fn an_old_instance_that_ignores_sigterm_is_killed_20_s_after_the_swap_started() {
    let mut h = harness("walk-g1", &[]);
    h.start();
    h.w.0.borrow_mut().ignore_term = true;
    let old_pd_pid = h.pid("pd");
    let id = h.swap("pd", &[]);
    assert_eq!(h.reply(id), None);
    h.report("pd", ServiceState::Ready);
    h.step();
    // Not the tracker: its consumers get 100 ms.
    h.advance_ms(100);
    h.step();
    assert!(!h.proc(old_pd_pid).termed);
    h.advance_ms(1);
    h.step();
    assert!(h.proc(old_pd_pid).termed);
    h.advance_ms(19_000);
    h.step();
    assert_eq!(h.reply(id), None, "still waiting for the old one");
    h.advance_ms(1_000);
    h.step();
    assert!(h.proc(old_pd_pid).killed);
    let (ok, r) = h.reply(id).expect("answered");
    assert!(ok, "{r}");
}

#[test]
fn the_run_ending_during_a_swap_kills_the_old_instance_and_answers() {
    let mut h = harness("walk-g1", &[]);
    h.start();
    let old_pid = h.pid("tracker");
    let id = h.swap("tracker", &[]);
    h.sup.abort_swap();
    assert!(h.proc(old_pid).killed);
    assert_eq!(h.refusal(id), "the run ended during the swap");
}

#[test]
fn stop_all_sends_stop_then_sigterm_after_3_s_then_sigkill_after_6_s() {
    let mut h = harness("walk-g1", &[]);
    h.start();
    h.w.0.borrow_mut().ignore_term = true;
    let t0 = h.clock.now_ns();
    h.sup.stop_all(0);
    assert_eq!(h.controls(ControlKind::Stop), vec![(None, [0.0; 4])]);
    let took_ms = (h.clock.now_ns() - t0) / 1_000_000;
    assert!((6000..=6002).contains(&took_ms), "{took_ms} ms");
    for pid in PID0..PID0 + 3 {
        let p = h.proc(pid);
        assert!(p.termed && p.killed, "{p:?}");
    }
    assert!(h.sup.out.infos.iter().any(|l| l == "tracker did not stop within 3 s; SIGTERM"));
    assert!(h.sup.out.infos.iter().any(|l| l == "tracker did not stop; SIGKILL"));
    // Services that stop on SIGTERM are not killed; a grace period lets them drain first.
    let mut h = harness("walk-g1", &[]);
    h.start();
    let t0 = h.clock.now_ns();
    h.sup.end(10_000_000_000, false);
    let took_ms = (h.clock.now_ns() - t0) / 1_000_000;
    assert!((13_000..=13_005).contains(&took_ms), "10 s grace, STOP, SIGTERM 3 s later: {took_ms} ms");
    assert!((PID0..PID0 + 3).all(|pid| h.proc(pid).termed && !h.proc(pid).killed));
    assert_eq!(h.sup.out.events_named("end")[0]["interrupted"], false);
}

#[test]
fn falls_are_counted_once_each_and_watchdog_stages_logged() {
    let mut h = harness("walk-g1", &[]);
    h.start();
    for z in [0.78, 0.45, 0.4, 0.58, 0.62, 0.3, 0.8] {
        h.sup.on_robot_state([1.0, 0.0, z], 1_000_000_000);
    }
    assert_eq!(h.sup.figures().falls, 2, "0.45 falls, 0.58 is not up again (< 0.6), 0.62 is, 0.3 falls again");
    assert_eq!(h.sup.out.events_named("fall").len(), 2);
    for stage in [PdStage::Hold, PdStage::Hold, PdStage::Damp, PdStage::Ramp, PdStage::Damp] {
        h.pd_status(|s| s.set_stage(stage));
    }
    assert_eq!(h.sup.figures().damping_episodes, 2);
    let stages: Vec<&str> = h.sup.out.events_named("watchdog_stage").iter().filter_map(|e| e["stage"].as_str()).collect();
    assert_eq!(stages, ["hold", "damp", "ramp", "damp"]);
    let id = h.ctl(CtlKind::Status, "", "", [0.0; 4]);
    let (_, st) = h.reply(id).expect("status");
    assert_eq!((st["falls"].as_u64(), st["upright"].as_bool(), st["pd_stage"].as_str()), (Some(2), Some(true), Some("damp")));
}

#[test]
fn status_messages_with_unknown_kinds_are_counted_and_ignored() {
    let mut h = harness("walk-g1", &[]);
    h.start();
    let infos = h.sup.out.infos.len();
    // A heartbeat of an unknown service kind, one with an unknown state, a PD status with an unknown stage.
    let mut st = ServiceStatus::zeroed();
    st.kind = 42;
    st.set_state(ServiceState::Ready);
    h.sup.on_status(&st);
    st.set_kind(ServiceKind::Pd);
    st.state = 42;
    h.sup.on_status(&st);
    h.pd_status(|s| s.stage = 42);
    assert!(h.sup.out.events_named("watchdog_stage").is_empty());
    assert_eq!(h.sup.figures().damping_episodes, 0);
    let logged: Vec<&String> = h.sup.out.infos[infos..].iter().collect();
    assert_eq!(logged.len(), 1, "only the first is logged: {logged:?}");
    assert!(logged[0].contains("unknown ServiceKind value 42"), "{}", logged[0]);
    let id = h.ctl(CtlKind::Status, "", "", [0.0; 4]);
    let (_, v) = h.reply(id).expect("status");
    assert_eq!((v["unknown_kinds"].as_u64(), v["pd_stage"].as_str()), (Some(3), None));
    assert!(v["services"].as_array().expect("services").iter().all(|s| s["state"] == "running"), "{v}");
}

#[test]
fn ctl_commands_are_checked_and_forwarded() {
    let mut h = harness("walk-g1", &[]);
    h.start();
    let id = h.ctl(CtlKind::Cmd, "", "", [f64::NAN, 0.0, 0.0, 0.0]);
    assert!(h.refusal(id).contains("is not finite"));
    assert!(h.controls(ControlKind::SetCommand).is_empty());
    let id = h.ctl(CtlKind::Skill, "pick", "", [0.0; 4]);
    assert_eq!(h.refusal(id), "this pipeline has no skill layer ([hit])");
    // damp is a state machine request: the PD answers it (the reply waits for its FsmEvent, 1 s at most).
    let id = h.ctl(CtlKind::Damp, "", "", [0.0; 4]);
    assert!(h.reply(id).is_none(), "no reply before the PD answers");
    assert_eq!(h.controls(ControlKind::Fsm), vec![(Some(ServiceKind::Pd), [FsmState::Damping.code() as f64, 0.0, 0.0, 0.0])]);
    let mut ev = FsmEvent::zeroed();
    ev.request_id = 1;
    ev.accepted = 1;
    ev.from = FsmState::Policy.code();
    ev.to = FsmState::Damping.code();
    h.sup.on_fsm_event(&ev);
    assert_eq!(h.reply(id).map(|r| (r.0, r.1["state"].clone())), Some((true, json!("damping"))));
    // A refusal is a failed reply with the PD's reason; no answer in 1 s is one too.
    let id = h.ctl(CtlKind::Engage, "", "", [0.0; 4]);
    ev.request_id = 2;
    ev.accepted = 0;
    ev.from = FsmState::Damping.code();
    ev.to = FsmState::Policy.code();
    ev.text_len = shared_types::write_text(&mut ev.text, "policy is not reachable from damping") as u32;
    h.sup.on_fsm_event(&ev);
    assert_eq!(h.refusal(id), "policy is not reachable from damping");
    let id = h.ctl(CtlKind::Stand, "", "", [0.0; 4]);
    h.advance_ms(1100);
    h.sup.step().expect("step");
    assert!(h.refusal(id).contains("the PD did not answer the stand request within 1 s"), "{}", h.refusal(id));
    let id = h.ctl_code(99, "", "", [0.0; 4]);
    assert_eq!(h.refusal(id), "unknown ctl request kind 99");
}

#[test]
fn ctl_cmd_is_rate_limited_like_every_input() {
    let mut h = harness("walk-g1", &[]);
    h.start();
    let id = h.ctl(CtlKind::Cmd, "", "", [1.0, 0.0, 0.0, 0.0]);
    assert_eq!(h.reply(id).map(|r| r.1["rate_limited"].clone()), Some(json!(true)));
    h.advance_ms(100);
    h.sup.step().expect("step");
    let last = h.controls(ControlKind::SetCommand).last().expect("a command was sent").1;
    assert!((last[0] - 0.1).abs() < 1e-6, "0.1 m/s after 100 ms at 1 m/s²: {last:?}");
    h.advance_ms(2000);
    h.sup.step().expect("step");
    assert_eq!(h.controls(ControlKind::SetCommand).last().expect("sent").1[0], 1.0);
}

#[test]
fn input_actions_become_state_machine_requests_and_shaped_commands() {
    let mut h = harness("walk-g1", &[]);
    h.start();
    assert!(!h.sup.on_input("keyboard", &rt_input::Action::SoftStart));
    assert_eq!(h.controls(ControlKind::Fsm), vec![(Some(ServiceKind::Pd), [FsmState::SoftStart.code() as f64, 0.0, 0.0, 0.0])]);
    // A velocity request is rate limited: 1 m/s² forward, so 0.1 m/s after 100 ms, 1.0 m/s after 1 s.
    h.sup.on_input("keyboard", &rt_input::Action::command([1.0, 0.0, 0.0]));
    h.sup.step().expect("step");
    h.advance_ms(100);
    h.sup.step().expect("step");
    let sent = h.controls(ControlKind::SetCommand);
    let last = sent.last().expect("a command was sent").1;
    assert!((last[0] - 0.1).abs() < 1e-6, "0.1 m/s after 100 ms at 1 m/s², sent {sent:?}");
    h.advance_ms(2000);
    h.sup.step().expect("step");
    assert_eq!(h.controls(ControlKind::SetCommand).last().expect("sent").1[0], 1.0);
    // Quit damps and ends the run.
    assert!(h.sup.on_input("keyboard", &rt_input::Action::Quit));
    assert_eq!(h.controls(ControlKind::Fsm).last().expect("damp").1[0], FsmState::Damping.code() as f64);
}

#[test]
fn a_restarted_pd_resumes_the_state_machine_state_its_predecessor_reported() {
    let mut h = harness("walk-g1", &["supervisor.first_restart_delay_ms=0"]);
    h.start();
    assert_eq!(h.proc(h.pid("pd")).fsm_resume, None, "the first PD starts in the pipeline's start state");
    h.pd_status(|s| s.fsm_state = FsmState::Stand.code());
    h.exit("pd", ExitHow::Signal(9));
    h.step();
    h.advance_ms(1);
    h.step();
    let p = h.proc(h.pid("pd"));
    assert_eq!((p.epoch, p.fsm_resume), (2, Some("stand")), "the restarted PD resumes in stand");
}

#[test]
fn a_run_with_several_policies_starts_a_tracker_each_and_ctl_switch_and_fallback_go_to_the_pd() {
    let mut h = harness("switch-g1", &[]);
    assert_eq!(start_order(h.sup.pipeline(), false), ["sim", "pd", "tracker", "tracker-dance"]);
    h.start();
    assert!(h.sup.slots().iter().all(|s| s.state == SlotState::Running), "every tracker said READY under its own slot");
    let p = h.proc(h.pid("tracker-dance"));
    assert_eq!((p.service.as_str(), p.policy_slot), ("tracker-dance", Some(1)));
    assert_eq!(h.proc(h.pid("tracker")).policy_slot, None);
    // switch NAME: to the PD by slot; the reply waits for the PD's answer.
    let id = h.ctl(CtlKind::Switch, "dance", "", [0.0; 4]);
    assert!(h.reply(id).is_none());
    assert_eq!(h.controls(ControlKind::Switch), vec![(Some(ServiceKind::Pd), [1.0, 0.0, 0.0, 0.0])]);
    let mut ev = FsmEvent::zeroed();
    (ev.request_id, ev.accepted, ev.from, ev.to, ev.from_policy, ev.to_policy) =
        (1, 1, FsmState::Policy.code(), FsmState::Policy.code(), 0, 1);
    h.sup.on_fsm_event(&ev);
    let (ok, v) = h.reply(id).expect("answered");
    assert!(ok && v["policy"] == "dance" && v["state"] == "policy", "{v}");
    assert_eq!(h.sup.out.events_named("policy_switch").len(), 1);
    let id = h.ctl(CtlKind::Switch, "jump", "", [0.0; 4]);
    assert!(h.refusal(id).starts_with("no policy 'jump' in this run (policies: loco, dance;"), "{}", h.refusal(id));
    // fallback: the fallback's slot with the on-demand flag.
    h.ctl(CtlKind::Fallback, "", "", [0.0; 4]);
    assert_eq!(h.controls(ControlKind::Switch).last(), Some(&(Some(ServiceKind::Pd), [0.0, 1.0, 0.0, 0.0])));
    // state: the active policy and the switch phase from the PD's status.
    h.pd_status(|s| {
        (s.fsm_state, s.active_policy, s.switch_phase) = (FsmState::Policy.code(), 1, PdStatus::SWITCH_COOLDOWN);
    });
    let id = h.ctl(CtlKind::State, "", "", [0.0; 4]);
    let (_, v) = h.reply(id).expect("state");
    assert_eq!((v["state"].as_str(), v["policy"].as_str(), v["switch"].as_str()), (Some("policy"), Some("dance"), Some("cooldown")), "{v}");
    assert_eq!(v["policies"], json!(["loco", "dance"]));
    // A tracker of a further policy is restarted with its slot.
    h.exit("tracker-dance", ExitHow::Signal(9));
    h.step();
    h.advance_ms(100);
    h.step();
    let p = h.proc(h.pid("tracker-dance"));
    assert_eq!((p.epoch, p.policy_slot), (2, Some(1)));
    // One policy, no fallback: refused with what to configure.
    let mut h = harness("walk-g1", &[]);
    h.start();
    let id = h.ctl(CtlKind::Fallback, "", "", [0.0; 4]);
    assert_eq!(h.refusal(id), "this pipeline names no fallback policy ([switch] fallback = \"NAME\")");
}
