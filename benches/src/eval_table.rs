//! `scripts/eval --table LABEL:TRIAL=DIR …`: the paper's table from finished evaluations, one column per
//! skill set (e.g. `learned`, `scripted experts`), rows per skill and per chained trial, and each run's
//! failure taxonomy (layer; kind for skill failures). Reads each DIR's `latest.json` (what `scripts/eval
//! --out DIR` wrote); runs no trial. TRIAL is `pick-place` (pick → place, the obstacle already aside) or
//! `task` (push → pick → place). Per-skill cells count every attempt inside the chained trials, as the
//! paper's per-skill table does, summed over the trials given for that column and split by trial.

use crate::eval::FAILURE_KINDS;
use anyhow::{bail, Context, Result};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// The chained trials of the table.
pub const TRIALS: [(&str, &str); 2] = [("pick-place", "pick → place"), ("task", "push → pick → place")];

/// One `--table` argument: column label, trial kind, the evaluation folder.
#[derive(Debug, Clone, PartialEq)]
pub struct TableRun {
    pub label: String,
    pub trial: String,
    pub dir: PathBuf,
}

impl TableRun {
    /// `LABEL:TRIAL=DIR`, e.g. `learned:task=eval-results/learned-heldout-task`.
    pub fn parse(s: &str) -> Result<TableRun, String> {
        let (head, dir) = s.split_once('=').ok_or_else(|| format!("--table '{s}': expected LABEL:TRIAL=DIR"))?;
        let (label, trial) = head.rsplit_once(':').ok_or_else(|| format!("--table '{s}': expected LABEL:TRIAL=DIR"))?;
        if !TRIALS.iter().any(|(k, _)| *k == trial) {
            return Err(format!("--table '{s}': TRIAL '{trial}' must be one of pick-place, task"));
        }
        if label.trim().is_empty() || dir.trim().is_empty() {
            return Err(format!("--table '{s}': LABEL and DIR must not be empty"));
        }
        Ok(TableRun { label: label.trim().into(), trial: trial.into(), dir: PathBuf::from(dir.trim()) })
    }
}

fn cell(ok: u64, n: u64) -> String {
    if n == 0 {
        return "not run".into();
    }
    format!("{ok}/{n} ({:.0} %)", 100.0 * ok as f64 / n as f64)
}

fn skill_counts(r: &Value, skill: &str) -> (u64, u64) {
    let s = &r["skills"][skill];
    (s["success"].as_u64().unwrap_or(0), s["trials"].as_u64().unwrap_or(0))
}

fn blocks(r: &Value) -> String {
    let (seed, n) = (r["seed"].as_u64().unwrap_or(0), r["trials"].as_u64().unwrap_or(0));
    let names: Vec<String> = r["seed_blocks"].as_object().map(|m| m.keys().cloned().collect()).unwrap_or_default();
    format!("seeds {seed}–{}, {}", (seed + n).saturating_sub(1), names.join(" + "))
}

fn taxonomy(r: &Value) -> String {
    let f = &r["failures"];
    let kinds: Vec<String> =
        FAILURE_KINDS.iter().filter_map(|k| r["skill_failure_kinds"][*k].as_u64().filter(|n| *n > 0).map(|n| format!("{k} {n}"))).collect();
    let kinds = if kinds.is_empty() { String::new() } else { format!(" ({})", kinds.join(", ")) };
    format!("skill {}{kinds} · monitor {} · planner {}", f["skill"], f["monitor"], f["planner"])
}

/// The markdown table of `runs` (results already loaded: `(run, latest.json)`).
pub fn paper_table(runs: &[(TableRun, Value)]) -> String {
    let mut labels: Vec<&str> = Vec::new();
    for (t, _) in runs {
        if !labels.contains(&t.label.as_str()) {
            labels.push(&t.label);
        }
    }
    let find = |label: &str, trial: &str| runs.iter().find(|(t, _)| t.label == label && t.trial == trial).map(|(_, v)| v);
    let mut s = String::from("# The paper's table: learned skills vs the scripted experts\n\n");
    s.push_str(&format!("| | {} |\n|---|{}\n", labels.join(" | "), "---|".repeat(labels.len())));
    for skill in ["push", "pick", "place"] {
        let cells: Vec<String> = labels
            .iter()
            .map(|l| {
                let parts: Vec<(&str, (u64, u64))> = TRIALS
                    .iter()
                    .filter_map(|(k, name)| find(l, k).map(|r| (*name, skill_counts(r, skill))))
                    .filter(|(_, c)| c.1 > 0)
                    .collect();
                let (ok, n) = parts.iter().fold((0, 0), |a, (_, c)| (a.0 + c.0, a.1 + c.1));
                let split: Vec<String> = parts.iter().map(|(name, c)| format!("{}/{} in {name}", c.0, c.1)).collect();
                if parts.len() > 1 {
                    format!("{} [{}]", cell(ok, n), split.join(", "))
                } else {
                    cell(ok, n)
                }
            })
            .collect();
        s.push_str(&format!("| {skill} | {} |\n", cells.join(" | ")));
    }
    for (k, name) in TRIALS {
        let cells: Vec<String> = labels
            .iter()
            .map(|l| {
                find(l, k).map_or("not run".into(), |r| {
                    format!("**{}**", cell(r["task"]["success"].as_u64().unwrap_or(0), r["trials"].as_u64().unwrap_or(0)))
                })
            })
            .collect();
        s.push_str(&format!("| {name} | {} |\n", cells.join(" | ")));
    }
    for (k, name) in TRIALS {
        let cells: Vec<String> = labels.iter().map(|l| find(l, k).map_or("—".into(), taxonomy)).collect();
        s.push_str(&format!("| failures, {name} | {} |\n", cells.join(" | ")));
    }
    s.push_str("\nPer-skill cells count every attempt of the skill inside the chained trials (each skill starts from the state the earlier ones left), success = ground truth `completed` when the step ended; trial cells: the ground truth at the end (the bag's whole footprint on table B's top, at rest, palms off). Failures by layer (skill, monitor, planner) and, for skill failures, by kind.\n\nRuns:\n\n");
    for (t, r) in runs {
        let sets: Vec<String> =
            r["sets"].as_array().map(|a| a.iter().filter_map(|v| v.as_str()).map(|v| format!("`--set {v}`")).collect()).unwrap_or_default();
        s.push_str(&format!(
            "- {} · {}: `{}` — {} trials, {}{}\n",
            t.label,
            TRIALS.iter().find(|(k, _)| *k == t.trial).map_or("", |(_, n)| n),
            t.dir.display(),
            r["trials"],
            blocks(r),
            if sets.is_empty() { String::new() } else { format!("; {}", sets.join(" ")) }
        ));
    }
    s
}

/// Loads each run's `latest.json` (relative DIRs under `root`) and writes `out/latest.md`.
pub fn write_table(root: &Path, out: &Path, runs: &[TableRun]) -> Result<String> {
    if runs.is_empty() {
        bail!("--table: no runs given");
    }
    let mut loaded = Vec::new();
    for t in runs {
        let dir = if t.dir.is_absolute() { t.dir.clone() } else { root.join(&t.dir) };
        let path = dir.join("latest.json");
        let text = std::fs::read_to_string(&path).with_context(|| format!("--table {}: cannot read {}", t.label, path.display()))?;
        let v: Value = serde_json::from_str(&text).with_context(|| format!("--table {}: {} is not JSON", t.label, path.display()))?;
        if !v["task"].is_object() || !v["skills"].is_object() {
            bail!("--table {}: {} is not a scripts/eval result (no `task` / `skills`)", t.label, path.display());
        }
        loaded.push((t.clone(), v));
    }
    let md = paper_table(&loaded);
    std::fs::create_dir_all(out)?;
    std::fs::write(out.join("latest.md"), &md)?;
    Ok(md)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn result(task_ok: u64, n: u64, skills: &[(&str, u64, u64)], failures: (u64, u64, u64)) -> Value {
        json!({"trials": n, "seed": 6000, "seed_blocks": {"held_out": n}, "task": {"success": task_ok},
               "skills": skills.iter().map(|(k, s, t)| (k.to_string(), json!({"success": s, "trials": t}))).collect::<serde_json::Map<_, _>>(),
               "failures": {"skill": failures.0, "monitor": failures.1, "planner": failures.2},
               "skill_failure_kinds": {"missed grasp": failures.0}, "sets": ["skills.backend=hit"]})
    }

    #[test]
    fn table_args_are_parsed_and_bad_ones_named() {
        let t = TableRun::parse("scripted experts:pick-place=eval-results/a").unwrap();
        assert_eq!((t.label.as_str(), t.trial.as_str(), t.dir.to_str()), ("scripted experts", "pick-place", Some("eval-results/a")));
        assert!(TableRun::parse("learned:pickplace=d").unwrap_err().contains("TRIAL 'pickplace'"));
        assert!(TableRun::parse("learned=d").unwrap_err().contains("LABEL:TRIAL=DIR"));
    }

    #[test]
    fn the_table_sums_skill_attempts_over_the_chained_trials_and_keeps_columns_apart() {
        let run = |label: &str, trial: &str| TableRun { label: label.into(), trial: trial.into(), dir: PathBuf::from("d") };
        let md = paper_table(&[
            (run("scripted", "task"), result(40, 40, &[("push", 40, 40), ("pick", 40, 40), ("place", 40, 40)], (0, 0, 0))),
            (run("scripted", "pick-place"), result(36, 40, &[("pick", 39, 40), ("place", 38, 39)], (2, 0, 2))),
            (run("learned", "pick-place"), result(7, 10, &[("pick", 8, 10), ("place", 7, 8)], (3, 0, 0))),
        ]);
        assert!(md.contains("| | scripted | learned |"), "{md}");
        assert!(md.contains("| pick | 79/80 (99 %) [39/40 in pick → place, 40/40 in push → pick → place] | 8/10 (80 %) |"), "{md}");
        assert!(md.contains("| pick → place | **36/40 (90 %)** | **7/10 (70 %)** |"), "{md}");
        assert!(md.contains("| push → pick → place | **40/40 (100 %)** | not run |"), "{md}");
        assert!(md.contains("skill 3 (missed grasp 3) · monitor 0 · planner 0"), "{md}");
    }
}
