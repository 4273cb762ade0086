//! The run summary: the services' reports merged into the JSON object `interfaces.md` defines, and the
//! one human line a run ends with. A figure that was not measured is null, never 0.

use crate::supervise::RunSpec;
use serde_json::{json, Value};
use std::collections::BTreeMap;

fn reports(dir: &std::path::Path, service: &str) -> Vec<(u32, Value)> {
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if let Some(rest) = name.strip_prefix(&format!("{service}.")) {
                if let Some(ep) = rest.strip_suffix(".json") {
                    if let (Ok(epoch), Ok(text)) = (ep.parse::<u32>(), std::fs::read_to_string(e.path())) {
                        if let Ok(v) = serde_json::from_str::<Value>(&text) {
                            out.push((epoch, v));
                        }
                    }
                }
            }
        }
    }
    out.sort_by_key(|(e, _)| *e);
    out
}

/// A number the report has (`None`: not measured — the summary says null, never 0).
fn f(v: &Value, k: &str) -> Option<f64> {
    v.get(k).and_then(Value::as_f64)
}
fn u(v: &Value, k: &str) -> Option<u64> {
    v.get(k).and_then(Value::as_u64)
}
/// The sum of `k` over the reports that have it; `None` when none does.
fn sum_u(reports: &[(u32, Value)], k: &str) -> Option<u64> {
    reports.iter().filter_map(|(_, v)| u(v, k)).fold(None, |acc, x| Some(acc.unwrap_or(0) + x))
}

/// Builds the summary. A figure no report measured is null (no sim report: `fell`, `min_base_z`,
/// `sim_time_s`, … null; lockstep: `pd_deadline_misses` null, the PD has no deadlines there).
pub fn build(spec: &RunSpec, restarts: &BTreeMap<String, u32>, go_ns: u64) -> anyhow::Result<Value> {
    let p = &spec.pipeline;
    // A bridge pipeline's robot side reports the same keys (its "physics steps" are LowState_ arrivals;
    // no ground truth: fell, base_* and min_base_z null).
    let sims = reports(&spec.run_dir, p.robot_service());
    let sim = sims.last().map(|(_, v)| v.clone()).unwrap_or(Value::Null);
    let pds = reports(&spec.run_dir, "pd");
    let trackers = reports(&spec.run_dir, "tracker");
    let recorders = reports(&spec.run_dir, "recorder");
    let hits = reports(&spec.run_dir, "hit");
    let gateways = reports(&spec.run_dir, crate::machine::GATEWAY);
    // A restarted sim continues from its checkpoint: the run spans every sim instance.
    let mut first = sims.iter().filter_map(|(_, v)| u(v, "first_step_wall_ns")).filter(|&x| x > 0).min();
    if sims.first().is_some_and(|(e, _)| *e != 1) && go_ns > 0 {
        // The first sim instance was killed before it could report: the run started at GO.
        first = Some(go_ns);
    }
    let last = sims.iter().filter_map(|(_, v)| u(v, "last_step_wall_ns")).max();
    let fells: Vec<bool> = sims.iter().filter_map(|(_, v)| v.get("fell").and_then(Value::as_bool)).collect();
    let fell = if fells.is_empty() { Value::Null } else { json!(fells.iter().any(|&x| x)) };
    let fell_at = sims.iter().find_map(|(_, v)| v.get("fell_at_s").filter(|x| !x.is_null()).cloned()).unwrap_or(Value::Null);
    let min_z = sims.iter().filter_map(|(_, v)| f(v, "min_base_z")).fold(None, |m: Option<f64>, z| Some(m.map_or(z, |m| m.min(z))));
    let base_start = sims.first().and_then(|(_, v)| v.get("base_start").cloned()).unwrap_or(Value::Null);
    let realtime = p.mode == rt_common::config::Mode::Realtime;
    let pd_ticks = sum_u(&pds, "ticks");
    // Lockstep: the PD waits for its inputs and has no deadline, so its miss count measures nothing.
    let misses = if realtime { sum_u(&pds, "deadline_misses") } else { None };
    let rejected = sum_u(&pds, "rejected_targets");
    // Period error: from the PD instance that ran longest (merging histograms across a restart
    // would need the serialized histograms; each instance's own figures are in pd_instances).
    let main_pd = pds.iter().max_by_key(|(_, v)| u(v, "ticks").unwrap_or(0)).map(|(_, v)| v.clone()).unwrap_or(Value::Null);
    let (p50, p99) = if realtime {
        (main_pd.get("period_err_p50_us").cloned().unwrap_or(Value::Null), main_pd.get("period_err_p99_us").cloned().unwrap_or(Value::Null))
    } else {
        (Value::Null, Value::Null)
    };
    // q_ref error: tick-weighted mean over tracker instances that have a reference.
    let (mut num, mut den) = (0.0, 0.0);
    for (_, v) in &trackers {
        if let Some(e) = v.get("q_ref_err_mean_rad").and_then(Value::as_f64) {
            let w = u(v, "ticks").unwrap_or(0).max(1) as f64;
            num += e * w;
            den += w;
        }
    }
    let q_ref_err = if den > 0.0 { json!(num / den) } else { Value::Null };
    let restarts_total: u32 = restarts.values().sum();
    let sim_time = f(&sim, "sim_time_s");
    let wall = match (first, last) {
        (Some(a), Some(b)) if b > a => Some((b - a) as f64 * 1e-9),
        _ => None,
    };
    let startup = first.filter(|&a| a > spec.t0_ns).map(|a| (a - spec.t0_ns) as f64 * 1e-9);
    let rtf = match (sim_time, wall) {
        (Some(s), Some(w)) if w > 0.0 => Some(s / w),
        _ => None,
    };
    let with_epoch = |reports: &[(u32, Value)], drop_hist: bool| -> Vec<Value> {
        reports
            .iter()
            .map(|(e, v)| {
                let mut v = v.clone();
                if let Some(o) = v.as_object_mut() {
                    if drop_hist {
                        o.remove("period_err_hist_b64");
                    }
                    o.insert("epoch".into(), json!(e));
                }
                v
            })
            .collect()
    };
    let work = work_split(&sims, &trackers, wall, realtime);
    let mut v = json!({
        "physics_s": work.physics_s,
        "inference_s": work.inference_s,
        "handoff_s": work.handoff_s,
        "lockstep_ratio": work.ratio,
        "pipeline": p.name,
        "mode": p.mode.as_str(),
        "sim_time_s": sim_time,
        "startup_s": startup,
        "wall_time_s": wall,
        "realtime_factor": rtf,
        "fell": fell,
        "fell_at_s": fell_at,
        "base_start": base_start,
        "base_end": sim.get("base_end").cloned().unwrap_or(Value::Null),
        "min_base_z": min_z,
        "pd_ticks": pd_ticks,
        "pd_deadline_misses": misses,
        "pd_period_err_p50_us": p50,
        "pd_period_err_p99_us": p99,
        "pd_rejected_targets": rejected,
        "restarts": restarts_total,
        "restarts_by_service": restarts,
        "record": spec.record.as_ref().map(|r| r.display().to_string()),
        "q_ref_err_mean_rad": q_ref_err,
        "swaps": [],
        "pipeline_latency": sim.get("pipeline_latency").cloned().unwrap_or(Value::Null),
        "cameras": cameras_summary(&sim, &recorders),
        "video": sim.get("video").cloned().unwrap_or(Value::Null),
        "scene": scene_summary(&sims),
        "run_id": spec.run_id,
        "run_dir": spec.run_dir.display().to_string(),
        "sim": if p.is_bridge() { Value::Null } else { sim.clone() },
        "bridge": if p.is_bridge() { sim } else { Value::Null },
        "pd_instances": with_epoch(&pds, true),
        "tracker_instances": with_epoch(&trackers, false),
        "recorder_instances": recorders.iter().map(|(_, v)| v.clone()).collect::<Vec<_>>(),
        "hit": hits.last().map(|(_, v)| v.clone()).unwrap_or(Value::Null),
        "hit_instances": with_epoch(&hits, false),
        "fsm": fsm_summary(&pds),
        // The further policies' trackers (`tracker-NAME`), by policy name.
        "policy_tracker_instances": (1..p.policy_names().len())
            .map(|k| (p.policy_names()[k].clone(), json!(with_epoch(&reports(&spec.run_dir, &p.tracker_service(k)), false))))
            .collect::<serde_json::Map<_, _>>(),
    });
    // A two-host run: this host, and its end of the link (null on one host).
    v["host"] = json!(spec.host.map(|h| h.as_str()));
    v["gateway"] = gateways.last().map(|(_, g)| g.clone()).unwrap_or(Value::Null);
    v["gateway_instances"] = json!(with_epoch(&gateways, false));
    Ok(v)
}

/// The off-board host's line: its skill layer and its end of the link (the robot's figures are on the robot).
fn offboard_headline(s: &Value, summary_file: &str) -> String {
    let hit = &s["hit"];
    let pauses = hit["pauses"].as_array().map_or(0, Vec::len);
    let downs = s["gateway"]["link_events"].as_array().map_or(0, |e| e.iter().filter(|e| e["up"] == false).count());
    let task = match s["task"]["success"].as_bool() {
        Some(true) => ", task: success".to_string(),
        Some(false) => format!(", task: FAILED ({})", s["task"]["failure"].as_str().unwrap_or("?")),
        None => String::new(),
    };
    format!(
        "{} (off-board host): skill layer {} steps, {} chunks, {} pause(s), ended by {}; link lost {downs} time(s){task} — summary: {summary_file}",
        s["pipeline"].as_str().unwrap_or("?"),
        hit["steps"],
        hit["chunks"],
        pauses,
        hit["stop_reason"].as_str().unwrap_or("?")
    )
}

/// Where a run's wall time went: MuJoCo stepping (every sim instance), policy inference (every tracker
/// instance), and in lockstep the rest, the hand-offs between processes (`wall − physics − inference`), with
/// the ratio `wall / (physics + inference)` (the physics floor is 1). Realtime: no hand-off or ratio (the
/// processes sleep between deadlines).
struct WorkSplit {
    physics_s: Option<f64>,
    inference_s: Option<f64>,
    handoff_s: Option<f64>,
    ratio: Option<f64>,
}

fn work_split(sims: &[(u32, Value)], trackers: &[(u32, Value)], wall: Option<f64>, realtime: bool) -> WorkSplit {
    let sum = |r: &[(u32, Value)], k: &str| -> Option<f64> {
        let v: Vec<f64> = r.iter().filter_map(|(_, v)| f(v, k)).collect();
        (!v.is_empty()).then(|| v.iter().sum())
    };
    let physics_s = sum(sims, "physics_s");
    let inference_s = sum(trackers, "inference_s");
    let (handoff_s, ratio) = match (wall, physics_s, inference_s) {
        (Some(w), Some(ph), Some(inf)) if !realtime && ph + inf > 0.0 => (Some(w - ph - inf), Some(w / (ph + inf))),
        _ => (None, None),
    };
    WorkSplit { physics_s, inference_s, handoff_s, ratio }
}

/// The safety state machine over every PD instance (a restarted PD's transitions follow the first's):
/// `{start, state, policy, transitions: [{at_s, from, to, cause, policy}], refusals: [...], switches: [...],
/// policy_max_step_rad}`; null without a PD report.
fn fsm_summary(pds: &[(u32, Value)]) -> Value {
    let fsms: Vec<&Value> = pds.iter().filter_map(|(_, v)| v.get("fsm").filter(|f| f.is_object())).collect();
    let (Some(first), Some(last)) = (fsms.first(), fsms.last()) else { return Value::Null };
    let all =
        |k: &str| -> Vec<Value> { fsms.iter().flat_map(|f| f.get(k).and_then(Value::as_array).cloned().unwrap_or_default()).collect() };
    json!({"start": first["start"], "state": last["state"], "policy": last.get("policy").cloned().unwrap_or(Value::Null),
        "transitions": all("transitions"), "refusals": all("refusals"), "switches": all("switches"),
        "policy_max_step_rad": last.get("policy_max_step_rad").cloned().unwrap_or(Value::Null)})
}

/// The task scene (null without `[scene]`): file, seed, the tracked bodies' initial poses
/// `{body: [x, y, z, yaw_rad]}` (of the first sim instance: a restarted sim continues the run), their
/// final poses and contact forces (of the last instance).
fn scene_summary(sims: &[(u32, Value)]) -> Value {
    let scene = |v: &Value| v.get("scene").filter(|s| s.is_object()).cloned();
    let Some(first) = sims.iter().find_map(|(_, v)| scene(v)) else { return Value::Null };
    let last = sims.iter().rev().find_map(|(_, v)| scene(v)).unwrap_or(Value::Null);
    let g = |s: &Value, k: &str| s.get(k).cloned().unwrap_or(Value::Null);
    json!({
        "file": g(&first, "file"), "seed": g(&first, "seed"), "composed_mjcf": g(&first, "composed_mjcf"),
        "offsets": g(&first, "offsets"), "initial": g(&first, "initial"), "mass_kg": g(&first, "mass_kg"),
        "final": g(&last, "final"), "final_contact_force_n": g(&last, "final_contact_force_n"),
        "published": sims.iter().filter_map(|(_, v)| scene(v)).filter_map(|s| s.get("published").and_then(Value::as_u64)).fold(None, |a: Option<u64>, x| Some(a.unwrap_or(0) + x)),
    })
}

/// The head cameras' figures (null without cameras): frames per camera, achieved rate per camera,
/// render time per camera frame, dropped/late slots (realtime), and what the recorder kept.
fn cameras_summary(sim: &Value, recorders: &[(u32, Value)]) -> Value {
    let Some(c) = sim.get("cameras").filter(|c| c.is_object()) else { return Value::Null };
    // What the recorder instances kept (null when none reported it: not measured).
    let rec = |k: &str| -> Value {
        let taken = recorders.iter().filter_map(|(_, v)| v.get("taken").and_then(|t| t.get(k)).and_then(Value::as_u64));
        json!(taken.fold(None, |a: Option<u64>, x| Some(a.unwrap_or(0) + x)))
    };
    let g = |k: &str| c.get(k).cloned().unwrap_or(Value::Null);
    json!({
        "width_px": g("width_px"), "height_px": g("height_px"), "cameras": c.get("frames").and_then(Value::as_array).map(|a| a.len()),
        "rate_hz_target": g("rate_hz_target"), "rate_hz": g("rate_hz"), "frames": g("frames"),
        "render_ms_p50": g("render_ms_p50"), "render_ms_p99": g("render_ms_p99"), "render_ms_max": g("render_ms_max"),
        "pair_ms_p50": g("pair_ms_p50"), "pair_ms_p99": g("pair_ms_p99"),
        "frames_dropped": g("frames_dropped"), "frames_late": g("frames_late"), "state_age_ms_mean": g("state_age_ms_mean"),
        "render_triangles": g("render_triangles"), "error": g("error"),
        "recorded": rec("frames_recorded"), "recorder_frame_gaps": rec("frame_gaps"), "recorder_frames_rejected": rec("frames_rejected"),
    })
}

/// The one human line a run ends with (stderr), from the summary's own figures, e.g.
/// `walk-g1: walked 3.6 m in 15.0 s sim (1.6 s wall), no fall, 0 PD deadline misses — summary: runs/…/summary.json`.
/// A null figure reads "not measured" (lockstep: the PD's deadline misses), a fall "FELL"; a task
/// pipeline adds the task's outcome, a run with restarts, swaps or an error says so.
pub fn headline(s: &Value, summary_file: &str) -> String {
    if s["host"] == "offboard" {
        return offboard_headline(s, summary_file);
    }
    let num = |k: &str| s.get(k).and_then(Value::as_f64);
    let xy = |k: &str| -> Option<[f64; 2]> {
        let a = s.get(k)?.as_array()?;
        Some([a.first()?.as_f64()?, a.get(1)?.as_f64()?])
    };
    let walked = match (xy("base_start"), xy("base_end")) {
        (Some(a), Some(b)) => format!("walked {:.1} m", (b[0] - a[0]).hypot(b[1] - a[1])),
        _ => "distance not measured".to_string(),
    };
    let sim = num("sim_time_s").map_or("sim time not measured".to_string(), |t| format!("in {t:.1} s sim"));
    let wall = num("wall_time_s").map_or("wall time not measured".to_string(), |w| format!("{w:.1} s wall"));
    let fall = match s.get("fell").and_then(Value::as_bool) {
        Some(true) => match num("fell_at_s") {
            Some(t) => format!("FELL at {t:.1} s"),
            None => "FELL".to_string(),
        },
        Some(false) => "no fall".to_string(),
        None => "falls not measured".to_string(),
    };
    let misses = match s.get("pd_deadline_misses").and_then(Value::as_u64) {
        Some(1) => "1 PD deadline miss".to_string(),
        Some(n) => format!("{n} PD deadline misses"),
        None if s.get("mode").and_then(Value::as_str) == Some("lockstep") => "PD deadline misses not measured (lockstep)".to_string(),
        None => "PD deadline misses not measured".to_string(),
    };
    let mut extra = String::new();
    let plural = |n: u64, one: &str| if n == 1 { format!("1 {one}") } else { format!("{n} {one}s") };
    if let Some(n) = s.get("restarts").and_then(Value::as_u64).filter(|&n| n > 0) {
        extra.push_str(&format!(", {}", plural(n, "restart")));
    }
    if let Some(n) = s.get("swaps").and_then(Value::as_array).map(|a| a.len() as u64).filter(|&n| n > 0) {
        extra.push_str(&format!(", {}", plural(n, "swap")));
    }
    if let Some(t) = s.get("task").filter(|t| t.is_object()) {
        let steps = t.get("steps").and_then(Value::as_array).map_or(0, |a| a.len() as u64);
        match t.get("success").and_then(Value::as_bool) {
            Some(true) => extra.push_str(&format!(", task: success ({})", plural(steps, "step"))),
            _ => {
                let layer = t.get("failure").and_then(Value::as_str).map(|l| format!(" in the {l} layer")).unwrap_or_default();
                let why =
                    t.get("error").and_then(Value::as_str).or_else(|| t.get("reason").and_then(Value::as_str)).unwrap_or("no reason given");
                extra.push_str(&format!(", task: FAILED{layer} ({why})"));
            }
        }
    }
    if let Some(e) = s.get("error").and_then(Value::as_str) {
        extra.push_str(&format!(", ERROR: {e}"));
    }
    if s.get("interrupted").and_then(Value::as_bool) == Some(true) {
        extra.push_str(", interrupted");
    }
    let name = s.get("pipeline").and_then(Value::as_str).unwrap_or("run");
    format!("{name}: {walked} {sim} ({wall}), {fall}, {misses}{extra} — summary: {summary_file}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn root() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
    }

    fn spec(mode: &str, tag: &str) -> RunSpec {
        let r = crate::resolve::resolve(&root(), "walk-g1", &[format!("mode=\"{mode}\"")], None, None).expect("walk-g1");
        let run_dir = std::env::temp_dir().join(format!("g1rt-summary-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&run_dir);
        std::fs::create_dir_all(&run_dir).expect("temp dir");
        RunSpec {
            run_id: tag.into(),
            pipeline_file: run_dir.join("pipeline.resolved.toml"),
            run_dir,
            pipeline: r.pipeline,
            top: r.top,
            record: None,
            host: None,
            bin_dir: PathBuf::from("/nowhere"),
            t0_ns: 1_000_000_000,
        }
    }

    fn write(spec: &RunSpec, file: &str, v: Value) {
        std::fs::write(spec.run_dir.join(file), v.to_string()).expect("report");
    }

    fn sim_report(fell: bool, min_z: f64) -> Value {
        json!({"sim_time_s": 15.0, "first_step_wall_ns": 1_500_000_000u64, "last_step_wall_ns": 3_100_000_000u64,
            "base_start": [0.0, 0.0, 0.79], "base_end": [3.6, 0.0, 0.78], "min_base_z": min_z, "fell": fell, "fell_at_s": null})
    }

    #[test]
    fn lockstep_deadline_misses_are_null_and_realtime_ones_summed() {
        let s = spec("lockstep", "lockstep");
        write(&s, "sim.1.json", sim_report(false, 0.7));
        write(&s, "pd.1.json", json!({"ticks": 3000, "deadline_misses": 0, "rejected_targets": 0}));
        let v = build(&s, &BTreeMap::new(), 0).expect("summary");
        assert!(v["pd_deadline_misses"].is_null(), "{}", v["pd_deadline_misses"]);
        assert!(v["pd_period_err_p99_us"].is_null());
        assert_eq!((v["pd_ticks"].as_u64(), v["pd_rejected_targets"].as_u64()), (Some(3000), Some(0)));
        assert_eq!((v["fell"].as_bool(), v["min_base_z"].as_f64(), v["sim_time_s"].as_f64()), (Some(false), Some(0.7), Some(15.0)));
        assert!(
            (v["wall_time_s"].as_f64().expect("wall") - 1.6).abs() < 1e-9 && (v["startup_s"].as_f64().expect("startup") - 0.5).abs() < 1e-9
        );
        let r = spec("realtime", "realtime");
        write(&r, "sim.1.json", sim_report(false, 0.7));
        write(&r, "pd.1.json", json!({"ticks": 3000, "deadline_misses": 2, "period_err_p50_us": 3.0, "period_err_p99_us": 14.0}));
        write(&r, "pd.2.json", json!({"ticks": 10, "deadline_misses": 1}));
        let v = build(&r, &BTreeMap::new(), 0).expect("summary");
        assert_eq!((v["pd_deadline_misses"].as_u64(), v["pd_ticks"].as_u64()), (Some(3), Some(3010)));
        assert_eq!(v["pd_period_err_p99_us"].as_f64(), Some(14.0));
        assert!(v["pd_rejected_targets"].is_null(), "no PD report has it: not measured");
        for d in [s.run_dir, r.run_dir] {
            let _ = std::fs::remove_dir_all(d);
        }
    }

    #[test]
    fn without_the_sims_report_every_sim_figure_is_null_and_the_keys_stay() {
        let s = spec("realtime", "nosim");
        let v = build(&s, &BTreeMap::new(), 0).expect("summary");
        for k in [
            "fell",
            "min_base_z",
            "sim_time_s",
            "wall_time_s",
            "startup_s",
            "realtime_factor",
            "base_start",
            "base_end",
            "pd_ticks",
            "pd_deadline_misses",
        ] {
            assert!(v.get(k).is_some_and(Value::is_null), "{k}: {:?}", v.get(k));
        }
        // Two sim instances: fell if either did, the lowest pelvis of both.
        write(&s, "sim.1.json", sim_report(false, 0.7));
        write(&s, "sim.2.json", sim_report(true, 0.3));
        let v = build(&s, &BTreeMap::new(), 0).expect("summary");
        assert_eq!((v["fell"].as_bool(), v["min_base_z"].as_f64()), (Some(true), Some(0.3)));
        let _ = std::fs::remove_dir_all(s.run_dir);
    }

    #[test]
    fn headline_realtime_lockstep_fall_and_task() {
        let mut v = json!({"pipeline": "walk-g1", "mode": "realtime", "sim_time_s": 15.0, "wall_time_s": 15.02, "fell": false,
            "base_start": [0.0, 0.0, 0.79], "base_end": [3.6, 0.3, 0.78], "pd_deadline_misses": 0, "restarts": 0, "swaps": []});
        assert_eq!(
            headline(&v, "runs/x/summary.json"),
            "walk-g1: walked 3.6 m in 15.0 s sim (15.0 s wall), no fall, 0 PD deadline misses — summary: runs/x/summary.json"
        );
        v["mode"] = json!("lockstep");
        v["wall_time_s"] = json!(1.6);
        v["pd_deadline_misses"] = Value::Null;
        assert_eq!(
            headline(&v, "runs/x/summary.json"),
            "walk-g1: walked 3.6 m in 15.0 s sim (1.6 s wall), no fall, PD deadline misses not measured (lockstep) — summary: runs/x/summary.json"
        );
        v["fell"] = json!(true);
        v["fell_at_s"] = json!(7.26);
        v["restarts"] = json!(1);
        v["swaps"] = json!([{}, {}]);
        v["task"] = json!({"success": false, "failure": "skill", "reason": "step 2 (pick) failed", "error": null, "steps": [{}, {}]});
        assert_eq!(
            headline(&v, "s.json"),
            "walk-g1: walked 3.6 m in 15.0 s sim (1.6 s wall), FELL at 7.3 s, PD deadline misses not measured (lockstep), 1 restart, 2 swaps, \
             task: FAILED in the skill layer (step 2 (pick) failed) — summary: s.json"
        );
        v["task"] = json!({"success": true, "steps": [{}, {}, {}]});
        v["fell"] = Value::Null;
        v["base_end"] = Value::Null;
        v["sim_time_s"] = Value::Null;
        let line = headline(&v, "s.json");
        assert!(line.starts_with("walk-g1: distance not measured sim time not measured (1.6 s wall), falls not measured,"), "{line}");
        assert!(line.contains("task: success (3 steps)"), "{line}");
    }
}
