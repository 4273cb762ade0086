//! `rt-bench run`: runs the asked sections, merges them into `latest.json` (other sections kept),
//! and writes `latest.md` (tables + acceptance ratios), `details.json` (quantile points, per-row
//! notes) and the PNG plots.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};
use serde_json::{json, Map, Value};

use crate::orchestrate::{self, IpcPlan};
use crate::plot;

/// Every section of `latest.json`, in order.
pub const SECTIONS: [&str; 9] = ["ipc", "pd_loop", "pipeline", "lockstep", "camera", "hit", "monitor", "bridge", "gateway"];
/// Sections that later issues implement.
pub const NOT_YET: [&str; 0] = [];

/// What `run` does.
#[derive(Debug, Clone)]
pub struct RunArgs {
    /// Short run.
    pub quick: bool,
    /// Sections (empty: all).
    pub only: Vec<String>,
    /// Output folder.
    pub out: PathBuf,
    /// Repository root.
    pub root: PathBuf,
    /// Override of IPC samples.
    pub ipc_samples: Option<u64>,
    /// Override of pd_loop seconds per row.
    pub pd_seconds: Option<f64>,
    /// Pin IPC sides.
    pub pin: bool,
}

/// The document before any section ran (nothing measured yet: null, not 0).
pub fn skeleton() -> Value {
    json!({
        "machine": {"cpus": null, "kernel": null, "git": null},
        "ipc": [],
        "pd_loop": [],
        "pipeline": orchestrate::not_measured("not run yet"),
        "pipeline_baseline": orchestrate::not_measured("not run yet"),
        "lockstep": [],
        "camera": [],
        "hit": null,
        "monitor": [],
        "bridge": orchestrate::not_measured("not run yet"),
        "gateway": [],
        "gateway_baseline": [],
        "notes": {}
    })
}

/// `{cpus, kernel, git}` of this machine and checkout.
pub fn machine(root: &Path) -> Value {
    let cpus = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0);
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease").unwrap_or_default().trim().to_string();
    let git = Command::new("git")
        .args(["describe", "--always", "--dirty"])
        .current_dir(root)
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".into());
    json!({"cpus": cpus, "kernel": kernel, "git": git})
}

/// The CPU model from /proc/cpuinfo.
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("model name")).and_then(|l| l.split_once(':')).map(|(_, v)| v.trim().to_string()))
        .unwrap_or_else(|| "unknown".into())
}

/// Replaces the sections in `new` in `old` (the others are kept), keeping the skeleton's keys.
pub fn merge(old: Value, new: &Map<String, Value>) -> Value {
    let mut doc = match old {
        Value::Object(m) => m,
        _ => Map::new(),
    };
    if let Value::Object(sk) = skeleton() {
        for (k, v) in sk {
            doc.entry(k).or_insert(v);
        }
    }
    for (k, v) in new {
        doc.insert(k.clone(), v.clone());
    }
    Value::Object(doc)
}

fn read_json(p: &Path) -> Option<Value> {
    std::fs::read_to_string(p).ok().and_then(|s| serde_json::from_str(&s).ok())
}

/// The whole `scripts/bench` run.
pub fn run(a: &RunArgs) -> Result<()> {
    let asked: Vec<String> = if a.only.is_empty() { SECTIONS.iter().map(|s| s.to_string()).collect() } else { a.only.clone() };
    for s in &asked {
        if !SECTIONS.contains(&s.as_str()) {
            bail!("unknown section '{s}' (one of: {})", SECTIONS.join(" "));
        }
    }
    for s in asked.iter().filter(|s| NOT_YET.contains(&s.as_str())) {
        eprintln!("rt-bench: section '{s}' is not implemented yet (a later issue); latest.json keeps it as it is");
    }
    let todo: Vec<&str> = SECTIONS.iter().copied().filter(|s| asked.iter().any(|x| x == s) && !NOT_YET.contains(s)).collect();
    if todo.is_empty() {
        return Ok(());
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("create {}", a.out.display()))?;
    let json_path = a.out.join("latest.json");
    let details_path = a.out.join("details.json");
    let mut details = read_json(&details_path).unwrap_or_else(|| json!({}));
    let exe = orchestrate::self_exe();
    let t0 = std::time::Instant::now();
    let mut new = Map::new();
    new.insert("machine".into(), machine(&a.root));
    let mode = if a.quick { "quick" } else { "full" };
    let mut timings = Map::new();
    for s in &todo {
        let ts = std::time::Instant::now();
        match *s {
            "ipc" => {
                let plan = IpcPlan {
                    jt_samples: a.ipc_samples.unwrap_or(if a.quick { 3000 } else { 20_000 }),
                    fp_samples: a.ipc_samples.unwrap_or(if a.quick { 1000 } else { 6000 }),
                    warmup: 100,
                    jt_rate_hz: 1000.0,
                    fp_rate_hz: 250.0,
                    pin: a.pin,
                };
                let (rows, q) = orchestrate::ipc_section(&exe, &plan);
                new.insert("ipc".into(), Value::Array(rows));
                details["ipc"] = json!({"mode": mode, "pinned": a.pin, "warmup": plan.warmup, "cases": q});
            }
            "pd_loop" => {
                let secs = a.pd_seconds.unwrap_or(if a.quick { 5.0 } else { 30.0 });
                let (rows, q) = orchestrate::pd_section(&exe, secs, 0.25);
                new.insert("pd_loop".into(), Value::Array(rows));
                details["pd_loop"] = json!({"mode": mode, "seconds_per_row": secs, "rate_hz": crate::pd_loop::RATE_HZ, "rows": q});
            }
            "pipeline" => {
                let d = if a.quick { 10 } else { 30 };
                let (v, b) = orchestrate::pipeline_section(&a.root, d, &a.out);
                new.insert("pipeline".into(), v);
                new.insert("pipeline_baseline".into(), b);
                details["pipeline"] = json!({"mode": mode, "duration_s": d,
                    "command": format!("scripts/start walk-g1 --realtime --duration {d}"),
                    "baseline_command": format!("scripts/start walk-g1 --realtime --duration {d} --set {}", orchestrate::BASELINE_SET)});
            }
            "lockstep" => {
                let rows = orchestrate::lockstep_section(&a.root, &a.out);
                new.insert("lockstep".into(), Value::Array(rows));
                details["lockstep"] = json!({"what": "scripts/start PIPELINE --lockstep [--record FILE]: wall_time_s / (physics_s + inference_s), from the summary"});
            }
            "camera" => {
                let d = if a.quick { 10 } else { 15 };
                let (rows, q) = orchestrate::camera_section(&a.root, d, &a.out);
                new.insert("camera".into(), Value::Array(rows));
                details["camera"] = json!({"mode": mode, "duration_s": d, "runs": q});
            }
            "monitor" => {
                let n = if a.quick { 20 } else { 100 };
                let rows = null_without_samples(rt_vlm::bench::monitor_rows(n), &["p50_ms", "p95_ms"]);
                details["monitor"] = json!({"mode": mode, "samples_per_backend": n, "what": "verdict decision latency: oracle in-process (no frames); openai/gemini = JPEG-encoding 12 frames of 320×240 + the request to a local fixture server over loopback (rt-vlm fixture-server replies)"});
                new.insert("monitor".into(), rows);
            }
            "bridge" => {
                let d = if a.quick { 15 } else { 40 };
                let v = orchestrate::bridge_section(&a.root, &exe, d, &a.out.join("bridge.log"));
                details["bridge"] =
                    json!({"mode": mode, "duration_s": d, "what": orchestrate::BRIDGE_WHAT, "peer": v.get("peer").cloned()});
                new.insert("bridge".into(), v);
            }
            "gateway" => {
                let (rows, base) = crate::gateway::section(&exe, &a.out);
                new.insert("gateway".into(), Value::Array(rows));
                new.insert("gateway_baseline".into(), Value::Array(base));
                details["gateway"] = json!({"what": "one-way latency, probe publish → probe read on the other host: tracker/targets at 500 Hz (JointTargets) and a camera frame pair (2 × 320×240 RGB8) at 25 Hz, raw or JPEG (quality 85) on the link; two network namespaces joined by a veth pair, each with a private /dev/shm and /tmp, rt-gateway (Zenoh 1.x, TCP) on each; gateway_baseline: the same probes over iceoryx2 on one host", "clock": "one kernel's CLOCK_MONOTONIC (exact here; real hosts need PTP or chrony, or report round trips)"});
            }
            "hit" => {
                let v = crate::hit::hit_section(&a.root, a.quick, &a.out);
                details["hit"] = json!({"mode": mode, "q_ref_gap": v["q_ref_gap_ms"].clone(), "inference": v["inference"].clone(), "boundary_jump": v["boundary_jump_rad"].clone()});
                new.insert("hit".into(), v);
            }
            _ => unreachable!(),
        }
        timings.insert(s.to_string(), json!((ts.elapsed().as_secs_f64() * 10.0).round() / 10.0));
    }
    let old = read_json(&json_path).unwrap_or_else(skeleton);
    let mut doc = merge(old, &new);
    for k in ["camera", "hit", "monitor"] {
        if new.contains_key(k) {
            if let Some(n) = doc.get_mut("notes").and_then(Value::as_object_mut) {
                n.remove(k);
            }
        }
    }
    details["cpu_model"] = json!(cpu_model());
    for (k, v) in timings {
        details["wall_s"][k] = v;
    }
    std::fs::write(&json_path, serde_json::to_string_pretty(&doc)? + "\n")?;
    std::fs::write(&details_path, serde_json::to_string_pretty(&details)? + "\n")?;
    let plots = plot::write_plots(&a.out, &doc, &details);
    std::fs::write(a.out.join("latest.md"), markdown(&doc, &details, &plots))?;
    eprintln!("rt-bench: wrote {} ({} s)", a.out.display(), t0.elapsed().as_secs());
    Ok(())
}

/// `rows` with `keys` set to null in every row that has no samples: a percentile of nothing is not 0.
pub fn null_without_samples(mut rows: Value, keys: &[&str]) -> Value {
    for r in rows.as_array_mut().into_iter().flatten() {
        if r["samples"].as_u64() == Some(0) {
            for k in keys {
                r[*k] = Value::Null;
            }
        }
    }
    rows
}

/// A table cell: "–" for a figure that was not measured (null or absent).
fn cell(v: &Value) -> String {
    if v.is_null() {
        "–".into()
    } else {
        v.to_string()
    }
}

fn us(ns: &Value) -> String {
    let Some(v) = ns.as_f64().map(|v| v / 1000.0) else { return "–".into() };
    if v < 10.0 {
        format!("{v:.2}")
    } else if v < 1000.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.0}")
    }
}

fn find<'a>(doc: &'a Value, t: &str, p: &str) -> Option<&'a Value> {
    doc["ipc"].as_array()?.iter().find(|r| r["transport"] == t && r["payload"] == p && r["samples"].as_u64().unwrap_or(0) > 0)
}

/// One acceptance check.
#[derive(Debug, Clone)]
pub struct Check {
    /// What.
    pub what: String,
    /// The figure, as text.
    pub figure: String,
    /// Met (None: not measurable in this document).
    pub pass: Option<bool>,
}

/// The acceptance checks of the bench issue, computed from one document.
pub fn acceptance(doc: &Value) -> Vec<Check> {
    let mut out = Vec::new();
    let f = |t: &str, p: &str, k: &str| find(doc, t, p).and_then(|r| r[k].as_f64());
    match (f("iceoryx2", "frame_pair", "p50_ns"), f("iceoryx2", "joint_targets", "p50_ns")) {
        (Some(fp), Some(jt)) => out.push(Check {
            what: "iceoryx2 frame_pair p50 ≤ 3 × iceoryx2 joint_targets p50".into(),
            figure: format!("{:.2} µs / {:.2} µs = {:.2}×", fp / 1e3, jt / 1e3, fp / jt),
            pass: Some(fp <= 3.0 * jt),
        }),
        _ => {
            out.push(Check { what: "iceoryx2 frame_pair p50 ≤ 3 × joint_targets p50".into(), figure: "not measured".into(), pass: None })
        }
    }
    for s in ["uds", "tcp"] {
        match (f(s, "frame_pair", "p50_ns"), f("iceoryx2", "frame_pair", "p50_ns")) {
            (Some(x), Some(i)) => out.push(Check {
                what: format!("{s} frame_pair p50 ≥ 20 × iceoryx2 frame_pair p50"),
                figure: format!("{:.1} µs / {:.2} µs = {:.0}×", x / 1e3, i / 1e3, x / i),
                pass: Some(x >= 20.0 * i),
            }),
            _ => out.push(Check {
                what: format!("{s} frame_pair p50 ≥ 20 × iceoryx2 frame_pair p50"),
                figure: "not measured".into(),
                pass: None,
            }),
        }
    }
    match (f("iceoryx2", "joint_targets", "p99_ns"), f("uds", "joint_targets", "p99_ns")) {
        (Some(i), Some(u)) => out.push(Check {
            what: "iceoryx2 busy-poll joint_targets p99 < uds joint_targets p99".into(),
            figure: format!("{:.2} µs vs {:.2} µs ({:.1}× lower)", i / 1e3, u / 1e3, u / i),
            pass: Some(i < u),
        }),
        _ => {
            out.push(Check { what: "iceoryx2 joint_targets p99 < uds joint_targets p99".into(), figure: "not measured".into(), pass: None })
        }
    }
    let pd = |timing: &str| {
        doc["pd_loop"].as_array().and_then(|rows| {
            rows.iter().find(|r| {
                r["timing"] == timing
                    && r["sched"] == "fifo"
                    && r["load"] == "none"
                    && r["skipped"] == false
                    && r["samples"].as_u64().unwrap_or(0) > 0
            })
        })
    };
    match pd("absolute") {
        Some(r) => {
            let p99 = r["p99_ns"].as_f64().unwrap_or(0.0);
            let rel = pd("relative")
                .map(|x| format!("; relative sleep beside it: p99 {} µs, p50 {} µs", us(&x["p99_ns"]), us(&x["p50_ns"])))
                .unwrap_or_default();
            out.push(Check {
                what: "PD loop absolute, no load, SCHED_FIFO: period error p99 ≤ 200 µs".into(),
                figure: format!("p99 {} µs, p50 {} µs{rel}", us(&r["p99_ns"]), us(&r["p50_ns"])),
                pass: Some(p99 <= 200_000.0),
            });
        }
        None => out.push(Check {
            what: "PD loop absolute, no load, SCHED_FIFO: period error p99 ≤ 200 µs".into(),
            figure: "not measured (row skipped or not run)".into(),
            pass: None,
        }),
    }
    pipeline_checks(doc, &mut out);
    out
}

/// The realtime schedule's goals (issue "tick latency under 1 ms") and the lockstep ratios.
fn pipeline_checks(doc: &Value, out: &mut Vec<Check>) {
    let p = &doc["pipeline"];
    let b = &doc["pipeline_baseline"];
    let le = |what: &str, v: Option<f64>, goal: f64, unit: f64, u: &str| Check {
        what: what.into(),
        figure: v.map(|x| format!("{:.3} {u}", x / unit)).unwrap_or_else(|| "not measured".into()),
        pass: v.map(|x| x <= goal),
    };
    out.push(le("pipeline: state age at the PD p99 ≤ 1 ms", p["state_age_at_pd_p99_ns"].as_f64(), 1e6, 1e6, "ms"));
    out.push(le("pipeline: target → PD p99 ≤ 1 ms", p["target_to_pd_p99_ns"].as_f64(), 1e6, 1e6, "ms"));
    let fs = p["first_step_share"].as_f64();
    out.push(Check {
        what: "pipeline: first-step share ≥ 0.99".into(),
        figure: fs.map(|x| format!("{x:.4}")).unwrap_or_else(|| "not measured".into()),
        pass: fs.map(|x| x >= 0.99),
    });
    let (m, mb) = (p["pd_deadline_misses"].as_u64(), b["pd_deadline_misses"].as_u64());
    out.push(Check {
        what: "pipeline: PD deadline misses ≤ the baseline's in the same run".into(),
        figure: format!("{} vs {}", m.map_or("–".into(), |x| x.to_string()), mb.map_or("–".into(), |x| x.to_string())),
        pass: m.zip(mb).map(|(a, b)| a <= b),
    });
    for (pl, goal) in [("walk-g1", 1.15), ("walk-rlgym", 1.3)] {
        let r = doc["lockstep"].as_array().and_then(|rows| rows.iter().find(|r| r["pipeline"] == pl && r["record"] == false));
        let ratio = r.and_then(|r| r["ratio"].as_f64());
        out.push(Check {
            what: format!("lockstep {pl}: wall / (physics + inference) ≤ {goal} (median of the row's runs)"),
            figure: ratio.map(|x| format!("{x:.3}")).unwrap_or_else(|| "not measured".into()),
            pass: ratio.map(|x| x <= goal),
        });
    }
}

/// `latest.md`.
pub fn markdown(doc: &Value, details: &Value, plots: &plot::Plots) -> String {
    let m = &doc["machine"];
    let mut s = String::new();
    s.push_str("# Bench results\n\n");
    s.push_str(&format!(
        "Machine: {} CPUs, kernel {}, {}; git {}. Written by `scripts/bench`; the JSON is `latest.json`, quantile points and per-row notes are in `details.json`.\n\n",
        m["cpus"], m["kernel"].as_str().unwrap_or(""), details["cpu_model"].as_str().unwrap_or("unknown CPU"), m["git"].as_str().unwrap_or("")
    ));
    if let Some(w) = details["wall_s"].as_object() {
        let parts: Vec<String> = w.iter().map(|(k, v)| format!("{k} {v} s")).collect();
        s.push_str(&format!("Section wall times (last run of each): {}.\n\n", parts.join(", ")));
    }

    s.push_str("## Acceptance (ratios from the same run)\n\n");
    for c in acceptance(doc) {
        let mark = match c.pass {
            Some(true) => "met",
            Some(false) => "MISSED",
            None => "n/a",
        };
        s.push_str(&format!("- {}: {} — **{mark}**\n", c.what, c.figure));
    }
    let x = &details["pd_loop"]["rows"]["dma_latency_zero"];
    if x["p99_ns"].is_u64() && x["skipped"] == false {
        s.push_str(&format!(
            "- Comparison, not one of the 8 rows: the same absolute / SCHED_FIFO / no-load loop WITHOUT the `/dev/cpu_dma_latency` = 0 request that the PD service (and the 8 rows) make (PM QoS, what cyclictest does by default): p99 {} µs, p50 {} µs, max {} µs. This VM's cpuidle governor is haltpoll: without the request the idle vCPU halts between ticks and its wake-up goes through the hypervisor.\n",
            us(&x["p99_ns"]), us(&x["p50_ns"]), us(&x["max_ns"])
        ));
    }
    s.push('\n');

    md_ipc(&mut s, doc, details);
    md_pd_loop(&mut s, doc, details);
    md_pipeline(&mut s, doc, details);
    md_lockstep(&mut s, doc);
    md_bridge(&mut s, doc, details);
    md_gateway(&mut s, doc);
    md_cameras(&mut s, doc, details);
    md_hit_monitor(&mut s, doc);
    md_plots(&mut s, plots);
    s
}

/// latest.md: the IPC table.
fn md_ipc(s: &mut String, doc: &Value, details: &Value) {
    let ipc = &details["ipc"];
    s.push_str("## IPC one-way latency (µs)\n\n");
    s.push_str(&format!(
        "Mode {}, {} warm-up messages discarded, publisher and subscriber {}. From the publisher's CLOCK_MONOTONIC read just before send (message already written in the loan / send buffer) to the subscriber's clock read when it first touches the payload (sockets: once the whole message is read). iceoryx2 and crossbeam receivers busy-poll; iceoryx2_event blocks on an iceoryx2 Listener; crossbeam is two threads of one process (the floor).\n\n",
        ipc["mode"].as_str().unwrap_or("?"),
        ipc["warmup"],
        if ipc["pinned"] == true { "pinned to different cores" } else { "not pinned" }
    ));
    s.push_str("| transport | payload | bytes | rate Hz | samples | p50 | p90 | p99 | p99.9 | max |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for r in doc["ipc"].as_array().cloned().unwrap_or_default() {
        let key = format!("{}/{}", r["transport"].as_str().unwrap_or(""), r["payload"].as_str().unwrap_or(""));
        let rate = ipc["cases"][&key]["rate_hz"].as_f64().map(|r| format!("{r:.0}")).unwrap_or_else(|| "".into());
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |{}\n",
            r["transport"].as_str().unwrap_or(""),
            r["payload"].as_str().unwrap_or(""),
            r["bytes"],
            rate,
            cell(&r["samples"]),
            us(&r["p50_ns"]),
            us(&r["p90_ns"]),
            us(&r["p99_ns"]),
            us(&r["p999_ns"]),
            us(&r["max_ns"]),
            r.get("error").and_then(Value::as_str).map(|e| format!(" error: {e}")).unwrap_or_default()
        ));
    }
    s.push('\n');
}

/// latest.md: the pd_loop table.
fn md_pd_loop(s: &mut String, doc: &Value, details: &Value) {
    let pd = &details["pd_loop"];
    s.push_str("## PD loop period error at 200 Hz (µs)\n\n");
    s.push_str(&format!(
        "Mode {}, {} s per row (each row in its own process, 0.25 s warm-up not recorded). Each tick runs `PdController::compute` on a fixed RobotState (fresh targets every 4th tick). `absolute` = `rt_common::time::Periodic` (clock_nanosleep TIMER_ABSTIME), as the PD service; `relative` = `sleep(period)` after the work. Pinned to one core, timer slack 1 ns, mlockall; `load = cpu` runs a busy-loop process pinned to the other core. Period error = |actual − nominal period|, recorded with HdrHistogram `record_correct` (a stall of k periods also counts the ticks it swallowed). `missed` = ticks started more than one period late (absolute: against the schedule, as the PD service counts; relative: more than one period after the previous tick + period). `drift` = last tick start − its nominal time.\n\n",
        pd["mode"].as_str().unwrap_or("?"),
        pd["seconds_per_row"]
    ));
    s.push_str("| timing | sched | load | skipped | samples | p50 | p99 | max | missed | drift ms |\n|---|---|---|---|---:|---:|---:|---:|---:|---:|\n");
    for r in doc["pd_loop"].as_array().cloned().unwrap_or_default() {
        let key =
            format!("{}/{}/{}", r["timing"].as_str().unwrap_or(""), r["sched"].as_str().unwrap_or(""), r["load"].as_str().unwrap_or(""));
        let drift = pd["rows"][&key]["drift_ns"].as_f64().map(|d| format!("{:+.2}", d / 1e6)).unwrap_or_default();
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |{}\n",
            r["timing"].as_str().unwrap_or(""),
            r["sched"].as_str().unwrap_or(""),
            r["load"].as_str().unwrap_or(""),
            r["skipped"],
            cell(&r["samples"]),
            us(&r["p50_ns"]),
            us(&r["p99_ns"]),
            us(&r["max_ns"]),
            cell(&r["missed"]),
            drift,
            r.get("error").and_then(Value::as_str).map(|e| format!(" error: {e}")).unwrap_or_default()
        ));
    }
    s.push('\n');
}

/// latest.md: the pipeline latency.
fn md_pipeline(s: &mut String, doc: &Value, details: &Value) {
    s.push_str("## Pipeline latency (realtime walk-g1)\n\n");
    s.push_str(&format!(
        "`{}` (the shared schedule) and, right after, `{}` (the independent clocks before it). End to end: from the stamp of the sim state a tracker output was computed from to the sim applying the first torque computed from that output. State age: a PD command's state, published → the command published. Target → PD: a tracker output published → the first PD command computed from it. First step: share of tracker outputs applied at the first physics step after their state.\n\n",
        details["pipeline"]["command"].as_str().unwrap_or("scripts/start walk-g1 --realtime"),
        details["pipeline"]["baseline_command"].as_str().unwrap_or("(baseline)")
    ));
    s.push_str("| schedule | samples | e2e p50 ms | e2e p99 ms | e2e max ms | state age p50 / p99 µs | target → PD p50 / p99 µs | first step | PD misses / ticks | hops µs: tracker, wait PD tick, PD → applied | steal % |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    let ms = |v: &Value| v.as_f64().map(|x| format!("{:.2}", x / 1e6)).unwrap_or_else(|| "–".into());
    for (name, key) in [("shared", "pipeline"), ("baseline (independent)", "pipeline_baseline")] {
        let p = &doc[key];
        let hop = |k: &str| p["hops_mean_ns"][k].as_f64().map(|x| format!("{:.0}", x / 1e3)).unwrap_or_else(|| "–".into());
        s.push_str(&format!(
            "| {name} | {} | {} | {} | {} | {} / {} | {} / {} | {} | {} / {} | {}, {}, {} | {} |\n",
            cell(&p["samples"]),
            ms(&p["p50_ns"]),
            ms(&p["p99_ns"]),
            ms(&p["max_ns"]),
            us(&p["state_age_at_pd_p50_ns"]),
            us(&p["state_age_at_pd_p99_ns"]),
            us(&p["target_to_pd_p50_ns"]),
            us(&p["target_to_pd_p99_ns"]),
            p["first_step_share"].as_f64().map(|x| format!("{x:.4}")).unwrap_or_else(|| "–".into()),
            cell(&p["pd_deadline_misses"]),
            cell(&p["pd_ticks"]),
            hop("tracker"),
            hop("wait_pd_tick"),
            hop("pd_to_applied"),
            p["steal_pct"].as_f64().map(|x| format!("{x:.2}")).unwrap_or_else(|| "–".into())
        ));
        if let Some(n) = p.get("note").and_then(Value::as_str) {
            s.push_str(&format!("\n{name}: {n}.\n"));
        }
    }
    s.push('\n');
}

/// latest.md: the lockstep rows.
fn md_lockstep(s: &mut String, doc: &Value) {
    let Some(rows) = doc["lockstep"].as_array().filter(|r| !r.is_empty()) else { return };
    s.push_str("## Lockstep: wall time against the physics floor\n\n`scripts/start PIPELINE --lockstep [--record F]`; ratio = wall / (physics + inference). Each row is the median run (by ratio) of its runs; every run's ratio is in the last column.\n\n");
    s.push_str("| pipeline | record | steps | wall s | physics s | inference s | hand-offs s | ratio | steal % | runs' ratios |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---|\n");
    let f3 = |v: &Value| v.as_f64().map(|x| format!("{x:.3}")).unwrap_or_else(|| "–".into());
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r["pipeline"].as_str().unwrap_or(""),
            r["record"],
            cell(&r["steps"]),
            f3(&r["wall_time_s"]),
            f3(&r["physics_s"]),
            f3(&r["inference_s"]),
            f3(&r["handoff_s"]),
            f3(&r["ratio"]),
            r["steal_pct"].as_f64().map(|x| format!("{x:.2}")).unwrap_or_else(|| "–".into()),
            r["ratios"].as_array().map(|v| v.iter().map(f3).collect::<Vec<_>>().join(", ")).unwrap_or_default()
        ));
    }
    s.push('\n');
}

/// latest.md: the gateway rows (cross-host) and their same-host baseline.
fn md_gateway(s: &mut String, doc: &Value) {
    let rows = |k: &str| doc[k].as_array().cloned().unwrap_or_default();
    let (g, b) = (rows("gateway"), rows("gateway_baseline"));
    if g.is_empty() && b.is_empty() {
        return;
    }
    s.push_str("## Gateway: one-way latency across two hosts (µs)\n\nTwo network namespaces joined by a veth pair, a private /dev/shm and /tmp each, `rt-gateway` (Zenoh, TCP) on each; `same host` = the same probes over iceoryx2 without a gateway.\n\n");
    s.push_str("| link | payload | encoding | samples | p50 | p99 | max | steal % |\n|---|---|---|---:|---:|---:|---:|---:|\n");
    let us = |v: &Value| v.as_f64().map(|x| format!("{:.1}", x / 1e3)).unwrap_or_else(|| "–".into());
    for (link, r) in g.iter().map(|r| ("two hosts", r)).chain(b.iter().map(|r| ("same host", r))) {
        s.push_str(&format!(
            "| {link} | {} | {} | {} | {} | {} | {} | {} |\n",
            r["payload"].as_str().unwrap_or(""),
            r["encoding"].as_str().unwrap_or(""),
            cell(&r["samples"]),
            us(&r["p50_ns"]),
            us(&r["p99_ns"]),
            us(&r["max_ns"]),
            r["steal_pct"].as_f64().map(|x| format!("{x:.2}")).unwrap_or_else(|| "–".into())
        ));
        if let Some(n) = r["note"].as_str() {
            s.push_str(&format!("|  | note: {n} | | | | | | |\n"));
        }
    }
    s.push('\n');
}

/// latest.md: the bridge row.
fn md_bridge(s: &mut String, doc: &Value, details: &Value) {
    let b = &doc["bridge"];
    s.push_str("## DDS bridge latency\n\n");
    s.push_str(&format!("{} (goal p99 ≤ 1 ms).\n\n", details["bridge"]["what"].as_str().unwrap_or(crate::orchestrate::BRIDGE_WHAT)));
    s.push_str("| samples | p50 ms | p99 ms | max ms | steal % |\n|---:|---:|---:|---:|---:|\n");
    let ms = |v: &Value| v.as_f64().map(|x| format!("{:.3}", x / 1e6)).unwrap_or_else(|| "–".into());
    let pct = b["steal_pct"].as_f64().map(|x| format!("{x:.1}")).unwrap_or_else(|| "–".into());
    s.push_str(&format!("| {} | {} | {} | {} | {} |\n\n", cell(&b["samples"]), ms(&b["p50_ns"]), ms(&b["p99_ns"]), ms(&b["max_ns"]), pct));
    if let Some(n) = b.get("note").and_then(Value::as_str) {
        s.push_str(&format!("Note: {n}.\n\n"));
    }
}

/// latest.md: the camera table.
fn md_cameras(s: &mut String, doc: &Value, details: &Value) {
    s.push_str("## Cameras\n\n`scripts/start walk-g1-cameras --realtime --duration D --set cameras.width_px=W --set cameras.height_px=H`: walk-g1 in realtime plus two head cameras rendered offscreen (EGL; Mesa llvmpipe on this CPU) by the sim's render thread. rate_hz is per camera (both rendering); render ms is one camera frame (scene update, draw, read-back into the shared-memory loan, send).\n\n");
    s.push_str("| size | cameras | rate Hz (per camera) | target Hz | render p50 ms | render p99 ms | dropped slots | PD deadline misses | sim step misses | steal % |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    let runs = details["camera"]["runs"].as_array().cloned().unwrap_or_default();
    for r in doc["camera"].as_array().cloned().unwrap_or_default() {
        let d = runs.iter().find(|d| d["width"] == r["width"] && d["height"] == r["height"]).cloned().unwrap_or(Value::Null);
        let f1 = |v: &Value| v.as_f64().map(|x| format!("{x:.1}")).unwrap_or_else(|| "–".into());
        s.push_str(&format!(
            "| {}×{} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r["width"],
            r["height"],
            r["cameras"],
            f1(&r["rate_hz"]),
            f1(&d["rate_hz_target"]),
            f1(&r["render_ms_p50"]),
            f1(&r["render_ms_p99"]),
            d["frames_dropped"].as_f64().map(|x| format!("{x:.0}")).unwrap_or_else(|| "–".into()),
            cell(&d["pd_deadline_misses"]),
            cell(&d["sim_step_deadline_misses"]),
            f1(&d["steal_pct"])
        ));
    }
    s.push('\n');
}

/// latest.md: the HIT and monitor sections.
fn md_hit_monitor(s: &mut String, doc: &Value) {
    let h = &doc["hit"];
    if h.is_object() {
        let f2 = |v: &Value| v.as_f64().map(|x| format!("{x:.2}")).unwrap_or_else(|| "–".into());
        s.push_str("## HIT skill layer\n\nInference: paper-size HIT (ResNet-18, hidden 512, 6 decoder layers, chunk 50; random init), ONNX Runtime, 1 intra-op thread, 2 cameras.\n\n| input | p50 ms | p99 ms | note |\n|---|---:|---:|---|\n");
        for r in h["inference"].as_array().cloned().unwrap_or_default() {
            s.push_str(&format!(
                "| 2 × {}×{} | {} | {} | {} |\n",
                r["width"],
                r["height"],
                f2(&r["p50_ms"]),
                f2(&r["p99_ms"]),
                r["note"].as_str().unwrap_or("")
            ));
        }
        let g = &h["q_ref_gap_ms"];
        s.push_str(&format!(
            "\nq_ref gap in realtime hit-g1 with inference p50 {} ms (`{}`): p50 {} ms, p99 {} ms, max {} ms.\n\n",
            f2(&g["inference_ms_p50"]),
            g["command"].as_str().unwrap_or(""),
            f2(&g["p50"]),
            f2(&g["p99"]),
            f2(&g["max"])
        ));
        let b = &h["boundary_jump_rad"];
        s.push_str(&format!("Chunk-boundary jump (largest |Δq_ref| between consecutive steps; seeded disagreeing chunks, inference 3 steps): open_loop {}, temporal_ensemble {}, blend {} rad (smooth trajectory alone {}).\n\n", f2(&b["open_loop"]), f2(&b["temporal_ensemble"]), f2(&b["blend"]), f2(&b["smooth_floor_rad"])));
    }
    s.push_str("## Monitor decision latency\n\nVerdict latency (`rt_vlm::bench::monitor_rows`): `oracle` in-process from simulator predicates; `openai`/`gemini` = JPEG-encoding 12 frames of 320×240 plus one request to a local server replaying the real wire formats over loopback (no model behind it: this is the runtime's own cost, not a VLM's).\n\n| backend | p50 ms | p95 ms | samples |\n|---|---:|---:|---:|\n");
    for r in doc["monitor"].as_array().cloned().unwrap_or_default() {
        let f3 = |v: &Value| v.as_f64().map(|x| format!("{x:.3}")).unwrap_or_else(|| "–".into());
        s.push_str(&format!(
            "| {} | {} | {} | {} |\n",
            r["backend"].as_str().unwrap_or(""),
            f3(&r["p50_ms"]),
            f3(&r["p95_ms"]),
            cell(&r["samples"])
        ));
    }
    s.push('\n');
}

/// latest.md: the plots, and those not drawn with why.
fn md_plots(s: &mut String, plots: &plot::Plots) {
    if !plots.written.is_empty() || !plots.not_drawn.is_empty() {
        s.push_str("## Plots\n\n");
        for p in &plots.written {
            s.push_str(&format!("![{p}]({p})\n"));
        }
        for why in &plots.not_drawn {
            s.push_str(&format!("- {why}\n"));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merge_replaces_only_the_given_sections() {
        let mut old = skeleton();
        old["ipc"] = json!([{"transport": "uds"}]);
        old["pd_loop"] = json!([{"timing": "absolute"}]);
        let mut new = Map::new();
        new.insert("pd_loop".into(), json!([{"timing": "relative"}]));
        let doc = merge(old, &new);
        assert_eq!(doc["ipc"][0]["transport"], "uds");
        assert_eq!(doc["pd_loop"][0]["timing"], "relative");
        for k in SECTIONS {
            assert!(doc.get(k).is_some(), "{k}");
        }
    }

    #[test]
    fn markdown_shows_what_was_not_measured_and_why() {
        let mut doc = skeleton();
        doc["ipc"] = json!([{"transport": "uds", "payload": "frame_pair", "bytes": 1_843_200, "samples": null, "p50_ns": null, "p90_ns": null,
            "p99_ns": null, "p999_ns": null, "max_ns": null, "error": "subscriber never got ready"}]);
        doc["monitor"] =
            null_without_samples(json!([{"backend": "oracle", "p50_ms": 0.0, "p95_ms": 0.0, "samples": 0}]), &["p50_ms", "p95_ms"]);
        assert!(doc["monitor"][0]["p50_ms"].is_null() && doc["monitor"][0]["p95_ms"].is_null(), "{}", doc["monitor"]);
        let plots = plot::Plots { written: Vec::new(), not_drawn: vec![plot::no_font_reason()] };
        let md = markdown(&doc, &json!({}), &plots);
        assert!(md.contains("| uds | frame_pair | 1843200 |  | – | – | – | – | – | – | error: subscriber never got ready"), "{md}");
        assert!(md.contains("| – | – | – | – |\n\nNote: not run yet."), "pipeline: {md}");
        assert!(md.contains("| oracle | – | – | 0 |"), "monitor: {md}");
        assert!(md.contains("- no PNG plots drawn: no TTF font") && md.contains("fonts-dejavu-core"), "{md}");
        assert!(!md.contains("0.00"), "a figure that was not measured printed as 0: {md}");
    }

    #[test]
    fn acceptance_reads_ratios() {
        let mut doc = skeleton();
        let row = |t: &str, p: &str, p50: u64, p99: u64| json!({"transport": t, "payload": p, "samples": 10, "p50_ns": p50, "p99_ns": p99});
        doc["ipc"] = json!([
            row("iceoryx2", "joint_targets", 1000, 2000),
            row("iceoryx2", "frame_pair", 1500, 3000),
            row("uds", "frame_pair", 300_000, 1),
            row("tcp", "frame_pair", 400_000, 1),
            row("uds", "joint_targets", 5000, 9000)
        ]);
        let c = acceptance(&doc);
        assert_eq!(c.len(), 11);
        assert!(c[..4].iter().all(|c| c.pass == Some(true)), "{c:?}");
        assert!(c[4..].iter().all(|c| c.pass.is_none()), "not measured is n/a, never met: {c:?}");
        doc["pipeline"] = json!({"state_age_at_pd_p99_ns": 400_000, "target_to_pd_p99_ns": 1_200_000, "first_step_share": 0.995,
            "pd_deadline_misses": 2});
        doc["pipeline_baseline"] = json!({"pd_deadline_misses": 3});
        doc["lockstep"] =
            json!([{"pipeline": "walk-g1", "record": false, "ratio": 1.2}, {"pipeline": "walk-rlgym", "record": false, "ratio": 1.25}]);
        let p: Vec<Option<bool>> = acceptance(&doc)[5..].iter().map(|c| c.pass).collect();
        assert_eq!(p, [Some(true), Some(false), Some(true), Some(true), Some(false), Some(true)]);
    }
}
