//! Helpers shared by the tracker's integration tests (they need libonnxruntime: `source scripts/env.sh`).
#![allow(dead_code, reason = "each test binary that includes this module uses only some of the helpers")]
#![allow(clippy::unwrap_used, reason = "test helpers: a failed unwrap fails the calling test with its location")]

use rt_tracker::{Policy, PolicySpec, Tracker, TrackerOptions};
use serde_json::Value;
use shared_types::{JointTargets, Payload, RobotState};
use std::path::{Path, PathBuf};

/// The repository root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../..").canonicalize().unwrap()
}

/// Reads a spec from config/policies, with the model path made absolute (tests run in the crate folder).
pub fn spec_text(file: &str) -> String {
    std::fs::read_to_string(root().join("config/policies").join(file)).unwrap()
}

/// Parses spec text and makes its model path absolute.
pub fn parse_spec(name: &str, text: &str) -> Result<PolicySpec, rt_common::config::ConfigError> {
    let mut s = PolicySpec::parse(Path::new(name), text)?;
    if s.model.is_relative() {
        s.model = root().join(&s.model);
    }
    Ok(s)
}

/// Loads a policy from spec text.
pub fn policy_from(name: &str, text: &str) -> Result<Policy, rt_tracker::TrackerError> {
    let s = parse_spec(name, text)?;
    Policy::load(s, Path::new(name), None)
}

/// A golden file.
pub struct Golden {
    pub joint_names: Vec<String>,
    pub run_at_start: bool,
    pub ticks: Vec<Value>,
}

pub fn golden(file: &str) -> Golden {
    let v: Value = serde_json::from_str(&std::fs::read_to_string(root().join("tests/golden/tracker").join(file)).unwrap()).unwrap();
    Golden {
        joint_names: v["joint_names"].as_array().unwrap().iter().map(|s| s.as_str().unwrap().to_string()).collect(),
        run_at_start: v["run_at_start"].as_bool().unwrap(),
        ticks: v["ticks"].as_array().unwrap().clone(),
    }
}

pub fn f64s(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

/// The RobotState a golden tick was computed from (robot order = the golden file's joint_names).
pub fn state_of(t: &Value) -> RobotState {
    let mut s = RobotState::zeroed();
    let q = f64s(&t["q"]);
    let dq = f64s(&t["dq"]);
    s.n_joints = q.len() as u32;
    s.q_rad[..q.len()].copy_from_slice(&q);
    s.dq_rad_s[..dq.len()].copy_from_slice(&dq);
    s.imu_quat_wxyz.copy_from_slice(&f64s(&t["imu_quat_wxyz"]));
    s.imu_gyro_rad_s.copy_from_slice(&f64s(&t["imu_gyro"]));
    s.torso_quat_wxyz.copy_from_slice(&f64s(&t["torso_quat_wxyz"]));
    s.base_quat_wxyz_in_world = s.imu_quat_wxyz;
    s.header.seq = t["seq"].as_u64().unwrap();
    s.header.sim_time_ns = t["sim_time_ns"].as_u64().unwrap();
    s
}

pub fn command_of(t: &Value) -> [f64; 3] {
    let c = f64s(&t["command"]);
    [c[0], c[1], c[2]]
}

/// Largest |obs − golden obs| and |target − golden target| over the golden ticks.
pub struct Diff {
    pub obs: f64,
    pub target: f64,
    pub first_bad_tick: Option<usize>,
}

/// Feeds the golden inputs through `tracker`; returns the largest deviations.
pub fn run_golden(tracker: &mut Tracker, g: &Golden) -> Diff {
    let mut d = Diff { obs: 0.0, target: 0.0, first_bad_tick: None };
    let mut jt = JointTargets::zeroed();
    for (k, t) in g.ticks.iter().enumerate() {
        let s = state_of(t);
        let run = g.run_at_start || s.header.seq != 0;
        tracker.tick(&s, command_of(t), run).unwrap();
        let mut bad = false;
        if !t["obs"].is_null() {
            let want = f64s(&t["obs"]);
            let got = tracker.last_obs();
            assert_eq!(got.len(), want.len(), "obs size");
            for (a, b) in got.iter().zip(&want) {
                let e = (*a as f64 - b).abs();
                d.obs = d.obs.max(e);
                bad |= e > 1e-5;
            }
        }
        tracker.fill_targets(&mut jt);
        let want = f64s(&t["target"]);
        for (j, b) in want.iter().enumerate() {
            let e = (jt.q_rad[j] - b).abs();
            d.target = d.target.max(e);
            bad |= e > 1e-5;
        }
        if bad && d.first_bad_tick.is_none() {
            d.first_bad_tick = Some(k);
        }
    }
    d
}

pub fn tracker(policy: Policy, g: &Golden, opts: &TrackerOptions) -> Tracker {
    Tracker::new(policy, &g.joint_names, None, opts).unwrap()
}
