//! Helpers of the end-to-end tests: run `scripts/start`, parse its summary, read MCAP files with
//! `rt-mcap`.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").canonicalize().expect("repo root")
}

/// A scratch path unique to this test process.
pub fn tmp(name: &str) -> PathBuf {
    let dir = root().join("target/e2e").join(format!("{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Runs `scripts/start ARGS`, returning the whole output.
pub fn start_raw(args: &[&str]) -> Output {
    Command::new(root().join("scripts/start")).args(args).current_dir(root()).output().expect("scripts/start")
}

/// Runs `scripts/start ARGS`, asserts success and returns the summary (last stdout line).
pub fn start(args: &[&str]) -> Value {
    let out = start_raw(args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "scripts/start {args:?} failed:\n{stderr}");
    summary_of(&out.stdout).unwrap_or_else(|| panic!("no summary JSON on stdout; stderr:\n{stderr}"))
}

/// The last stdout line as JSON.
pub fn summary_of(stdout: &[u8]) -> Option<Value> {
    String::from_utf8_lossy(stdout).lines().rev().find(|l| !l.trim().is_empty()).and_then(|l| serde_json::from_str(l).ok())
}

/// Horizontal distance between two `[x, y, z]` values.
pub fn xy_dist(a: &Value, b: &Value) -> f64 {
    let g = |v: &Value, i: usize| v[i].as_f64().unwrap();
    ((g(b, 0) - g(a, 0)).powi(2) + (g(b, 1) - g(a, 1)).powi(2)).sqrt()
}

/// `rt-mcap base-pose FILE` as text.
pub fn base_pose_text(mcap: &Path) -> String {
    let out = Command::new(root().join("target/release/rt-mcap")).arg("base-pose").arg(mcap).output().expect("rt-mcap");
    assert!(out.status.success(), "rt-mcap base-pose: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// `/sim/base_pose` as (sim time, position).
pub fn base_pose(mcap: &Path) -> Vec<(f64, [f64; 3])> {
    base_pose_text(mcap)
        .lines()
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            (v[0], [v[1], v[2], v[3]])
        })
        .collect()
}

/// The sample at sim time `t` (nearest).
pub fn at(traj: &[(f64, [f64; 3])], t: f64) -> [f64; 3] {
    traj.iter().min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs())).map(|s| s.1).expect("empty trajectory")
}

/// The reference loop's `--out` trajectory: `{"columns": [...], "rows": [[t, x, y, z, ...], ...]}`.
pub fn reference_positions(path: &Path) -> Vec<(f64, [f64; 3])> {
    let v: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v["rows"].as_array().unwrap().iter().map(|r| (r[0].as_f64().unwrap(), [r[1].as_f64().unwrap(), r[2].as_f64().unwrap(), r[3].as_f64().unwrap()])).collect()
}

/// Runs `rt-mcap info FILE` and returns its JSON.
pub fn mcap_info(mcap: &Path) -> Value {
    let out = Command::new(root().join("target/release/rt-mcap")).arg("info").arg(mcap).output().expect("rt-mcap");
    assert!(out.status.success(), "rt-mcap info: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}
