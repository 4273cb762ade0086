//! Shared by the integration tests: repository paths, the robot configs, a seeded RNG, random qpos.
#![allow(dead_code, reason = "each test binary that includes this module uses only some of the helpers")]
#![allow(clippy::unwrap_used, reason = "test helpers: a failed unwrap fails the calling test with its location")]
use rt_kinematics::{JointKind, Model};
use std::path::PathBuf;

/// The repository root (robot configs name MJCF paths relative to it).
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../..").canonicalize().expect("repo root")
}

/// `(mjcf path, robot-order joint names)` of `config/robots/{name}.toml`.
pub fn robot(name: &str) -> (PathBuf, Vec<String>) {
    let root = repo_root();
    let cfg_path = root.join("config/robots").join(format!("{name}.toml"));
    let text = std::fs::read_to_string(&cfg_path).unwrap_or_else(|e| panic!("{}: {e}", cfg_path.display()));
    let v: toml::Value = toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", cfg_path.display()));
    let mjcf = root.join(v["mjcf"].as_str().expect("mjcf key"));
    assert!(
        mjcf.exists(),
        "{} (named by {}) is missing: holosoma's assets are linked under build/ by scripts/setup",
        mjcf.display(),
        cfg_path.display()
    );
    let joints = v["joints"].as_array().expect("joints key").iter().map(|j| j.as_str().unwrap().to_string()).collect();
    (mjcf, joints)
}

pub const G1_29DOF: &str = "g1_29dof_holosoma";
pub const G1_12DOF: &str = "g1_12dof";

/// SplitMix64: small, seeded, reproducible.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
    /// A random rotation (uniform over SO(3)), scaled by `scale` (MuJoCo normalizes qpos quaternions).
    pub fn quat(&mut self, scale: f64) -> [f64; 4] {
        let (u1, u2, u3) = (self.unit(), self.unit(), self.unit());
        let tau = std::f64::consts::TAU;
        let q = [
            (1.0 - u1).sqrt() * (tau * u2).sin(),
            (1.0 - u1).sqrt() * (tau * u2).cos(),
            u1.sqrt() * (tau * u3).sin(),
            u1.sqrt() * (tau * u3).cos(),
        ];
        q.map(|v| v * scale)
    }
}

/// A random configuration: hinges and slides uniform within their ranges (±π / ±0.5 m when unlimited),
/// balls and the free joint's orientation uniform rotations (unnormalized), the free joint's position
/// within a 2 m cube.
pub fn random_qpos(model: &Model, rng: &mut Rng) -> Vec<f64> {
    let mut q = model.qpos0().to_vec();
    for j in model.joints() {
        let a = j.qpos_adr;
        match j.kind {
            JointKind::Hinge => {
                let [lo, hi] = j.range.unwrap_or([-std::f64::consts::PI, std::f64::consts::PI]);
                q[a] = rng.uniform(lo, hi);
            }
            JointKind::Slide => {
                let [lo, hi] = j.range.unwrap_or([-0.5, 0.5]);
                q[a] = rng.uniform(lo, hi);
            }
            JointKind::Ball => {
                let s = rng.uniform(0.5, 2.0);
                q[a..a + 4].copy_from_slice(&rng.quat(s));
            }
            JointKind::Free => {
                for k in 0..3 {
                    q[a + k] = rng.uniform(-1.0, 1.0);
                }
                let s = rng.uniform(0.5, 2.0);
                q[a + 3..a + 7].copy_from_slice(&rng.quat(s));
            }
        }
    }
    q
}
