//! `scripts/eval`: N randomized lockstep trials of a task pipeline (`task-g1` by default), each failure
//! put down to a layer as the paper does, per-skill rates, and the table + chart.
//!
//! Trial i runs `scripts/start PIPELINE --lockstep --set scene.seed=S+i --set task.seed=S+i [--set …]`
//! and reads the summary's `task`. Per-skill rates count every attempt of a skill whose run reached it
//! (a step the selector started): success = ground truth `completed` when the step ended — the sim's
//! analogue of the paper's per-skill table, where each skill starts from the state the earlier skills
//! left. Failures: the summary's `task.failure` (skill | monitor | planner).

use anyhow::{bail, Context, Result};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Which of the three disjoint seed blocks a seed is in (README, "Seed blocks"): demonstrations are
/// recorded on `training`, anything is tuned on `tuning`, and the final table is measured on `held_out`,
/// which nothing is tuned on. A seed outside the three is `unseen` data: labelled, never refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum SeedBlock {
    /// 1000–4999: expert demonstrations for training the learned skills.
    Training,
    /// 0–999 and 5000–5999: tuning and ablations (everything measured before the blocks existed was here).
    Tuning,
    /// 6000–6999: the held-out evaluation block.
    HeldOut,
    /// Any other seed.
    Unseen,
}

impl SeedBlock {
    /// The block of `seed`.
    pub fn of(seed: u64) -> SeedBlock {
        match seed {
            1000..=4999 => SeedBlock::Training,
            0..=999 | 5000..=5999 => SeedBlock::Tuning,
            6000..=6999 => SeedBlock::HeldOut,
            _ => SeedBlock::Unseen,
        }
    }

    /// `training` | `tuning` | `held_out` | `unseen` (the JSON's labels).
    pub fn as_str(self) -> &'static str {
        match self {
            SeedBlock::Training => "training",
            SeedBlock::Tuning => "tuning",
            SeedBlock::HeldOut => "held_out",
            SeedBlock::Unseen => "unseen",
        }
    }

    /// How the table names the block.
    pub fn describe(self) -> &'static str {
        match self {
            SeedBlock::Training => "training block 1000–4999 (demonstrations)",
            SeedBlock::Tuning => "tuning block 0–999 / 5000–5999",
            SeedBlock::HeldOut => "held-out evaluation block 6000–6999",
            SeedBlock::Unseen => "unseen seeds (outside the three blocks)",
        }
    }
}

/// The blocks of seeds `seed .. seed + n` with how many trials fall in each.
pub fn seed_blocks(seed: u64, n: u64) -> BTreeMap<SeedBlock, u64> {
    let mut m = BTreeMap::new();
    for s in seed..seed.saturating_add(n) {
        *m.entry(SeedBlock::of(s)).or_insert(0) += 1;
    }
    m
}

/// One trial's outcome, from its summary.
#[derive(Debug, Clone)]
pub struct Trial {
    pub index: u32,
    pub seed: u64,
    pub success: bool,
    pub failure: Option<String>,
    /// (skill, ground truth completed at the step's end)
    pub attempts: Vec<(String, bool)>,
    /// The sim's fall verdict; `None` (JSON `null`) when the summary has none (the sim's report is missing).
    pub fell: Option<bool>,
    /// Sim time the run reached; `None` when the summary has none.
    pub sim_time_s: Option<f64>,
    pub wall_s: f64,
    pub run_dir: String,
    pub reason: String,
    pub error: Option<String>,
    /// For a skill-layer failure: what went wrong ([`failure_kind`]).
    pub kind: Option<&'static str>,
    /// Judged by the ground truth at the end (a task without a `goal` is not: never a success).
    pub judged: bool,
    /// The trial's chase-camera video kept by `--videos` (relative to the repository root where inside it).
    pub video: Option<String>,
    /// Its run folder's `video_frame.png` (relative to the repository root where inside it).
    pub video_png: Option<String>,
}

/// The kinds of skill failure, in the order they are told apart.
pub const FAILURE_KINDS: [&str; 7] =
    ["fell", "knocked the obstacle off", "dropped", "missed grasp", "timed out", "undone after completion", "other"];

/// What a skill-layer failure was, from the summary's `task` (its steps' `facts_at_end`, the final
/// facts: task-g1's condition names) and the fall verdict: the robot fell; the obstacle left table A
/// (`obstacle_dropped`); the bag fell (`bag_dropped`); a pick attempt ended without the bag held
/// (`bag_held`); a step timed out; else other. Before missed grasp and timed out: the last step
/// ended done and the goal, which held at a step's end, was lost by the end (`goal_held_at_a_step_end`:
/// e.g. the bag moved after the release) — undone after completion, whatever earlier attempts missed.
pub fn failure_kind(task: &Value, fell: Option<bool>) -> &'static str {
    let has = |facts: &Value, name: &str| facts.as_array().is_some_and(|v| v.iter().any(|f| f.as_str() == Some(name)));
    let steps = task["steps"].as_array().cloned().unwrap_or_default();
    let end = &task["final_facts"];
    let any_step = |name: &str| steps.iter().any(|st| has(&st["facts_at_end"], name));
    if fell == Some(true) {
        return "fell";
    }
    if has(end, "obstacle_dropped") || any_step("obstacle_dropped") {
        return "knocked the obstacle off";
    }
    if has(end, "bag_dropped") || any_step("bag_dropped") {
        return "dropped";
    }
    // The last step done by ground truth and the goal lost after it: what ended the trial, whatever
    // earlier attempts missed.
    let last_done = steps.last().is_some_and(|st| st["ground_truth"].as_str() == Some("completed"));
    if last_done && task["goal_held_at_a_step_end"].as_bool() == Some(true) {
        return "undone after completion";
    }
    let missed =
        |st: &Value| st["skill"] == "pick" && st["ground_truth"].as_str() != Some("completed") && !has(&st["facts_at_end"], "bag_held");
    // The step that ended the trial decides; else any earlier attempt.
    match steps.last() {
        Some(st) if missed(st) => return "missed grasp",
        Some(st) if st["verdict"] == "timeout" => return "timed out",
        _ => {}
    }
    if steps.iter().any(missed) {
        return "missed grasp";
    }
    if steps.iter().any(|st| st["verdict"] == "timeout") {
        return "timed out";
    }
    "other"
}

impl Trial {
    /// From a run's summary JSON (`task` as services/supervisor/README.md describes it).
    pub fn from_summary(index: u32, seed: u64, s: &Value, wall_s: f64) -> Result<Trial> {
        let t = s.get("task").filter(|t| t.is_object()).context("the summary has no `task`: is this a task pipeline ([task])?")?;
        let attempts = t["steps"]
            .as_array()
            .map(|steps| {
                steps
                    .iter()
                    .map(|st| (st["skill"].as_str().unwrap_or("?").to_string(), st["ground_truth"].as_str() == Some("completed")))
                    .collect()
            })
            .unwrap_or_default();
        let success = t["success"].as_bool().unwrap_or(false);
        let failure = t["failure"].as_str().map(String::from);
        let skill_failure = !success && !matches!(failure.as_deref(), Some("monitor" | "planner"));
        Ok(Trial {
            index,
            seed,
            kind: skill_failure.then(|| failure_kind(t, s["fell"].as_bool())),
            judged: t["judged_by_ground_truth"].as_bool().unwrap_or(true),
            success,
            failure,
            attempts,
            fell: s["fell"].as_bool(),
            sim_time_s: s["sim_time_s"].as_f64(),
            wall_s,
            run_dir: s["run_dir"].as_str().unwrap_or("").to_string(),
            reason: t["reason"].as_str().unwrap_or("").to_string(),
            error: t["error"].as_str().map(String::from),
            video: None,
            video_png: None,
        })
    }

    /// What the trial's video is named after: `success`, the skill failure's kind, or the failing layer.
    pub fn outcome(&self) -> &str {
        if self.success {
            "success"
        } else {
            self.kind.or(self.failure.as_deref()).unwrap_or("failure")
        }
    }
}

/// `--videos DIR` (`--videos-all`): a chase-camera video of every failed trial (of every trial).
pub struct Videos {
    pub dir: PathBuf,
    pub all: bool,
}

/// A trial video's file name: `seed<S>-<outcome>.mp4`, the outcome in lower case with `-` for anything
/// but letters and digits (`seed7-missed-grasp.mp4`, `seed3-success.mp4`).
pub fn video_name(seed: u64, outcome: &str) -> String {
    let mut slug = String::new();
    for c in outcome.chars() {
        if c.is_ascii_alphanumeric() {
            slug.push(c.to_ascii_lowercase());
        } else if !slug.ends_with('-') {
            slug.push('-');
        }
    }
    format!("seed{seed}-{}.mp4", slug.trim_matches('-'))
}

/// After a trial with `--videos`: renames the video it wrote at `tmp` to [`video_name`] in the folder, or
/// deletes it (a success without `--videos-all`). Sets the trial's `video` and `video_png` (its run folder's
/// frame), relative to `root` where inside it.
pub fn keep_video(v: &Videos, tmp: &Path, t: &mut Trial, root: &Path) -> Result<()> {
    if t.success && !v.all {
        let _ = std::fs::remove_file(tmp);
        return Ok(());
    }
    let dst = v.dir.join(video_name(t.seed, t.outcome()));
    std::fs::rename(tmp, &dst).with_context(|| format!("--videos: {} → {}", tmp.display(), dst.display()))?;
    let rel = |p: &Path| p.strip_prefix(root).unwrap_or(p).display().to_string();
    t.video = Some(rel(&dst));
    t.video_png = (!t.run_dir.is_empty()).then(|| rel(&Path::new(&t.run_dir).join("video_frame.png")));
    Ok(())
}

/// `k / n`; `None` (JSON `null`: not measured) without trials.
fn rate(k: u64, n: u64) -> Option<f64> {
    (n > 0).then(|| k as f64 / n as f64)
}

/// A rate as a percentage for the table, "—" where it is null.
fn percent(v: &Value) -> String {
    v.as_f64().map_or_else(|| "—".to_string(), |r| format!("{:.1} %", r * 100.0))
}

/// The result object of interfaces.md (`scripts/eval`), plus the per-trial rows.
pub fn aggregate(pipeline: &str, seed: u64, trials: &[Trial], wall_time_s: f64, sets: &[String]) -> Value {
    let n = trials.len() as u64;
    let ok = trials.iter().filter(|t| t.success).count() as u64;
    let mut skills: BTreeMap<String, (u64, u64)> = BTreeMap::new();
    for t in trials {
        for (s, done) in &t.attempts {
            let e = skills.entry(s.clone()).or_default();
            e.1 += 1;
            if *done {
                e.0 += 1;
            }
        }
    }
    let mut failures: BTreeMap<&str, u64> = [("skill", 0), ("monitor", 0), ("planner", 0)].into_iter().collect();
    for t in trials.iter().filter(|t| !t.success) {
        let layer = match t.failure.as_deref() {
            Some("monitor") => "monitor",
            Some("planner") => "planner",
            _ => "skill",
        };
        *failures.get_mut(layer).expect("layer") += 1;
    }
    let mut kinds: BTreeMap<&str, u64> = FAILURE_KINDS.iter().map(|k| (*k, 0)).collect();
    for t in trials {
        if let Some(k) = t.kind {
            *kinds.entry(k).or_default() += 1;
        }
    }
    json!({
        "pipeline": pipeline,
        "trials": n,
        "seed": seed,
        "seed_blocks": seed_blocks(seed, n).iter().map(|(b, k)| (b.as_str().to_string(), json!(k))).collect::<serde_json::Map<_, _>>(),
        "task": {"success": ok, "rate": rate(ok, n)},
        "skills": skills.iter().map(|(k, (s, a))| (k.clone(), json!({"success": s, "trials": a, "rate": rate(*s, *a)}))).collect::<serde_json::Map<_, _>>(),
        "failures": failures,
        "skill_failure_kinds": kinds,
        "without_ground_truth": trials.iter().filter(|t| !t.judged).count(),
        "falls": trials.iter().filter(|t| t.fell == Some(true)).count(),
        "falls_unknown": trials.iter().filter(|t| t.fell.is_none()).count(),
        "wall_time_s": wall_time_s,
        "sets": sets,
        "per_trial": trials.iter().map(|t| json!({"trial": t.index, "seed": t.seed, "seed_block": SeedBlock::of(t.seed).as_str(),
            "success": t.success, "failure": t.failure, "failure_kind": t.kind,
            "steps": t.attempts.iter().map(|(s, d)| json!([s, d])).collect::<Vec<_>>(), "fell": t.fell, "sim_time_s": t.sim_time_s,
            "wall_s": t.wall_s, "reason": t.reason, "error": t.error, "run_dir": t.run_dir, "video": t.video,
            "video_png": t.video_png})).collect::<Vec<_>>(),
    })
}

/// `eval-results/latest.md`: the paper-style table.
pub fn markdown(r: &Value) -> String {
    let (seed, n) = (r["seed"].as_u64().unwrap_or(0), r["trials"].as_u64().unwrap_or(0));
    let blocks: Vec<String> = seed_blocks(seed, n).iter().map(|(b, k)| format!("{k} on the {}", b.describe())).collect();
    let mut s = format!(
        "# Evaluation: `{}` — {n} trials, seeds {seed}–{} ({})\n\n| | success | trials | rate |\n|---|---|---|---|\n",
        r["pipeline"].as_str().unwrap_or(""),
        (seed + n).saturating_sub(1),
        blocks.join(", ")
    );
    if let Some(sk) = r["skills"].as_object() {
        for (k, v) in sk {
            s.push_str(&format!("| {k} | {} | {} | {} |\n", v["success"], v["trials"], percent(&v["rate"])));
        }
    }
    s.push_str(&format!("| **task** | {} | {} | {} |\n\n", r["task"]["success"], r["trials"], percent(&r["task"]["rate"])));
    s.push_str(&format!(
        "Failures by layer: skill {}, monitor {}, planner {}. Trials without ground truth (not successes): {}. Falls: {} (unknown: {}). Wall time {:.0} s.\n\n",
        r["failures"]["skill"],
        r["failures"]["monitor"],
        r["failures"]["planner"],
        r["without_ground_truth"],
        r["falls"],
        r["falls_unknown"],
        r["wall_time_s"].as_f64().unwrap_or(0.0)
    ));
    if let Some(k) = r["skill_failure_kinds"].as_object() {
        let parts: Vec<String> = FAILURE_KINDS.iter().map(|n| format!("{n} {}", k.get(*n).cloned().unwrap_or(json!(0)))).collect();
        s.push_str(&format!("Skill failures by kind: {}.\n\n", parts.join(", ")));
    }
    s.push_str("Per-skill rows count every attempt of the skill (a step the selector started), success = ground truth `completed` when the step ended.\n");
    video_rows(r, &mut s);
    if let Some(sets) = r["sets"].as_array().filter(|a| !a.is_empty()) {
        s.push_str(&format!(
            "\nSettings: {}\n",
            sets.iter().filter_map(|v| v.as_str()).map(|v| format!("`--set {v}`")).collect::<Vec<_>>().join(" ")
        ));
    }
    s
}

/// The table's links to the trials' videos (`--videos`), one row per trial that kept one.
fn video_rows(r: &Value, s: &mut String) {
    let rows: Vec<&Value> = r["per_trial"].as_array().map(|a| a.iter().filter(|t| t["video"].is_string()).collect()).unwrap_or_default();
    if rows.is_empty() {
        return;
    }
    s.push_str("\n## Videos\n\n| trial | seed | outcome | video | frame |\n|---|---|---|---|---|\n");
    for t in rows {
        let outcome = match (t["success"].as_bool(), t["failure_kind"].as_str(), t["failure"].as_str()) {
            (Some(true), _, _) => "success".to_string(),
            (_, Some(k), _) => format!("{} failure: {k}", t["failure"].as_str().unwrap_or("skill")),
            (_, None, Some(l)) => format!("{l} failure"),
            _ => "failure".to_string(),
        };
        let v = t["video"].as_str().unwrap_or("");
        // Links relative to the table's folder would need it; paths from the repository root are what the JSON holds.
        let png = t["video_png"].as_str().map(|p| format!("[png]({p})")).unwrap_or_default();
        s.push_str(&format!(
            "| {} | {} | {outcome} | [{}]({v}) | {png} |\n",
            t["trial"],
            t["seed"],
            Path::new(v).file_name().map_or(v.into(), |f| f.to_string_lossy()),
        ));
    }
}

/// A bar chart of the skill and task rates.
pub fn chart(path: &Path, r: &Value) -> Result<()> {
    use plotters::prelude::*;
    let mut bars: Vec<(String, f64)> = r["skills"]
        .as_object()
        .map(|m| m.iter().map(|(k, v)| (k.clone(), v["rate"].as_f64().unwrap_or(0.0))).collect())
        .unwrap_or_default();
    bars.push(("task".into(), r["task"]["rate"].as_f64().unwrap_or(0.0)));
    let root = BitMapBackend::new(path, (640, 420)).into_drawing_area();
    root.fill(&WHITE)?;
    let text = crate::plot::font();
    let mut c = ChartBuilder::on(&root)
        .margin(16)
        .x_label_area_size(if text { 36 } else { 0 })
        .y_label_area_size(if text { 48 } else { 0 })
        .caption(
            if text { format!("{} — {} trials", r["pipeline"].as_str().unwrap_or(""), r["trials"]) } else { String::new() },
            ("sans-serif", 20),
        )
        .build_cartesian_2d((0..bars.len() - 1).into_segmented(), 0.0f64..1.0)?;
    if text {
        let names: Vec<String> = bars.iter().map(|b| b.0.clone()).collect();
        c.configure_mesh()
            .disable_x_mesh()
            .y_desc("success rate")
            .x_label_formatter(&|v| match v {
                SegmentValue::CenterOf(i) => names.get(*i).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            .draw()?;
    }
    c.draw_series(bars.iter().enumerate().map(|(i, (_, v))| {
        let color = if i + 1 == bars.len() { RGBColor(214, 39, 40) } else { RGBColor(31, 119, 180) };
        Rectangle::new([(SegmentValue::Exact(i), 0.0), (SegmentValue::Exact(i + 1), *v)], color.filled())
    }))?;
    root.present()?;
    Ok(())
}

/// Options of one evaluation.
pub struct EvalArgs {
    pub root: PathBuf,
    pub bin_dir: PathBuf,
    pub pipeline: String,
    pub trials: u32,
    pub seed: u64,
    pub sets: Vec<String>,
    pub record_demos: Option<Demos>,
    /// `--videos DIR` / `--videos-all`.
    pub videos: Option<Videos>,
    pub out: PathBuf,
}

/// `--record-demos`: where, at which camera size, with or without DART noise.
pub struct Demos {
    pub dir: PathBuf,
    pub size_wh: (u32, u32),
    pub dart: bool,
}

impl Demos {
    /// The `--set`s a demonstration trial runs with (before the user's, which win): every frame
    /// recorded at the training size, and DART noise seeded by the trial's seed.
    pub fn sets(&self, seed: u64) -> Vec<String> {
        let mut v = vec![
            "cameras.record_rate_hz=0.0".to_string(),
            format!("cameras.width_px={}", self.size_wh.0),
            format!("cameras.height_px={}", self.size_wh.1),
        ];
        if self.dart {
            v.push(format!("tracker.dart.seed={seed}"));
        }
        v
    }
}

/// Runs the trials (sequentially: lockstep runs use both cores), writes latest.json / .md / .png.
pub fn run(a: &EvalArgs) -> Result<Value> {
    if a.trials == 0 {
        bail!("--trials must be ≥ 1");
    }
    let t0 = std::time::Instant::now();
    let bar = indicatif::ProgressBar::new(a.trials as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} trials, {msg} ({elapsed}, ~{eta} left)")
            .expect("template")
            .progress_chars("=> "),
    );
    bar.set_prefix(format!("eval {}", a.pipeline));
    let blocks: Vec<String> = seed_blocks(a.seed, a.trials as u64).iter().map(|(b, k)| format!("{k} on the {}", b.describe())).collect();
    eprintln!("eval: seeds {}–{}: {}", a.seed, a.seed + a.trials as u64 - 1, blocks.join(", "));
    let mut trials = Vec::new();
    if let Some(d) = &a.record_demos {
        std::fs::create_dir_all(&d.dir).with_context(|| format!("--record-demos {}", d.dir.display()))?;
        eprintln!(
            "eval: demonstrations into {}: cameras {}×{}, every frame, {}",
            d.dir.display(),
            d.size_wh.0,
            d.size_wh.1,
            if d.dart { "DART noise on the executed command and arm targets (labels stay the expert's)" } else { "no noise" }
        );
    }
    if let Some(v) = &a.videos {
        std::fs::create_dir_all(&v.dir).with_context(|| format!("--videos {}", v.dir.display()))?;
        eprintln!("eval: chase-camera videos of {} trials into {}", if v.all { "all" } else { "failed" }, v.dir.display());
    }
    for i in 0..a.trials {
        let seed = a.seed + i as u64;
        let mut cmd = std::process::Command::new(a.bin_dir.join("rt-supervisor"));
        cmd.current_dir(&a.root).arg(&a.pipeline).arg("--lockstep");
        cmd.args(["--set", &format!("scene.seed={seed}"), "--set", &format!("task.seed={seed}")]);
        let demo = a.record_demos.as_ref().map(|d| (d.dir.join(format!("trial_{i:03}_seed{seed}.mcap")), d.sets(seed)));
        if let Some((path, sets)) = &demo {
            cmd.arg("--record").arg(path);
            for s in sets {
                cmd.args(["--set", s]);
            }
        }
        for s in &a.sets {
            cmd.args(["--set", s]);
        }
        let demo = demo.map(|(p, _)| p);
        // The video under a temporary name until the outcome names it.
        let video_tmp = a.videos.as_ref().map(|v| v.dir.join(format!(".trial_{i:03}_seed{seed}.mp4")));
        if let Some(p) = &video_tmp {
            cmd.arg("--video").arg(p);
        }
        let ts = std::time::Instant::now();
        let out = cmd.output().with_context(|| format!("starting {}", a.bin_dir.join("rt-supervisor").display()))?;
        let wall = ts.elapsed().as_secs_f64();
        let last = String::from_utf8_lossy(&out.stdout).lines().rev().find(|l| !l.trim().is_empty()).map(String::from);
        let mut trial = match last.and_then(|l| serde_json::from_str::<Value>(&l).ok()).filter(|_| out.status.success()) {
            Some(s) => Trial::from_summary(i, seed, &s, wall)?,
            None => {
                // A run that cannot start is no trial result: stop and say why.
                let err = String::from_utf8_lossy(&out.stderr);
                let tail: Vec<&str> = err.lines().rev().take(6).collect();
                bar.abandon();
                bail!(
                    "trial {i} (seed {seed}): scripts/start {} failed:\n{}",
                    a.pipeline,
                    tail.into_iter().rev().collect::<Vec<_>>().join("\n")
                );
            }
        };
        if let Some(d) = &demo {
            if !trial.success {
                let _ = std::fs::remove_file(d);
            }
        }
        if let (Some(v), Some(tmp)) = (&a.videos, &video_tmp) {
            keep_video(v, tmp, &mut trial, &a.root)?;
        }
        if let Some(e) = &trial.error {
            bar.println(format!("trial {i} (seed {seed}): {e}"));
        }
        if !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
            // No bar without a terminal (CI, logs): a line per trial.
            eprintln!(
                "eval: trial {}/{} (seed {seed}): {} in {:.1} s wall ({} sim){}",
                i + 1,
                a.trials,
                if trial.success { "success" } else { "failure" },
                trial.wall_s,
                trial.sim_time_s.map_or_else(|| "unknown".to_string(), |t| format!("{t:.1} s")),
                trial.failure.as_deref().map(|l| format!(", {l} layer: {}", trial.reason)).unwrap_or_default()
            );
        }
        trials.push(trial);
        let ok = trials.iter().filter(|t| t.success).count();
        bar.set_message(format!("{ok} succeeded"));
        bar.inc(1);
    }
    bar.finish();
    let r = aggregate(&a.pipeline, a.seed, &trials, t0.elapsed().as_secs_f64(), &a.sets);
    std::fs::create_dir_all(&a.out)?;
    std::fs::write(a.out.join("latest.json"), serde_json::to_vec_pretty(&r)?)?;
    std::fs::write(a.out.join("latest.md"), markdown(&r))?;
    if let Err(e) = chart(&a.out.join("latest.png"), &r) {
        eprintln!("eval: chart not drawn: {e}");
    }
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(success: bool, failure: Option<&str>, steps: &[(&str, &str)]) -> Value {
        json!({"fell": false, "sim_time_s": 30.0, "run_dir": "runs/x", "task": {"success": success, "failure": failure, "reason": "r",
            "steps": steps.iter().map(|(s, g)| json!({"skill": s, "ground_truth": g})).collect::<Vec<_>>()}})
    }

    #[test]
    fn aggregates_rates_and_layers() {
        let ts = vec![
            Trial::from_summary(0, 5, &summary(true, None, &[("push", "completed"), ("pick", "completed"), ("place", "completed")]), 1.0)
                .unwrap(),
            Trial::from_summary(1, 6, &summary(false, Some("skill"), &[("push", "completed"), ("pick", "in_progress")]), 1.0).unwrap(),
            Trial::from_summary(
                2,
                7,
                &summary(false, Some("monitor"), &[("push", "completed"), ("pick", "in_progress"), ("place", "failed")]),
                1.0,
            )
            .unwrap(),
            Trial::from_summary(3, 8, &summary(false, None, &[]), 1.0).unwrap(),
        ];
        let r = aggregate("task-g1", 5, &ts, 4.0, &[]);
        assert_eq!(r["trials"], 4);
        assert_eq!(r["task"]["success"], 1);
        assert_eq!(r["task"]["rate"], 0.25);
        assert_eq!(r["skills"]["push"], json!({"success": 3, "trials": 3, "rate": 1.0}));
        assert_eq!(r["skills"]["pick"]["success"], 1);
        assert_eq!(r["skills"]["pick"]["trials"], 3);
        assert_eq!(r["skills"]["place"]["trials"], 2);
        assert_eq!(r["failures"], json!({"skill": 2, "monitor": 1, "planner": 0}));
        let md = markdown(&r);
        assert!(md.contains("Failures by layer: skill 2, monitor 1, planner 0."), "{md}");
        assert!(md.contains("| pick | 1 | 3 | 33.3 % |") && md.contains("| **task** | 1 | 4 | 25.0 % |"), "{md}");
        assert!(Trial::from_summary(0, 0, &json!({"fell": false}), 0.0).unwrap_err().to_string().contains("no `task`"));
        let png = std::env::temp_dir().join(format!("eval-chart-{}.png", std::process::id()));
        chart(&png, &r).unwrap();
        assert!(std::fs::metadata(&png).unwrap().len() > 1000);
        let _ = std::fs::remove_file(png);
    }

    #[test]
    fn seeds_fall_in_three_disjoint_blocks_and_any_other_is_unseen() {
        use SeedBlock::*;
        let cases = [(0, Tuning), (999, Tuning), (1000, Training), (4999, Training), (5000, Tuning), (5999, Tuning), (6000, HeldOut)];
        for (seed, block) in cases.into_iter().chain([(6999, HeldOut), (7000, Unseen), (u64::MAX, Unseen)]) {
            assert_eq!(SeedBlock::of(seed), block, "seed {seed}");
        }
        assert_eq!(seed_blocks(5995, 10).into_iter().collect::<Vec<_>>(), vec![(Tuning, 5), (HeldOut, 5)]);
        let ts: Vec<Trial> = (0..2).map(|i| Trial::from_summary(i, 6000 + i as u64, &summary(true, None, &[]), 1.0).unwrap()).collect();
        let r = aggregate("task-g1", 6000, &ts, 1.0, &[]);
        assert_eq!(r["seed_blocks"], json!({"held_out": 2}));
        assert_eq!(r["per_trial"][1]["seed_block"], "held_out");
        assert!(markdown(&r).contains("seeds 6000–6001 (2 on the held-out evaluation block 6000–6999)"), "{}", markdown(&r));
    }

    #[test]
    fn a_missing_sim_report_and_no_trials_are_null_not_zero() {
        let mut s = summary(false, None, &[]);
        s.as_object_mut().expect("an object").remove("fell");
        s.as_object_mut().expect("an object").remove("sim_time_s");
        let t = Trial::from_summary(0, 1, &s, 1.0).expect("a task summary");
        assert_eq!((t.fell, t.sim_time_s), (None, None));
        let r = aggregate("task-g1", 1, &[t], 1.0, &[]);
        assert_eq!((r["falls"].clone(), r["falls_unknown"].clone()), (json!(0), json!(1)));
        assert_eq!(r["per_trial"][0]["fell"], Value::Null);
        assert_eq!(r["per_trial"][0]["sim_time_s"], Value::Null);
        let empty = aggregate("task-g1", 1, &[], 0.0, &[]);
        assert_eq!(empty["task"]["rate"], Value::Null);
        assert!(markdown(&empty).contains("| **task** | 0 | 0 | — |"), "{}", markdown(&empty));
    }

    #[test]
    fn skill_failures_are_told_apart_by_kind() {
        let task = |steps: Value, end: Value| json!({"success": false, "failure": "skill", "steps": steps, "final_facts": end});
        let st = |skill: &str, gt: &str, verdict: &str, facts: &[&str]| json!({"skill": skill, "ground_truth": gt, "verdict": verdict, "facts_at_end": facts});
        let ok_push = st("push", "completed", "completed", &["obstacle_clear"]);
        assert_eq!(failure_kind(&task(json!([ok_push.clone()]), json!([])), Some(true)), "fell");
        assert_eq!(
            failure_kind(&task(json!([st("push", "failed", "failed", &["obstacle_dropped"])]), json!([])), Some(false)),
            "knocked the obstacle off"
        );
        assert_eq!(failure_kind(&task(json!([ok_push.clone()]), json!(["bag_dropped"])), Some(false)), "dropped");
        assert_eq!(
            failure_kind(&task(json!([ok_push.clone(), st("pick", "in_progress", "timeout", &["bag_on_a"])]), json!([])), None),
            "missed grasp"
        );
        let held = st("pick", "completed", "completed", &["bag_held"]);
        assert_eq!(
            failure_kind(&task(json!([ok_push.clone(), held.clone(), st("place", "in_progress", "timeout", &[])]), json!([])), None),
            "timed out"
        );
        let missed_then_placed = json!([
            ok_push.clone(),
            st("pick", "in_progress", "timeout", &[]),
            held.clone(),
            st("place", "completed", "completed", &["bag_on_b"])
        ]);
        let mut undone_later = task(missed_then_placed, json!([]));
        undone_later["goal_held_at_a_step_end"] = json!(true);
        assert_eq!(failure_kind(&undone_later, None), "undone after completion");
        let retried_then_timed_out =
            json!([st("pick", "in_progress", "timeout", &[]), held.clone(), st("place", "in_progress", "timeout", &[])]);
        assert_eq!(failure_kind(&task(retried_then_timed_out, json!([])), None), "timed out", "the step that ended the trial decides");
        let mut undone = task(json!([ok_push.clone(), held.clone()]), json!([]));
        undone["goal_held_at_a_step_end"] = json!(true);
        assert_eq!(failure_kind(&undone, None), "undone after completion");
        assert_eq!(failure_kind(&task(json!([ok_push, held]), json!([])), None), "other");
        // In a trial: only skill-layer failures get a kind, and the aggregate counts them.
        let mut s = summary(false, Some("skill"), &[]);
        s["task"]["final_facts"] = json!(["bag_dropped"]);
        let t = Trial::from_summary(0, 1, &s, 1.0).unwrap();
        assert_eq!(t.kind, Some("dropped"));
        assert_eq!(Trial::from_summary(0, 1, &summary(false, Some("planner"), &[]), 1.0).unwrap().kind, None);
        let r = aggregate("task-g1", 1, &[t], 1.0, &[]);
        assert_eq!(r["skill_failure_kinds"]["dropped"], 1);
        assert!(markdown(&r).contains("Skill failures by kind: fell 0, knocked the obstacle off 0, dropped 1"), "{}", markdown(&r));
    }

    #[test]
    fn videos_are_named_by_seed_and_outcome_and_successes_kept_only_with_all() {
        assert_eq!(video_name(7, "missed grasp"), "seed7-missed-grasp.mp4");
        assert_eq!(video_name(6001, "knocked the obstacle off"), "seed6001-knocked-the-obstacle-off.mp4");
        let dir = std::env::temp_dir().join(format!("rt-eval-videos-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let fail = Trial::from_summary(0, 7, &summary(false, Some("skill"), &[("pick", "failed")]), 1.0).unwrap();
        let ok = Trial::from_summary(1, 8, &summary(true, None, &[("pick", "completed")]), 1.0).unwrap();
        for (t, all, kept) in [(&fail, false, Some("seed7-missed-grasp.mp4")), (&ok, false, None), (&ok, true, Some("seed8-success.mp4"))] {
            let tmp = dir.join(".t.mp4");
            std::fs::write(&tmp, b"x").unwrap();
            let v = Videos { dir: dir.clone(), all };
            let mut t = t.clone();
            keep_video(&v, &tmp, &mut t, Path::new("runs")).unwrap();
            assert_eq!(t.video.as_deref().map(|p| Path::new(p).file_name().unwrap().to_str().unwrap()), kept);
            assert_eq!(t.video_png.as_deref(), kept.map(|_| "x/video_frame.png"), "relative to the root");
            assert!(!tmp.exists());
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_table_links_each_kept_video() {
        let mut fail = Trial::from_summary(0, 7, &summary(false, Some("skill"), &[("pick", "failed")]), 1.0).unwrap();
        fail.video = Some("videos/seed7-missed-grasp.mp4".into());
        fail.video_png = Some("runs/x/video_frame.png".into());
        let ok = Trial::from_summary(1, 8, &summary(true, None, &[("pick", "completed")]), 1.0).unwrap();
        let md = markdown(&aggregate("task-g1", 7, &[fail, ok], 2.0, &[]));
        assert!(md.contains("## Videos"), "{md}");
        assert!(md.contains("| 0 | 7 | skill failure: missed grasp | [seed7-missed-grasp.mp4](videos/seed7-missed-grasp.mp4) | [png](runs/x/video_frame.png) |"), "{md}");
        assert_eq!(md.matches("seed8").count(), 0, "a success without a video has no row: {md}");
    }
}
