//! The pipeline file (`config/pipelines/NAME.toml`): one section per layer, each the layer's own config
//! struct embedded as it is — `[sim]`, `[cameras]`, `[scene]`, `[recorder]` (io layer, `rt-io-config`),
//! `[pd]`, `[tracker]`, `[command]` (low layer, `rt-low-config`), `[hit]`, `[skills]` (mid layer,
//! `rt-mid-config`), `[task]` (top layer, `rt-top-config`) — plus `[supervisor]` (process management,
//! here), the checks that span sections, and `--set`.
//!
//! Every table rejects unknown keys; errors name the file, the dotted key and what was expected.
//! Relative paths are relative to the repository root (the working directory of `scripts/start`).

#![warn(missing_docs)]

pub mod hosts;

use rt_common::config::{load_toml, ConfigError, Mode, RobotConfig};
use rt_io_config::{BridgeConfig, CamerasConfig, DdsConfig, RecorderConfig, SceneConfig, SimConfig, VideoConfig};
use rt_low_config::{CommandConfig, PdConfig, PolicyEntry, SwitchConfig, TrackerConfig};
use rt_mid_config::{HitConfig, SkillsSelect};
use rt_top_config::TaskConfig;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The smallest valid pipeline (every other key has a default): the base of the config tests, and what a
/// new pipeline file must at least say.
pub const MINIMAL_TOML: &str = r#"
name = "minimal"
duration_s = 1.0
[sim]
robot = "r.toml"
timestep_s = 0.002
[pd]
[tracker]
policy = "p.toml"
decimation = 10
"#;

/// The services a pipeline can start.
pub const SERVICES: [&str; 6] = ["sim", "bridge", "pd", "tracker", "recorder", "hit"];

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
    /// Simulator (MuJoCo pipelines); exactly one of `[sim]` and `[bridge]`.
    #[serde(default)]
    pub sim: Option<SimConfig>,
    /// DDS robot bridge in the sim's place (`-dds` pipelines: Unitree's simulator or a real G1).
    #[serde(default)]
    pub bridge: Option<BridgeConfig>,
    /// Where the bridge's DDS traffic is (defaults from the bridge's robot profile).
    #[serde(default)]
    pub dds: Option<DdsConfig>,
    /// PD controller.
    pub pd: PdConfig,
    /// Safety state machine (in the PD).
    #[serde(default)]
    pub fsm: rt_low_config::FsmConfig,
    /// Tracking policy (policy slot 0).
    pub tracker: TrackerConfig,
    /// Further policies (slots 1…), each its own tracker process `tracker-NAME` (README "Several policies in one run").
    #[serde(default)]
    pub policies: Vec<PolicyEntry>,
    /// Switching between the policies and the fallback.
    #[serde(default)]
    pub switch: SwitchConfig,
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
    /// Chase-camera video (`--video FILE.mp4` sets `video.out`; nothing is rendered without it).
    #[serde(default)]
    pub video: VideoConfig,
    /// Skill layer (no `hit` process when absent).
    #[serde(default)]
    pub hit: Option<HitConfig>,
    /// The top layer: planner, monitor and skill selector hosted by the supervisor (none when absent).
    #[serde(default)]
    pub task: Option<TaskConfig>,
    /// Which implementation the `[hit]` skills use (`--set skills.backend=hit`); the supervisor resolves it.
    #[serde(default)]
    pub skills: Option<SkillsSelect>,
    /// The realtime schedule of the processes (README "Realtime schedule").
    #[serde(default)]
    pub schedule: ScheduleConfig,
    /// Two hosts: which services run off the robot and the link between them (README "Two hosts"). Used by
    /// `scripts/start --host robot|offboard`; without `--host` the whole pipeline runs on one host.
    #[serde(default)]
    pub hosts: Option<hosts::Hosts>,
}

/// `[schedule]`: how the realtime processes share time.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleConfig {
    /// `shared` (default): one run epoch from the supervisor's GO; the sim steps on its grid, the PD ticks just
    /// after the state it uses is published and, at policy ticks, just after the tracker's output is expected;
    /// the tracker wakes just before its policy-tick state. `independent`: every process on its own clock from
    /// its own start (the schedule before the shared one; the bench's `pipeline_baseline`).
    #[serde(default)]
    pub mode: ScheduleMode,
    /// The epoch lies this long after GO is sent, ms (time for every process to read GO).
    #[serde(default = "default_lead_ms")]
    pub lead_ms: f64,
    /// A tick is placed this long after the measured (95th percentile) arrival of what it consumes, µs.
    #[serde(default = "default_margin_us")]
    pub margin_us: f64,
    /// Lockstep on a machine with two or more CPUs: the sim alone on the last CPU of the process's affinity
    /// mask, the PD and the trackers on the one before (their waits yield to each other, never to the physics).
    /// false: no pinning. An explicit `sim.cpu` / `pd.cpu` / `tracker.cpu` applies in realtime only.
    #[serde(default = "rt_common::config::yes")]
    pub lockstep_pin: bool,
}

/// Which process asks [`ScheduleConfig::lockstep_cpu`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LockstepRole {
    /// The simulator (the physics).
    Sim,
    /// The PD or a tracker.
    Control,
}

/// `schedule.mode`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScheduleMode {
    /// One run epoch; deadlines placed after their inputs.
    #[default]
    Shared,
    /// Each process on its own clock.
    Independent,
}

fn default_lead_ms() -> f64 {
    30.0
}
fn default_margin_us() -> f64 {
    40.0
}

impl Default for ScheduleConfig {
    fn default() -> Self {
        Self { mode: ScheduleMode::Shared, lead_ms: default_lead_ms(), margin_us: default_margin_us(), lockstep_pin: true }
    }
}

impl ScheduleConfig {
    /// The shared schedule is in force (realtime mode is the caller's to check).
    pub fn shared(&self) -> bool {
        self.mode == ScheduleMode::Shared
    }

    /// The CPU `role` is pinned to in lockstep, out of `allowed` (the affinity mask, increasing): the last for
    /// the sim, the one before for the PD and the trackers; None with fewer than two CPUs or `lockstep_pin` off.
    pub fn lockstep_cpu(&self, role: LockstepRole, allowed: &[usize]) -> Option<usize> {
        if !self.lockstep_pin || allowed.len() < 2 {
            return None;
        }
        let n = allowed.len();
        Some(match role {
            LockstepRole::Sim => allowed[n - 1],
            LockstepRole::Control => allowed[n - 2],
        })
    }

    /// [`margin_us`](Self::margin_us) in ns.
    pub fn margin_ns(&self) -> u64 {
        (self.margin_us.max(0.0) * 1e3) as u64
    }
}

fn default_mode() -> Mode {
    Mode::Lockstep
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
    /// Keyboard input (README "Inputs") when stdin is a terminal: the key map is printed at start and the
    /// terminal is in raw mode until the run ends. false: no keyboard.
    #[serde(default = "rt_common::config::yes")]
    pub keyboard: bool,
    /// Bridge pipelines: Unitree's wireless remote (the `wireless_remote` bytes of each LowState_) as an input
    /// (README "Inputs"; L2+B damps, start soft-starts, A engages, select quits). false: ignored.
    #[serde(default = "rt_common::config::yes")]
    pub remote: bool,
    /// A gamepad through gilrs (README "Inputs"): `auto` (default: the profile in `config/inputs/` that the pad's
    /// name suggests, picked again when a pad is plugged in), `xbox`, `switch`, `playstation` (that profile
    /// whatever the pad), or `off`. No pad connected is fine: the first one plugged in drives.
    #[serde(default = "default_gamepad")]
    pub gamepad: String,
}

/// The values `supervisor.gamepad` takes.
pub const GAMEPAD_CHOICES: [&str; 5] = ["auto", "xbox", "switch", "playstation", "off"];

fn default_gamepad() -> String {
    "auto".into()
}

fn default_order() -> Vec<String> {
    vec!["sim".into(), "pd".into(), "tracker".into()]
}

/// The default start order of a bridge pipeline.
pub fn bridge_start_order() -> Vec<String> {
    vec!["bridge".into(), "pd".into(), "tracker".into()]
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

impl SupervisorConfig {
    /// Value checks of `[supervisor]`.
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        if !GAMEPAD_CHOICES.contains(&self.gamepad.as_str()) {
            return Err(ConfigError::Invalid {
                path: path.into(),
                key: "supervisor.gamepad".into(),
                message: format!("'{}' is not one of {}", self.gamepad, GAMEPAD_CHOICES.join(", ")),
            });
        }
        for s in &self.start_order {
            if !SERVICES.contains(&s.as_str()) {
                return Err(ConfigError::Invalid {
                    path: path.into(),
                    key: "supervisor.start_order".into(),
                    message: format!("unknown service '{s}' (known: {})", SERVICES.join(", ")),
                });
            }
        }
        Ok(())
    }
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
            keyboard: true,
            remote: true,
            gamepad: default_gamepad(),
        }
    }
}
impl Pipeline {
    /// Lockstep only: pins the calling thread (and threads it starts later) to its role's CPU
    /// ([`ScheduleConfig::lockstep_cpu`]); the CPU, or None (realtime, one CPU, `schedule.lockstep_pin` off, or
    /// the pin failed).
    pub fn pin_for_lockstep(&self, role: LockstepRole) -> Option<usize> {
        if self.mode != Mode::Lockstep {
            return None;
        }
        let cpu = self.schedule.lockstep_cpu(role, &rt_common::time::allowed_cpus())?;
        rt_common::time::pin_to_cpu(cpu).then_some(cpu)
    }
}

impl Pipeline {
    /// Loads a pipeline file and checks values that parse but make no sense.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let p: Pipeline = load_toml(path)?;
        p.validate(path)?;
        Ok(p)
    }

    /// Value checks: each section's own, then those that span sections.
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        if !(self.duration_s > 0.0 && self.duration_s.is_finite()) {
            return Err(ConfigError::Invalid {
                path: path.into(),
                key: "duration_s".into(),
                message: format!("must be a positive number of seconds, found {}", self.duration_s),
            });
        }
        self.validate_robot_side(path)?;
        self.pd.validate(path)?;
        self.fsm.validate(path)?;
        self.tracker.validate(path, self.pd.decimation)?;
        self.validate_policies(path)?;
        self.command.validate(path)?;
        if let Some(sc) = &self.scene {
            sc.validate(path)?;
        }
        if let Some(c) = &self.cameras {
            c.validate(path, 1e9 / self.physics_dt_ns() as f64)?;
        }
        self.video.validate(path, 1e9 / self.physics_dt_ns() as f64)?;
        if self.video.out.is_some() && self.sim.is_none() {
            return Err(ConfigError::Invalid {
                path: path.into(),
                key: "video.out".into(),
                message: "--video renders the MuJoCo model: a bridge pipeline ([bridge], no [sim]) has none".into(),
            });
        }
        if let Some(t) = &self.task {
            t.validate(path, self.duration_s, self.cameras.as_ref().map(|c| c.names.len()))?;
        }
        let sc = &self.schedule;
        for (key, v, max) in [("schedule.lead_ms", sc.lead_ms, 1000.0), ("schedule.margin_us", sc.margin_us, 5000.0)] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err(ConfigError::Invalid { path: path.into(), key: key.into(), message: format!("{v} is not in [0, {max}]") });
            }
        }
        if let Some(h) = &self.hosts {
            h.validate(path, self.mode, self.hit.is_some(), self.task.is_some())?;
        }
        self.supervisor.validate(path)
    }

    /// `[[policies]]` and `[switch]`: names well formed and distinct, at most [`shared_types::MAX_POLICIES`], the
    /// fallback and every scripted switch naming one of them.
    fn validate_policies(&self, path: &Path) -> Result<(), ConfigError> {
        let bad = |key: &str, message: String| ConfigError::Invalid { path: path.into(), key: key.into(), message };
        let names = self.policy_names();
        if names.len() > shared_types::MAX_POLICIES {
            return Err(bad("policies", format!("{} policies; a run takes at most {}", names.len(), shared_types::MAX_POLICIES)));
        }
        for (i, n) in names.iter().enumerate() {
            let key = if i == 0 { "tracker.name".to_string() } else { format!("policies[{}].name", i - 1) };
            if n.is_empty() || !n.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_') {
                return Err(bad(&key, format!("\"{n}\": a policy name is lowercase letters, digits and '_'")));
            }
            if names[..i].contains(n) {
                return Err(bad(&key, format!("\"{n}\" names two policies")));
            }
        }
        self.switch.validate(path, &self.pd.watchdog, names.len() > 1)?;
        if let Some(f) = &self.switch.fallback {
            if !names.contains(f) {
                return Err(bad("switch.fallback", format!("\"{f}\" is not one of the run's policies ({})", names.join(", "))));
            }
        }
        for (i, (_, entry)) in self.fsm.script.iter().enumerate() {
            if let Some(n) = rt_low_config::script_switch_target(entry) {
                if !names.iter().any(|m| m == n) {
                    return Err(bad(
                        &format!("fsm.script[{i}]"),
                        format!("switch to \"{n}\": not one of the run's policies ({})", names.join(", ")),
                    ));
                }
            }
            if entry == "fallback" && self.switch.fallback.is_none() {
                return Err(bad(&format!("fsm.script[{i}]"), "\"fallback\" needs [switch] fallback".into()));
            }
        }
        Ok(())
    }

    /// The run's policy names in slot order: `[tracker]`'s, then `[[policies]]`'.
    pub fn policy_names(&self) -> Vec<String> {
        std::iter::once(self.tracker.policy_name()).chain(self.policies.iter().map(|p| p.name.clone())).collect()
    }

    /// The slot of the policy named `name`.
    pub fn policy_slot(&self, name: &str) -> Option<usize> {
        self.policy_names().iter().position(|n| n == name)
    }

    /// The fallback policy's slot.
    pub fn fallback_slot(&self) -> Option<usize> {
        self.switch.fallback.as_deref().and_then(|n| self.policy_slot(n))
    }

    /// The tracker service running policy slot `slot`: `tracker` for slot 0, `tracker-NAME` for the others.
    pub fn tracker_service(&self, slot: usize) -> String {
        match slot {
            0 => "tracker".into(),
            k => format!("tracker-{}", self.policies[k - 1].name),
        }
    }

    /// The policy slot a service name runs (`tracker` → 0, `tracker-NAME` → its slot), None for other services.
    pub fn slot_of_service(&self, service: &str) -> Option<usize> {
        if service == "tracker" {
            return Some(0);
        }
        let name = service.strip_prefix("tracker-")?;
        self.policies.iter().position(|p| p.name == name).map(|k| k + 1)
    }

    /// Slot `slot`'s spec, model override and NaN injection time.
    pub fn policy_of_slot(&self, slot: usize) -> (&Path, Option<&Path>, Option<f64>) {
        match slot {
            0 => (&self.tracker.policy, self.tracker.model.as_deref(), self.tracker.inject_nan_at_s),
            k => {
                let p = &self.policies[k - 1];
                (&p.policy, p.model.as_deref(), p.inject_nan_at_s)
            }
        }
    }

    /// Exactly one of `[sim]` / `[bridge]`; a bridge pipeline is realtime and MuJoCo-only sections are refused.
    fn validate_robot_side(&self, path: &Path) -> Result<(), ConfigError> {
        let bad = |key: &str, message: String| ConfigError::Invalid { path: path.into(), key: key.into(), message };
        match (&self.sim, &self.bridge) {
            (Some(s), None) => {
                if self.dds.is_some() {
                    return Err(bad("dds", "[dds] belongs to bridge pipelines; this one has [sim]".into()));
                }
                if self.pd.output == rt_low_config::PdOutput::MotorPd {
                    return Err(bad(
                        "pd.output",
                        "\"motor_pd\" sends the motor drivers' PD fields: it needs a bridge; MuJoCo's sim applies torques (\"torque\")"
                            .into(),
                    ));
                }
                s.validate(path)
            }
            (None, Some(b)) => {
                b.validate(path)?;
                if self.mode == Mode::Lockstep {
                    return Err(bad(
                        "mode",
                        "lockstep is refused with a bridge: a robot (or Unitree's simulator) keeps its own clock and cannot wait for the runtime; run it realtime (--realtime, mode = \"realtime\")"
                            .into(),
                    ));
                }
                for (key, present) in [
                    ("cameras", self.cameras.is_some()),
                    ("scene", self.scene.is_some()),
                    ("hit", self.hit.is_some()),
                    ("task", self.task.is_some()),
                ] {
                    if present {
                        return Err(bad(
                            key,
                            format!("[{key}] is MuJoCo-only: bridge pipelines drive the PD and tracker (the G1's head camera is one RealSense, not the skills' stereo pair)"),
                        ));
                    }
                }
                if self.supervisor.start_order.iter().any(|s| s == "sim") {
                    return Err(bad("supervisor.start_order", "a bridge pipeline starts 'bridge', not 'sim'".into()));
                }
                Ok(())
            }
            (Some(_), Some(_)) => Err(bad("bridge", "a pipeline has either [sim] or [bridge], not both".into())),
            (None, None) => Err(bad("sim", "missing: a pipeline needs [sim] (MuJoCo) or [bridge] (DDS robot)".into())),
        }
    }

    /// The `[sim]` section. Panics on a bridge pipeline: only the sim (and MuJoCo-only code) calls it,
    /// and [`Pipeline::validate`] made sure such a pipeline has `[sim]`.
    pub fn sim(&self) -> &SimConfig {
        self.sim.as_ref().expect("a MuJoCo pipeline (validated to have [sim])")
    }

    /// Whether the robot side is the DDS bridge.
    pub fn is_bridge(&self) -> bool {
        self.bridge.is_some()
    }

    /// The service that publishes robot state in the sim's place: `"sim"` or `"bridge"`.
    pub fn robot_service(&self) -> &'static str {
        if self.is_bridge() {
            "bridge"
        } else {
            "sim"
        }
    }

    /// Physics timestep (a bridge: the nominal LowState_ period), ns.
    pub fn physics_dt_ns(&self) -> u64 {
        match (&self.sim, &self.bridge) {
            (_, Some(b)) => b.state_period_ns(),
            (Some(s), None) => (s.timestep_s * 1e9).round() as u64,
            (None, None) => 0,
        }
    }

    /// Fall threshold on the pelvis height, m (a bridge has no ground-truth height: None).
    pub fn fall_z_m(&self) -> Option<f64> {
        self.sim.as_ref().map(|s| s.fall_z_m)
    }

    /// The robot file (MuJoCo pipelines).
    pub fn robot(&self) -> Result<RobotConfig, ConfigError> {
        load_toml(&self.sim().robot)
    }

    /// The robot's joint names in robot order: the sim's robot file or the bridge's profile.
    pub fn robot_joints(&self) -> Result<Vec<String>, ConfigError> {
        match &self.bridge {
            Some(b) => Ok(rt_io_config::RobotProfile::load(&b.robot)?.ordered().iter().map(|(n, _)| n.to_string()).collect()),
            None => Ok(self.robot()?.joints),
        }
    }

    /// The scene MJCF.
    pub fn mjcf(&self, robot: &RobotConfig) -> PathBuf {
        self.sim().mjcf.clone().unwrap_or_else(|| robot.mjcf.clone())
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
    use rt_common::config::{from_value, parse_toml};

    const MIN: &str = MINIMAL_TOML;

    #[test]
    fn minimal_pipeline_parses_with_defaults() {
        let p: Pipeline = parse_toml(Path::new("x.toml"), MIN).unwrap();
        p.validate(Path::new("x.toml")).unwrap();
        assert_eq!(p.pd.watchdog.hold_ms, 50.0);
        assert_eq!(p.pd.watchdog.damp_ms, 1500.0);
        assert_eq!(p.mode, Mode::Lockstep);
    }

    #[test]
    fn lockstep_pins_the_sim_alone_and_the_control_processes_together() {
        let s = ScheduleConfig::default();
        assert_eq!(s.lockstep_cpu(LockstepRole::Sim, &[0, 1]), Some(1));
        assert_eq!(s.lockstep_cpu(LockstepRole::Control, &[0, 1]), Some(0));
        assert_eq!(s.lockstep_cpu(LockstepRole::Sim, &[2, 5, 7]), Some(7));
        assert_eq!(s.lockstep_cpu(LockstepRole::Control, &[2, 5, 7]), Some(5));
        assert_eq!(s.lockstep_cpu(LockstepRole::Sim, &[3]), None, "one CPU: nothing to separate");
        let off = ScheduleConfig { lockstep_pin: false, ..ScheduleConfig::default() };
        assert_eq!(off.lockstep_cpu(LockstepRole::Sim, &[0, 1]), None);
    }

    #[test]
    fn supervisor_gamepad_defaults_to_auto_and_refuses_an_unknown_choice() {
        let mut p: Pipeline = parse_toml(Path::new("x.toml"), MIN).unwrap();
        assert_eq!(p.supervisor.gamepad, "auto");
        p.supervisor.gamepad = "dualshock".into();
        let e = p.validate(Path::new("x.toml")).unwrap_err().to_string();
        assert!(e.contains("supervisor.gamepad") && e.contains("'dualshock' is not one of auto, xbox, switch, playstation, off"), "{e}");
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

    /// MIN with a second policy and `extra` appended.
    fn two(extra: &str) -> Result<Pipeline, ConfigError> {
        let text = format!("{MIN}[[policies]]\nname = \"dance\"\npolicy = \"d.toml\"\n{extra}");
        let p: Pipeline = parse_toml(Path::new("x.toml"), &text)?;
        p.validate(Path::new("x.toml")).map(|_| p)
    }

    #[test]
    fn policies_have_distinct_names_a_known_fallback_and_scripted_switches_to_known_policies() {
        let p = two("[switch]\nfallback = \"p\"\n").unwrap();
        assert_eq!(p.policy_names(), ["p", "dance"], "[tracker]'s name defaults to its spec file's stem");
        assert_eq!((p.fallback_slot(), p.policy_slot("dance"), p.tracker_service(1)), (Some(0), Some(1), "tracker-dance".into()));
        assert_eq!(
            (p.slot_of_service("tracker"), p.slot_of_service("tracker-dance"), p.slot_of_service("tracker-x")),
            (Some(0), Some(1), None)
        );
        let e = two("[switch]\nfallback = \"loco\"\n").unwrap_err().to_string();
        assert!(e.contains("switch.fallback") && e.contains("\"loco\" is not one of the run's policies (p, dance)"), "{e}");
        let e = two("[[policies]]\nname = \"dance\"\npolicy = \"e.toml\"\n").unwrap_err().to_string();
        assert!(e.contains("policies[1].name") && e.contains("names two policies"), "{e}");
        let e = two("[[policies]]\nname = \"Big Dance\"\npolicy = \"e.toml\"\n").unwrap_err().to_string();
        assert!(e.contains("lowercase letters, digits and '_'"), "{e}");
        let e = two("[fsm]\nscript = [[1.0, \"switch jump\"]]\n").unwrap_err().to_string();
        assert!(e.contains("fsm.script[0]") && e.contains("switch to \"jump\""), "{e}");
        let e = two("[fsm]\nscript = [[1.0, \"fallback\"]]\n").unwrap_err().to_string();
        assert!(e.contains("needs [switch] fallback"), "{e}");
        let e = two("[switch]\nfallback_after_ms = 2000.0\n").unwrap_err().to_string();
        assert!(
            e.contains("switch.fallback_after_ms") && e.contains("between pd.watchdog.hold_ms (50 ms) and pd.watchdog.damp_ms (1500 ms)"),
            "{e}"
        );
        two("[fsm]\nscript = [[1.0, \"switch dance\"]]\n").unwrap();
        // One policy: the fallback's timing is not used, so a watchdog whose hold is past it is fine.
        let text = format!("{MIN}[pd.watchdog]\nhold_ms = 200.0\ndamp_ms = 900.0\n");
        let p: Pipeline = parse_toml(Path::new("x.toml"), &text).unwrap();
        p.validate(Path::new("x.toml")).unwrap();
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
    fn video_defaults_to_off_at_640x360_30fps_and_takes_an_mp4() {
        let p: Pipeline = parse_toml(Path::new("x.toml"), MIN).unwrap();
        assert_eq!((p.video.out.is_none(), p.video.width_px, p.video.height_px, p.video.fps), (true, 640, 360, 30.0));
        let mut v = toml::from_str::<toml::Value>(MIN).unwrap();
        apply_set(&mut v, "video.out=\"/tmp/a.mp4\"").unwrap();
        let p: Pipeline = from_value(Path::new("x.toml"), v).unwrap();
        p.validate(Path::new("x.toml")).unwrap();
        assert_eq!(p.video.out.as_deref(), Some(Path::new("/tmp/a.mp4")));
    }
}
