//! The pipeline file (`config/pipelines/NAME.toml`) and the robot file (`config/robots/NAME.toml`).
//!
//! Every table rejects unknown keys; errors name the file, the dotted key and what was expected.
//! Relative paths are relative to the repository root (the working directory of `scripts/start`).

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A config error naming the file and the key.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// File.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// TOML syntax error.
    #[error("{path}: TOML syntax error: {message}")]
    Syntax {
        /// File.
        path: PathBuf,
        /// Parser message (with line and column).
        message: String,
    },
    /// Unknown key or wrong type.
    #[error("{path}: key `{key}`: {message}")]
    Schema {
        /// File.
        path: PathBuf,
        /// Dotted key path.
        key: String,
        /// What was wrong and what was expected.
        message: String,
    },
    /// A value that parses but makes no sense.
    #[error("{path}: key `{key}`: {message}")]
    Invalid {
        /// File.
        path: PathBuf,
        /// Dotted key path.
        key: String,
        /// Why.
        message: String,
    },
}

/// Parses TOML text into `T`, reporting the dotted key of a schema error.
pub fn parse_toml<T: serde::de::DeserializeOwned>(path: &Path, text: &str) -> Result<T, ConfigError> {
    let value: toml::Value = toml::from_str(text).map_err(|e| ConfigError::Syntax { path: path.into(), message: e.to_string() })?;
    from_value(path, value)
}

/// Converts a parsed TOML value into `T`, reporting the dotted key of a schema error.
pub fn from_value<T: serde::de::DeserializeOwned>(path: &Path, value: toml::Value) -> Result<T, ConfigError> {
    serde_path_to_error::deserialize(value).map_err(|e| {
        let key = e.path().to_string();
        ConfigError::Schema { path: path.into(), key: if key == "." { "<root>".into() } else { key }, message: e.into_inner().to_string() }
    })
}

/// Reads and parses a TOML file into `T`.
pub fn load_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read { path: path.into(), source })?;
    parse_toml(path, &text)
}

/// How the processes are clocked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The sim advances only when every consumer has answered for the current tick. Deterministic.
    Lockstep,
    /// Paced by the wall clock with absolute deadlines; nobody waits for a slow consumer.
    Realtime,
}

impl Mode {
    /// "lockstep" | "realtime".
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Lockstep => "lockstep",
            Mode::Realtime => "realtime",
        }
    }
}

/// A whole pipeline file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pipeline {
    /// Pipeline name.
    pub name: String,
    /// One line for humans.
    #[serde(default)]
    pub description: String,
    /// Clocking.
    #[serde(default = "default_mode")]
    pub mode: Mode,
    /// Sim seconds to run.
    pub duration_s: f64,
    /// Simulator.
    pub sim: SimConfig,
    /// PD controller.
    pub pd: PdConfig,
    /// Tracking policy.
    pub tracker: TrackerConfig,
    /// Velocity command schedule.
    #[serde(default)]
    pub command: CommandConfig,
    /// Recorder (used when recording).
    #[serde(default)]
    pub recorder: RecorderConfig,
    /// Process management.
    #[serde(default)]
    pub supervisor: SupervisorConfig,
    /// Head cameras rendered by the sim (none when absent).
    #[serde(default)]
    pub cameras: Option<CamerasConfig>,
    /// Task scene composed with the robot by the sim: objects, seeded randomization, published
    /// object states (none when absent).
    #[serde(default)]
    pub scene: Option<SceneConfig>,
    /// Skill layer (no `hit` process when absent).
    #[serde(default)]
    pub hit: Option<HitConfig>,
    /// The top layer: planner, monitor and skill selector hosted by the supervisor (none when absent).
    #[serde(default)]
    pub task: Option<TaskConfig>,
    /// Which implementation the `[hit]` skills use (`--set skills.backend=hit`); the supervisor resolves it.
    #[serde(default)]
    pub skills: Option<SkillsSelect>,
}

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
        let bad = |key: String, message: String| ConfigError::Invalid { path: path.into(), key, message };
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

/// How consecutive action chunks are executed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChunkMode {
    /// Play each chunk to its end, then the next (the seed paper).
    OpenLoop,
    /// ACT temporal ensemble: per output step, the weighted mean of every prediction made for it.
    TemporalEnsemble,
    /// Crossfade from the old chunk to a new one over `blend_steps`.
    Blend,
}

/// One skill: a name and either an ONNX model whose metadata carries its contract (`backend =
/// "onnx"`, the default) or a scripted expert (`backend = "scripted"`, `script = "pick"`, its
/// parameters in `params`; see services/mid/hit/README.md).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SkillConfig {
    /// Skill name (the planner's `skill_name`).
    pub name: String,
    /// ONNX model (contract in its metadata; see services/mid/hit/README.md); `onnx` backend only.
    #[serde(default)]
    pub model: Option<PathBuf>,
    /// Where the chunks come from.
    #[serde(default)]
    pub backend: SkillBackend,
    /// `scripted` backend: which script (`push`, `pick`, `place`).
    #[serde(default)]
    pub script: Option<String>,
    /// `scripted` backend: the script's parameters (name → number; the script refuses names it
    /// does not know, listing those it does).
    #[serde(default)]
    pub params: std::collections::BTreeMap<String, f64>,
    /// Any backend: arm kp while the skill is active, N·m/rad — 7 values (shoulder pitch,
    /// roll, yaw, elbow, wrist roll, pitch, yaw; both arms) or 14 (left then right); none: the
    /// locomotion policy's.
    #[serde(default)]
    pub arm_kp_nm_rad: Option<Vec<f64>>,
    /// Any backend: arm kd while the skill is active, N·m·s/rad (as `arm_kp_nm_rad`).
    #[serde(default)]
    pub arm_kd_nm_s_rad: Option<Vec<f64>>,
}

/// Skill backend.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SkillBackend {
    /// An ONNX HIT model.
    #[default]
    Onnx,
    /// A scripted expert on the sim's privileged object poses (services/mid/hit/src/scripted.rs).
    Scripted,
}

/// `[hit]`: the skill layer.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HitConfig {
    /// Skills loaded at start.
    pub skills: Vec<SkillConfig>,
    /// Skill active at start (none: q_ref holds the start pose until the supervisor picks one).
    #[serde(default)]
    pub active: Option<String>,
    /// Chunk execution.
    #[serde(default = "default_chunk_mode")]
    pub mode: ChunkMode,
    /// `temporal_ensemble`: weights exp(−k·i), i = 0 the oldest prediction.
    #[serde(default = "default_ensemble_k")]
    pub ensemble_k: f64,
    /// `blend`: output steps over which a new chunk fades in.
    #[serde(default = "default_blend_steps")]
    pub blend_steps: u32,
    /// Skill switch: output steps over which q_ref moves from where it is to the new skill's.
    #[serde(default = "default_switch_steps")]
    pub switch_blend_steps: u32,
    /// ONNX Runtime intra-op threads of the inference thread.
    #[serde(default = "one")]
    pub intra_threads: u32,
    /// Realtime: pin the 25 Hz output loop to this CPU.
    #[serde(default)]
    pub cpu: Option<usize>,
    /// Realtime: SCHED_FIFO for the 25 Hz output loop (the inference thread stays normal priority).
    #[serde(default = "yes")]
    pub sched_fifo: bool,
    /// Realtime: its priority.
    #[serde(default = "default_hit_prio")]
    pub priority: i32,
    /// Skill switches by sim time without a task layer, `[[t_s, "skill" | "none"], …]` (demos and
    /// tests: e.g. pick, then place); each applies at the first 25 Hz step after `t_s`.
    #[serde(default)]
    pub sequence: Vec<(f64, String)>,
}

fn default_chunk_mode() -> ChunkMode {
    ChunkMode::OpenLoop
}
fn default_ensemble_k() -> f64 {
    0.01
}
fn default_blend_steps() -> u32 {
    10
}
fn default_switch_steps() -> u32 {
    10
}
fn default_hit_prio() -> i32 {
    55
}

fn default_mode() -> Mode {
    Mode::Lockstep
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
}

fn default_sim_prio() -> i32 {
    70
}

fn default_tracker_prio() -> i32 {
    60
}

fn default_stale_cmd() -> f64 {
    10.0
}

fn default_fall_z() -> f64 {
    0.5
}

/// `[pd]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PdConfig {
    /// Physics steps per PD tick (1 = PD at every physics step).
    #[serde(default = "one")]
    pub decimation: u32,
    /// Start-up ramp from the measured pose to the first targets, s (Unitree deploy: 2 s on hardware; 0 in sim).
    #[serde(default)]
    pub start_ramp_s: f64,
    /// Watchdog.
    #[serde(default)]
    pub watchdog: WatchdogConfig,
    /// Lockstep: how long to wait for a missing tracker answer before treating the targets as stale, ms (wall).
    #[serde(default = "default_lockstep_wait")]
    pub lockstep_wait_ms: u64,
    /// Realtime: SCHED_FIFO where permitted.
    #[serde(default = "yes")]
    pub sched_fifo: bool,
    /// Realtime: SCHED_FIFO priority.
    #[serde(default = "default_prio")]
    pub priority: i32,
    /// Realtime: pin to this CPU.
    #[serde(default)]
    pub cpu: Option<usize>,
    /// Realtime: hold `/dev/cpu_dma_latency` at 0 while running (where permitted).
    #[serde(default = "yes")]
    pub cpu_dma_latency_zero: bool,
    /// Publish a status message every this many ticks (and on every stage change).
    #[serde(default = "default_status_every")]
    pub status_every: u32,
}

fn one() -> u32 {
    1
}
fn yes() -> bool {
    true
}
fn default_prio() -> i32 {
    80
}
fn default_lockstep_wait() -> u64 {
    2000
}
fn default_status_every() -> u32 {
    20
}

/// `[pd.watchdog]`: the two stages.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WatchdogConfig {
    /// Targets older than this → hold the last good targets, ms.
    #[serde(default = "default_hold")]
    pub hold_ms: f64,
    /// Targets older than this → damping (kp 0, kd `damp_kd`), ms.
    #[serde(default = "default_damp")]
    pub damp_ms: f64,
    /// Damping gain, N·m·s/rad (Unitree deploy: 8).
    #[serde(default = "default_damp_kd")]
    pub damp_kd_nm_s_rad: f64,
    /// Ramp from the held/damping command back to fresh targets, ms.
    #[serde(default = "default_ramp")]
    pub ramp_ms: f64,
}

fn default_hold() -> f64 {
    50.0
}
fn default_damp() -> f64 {
    1500.0
}
fn default_damp_kd() -> f64 {
    8.0
}
fn default_ramp() -> f64 {
    200.0
}

impl Default for WatchdogConfig {
    fn default() -> Self {
        Self { hold_ms: default_hold(), damp_ms: default_damp(), damp_kd_nm_s_rad: default_damp_kd(), ramp_ms: default_ramp() }
    }
}

/// `[tracker]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackerConfig {
    /// Policy spec (`config/policies/*.toml`).
    pub policy: PathBuf,
    /// Physics steps per policy tick.
    pub decimation: u32,
    /// Run the policy on the very first state (step 0). When false, the first targets are the
    /// policy's default pose (zero action) and the policy first runs at step `decimation`, as
    /// unitree_rl_gym's deploy loop does.
    #[serde(default = "yes")]
    pub run_at_start: bool,
    /// Override the ONNX file of the policy spec.
    #[serde(default)]
    pub model: Option<PathBuf>,
    /// Realtime: pin to this CPU.
    #[serde(default)]
    pub cpu: Option<usize>,
    /// Realtime: run the policy loop SCHED_FIFO where permitted. Set after the model is loaded and
    /// warmed up, so a swapped-in instance loads at normal priority and the running one (already
    /// real-time) keeps its 50 Hz while the new one starts.
    #[serde(default = "yes")]
    pub sched_fifo: bool,
    /// Realtime: SCHED_FIFO priority of the policy loop (below the sim's and the PD's).
    #[serde(default = "default_tracker_prio")]
    pub priority: i32,
    /// Joints (robot names) whose targets come from an external motion goal instead of the policy
    /// (decoupled upper body).
    #[serde(default)]
    pub external_joints: Vec<String>,
    /// Where the velocity command comes from: `schedule` (`[command] schedule`, the default) or
    /// `skill` (the skill layer's q_ref `MotionGoal` vx/vy/yaw rate; zero until its first q_ref).
    /// `SET_COMMAND` overrides either. The policy spec's `[command] clamp` applies to both.
    #[serde(default)]
    pub command_source: CommandSource,
    /// For `external_joints`, give the policy its own last target as `dof_pos` and zero `dof_vel`
    /// instead of the measured arm (default false: measured). Arms held far from the policy's
    /// default pose are out of its training distribution; with this they look nominal to it and
    /// their load is a disturbance it balances against.
    #[serde(default)]
    pub external_obs_nominal: bool,
}

/// `tracker.command_source`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CommandSource {
    /// `[command] schedule`.
    #[default]
    Schedule,
    /// The skill layer's q_ref (`/hit/q_ref` MotionGoal vx_m_s, vy_m_s, yaw_rate_rad_s).
    Skill,
}

/// `[command]`: the velocity command.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandConfig {
    /// `[t_s, vx_m_s, vy_m_s, yaw_rate_rad_s]` rows, sorted by time; after the last row its command holds.
    #[serde(default)]
    pub schedule: Vec<[f64; 4]>,
}

impl CommandConfig {
    /// The command at sim time `t_s` (zero before the first row).
    pub fn at(&self, t_s: f64) -> [f64; 3] {
        let mut out = [0.0; 3];
        for row in &self.schedule {
            if row[0] <= t_s + 1e-12 {
                out = [row[1], row[2], row[3]];
            } else {
                break;
            }
        }
        out
    }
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
}

fn default_flush() -> u64 {
    500
}

impl Default for RecorderConfig {
    fn default() -> Self {
        Self { torques_every: 1, base_pose_every: 1, joint_states_every: 0, flush_ms: default_flush() }
    }
}

/// `[supervisor]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupervisorConfig {
    /// Start order (the recorder is added first when recording).
    #[serde(default = "default_order")]
    pub start_order: Vec<String>,
    /// Seconds to wait for every service to be ready.
    #[serde(default = "default_ready")]
    pub ready_timeout_s: f64,
    /// Restarts per service before it is given up.
    #[serde(default = "default_max_restarts")]
    pub max_restarts: u32,
    /// Delay before restarting a crashed service that had been running for more than 10 s, ms.
    #[serde(default)]
    pub first_restart_delay_ms: u64,
    /// Restart delay of a service that crashes again within 10 s of its start, ms (doubles per crash
    /// in a row, up to `restart_backoff_max_ms`).
    #[serde(default = "default_backoff")]
    pub restart_backoff_ms: u64,
    /// Largest restart delay, ms.
    #[serde(default = "default_backoff_max")]
    pub restart_backoff_max_ms: u64,
    /// Per-service binary overrides (service name → executable), e.g. for `scripts/ctl swap tracker
    /// --set supervisor.binaries.tracker="/opt/rt-tracker-v2"`. Default: `rt-<service>` beside the supervisor.
    #[serde(default)]
    pub binaries: std::collections::BTreeMap<String, PathBuf>,
}

fn default_order() -> Vec<String> {
    vec!["sim".into(), "pd".into(), "tracker".into()]
}
fn default_ready() -> f64 {
    60.0
}
fn default_max_restarts() -> u32 {
    5
}
fn default_backoff() -> u64 {
    50
}
fn default_backoff_max() -> u64 {
    2000
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            start_order: default_order(),
            ready_timeout_s: default_ready(),
            max_restarts: default_max_restarts(),
            first_restart_delay_ms: 0,
            restart_backoff_ms: default_backoff(),
            restart_backoff_max_ms: default_backoff_max(),
            binaries: Default::default(),
        }
    }
}

/// A robot file: which MJCF, which joints in which order, where the IMU is.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// Robot name.
    pub name: String,
    /// MJCF (with a floor) to load.
    pub mjcf: PathBuf,
    /// Expected actuated joints (MJCF joint names) in robot order; the sim refuses a model whose
    /// actuators drive other joints or another order.
    pub joints: Vec<String>,
    /// Floating-base body.
    #[serde(default = "default_base")]
    pub base_body: String,
    /// Torso body (secondary IMU).
    #[serde(default)]
    pub torso_body: Option<String>,
    /// Pelvis IMU sensors (framequat, gyro, accelerometer names); absent → from the free joint.
    #[serde(default)]
    pub imu_quat_sensor: Option<String>,
    /// Gyro sensor.
    #[serde(default)]
    pub imu_gyro_sensor: Option<String>,
    /// Accelerometer sensor.
    #[serde(default)]
    pub imu_accel_sensor: Option<String>,
    /// Per-joint torque limits that lower the MJCF's, N·m (a value above the MJCF's is an error).
    #[serde(default)]
    pub torque_limits_nm: std::collections::BTreeMap<String, f64>,
    /// The robot's default joint pose in robot order, rad (one value per `joints` entry): where the
    /// sim starts unless a pipeline's `sim.init_q_rad` overrides it; absent → the MJCF's qpos0/keyframe.
    #[serde(default)]
    pub default_q_rad: Option<Vec<f64>>,
}

fn default_base() -> String {
    "pelvis".into()
}

/// `[skills]`: `backend = "scripted"` keeps `[hit] skills` as written; `backend = "hit"` makes every
/// skill the HIT model `<hit_models_dir>/<name>.onnx` (trained from demonstrations by
/// scripts/hit/train_skills.py), resolved before any service starts.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SkillsSelect {
    /// `scripted` | `hit`.
    #[serde(default = "default_skills_backend")]
    pub backend: String,
    /// Folder of the learned skills.
    #[serde(default = "default_hit_models_dir")]
    pub hit_models_dir: PathBuf,
}

fn default_skills_backend() -> String {
    "scripted".into()
}
fn default_hit_models_dir() -> PathBuf {
    "build/hit/skills".into()
}

/// `[task]`: the top layer (services/top/vlm, hosted by the supervisor). The VLM backends' settings come from
/// `vlm_config`; the keys here override the few a pipeline or `--set` changes per run.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    /// The task sentence (`scripts/start … --task TEXT` sets it).
    #[serde(default)]
    pub sentence: String,
    /// VLM settings file (backends, HTTP, monitor sampling).
    #[serde(default = "default_vlm_config")]
    pub vlm_config: PathBuf,
    /// Skill library; none: the one `vlm_config` names.
    #[serde(default)]
    pub library: Option<PathBuf>,
    /// Scene facts for the oracle planner (TOML: types, init, goal).
    #[serde(default)]
    pub facts: Option<PathBuf>,
    /// `openai` | `gemini` | `oracle`; none: `vlm_config`'s.
    #[serde(default)]
    pub planner_backend: Option<String>,
    /// `openai` | `gemini` | `oracle`; none: `vlm_config`'s.
    #[serde(default)]
    pub monitor_backend: Option<String>,
    /// Overrides of `vlm_config`'s `[openai] base_url` / `[gemini] base_url` / models.
    #[serde(default)]
    pub openai_base_url: Option<String>,
    #[serde(default)]
    pub gemini_base_url: Option<String>,
    #[serde(default)]
    pub openai_model: Option<String>,
    #[serde(default)]
    pub gemini_model: Option<String>,
    /// Monitor checks per second of sim time (lockstep) or wall time (realtime); none: `vlm_config`'s.
    #[serde(default)]
    pub monitor_rate_hz: Option<f64>,
    /// Consecutive `completed` verdicts a step needs; none: `vlm_config`'s.
    #[serde(default)]
    pub confirmations: Option<u32>,
    /// A step without a confirmed `completed` within this time has failed; none: `vlm_config`'s.
    #[serde(default)]
    pub step_timeout_s: Option<f64>,
    /// New plans after a failed step or a timeout (the first plan not counted).
    #[serde(default = "default_max_replans")]
    pub max_replans: u32,
    /// Act on the monitor's `failed` verdict and on timeouts by replanning (false: the paper's
    /// completed / in_progress monitor, a timeout ends the task).
    #[serde(default = "yes")]
    pub use_failed_verdict: bool,
    /// Camera the planner and monitor look through (0 = left).
    #[serde(default)]
    pub camera: u32,
    /// Sim time the robot stands before the scene image is taken and the planner asked.
    #[serde(default = "default_task_start")]
    pub start_after_s: f64,
    /// Sim time the run goes on after the task ended (the outcome settles), then it stops.
    #[serde(default = "default_task_linger")]
    pub linger_s: f64,
    /// Plan skill name → the skill layer's skill (`[hit] skills` name); identity for names not listed.
    #[serde(default)]
    pub skill_map: std::collections::BTreeMap<String, String>,
    /// Named conditions over the sim's privileged object states (services/top/vlm/src/checks.rs).
    #[serde(default)]
    pub conditions: std::collections::BTreeMap<String, Vec<String>>,
    /// Per skill: conditions that all hold when it is done (ground truth, the oracle monitor).
    #[serde(default)]
    pub done_when: std::collections::BTreeMap<String, Vec<String>>,
    /// Per skill: conditions any of which means it failed.
    #[serde(default)]
    pub failed_when: std::collections::BTreeMap<String, Vec<String>>,
    /// Symbolic atom (`holding(bag)`) → condition: the state the oracle planner replans from.
    #[serde(default)]
    pub atoms: std::collections::BTreeMap<String, String>,
    /// Conditions that all hold when the task has succeeded (ground truth); empty: every step completed.
    #[serde(default)]
    pub goal: Vec<String>,
    /// Noisy oracle monitor: probability per check that an `in_progress` answer is replaced by a
    /// premature `completed` (the paper's most dangerous monitor failure).
    #[serde(default)]
    pub oracle_premature_rate: f64,
    /// Seed of the noisy oracle.
    #[serde(default)]
    pub seed: u64,
}

fn default_vlm_config() -> PathBuf {
    "config/vlm.toml".into()
}
fn default_max_replans() -> u32 {
    2
}
fn default_task_start() -> f64 {
    1.0
}
fn default_task_linger() -> f64 {
    1.0
}

impl Pipeline {
    /// Loads a pipeline file and checks values that parse but make no sense.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let p: Pipeline = load_toml(path)?;
        p.validate(path)?;
        Ok(p)
    }

    /// Value checks.
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let bad = |key: &str, message: String| ConfigError::Invalid { path: path.into(), key: key.into(), message };
        if !(self.duration_s > 0.0 && self.duration_s.is_finite()) {
            return Err(bad("duration_s", format!("must be a positive number of seconds, found {}", self.duration_s)));
        }
        if !(self.sim.timestep_s > 0.0 && self.sim.timestep_s < 0.1) {
            return Err(bad("sim.timestep_s", format!("must be in (0, 0.1) s, found {}", self.sim.timestep_s)));
        }
        if self.pd.decimation == 0 {
            return Err(bad("pd.decimation", "must be ≥ 1".into()));
        }
        if self.tracker.decimation == 0 || self.tracker.decimation % self.pd.decimation != 0 {
            return Err(bad(
                "tracker.decimation",
                format!("must be a positive multiple of pd.decimation ({}), found {}", self.pd.decimation, self.tracker.decimation),
            ));
        }
        let w = &self.pd.watchdog;
        if !(w.hold_ms > 0.0 && w.damp_ms > w.hold_ms) {
            return Err(bad("pd.watchdog.damp_ms", format!("must exceed pd.watchdog.hold_ms ({} ms), found {} ms", w.hold_ms, w.damp_ms)));
        }
        if let Some(sc) = &self.scene {
            sc.validate(path)?;
        }
        let mut last = f64::NEG_INFINITY;
        for (i, row) in self.command.schedule.iter().enumerate() {
            if row.iter().any(|v| !v.is_finite()) || row[0] < last {
                return Err(bad("command.schedule", format!("row {i} must be finite [t_s, vx, vy, yaw_rate] with t_s non-decreasing")));
            }
            last = row[0];
        }
        if let Some(c) = &self.cameras {
            if c.names.len() != 2 {
                return Err(bad("cameras.names", format!("must name exactly 2 cameras (left, right), found {}", c.names.len())));
            }
            if c.width_px == 0 || c.height_px == 0 || c.width_px > 4096 || c.height_px > 4096 {
                return Err(bad(
                    "cameras.width_px",
                    format!("frame size must be 1..=4096 px per side, found {}×{}", c.width_px, c.height_px),
                ));
            }
            if !(c.rate_hz > 0.0 && c.rate_hz <= 1.0 / self.sim.timestep_s + 1e-9) {
                return Err(bad(
                    "cameras.rate_hz",
                    format!("must be in (0, physics rate {} Hz], found {}", 1.0 / self.sim.timestep_s, c.rate_hz),
                ));
            }
            if !(c.record_rate_hz >= 0.0 && c.record_rate_hz.is_finite()) {
                return Err(bad("cameras.record_rate_hz", format!("must be ≥ 0 (0 = every frame), found {}", c.record_rate_hz)));
            }
            if !(c.fovy_deg > 1.0 && c.fovy_deg < 179.0) {
                return Err(bad("cameras.fovy_deg", format!("must be in (1, 179) deg, found {}", c.fovy_deg)));
            }
        }
        if let Some(t) = &self.task {
            if !(t.start_after_s >= 0.0 && t.start_after_s < self.duration_s) {
                return Err(bad(
                    "task.start_after_s",
                    format!("must be in [0, duration_s = {}) s, found {}", self.duration_s, t.start_after_s),
                ));
            }
            if !(0.0..=1.0).contains(&t.oracle_premature_rate) {
                return Err(bad(
                    "task.oracle_premature_rate",
                    format!("must be a probability in [0, 1], found {}", t.oracle_premature_rate),
                ));
            }
            if t.monitor_rate_hz.is_some_and(|r| !(r > 0.0 && r <= 50.0)) {
                return Err(bad("task.monitor_rate_hz", format!("must be in (0, 50] Hz, found {:?}", t.monitor_rate_hz)));
            }
            for (k, b) in [("task.planner_backend", &t.planner_backend), ("task.monitor_backend", &t.monitor_backend)] {
                if let Some(b) = b {
                    if !["openai", "gemini", "oracle"].contains(&b.as_str()) {
                        return Err(bad(k, format!("unknown backend '{b}' (openai | gemini | oracle)")));
                    }
                }
            }
            if let Some(c) = &self.cameras {
                if t.camera as usize >= c.names.len() {
                    return Err(bad("task.camera", format!("camera {} does not exist ({} cameras)", t.camera, c.names.len())));
                }
            }
        }
        for s in &self.supervisor.start_order {
            if !["sim", "pd", "tracker", "recorder", "hit"].contains(&s.as_str()) {
                return Err(bad("supervisor.start_order", format!("unknown service '{s}' (known: sim, pd, tracker, recorder, hit)")));
            }
        }
        Ok(())
    }

    /// Physics timestep, ns.
    pub fn physics_dt_ns(&self) -> u64 {
        (self.sim.timestep_s * 1e9).round() as u64
    }

    /// The robot file.
    pub fn robot(&self) -> Result<RobotConfig, ConfigError> {
        load_toml(&self.sim.robot)
    }

    /// The scene MJCF.
    pub fn mjcf(&self, robot: &RobotConfig) -> PathBuf {
        self.sim.mjcf.clone().unwrap_or_else(|| robot.mjcf.clone())
    }
}

/// Applies `--set KEY=VALUE` (VALUE as TOML) to a parsed pipeline table. An unknown key is an error:
/// the key's table must exist and the key must be known to the schema (checked when the result is
/// deserialized with `deny_unknown_fields`).
pub fn apply_set(root: &mut toml::Value, assignment: &str) -> Result<(), String> {
    let (key, value) = assignment.split_once('=').ok_or_else(|| format!("--set '{assignment}': expected KEY=VALUE"))?;
    let key = key.trim();
    if key.is_empty() {
        return Err(format!("--set '{assignment}': empty key"));
    }
    // Parse VALUE as a TOML value; a bare word that is not TOML is taken as a string.
    let parsed: toml::Value = match toml::from_str::<toml::Table>(&format!("v = {value}")) {
        Ok(mut t) => t.remove("v").expect("key v"),
        Err(_) => toml::Value::String(value.to_string()),
    };
    let parts: Vec<&str> = key.split('.').collect();
    let mut cur = root;
    for (i, part) in parts.iter().enumerate() {
        let last = i + 1 == parts.len();
        // An array of tables (`[[hit.skills]]`) is indexed by position: `hit.skills.1.params.x=…`.
        if cur.is_array() {
            let arr = cur.as_array_mut().expect("is an array");
            let n = arr.len();
            let idx: usize = part.parse().map_err(|_| {
                format!("--set {key}: '{}' is an array; index it by position (0 … {})", parts[..i].join("."), n.saturating_sub(1))
            })?;
            let slot = arr
                .get_mut(idx)
                .ok_or_else(|| format!("--set {key}: index {idx} is past the end of '{}' ({n} entries)", parts[..i].join(".")))?;
            if last {
                *slot = parsed;
                return Ok(());
            }
            cur = slot;
            continue;
        }
        let table = cur.as_table_mut().ok_or_else(|| format!("--set {key}: '{}' is not a table", parts[..i].join(".")))?;
        if last {
            table.insert((*part).to_string(), parsed);
            return Ok(());
        }
        cur = table.entry((*part).to_string()).or_insert_with(|| toml::Value::Table(Default::default()));
    }
    unreachable!()
}

#[cfg(test)]
mod tests {
    use super::*;

    const MIN: &str = r#"
name = "t"
duration_s = 1.0
[sim]
robot = "r.toml"
timestep_s = 0.002
[pd]
[tracker]
policy = "p.toml"
decimation = 10
"#;

    #[test]
    fn minimal_pipeline_parses_with_defaults() {
        let p: Pipeline = parse_toml(Path::new("x.toml"), MIN).unwrap();
        p.validate(Path::new("x.toml")).unwrap();
        assert_eq!(p.pd.watchdog.hold_ms, 50.0);
        assert_eq!(p.pd.watchdog.damp_ms, 1500.0);
        assert_eq!(p.mode, Mode::Lockstep);
    }

    #[test]
    fn set_indexes_arrays_of_tables() {
        let mut v: toml::Value = toml::from_str("[[s]]\nname = \"a\"\n[[s]]\nname = \"b\"\n").unwrap();
        apply_set(&mut v, "s.1.params.k=2.5").unwrap();
        assert_eq!(v["s"][1]["params"]["k"].as_float(), Some(2.5));
        assert_eq!(v["s"][0].get("params"), None);
        let e = apply_set(&mut v, "s.2.name=\"c\"").unwrap_err();
        assert!(e.contains("index 2") && e.contains("2 entries"), "{e}");
        let e = apply_set(&mut v, "s.x=1").unwrap_err();
        assert!(e.contains("is an array"), "{e}");
    }

    #[test]
    fn unknown_key_names_file_and_key() {
        let text = MIN.replace("[pd]", "[pd]\nwatchdgo = 3");
        let e = parse_toml::<Pipeline>(Path::new("x.toml"), &text).unwrap_err().to_string();
        assert!(e.contains("x.toml") && e.contains("pd") && e.contains("watchdgo"), "{e}");
    }

    #[test]
    fn wrong_type_names_key_and_expected_type() {
        let text = MIN.replace("timestep_s = 0.002", "timestep_s = \"fast\"");
        let e = parse_toml::<Pipeline>(Path::new("x.toml"), &text).unwrap_err().to_string();
        assert!(e.contains("sim.timestep_s") && e.contains("f64"), "{e}");
    }

    #[test]
    fn set_overrides_nested_keys_and_unknown_keys_fail() {
        let mut v: toml::Value = toml::from_str(MIN).unwrap();
        apply_set(&mut v, "pd.watchdog.hold_ms=20").unwrap();
        apply_set(&mut v, "command.schedule=[[0.0, 0.5, 0.0, 0.0]]").unwrap();
        let p: Pipeline = from_value(Path::new("x"), v.clone()).unwrap();
        assert_eq!(p.pd.watchdog.hold_ms, 20.0);
        assert_eq!(p.command.at(3.0), [0.5, 0.0, 0.0]);
        apply_set(&mut v, "pd.watchdog.hold_mss=20").unwrap();
        assert!(from_value::<Pipeline>(Path::new("x"), v).unwrap_err().to_string().contains("hold_mss"));
    }

    #[test]
    fn schedule_holds_last_row() {
        let c = CommandConfig { schedule: vec![[0.0, 0.0, 0.0, 0.0], [5.0, 0.5, 0.0, 0.0]] };
        assert_eq!(c.at(4.99), [0.0; 3]);
        assert_eq!(c.at(5.0), [0.5, 0.0, 0.0]);
        assert_eq!(c.at(100.0), [0.5, 0.0, 0.0]);
    }
}
