//! The io layer's sections of the pipeline file (`config/pipelines/NAME.toml`): `[sim]` (the MuJoCo
//! process) or `[bridge]` + `[dds]` (the DDS robot bridge in its place, and the robot profile it loads), `[cameras]` (its offscreen head cameras), `[scene]` (the task scene it composes with the
//! robot) and `[recorder]` (the MCAP writer). The pipeline (crate `rt-pipeline`) embeds these structs as
//! they are; each rejects unknown keys. Paths are relative to the repository root.

#![warn(missing_docs)]

mod bridge;
mod video;
pub use bridge::{
    resolve_dds, BridgeConfig, DdsConfig, HeldJoint, LockedJoint, LowstateCrc, ProfileDds, ProfileJoint, ProfileKind, ProfileMismatch,
    ResolvedDds, RobotProfile, MOTOR_SLOTS, PROFILE_DIR,
};
pub use video::VideoConfig;

use rt_common::config::{one, yes, ConfigError};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `[cameras]`: a binocular head camera pair rendered offscreen by the sim.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CamerasConfig {
    /// Render at all (false: the section is kept but no frames are published).
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Camera names in camera-id order (id 0 = left, 1 = right); the HIT contract's camera names.
    #[serde(default = "default_camera_names")]
    pub names: Vec<String>,
    /// Body the pair is mounted on (MJCF body name).
    #[serde(default = "default_mount_body")]
    pub mount_body: String,
    /// Midpoint of the pair in the mount body's frame, m.
    #[serde(default = "default_mount_pos")]
    pub pos_in_body_m: [f64; 3],
    /// Downward pitch of both optical axes, deg (0 = looking along the body's +x).
    #[serde(default = "default_pitch")]
    pub pitch_down_deg: f64,
    /// Distance between the two cameras along the body's y axis, m.
    #[serde(default = "default_baseline")]
    pub baseline_m: f64,
    /// Vertical field of view, deg.
    #[serde(default = "default_fovy")]
    pub fovy_deg: f64,
    /// Image width, px.
    #[serde(default = "default_width")]
    pub width_px: u32,
    /// Image height, px.
    #[serde(default = "default_height")]
    pub height_px: u32,
    /// Frames per second per camera (sim time).
    #[serde(default = "default_cam_rate")]
    pub rate_hz: f64,
    /// Render the decimated meshes `scripts/setup` made (physics always uses the originals).
    #[serde(default = "yes")]
    pub decimated_meshes: bool,
    /// Scene flags (all off by default: each costs tens of ms per frame on a CPU).
    #[serde(default)]
    pub shadows: bool,
    /// Floor reflections.
    #[serde(default)]
    pub reflection: bool,
    /// Skybox.
    #[serde(default)]
    pub skybox: bool,
    /// Recorder: frames per second per camera written to the MCAP (0 = every frame, for datasets).
    #[serde(default = "default_cam_record_rate")]
    pub record_rate_hz: f64,
    /// Where `scripts/setup` wrote the decimated render meshes (same file names as the originals).
    #[serde(default = "default_render_meshes_dir")]
    pub render_meshes_dir: PathBuf,
    /// Multisample anti-aliasing samples of the offscreen buffer (0 = off; each doubles the
    /// per-pixel cost on a CPU rasteriser).
    #[serde(default)]
    pub msaa_samples: u32,
}

fn default_render_meshes_dir() -> PathBuf {
    "build/render-meshes/holosoma_g1".into()
}

fn default_camera_names() -> Vec<String> {
    vec!["cam_left".into(), "cam_right".into()]
}
fn default_mount_body() -> String {
    "torso_link".into()
}
fn default_mount_pos() -> [f64; 3] {
    [0.08, 0.0, 0.45]
}
fn default_pitch() -> f64 {
    40.0
}
fn default_baseline() -> f64 {
    0.06
}
fn default_fovy() -> f64 {
    70.0
}
fn default_width() -> u32 {
    320
}
fn default_height() -> u32 {
    240
}
fn default_cam_rate() -> f64 {
    25.0
}
fn default_cam_record_rate() -> f64 {
    5.0
}

/// `[scene]`: an environment MJCF (tables, objects) the sim composes with the robot's MJCF, the
/// seeded randomization of its initial poses, and which bodies and contact pairs the sim publishes on
/// `<run>/sim/objects`. Body names are checked against the composed model by the sim.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    /// The scene MJCF (environment only: `config/scenes/NAME/scene.xml`).
    pub file: PathBuf,
    /// Seed of the initial-pose randomization (`--set scene.seed=N`): same seed, same poses.
    #[serde(default)]
    pub seed: u64,
    /// Per body: uniform offsets added to the MJCF pose at start and at every reset. Free bodies
    /// move through their free joint, static bodies (children of the world without joints) through
    /// the model's body pose.
    #[serde(default)]
    pub randomize: std::collections::BTreeMap<String, PoseRange>,
    /// Bodies whose poses are published (at most `shared_types::MAX_OBJECTS`).
    #[serde(default)]
    pub tracked_bodies: Vec<String>,
    /// Pairs whose summed contact normal force is published (at most
    /// `shared_types::MAX_CONTACT_PAIRS`). Each side is a body name, or the name of a geom of the
    /// world body (e.g. the robot scene's `floor` plane).
    #[serde(default)]
    pub contact_pairs: Vec<[String; 2]>,
}

/// Uniform ranges `[lo, hi]` of a body's pose offsets (world frame).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseRange {
    /// Offset along world x, m.
    #[serde(default)]
    pub x_m: [f64; 2],
    /// Offset along world y, m.
    #[serde(default)]
    pub y_m: [f64; 2],
    /// Rotation about the world z axis through the body origin, deg.
    #[serde(default)]
    pub yaw_deg: [f64; 2],
}

impl SceneConfig {
    /// Value checks that need no model (names are checked by the sim against the model).
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let bad = |key: String, message: String| bad(path, key, message);
        if self.tracked_bodies.len() > shared_types::MAX_OBJECTS {
            return Err(bad(
                "scene.tracked_bodies".into(),
                format!("at most {} bodies, found {}", shared_types::MAX_OBJECTS, self.tracked_bodies.len()),
            ));
        }
        if self.contact_pairs.len() > shared_types::MAX_CONTACT_PAIRS {
            return Err(bad(
                "scene.contact_pairs".into(),
                format!("at most {} pairs, found {}", shared_types::MAX_CONTACT_PAIRS, self.contact_pairs.len()),
            ));
        }
        let names = self
            .tracked_bodies
            .iter()
            .map(|n| ("scene.tracked_bodies", n))
            .chain(self.contact_pairs.iter().flatten().map(|n| ("scene.contact_pairs", n)));
        for (key, n) in names {
            if n.is_empty() || n.len() >= shared_types::OBJECT_NAME_BYTES {
                return Err(bad(key.into(), format!("body name '{n}' must have 1..{} bytes", shared_types::OBJECT_NAME_BYTES - 1)));
            }
        }
        for (i, b) in self.tracked_bodies.iter().enumerate() {
            if self.tracked_bodies[..i].contains(b) {
                return Err(bad("scene.tracked_bodies".into(), format!("'{b}' is listed twice")));
            }
        }
        for (body, r) in &self.randomize {
            for (k, v) in [("x_m", r.x_m), ("y_m", r.y_m), ("yaw_deg", r.yaw_deg)] {
                if !(v[0].is_finite() && v[1].is_finite() && v[0] <= v[1]) {
                    return Err(bad(
                        format!("scene.randomize.{body}.{k}"),
                        format!("must be a finite range [lo, hi] with lo ≤ hi, found {v:?}"),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// `[sim]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Robot file (`config/robots/*.toml`).
    pub robot: PathBuf,
    /// Scene MJCF; default: the robot file's `mjcf`.
    #[serde(default)]
    pub mjcf: Option<PathBuf>,
    /// Physics timestep, s (overrides the MJCF's `<option timestep>`).
    pub timestep_s: f64,
    /// Initial joint positions in robot order, rad; default: the robot file's `default_q_rad`, else
    /// the MJCF's qpos0 (or its `home` keyframe when `init_keyframe` names one).
    #[serde(default)]
    pub init_q_rad: Option<Vec<f64>>,
    /// Initial pelvis height, m; default: the MJCF's.
    #[serde(default)]
    pub init_base_z_m: Option<f64>,
    /// Keyframe to start from.
    #[serde(default)]
    pub init_keyframe: Option<String>,
    /// Pelvis below this height counts as a fall, m.
    #[serde(default = "default_fall_z")]
    pub fall_z_m: f64,
    /// Realtime: run the physics loop SCHED_FIFO where permitted (after loading, so a restarting
    /// sim's start-up does not compete with the running processes at real-time priority).
    #[serde(default = "yes")]
    pub sched_fifo: bool,
    /// Realtime: SCHED_FIFO priority of the physics loop (below the PD's).
    #[serde(default = "default_sim_prio")]
    pub priority: i32,
    /// Realtime: once no fresh motor command came for this long (e.g. the PD crashed), the sim does
    /// what the G1's motor drivers do with the last LowCmd: τ = kp·(q* − q) + kd·(dq* − dq) on the
    /// current state with the last command's targets and gains, instead of a frozen torque. ms.
    #[serde(default = "default_stale_cmd")]
    pub stale_command_ms: f64,
    /// Realtime: pin to this CPU.
    #[serde(default)]
    pub cpu: Option<usize>,
    /// A hoist (elastic band) holding the robot, as a real robot hangs in one while `passive` and during the
    /// soft start; none when absent.
    #[serde(default)]
    pub hoist: Option<HoistConfig>,
}

/// `[sim.hoist]`: an elastic band like unitree_mujoco's, from a point above the base to the torso.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoistConfig {
    /// Stiffness, N/m (unitree_mujoco: 200).
    #[serde(default = "default_hoist_k")]
    pub stiffness_n_m: f64,
    /// Damping along the band, N·s/m (unitree_mujoco: 100).
    #[serde(default = "default_hoist_c")]
    pub damping_n_s_m: f64,
    /// Anchor height above the base, m; the rest length is chosen so that the band carries the robot's
    /// whole weight with the base where it was when the band was engaged.
    #[serde(default = "default_hoist_height")]
    pub anchor_height_m: f64,
    /// Let go this long after the start (sim time), s; unset: only on `scripts/ctl hoist release`.
    #[serde(default)]
    pub release_after_s: Option<f64>,
    /// Engage again at this sim time (over the base where it is then), s: the robot back in its hoist, as
    /// before a `stand` or `damp` on a real robot; unset: only on `scripts/ctl hoist engage`.
    #[serde(default)]
    pub engage_at_s: Option<f64>,
}

fn default_hoist_k() -> f64 {
    200.0
}
fn default_hoist_c() -> f64 {
    100.0
}
fn default_hoist_height() -> f64 {
    3.0
}

impl Default for HoistConfig {
    fn default() -> Self {
        Self {
            stiffness_n_m: default_hoist_k(),
            damping_n_s_m: default_hoist_c(),
            anchor_height_m: default_hoist_height(),
            release_after_s: None,
            engage_at_s: None,
        }
    }
}

impl HoistConfig {
    /// Values that parse but make no sense.
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let bad = |key: &str, message: String| ConfigError::Invalid { path: path.into(), key: format!("sim.hoist.{key}"), message };
        for (k, v) in [("stiffness_n_m", self.stiffness_n_m), ("anchor_height_m", self.anchor_height_m)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(k, format!("must be a positive number, found {v}")));
            }
        }
        if !(self.damping_n_s_m.is_finite() && self.damping_n_s_m >= 0.0) {
            return Err(bad("damping_n_s_m", format!("must be ≥ 0, found {}", self.damping_n_s_m)));
        }
        for (k, v) in [("release_after_s", self.release_after_s), ("engage_at_s", self.engage_at_s)] {
            if let Some(t) = v {
                if !(t.is_finite() && t >= 0.0) {
                    return Err(bad(k, format!("must be ≥ 0 s, found {t}")));
                }
            }
        }
        Ok(())
    }
}

fn default_sim_prio() -> i32 {
    70
}

fn default_stale_cmd() -> f64 {
    10.0
}

fn default_fall_z() -> f64 {
    0.5
}
/// `[recorder]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecorderConfig {
    /// Record `/pd/torques` every this many PD commands (1 = every one).
    #[serde(default = "one")]
    pub torques_every: u32,
    /// Record `/sim/base_pose` every this many physics steps.
    #[serde(default = "one")]
    pub base_pose_every: u32,
    /// Record `/robot/joint_states` every this many physics steps; 0 = at policy ticks.
    #[serde(default)]
    pub joint_states_every: u32,
    /// Flush the file at least this often, ms.
    #[serde(default = "default_flush")]
    pub flush_ms: u64,
    /// Write `/tf` (every body's pose at policy ticks) and `/scene/meshes` (the bodies' visual geoms with
    /// the decimated meshes, once) so Foxglove's 3D panel shows the robot (MuJoCo pipelines).
    #[serde(default = "yes")]
    pub scene_meshes: bool,
    /// Where `scripts/setup` wrote the decimated meshes `/scene/meshes` embeds (same file names as the originals).
    #[serde(default = "default_render_meshes_dir")]
    pub render_meshes_dir: PathBuf,
}

fn default_flush() -> u64 {
    500
}

impl Default for RecorderConfig {
    fn default() -> Self {
        Self {
            torques_every: 1,
            base_pose_every: 1,
            joint_states_every: 0,
            flush_ms: default_flush(),
            scene_meshes: true,
            render_meshes_dir: default_render_meshes_dir(),
        }
    }
}

fn bad(path: &Path, key: impl Into<String>, message: String) -> ConfigError {
    ConfigError::Invalid { path: path.into(), key: key.into(), message }
}

impl SimConfig {
    /// Value checks of `[sim]`.
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        if !(self.timestep_s > 0.0 && self.timestep_s < 0.1) {
            return Err(bad(path, "sim.timestep_s", format!("must be in (0, 0.1) s, found {}", self.timestep_s)));
        }
        if let Some(h) = &self.hoist {
            h.validate(path)?;
        }
        Ok(())
    }

    /// Physics rate, Hz.
    pub fn physics_rate_hz(&self) -> f64 {
        1.0 / self.timestep_s
    }
}

impl CamerasConfig {
    /// Value checks of `[cameras]`; frames cannot come faster than the physics steps (`physics_rate_hz`).
    pub fn validate(&self, path: &Path, physics_rate_hz: f64) -> Result<(), ConfigError> {
        if self.names.len() != 2 {
            return Err(bad(path, "cameras.names", format!("must name exactly 2 cameras (left, right), found {}", self.names.len())));
        }
        if self.width_px == 0 || self.height_px == 0 || self.width_px > 4096 || self.height_px > 4096 {
            return Err(bad(
                path,
                "cameras.width_px",
                format!("frame size must be 1..=4096 px per side, found {}×{}", self.width_px, self.height_px),
            ));
        }
        if !(self.rate_hz > 0.0 && self.rate_hz <= physics_rate_hz + 1e-9) {
            return Err(bad(path, "cameras.rate_hz", format!("must be in (0, physics rate {physics_rate_hz} Hz], found {}", self.rate_hz)));
        }
        if !(self.record_rate_hz >= 0.0 && self.record_rate_hz.is_finite()) {
            return Err(bad(path, "cameras.record_rate_hz", format!("must be ≥ 0 (0 = every frame), found {}", self.record_rate_hz)));
        }
        if !(self.fovy_deg > 1.0 && self.fovy_deg < 179.0) {
            return Err(bad(path, "cameras.fovy_deg", format!("must be in (1, 179) deg, found {}", self.fovy_deg)));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cameras(extra: &str) -> CamerasConfig {
        toml::from_str(extra).expect("a [cameras] table")
    }

    #[test]
    fn cameras_cannot_render_faster_than_the_physics_steps() {
        cameras("rate_hz = 500.0").validate(Path::new("x.toml"), 500.0).expect("at the physics rate");
        let e = cameras("rate_hz = 501.0").validate(Path::new("x.toml"), 500.0).expect_err("faster than physics").to_string();
        assert!(e.contains("cameras.rate_hz") && e.contains("500 Hz"), "{e}");
        let e = cameras("names = [\"only\"]").validate(Path::new("x.toml"), 500.0).expect_err("one camera").to_string();
        assert!(e.contains("cameras.names") && e.contains("found 1"), "{e}");
    }

    #[test]
    fn a_scene_names_the_key_of_a_bad_range_and_a_twice_tracked_body() {
        let s: SceneConfig = toml::from_str("file = \"s.xml\"\ntracked_bodies = [\"bag\", \"bag\"]").expect("a [scene] table");
        let e = s.validate(Path::new("x.toml")).expect_err("listed twice").to_string();
        assert!(e.contains("scene.tracked_bodies") && e.contains("'bag'"), "{e}");
        let s: SceneConfig = toml::from_str("file = \"s.xml\"\n[randomize.bag]\nx_m = [0.1, -0.1]").expect("a [scene] table");
        let e = s.validate(Path::new("x.toml")).expect_err("lo > hi").to_string();
        assert!(e.contains("scene.randomize.bag.x_m"), "{e}");
    }
}
