//! The orchestrator: runs each case in child processes of this binary (subscriber, publisher, PD
//! rows, load generator), collects their JSON lines and cleans up after them.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use anyhow::{anyhow, bail, Context, Result};
use serde_json::{json, Value};

use crate::ipc::{IpcResult, Payload, Transport};
use crate::pd_loop::Row;

/// How many samples and how fast.
#[derive(Debug, Clone)]
pub struct IpcPlan {
    /// Recorded joint_targets messages per transport.
    pub jt_samples: u64,
    /// Recorded frame_pair messages per transport.
    pub fp_samples: u64,
    /// Discarded first.
    pub warmup: u64,
    /// joint_targets publisher rate, Hz.
    pub jt_rate_hz: f64,
    /// frame_pair publisher rate, Hz.
    pub fp_rate_hz: f64,
    /// Pin subscriber and publisher to different cores.
    pub pin: bool,
}

/// CPUs to pin (subscriber, publisher) on when there are at least two.
pub fn cpus(pin: bool) -> (Option<usize>, Option<usize>) {
    let n = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    if pin && n >= 2 {
        (Some(1), Some(0))
    } else {
        (None, None)
    }
}

fn unique_run_id(tag: &str) -> String {
    static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    format!("bench-{}-{}-{}-{tag}", std::process::id(), rt_common::time::monotonic_ns() % 1_000_000_000, n)
}

/// Kills a child we started (by its handle) and reaps it.
fn kill(c: &mut Child) {
    let _ = c.kill();
    let _ = c.wait();
}

fn wait_timeout(c: &mut Child, timeout: Duration) -> Result<std::process::ExitStatus> {
    let t0 = std::time::Instant::now();
    loop {
        if let Some(s) = c.try_wait()? {
            return Ok(s);
        }
        if t0.elapsed() > timeout {
            kill(c);
            bail!("child {} did not exit within {:?}", c.id(), timeout);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Reads a child's stdout lines on a thread.
fn lines(c: &mut Child) -> mpsc::Receiver<String> {
    let out = c.stdout.take().expect("piped stdout");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for l in BufReader::new(out).lines().map_while(Result::ok) {
            if tx.send(l).is_err() {
                break;
            }
        }
    });
    rx
}

fn opt(v: Option<usize>) -> String {
    v.map(|c| c.to_string()).unwrap_or_else(|| "-".into())
}

/// One IPC case in two processes (or one, for crossbeam).
pub fn ipc_case(exe: &Path, t: Transport, p: Payload, samples: u64, warmup: u64, rate_hz: f64, pin: bool) -> Result<IpcResult> {
    let run_id = unique_run_id(t.name());
    let (sub_cpu, pub_cpu) = cpus(pin);
    let common = |role: &str, cpu: Option<usize>, peer: Option<usize>| {
        let mut c = Command::new(exe);
        c.args([role, "--transport", t.name(), "--payload", p.name(), "--run-id", &run_id])
            .args(["--samples", &samples.to_string(), "--warmup", &warmup.to_string(), "--rate-hz", &rate_hz.to_string()])
            .args(["--cpu", &opt(cpu), "--peer-cpu", &opt(peer)]);
        c
    };
    let mut sub =
        common("ipc-sub", sub_cpu, pub_cpu).stdout(Stdio::piped()).stderr(Stdio::inherit()).spawn().context("spawn subscriber")?;
    let rx = lines(&mut sub);
    let budget = Duration::from_secs_f64((samples + warmup) as f64 / rate_hz + 30.0);
    let outcome = (|| -> Result<(IpcResult, Option<Child>)> {
        let ready = rx.recv_timeout(Duration::from_secs(15)).map_err(|_| anyhow!("subscriber never got ready"))?;
        let port = ready.strip_prefix("READY ").ok_or_else(|| anyhow!("subscriber said '{ready}'"))?.trim().to_string();
        let publisher = if t == Transport::Crossbeam {
            None
        } else {
            Some(
                common("ipc-pub", pub_cpu, sub_cpu)
                    .args(["--port", &port])
                    .stdout(Stdio::null())
                    .stderr(Stdio::inherit())
                    .spawn()
                    .context("spawn publisher")?,
            )
        };
        let line = loop {
            match rx.recv_timeout(budget) {
                Ok(l) if l.starts_with('{') => break l,
                Ok(_) => continue,
                Err(_) => {
                    let mut p = publisher;
                    if let Some(p) = p.as_mut() {
                        kill(p);
                    }
                    bail!("no result from the subscriber within {budget:?}");
                }
            }
        };
        Ok((serde_json::from_str(&line).context("subscriber JSON")?, publisher))
    })();
    let result = match outcome {
        Ok((r, publisher)) => {
            wait_timeout(&mut sub, Duration::from_secs(15))?;
            if let Some(mut pb) = publisher {
                let st = wait_timeout(&mut pb, Duration::from_secs(15))?;
                if !st.success() {
                    eprintln!("rt-bench: {} {} publisher exited with {st}", t.name(), p.name());
                }
            }
            Ok(r)
        }
        Err(e) => {
            kill(&mut sub);
            Err(e)
        }
    };
    rt_common::ipc::remove_namespace_if_unused(&run_id);
    result
}

/// The `ipc` section: every transport × both payloads. Returns the rows and their quantiles.
pub fn ipc_section(exe: &Path, plan: &IpcPlan) -> (Vec<Value>, Value) {
    let mut rows = Vec::new();
    let mut quant = serde_json::Map::new();
    for p in Payload::ALL {
        let (samples, rate) = match p {
            Payload::JointTargets => (plan.jt_samples, plan.jt_rate_hz),
            Payload::FramePair => (plan.fp_samples, plan.fp_rate_hz),
        };
        for t in Transport::ALL {
            eprintln!("rt-bench: ipc {} {} ({samples} samples at {rate} Hz)…", t.name(), p.name());
            match ipc_case(exe, t, p, samples, plan.warmup, rate, plan.pin) {
                Ok(r) => {
                    let s = r.summary;
                    rows.push(json!({"transport": r.transport, "payload": r.payload, "bytes": r.bytes, "samples": s.samples,
                        "p50_ns": s.p50_ns, "p90_ns": s.p90_ns, "p99_ns": s.p99_ns, "p999_ns": s.p999_ns, "max_ns": s.max_ns}));
                    quant.insert(
                        format!("{}/{}", t.name(), p.name()),
                        json!({"rate_hz": r.rate_hz, "warmup": r.warmup, "cpus": r.cpus, "quantiles": r.quantiles}),
                    );
                }
                Err(e) => {
                    eprintln!("rt-bench: ipc {} {} failed: {e:#}", t.name(), p.name());
                    // Not measured: null figures, and why.
                    rows.push(json!({"transport": t.name(), "payload": p.name(), "bytes": p.bytes(), "samples": null,
                        "p50_ns": null, "p90_ns": null, "p99_ns": null, "p999_ns": null, "max_ns": null, "error": format!("{e:#}")}));
                }
            }
        }
    }
    (rows, Value::Object(quant))
}

/// The `pd_loop` section: 8 rows, each in its own child process; a pinned busy-loop load process
/// on the other core for `load = cpu`.
pub fn pd_section(exe: &Path, seconds: f64, warmup_s: f64) -> (Vec<Value>, Value) {
    let (pd_cpu, load_cpu) = cpus(true);
    let mut rows = Vec::new();
    let mut quant = serde_json::Map::new();
    for absolute in [true, false] {
        for fifo in [true, false] {
            for load in [false, true] {
                let (tm, sc, ld) = (
                    if absolute { "absolute" } else { "relative" },
                    if fifo { "fifo" } else { "other" },
                    if load { "cpu" } else { "none" },
                );
                eprintln!("rt-bench: pd_loop {tm} {sc} load={ld} ({seconds} s)…");
                // As the PD service runs (pd.cpu_dma_latency_zero defaults to true).
                let row = pd_row(exe, absolute, fifo, load, seconds, warmup_s, pd_cpu, load_cpu, true);
                match row {
                    Ok(r) => {
                        rows.push(pd_row_json(&r));
                        let drift = if r.skipped { Value::Null } else { json!(r.drift_ns) };
                        quant.insert(format!("{tm}/{sc}/{ld}"), json!({"drift_ns": drift, "note": r.note, "quantiles": r.quantiles}));
                    }
                    Err(e) => {
                        eprintln!("rt-bench: pd_loop row failed: {e:#}");
                        // Not measured: null figures, and why.
                        rows.push(json!({"timing": tm, "sched": sc, "load": ld, "skipped": true, "samples": null,
                            "p50_ns": null, "p99_ns": null, "max_ns": null, "missed": null, "error": format!("{e:#}")}));
                    }
                }
            }
        }
    }
    // Comparison beside the 8 rows (details.json / latest.md only): the absolute, SCHED_FIFO,
    // no-load row again WITHOUT the /dev/cpu_dma_latency request the PD service makes, which lets
    // this VM's haltpoll cpuidle halt the vCPU between ticks.
    eprintln!("rt-bench: pd_loop absolute fifo load=none without /dev/cpu_dma_latency = 0 ({seconds} s, comparison)…");
    let extra = match pd_row(exe, true, true, false, seconds, warmup_s, pd_cpu, load_cpu, false) {
        Ok(r) => {
            let mut v = pd_row_json(&r);
            v["note"] = json!(r.note);
            v["quantiles"] = json!(r.quantiles);
            v
        }
        Err(e) => {
            json!({"skipped": true, "samples": null, "p50_ns": null, "p99_ns": null, "max_ns": null, "missed": null, "error": format!("{e:#}")})
        }
    };
    quant.insert("dma_latency_zero".into(), extra);
    (rows, Value::Object(quant))
}

/// One `pd_loop` row of latest.json: a row that could not run (SCHED_FIFO not permitted) keeps
/// `"skipped": true` with null figures: nothing was measured.
pub fn pd_row_json(r: &Row) -> Value {
    let m = |v: u64| if r.skipped { Value::Null } else { json!(v) };
    json!({"timing": r.timing, "sched": r.sched, "load": r.load, "skipped": r.skipped, "samples": m(r.samples),
        "p50_ns": m(r.p50_ns), "p99_ns": m(r.p99_ns), "max_ns": m(r.max_ns), "missed": m(r.missed)})
}

#[allow(
    clippy::too_many_arguments,
    reason = "each argument is one axis of the row (timing, scheduling, load, length, CPUs, PM QoS): a struct would only rename them"
)]
fn pd_row(
    exe: &Path,
    absolute: bool,
    fifo: bool,
    load: bool,
    seconds: f64,
    warmup_s: f64,
    cpu: Option<usize>,
    load_cpu: Option<usize>,
    dma0: bool,
) -> Result<Row> {
    let mut loader = if load {
        Some(Command::new(exe).args(["load", "--cpu", &opt(load_cpu)]).stdout(Stdio::null()).spawn().context("spawn load generator")?)
    } else {
        None
    };
    if loader.is_some() {
        std::thread::sleep(Duration::from_millis(100));
    }
    let out = Command::new(exe)
        .args(["pd-row", "--timing", if absolute { "absolute" } else { "relative" }, "--sched", if fifo { "fifo" } else { "other" }])
        .args([
            "--load",
            if load { "cpu" } else { "none" },
            "--seconds",
            &seconds.to_string(),
            "--warmup-s",
            &warmup_s.to_string(),
            "--cpu",
            &opt(cpu),
        ])
        .args(if dma0 { &["--dma-latency-zero"][..] } else { &[][..] })
        .stderr(Stdio::inherit())
        .output();
    if let Some(l) = loader.as_mut() {
        kill(l);
    }
    let out = out.context("run pd-row")?;
    if !out.status.success() {
        bail!("pd-row exited with {}", out.status);
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().rev().find(|l| l.starts_with('{')).ok_or_else(|| anyhow!("pd-row printed no JSON"))?;
    Ok(serde_json::from_str(line)?)
}

/// The `--set` that selects the schedule before the shared one (the `pipeline_baseline` row).
pub const BASELINE_SET: &str = "schedule.mode=\"independent\"";

/// Runs `scripts/start ARGS…` with stdin closed and stderr to `log`: the summary (stdout's last line), the exit
/// status, and the steal share of the run's interval; Err says why there is no summary.
fn start_for_summary(root: &Path, args: &[&str], log: &Path) -> Result<(Value, bool, Option<f64>), String> {
    let err = std::fs::File::create(log).map(Stdio::from).unwrap_or_else(|_| Stdio::null());
    let steal = crate::steal::Interval::start();
    let out = Command::new(root.join("scripts/start")).args(args).current_dir(root).stdin(Stdio::null()).stderr(err).output();
    let steal_pct = steal.pct();
    let out = out.map_err(|e| format!("cannot run scripts/start: {e}"))?;
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .ok_or_else(|| format!("scripts/start printed no summary (exit {}; see {})", out.status, log.display()))?;
    let summary: Value = serde_json::from_str(line).map_err(|e| format!("summary is not JSON ({e})"))?;
    Ok((summary, out.status.success(), steal_pct))
}

/// The `pipeline` section: `scripts/start walk-g1 --realtime --duration D` on the shared schedule (`pipeline`)
/// and, right after, with [`BASELINE_SET`] (`pipeline_baseline`): each the summary's `pipeline_latency`
/// figures, the PD's deadline misses, the mean of each hop, and the steal share of its own run.
pub fn pipeline_section(root: &Path, duration_s: u32, log_dir: &Path) -> (Value, Value) {
    let d = duration_s.to_string();
    let one = |extra: &[&str], log: &Path| -> Value {
        let mut args = vec!["walk-g1", "--realtime", "--duration", &d];
        args.extend_from_slice(extra);
        eprintln!("rt-bench: pipeline: scripts/start {} (log: {})…", args.join(" "), log.display());
        match start_for_summary(root, &args, log) {
            Ok((summary, ok, steal_pct)) => {
                let mut v = pipeline_from_summary(&summary, ok);
                v["steal_pct"] = json!(steal_pct);
                v
            }
            Err(why) => not_measured(&format!("not available: {why}")),
        }
    };
    let shared = one(&[], &log_dir.join("pipeline.log"));
    let baseline = one(&["--set", BASELINE_SET], &log_dir.join("pipeline_baseline.log"));
    (shared, baseline)
}

/// Lockstep runs per (pipeline, record) row: one run's ratio on this shared VM moves by ±5 % with the machine
/// alone (MuJoCo's own `physics_s` of the same 3,000 steps varied 0.21–0.37 s between runs), so a row is the
/// median run of five, with every run's ratio beside it.
pub const LOCKSTEP_RUNS: usize = 5;

/// The `lockstep` section: walk-rlgym and walk-g1 in lockstep, each without and with `--record`, each
/// [`LOCKSTEP_RUNS`] times: the median run's (by ratio) summary `wall_time_s`, `physics_s`, `inference_s`,
/// `handoff_s` and `lockstep_ratio` (wall / (physics + inference)) with its steal share, plus `runs`, every run's
/// `ratios` and `ratio_max`.
pub fn lockstep_section(root: &Path, log_dir: &Path) -> Vec<Value> {
    let mut rows = Vec::new();
    for pipeline in ["walk-rlgym", "walk-g1"] {
        for record in [false, true] {
            let mut runs: Vec<Value> = Vec::new();
            let mut notes: Vec<String> = Vec::new();
            for i in 0..LOCKSTEP_RUNS {
                match lockstep_run(root, log_dir, pipeline, record, i) {
                    Ok(r) => runs.push(r),
                    Err(why) => notes.push(why),
                }
            }
            rows.push(lockstep_row(pipeline, record, runs, &notes));
        }
    }
    rows
}

/// One lockstep run's row (Err: why it has none).
fn lockstep_run(root: &Path, log_dir: &Path, pipeline: &str, record: bool, i: usize) -> Result<Value, String> {
    let mcap = log_dir.join(format!("lockstep-{pipeline}.mcap"));
    let mcap_s = mcap.display().to_string();
    let mut args = vec![pipeline, "--lockstep"];
    if record {
        args.extend_from_slice(&["--record", &mcap_s]);
    }
    let log = log_dir.join(format!("lockstep-{pipeline}{}-{i}.log", if record { "-record" } else { "" }));
    eprintln!("rt-bench: lockstep: scripts/start {} (log: {})…", args.join(" "), log.display());
    let r = start_for_summary(root, &args, &log);
    let _ = std::fs::remove_file(&mcap);
    let (s, ok, steal_pct) = r?;
    if s["lockstep_ratio"].as_f64().is_none() {
        return Err(format!("{}: the summary has no lockstep_ratio", log.display()));
    }
    Ok(json!({
        "pipeline": pipeline, "record": record, "steps": s["sim"]["steps"], "wall_time_s": s["wall_time_s"],
        "physics_s": s["physics_s"], "inference_s": s["inference_s"], "handoff_s": s["handoff_s"],
        "ratio": s["lockstep_ratio"], "steal_pct": steal_pct, "ok": ok,
    }))
}

/// The median run (by ratio) with every run's ratio; every figure null when no run gave one.
fn lockstep_row(pipeline: &str, record: bool, mut runs: Vec<Value>, notes: &[String]) -> Value {
    let ratio = |r: &Value| r["ratio"].as_f64().unwrap_or(f64::INFINITY);
    runs.sort_by(|a, b| ratio(a).total_cmp(&ratio(b)));
    let ratios: Vec<f64> = runs.iter().map(ratio).collect();
    let mut row = match runs.get(runs.len().saturating_sub(1) / 2) {
        Some(m) => m.clone(),
        None => json!({"pipeline": pipeline, "record": record, "steps": null, "wall_time_s": null, "physics_s": null,
            "inference_s": null, "handoff_s": null, "ratio": null, "steal_pct": null}),
    };
    row["runs"] = json!(runs.len());
    row["ratios"] = json!(ratios);
    row["ratio_max"] = json!(ratios.last());
    if !notes.is_empty() {
        row["note"] = json!(notes.join("; "));
    }
    row
}

/// What the `bridge` section measures (latest.md and the details file).
pub const BRIDGE_WHAT: &str = "rt/lowstate taken by the bridge → the LowCmd_ computed from it (bridge → iceoryx2 → PD ticking on the state, motor_pd fields → bridge) written to rt/lowcmd; stand-g1-dds against `rt-bench dds-peer` (a standing G1's LowState_ at 500 Hz on domain 7, lo; no physics), realtime";

/// The `bridge` section: a stand-in robot (`rt-bench dds-peer`, domain 7 on lo) and `scripts/start
/// stand-g1-dds --duration D` against it; the summary's `bridge.lowstate_to_lowcmd` and the steal time.
pub fn bridge_section(root: &Path, exe: &Path, duration_s: u32, log: &Path) -> Value {
    let na = |why: String| not_measured(&format!("not available: {why}"));
    let domain = "7";
    // The peer outlives the run: bridge wait, ramp and stand come before the policy's duration.
    let peer_s = (duration_s + 25).to_string();
    let peer = Command::new(exe)
        .args(["dds-peer", "--domain", domain, "--interface", "lo", "--rate-hz", "500", "--duration-s", &peer_s])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn();
    let mut peer = match peer {
        Ok(p) => p,
        Err(e) => return na(format!("cannot start rt-bench dds-peer: {e}")),
    };
    eprintln!(
        "rt-bench: bridge: scripts/start stand-g1-dds --duration {duration_s} --set dds.domain_id={domain} (log: {})…",
        log.display()
    );
    let err = std::fs::File::create(log).map(Stdio::from).unwrap_or_else(|_| Stdio::null());
    let steal = crate::steal::Interval::start();
    let out = Command::new(root.join("scripts/start"))
        .args([
            "stand-g1-dds",
            "--duration",
            &duration_s.to_string(),
            "--set",
            &format!("dds.domain_id={domain}"),
            "--set",
            "bridge.stand_s=2.0",
        ])
        .current_dir(root)
        .stdin(Stdio::null())
        .stderr(err)
        .output();
    let steal_pct = steal.pct();
    kill(&mut peer);
    let peer_json = peer.wait_with_output().ok().and_then(|o| {
        String::from_utf8_lossy(&o.stdout).lines().rev().find(|l| l.starts_with('{')).and_then(|l| serde_json::from_str::<Value>(l).ok())
    });
    let out = match out {
        Ok(o) => o,
        Err(e) => return na(format!("cannot run scripts/start: {e}")),
    };
    let text = String::from_utf8_lossy(&out.stdout);
    let summary: Value = match text.lines().rev().find(|l| !l.trim().is_empty()).map(serde_json::from_str) {
        Some(Ok(v)) => v,
        _ => return na(format!("scripts/start printed no summary (exit {}; see {})", out.status, log.display())),
    };
    let l = &summary["bridge"]["lowstate_to_lowcmd"];
    if l["samples"].as_u64().unwrap_or(0) == 0 {
        return na(format!("the bridge measured no lowstate → lowcmd sample (see {})", log.display()));
    }
    json!({"samples": l["samples"], "p50_ns": l["p50_ns"], "p99_ns": l["p99_ns"], "max_ns": l["max_ns"], "steal_pct": steal_pct,
           "pd_deadline_misses": summary["pd_deadline_misses"], "lowcmd_rate_hz": summary["bridge"]["lowcmd"]["rate_hz"],
           "peer": peer_json})
}

/// The `pipeline` section when nothing was measured: null figures and why.
pub fn not_measured(note: &str) -> Value {
    json!({"samples": null, "p50_ns": null, "p99_ns": null, "max_ns": null, "state_age_at_pd_p50_ns": null,
        "state_age_at_pd_p99_ns": null, "target_to_pd_p50_ns": null, "target_to_pd_p99_ns": null, "first_step_share": null,
        "note": note})
}

/// Reads `pipeline_latency` out of a supervisor summary (a figure it lacks is null), with the PD's deadline
/// misses and the mean of each hop (tracker compute, wait for the PD tick, PD → applied).
pub fn pipeline_from_summary(summary: &Value, ok: bool) -> Value {
    let pl = summary.get("pipeline_latency");
    match pl {
        Some(Value::Object(m)) if m.get("samples").and_then(Value::as_u64).unwrap_or(0) > 0 => {
            let g = |k: &str| m.get(k).and_then(|v| v.as_u64().or_else(|| v.as_f64().map(|f| f.round() as u64)));
            let mut v = json!({"samples": g("samples"), "p50_ns": g("p50_ns"), "p99_ns": g("p99_ns"), "max_ns": g("max_ns"),
                "state_age_at_pd_p50_ns": g("state_age_at_pd_p50_ns"), "state_age_at_pd_p99_ns": g("state_age_at_pd_p99_ns"),
                "target_to_pd_p50_ns": g("target_to_pd_p50_ns"), "target_to_pd_p99_ns": g("target_to_pd_p99_ns"),
                "first_step_share": m.get("first_step_share").cloned().unwrap_or(Value::Null),
                "pd_deadline_misses": summary.get("pd_deadline_misses").cloned().unwrap_or(Value::Null),
                "pd_ticks": summary.get("pd_ticks").cloned().unwrap_or(Value::Null),
                "hops_mean_ns": {"tracker": m.get("mean_tracker_ns"), "wait_pd_tick": m.get("mean_pd_ns"), "pd_to_applied": m.get("mean_sim_ns")}});
            if !ok {
                v["note"] = json!("scripts/start exited non-zero");
            }
            v
        }
        Some(Value::Object(_)) => {
            let mut v = not_measured("not available: the summary's pipeline_latency has no samples");
            v["samples"] = json!(0);
            v
        }
        _ => not_measured("not available: the supervisor summary has no \"pipeline_latency\" key"),
    }
}

/// The `camera` section: `scripts/start walk-g1-cameras --realtime` (walk-g1 plus 2 head cameras)
/// at each size, rows from the summary's `cameras` (rate per camera, render ms per camera frame).
/// Returns the rows and per-size details (dropped frames, PD deadline misses, the command).
pub fn camera_section(root: &Path, duration_s: u32, log_dir: &Path) -> (Vec<Value>, Value) {
    let mut rows = Vec::new();
    let mut det = Vec::new();
    for (w, h) in [(320u32, 240u32), (640, 480)] {
        let args = vec![
            "walk-g1-cameras".to_string(),
            "--realtime".into(),
            "--duration".into(),
            duration_s.to_string(),
            "--set".into(),
            format!("cameras.width_px={w}"),
            "--set".into(),
            format!("cameras.height_px={h}"),
        ];
        let command = format!("scripts/start {}", args.join(" "));
        let log = log_dir.join(format!("camera_{w}x{h}.log"));
        eprintln!("rt-bench: camera: {command} (log: {})…", log.display());
        let err = std::fs::File::create(&log).map(Stdio::from).unwrap_or_else(|_| Stdio::null());
        let steal = crate::steal::Interval::start();
        let out = Command::new(root.join("scripts/start")).args(&args).current_dir(root).stdin(Stdio::null()).stderr(err).output();
        let steal_pct = steal.pct();
        let summary: Option<Value> = out.as_ref().ok().and_then(|o| {
            String::from_utf8_lossy(&o.stdout).lines().rev().find(|l| !l.trim().is_empty()).and_then(|l| serde_json::from_str(l).ok())
        });
        let (row, mut d) = camera_row(w, h, summary.as_ref(), &command);
        d["steal_pct"] = json!(steal_pct);
        eprintln!(
            "rt-bench: camera {w}×{h}: {} Hz per camera (target {}), render p50 {} ms / p99 {} ms, {} slots dropped, PD misses {}, sim step misses {}; steal {} %",
            row["rate_hz"], d["rate_hz_target"], row["render_ms_p50"], row["render_ms_p99"], d["frames_dropped"], d["pd_deadline_misses"],
            d["sim_step_deadline_misses"], steal_pct.map_or("?".into(), |p| format!("{p:.1}"))
        );
        rows.push(row);
        det.push(d);
    }
    (rows, Value::Array(det))
}

/// One `camera` row from a summary (null figures and a note when the run gave no camera figures).
pub fn camera_row(w: u32, h: u32, summary: Option<&Value>, command: &str) -> (Value, Value) {
    let c = summary.and_then(|s| s.get("cameras")).filter(|c| c.is_object());
    let f = |k: &str| c.and_then(|c| c.get(k)).and_then(Value::as_f64);
    let mut row = json!({"width": w, "height": h, "cameras": 2, "rate_hz": f("rate_hz"), "render_ms_p50": f("render_ms_p50"), "render_ms_p99": f("render_ms_p99")});
    if c.is_none() {
        row["note"] = json!(format!("not available: no camera figures in the summary (see the log of `{command}`)"));
    }
    let s = summary.cloned().unwrap_or(Value::Null);
    let d = json!({"width": w, "height": h, "command": command, "rate_hz_target": f("rate_hz_target"), "frames": c.and_then(|c| c.get("frames")).cloned(),
        "frames_dropped": f("frames_dropped"), "frames_late": f("frames_late"), "render_ms_max": f("render_ms_max"), "pair_ms_p50": f("pair_ms_p50"),
        "pair_ms_p99": f("pair_ms_p99"), "render_triangles": f("render_triangles"), "pd_deadline_misses": s.get("pd_deadline_misses").cloned(),
        "sim_step_deadline_misses": s.get("sim").and_then(|x| x.get("step_deadline_misses")).cloned(), "fell": s.get("fell").cloned()});
    (row, d)
}

/// This binary's path.
pub fn self_exe() -> PathBuf {
    std::env::current_exe().expect("current exe")
}

#[cfg(test)]
mod lockstep_tests {
    use super::*;

    #[test]
    fn a_lockstep_row_is_the_median_run_with_every_ratio() {
        let run = |r: f64| json!({"pipeline": "walk-g1", "record": false, "ratio": r, "wall_time_s": r});
        let row = lockstep_row("walk-g1", false, vec![run(1.3), run(1.1), run(1.2), run(1.5), run(1.0)], &[]);
        assert_eq!(row["ratio"], json!(1.2));
        assert_eq!(row["wall_time_s"], json!(1.2), "every figure of the row from the median run");
        assert_eq!(row["ratios"], json!([1.0, 1.1, 1.2, 1.3, 1.5]));
        assert_eq!((row["runs"].clone(), row["ratio_max"].clone()), (json!(5), json!(1.5)));
        let none = lockstep_row("walk-g1", true, vec![], &["no summary".into()]);
        assert!(none["ratio"].is_null() && none["ratio_max"].is_null(), "{none}");
        assert_eq!(none["note"], json!("no summary"));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_row_from_summary_or_noted() {
        let s = json!({"cameras": {"rate_hz": 24.9, "render_ms_p50": 8.5, "render_ms_p99": 17.0, "frames": [250, 250]}, "pd_deadline_misses": 0});
        let (r, d) = camera_row(320, 240, Some(&s), "x");
        assert_eq!(r["width"], 320);
        assert_eq!(r["cameras"], 2);
        assert_eq!(r["rate_hz"], 24.9);
        assert_eq!(r["render_ms_p99"], 17.0);
        assert!(r.get("note").is_none());
        assert_eq!(d["pd_deadline_misses"], 0);
        let (r, d) = camera_row(640, 480, None, "x");
        // Not measured: null, never 0.
        for k in ["rate_hz", "render_ms_p50", "render_ms_p99"] {
            assert!(r[k].is_null(), "{k}: {r}");
        }
        assert!(d["frames_dropped"].is_null() && d["pd_deadline_misses"].is_null(), "{d}");
        assert!(r["note"].as_str().unwrap().contains("not available"));
    }

    #[test]
    fn rows_that_could_not_run_report_null() {
        let r = Row {
            timing: "absolute".into(),
            sched: "fifo".into(),
            load: "none".into(),
            skipped: true,
            samples: 0,
            p50_ns: 0,
            p99_ns: 0,
            max_ns: 0,
            missed: 0,
            drift_ns: 0,
            quantiles: Vec::new(),
            note: "SCHED_FIFO not permitted".into(),
        };
        let v = pd_row_json(&r);
        assert_eq!(v["skipped"], true);
        for k in ["samples", "p50_ns", "p99_ns", "max_ns", "missed"] {
            assert!(v[k].is_null(), "{k}: {v}");
        }
        let v = pd_row_json(&Row { skipped: false, samples: 99, p50_ns: 3, p99_ns: 9, max_ns: 12, ..r });
        assert_eq!((v["samples"].as_u64(), v["p50_ns"].as_u64(), v["missed"].as_u64()), (Some(99), Some(3), Some(0)));
    }

    #[test]
    fn pipeline_key_read_or_noted() {
        let s = json!({"pipeline_latency": {"samples": 12, "p50_ns": 5_000_000, "p99_ns": 9_000_000.0, "max_ns": 11_000_000,
            "state_age_at_pd_p99_ns": 300_000, "first_step_share": 1.0, "mean_tracker_ns": 200_000.0}, "pd_deadline_misses": 0});
        let v = pipeline_from_summary(&s, true);
        assert_eq!((v["state_age_at_pd_p99_ns"].as_u64(), v["first_step_share"].as_f64()), (Some(300_000), Some(1.0)));
        assert!(v["target_to_pd_p99_ns"].is_null(), "a figure the summary lacks is null: {v}");
        assert_eq!((v["pd_deadline_misses"].as_u64(), v["hops_mean_ns"]["tracker"].as_f64()), (Some(0), Some(200_000.0)));
        assert_eq!(v["samples"], 12);
        assert_eq!(v["p99_ns"], 9_000_000);
        assert!(v.get("note").is_none());
        let v = pipeline_from_summary(&json!({"pipeline": "walk-g1"}), true);
        assert!(v["samples"].is_null() && v["p50_ns"].is_null() && v["p99_ns"].is_null() && v["max_ns"].is_null(), "{v}");
        assert!(v["note"].as_str().unwrap().contains("not available"));
        let v = pipeline_from_summary(&json!({"pipeline_latency": null}), true);
        assert!(v["samples"].is_null() && v["p99_ns"].is_null(), "{v}");
        // Ran, measured no sample: a count of 0, percentiles null.
        let v = pipeline_from_summary(&json!({"pipeline_latency": {"samples": 0, "p50_ns": 0}}), true);
        assert_eq!(v["samples"], 0);
        assert!(v["p50_ns"].is_null(), "{v}");
    }
}
