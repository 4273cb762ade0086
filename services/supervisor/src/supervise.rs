//! The watch loop of one run over iceoryx2: it wires the run's ports to the [`Supervisor`] state machine
//! (which owns the slots, swaps and restarts), hosts the top layer through [`crate::top`], and merges the
//! summary at the end. `--check` runs each service's own check.

use crate::machine::{Flow, Settings, Supervisor};
use crate::ports::{Outbox, SystemClock};
use crate::spawn::ProcessChildren;
use crate::top::{TopLayer, TopMsg};
use crate::{summary, Logger};
use rt_common::ipc::{self, Pub, Sub};
use rt_common::topics;
use rt_pipeline::Pipeline;
use shared_types::{names, Control, ControlKind, CtlRequest, CtlResponse, FsmEvent, PdStatus, ServiceKind, ServiceStatus};
use std::path::{Path, PathBuf};
use std::process::Command;

/// One run's settings.
pub struct RunSpec {
    /// Run id (namespace).
    pub run_id: String,
    /// Run folder.
    pub run_dir: PathBuf,
    /// Resolved pipeline file in the run folder.
    pub pipeline_file: PathBuf,
    /// The pipeline.
    pub pipeline: Pipeline,
    /// The top layer's effective settings (pipelines with `[task]`).
    pub top: Option<rt_top_config::TopConfig>,
    /// Record to this MCAP.
    pub record: Option<PathBuf>,
    /// Directory of the service binaries.
    pub bin_dir: PathBuf,
    /// Monotonic ns when the supervisor process started.
    pub t0_ns: u64,
    /// A two-host run: this supervisor's host (`scripts/start --host`); None: one host.
    pub host: Option<rt_pipeline::hosts::Host>,
}

/// The supervisor's outbox on iceoryx2: `<run>/supervisor/control`, `…/ctl_response`, the log, and the
/// top layer (which re-sends the active skill to a restarted skill layer).
pub struct IpcOutbox {
    control: Pub<Control>,
    ctl_resp: Pub<CtlResponse>,
    /// The log (stderr, run folder, `/supervisor/log`).
    pub log: Logger,
    /// The top layer, once started (pipelines with `[task]`).
    pub top: Option<Box<dyn TopLayer>>,
}

impl IpcOutbox {
    /// Logs a message of the top layer.
    pub fn log_top(&mut self, m: TopMsg) {
        match m {
            TopMsg::Event(v) => self.log.event(v),
            TopMsg::Info(s) => self.log.info(&s),
        }
    }
    /// Logs what the top layer said since the last call.
    pub fn drain_top(&mut self) {
        let Some(t) = self.top.as_mut() else { return };
        let log = &mut self.log;
        t.drain(&mut |m| match m {
            TopMsg::Event(v) => log.event(v),
            TopMsg::Info(s) => log.info(&s),
        });
    }
}

impl Outbox for IpcOutbox {
    fn control(&mut self, kind: ControlKind, target: Option<ServiceKind>, epoch: u32, args: [f64; 4]) {
        let mut c = Control::new(kind, target);
        c.arg_epoch = epoch;
        c.args = args;
        let _ = self.control.send(&c);
    }
    fn reply(&mut self, request_id: u64, ok: bool, v: &serde_json::Value) {
        let text = v.to_string();
        let _ = self.ctl_resp.send_with(|r| {
            r.request_id = request_id;
            r.ok = ok as u32;
            r.len = shared_types::write_text(&mut r.json, &text) as u32;
        });
    }
    fn info(&mut self, msg: &str) {
        self.log.info(msg);
    }
    fn event(&mut self, v: serde_json::Value) {
        self.log.event(v);
    }
    fn resend_skill(&mut self) {
        if let Some(t) = self.top.as_ref() {
            t.resend_skill();
        }
    }
}

/// The run's subscriptions.
struct Inputs {
    status: Sub<ServiceStatus>,
    pd_status: Sub<PdStatus>,
    fsm_events: Sub<FsmEvent>,
    ctl_req: Sub<CtlRequest>,
    /// The robot's state, to report it in `ctl status` and to count falls as they happen.
    state: Sub<shared_types::RobotState>,
}

type Sup = Supervisor<SystemClock, ProcessChildren, IpcOutbox>;

impl Inputs {
    fn status_into(&self, sup: &mut Sup) -> anyhow::Result<()> {
        while let Some(st) = self.status.recv()? {
            sup.on_status(&st);
        }
        Ok(())
    }
    /// Everything that came in since the last call, handed to the supervisor.
    fn feed(&self, sup: &mut Sup) -> anyhow::Result<()> {
        if let Some(st) = self.state.latest()? {
            sup.out.log.sim_ns = st.header.sim_time_ns;
            sup.on_robot_state(st.base_pos_in_world_m, st.header.sim_time_ns);
            sup.on_remote_bytes(st.wireless_remote);
        }
        self.status_into(sup)?;
        sup.out.drain_top();
        while let Some(ev) = self.fsm_events.recv()? {
            sup.on_fsm_event(&ev);
        }
        while let Some(st) = self.pd_status.recv()? {
            sup.on_pd_status(&st);
        }
        while let Some(req) = self.ctl_req.recv()? {
            sup.on_ctl(&req);
        }
        Ok(())
    }
}

/// Start-up: every service spawned and READY (model loaded, warm, subscribed), then the top layer's
/// threads; stops everything on failure.
fn start_up(sup: &mut Sup, inputs: &Inputs, top: Option<Box<dyn crate::top::TopSetup>>, run_id: &str) -> anyhow::Result<()> {
    if let Err(e) = sup.spawn_all() {
        sup.stop_all(0);
        return Err(e);
    }
    loop {
        inputs.status_into(sup)?;
        match sup.poll_startup() {
            Ok(true) => break,
            Ok(false) => {}
            Err(e) => {
                sup.stop_all(0);
                return Err(e.into());
            }
        }
        if rt_common::signals::stop_requested() {
            sup.stop_all(0);
            anyhow::bail!("interrupted during start-up");
        }
        std::thread::sleep(std::time::Duration::from_micros(500));
    }
    // The task layer's ports exist before GO (the sim's first task gate must see its ack publisher).
    match top.map(|t| t.start(run_id)).transpose() {
        Ok(t) => sup.out.top = t,
        Err(e) => {
            sup.stop_all(0);
            return Err(e);
        }
    }
    Ok(())
}

/// How the watch loop ended.
struct Ending {
    interrupted: bool,
    failed: Option<String>,
}

/// Watches until the sim has finished, a vital service was given up, or Ctrl-C.
/// Input devices of the run: the keyboard when stdin is a terminal and `supervisor.keyboard` allows it (CI has
/// none), and a gamepad unless `supervisor.gamepad` is `off`. Key maps go to the log; the terminal is restored
/// when the devices are dropped (and on a panic).
fn open_devices(sup: &mut Sup) -> Vec<Box<dyn rt_input::InputBackend>> {
    use std::io::IsTerminal;
    let mut devices: Vec<Box<dyn rt_input::InputBackend>> = Vec::new();
    if sup.pipeline().supervisor.keyboard && std::io::stdin().is_terminal() {
        match rt_input::keyboard::KeyboardBackend::new() {
            Ok(k) => devices.push(Box::new(k)),
            Err(e) => sup.out.info(&format!("keyboard input off: {e}")),
        }
    }
    for d in &devices {
        sup.out.info(&format!("{} keys:\r\n{}", d.name(), rt_input::key_map_text(d.as_ref()).replace('\n', "\r\n")));
    }
    let pad = sup.pipeline().supervisor.gamepad.clone();
    if pad != "off" {
        match open_gamepad(&pad) {
            // A pad connected at start announces itself (with its key map) through take_notice.
            Ok(g) => {
                sup.out.info(&format!("{}: the first pad plugged in drives, its key map is printed then", g.name()));
                devices.push(g)
            }
            Err(e) => sup.out.info(&format!("gamepad input off: {e}")),
        }
    }
    devices
}

/// The gamepad backend for `supervisor.gamepad` (`auto` or a layout), profiles from `config/inputs/`.
#[cfg(feature = "gamepad")]
fn open_gamepad(choice: &str) -> Result<Box<dyn rt_input::InputBackend>, String> {
    use rt_input::gamepad::{GamepadBackend, PadSelect};
    let select =
        PadSelect::parse(choice).ok_or_else(|| format!("supervisor.gamepad = '{choice}' is not auto, xbox, switch or playstation"))?;
    let b = GamepadBackend::open(select, std::path::Path::new("config/inputs")).map_err(|e| e.to_string())?;
    Ok(Box::new(b))
}

#[cfg(not(feature = "gamepad"))]
fn open_gamepad(_choice: &str) -> Result<Box<dyn rt_input::InputBackend>, String> {
    Err("this rt-supervisor was built without its `gamepad` feature (cargo build -p rt-supervisor --features gamepad; needs libudev-dev)"
        .into())
}

fn watch(sup: &mut Sup, inputs: &Inputs) -> anyhow::Result<Ending> {
    let mut devices = open_devices(sup);
    // A bridge pipeline: Unitree's wireless remote, from each LowState_'s `wireless_remote` bytes.
    let with_remote = sup.pipeline().is_bridge() && sup.pipeline().supervisor.remote;
    let mut remote = with_remote.then(rt_input::remote::RemoteBackend::default);
    if let Some(r) = &remote {
        sup.out.info(&format!("{} keys:\r\n{}", rt_input::InputBackend::name(r), rt_input::key_map_text(r).replace('\n', "\r\n")));
    }
    let mut actions = Vec::new();
    loop {
        inputs.feed(sup)?;
        let now = rt_common::time::monotonic_ns();
        if let (Some(r), Some(bytes)) = (remote.as_mut(), sup.take_remote_bytes()) {
            r.feed(&bytes, now);
        }
        let backends = devices.iter_mut().map(|d| d.as_mut()).chain(remote.as_mut().map(|r| r as &mut dyn rt_input::InputBackend));
        for d in backends {
            while let Some(notice) = d.take_notice() {
                sup.out.info(&notice.replace('\n', "\r\n"));
            }
            actions.clear();
            if let Err(e) = d.poll(now, &mut actions) {
                sup.out.info(&format!("{}: {e}", d.name()));
            }
            for a in &actions {
                if sup.on_input(d.name(), a) {
                    sup.out.info(&format!("quit from the {}: stopping in order", d.name()));
                    return Ok(Ending { interrupted: true, failed: None });
                }
            }
        }
        let flow = match sup.step() {
            Ok(f) => f,
            Err(e) => {
                sup.stop_all(0);
                return Err(e);
            }
        };
        match flow {
            Flow::Continue => {}
            Flow::SimFinished => return Ok(Ending { interrupted: false, failed: None }),
            Flow::Failed(m) => return Ok(Ending { interrupted: false, failed: Some(m) }),
        }
        if rt_common::signals::stop_requested() {
            sup.out.info("interrupted: stopping in order");
            return Ok(Ending { interrupted: true, failed: None });
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
}

/// Runs the pipeline and returns the summary JSON.
pub fn run(spec: &RunSpec) -> anyhow::Result<serde_json::Value> {
    let run = &spec.run_id;
    // Stale resources of dead nodes (earlier aborted runs), removed through iceoryx2's API.
    let (stale_found, stale_cleaned) = crate::cleanup::cleanup_all_stale();
    let node = ipc::node(run, "supervisor")?;
    // The run lock: a second supervisor in the same namespace fails here.
    let lock_name = names::run_lock(run);
    let _lock = node
        .service_builder(&lock_name.as_str().try_into().map_err(|e| anyhow::anyhow!("{e:?}"))?)
        .event()
        .create()
        .map_err(|e| anyhow::anyhow!("another supervisor already runs in namespace '{run}' ({e:?})"))?;
    let mut log = Logger::new(Some(topics::SUPERVISOR_LOG.publisher(&node, run, 1)?), &spec.run_dir);
    // The top layer's settings, checked before any process starts.
    // The top layer runs in the supervisor of its host (`hosts.offboard` has "top" or not; one host: here).
    let top_here = match (spec.host, &spec.pipeline.hosts) {
        (Some(h), Some(hosts)) => hosts.host_of("top") == h,
        _ => true,
    };
    let top = if top_here { crate::top::prepare(&spec.pipeline, spec.top.as_ref())? } else { None };
    let control = topics::CONTROL.publisher(&node, run, 1)?;
    let inputs = Inputs {
        status: topics::SERVICE_STATUS.subscriber(&node, run, 64)?,
        pd_status: topics::PD_STATUS.subscriber(&node, run, 64)?,
        fsm_events: topics::FSM_EVENTS.subscriber(&node, run, 64)?,
        ctl_req: topics::CTL_REQUEST.subscriber(&node, run, 16)?,
        state: topics::ROBOT_STATE.subscriber(&node, run, 4)?,
    };
    let ctl_resp = topics::CTL_RESPONSE.publisher(&node, run, 1)?;
    if stale_found > 0 {
        log.info(&format!("removed stale iceoryx2 resources of {stale_cleaned}/{stale_found} dead nodes"));
    }
    // Where scripts/ctl finds this supervisor.
    let _ = std::fs::write(
        spec.run_dir.join("supervisor.json"),
        serde_json::json!({"pid": std::process::id(), "run_id": run, "pipeline": spec.pipeline.name,
            "host": spec.host.map(|h| h.as_str())})
        .to_string(),
    );
    let settings = Settings {
        run_id: run.clone(),
        run_dir: spec.run_dir.clone(),
        pipeline_file: spec.pipeline_file.clone(),
        pipeline: spec.pipeline.clone(),
        base_toml: toml::from_str(&std::fs::read_to_string(&spec.pipeline_file)?)?,
        recording: spec.record.is_some(),
        t0_ns: spec.t0_ns,
        host: spec.host,
    };
    let children = ProcessChildren {
        run_id: run.clone(),
        run_dir: spec.run_dir.clone(),
        bin_dir: spec.bin_dir.clone(),
        record: spec.record.clone(),
        host: spec.host,
    };
    let out = IpcOutbox { control, ctl_resp, log, top: None };
    let mut sup = Supervisor::new(settings, SystemClock, children, out);
    start_up(&mut sup, &inputs, top, run)?;
    sup.go();
    // Hypervisor steal over the run (realtime figures carry it: the machine, not the code, may be the cause).
    let steal = rt_common::steal::Interval::start();
    let ending = watch(&mut sup, &inputs)?;
    let steal_pct = steal.pct();
    sup.abort_swap();
    // Joins the task threads; what they said last is logged after.
    let task_summary = sup.out.top.take().map(|t| {
        let (last, v) = t.finish();
        for m in last {
            sup.out.log_top(m);
        }
        v
    });
    let grace_ns = if ending.interrupted || ending.failed.is_some() { 0 } else { 10_000_000_000 };
    sup.end(grace_ns, ending.interrupted);
    let figures = sup.figures();
    drop(sup);
    let mut summary = summary::build(spec, &figures.restarts, figures.go_ns)?;
    summary["swaps"] = serde_json::Value::Array(figures.swaps);
    // From noticing a crash to the restarted instance reporting READY, per service.
    summary["restart_ms"] = serde_json::json!(figures.restart_ms);
    summary["falls"] = serde_json::json!(figures.falls);
    summary["damping_episodes"] = serde_json::json!(figures.damping_episodes);
    summary["steal_pct"] = serde_json::json!(steal_pct);
    if let Some(t) = task_summary {
        summary["task"] = t;
    }
    if let Some(f) = ending.failed {
        summary["error"] = serde_json::Value::String(f);
    }
    if ending.interrupted {
        summary["interrupted"] = serde_json::Value::Bool(true);
    }
    Ok(summary)
}

/// `rt-tracker --check-spec` for policy slot `slot`: its spec and ONNX contract against the robot's joints
/// (MuJoCo: the robot file; a bridge: the DDS robot profile, which also refuses joints it does not drive).
fn policy_check_command(p: &rt_pipeline::Pipeline, slot: usize, bin_dir: &Path) -> Command {
    let mut cmd = Command::new(crate::spawn::binary(bin_dir, "tracker"));
    let (spec, model, _) = p.policy_of_slot(slot);
    cmd.arg("--check-spec").arg(spec);
    match &p.bridge {
        Some(b) => cmd.arg("--profile").arg(&b.robot),
        None => cmd.arg("--robot").arg(&p.sim().robot),
    };
    if let Some(m) = model {
        cmd.arg("--model").arg(m);
    }
    cmd
}

/// A bridge pipeline's policies against its robot profile, before anything is started: a profile that does
/// not drive a policy's joints (a 29-DoF policy on a 23-DoF robot, a locked waist) is refused with both named.
pub fn check_policies_against_profile(p: &rt_pipeline::Pipeline, bin_dir: &Path) -> anyhow::Result<()> {
    if p.bridge.is_none() {
        return Ok(());
    }
    for slot in 0..p.policy_names().len() {
        let out = policy_check_command(p, slot, bin_dir).output()?;
        if !out.status.success() {
            let msg = String::from_utf8_lossy(&out.stderr);
            anyhow::bail!("policy '{}' does not fit the robot profile: {}", p.policy_names()[slot], msg.trim());
        }
    }
    Ok(())
}

/// `--check`: validates the pipeline and everything it refers to by running each service with
/// `--check` (it loads its config, model and files, then exits), without starting a run.
pub fn check(r: &crate::resolve::Resolved, bin_dir: &Path) -> anyhow::Result<serde_json::Value> {
    let dir = std::env::temp_dir().join(format!("g1rt-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let file = dir.join("pipeline.resolved.toml");
    std::fs::write(&file, &r.text)?;
    let mut results = serde_json::Map::new();
    let mut ok = true;
    let mut checked = vec![r.pipeline.robot_service(), "pd", "tracker"];
    if r.pipeline.hit.is_some() {
        checked.push("hit");
    }
    for s in checked {
        let bin = crate::spawn::binary(bin_dir, s);
        let mut cmd = Command::new(&bin);
        if s == "tracker" {
            cmd = policy_check_command(&r.pipeline, 0, bin_dir);
        } else {
            cmd.arg("--check").arg("--pipeline").arg(&file).arg("--run-dir").arg(&dir);
        }
        let out = cmd.output();
        let (good, msg) = match out {
            Ok(o) => (o.status.success(), String::from_utf8_lossy(&o.stderr).trim().to_string()),
            Err(e) => (false, format!("cannot run {}: {e} (run scripts/setup)", bin.display())),
        };
        if !good {
            eprintln!("check: {s}: FAILED: {msg}");
        } else {
            eprintln!("check: {s}: ok");
        }
        ok &= good;
        results.insert(s.into(), serde_json::json!({"ok": good, "message": msg}));
    }
    let _ = std::fs::remove_dir_all(&dir);
    if !ok {
        anyhow::bail!("pipeline '{}' failed its check: {}", r.pipeline.name, serde_json::Value::Object(results));
    }
    Ok(serde_json::json!({"pipeline": r.pipeline.name, "check": "ok", "services": results}))
}
