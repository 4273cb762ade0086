//! The low layer's sections of the pipeline file: `[pd]` (the 200 Hz PD controller and its watchdog),
//! `[tracker]` (the 50 Hz RL tracking policy) and `[command]` (the velocity command schedule the tracker
//! follows). The pipeline (crate `rt-pipeline`) embeds these structs as they are; each rejects unknown keys.

#![warn(missing_docs)]

use rt_common::config::{one, yes, ConfigError};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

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
    /// What the PD sends: `"torque"` (τ it computed; MuJoCo and pure-torque simulators) or `"motor_pd"`
    /// (q*, dq*, kp, kd, τ_ff for the motor drivers' own PD, as Unitree's deploy code; bridge pipelines).
    #[serde(default)]
    pub output: PdOutput,
    /// Realtime: what starts a tick — `"clock"` (its own absolute-deadline loop at the PD period) or
    /// `"state"` (each new robot state, phase-locked to a bridge's LowState_ arrivals; a tick on the last
    /// state when none came for 1.5 periods, counted as a deadline miss).
    #[serde(default)]
    pub tick_on: PdTickOn,
}

/// `pd.tick_on`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PdTickOn {
    /// Own absolute-deadline loop.
    #[default]
    Clock,
    /// Each new robot state.
    State,
}

/// `pd.output`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PdOutput {
    /// `tau_nm` = kp(q* − q) + kd(dq* − dq) + τ_ff, clamped; the motors get a torque only.
    #[default]
    Torque,
    /// The motor drivers' fields (q*, dq*, kp, kd, τ_ff = `tau_nm`), q* clamped so that
    /// kp·|q* − q| + |τ_ff| ≤ the torque limit.
    MotorPd,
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
    /// Noise injection while recording demonstrations (DART): absent = none.
    #[serde(default)]
    pub dart: Option<DartConfig>,
    /// This policy's name for `scripts/ctl switch` and `[switch] fallback` (default: the spec file's stem).
    #[serde(default)]
    pub name: Option<String>,
    /// Fault injection for tests: from this sim time on (s after the policy last started) the tracker sends
    /// NaN targets. Never set it on a robot.
    #[serde(default)]
    pub inject_nan_at_s: Option<f64>,
    /// Realtime, with `external_joints`: the skill layer's q_ref older than this (this host's clock: on a two-host
    /// run the gateway's receive time) is released — the external joints blend to the policy's own targets and a
    /// skill-sourced command is zero — until the next q_ref; held before. ms.
    #[serde(default = "default_goal_timeout_ms")]
    pub goal_timeout_ms: f64,
    /// The blend of the external joints when the goal is released or taken back, ms.
    #[serde(default = "default_goal_blend_ms")]
    pub goal_blend_ms: f64,
}

fn default_goal_timeout_ms() -> f64 {
    500.0
}
fn default_goal_blend_ms() -> f64 {
    500.0
}

impl TrackerConfig {
    /// The policy's name: `name`, else the spec file's stem.
    pub fn policy_name(&self) -> String {
        self.name.clone().unwrap_or_else(|| self.policy.file_stem().map_or_else(|| "policy".into(), |s| s.to_string_lossy().into()))
    }
}

/// `[[policies]]`: a further policy of the run (beyond `[tracker]`'s), each run by its own tracker process
/// (`tracker-NAME`) with `[tracker]`'s other settings; `scripts/ctl switch NAME` makes it the active one.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyEntry {
    /// Its name (`scripts/ctl switch NAME`; the process is `tracker-NAME`): lowercase letters, digits, `_`.
    pub name: String,
    /// Policy spec (`config/policies/*.toml`).
    pub policy: PathBuf,
    /// Override the ONNX file of the spec.
    #[serde(default)]
    pub model: Option<PathBuf>,
    /// Fault injection for tests, as `tracker.inject_nan_at_s`.
    #[serde(default)]
    pub inject_nan_at_s: Option<f64>,
}

/// `[switch]`: switching between the run's policies (README "Several policies in one run").
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwitchConfig {
    /// The policy that takes over when the active one fails (its outputs rejected, its tracker silent
    /// past `fallback_after_ms`) or on demand (`scripts/ctl fallback`). None: no automatic fallback.
    #[serde(default)]
    pub fallback: Option<String>,
    /// Prepare: time of the ramp from the current targets to the next policy's default pose, s (a joint
    /// that would move faster than `fsm.max_joint_speed_rad_s` takes longer).
    #[serde(default = "default_prepare_s")]
    pub prepare_s: f64,
    /// After a switch: no other switch is accepted for this long, s (a fallback still is).
    #[serde(default = "default_cooldown_s")]
    pub cooldown_s: f64,
    /// Prepare before the fallback drives, s (0: at its next policy tick, from wherever the robot is).
    #[serde(default)]
    pub fallback_prepare_s: f64,
    /// The active policy's targets older than this → the fallback takes over instead of the watchdog's
    /// damping, ms: between `pd.watchdog.hold_ms` and `pd.watchdog.damp_ms`.
    #[serde(default = "default_fallback_after_ms")]
    pub fallback_after_ms: f64,
    /// A policy that starts driving (engage, a switch, the fallback) is blended in over this, s: its targets
    /// move from the pose it started from by a growing fraction (0: its first targets at once).
    #[serde(default = "default_blend_s")]
    pub blend_s: f64,
}

fn default_blend_s() -> f64 {
    0.3
}

fn default_prepare_s() -> f64 {
    1.0
}
fn default_cooldown_s() -> f64 {
    2.0
}
fn default_fallback_after_ms() -> f64 {
    100.0
}

impl Default for SwitchConfig {
    fn default() -> Self {
        Self {
            fallback: None,
            prepare_s: default_prepare_s(),
            cooldown_s: default_cooldown_s(),
            fallback_prepare_s: 0.0,
            fallback_after_ms: default_fallback_after_ms(),
            blend_s: default_blend_s(),
        }
    }
}

impl SwitchConfig {
    /// Values that parse but make no sense (the policy names are the pipeline's to check); `fallback_after_ms`
    /// against the watchdog only where it is used: a run with several policies.
    pub fn validate(&self, path: &Path, w: &WatchdogConfig, several_policies: bool) -> Result<(), ConfigError> {
        for (key, v) in [
            ("prepare_s", self.prepare_s),
            ("cooldown_s", self.cooldown_s),
            ("fallback_prepare_s", self.fallback_prepare_s),
            ("blend_s", self.blend_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(path, &format!("switch.{key}"), format!("must be a finite number ≥ 0, found {v}")));
            }
        }
        let f = self.fallback_after_ms;
        if several_policies && !(f > w.hold_ms && f < w.damp_ms) {
            return Err(bad(
                path,
                "switch.fallback_after_ms",
                format!(
                    "must lie between pd.watchdog.hold_ms ({} ms) and pd.watchdog.damp_ms ({} ms): the fallback takes over after the hold stage, before the damping; found {f} ms",
                    w.hold_ms, w.damp_ms
                ),
            ));
        }
        Ok(())
    }
}

/// `[tracker.dart]`: DART-style noise injection for demonstrations. For short stretches the
/// tracker perturbs what it *executes* — the skill layer's velocity command (only while that is
/// non-zero: walking, turning) and its q_ref of the external joints — while the skill layer's own
/// output, which the recorder writes on `/hit/q_ref` and `/hit/root_command`, stays the expert's
/// clean correction. Each stretch draws one offset, faded in and out (sin²); onsets and offsets
/// come from `seed` only, so lockstep runs repeat.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DartConfig {
    /// Random seed (`scripts/eval --record-demos` sets the trial's).
    #[serde(default)]
    pub seed: u64,
    /// Mean time between the starts of two stretches, s (uniform in [0.5, 1.5] × this).
    #[serde(default = "dart_every")]
    pub every_s: f64,
    /// Length of a stretch, s.
    #[serde(default = "dart_duration")]
    pub duration_s: f64,
    /// Std of the command offset: vx m/s, vy m/s, yaw rate rad/s.
    #[serde(default = "dart_command_std")]
    pub command_std: [f64; 3],
    /// Std of the q_ref offset per external joint, rad.
    #[serde(default = "dart_q_std")]
    pub q_std_rad: f64,
}

fn dart_every() -> f64 {
    2.5
}
fn dart_duration() -> f64 {
    0.6
}
fn dart_command_std() -> [f64; 3] {
    [0.08, 0.05, 0.15]
}
fn dart_q_std() -> f64 {
    0.04
}

impl Default for DartConfig {
    fn default() -> Self {
        Self { seed: 0, every_s: dart_every(), duration_s: dart_duration(), command_std: dart_command_std(), q_std_rad: dart_q_std() }
    }
}

impl DartConfig {
    /// Value checks of `[tracker.dart]`.
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        if !(self.every_s.is_finite() && self.duration_s > 0.0 && self.every_s > self.duration_s) {
            return Err(bad(
                path,
                "tracker.dart.every_s",
                format!("must exceed tracker.dart.duration_s > 0 ({} s), found {} s", self.duration_s, self.every_s),
            ));
        }
        let stds = self.command_std.iter().chain(std::iter::once(&self.q_std_rad));
        if stds.clone().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(bad(path, "tracker.dart.command_std", "tracker.dart.command_std and q_std_rad must be finite and ≥ 0".into()));
        }
        Ok(())
    }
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

fn default_tracker_prio() -> i32 {
    60
}

fn bad(path: &Path, key: &str, message: String) -> ConfigError {
    ConfigError::Invalid { path: path.into(), key: key.into(), message }
}

impl PdConfig {
    /// Value checks of `[pd]` and `[pd.watchdog]`.
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        if self.decimation == 0 {
            return Err(bad(path, "pd.decimation", "must be ≥ 1".into()));
        }
        let w = &self.watchdog;
        if !(w.hold_ms > 0.0 && w.damp_ms > w.hold_ms) {
            return Err(bad(
                path,
                "pd.watchdog.damp_ms",
                format!("must exceed pd.watchdog.hold_ms ({} ms), found {} ms", w.hold_ms, w.damp_ms),
            ));
        }
        Ok(())
    }
}

impl TrackerConfig {
    /// Value checks of `[tracker]`: a policy tick is a whole number of PD ticks (`pd_decimation`).
    pub fn validate(&self, path: &Path, pd_decimation: u32) -> Result<(), ConfigError> {
        if self.decimation == 0 || pd_decimation == 0 || self.decimation % pd_decimation != 0 {
            return Err(bad(
                path,
                "tracker.decimation",
                format!("must be a positive multiple of pd.decimation ({pd_decimation}), found {}", self.decimation),
            ));
        }
        if let Some(d) = &self.dart {
            d.validate(path)?;
        }
        for (key, v) in [("tracker.goal_timeout_ms", self.goal_timeout_ms), ("tracker.goal_blend_ms", self.goal_blend_ms)] {
            if !(v.is_finite() && (0.0..=60_000.0).contains(&v)) {
                return Err(bad(path, key, format!("{v} is not in [0, 60000] ms")));
            }
        }
        if self.goal_timeout_ms < 80.0 {
            return Err(bad(
                path,
                "tracker.goal_timeout_ms",
                format!("{} ms is under two 25 Hz q_ref steps (80 ms): every late q_ref would release the goal", self.goal_timeout_ms),
            ));
        }
        Ok(())
    }
}

impl CommandConfig {
    /// Value checks of `[command]`: finite rows, times non-decreasing.
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let mut last = f64::NEG_INFINITY;
        for (i, row) in self.schedule.iter().enumerate() {
            if row.iter().any(|v| !v.is_finite()) || row[0] < last {
                return Err(bad(
                    path,
                    "command.schedule",
                    format!("row {i} must be finite [t_s, vx, vy, yaw_rate] with t_s non-decreasing"),
                ));
            }
            last = row[0];
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_holds_last_row() {
        let c = CommandConfig { schedule: vec![[0.0, 0.0, 0.0, 0.0], [5.0, 0.5, 0.0, 0.0]] };
        assert_eq!(c.at(4.99), [0.0; 3]);
        assert_eq!(c.at(5.0), [0.5, 0.0, 0.0]);
        assert_eq!(c.at(100.0), [0.5, 0.0, 0.0]);
    }

    #[test]
    fn a_schedule_going_back_in_time_names_its_row() {
        let c = CommandConfig { schedule: vec![[1.0, 0.0, 0.0, 0.0], [0.5, 0.5, 0.0, 0.0]] };
        let e = c.validate(Path::new("x.toml")).unwrap_err().to_string();
        assert!(e.contains("command.schedule") && e.contains("row 1"), "{e}");
    }

    #[test]
    fn tracker_decimation_must_be_a_multiple_of_the_pd_s() {
        let t = TrackerConfig {
            policy: "p.toml".into(),
            decimation: 10,
            run_at_start: true,
            model: None,
            cpu: None,
            sched_fifo: true,
            priority: 60,
            external_joints: vec![],
            command_source: CommandSource::Schedule,
            external_obs_nominal: false,
            dart: None,
            name: None,
            inject_nan_at_s: None,
            goal_timeout_ms: 500.0,
            goal_blend_ms: 500.0,
        };
        t.validate(Path::new("x"), 5).unwrap();
        assert_eq!(t.policy_name(), "p");
        let e = t.validate(Path::new("x"), 3).unwrap_err().to_string();
        assert!(e.contains("tracker.decimation") && e.contains("(3)"), "{e}");
    }

    #[test]
    fn dart_stretches_must_fit_between_their_starts_and_stds_be_finite() {
        let d: DartConfig = toml::from_str("seed = 4").unwrap();
        assert_eq!((d.seed, d.every_s, d.duration_s), (4, 2.5, 0.6));
        d.validate(Path::new("x")).unwrap();
        let e = DartConfig { every_s: 0.5, ..d.clone() }.validate(Path::new("x")).unwrap_err().to_string();
        assert!(e.contains("tracker.dart.every_s") && e.contains("0.6"), "{e}");
        let e = DartConfig { q_std_rad: f64::NAN, ..d.clone() }.validate(Path::new("x")).unwrap_err().to_string();
        assert!(e.contains("q_std_rad"), "{e}");
        assert!(toml::from_str::<DartConfig>("sed = 4").is_err(), "a misspelled key is refused");
    }
}

/// `[fsm]`: the safety state machine in the PD (`services/low/pd/src/fsm.rs`; README "Safety state machine").
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FsmConfig {
    /// Start state: `"policy"` (MuJoCo's default: exactly as without a state machine) or `"passive"`
    /// (a real robot's: it hangs in its hoist until a person asks for `soft_start`). Unset: `"policy"` for
    /// MuJoCo pipelines and bridge pipelines with a simulator profile, `"passive"` with a robot profile.
    #[serde(default)]
    pub start: Option<String>,
    /// `soft_start`: time of the ramp from the measured pose to the policy's default pose, s (a joint
    /// that would move faster than `max_joint_speed_rad_s` takes longer).
    #[serde(default = "default_soft_start_s")]
    pub soft_start_s: f64,
    /// Speed limit of every joint during `soft_start` and the ramp into `stand`, rad/s.
    #[serde(default = "default_max_joint_speed")]
    pub max_joint_speed_rad_s: f64,
    /// `policy` → `stand`: time of the ramp from the last command to the default pose, s.
    #[serde(default = "default_stand_ramp_s")]
    pub stand_ramp_s: f64,
    /// `engage` needs every joint within this of the policy's default pose, rad.
    #[serde(default = "default_engage_tolerance")]
    pub engage_tolerance_rad: f64,
    /// `engage` needs |roll| and |pitch| of the base below this, rad.
    #[serde(default = "default_upright_limit")]
    pub upright_limit_rad: f64,
    /// Fall detection: |roll| or |pitch| past this in `soft_start`, `stand` or `policy` → `damping`, rad.
    #[serde(default = "default_fall_limit")]
    pub fall_limit_rad: f64,
    /// `soft_start` and `stand`: the policy's kp times this (a policy's gains are made for a policy that
    /// balances; a pose held by PD alone on the ground needs stiffer ankles).
    #[serde(default = "default_stand_kp_scale")]
    pub stand_kp_scale: f64,
    /// `soft_start` and `stand`: the policy's kd times this.
    #[serde(default = "default_stand_kd_scale")]
    pub stand_kd_scale: f64,
    /// `passive`: 0 is zero torque; above 0, damping with this kd, N·m·s/rad.
    #[serde(default)]
    pub passive_kd_nm_s_rad: f64,
    /// `damping`: kd, N·m·s/rad (unset: `pd.watchdog.damp_kd_nm_s_rad`, the profile's damping gain).
    #[serde(default)]
    pub damping_kd_nm_s_rad: Option<f64>,
    /// Requests at fixed times for deterministic runs and tests: `[[t_s, "soft_start"], [6.0, "engage"]]`,
    /// t in the PD's time base from the start (sim time in lockstep); names as `scripts/ctl`'s: `passive`,
    /// `soft_start`, `stand`, `engage`, `damp`.
    #[serde(default)]
    pub script: Vec<(f64, String)>,
}

fn default_stand_kp_scale() -> f64 {
    1.0
}
fn default_stand_kd_scale() -> f64 {
    1.0
}
fn default_soft_start_s() -> f64 {
    2.0
}
fn default_max_joint_speed() -> f64 {
    1.0
}
fn default_stand_ramp_s() -> f64 {
    1.0
}
fn default_engage_tolerance() -> f64 {
    0.25
}
fn default_upright_limit() -> f64 {
    0.35
}
fn default_fall_limit() -> f64 {
    1.0
}

impl Default for FsmConfig {
    fn default() -> Self {
        Self {
            start: None,
            soft_start_s: default_soft_start_s(),
            max_joint_speed_rad_s: default_max_joint_speed(),
            stand_ramp_s: default_stand_ramp_s(),
            engage_tolerance_rad: default_engage_tolerance(),
            upright_limit_rad: default_upright_limit(),
            fall_limit_rad: default_fall_limit(),
            stand_kp_scale: default_stand_kp_scale(),
            stand_kd_scale: default_stand_kd_scale(),
            passive_kd_nm_s_rad: 0.0,
            damping_kd_nm_s_rad: None,
            script: Vec::new(),
        }
    }
}

/// The request names `fsm.script` and `scripts/ctl` use (besides `switch NAME`).
pub const FSM_REQUESTS: [&str; 6] = ["passive", "soft_start", "stand", "engage", "damp", "fallback"];

/// The policy a `fsm.script` entry `"switch NAME"` names.
pub fn script_switch_target(entry: &str) -> Option<&str> {
    entry.strip_prefix("switch ").map(str::trim)
}

impl FsmConfig {
    /// Values that parse but make no sense.
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let bad = |key: &str, message: String| ConfigError::Invalid { path: path.into(), key: format!("fsm.{key}"), message };
        if let Some(s) = &self.start {
            if s != "policy" && s != "passive" {
                return Err(bad("start", format!("\"{s}\": the state machine starts in \"policy\" or \"passive\"")));
            }
        }
        for (key, v, zero_ok) in [
            ("soft_start_s", self.soft_start_s, true),
            ("max_joint_speed_rad_s", self.max_joint_speed_rad_s, false),
            ("stand_ramp_s", self.stand_ramp_s, true),
            ("engage_tolerance_rad", self.engage_tolerance_rad, false),
            ("upright_limit_rad", self.upright_limit_rad, false),
            ("fall_limit_rad", self.fall_limit_rad, false),
            ("passive_kd_nm_s_rad", self.passive_kd_nm_s_rad, true),
            ("stand_kp_scale", self.stand_kp_scale, false),
            ("stand_kd_scale", self.stand_kd_scale, true),
            ("damping_kd_nm_s_rad", self.damping_kd_nm_s_rad.unwrap_or(1.0), true),
        ] {
            if !v.is_finite() || v < 0.0 || (!zero_ok && v == 0.0) {
                return Err(bad(key, format!("must be a finite number {}, found {v}", if zero_ok { "≥ 0" } else { "> 0" })));
            }
        }
        let mut last = f64::NEG_INFINITY;
        for (i, (t, name)) in self.script.iter().enumerate() {
            if !FSM_REQUESTS.contains(&name.as_str()) && script_switch_target(name).is_none() {
                return Err(bad(
                    &format!("script[{i}]"),
                    format!("unknown request \"{name}\" (known: {}, switch NAME)", FSM_REQUESTS.join(", ")),
                ));
            }
            if !t.is_finite() || *t < last || *t < 0.0 {
                return Err(bad(&format!("script[{i}]"), format!("times must be finite, ≥ 0 and in order; found {t} after {last}")));
            }
            last = *t;
        }
        Ok(())
    }
}
