//! The run summary: the services' reports merged into the JSON object `interfaces.md` defines.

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

fn f(v: &Value, k: &str) -> f64 {
    v.get(k).and_then(Value::as_f64).unwrap_or(0.0)
}
fn u(v: &Value, k: &str) -> u64 {
    v.get(k).and_then(Value::as_u64).unwrap_or(0)
}

/// Builds the summary.
pub fn build(spec: &RunSpec, restarts: &BTreeMap<String, u32>, go_ns: u64) -> anyhow::Result<Value> {
    let p = &spec.pipeline;
    let sims = reports(&spec.run_dir, "sim");
    let sim = sims.last().map(|(_, v)| v.clone()).unwrap_or(Value::Null);
    let pds = reports(&spec.run_dir, "pd");
    let trackers = reports(&spec.run_dir, "tracker");
    let recorders = reports(&spec.run_dir, "recorder");
    let hits = reports(&spec.run_dir, "hit");
    // A restarted sim continues from its checkpoint: the run spans every sim instance.
    let mut first = sims.iter().map(|(_, v)| u(v, "first_step_wall_ns")).filter(|&x| x > 0).min().unwrap_or(0);
    if sims.first().map(|(e, _)| *e != 1).unwrap_or(false) && go_ns > 0 {
        // The first sim instance was killed before it could report: the run started at GO.
        first = go_ns;
    }
    let last = sims.iter().map(|(_, v)| u(v, "last_step_wall_ns")).max().unwrap_or(0);
    let fell_any = sims.iter().any(|(_, v)| v.get("fell").and_then(Value::as_bool).unwrap_or(false));
    let fell_at = sims.iter().find_map(|(_, v)| v.get("fell_at_s").filter(|x| !x.is_null()).cloned()).unwrap_or(Value::Null);
    let min_z = sims.iter().map(|(_, v)| f(v, "min_base_z")).fold(f64::INFINITY, f64::min);
    let base_start = sims.first().and_then(|(_, v)| v.get("base_start").cloned()).unwrap_or(json!([0.0, 0.0, 0.0]));
    let realtime = p.mode == rt_common::config::Mode::Realtime;
    let pd_ticks: u64 = pds.iter().map(|(_, v)| u(v, "ticks")).sum();
    let misses: u64 = if realtime { pds.iter().map(|(_, v)| u(v, "deadline_misses")).sum() } else { 0 };
    let rejected: u64 = pds.iter().map(|(_, v)| u(v, "rejected_targets")).sum();
    // Period error: from the PD instance that ran longest (merging histograms across a restart
    // would need the serialized histograms; each instance's own figures are in pd_instances).
    let main_pd = pds.iter().max_by_key(|(_, v)| u(v, "ticks")).map(|(_, v)| v.clone()).unwrap_or(Value::Null);
    let (p50, p99) = if realtime {
        (main_pd.get("period_err_p50_us").cloned().unwrap_or(Value::Null), main_pd.get("period_err_p99_us").cloned().unwrap_or(Value::Null))
    } else {
        (Value::Null, Value::Null)
    };
    // q_ref error: tick-weighted mean over tracker instances that have a reference.
    let (mut num, mut den) = (0.0, 0.0);
    for (_, v) in &trackers {
        if let Some(e) = v.get("q_ref_err_mean_rad").and_then(Value::as_f64) {
            let w = u(v, "ticks").max(1) as f64;
            num += e * w;
            den += w;
        }
    }
    let q_ref_err = if den > 0.0 { json!(num / den) } else { Value::Null };
    let restarts_total: u32 = restarts.values().sum();
    let sim_time = f(&sim, "sim_time_s");
    let wall = if last > first { (last - first) as f64 * 1e-9 } else { 0.0 };
    Ok(json!({
        "pipeline": p.name,
        "mode": p.mode.as_str(),
        "sim_time_s": sim_time,
        "startup_s": if first > spec.t0_ns { (first - spec.t0_ns) as f64 * 1e-9 } else { 0.0 },
        "wall_time_s": wall,
        "realtime_factor": if wall > 0.0 { sim_time / wall } else { 0.0 },
        "fell": fell_any,
        "fell_at_s": fell_at,
        "base_start": base_start,
        "base_end": sim.get("base_end").cloned().unwrap_or(json!([0.0, 0.0, 0.0])),
        "min_base_z": if min_z.is_finite() { min_z } else { 0.0 },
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
        "scene": scene_summary(&sims),
        "run_id": spec.run_id,
        "run_dir": spec.run_dir.display().to_string(),
        "sim": sim,
        "pd_instances": pds.iter().map(|(e, v)| { let mut v = v.clone(); if let Some(o) = v.as_object_mut() { o.remove("period_err_hist_b64"); o.insert("epoch".into(), json!(e)); } v }).collect::<Vec<_>>(),
        "tracker_instances": trackers.iter().map(|(e, v)| { let mut v = v.clone(); if let Some(o) = v.as_object_mut() { o.insert("epoch".into(), json!(e)); } v }).collect::<Vec<_>>(),
        "recorder_instances": recorders.iter().map(|(_, v)| v.clone()).collect::<Vec<_>>(),
        "hit": hits.last().map(|(_, v)| v.clone()).unwrap_or(Value::Null),
        "hit_instances": hits.iter().map(|(e, v)| { let mut v = v.clone(); if let Some(o) = v.as_object_mut() { o.insert("epoch".into(), json!(e)); } v }).collect::<Vec<_>>(),
    }))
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
        "published": sims.iter().filter_map(|(_, v)| scene(v)).map(|s| s.get("published").and_then(Value::as_u64).unwrap_or(0)).sum::<u64>(),
    })
}

/// The head cameras' figures (null without cameras): frames per camera, achieved rate per camera,
/// render time per camera frame, dropped/late slots (realtime), and what the recorder kept.
fn cameras_summary(sim: &Value, recorders: &[(u32, Value)]) -> Value {
    let Some(c) = sim.get("cameras").filter(|c| c.is_object()) else { return Value::Null };
    let rec = |k: &str| -> Value {
        if recorders.is_empty() {
            Value::Null
        } else {
            json!(recorders.iter().map(|(_, v)| v.get("taken").and_then(|t| t.get(k)).and_then(Value::as_u64).unwrap_or(0)).sum::<u64>())
        }
    };
    let g = |k: &str| c.get(k).cloned().unwrap_or(Value::Null);
    json!({
        "width_px": g("width_px"), "height_px": g("height_px"), "cameras": c.get("frames").and_then(Value::as_array).map_or(0, |a| a.len()),
        "rate_hz_target": g("rate_hz_target"), "rate_hz": g("rate_hz"), "frames": g("frames"),
        "render_ms_p50": g("render_ms_p50"), "render_ms_p99": g("render_ms_p99"), "render_ms_max": g("render_ms_max"),
        "pair_ms_p50": g("pair_ms_p50"), "pair_ms_p99": g("pair_ms_p99"),
        "frames_dropped": g("frames_dropped"), "frames_late": g("frames_late"), "state_age_ms_mean": g("state_age_ms_mean"),
        "render_triangles": g("render_triangles"), "error": g("error"),
        "recorded": rec("frames_recorded"), "recorder_frame_gaps": rec("frame_gaps"), "recorder_frames_rejected": rec("frames_rejected"),
    })
}
