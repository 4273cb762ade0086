//! The `hit` section: HIT inference latency at paper size (2 × 640×480 and 2 × 320×240, ONNX
//! Runtime on this CPU, 1 intra-op thread), the q_ref gap in a realtime `hit-g1` run whose skill
//! is slower than one 40 ms tick, and the chunk-boundary jump per execution mode on the same
//! seeded disagreeing chunks (`rt_hit::executor::testing`).

use rt_hit::executor::{testing, ChunkMode};
use rt_hit::skill::OnnxSkill;
use serde_json::{json, Value};
use std::path::Path;
use std::process::{Command, Stdio};

/// Paper-size models (random init) that `scripts/hit/export.py --paper-size` writes.
pub fn paper_model(root: &Path, w: u32, h: u32) -> std::path::PathBuf {
    root.join(format!("build/hit/hit_paper_{w}x{h}.onnx"))
}

fn robot_joints(root: &Path) -> anyhow::Result<Vec<String>> {
    let r: rt_common::config::RobotConfig = rt_common::config::load_toml(&root.join("config/robots/g1_29dof_holosoma.toml"))?;
    Ok(r.joints)
}

/// One inference row: p50/p99 over `runs` (after 2 warm-up runs).
pub fn inference_row(root: &Path, w: u32, h: u32, runs: usize) -> Value {
    let path = paper_model(root, w, h);
    let na = |why: String| json!({"width": w, "height": h, "p50_ms": null, "p99_ms": null, "note": format!("not available: {why}")});
    if !path.exists() {
        return na(format!(
            "{} missing: it needs PyTorch (`scripts/hit/setup`, then `.venv-hit/bin/python scripts/hit/export.py --paper-size --image-hw {h} {w} --out {}`)",
            path.display(),
            path.display()
        ));
    }
    let joints = match robot_joints(root) {
        Ok(j) => j,
        Err(e) => return na(format!("{e:#}")),
    };
    let cams = vec!["cam_left".to_string(), "cam_right".to_string()];
    let mut s = match OnnxSkill::load("paper", &path, 1, &joints, &cams, (w, h)) {
        Ok(s) => s,
        Err(e) => return na(e.to_string()),
    };
    let mut out = vec![0.0; s.chunk_values()];
    let mut state = <shared_types::RobotState as shared_types::Payload>::zeroed();
    state.imu_quat_wxyz = [1.0, 0.0, 0.0, 0.0];
    s.set_state(&state);
    let mut ms = Vec::with_capacity(runs);
    for i in 0..runs + 2 {
        let t0 = std::time::Instant::now();
        if let Err(e) = s.run(&mut out) {
            return na(e.to_string());
        }
        if i >= 2 {
            ms.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    ms.sort_by(f64::total_cmp);
    let q = |p: f64| ms[((ms.len() - 1) as f64 * p).round() as usize];
    json!({"width": w, "height": h, "p50_ms": q(0.5), "p99_ms": q(0.99), "runs": runs, "threads": 1, "model": path.display().to_string()})
}

/// The q_ref gap of a realtime hit-g1 run with a skill slower than one tick: the paper-size
/// 320×240 model when it exists, else the committed `config/skills/test/slow.onnx`.
pub fn q_ref_gap(root: &Path, duration_s: u32, log: &Path) -> Value {
    let paper = paper_model(root, 320, 240);
    let model = if paper.exists() { paper.display().to_string() } else { "config/skills/test/slow.onnx".to_string() };
    let skills = format!(r#"hit.skills=[{{name="bench",model="{model}"}}]"#);
    let args = ["hit-g1", "--realtime", "--duration", &duration_s.to_string(), "--set", &skills, "--set", "hit.active=bench"];
    let command = format!("scripts/start {}", args.join(" "));
    eprintln!("rt-bench: hit: {command} (log: {})…", log.display());
    let err = std::fs::File::create(log).map(Stdio::from).unwrap_or_else(|_| Stdio::null());
    let steal = crate::steal::Interval::start();
    let out = Command::new(root.join("scripts/start")).args(args).current_dir(root).stdin(Stdio::null()).stderr(err).output();
    let steal_pct = steal.pct();
    let summary: Option<Value> = out.ok().and_then(|o| {
        String::from_utf8_lossy(&o.stdout).lines().rev().find(|l| l.starts_with('{')).and_then(|l| serde_json::from_str(l).ok())
    });
    let Some(s) = summary else {
        return json!({"p99": null, "max": null, "note": format!("not available: `{command}` gave no summary (see {})", log.display())});
    };
    gap_from_summary(&s, &model, &command, steal_pct)
}

/// The q_ref gap figures of a hit-g1 summary (a figure it lacks is null, never 0).
pub fn gap_from_summary(s: &Value, model: &str, command: &str, steal_pct: Option<f64>) -> Value {
    let h = &s["hit"];
    let g = |k: &str| h[k].as_f64();
    let v = json!({"p99": g("q_ref_gap_ms_p99"), "max": g("q_ref_gap_ms_max"), "p50": g("q_ref_gap_ms_p50"),
           "inference_ms_p50": g("inference_ms_p50"), "inference_ms_p99": g("inference_ms_p99"), "steps": h["steps"], "chunks": h["chunks"],
           "starved_steps": h["starved_steps"], "fell": s["fell"], "pd_deadline_misses": s["pd_deadline_misses"], "model": model, "command": command,
           "steal_pct": steal_pct});
    eprintln!(
        "rt-bench: hit: q_ref gap p50 {} / p99 {} / max {} ms with inference p50 {} ms; steal {} %",
        v["p50"],
        v["p99"],
        v["max"],
        v["inference_ms_p50"],
        steal_pct.map_or("?".into(), |p| format!("{p:.1}"))
    );
    v
}

/// Boundary jump per mode (inference 3 steps = 120 ms; 3000 steps; seed 7).
pub fn boundary_jumps() -> Value {
    let f = |m| testing::boundary_jump(m, 3, 3000, 7);
    let (ol, te, bl) = (f(ChunkMode::OpenLoop), f(ChunkMode::TemporalEnsemble), f(ChunkMode::Blend));
    json!({"open_loop": ol.max_step_jump_rad, "temporal_ensemble": te.max_step_jump_rad, "blend": bl.max_step_jump_rad,
           "smooth_floor_rad": ol.smooth_step_rad, "inference_steps": 3, "steps": 3000, "seed": 7})
}

/// The whole section.
pub fn hit_section(root: &Path, quick: bool, log_dir: &Path) -> Value {
    let runs = if quick { 10 } else { 30 };
    let inference = vec![inference_row(root, 640, 480, runs), inference_row(root, 320, 240, runs)];
    let gap = q_ref_gap(root, if quick { 8 } else { 20 }, &log_dir.join("hit_q_ref_gap.log"));
    json!({"inference": inference, "q_ref_gap_ms": gap, "boundary_jump_rad": boundary_jumps()})
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figures_a_run_lacks_are_null() {
        let s = json!({"hit": {"q_ref_gap_ms_p99": 41.5, "q_ref_gap_ms_p50": 40.0, "steps": 200}, "fell": false});
        let v = gap_from_summary(&s, "m.onnx", "scripts/start hit-g1", Some(1.5));
        assert_eq!(v["p99"], 41.5);
        assert_eq!(v["steal_pct"], 1.5);
        assert!(v["max"].is_null() && v["inference_ms_p50"].is_null(), "{v}");
        let r = inference_row(Path::new("/nonexistent-root"), 640, 480, 1);
        assert!(r["p50_ms"].is_null() && r["p99_ms"].is_null(), "{r}");
        assert!(r["note"].as_str().unwrap().contains("not available"), "{r}");
    }
}
