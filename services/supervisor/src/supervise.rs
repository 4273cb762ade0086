//! Starting, watching, restarting and stopping the service processes of one run.

use crate::summary;
use rt_common::config::Pipeline;
use rt_common::ipc::{self, Pub, Qos, Sub};
use rt_common::time::monotonic_ns;
use shared_types::{
    control_kind, ctl_kind, names, pd_stage, service_kind, service_state, Control, CtlRequest, CtlResponse, LogLine, Payload, PdStatus, ServiceStatus,
};
use std::collections::BTreeMap;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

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
    /// Record to this MCAP.
    pub record: Option<PathBuf>,
    /// Directory of the service binaries.
    pub bin_dir: PathBuf,
    /// Monotonic ns when the supervisor process started.
    pub t0_ns: u64,
}

/// State of one service slot.
struct Slot {
    name: String,
    child: Option<Child>,
    pid: u32,
    epoch: u32,
    state: &'static str,
    restarts: u32,
    ready: bool,
    restart_at_ns: Option<u64>,
    exited_ok: bool,
    /// The resolved pipeline this service instance reads (a swap may change it).
    pipeline_file: PathBuf,
    /// GO (sim) / the current command (tracker) sent since the instance became ready.
    go_sent: bool,
    /// When the crash of the previous instance was noticed (for restart timing).
    crashed_at_ns: Option<u64>,
    /// Executable override (`supervisor.binaries.<name>`).
    binary: Option<PathBuf>,
    /// When this instance was started.
    started_ns: u64,
    /// Crashes in a row without 10 s of stable running between them (sets the restart backoff).
    crash_streak: u32,
}

fn binary(bin_dir: &Path, service: &str) -> PathBuf {
    bin_dir.join(format!("rt-{service}"))
}

/// Logs to stderr and to `/supervisor/log`.
pub struct Logger {
    log: Option<Pub<LogLine>>,
    file: Option<std::fs::File>,
    events: Option<std::fs::File>,
    /// Sim time of the newest robot state seen: the message timestamp of what is published.
    pub sim_ns: u64,
}

/// `v` (serialised as `s`) cut to at most `max` bytes: the longest string fields are shortened until
/// it fits.
pub fn fit_event(mut v: serde_json::Value, s: String, max: usize) -> String {
    if s.len() <= max {
        return s;
    }
    for _ in 0..16 {
        let Some(o) = v.as_object_mut() else { break };
        o.insert("truncated".into(), serde_json::Value::Bool(true));
        let longest = o.iter().filter_map(|(k, x)| x.as_str().map(|t| (k.clone(), t.len()))).max_by_key(|(_, n)| *n);
        let over = v.to_string().len().saturating_sub(max);
        let Some((k, n)) = longest else { break };
        let keep = n.saturating_sub(over + 64);
        let o = v.as_object_mut().expect("object");
        let t = o[&k].as_str().unwrap_or("").to_string();
        let mut cut = keep.min(t.len());
        while !t.is_char_boundary(cut) {
            cut -= 1;
        }
        o.insert(k, serde_json::Value::String(format!("{}…[{} bytes cut]", &t[..cut], t.len() - cut)));
        let out = v.to_string();
        if out.len() <= max {
            return out;
        }
    }
    serde_json::json!({"event": v.get("event").cloned().unwrap_or_default(), "truncated": true, "bytes": s.len()}).to_string()
}

impl Logger {
    /// A human line.
    pub fn info(&mut self, msg: &str) {
        eprintln!("supervisor: {msg}");
        if let Some(f) = self.file.as_mut() {
            use std::io::Write;
            let _ = writeln!(f, "{msg}");
        }
        self.publish(LogLine::LOG, 2, msg, self.sim_ns);
    }
    /// A machine event (JSON object with an "event" field): whole in the run folder's `events.jsonl`
    /// and `supervisor.log`; on `/supervisor/events` shortened to fit a [`LogLine`] if it must be
    /// (the longest strings cut, `"truncated": true`), so every message stays one valid JSON object.
    pub fn event(&mut self, v: serde_json::Value) {
        let s = v.to_string();
        use std::io::Write;
        if let Some(f) = self.file.as_mut() {
            let _ = writeln!(f, "EVENT {s}");
        }
        if let Some(f) = self.events.as_mut() {
            let _ = writeln!(f, "{s}");
        }
        // The event's own sim time when it has one (task-layer decisions), else the newest state's.
        let sim_ns = v.get("sim_time_s").and_then(|t| t.as_f64()).filter(|t| *t >= 0.0).map(|t| (t * 1e9).round() as u64);
        let fitted = fit_event(v, s, shared_types::LOG_TEXT_BYTES);
        self.publish(LogLine::EVENT, 2, &fitted, sim_ns.unwrap_or(self.sim_ns));
    }
    fn publish(&mut self, kind: u32, level: u32, text: &str, sim_ns: u64) {
        if let Some(p) = self.log.as_mut() {
            let mut l = LogLine::zeroed();
            l.header.sim_time_ns = sim_ns;
            l.kind = kind;
            l.level = level;
            l.set_text(text);
            let _ = p.send(&l);
        }
    }
}

/// A swap in progress.
struct Swap {
    request_id: u64,
    slot: usize,
    started_ns: u64,
    at_s: f64,
    old: Option<(Child, u32, u32)>,
    new_epoch: u32,
    phase: SwapPhase,
    mark: u64,
    misses_at_start: u64,
    deadline_ns: u64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum SwapPhase {
    /// New instance started; waiting for READY.
    Warming,
    /// READY; waiting for its consumers to follow it.
    Following(u64),
    /// Old instance told to stop; waiting for it to exit.
    Stopping,
}

/// A finished swap whose measurement window (until 1 s after it ended) is still open.
struct SwapWindow {
    entry: serde_json::Value,
    close_ns: u64,
    mark: u64,
    misses_at_start: u64,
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
    let mut log = Logger {
        log: Some(Pub::new(&node, &names::supervisor_log(run), Qos::STATUS, 1)?),
        file: std::fs::File::create(spec.run_dir.join("supervisor.log")).ok(),
        events: std::fs::File::create(spec.run_dir.join("events.jsonl")).ok(),
        sim_ns: 0,
    };
    // The top layer's settings, checked before any process starts.
    let task_setup = match spec.pipeline.task.as_ref() {
        Some(_) => Some(crate::task::TaskSetup::new(&spec.pipeline)?),
        None => None,
    };
    let mut control: Pub<Control> = Pub::new(&node, &names::control(run), Qos::STATUS, 1)?;
    let status_sub: Sub<ServiceStatus> = Sub::new(&node, &names::service_status(run), Qos::STATUS, 64)?;
    let pd_status: Sub<PdStatus> = Sub::new(&node, &names::pd_status(run), Qos::STATUS, 64)?;
    let ctl_req: Sub<CtlRequest> = Sub::new(&node, &names::ctl_request(run), Qos::STATUS, 16)?;
    // The robot's state, to report it in `ctl status` and to count falls as they happen.
    let state_sub: Sub<shared_types::RobotState> = Sub::new(&node, &names::robot_state(run), Qos::STREAM, 4)?;
    let mut ctl_resp: Pub<CtlResponse> = Pub::new(&node, &names::ctl_response(run), Qos::STATUS, 1)?;
    if stale_found > 0 {
        log.info(&format!("removed stale iceoryx2 resources of {stale_cleaned}/{stale_found} dead nodes"));
    }
    // Where scripts/ctl finds this supervisor.
    let _ = std::fs::write(
        spec.run_dir.join("supervisor.json"),
        serde_json::json!({"pid": std::process::id(), "run_id": run, "pipeline": spec.pipeline.name}).to_string(),
    );
    let base_toml: toml::Value = toml::from_str(&std::fs::read_to_string(&spec.pipeline_file)?)?;

    let p = &spec.pipeline;
    let mut order: Vec<String> = p.supervisor.start_order.clone();
    order.retain(|s| s != "recorder");
    if p.hit.is_some() && !order.iter().any(|s| s == "hit") {
        // The skill layer starts after the sim (it needs the robot description and the frames)
        // and before the tracker (which takes its q_ref).
        let at = order.iter().position(|s| s == "tracker").unwrap_or(order.len());
        order.insert(at, "hit".into());
    }
    if spec.record.is_some() {
        order.insert(0, "recorder".into());
    }
    let mut slots: Vec<Slot> = order
        .iter()
        .map(|n| Slot {
            name: n.clone(),
            child: None,
            pid: 0,
            epoch: 0,
            state: "starting",
            restarts: 0,
            ready: false,
            restart_at_ns: None,
            exited_ok: false,
            pipeline_file: spec.pipeline_file.clone(),
            go_sent: false,
            crashed_at_ns: None,
            binary: p.supervisor.binaries.get(n.as_str()).cloned(),
            started_ns: 0,
            crash_streak: 0,
        })
        .collect();
    let mut next_epoch: BTreeMap<String, u32> = BTreeMap::new();
    for s in slots.iter_mut() {
        spawn(spec, s, &mut next_epoch, &mut log)?;
    }
    log.event(serde_json::json!({"event":"start","pipeline":p.name,"mode":p.mode.as_str(),"run_id":run,
        "services": slots.iter().map(|s| serde_json::json!({"name":s.name,"pid":s.pid,"epoch":s.epoch})).collect::<Vec<_>>()}));

    // Readiness: every service reports READY (model loaded, warm, subscribed).
    let deadline = monotonic_ns() + (p.supervisor.ready_timeout_s * 1e9) as u64;
    loop {
        drain_status(&status_sub, &mut slots)?;
        if let Some(dead) = reap(&mut slots) {
            let s = &slots[dead];
            let log_path = spec.run_dir.join(format!("{}.{}.log", s.name, s.epoch));
            let mut tail = log_tail(&log_path, 6);
            if tail.contains("error while loading shared libraries") {
                tail.push_str(
                    "\n(hint: libmujoco.so.3.17.0 and libonnxruntime.so.1.31.1 come from the PyPI wheels in .venv: run scripts/setup, \
                     and start through scripts/start, which sets LD_LIBRARY_PATH and ORT_DYLIB_PATH to build/lib)",
                );
            }
            let name = s.name.clone();
            let state = s.state;
            stop_all(&mut slots, &mut control, &mut log);
            anyhow::bail!("{name} exited during start-up ({state}); its log ({}) ends:\n{tail}", log_path.display());
        }
        if slots.iter().all(|s| s.ready) {
            break;
        }
        if rt_common::signals::stop_requested() {
            stop_all(&mut slots, &mut control, &mut log);
            anyhow::bail!("interrupted during start-up");
        }
        if monotonic_ns() > deadline {
            let waiting: Vec<_> = slots.iter().filter(|s| !s.ready).map(|s| s.name.clone()).collect();
            stop_all(&mut slots, &mut control, &mut log);
            anyhow::bail!("not ready after {} s: {}", p.supervisor.ready_timeout_s, waiting.join(", "));
        }
        std::thread::sleep(std::time::Duration::from_micros(500));
    }
    // The task layer's ports exist before GO (the sim's first task gate must see its ack publisher).
    let task = match task_setup.map(|t| crate::task::TaskThreads::spawn(t, run)).transpose() {
        Ok(t) => t,
        Err(e) => {
            stop_all(&mut slots, &mut control, &mut log);
            return Err(e);
        }
    };
    for s in slots.iter_mut() {
        s.state = "running";
        s.go_sent = true;
    }
    log.info(&format!("all services ready after {:.3} s; GO", (monotonic_ns() - spec.t0_ns) as f64 * 1e-9));
    send_control(&mut control, control_kind::GO, u32::MAX, 0, [0.0; 4]);
    let go_ns = monotonic_ns();

    // Watch until the sim has finished (or Ctrl-C).
    let mut last_stage = pd_stage::WAITING;
    let mut last_pd: Option<PdStatus> = None;
    let mut interrupted = false;
    let mut failed: Option<String> = None;
    let mut swap: Option<Swap> = None;
    let mut windows: Vec<SwapWindow> = Vec::new();
    let mut swaps_done: Vec<serde_json::Value> = Vec::new();
    let mut command: Option<[f64; 3]> = None;
    let mut mark_seq = 0u64;
    let mut restart_ms: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut falls = 0u32;
    let mut damping_episodes = 0u32;
    let mut upright = true;
    let mut base = [0.0f64; 3];
    loop {
        if let Some(st) = state_sub.latest()? {
            base = st.base_pos_in_world_m;
            log.sim_ns = st.header.sim_time_ns;
            let z = base[2];
            if upright && z < p.sim.fall_z_m {
                upright = false;
                falls += 1;
                log.event(serde_json::json!({"event":"fall","sim_time_s": st.header.sim_time_ns as f64 * 1e-9, "base": base, "falls": falls}));
            } else if !upright && z > p.sim.fall_z_m + 0.1 {
                upright = true;
            }
        }
        drain_status(&status_sub, &mut slots)?;
        if let Some(t) = task.as_ref() {
            drain_task(t, &mut log);
        }
        while let Some(st) = pd_status.recv()? {
            if st.stage != last_stage {
                last_stage = st.stage;
                if st.stage == pd_stage::DAMP {
                    damping_episodes += 1;
                }
                log.event(serde_json::json!({"event":"watchdog_stage","stage":pd_stage::name(st.stage),
                    "sim_time_s": st.header.sim_time_ns as f64 * 1e-9, "target_age_ms": st.target_age_ns as f64 * 1e-6}));
            }
            last_pd = Some(st);
        }
        let sim_s = last_pd.map(|s| s.header.sim_time_ns as f64 * 1e-9).unwrap_or(0.0);
        // A restarted sim waits for GO; a restarted/swapped tracker gets the current command.
        for i in 0..slots.len() {
            if slots[i].ready && !slots[i].go_sent {
                slots[i].go_sent = true;
                slots[i].state = "running";
                if let Some(t) = slots[i].crashed_at_ns.take() {
                    let ms = (monotonic_ns() - t) as f64 * 1e-6;
                    restart_ms.entry(slots[i].name.clone()).or_default().push(ms);
                    log.event(serde_json::json!({"event":"restarted","service":slots[i].name,"pid":slots[i].pid,"epoch":slots[i].epoch,
                        "restart_ms": ms, "sim_time_s": sim_s}));
                }
                match slots[i].name.as_str() {
                    "sim" => send_control(&mut control, control_kind::GO, service_kind::SIM, 0, [0.0; 4]),
                    "tracker" => {
                        if let Some(c) = command {
                            send_control(&mut control, control_kind::SET_COMMAND, service_kind::TRACKER, 0, [c[0], c[1], c[2], 0.0]);
                        }
                    }
                    // A restarted or swapped-in skill layer starts with no skill: the task layer
                    // sends it the active step's skill again.
                    "hit" => {
                        if let Some(t) = task.as_ref() {
                            t.resend_skill();
                        }
                    }
                    _ => {}
                }
            }
        }
        // scripts/ctl requests.
        while let Some(req) = ctl_req.recv()? {
            if req.kind == ctl_kind::SWAP && swap.is_none() {
                // The PD keeps one measurement window: close any still-open one (< 1 s) now.
                for w in windows.drain(..) {
                    swaps_done.push(close_window(w, last_pd.as_ref()));
                }
            }
            let reply = handle_ctl(&req, spec, &base_toml, &mut slots, &mut next_epoch, &mut control, &mut log, &mut swap, &mut command, &mut mark_seq, sim_s, last_pd.as_ref());
            if let Some((ok, mut v)) = reply {
                if req.kind == ctl_kind::STATUS {
                    v["base"] = serde_json::json!(base);
                    v["falls"] = serde_json::json!(falls);
                    v["upright"] = serde_json::json!(upright);
                    v["swaps"] = serde_json::json!(swaps_done.len());
                }
                send_reply(&mut ctl_resp, req.request_id, ok, &v);
            }
        }
        // Swap progress.
        if let Some(sw) = swap.as_mut() {
            let now = monotonic_ns();
            let slot = &mut slots[sw.slot];
            let mut finish: Option<(bool, String)> = None;
            if slot.child.is_none() && sw.phase != SwapPhase::Stopping {
                let log_path = spec.run_dir.join(format!("{}.{}.log", slot.name, sw.new_epoch));
                finish = Some((false, format!("the new {} (epoch {}) exited while warming: {}", slot.name, sw.new_epoch, log_tail(&log_path, 3).trim())));
            } else if now > sw.deadline_ns {
                finish = Some((false, format!("the new {} was not ready within {} s", slot.name, p.supervisor.ready_timeout_s)));
            } else {
                match sw.phase {
                    SwapPhase::Warming if slot.ready => {
                        slot.go_sent = false; // re-sends the command to a new tracker
                        sw.phase = SwapPhase::Following(now);
                    }
                    SwapPhase::Following(t) => {
                        // The PD follows the newest tracker epoch at its next tick; the sim the newest PD.
                        let followed = match slot.name.as_str() {
                            "tracker" => last_pd.map(|s| s.active_targets_epoch >= sw.new_epoch).unwrap_or(false),
                            _ => now - t > 100_000_000,
                        };
                        if followed || now - t > 2_000_000_000 {
                            if let Some((_, pid, _)) = sw.old.as_ref() {
                                // SAFETY: a pid we spawned and have not reaped.
                                unsafe { libc::kill(*pid as i32, libc::SIGTERM) };
                            }
                            sw.phase = SwapPhase::Stopping;
                        }
                    }
                    SwapPhase::Stopping => {
                        let exited = match sw.old.as_mut() {
                            Some((c, _, _)) => matches!(c.try_wait(), Ok(Some(_))),
                            None => true,
                        };
                        if exited {
                            finish = Some((true, String::new()));
                        } else if now - sw.started_ns > 20_000_000_000 {
                            if let Some((c, _, _)) = sw.old.as_mut() {
                                let _ = c.kill();
                                let _ = c.wait();
                            }
                            finish = Some((true, "old instance needed SIGKILL".into()));
                        }
                    }
                    _ => {}
                }
            }
            if let Some((ok, why)) = finish {
                let sw = swap.take().expect("swap");
                let slot = &mut slots[sw.slot];
                let took_ms = (monotonic_ns() - sw.started_ns) as f64 * 1e-6;
                let (old_pid, old_epoch) = sw.old.as_ref().map(|(_, p, e)| (*p, *e)).unwrap_or((0, 0));
                let mut old = sw.old;
                if !ok {
                    // Keep the old instance; drop the new one.
                    if let Some(c) = slot.child.as_mut() {
                        let _ = c.kill();
                        let _ = c.wait();
                    }
                    if let Some((c, p, e)) = old.take() {
                        slot.child = Some(c);
                        slot.pid = p;
                        slot.epoch = e;
                        slot.ready = true;
                        slot.state = "running";
                    }
                } else if let Some((mut c, _, _)) = old.take() {
                    let _ = c.try_wait();
                }
                let reply = serde_json::json!({"service": slot.name, "ok": ok, "at_s": sw.at_s, "took_ms": took_ms,
                    "old_pid": old_pid, "new_pid": if ok { slot.pid } else { 0 }, "old_epoch": old_epoch, "new_epoch": sw.new_epoch,
                    "error": if ok { serde_json::Value::Null } else { serde_json::Value::String(why.clone()) }});
                log.event(serde_json::json!({"event":"swap","service":slot.name,"ok":ok,"at_s":sw.at_s,"took_ms":took_ms,
                    "old_pid":old_pid,"new_pid":slot.pid,"new_epoch":sw.new_epoch}));
                send_reply(&mut ctl_resp, sw.request_id, ok, &reply);
                windows.push(SwapWindow {
                    entry: serde_json::json!({"service": slot.name, "at_s": sw.at_s, "took_ms": took_ms, "ok": ok}),
                    close_ns: monotonic_ns() + 1_000_000_000,
                    mark: sw.mark,
                    misses_at_start: sw.misses_at_start,
                });
            }
        }
        // Close swap measurement windows one second after each swap ended.
        let now = monotonic_ns();
        let (open, closed): (Vec<SwapWindow>, Vec<SwapWindow>) = windows.drain(..).partition(|w| now < w.close_ns);
        windows = open;
        for w in closed {
            swaps_done.push(close_window(w, last_pd.as_ref()));
        }
        if let Some(i) = reap(&mut slots) {
            let swapping = swap.as_ref().map(|sw| sw.slot == i).unwrap_or(false);
            let s = &mut slots[i];
            if s.name == "sim" && s.exited_ok {
                break; // the run is over
            }
            if swapping {
                // The new instance of a swap died while warming: the swap keeps the old one.
            } else if s.exited_ok {
                // A clean exit is the service's own choice (it saw the sim's END, or STOP): not a crash.
                s.state = "exited";
            } else {
                if s.restarts >= p.supervisor.max_restarts {
                    let msg = format!("{} crashed {} times; giving up on it ({})", s.name, s.restarts + 1, s.state);
                    log.info(&msg);
                    log.event(serde_json::json!({"event":"gave_up","service":s.name,"restarts":s.restarts}));
                    s.state = "failed";
                    if s.name == "sim" || s.name == "pd" {
                        failed = Some(msg);
                        break;
                    }
                } else {
                    // The first restart is immediate (a control process is down); a service that crashes
                    // again within 10 s of its start backs off exponentially from restart_backoff_ms to
                    // restart_backoff_max_ms.
                    if monotonic_ns().saturating_sub(s.started_ns) > 10_000_000_000 {
                        s.crash_streak = 0;
                    }
                    let backoff = if s.crash_streak == 0 {
                        p.supervisor.first_restart_delay_ms
                    } else {
                        (p.supervisor.restart_backoff_ms << (s.crash_streak - 1).min(10)).min(p.supervisor.restart_backoff_max_ms)
                    };
                    s.crash_streak += 1;
                    log.info(&format!("{} exited ({}) at sim t = {sim_s:.2} s; restarting in {backoff} ms", s.name, s.state));
                    log.event(serde_json::json!({"event":"exited","service":s.name,"how":s.state,"sim_time_s":sim_s}));
                    s.state = "restarting";
                    s.crashed_at_ns = Some(monotonic_ns());
                    s.restart_at_ns = Some(monotonic_ns() + backoff * 1_000_000);
                }
            }
        }
        for i in 0..slots.len() {
            if let Some(at) = slots[i].restart_at_ns {
                if monotonic_ns() >= at {
                    let (found, cleaned) = ipc::cleanup_dead_nodes(run);
                    slots[i].restart_at_ns = None;
                    slots[i].restarts += 1;
                    spawn(spec, &mut slots[i], &mut next_epoch, &mut log)?;
                    slots[i].go_sent = false;
                    let s = &slots[i];
                    log.event(serde_json::json!({"event":"restart","service":s.name,"pid":s.pid,"epoch":s.epoch,
                        "restarts":s.restarts,"stale_nodes_cleaned":cleaned,"stale_nodes_found":found}));
                }
            }
        }
        if rt_common::signals::stop_requested() {
            interrupted = true;
            log.info("interrupted: stopping in order");
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    if let Some(mut sw) = swap.take() {
        if let Some((c, _, _)) = sw.old.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
        send_reply(&mut ctl_resp, sw.request_id, false, &serde_json::json!({"ok": false, "error": "the run ended during the swap"}));
    }
    let task_summary = task.map(|t| {
        // Joins the task threads; what they said last is logged after.
        let (rx, summary) = t.finish_with_rx();
        for m in rx.try_iter() {
            log_task_msg(m, &mut log);
        }
        summary
    });
    if interrupted || failed.is_some() {
        stop_all(&mut slots, &mut control, &mut log);
    } else {
        stop_all_after(&mut slots, &mut control, &mut log, 10_000_000_000);
    }
    for w in windows.drain(..) {
        swaps_done.push(close_window(w, last_pd.as_ref()));
    }
    let restarts: BTreeMap<String, u32> = slots.iter().map(|s| (s.name.clone(), s.restarts)).collect();
    log.event(serde_json::json!({"event":"end","interrupted":interrupted}));
    drop(log);
    let mut summary = summary::build(spec, &restarts, go_ns)?;
    summary["swaps"] = serde_json::Value::Array(swaps_done);
    // From noticing a crash to the restarted instance reporting READY, per service.
    summary["restart_ms"] = serde_json::json!(restart_ms);
    summary["falls"] = serde_json::json!(falls);
    summary["damping_episodes"] = serde_json::json!(damping_episodes);
    if let Some(t) = task_summary {
        summary["task"] = t;
    }
    if let Some(f) = failed {
        summary["error"] = serde_json::Value::String(f);
    }
    if interrupted {
        summary["interrupted"] = serde_json::Value::Bool(true);
    }
    Ok(summary)
}

fn log_task_msg(m: crate::task::TaskMsg, log: &mut Logger) {
    match m {
        crate::task::TaskMsg::Event(v) => log.event(v),
        crate::task::TaskMsg::Info(s) => log.info(&s),
    }
}

fn drain_task(t: &crate::task::TaskThreads, log: &mut Logger) {
    while let Ok(m) = t.rx.try_recv() {
        log_task_msg(m, log);
    }
}

/// A swap's entry with the PD's figures over its window.
fn close_window(w: SwapWindow, pd: Option<&PdStatus>) -> serde_json::Value {
    let mut e = w.entry;
    match pd.filter(|s| s.window_mark == w.mark) {
        Some(s) => {
            e["pd_deadline_misses"] = serde_json::json!(s.deadline_misses.saturating_sub(w.misses_at_start));
            e["max_target_gap_ms"] = serde_json::json!(s.window_max_target_gap_ns as f64 * 1e-6);
            e["pd_max_tick_us"] = serde_json::json!(s.window_max_tick_ns as f64 * 1e-3);
            e["pd_max_wake_late_us"] = serde_json::json!(s.window_max_wake_late_ns as f64 * 1e-3);
        }
        None => {
            e["pd_deadline_misses"] = serde_json::Value::Null;
            e["max_target_gap_ms"] = serde_json::Value::Null;
        }
    }
    e
}

fn send_control(control: &mut Pub<Control>, kind: u32, target: u32, epoch: u32, args: [f64; 4]) {
    let mut c = Control::zeroed();
    c.kind = kind;
    c.target_kind = target;
    c.arg_epoch = epoch;
    c.args = args;
    let _ = control.send(&c);
}

fn send_reply(p: &mut Pub<CtlResponse>, id: u64, ok: bool, v: &serde_json::Value) {
    let text = v.to_string();
    let _ = p.send_with(|r| {
        r.request_id = id;
        r.ok = ok as u32;
        r.len = shared_types::write_text(&mut r.json, &text) as u32;
    });
}

fn log_tail(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// Handles one ctl request; `None` when the reply comes later (swap).
#[allow(clippy::too_many_arguments)]
fn handle_ctl(
    req: &CtlRequest,
    spec: &RunSpec,
    base: &toml::Value,
    slots: &mut [Slot],
    next_epoch: &mut BTreeMap<String, u32>,
    control: &mut Pub<Control>,
    log: &mut Logger,
    swap: &mut Option<Swap>,
    command: &mut Option<[f64; 3]>,
    mark_seq: &mut u64,
    sim_s: f64,
    pd: Option<&PdStatus>,
) -> Option<(bool, serde_json::Value)> {
    let err = |m: String| Some((false, serde_json::json!({"ok": false, "error": m})));
    match req.kind {
        ctl_kind::STATUS => Some((
            true,
            serde_json::json!({"pipeline": spec.pipeline.name, "run_id": spec.run_id, "sim_time_s": sim_s, "mode": spec.pipeline.mode.as_str(),
                "pd_stage": pd.map(|s| pd_stage::name(s.stage)),
                "services": slots.iter().map(|s| serde_json::json!({"name": s.name, "pid": s.pid, "state": s.state, "restarts": s.restarts, "epoch": s.epoch})).collect::<Vec<_>>()}),
        )),
        ctl_kind::CMD => {
            let c = [req.args[0], req.args[1], req.args[2]];
            if c.iter().any(|v| !v.is_finite()) {
                return err(format!("command {c:?} is not finite"));
            }
            *command = Some(c);
            send_control(control, control_kind::SET_COMMAND, service_kind::TRACKER, 0, [c[0], c[1], c[2], 0.0]);
            log.event(serde_json::json!({"event":"command","vx":c[0],"vy":c[1],"yaw_rate":c[2],"sim_time_s":sim_s}));
            Some((true, serde_json::json!({"ok": true, "command": c, "at_s": sim_s})))
        }
        ctl_kind::DAMP | ctl_kind::RESUME => {
            let k = if req.kind == ctl_kind::DAMP { control_kind::DAMP } else { control_kind::RESUME };
            send_control(control, k, service_kind::PD, 0, [0.0; 4]);
            let what = if req.kind == ctl_kind::DAMP { "damp" } else { "resume" };
            log.event(serde_json::json!({"event": what, "sim_time_s": sim_s}));
            Some((true, serde_json::json!({"ok": true, "sent": what, "at_s": sim_s})))
        }
        ctl_kind::SKILL => {
            let name = shared_types::name_from_bytes(&req.service).to_string();
            let Some(hc) = spec.pipeline.hit.as_ref() else {
                return err("this pipeline has no skill layer ([hit])".into());
            };
            let (idx, none) = if name == "none" {
                (0.0, 1.0)
            } else {
                match hc.skills.iter().position(|s| s.name == name) {
                    Some(i) => (i as f64, 0.0),
                    None => return err(format!("no skill '{name}' (skills: {})", hc.skills.iter().map(|s| s.name.as_str()).collect::<Vec<_>>().join(", "))),
                }
            };
            send_control(control, control_kind::SET_SKILL, service_kind::HIT, 0, [idx, none, 0.0, 0.0]);
            log.event(serde_json::json!({"event":"skill","skill":name,"sim_time_s":sim_s}));
            Some((true, serde_json::json!({"ok": true, "skill": name, "at_s": sim_s})))
        }
        ctl_kind::RESET => {
            send_control(control, control_kind::RESET, service_kind::SIM, 0, [0.0; 4]);
            log.event(serde_json::json!({"event":"reset","sim_time_s":sim_s}));
            Some((true, serde_json::json!({"ok": true, "sent": "reset", "at_s": sim_s})))
        }
        ctl_kind::SWAP => {
            let service = shared_types::name_from_bytes(&req.service).to_string();
            if swap.is_some() {
                return err("another swap is in progress".into());
            }
            if service == "sim" || service == "supervisor" {
                return err(format!("{service} cannot be swapped (every service but sim and supervisor can)"));
            }
            let Some(idx) = slots.iter().position(|s| s.name == service) else {
                return err(format!("no service '{service}' in this run (running: {})", slots.iter().map(|s| s.name.as_str()).collect::<Vec<_>>().join(", ")));
            };
            if slots[idx].child.is_none() || !slots[idx].ready {
                return err(format!("{service} is not running ({}); try again", slots[idx].state));
            }
            // The new instance's config: the run's resolved pipeline plus the --set overrides.
            let sets: Vec<String> = shared_types::read_text(&req.text, req.text_len as usize).lines().filter(|l| !l.trim().is_empty()).map(String::from).collect();
            let mut value = base.clone();
            for s in &sets {
                if let Err(e) = rt_common::config::apply_set(&mut value, s) {
                    return err(e);
                }
            }
            let label = format!("swap {service} --set {}", sets.join(" "));
            let parsed: Result<rt_common::config::Pipeline, _> = rt_common::config::from_value(Path::new(&label), value.clone());
            let new_binary = match parsed {
                Err(e) => return err(e.to_string()),
                Ok(pl) => {
                    if let Err(e) = pl.validate(Path::new(&label)) {
                        return err(e.to_string());
                    }
                    pl.supervisor.binaries.get(&service).cloned()
                }
            };
            let epoch = next_epoch.get(&service).copied().unwrap_or(0) + 1;
            let file = spec.run_dir.join(format!("pipeline.{service}.e{epoch}.toml"));
            if let Err(e) = std::fs::write(&file, toml::to_string_pretty(&value).unwrap_or_default()) {
                return err(format!("cannot write {}: {e}", file.display()));
            }
            *mark_seq += 1;
            send_control(control, control_kind::MARK_WINDOW, service_kind::PD, 0, [*mark_seq as f64, 0.0, 0.0, 0.0]);
            let slot = &mut slots[idx];
            let old = slot.child.take().map(|c| (c, slot.pid, slot.epoch));
            slot.pipeline_file = file;
            slot.binary = new_binary;
            if let Err(e) = spawn(spec, slot, next_epoch, log) {
                if let Some((c, p, e2)) = old {
                    slot.child = Some(c);
                    slot.pid = p;
                    slot.epoch = e2;
                    slot.ready = true;
                    slot.state = "running";
                }
                return err(format!("cannot start the new {service}: {e}"));
            }
            slot.state = "warming";
            slot.go_sent = true;
            log.info(&format!("swap {service}: old pid {} → new pid {} (epoch {})", old.as_ref().map(|o| o.1).unwrap_or(0), slot.pid, slot.epoch));
            *swap = Some(Swap {
                request_id: req.request_id,
                slot: idx,
                started_ns: monotonic_ns(),
                at_s: sim_s,
                old,
                new_epoch: slot.epoch,
                phase: SwapPhase::Warming,
                mark: *mark_seq,
                misses_at_start: pd.map(|s| s.deadline_misses).unwrap_or(0),
                deadline_ns: monotonic_ns() + (spec.pipeline.supervisor.ready_timeout_s * 1e9) as u64,
            });
            None
        }
        k => err(format!("unknown ctl request kind {k}")),
    }
}

fn spawn(spec: &RunSpec, s: &mut Slot, next_epoch: &mut BTreeMap<String, u32>, log: &mut Logger) -> anyhow::Result<()> {
    let e = next_epoch.entry(s.name.clone()).or_insert(0);
    *e += 1;
    s.epoch = *e;
    let bin = s.binary.clone().unwrap_or_else(|| binary(&spec.bin_dir, &s.name));
    if !bin.exists() {
        anyhow::bail!("service binary {} not found: run scripts/setup (it builds the release binaries)", bin.display());
    }
    let logf = std::fs::File::create(spec.run_dir.join(format!("{}.{}.log", s.name, s.epoch)))?;
    let mut cmd = Command::new(&bin);
    cmd.arg("--pipeline")
        .arg(&s.pipeline_file)
        .arg("--run-id")
        .arg(&spec.run_id)
        .arg("--epoch")
        .arg(s.epoch.to_string())
        .arg("--run-dir")
        .arg(&spec.run_dir)
        .stdin(Stdio::null())
        .stdout(logf.try_clone()?)
        .stderr(logf)
        // Own process group: a Ctrl-C in the terminal reaches the supervisor only, which then
        // stops the services in order.
        .process_group(0);
    if s.name == "recorder" {
        if let Some(r) = &spec.record {
            cmd.arg("--out").arg(r);
        }
    }
    let child = cmd.spawn().map_err(|e| anyhow::anyhow!("cannot start {}: {e}", bin.display()))?;
    s.started_ns = monotonic_ns();
    s.pid = child.id();
    s.child = Some(child);
    s.ready = false;
    s.exited_ok = false;
    s.state = "starting";
    log.info(&format!("started {} (pid {}, epoch {})", s.name, s.pid, s.epoch));
    Ok(())
}

fn drain_status(sub: &Sub<ServiceStatus>, slots: &mut [Slot]) -> anyhow::Result<()> {
    while let Some(st) = sub.recv()? {
        let Some(name) = service_kind::NAMES.get(st.kind as usize) else { continue };
        if let Some(s) = slots.iter_mut().find(|s| s.name == *name && s.epoch == st.header.epoch) {
            match st.state {
                service_state::READY | service_state::RUNNING => {
                    s.ready = true;
                    if s.state == "starting" || s.state == "restarting" {
                        s.state = "warming";
                    }
                }
                service_state::WARMING => s.state = "warming",
                _ => {}
            }
        }
    }
    Ok(())
}

/// Reaps exited children at once (no zombies: iceoryx2 must see a dead process as dead).
/// Returns the index of one slot whose process ended.
fn reap(slots: &mut [Slot]) -> Option<usize> {
    for (i, s) in slots.iter_mut().enumerate() {
        if let Some(c) = s.child.as_mut() {
            if let Ok(Some(status)) = c.try_wait() {
                s.child = None;
                s.exited_ok = status.success();
                s.state = if status.success() { "exited" } else { "crashed" };
                if !status.success() {
                    use std::os::unix::process::ExitStatusExt;
                    s.state = match status.signal() {
                        Some(9) => "killed (SIGKILL)",
                        Some(_) => "killed by a signal",
                        None => "exited with an error",
                    };
                }
                return Some(i);
            }
        }
    }
    None
}

/// Orderly stop. At the normal end of a run every service has seen the sim's END state and
/// exits by itself (the recorder after draining); after `grace` a STOP goes to all, SIGTERM 3 s
/// later, SIGKILL 3 s after that.
fn stop_all(slots: &mut [Slot], control: &mut Pub<Control>, log: &mut Logger) {
    stop_all_after(slots, control, log, 0)
}

fn stop_all_after(slots: &mut [Slot], control: &mut Pub<Control>, log: &mut Logger, grace_ns: u64) {
    let mut stop = Control::zeroed();
    stop.kind = control_kind::STOP;
    stop.target_kind = u32::MAX;
    let t_grace = monotonic_ns();
    loop {
        while reap(slots).is_some() {}
        if slots.iter().all(|s| s.child.is_none()) || monotonic_ns() - t_grace >= grace_ns {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    let _ = control.send(&stop);
    let t0 = monotonic_ns();
    let mut termed = false;
    loop {
        while reap(slots).is_some() {}
        let alive: Vec<usize> = (0..slots.len()).filter(|&i| slots[i].child.is_some()).collect();
        if alive.is_empty() {
            break;
        }
        let el = monotonic_ns() - t0;
        if el > 3_000_000_000 && !termed {
            for &i in &alive {
                log.info(&format!("{} did not stop within 3 s; SIGTERM", slots[i].name));
                // SAFETY: kill with a pid we spawned and have not reaped.
                unsafe { libc::kill(slots[i].pid as i32, libc::SIGTERM) };
            }
            termed = true;
        }
        if el > 6_000_000_000 {
            for &i in &alive {
                log.info(&format!("{} did not stop; SIGKILL", slots[i].name));
                if let Some(c) = slots[i].child.as_mut() {
                    let _ = c.kill();
                    let _ = c.wait();
                }
                slots[i].child = None;
            }
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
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
    let mut checked = vec!["sim", "pd", "tracker"];
    if r.pipeline.hit.is_some() {
        checked.push("hit");
    }
    for s in checked {
        let bin = binary(bin_dir, s);
        let mut cmd = Command::new(&bin);
        if s == "tracker" {
            // The tracker checks its spec and ONNX contract against the robot's joints.
            let p = &r.pipeline;
            cmd.arg("--check-spec").arg(&p.tracker.policy).arg("--robot").arg(&p.sim.robot);
            if let Some(m) = &p.tracker.model {
                cmd.arg("--model").arg(m);
            }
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
