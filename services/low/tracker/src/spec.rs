//! The policy spec: one TOML file per policy (`config/policies/*.toml`). Everything the tracker needs to
//! run a policy is here — no per-policy Rust code. See `config/policies/README.md` for every key.
//!
//! Parsing rejects unknown keys (errors name the file and the dotted key, through
//! [`rt_common::config::parse_toml`]); [`PolicySpec::validate`] checks values that parse but make no sense.

use rt_common::config::ConfigError;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A policy spec.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicySpec {
    /// Policy name (reports, logs).
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: Option<String>,
    /// ONNX file (relative to the working directory, the repository root).
    pub model: PathBuf,
    /// Policy joints, their order and default pose.
    pub joints: JointsSpec,
    /// PD gains sent with the targets.
    pub gains: GainsSpec,
    /// Model inputs (every input of the model must be listed).
    #[serde(rename = "input")]
    pub inputs: Vec<TensorSpec>,
    /// Model outputs used (outputs not listed are ignored).
    #[serde(rename = "output")]
    pub outputs: Vec<TensorSpec>,
    /// Observation layout.
    pub observation: ObservationSpec,
    /// Action → joint target.
    pub action: ActionSpec,
    /// Gait-phase generator (for `sin_phase`/`cos_phase` terms).
    #[serde(default)]
    pub phase: Option<PhaseSpec>,
    /// Velocity command handling.
    #[serde(default)]
    pub command: CommandSpec,
    /// Motion-reference handling (whole-body tracking policies).
    #[serde(default)]
    pub motion: Option<MotionSpec>,
}

/// `[joints]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointsSpec {
    /// Policy joint names in policy order (MJCF joint names), matched against the robot's.
    #[serde(default)]
    pub names: Option<Vec<String>>,
    /// Or: ONNX metadata_props key holding a JSON list of the names (holosoma: `dof_names`).
    #[serde(default)]
    pub names_from_metadata: Option<String>,
    /// Default pose in policy order, rad (the `dof_pos` offset and the default action offset).
    pub default_q_rad: Vec<f64>,
}

/// `[gains]`: each either a list (policy order) or a metadata key.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainsSpec {
    /// Position gains, N·m/rad.
    #[serde(default)]
    pub kp_nm_rad: Option<Vec<f64>>,
    /// Velocity gains, N·m·s/rad.
    #[serde(default)]
    pub kd_nm_s_rad: Option<Vec<f64>>,
    /// ONNX metadata key of the kp JSON list (holosoma: `kp`).
    #[serde(default)]
    pub kp_from_metadata: Option<String>,
    /// ONNX metadata key of the kd JSON list (holosoma: `kd`).
    #[serde(default)]
    pub kd_from_metadata: Option<String>,
}

/// What a tensor carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TensorRole {
    /// Input: the observation vector (with history).
    Observation,
    /// Input: recurrent state, fed from output `from_output` of the previous step (zeros at start).
    /// Output: recurrent state.
    Recurrent,
    /// Input: the motion clip's time step (float step index).
    MotionTimeStep,
    /// Output: the raw action, policy order.
    Action,
    /// Output: the reference joint positions for the fed time step (policy order).
    MotionJointPos,
    /// Output: the reference joint velocities.
    MotionJointVel,
    /// Output: the reference body orientation (x, y, z, w) in the clip's world.
    MotionRefQuatXyzw,
    /// Output: read but unused.
    Ignore,
}

/// `[[input]]` / `[[output]]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TensorSpec {
    /// Tensor name in the model.
    pub name: String,
    /// Expected shape (f32 tensor). A model dimension that is dynamic (-1) matches any value here.
    pub shape: Vec<i64>,
    /// What it carries.
    pub role: TensorRole,
    /// Recurrent inputs: the output fed back.
    #[serde(default)]
    pub from_output: Option<String>,
}

impl TensorSpec {
    /// Elements.
    pub fn len(&self) -> usize {
        self.shape.iter().map(|&d| d.max(1) as usize).product()
    }
    /// True when the tensor has no element.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Term order in the observation vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TermOrder {
    /// The order of `[[observation.term]]` in the file.
    Explicit,
    /// Sorted by term name (holosoma).
    Alphabetical,
}

/// How history frames are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HistoryLayout {
    /// Per term: term A's frames oldest→newest, then term B's (holosoma).
    PerTerm,
    /// Per frame: the whole oldest observation frame, then the next (legged_gym style).
    PerFrame,
}

/// `[observation]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObservationSpec {
    /// Term order.
    pub order: TermOrder,
    /// Frames of history (1 = current only). Missing frames at start are zeros.
    #[serde(default = "one")]
    pub history: usize,
    /// History layout.
    #[serde(default = "per_term")]
    pub history_layout: HistoryLayout,
    /// The terms.
    #[serde(rename = "term")]
    pub terms: Vec<TermSpec>,
}

fn one() -> usize {
    1
}
fn per_term() -> HistoryLayout {
    HistoryLayout::PerTerm
}

/// What an observation term is computed from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// Pelvis IMU angular velocity, IMU frame (3).
    BaseAngVel,
    /// Ground-truth pelvis linear velocity in the pelvis frame (3; simulated states only).
    BaseLinVel,
    /// Gravity direction in the IMU frame from the IMU quaternion (3).
    ProjectedGravity,
    /// Velocity command (vx, vy, yaw rate) (3).
    Command,
    /// (vx, vy) (2).
    CommandLinVel,
    /// Yaw rate (1).
    CommandAngVel,
    /// q − default, policy order (n).
    DofPos,
    /// dq, policy order (n).
    DofVel,
    /// Previous raw action (after clipping), policy order (n).
    Actions,
    /// sin of each phase of the phase generator (1 or 2).
    SinPhase,
    /// cos of each phase.
    CosPhase,
    /// Reference joint positions then velocities (2n).
    MotionCommand,
    /// First two columns (row-major) of rot(q_body⁻¹ · q_ref), yaw offsets removed (6).
    MotionRefOriB,
    /// Zeros (size from `size`).
    Zeros,
}

/// `[[observation.term]]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TermSpec {
    /// Term name (the sort key for `order = "alphabetical"`).
    pub name: String,
    /// Source; default: the name.
    #[serde(default)]
    pub source: Option<Source>,
    /// Scale: a number or one per element.
    #[serde(default)]
    pub scale: Option<Scale>,
    /// Symmetric clip after scaling.
    #[serde(default)]
    pub clip: Option<f64>,
    /// Expected size (checked against the source's size).
    #[serde(default)]
    pub size: Option<usize>,
}

/// A scalar or a per-element list.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum Scale {
    /// One value for all elements.
    Scalar(f64),
    /// One value per element.
    PerElement(Vec<f64>),
}

/// The per-joint action scale.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum ActionScale {
    /// One value for all joints.
    Scalar(f64),
    /// One value per joint (policy order).
    PerJoint(Vec<f64>),
    /// `factor · effort_nm[i] / kp[i]` (BeyondMimic / holosoma WBT: factor 0.25).
    EffortOverKp {
        /// Factor.
        effort_over_kp: f64,
        /// Effort limits the policy was trained with, N·m, policy order.
        effort_nm: Vec<f64>,
    },
}

/// Action offset.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum Offset {
    /// `"default"`: the default pose.
    Named(String),
    /// Per joint, rad.
    PerJoint(Vec<f64>),
}

/// `[action]`: target = offset + scale · clip(action).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionSpec {
    /// Scale.
    pub scale: ActionScale,
    /// Symmetric clip of the raw action (the clipped action is also the next `actions` term).
    #[serde(default)]
    pub clip: Option<f64>,
    /// Offset; default `"default"`.
    #[serde(default = "default_offset")]
    pub offset: Offset,
}

fn default_offset() -> Offset {
    Offset::Named("default".into())
}

/// Phase generators.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum PhaseSpec {
    /// unitree_rl_gym: phase = (t mod period)/period from the state's sim time; terms take sin/cos(2π·phase) (1 value).
    SimTime {
        /// Gait period, s (rl_gym: 0.8).
        period_s: f64,
    },
    /// holosoma: two phases (left, right) starting at `start_rad`, advanced by 2π/(rate·period) before every
    /// policy step and wrapped to [−π, π); while |command| < `stand_threshold` both are π; when motion restarts they
    /// reset to `start_rad`. Terms take sin/cos(phase) (2 values).
    Holosoma {
        /// Policy rate, Hz (50).
        rate_hz: f64,
        /// Gait period, s (1.0).
        gait_period_s: f64,
        /// Start phases, rad (default [0, π]).
        #[serde(default = "phase_start")]
        start_rad: Vec<f64>,
        /// Standing threshold on |(vx, vy)| and |yaw rate| (0.01).
        #[serde(default = "stand_threshold")]
        stand_threshold: f64,
    },
}

fn phase_start() -> Vec<f64> {
    vec![0.0, std::f64::consts::PI]
}
fn stand_threshold() -> f64 {
    0.01
}

/// `[command]`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandSpec {
    /// Clamp (vx, vy, yaw rate) to ±these before use (none by default).
    #[serde(default)]
    pub clamp: Option<[f64; 3]>,
}

/// Where the motion reference comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reference {
    /// The clip embedded in the model: outputs for time step t are the next step's reference.
    Clip,
    /// Static: default pose, zero velocity; reference orientation = the robot's initial orientation.
    DefaultPose,
}

/// Which measured orientation is the reference body's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BodyOrientation {
    /// `RobotState.torso_quat_wxyz` (torso_link).
    Torso,
    /// `RobotState.imu_quat_wxyz` (pelvis).
    Imu,
}

/// `[motion]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionSpec {
    /// Reference mode.
    pub reference: Reference,
    /// Reference body orientation source.
    #[serde(default = "torso")]
    pub body: BodyOrientation,
    /// First clip time step.
    #[serde(default)]
    pub start_step: u32,
    /// Last clip time step (holds there); none = run on.
    #[serde(default)]
    pub end_step: Option<u32>,
    /// Remove the yaw offsets between clip and robot captured at start.
    #[serde(default = "yes")]
    pub remove_yaw_offset: bool,
}

fn torso() -> BodyOrientation {
    BodyOrientation::Torso
}
fn yes() -> bool {
    true
}

/// A value error at `key` of the spec file `path`.
fn invalid(path: &Path, key: impl Into<String>, message: String) -> ConfigError {
    ConfigError::Invalid { path: path.into(), key: key.into(), message }
}

impl PolicySpec {
    /// Loads and validates a spec file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let s: PolicySpec = rt_common::config::load_toml(path)?;
        s.validate(path)?;
        Ok(s)
    }

    /// Parses and validates spec text (`path` names it in errors).
    pub fn parse(path: &Path, text: &str) -> Result<Self, ConfigError> {
        let s: PolicySpec = rt_common::config::parse_toml(path, text)?;
        s.validate(path)?;
        Ok(s)
    }

    /// Value checks that need no model: joints, gains, tensors, observation, phase (in that order; the first
    /// problem found is returned, naming the file and the key).
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        self.validate_joints_and_gains(path)?;
        self.validate_tensors(path)?;
        self.validate_observation(path)?;
        self.validate_phase(path)
    }

    /// `[joints]` names xor metadata key, default pose as long as the names; `[gains]` list xor metadata key.
    fn validate_joints_and_gains(&self, path: &Path) -> Result<(), ConfigError> {
        match (&self.joints.names, &self.joints.names_from_metadata) {
            (Some(_), Some(_)) => return Err(invalid(path, "joints", "give either `names` or `names_from_metadata`, not both".into())),
            (None, None) => return Err(invalid(path, "joints", "give `names` (policy order) or `names_from_metadata`".into())),
            (Some(n), None) if n.len() != self.joints.default_q_rad.len() => {
                return Err(invalid(
                    path,
                    "joints.default_q_rad",
                    format!("has {} values, `joints.names` has {}", self.joints.default_q_rad.len(), n.len()),
                ))
            }
            _ => {}
        }
        for (k, list, meta) in [
            ("gains.kp_nm_rad", &self.gains.kp_nm_rad, &self.gains.kp_from_metadata),
            ("gains.kd_nm_s_rad", &self.gains.kd_nm_s_rad, &self.gains.kd_from_metadata),
        ] {
            if list.is_some() == meta.is_some() {
                return Err(invalid(path, k, "give exactly one of the list or the `*_from_metadata` key".into()));
            }
        }
        Ok(())
    }

    /// One observation input, one action output, recurrent inputs fed from a listed output of their shape,
    /// input roles only on inputs and output roles only on outputs.
    fn validate_tensors(&self, path: &Path) -> Result<(), ConfigError> {
        let n_obs = self.inputs.iter().filter(|t| t.role == TensorRole::Observation).count();
        if n_obs != 1 {
            return Err(invalid(path, "input", format!("exactly one input must have role \"observation\", found {n_obs}")));
        }
        let n_act = self.outputs.iter().filter(|t| t.role == TensorRole::Action).count();
        if n_act != 1 {
            return Err(invalid(path, "output", format!("exactly one output must have role \"action\", found {n_act}")));
        }
        for (i, t) in self.inputs.iter().enumerate() {
            match t.role {
                TensorRole::Observation | TensorRole::MotionTimeStep => {}
                TensorRole::Recurrent => {
                    let key = format!("input[{i}].from_output");
                    let Some(src) = &t.from_output else {
                        return Err(invalid(path, key, format!("recurrent input '{}' needs `from_output`", t.name)));
                    };
                    let Some(o) = self.outputs.iter().find(|o| &o.name == src) else {
                        return Err(invalid(path, key, format!("no [[output]] named '{src}'")));
                    };
                    if o.len() != t.len() {
                        return Err(invalid(
                            path,
                            key,
                            format!("output '{src}' has shape {:?}, input '{}' has shape {:?}", o.shape, t.name, t.shape),
                        ));
                    }
                }
                r => return Err(invalid(path, format!("input[{i}].role"), format!("role {r:?} is an output role"))),
            }
        }
        for (i, t) in self.outputs.iter().enumerate() {
            if matches!(t.role, TensorRole::Observation | TensorRole::MotionTimeStep) {
                return Err(invalid(path, format!("output[{i}].role"), format!("role {:?} is an input role", t.role)));
            }
        }
        Ok(())
    }

    /// History ≥ 1, terms present and unique, a `[motion]` table for motion terms/outputs, known sources, a
    /// `[phase]` table for phase terms, a size for zeros terms.
    fn validate_observation(&self, path: &Path) -> Result<(), ConfigError> {
        if self.observation.history == 0 {
            return Err(invalid(path, "observation.history", "must be ≥ 1".into()));
        }
        if self.observation.terms.is_empty() {
            return Err(invalid(path, "observation.term", "no terms".into()));
        }
        let mut names: Vec<&str> = self.observation.terms.iter().map(|t| t.name.as_str()).collect();
        names.sort();
        if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
            return Err(invalid(path, "observation.term", format!("term '{}' appears twice", w[0])));
        }
        let needs_motion = self.outputs.iter().any(|t| matches!(t.role, TensorRole::MotionJointPos | TensorRole::MotionRefQuatXyzw))
            || self.observation.terms.iter().any(|t| matches!(t.source(), Some(Source::MotionCommand | Source::MotionRefOriB)));
        if needs_motion && self.motion.is_none() {
            return Err(invalid(path, "motion", "motion terms/outputs need a [motion] table".into()));
        }
        for (i, t) in self.observation.terms.iter().enumerate() {
            let Some(src) = t.source() else {
                return Err(invalid(
                    path,
                    format!("observation.term[{i}].source"),
                    format!("term '{}' is not a known source name; give `source` (one of {})", t.name, SOURCE_NAMES),
                ));
            };
            if matches!(src, Source::SinPhase | Source::CosPhase) && self.phase.is_none() {
                return Err(invalid(path, format!("observation.term[{i}]"), format!("term '{}' needs a [phase] table", t.name)));
            }
            if src == Source::Zeros && t.size.is_none() {
                return Err(invalid(path, format!("observation.term[{i}].size"), "a zeros term needs `size`".into()));
            }
        }
        Ok(())
    }

    /// Phase periods and rates > 0 (finite), start phases present.
    fn validate_phase(&self, path: &Path) -> Result<(), ConfigError> {
        match &self.phase {
            Some(PhaseSpec::SimTime { period_s }) if !period_s.is_finite() || *period_s <= 0.0 => {
                Err(invalid(path, "phase.period_s", format!("must be > 0, found {period_s}")))
            }
            Some(PhaseSpec::Holosoma { rate_hz, gait_period_s, start_rad, .. })
                if !rate_hz.is_finite()
                    || *rate_hz <= 0.0
                    || !gait_period_s.is_finite()
                    || *gait_period_s <= 0.0
                    || start_rad.is_empty() =>
            {
                Err(invalid(path, "phase", "rate_hz and gait_period_s must be > 0 and start_rad non-empty".into()))
            }
            _ => Ok(()),
        }
    }

    /// The observation input (None only for a spec that did not pass [`PolicySpec::validate`]).
    pub fn obs_input(&self) -> Option<&TensorSpec> {
        self.inputs.iter().find(|t| t.role == TensorRole::Observation)
    }

    /// Terms in observation order.
    pub fn ordered_terms(&self) -> Vec<TermSpec> {
        let mut t = self.observation.terms.clone();
        if self.observation.order == TermOrder::Alphabetical {
            t.sort_by(|a, b| a.name.cmp(&b.name));
        }
        t
    }
}

/// Names accepted as `source` (and as term names without `source`).
pub const SOURCE_NAMES: &str = "base_ang_vel, base_lin_vel, projected_gravity, command, command_lin_vel, command_ang_vel, dof_pos, dof_vel, actions, sin_phase, cos_phase, motion_command, motion_ref_ori_b, zeros";

impl TermSpec {
    /// The source: explicit, or parsed from the name.
    pub fn source(&self) -> Option<Source> {
        if let Some(s) = self.source {
            return Some(s);
        }
        serde_json::from_value::<Source>(serde_json::Value::String(self.name.clone())).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SPEC: &str = r#"
name = "t"
model = "m.onnx"
[joints]
names = ["a", "b"]
default_q_rad = [0.1, -0.1]
[gains]
kp_nm_rad = [10.0, 10.0]
kd_nm_s_rad = [1.0, 1.0]
[[input]]
name = "obs"
shape = [1, 6]
role = "observation"
[[input]]
name = "h_in"
shape = [1, 4]
role = "recurrent"
from_output = "h_out"
[[output]]
name = "actions"
shape = [1, 2]
role = "action"
[[output]]
name = "h_out"
shape = [1, 4]
role = "recurrent"
[observation]
order = "explicit"
[[observation.term]]
name = "dof_pos"
[[observation.term]]
name = "sin_phase"
[[observation.term]]
name = "cos_phase"
[[observation.term]]
name = "pad"
source = "zeros"
size = 2
[action]
scale = 0.25
[phase]
kind = "sim_time"
period_s = 0.8
"#;

    fn spec() -> PolicySpec {
        PolicySpec::parse(Path::new("t.toml"), SPEC).unwrap()
    }

    /// The key of the error `validate` gives.
    fn key_of(s: &PolicySpec) -> String {
        match s.validate(Path::new("t.toml")).unwrap_err() {
            ConfigError::Invalid { key, path, .. } => {
                assert_eq!(path, Path::new("t.toml"));
                key
            }
            e => panic!("not a value error: {e}"),
        }
    }

    #[test]
    fn a_consistent_spec_validates() {
        let s = spec();
        assert!(s.validate(Path::new("t.toml")).is_ok());
        assert_eq!(s.obs_input().map(|t| t.len()), Some(6));
        assert_eq!(s.ordered_terms().len(), 4);
    }

    #[test]
    fn joints_and_gains_are_a_list_xor_a_metadata_key() {
        let mut s = spec();
        s.joints.names_from_metadata = Some("dof_names".into());
        assert_eq!(key_of(&s), "joints");
        let mut s = spec();
        s.joints.default_q_rad.push(0.0);
        assert_eq!(key_of(&s), "joints.default_q_rad");
        let mut s = spec();
        s.gains.kd_nm_s_rad = None;
        assert_eq!(key_of(&s), "gains.kd_nm_s_rad");
    }

    #[test]
    fn tensors_need_one_observation_one_action_and_a_fed_back_output() {
        let mut s = spec();
        s.inputs[1].from_output = Some("nope".into());
        assert_eq!(key_of(&s), "input[1].from_output");
        let mut s = spec();
        s.outputs[1].shape = vec![1, 5];
        assert_eq!(key_of(&s), "input[1].from_output");
        let mut s = spec();
        s.outputs[0].role = TensorRole::Recurrent;
        assert_eq!(key_of(&s), "output");
        let mut s = spec();
        s.outputs[1].role = TensorRole::Observation;
        assert_eq!(key_of(&s), "output[1].role");
        let mut s = spec();
        s.inputs[1].role = TensorRole::Action;
        assert_eq!(key_of(&s), "input[1].role");
    }

    #[test]
    fn observation_terms_are_checked_in_order() {
        let mut s = spec();
        s.observation.history = 0;
        assert_eq!(key_of(&s), "observation.history");
        let mut s = spec();
        s.observation.terms[1].name = "dof_pos".into();
        assert_eq!(key_of(&s), "observation.term");
        let mut s = spec();
        s.observation.terms[3].size = None;
        assert_eq!(key_of(&s), "observation.term[3].size");
        let mut s = spec();
        s.phase = None;
        assert_eq!(key_of(&s), "observation.term[1]");
        let mut s = spec();
        s.observation.terms[0].name = "dof_position".into();
        assert_eq!(key_of(&s), "observation.term[0].source");
        let mut s = spec();
        s.observation.terms[0].source = Some(Source::MotionCommand);
        assert_eq!(key_of(&s), "motion");
    }

    #[test]
    fn phase_periods_must_be_positive() {
        let mut s = spec();
        s.phase = Some(PhaseSpec::SimTime { period_s: 0.0 });
        assert_eq!(key_of(&s), "phase.period_s");
        s.phase = Some(PhaseSpec::SimTime { period_s: f64::NAN });
        assert_eq!(key_of(&s), "phase.period_s");
        s.phase = Some(PhaseSpec::Holosoma { rate_hz: 50.0, gait_period_s: 1.0, start_rad: vec![], stand_threshold: 0.01 });
        assert_eq!(key_of(&s), "phase");
        s.phase = Some(PhaseSpec::Holosoma { rate_hz: 50.0, gait_period_s: 1.0, start_rad: vec![0.0, 3.1], stand_threshold: 0.01 });
        assert!(s.validate(Path::new("t.toml")).is_ok());
    }
}
