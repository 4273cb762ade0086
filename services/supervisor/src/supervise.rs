//! Starting, watching, restarting and stopping the service processes of one run.

use crate::summary;
use rt_common::config::{Mode, Pipeline};
use rt_common::ipc::{self, Pub, Qos, Sub};
use rt_common::time::monotonic_ns;
use shared_types::{control_kind, names, pd_stage, service_kind, service_state, Control, LogLine, Payload, PdStatus, ServiceStatus};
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
}

fn binary(bin_dir: &Path, service: &str) -> PathBuf {
    bin_dir.join(format!("rt-{service}"))
}

/// Logs to stderr and to `/supervisor/log`.
pub struct Logger {
    log: Option<Pub<LogLine>>,
    file: Option<std::fs::File>,
}

impl Logger {
    /// A human line.
    pub fn info(&mut self, msg: &str) {
        eprintln!("supervisor: {msg}");
        if let Some(f) = self.file.as_mut() {
            use std::io::Write;
            let _ = writeln!(f, "{msg}");
        }
        self.publish(LogLine::LOG, 2, msg);
    }
    /// A machine event (JSON object with an "event" field).
    pub fn event(&mut self, v: serde_json::Value) {
        let s = v.to_string();
        if let Some(f) = self.file.as_mut() {
            use std::io::Write;
            let _ = writeln!(f, "EVENT {s}");
        }
        self.publish(LogLine::EVENT, 2, &s);
    }
    fn publish(&mut self, kind: u32, level: u32, text: &str) {
        if let Some(p) = self.log.as_mut() {
            let mut l = LogLine::zeroed();
            l.kind = kind;
            l.level = level;
            l.set_text(text);
            let _ = p.send(&l);
        }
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
    let mut log = Logger {
        log: Some(Pub::new(&node, &names::supervisor_log(run), Qos::STATUS, 1)?),
        file: std::fs::File::create(spec.run_dir.join("supervisor.log")).ok(),
    };
    let mut control: Pub<Control> = Pub::new(&node, &names::control(run), Qos::STATUS, 1)?;
    let status_sub: Sub<ServiceStatus> = Sub::new(&node, &names::service_status(run), Qos::STATUS, 64)?;
    let pd_status: Sub<PdStatus> = Sub::new(&node, &names::pd_status(run), Qos::STATUS, 64)?;
    if stale_found > 0 {
        log.info(&format!("removed stale iceoryx2 resources of {stale_cleaned}/{stale_found} dead nodes"));
    }

    let p = &spec.pipeline;
    let mut order: Vec<String> = p.supervisor.start_order.clone();
    order.retain(|s| s != "recorder");
    if spec.record.is_some() {
        order.insert(0, "recorder".into());
    }
    let mut slots: Vec<Slot> = order
        .iter()
        .map(|n| Slot { name: n.clone(), child: None, pid: 0, epoch: 0, state: "starting", restarts: 0, ready: false, restart_at_ns: None, exited_ok: false })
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
            anyhow::bail!(
                "{} exited during start-up ({}); see {}",
                s.name,
                s.state,
                spec.run_dir.join(format!("{}.{}.log", s.name, s.epoch)).display()
            );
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
    for s in slots.iter_mut() {
        s.state = "running";
    }
    log.info(&format!("all services ready after {:.3} s; GO", (monotonic_ns() - spec.t0_ns) as f64 * 1e-9));
    let mut go = Control::zeroed();
    go.kind = control_kind::GO;
    go.target_kind = u32::MAX;
    control.send(&go)?;

    // Watch until the sim has finished (or Ctrl-C).
    let mut restarts_total = 0u32;
    let mut last_stage = pd_stage::WAITING;
    let mut interrupted = false;
    let mut failed: Option<String> = None;
    loop {
        drain_status(&status_sub, &mut slots)?;
        while let Some(st) = pd_status.recv()? {
            if st.stage != last_stage {
                last_stage = st.stage;
                log.event(serde_json::json!({"event":"watchdog_stage","stage":pd_stage::name(st.stage),
                    "sim_time_s": st.header.sim_time_ns as f64 * 1e-9, "target_age_ms": st.target_age_ns as f64 * 1e-6}));
            }
        }
        if let Some(i) = reap(&mut slots) {
            let s = &mut slots[i];
            if s.name == "sim" && s.exited_ok {
                break; // the run is over
            }
            if !s.exited_ok {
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
                    let backoff = (p.supervisor.restart_backoff_ms << s.restarts.min(10)).min(p.supervisor.restart_backoff_max_ms);
                    log.info(&format!("{} exited ({}); restarting in {backoff} ms", s.name, s.state));
                    s.state = "restarting";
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
                    restarts_total += 1;
                    spawn(spec, &mut slots[i], &mut next_epoch, &mut log)?;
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
    if interrupted || failed.is_some() {
        stop_all(&mut slots, &mut control, &mut log);
    } else {
        stop_all_after(&mut slots, &mut control, &mut log, 10_000_000_000);
    }
    let _ = restarts_total;
    let restarts: BTreeMap<String, u32> = slots.iter().map(|s| (s.name.clone(), s.restarts)).collect();
    log.event(serde_json::json!({"event":"end","interrupted":interrupted}));
    drop(log);
    let mut summary = summary::build(spec, &restarts)?;
    if let Some(f) = failed {
        summary["error"] = serde_json::Value::String(f);
    }
    if interrupted {
        summary["interrupted"] = serde_json::Value::Bool(true);
    }
    let _ = (Mode::Lockstep, service_kind::SIM);
    Ok(summary)
}

fn spawn(spec: &RunSpec, s: &mut Slot, next_epoch: &mut BTreeMap<String, u32>, log: &mut Logger) -> anyhow::Result<()> {
    let e = next_epoch.entry(s.name.clone()).or_insert(0);
    *e += 1;
    s.epoch = *e;
    let bin = binary(&spec.bin_dir, &s.name);
    if !bin.exists() {
        anyhow::bail!("service binary {} not found: run scripts/setup (it builds the release binaries)", bin.display());
    }
    let logf = std::fs::File::create(spec.run_dir.join(format!("{}.{}.log", s.name, s.epoch)))?;
    let mut cmd = Command::new(&bin);
    cmd.arg("--pipeline")
        .arg(&spec.pipeline_file)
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
    for s in ["sim", "pd", "tracker"] {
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
