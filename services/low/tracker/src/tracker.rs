//! The tracker's logic, without processes: a [`Policy`] (spec + model, contract checked, warmed up) bound to a
//! robot's joints becomes a [`Tracker`], which turns a [`RobotState`] and a velocity command into joint targets.
//!
//! Everything the tick needs is resolved once, at load: the observation terms with their offsets and scales,
//! and the model's tensor indices (`Tensors`, with the clip outputs present exactly when the spec's motion
//! reference is a clip). The tick path looks nothing up and cannot fail on what load validated.

use crate::math;
use crate::model::Model;
use crate::spec::*;
use crate::TrackerError;
use shared_types::{JointGains, JointTargets, MotionGoal, RobotState, MAX_JOINTS};
use std::path::{Path, PathBuf};

/// A loaded policy: spec, model (contract checked), resolved joint names, gains, default pose, action scale.
pub struct Policy {
    /// The spec.
    pub spec: PolicySpec,
    /// The spec file.
    pub spec_path: PathBuf,
    /// The model.
    pub model: Model,
    /// Policy joint names, policy order.
    pub joint_names: Vec<String>,
    /// Default pose, policy order.
    pub default_q: Vec<f64>,
    /// kp, policy order.
    pub kp: Vec<f64>,
    /// kd, policy order.
    pub kd: Vec<f64>,
    /// Action scale per joint.
    pub action_scale: Vec<f64>,
    /// Action offset per joint.
    pub action_offset: Vec<f64>,
    /// Resolved terms in observation order.
    terms: Vec<Term>,
    frame_len: usize,
    io: Tensors,
}

#[derive(Debug, Clone)]
struct Term {
    name: String,
    source: Source,
    size: usize,
    scale: Vec<f64>,
    clip: Option<f64>,
    /// Offset in the (single-frame) observation.
    offset: usize,
}

/// The model's tensor indices the tick uses, resolved (and checked against the spec) at load.
#[derive(Debug, Clone)]
struct Tensors {
    /// The observation input.
    obs_in: usize,
    /// The motion clip's time-step input, if the model has one.
    time_step_in: Option<usize>,
    /// (recurrent input, the output fed back into it).
    recurrent: Vec<(usize, usize)>,
    /// The action output (its length is the number of policy joints).
    action_out: usize,
    /// Present exactly when `[motion] reference = "clip"`.
    clip: Option<ClipOutputs>,
}

/// The outputs a clip-following policy feeds back each tick (`[motion] reference = "clip"`).
#[derive(Debug, Clone, Copy)]
struct ClipOutputs {
    /// Reference joint positions of the next step.
    pos_out: usize,
    /// Reference joint velocities.
    vel_out: usize,
    /// Reference body orientation (x, y, z, w).
    quat_out: usize,
    /// Last clip time step (holds there).
    end_step: Option<u32>,
}

/// A spec error at `key` of the spec file.
fn invalid(spec_path: &Path, key: &str, message: String) -> TrackerError {
    TrackerError::Spec(rt_common::config::ConfigError::Invalid { path: spec_path.into(), key: key.into(), message })
}

/// `len` must be the number of policy joints `n`.
fn check_len(spec_path: &Path, key: &str, len: usize, n: usize) -> Result<(), TrackerError> {
    if len != n {
        Err(invalid(spec_path, key, format!("has {len} values for {n} policy joints")))
    } else {
        Ok(())
    }
}

fn meta_list<T: serde::de::DeserializeOwned>(model: &Model, key: &str, what: &str) -> Result<T, TrackerError> {
    let raw = model
        .metadata(key)
        .ok_or_else(|| TrackerError::Model { model: model.path().into(), message: format!("{what}: metadata_props has no key '{key}'") })?;
    serde_json::from_str(raw).map_err(|e| TrackerError::Model {
        model: model.path().into(),
        message: format!("{what}: metadata '{key}' is not the expected JSON: {e}"),
    })
}

/// A list given in the spec, or read from the model's metadata under `meta_key` (`what` names that spec key).
fn list_or_metadata<T: Clone + serde::de::DeserializeOwned>(
    model: &Model,
    spec_path: &Path,
    list: Option<&T>,
    meta_key: Option<&str>,
    what: &str,
) -> Result<T, TrackerError> {
    match (list, meta_key) {
        (Some(v), _) => Ok(v.clone()),
        (None, Some(k)) => meta_list(model, k, what),
        (None, None) => Err(invalid(spec_path, what, "give the list or the `*_from_metadata` key".into())),
    }
}

/// kp and kd (policy order), from the spec or the model's metadata, one per policy joint.
fn gains(spec: &PolicySpec, spec_path: &Path, model: &Model, n: usize) -> Result<(Vec<f64>, Vec<f64>), TrackerError> {
    let g = &spec.gains;
    let kp: Vec<f64> = list_or_metadata(model, spec_path, g.kp_nm_rad.as_ref(), g.kp_from_metadata.as_deref(), "gains.kp_from_metadata")?;
    let kd: Vec<f64> = list_or_metadata(model, spec_path, g.kd_nm_s_rad.as_ref(), g.kd_from_metadata.as_deref(), "gains.kd_from_metadata")?;
    check_len(spec_path, "gains.kp", kp.len(), n)?;
    check_len(spec_path, "gains.kd", kd.len(), n)?;
    Ok((kp, kd))
}

/// The per-joint action scale (`[action] scale`).
fn action_scale(spec: &PolicySpec, spec_path: &Path, n: usize, kp: &[f64]) -> Result<Vec<f64>, TrackerError> {
    Ok(match &spec.action.scale {
        ActionScale::Scalar(s) => vec![*s; n],
        ActionScale::PerJoint(v) => {
            check_len(spec_path, "action.scale", v.len(), n)?;
            v.clone()
        }
        ActionScale::EffortOverKp { effort_over_kp, effort_nm } => {
            check_len(spec_path, "action.scale.effort_nm", effort_nm.len(), n)?;
            effort_nm.iter().zip(kp).map(|(e, k)| effort_over_kp * e / k).collect()
        }
    })
}

/// The per-joint action offset (`[action] offset`).
fn action_offset(spec: &PolicySpec, spec_path: &Path, n: usize) -> Result<Vec<f64>, TrackerError> {
    match &spec.action.offset {
        Offset::Named(s) if s == "default" => Ok(spec.joints.default_q_rad.clone()),
        Offset::Named(s) => Err(invalid(spec_path, "action.offset", format!("unknown offset '{s}' (use \"default\" or a list)"))),
        Offset::PerJoint(v) => {
            check_len(spec_path, "action.offset", v.len(), n)?;
            Ok(v.clone())
        }
    }
}

/// The observation terms in observation order, each with its size, scale and offset; and the frame length.
fn observation_terms(spec: &PolicySpec, spec_path: &Path, n: usize) -> Result<(Vec<Term>, usize), TrackerError> {
    let n_phase = match &spec.phase {
        Some(PhaseSpec::SimTime { .. }) => 1,
        Some(PhaseSpec::Holosoma { start_rad, .. }) => start_rad.len(),
        None => 0,
    };
    let mut terms = Vec::new();
    let mut off = 0;
    for (i, t) in spec.ordered_terms().into_iter().enumerate() {
        let source = t
            .source()
            .ok_or_else(|| invalid(spec_path, &format!("observation.term '{}'.source", t.name), format!("is not one of {SOURCE_NAMES}")))?;
        let natural = match source {
            Source::BaseAngVel | Source::BaseLinVel | Source::ProjectedGravity | Source::Command => 3,
            Source::CommandLinVel => 2,
            Source::CommandAngVel => 1,
            Source::DofPos | Source::DofVel | Source::Actions => n,
            Source::SinPhase | Source::CosPhase => n_phase,
            Source::MotionCommand => 2 * n,
            Source::MotionRefOriB => 6,
            Source::Zeros => t.size.unwrap_or(0),
        };
        if let Some(s) = t.size {
            if s != natural {
                return Err(invalid(
                    spec_path,
                    &format!("observation.term '{}'.size", t.name),
                    format!("is {s}, but source {source:?} gives {natural} values (term #{i} in observation order)"),
                ));
            }
        }
        let scale = match &t.scale {
            None => vec![1.0; natural],
            Some(Scale::Scalar(s)) => vec![*s; natural],
            Some(Scale::PerElement(v)) if v.len() == natural => v.clone(),
            Some(Scale::PerElement(v)) => {
                return Err(invalid(
                    spec_path,
                    &format!("observation.term '{}'.scale", t.name),
                    format!("has {} values, the term has {natural}", v.len()),
                ))
            }
        };
        terms.push(Term { name: t.name.clone(), source, size: natural, scale, clip: t.clip, offset: off });
        off += natural;
    }
    Ok((terms, off))
}

/// The terms × history must fill the observation input exactly.
fn check_obs_size(spec: &PolicySpec, spec_path: &Path, terms: &[Term], frame_len: usize) -> Result<(), TrackerError> {
    let obs_spec = spec
        .inputs
        .iter()
        .find(|t| t.role == TensorRole::Observation)
        .ok_or_else(|| invalid(spec_path, "input", "no input has role \"observation\"".into()))?;
    let want = frame_len * spec.observation.history;
    if want == obs_spec.len() {
        return Ok(());
    }
    let layout: Vec<String> = terms.iter().map(|t| format!("{}({})", t.name, t.size)).collect();
    Err(TrackerError::ObsSize {
        spec: spec_path.display().to_string(),
        tensor: obs_spec.name.clone(),
        expected: obs_spec.len(),
        found: want,
        layout: format!("{} × history {}", layout.join(" + "), spec.observation.history),
    })
}

impl Tensors {
    /// Indices of the tensors by role; the action output must have `n` values, and a clip reference needs its
    /// three outputs.
    fn resolve(spec: &PolicySpec, spec_path: &Path, n: usize) -> Result<Self, TrackerError> {
        let obs_in = spec
            .inputs
            .iter()
            .position(|t| t.role == TensorRole::Observation)
            .ok_or_else(|| invalid(spec_path, "input", "no input has role \"observation\"".into()))?;
        let time_step_in = spec.inputs.iter().position(|t| t.role == TensorRole::MotionTimeStep);
        let mut recurrent = Vec::new();
        for (i, t) in spec.inputs.iter().enumerate().filter(|(_, t)| t.role == TensorRole::Recurrent) {
            let key = format!("input[{i}].from_output");
            let src = t
                .from_output
                .as_deref()
                .ok_or_else(|| invalid(spec_path, &key, format!("recurrent input '{}' needs `from_output`", t.name)))?;
            let out = spec
                .outputs
                .iter()
                .position(|o| o.name == src)
                .ok_or_else(|| invalid(spec_path, &key, format!("no [[output]] named '{src}'")))?;
            recurrent.push((i, out));
        }
        let find_role = |r: TensorRole| spec.outputs.iter().position(|o| o.role == r);
        let action_out =
            find_role(TensorRole::Action).ok_or_else(|| invalid(spec_path, "output", "no output has role \"action\"".into()))?;
        let action = &spec.outputs[action_out];
        if action.len() != n {
            return Err(invalid(
                spec_path,
                "output.action.shape",
                format!("action output '{}' has {} values for {n} policy joints", action.name, action.len()),
            ));
        }
        let clip = match &spec.motion {
            Some(m) if m.reference == Reference::Clip => {
                match (
                    find_role(TensorRole::MotionJointPos),
                    find_role(TensorRole::MotionJointVel),
                    find_role(TensorRole::MotionRefQuatXyzw),
                ) {
                    (Some(pos_out), Some(vel_out), Some(quat_out)) => {
                        Some(ClipOutputs { pos_out, vel_out, quat_out, end_step: m.end_step })
                    }
                    _ => {
                        return Err(invalid(
                            spec_path,
                            "motion.reference",
                            "\"clip\" needs outputs with roles motion_joint_pos, motion_joint_vel, motion_ref_quat_xyzw".into(),
                        ))
                    }
                }
            }
            _ => None,
        };
        Ok(Self { obs_in, time_step_in, recurrent, action_out, clip })
    }
}

impl Policy {
    /// Loads the spec's model (or `model_override`), checks the tensor contract, resolves joints/gains/scales and
    /// the observation layout, and runs one warm-up inference (zeros).
    pub fn load(spec: PolicySpec, spec_path: &Path, model_override: Option<&Path>) -> Result<Self, TrackerError> {
        let model_path = model_override.map(Path::to_path_buf).unwrap_or_else(|| spec.model.clone());
        let mut model = Model::load(&model_path, &spec.inputs, &spec.outputs)?;
        let j = &spec.joints;
        let joint_names: Vec<String> =
            list_or_metadata(&model, spec_path, j.names.as_ref(), j.names_from_metadata.as_deref(), "joints.names_from_metadata")?;
        let n = joint_names.len();
        check_len(spec_path, "joints.default_q_rad", j.default_q_rad.len(), n)?;
        let (kp, kd) = gains(&spec, spec_path, &model, n)?;
        let action_scale = action_scale(&spec, spec_path, n, &kp)?;
        let action_offset = action_offset(&spec, spec_path, n)?;
        let (terms, frame_len) = observation_terms(&spec, spec_path, n)?;
        check_obs_size(&spec, spec_path, &terms, frame_len)?;
        let io = Tensors::resolve(&spec, spec_path, n)?;
        // Warm-up: zeros in every input (the motion time step at its start).
        for i in 0..spec.inputs.len() {
            model.input_mut(i).fill(0.0);
        }
        model.run()?;
        Ok(Self {
            default_q: spec.joints.default_q_rad.clone(),
            spec,
            spec_path: spec_path.into(),
            model,
            joint_names,
            kp,
            kd,
            action_scale,
            action_offset,
            terms,
            frame_len,
            io,
        })
    }

    /// Observation size (one frame × history).
    pub fn obs_size(&self) -> usize {
        self.frame_len * self.spec.observation.history
    }

    /// "name(size)" of every term in observation order.
    pub fn layout(&self) -> Vec<String> {
        self.terms.iter().map(|t| format!("{}({})", t.name, t.size)).collect()
    }
}

/// Largest kp the skill layer may set for an external joint, N·m/rad (the G1 arm's stiffest
/// sensible PD; the locomotion policy's own arm kp is ~14–17).
pub const MAX_EXTERNAL_KP: f64 = 150.0;
/// Largest kd the skill layer may set for an external joint, N·m·s/rad.
pub const MAX_EXTERNAL_KD: f64 = 10.0;

/// Options from the pipeline's `[tracker]`.
#[derive(Debug, Clone, Default)]
pub struct TrackerOptions {
    /// Robot joints whose targets come from an external motion goal.
    pub external_joints: Vec<String>,
    /// Feed the policy, for external joints, its own last target as `dof_pos` and 0 as `dof_vel`
    /// instead of the measured values (`tracker.external_obs_nominal`).
    pub external_obs_nominal: bool,
}

/// Result of one tick.
#[derive(Debug, Clone, Copy, Default)]
pub struct TickInfo {
    /// The policy ran (false: default pose at start).
    pub ran: bool,
    /// Inference time, ns (0 when it did not run).
    pub inference_ns: u64,
    /// Mean |q − q_ref| over the policy joints at this tick (when a joint reference exists).
    pub q_ref_err: Option<f64>,
}

/// A policy bound to a robot's joints; all buffers preallocated.
pub struct Tracker {
    /// The policy.
    pub policy: Policy,
    n: usize,
    n_robot: usize,
    /// Robot index of policy joint i.
    map: Vec<usize>,
    /// Robot joints with external targets.
    external: Vec<usize>,
    /// Per policy joint: observe the policy's own last target instead of the measured joint.
    nominal_obs: Vec<bool>,
    goal_q: [f64; MAX_JOINTS],
    goal_mask: [u8; MAX_JOINTS],
    /// The external goal's weight over the policy's own targets for the external joints (1: the goal).
    goal_weight: f64,
    /// The skill layer's gains for external joints (robot order), where `ext_gain_mask` is set.
    ext_kp: [f64; MAX_JOINTS],
    ext_kd: [f64; MAX_JOINTS],
    ext_gain_mask: [u8; MAX_JOINTS],
    q_init: [f64; MAX_JOINTS],
    // State.
    prev_action: Vec<f64>,
    target: Vec<f64>,
    frame: Vec<f32>,
    history: Vec<f32>,
    hist_head: usize,
    phase: Vec<f64>,
    standing: bool,
    started: bool,
    motion_cmd: Vec<f64>,
    motion_cmd0: Vec<f64>,
    ref_quat_wxyz: [f64; 4],
    ref_quat0_wxyz: [f64; 4],
    motion_yaw: f64,
    robot_yaw: f64,
    time_step: u32,
    q_ref_valid: bool,
    command: [f64; 3],
}

fn state_q(s: &RobotState, i: usize) -> f64 {
    s.q_rad[i]
}

impl Tracker {
    /// Binds `policy` to the robot joints `robot_joints` (robot order). A policy joint missing from the robot is an
    /// error naming it. `q_init` (robot order) is the pose sent for robot joints the policy does not command.
    pub fn new(policy: Policy, robot_joints: &[String], q_init: Option<&[f64]>, opts: &TrackerOptions) -> Result<Self, TrackerError> {
        let n = policy.joint_names.len();
        if robot_joints.len() > MAX_JOINTS {
            return Err(TrackerError::Joint(format!(
                "the robot has {} joints, more than the payload capacity {MAX_JOINTS}",
                robot_joints.len()
            )));
        }
        let mut map = Vec::with_capacity(n);
        for name in &policy.joint_names {
            match robot_joints.iter().position(|r| r == name) {
                Some(i) => {
                    if map.contains(&i) {
                        return Err(TrackerError::Joint(format!("policy joint '{name}' appears twice in the policy's joint list")));
                    }
                    map.push(i)
                }
                None => {
                    return Err(TrackerError::Joint(format!(
                        "policy joint '{name}' (spec {}) is not a joint of the robot; the robot has: {}",
                        policy.spec_path.display(),
                        robot_joints.join(", ")
                    )))
                }
            }
        }
        let mut external = Vec::new();
        for name in &opts.external_joints {
            let Some(r) = robot_joints.iter().position(|j| j == name) else {
                return Err(TrackerError::Joint(format!(
                    "tracker.external_joints: '{name}' is not a joint of the robot; the robot has: {}",
                    robot_joints.join(", ")
                )));
            };
            if !map.contains(&r) {
                return Err(TrackerError::Joint(format!(
                    "tracker.external_joints: '{name}' is not a joint of policy {} (its gains are unknown)",
                    policy.spec.name
                )));
            }
            external.push(r);
        }
        let mut qi = [0.0; MAX_JOINTS];
        if let Some(q) = q_init {
            for (d, s) in qi.iter_mut().zip(q) {
                *d = *s;
            }
        }
        let nominal_obs: Vec<bool> = map.iter().map(|r| opts.external_obs_nominal && external.contains(r)).collect();
        let frame_len = policy.frame_len;
        let hist = policy.spec.observation.history;
        let mut t = Self {
            n,
            n_robot: robot_joints.len(),
            nominal_obs,
            map,
            external,
            goal_q: [0.0; MAX_JOINTS],
            goal_mask: [0; MAX_JOINTS],
            goal_weight: 1.0,
            ext_kp: [0.0; MAX_JOINTS],
            ext_kd: [0.0; MAX_JOINTS],
            ext_gain_mask: [0; MAX_JOINTS],
            q_init: qi,
            prev_action: vec![0.0; n],
            target: policy.action_offset.clone(),
            frame: vec![0.0; frame_len],
            history: vec![0.0; frame_len * hist],
            hist_head: 0,
            phase: Vec::with_capacity(phase_start(&policy.spec.phase).len()),
            standing: false,
            started: false,
            motion_cmd: vec![0.0; 2 * n],
            motion_cmd0: vec![0.0; 2 * n],
            ref_quat_wxyz: [1.0, 0.0, 0.0, 0.0],
            ref_quat0_wxyz: [1.0, 0.0, 0.0, 0.0],
            motion_yaw: 0.0,
            robot_yaw: 0.0,
            time_step: 0,
            q_ref_valid: false,
            command: [0.0; 3],
            policy,
        };
        t.init_motion()?;
        t.reset();
        Ok(t)
    }

    /// The clip's reference at its start step (clip mode), from one inference with zero observation.
    fn init_motion(&mut self) -> Result<(), TrackerError> {
        let Some(start_step) = self.policy.spec.motion.as_ref().map(|m| m.start_step) else {
            return Ok(());
        };
        let n = self.n;
        match self.policy.io.clip {
            Some(c) => {
                let p = &mut self.policy;
                for i in 0..p.spec.inputs.len() {
                    p.model.input_mut(i).fill(0.0);
                }
                if let Some(ts) = p.io.time_step_in {
                    p.model.input_mut(ts).fill(start_step as f32);
                }
                p.model.run()?;
                self.ref_quat0_wxyz = read_clip(&p.model, c, n, &mut self.motion_cmd0);
            }
            None => {
                for i in 0..n {
                    self.motion_cmd0[i] = self.policy.default_q[i];
                    self.motion_cmd0[n + i] = 0.0;
                }
            }
        }
        Ok(())
    }

    /// Back to the start: zero previous action, recurrent state, history, phase, motion clip at its start.
    /// Allocates nothing (it runs on a RESET state, in the tick loop).
    pub fn reset(&mut self) {
        self.prev_action.fill(0.0);
        self.target.copy_from_slice(&self.policy.action_offset);
        self.history.fill(0.0);
        self.hist_head = 0;
        for k in 0..self.policy.io.recurrent.len() {
            let inp = self.policy.io.recurrent[k].0;
            self.policy.model.input_mut(inp).fill(0.0);
        }
        self.phase.clear();
        self.phase.extend_from_slice(phase_start(&self.policy.spec.phase));
        self.standing = false;
        self.started = false;
        self.motion_cmd.copy_from_slice(&self.motion_cmd0);
        self.ref_quat_wxyz = self.ref_quat0_wxyz;
        self.time_step = self.policy.spec.motion.as_ref().map(|m| m.start_step).unwrap_or(0);
        self.q_ref_valid = false;
        self.ext_gain_mask = [0; MAX_JOINTS];
    }

    /// Policy joints.
    pub fn n_policy(&self) -> usize {
        self.n
    }

    /// The policy joint → robot index map.
    pub fn joint_map(&self) -> &[usize] {
        &self.map
    }

    /// The observation fed at the last tick that ran (the model's input buffer).
    pub fn last_obs(&self) -> &[f32] {
        self.policy.model.input(self.policy.io.obs_in)
    }

    /// The last raw action (after clipping), policy order.
    pub fn last_action(&self) -> &[f64] {
        &self.prev_action
    }

    /// The last targets, policy order (before external overrides).
    pub fn last_target(&self) -> &[f64] {
        &self.target
    }

    /// The joint reference followed at the last tick (policy order), when the policy has one.
    pub fn q_ref(&self) -> Option<&[f64]> {
        self.q_ref_valid.then(|| &self.motion_cmd[..self.n])
    }

    /// Sets the external motion goal (robot order) for `external_joints`, evaluated at sim time
    /// `t_s`: q_ref + dq_ref·(t − t_goal), with t − t_goal clamped to [0, `max_ahead_s`] — the
    /// skill layer's 25 Hz q_ref interpolated to the policy rate (its dq_ref is the slope to its next step).
    pub fn set_external_goal_at(&mut self, g: &MotionGoal, t_s: f64, max_ahead_s: f64) {
        let ahead = (t_s - g.header.sim_time_ns as f64 * 1e-9).clamp(0.0, max_ahead_s.max(0.0));
        self.set_external_goal(g);
        if ahead > 0.0 {
            for i in 0..MAX_JOINTS {
                if self.goal_mask[i] != 0 && g.dq_ref_rad_s[i].is_finite() {
                    self.goal_q[i] += g.dq_ref_rad_s[i] * ahead;
                }
            }
        }
    }

    /// The external goal's weight for the external joints, 0..1 (1: the goal; 0: the policy's own targets).
    pub fn set_external_weight(&mut self, w: f64) {
        self.goal_weight = if w.is_finite() { w.clamp(0.0, 1.0) } else { 0.0 };
    }

    /// Sets the external motion goal (robot order) for `external_joints`.
    pub fn set_external_goal(&mut self, g: &MotionGoal) {
        self.goal_q = g.q_ref_rad;
        self.goal_mask = g.q_ref_mask;
        let n = (g.n_joints as usize).min(MAX_JOINTS);
        for m in self.goal_mask[n..].iter_mut() {
            *m = 0;
        }
    }

    /// Sets the skill layer's gains for `external_joints` (robot order): where `g.mask` is set and the
    /// values are finite, kp is clamped to [0, [`MAX_EXTERNAL_KP`]] and kd to [0, [`MAX_EXTERNAL_KD`]];
    /// elsewhere (and for non-external joints) the policy's gains stay.
    pub fn set_external_gains(&mut self, g: &JointGains) {
        let n = (g.n_joints as usize).min(MAX_JOINTS);
        self.ext_gain_mask = [0; MAX_JOINTS];
        for &r in &self.external {
            if r < n && g.mask[r] != 0 && g.kp_nm_rad[r].is_finite() && g.kd_nm_s_rad[r].is_finite() {
                self.ext_kp[r] = g.kp_nm_rad[r].clamp(0.0, MAX_EXTERNAL_KP);
                self.ext_kd[r] = g.kd_nm_s_rad[r].clamp(0.0, MAX_EXTERNAL_KD);
                self.ext_gain_mask[r] = 1;
            }
        }
    }

    /// Back to the policy's gains for every external joint.
    pub fn clear_external_gains(&mut self) {
        self.ext_gain_mask = [0; MAX_JOINTS];
    }

    fn body_quat(&self, s: &RobotState) -> [f64; 4] {
        match self.policy.spec.motion.as_ref().map(|m| m.body) {
            Some(BodyOrientation::Imu) => s.imu_quat_wxyz,
            _ => s.torso_quat_wxyz,
        }
    }

    /// One policy tick on state `s` with velocity command `command` (vx, vy, yaw rate). With `run == false` the
    /// targets are the default pose (zero action) and nothing advances (recurrent state, phase, clip).
    ///
    /// The steps, in holosoma's / unitree_rl_gym's order: clamp the command, capture the yaw offsets at the first
    /// tick that runs, advance the phase, build the frame, push it into the history (→ the observation input),
    /// infer, feed the recurrent state back, map the action to targets, follow the clip. No allocation.
    #[inline]
    pub fn tick(&mut self, s: &RobotState, command: [f64; 3], run: bool) -> Result<TickInfo, TrackerError> {
        if !run {
            self.target.copy_from_slice(&self.policy.action_offset);
            return Ok(TickInfo::default());
        }
        let cmd = self.clamped(command);
        self.command = cmd;
        if !self.started {
            self.started = true;
            self.capture_yaw_offsets(s);
        }
        self.advance_phase(s, cmd);
        self.fill_frame(s, cmd);
        self.push_history();
        if let Some(ts) = self.policy.io.time_step_in {
            let v = self.time_step as f32;
            self.policy.model.input_mut(ts).fill(v);
        }
        // The joint reference this tick follows (for the report and the motion goal).
        self.q_ref_valid = self.policy.spec.motion.is_some();
        let q_ref_err = self.q_ref_valid.then(|| self.q_ref_error(s));
        let t0 = rt_common::time::monotonic_ns();
        self.policy.model.run()?;
        let inference_ns = rt_common::time::monotonic_ns() - t0;
        for k in 0..self.policy.io.recurrent.len() {
            let (inp, out) = self.policy.io.recurrent[k];
            self.policy.model.feed_back(out, inp);
        }
        self.apply_action();
        self.follow_clip();
        Ok(TickInfo { ran: true, inference_ns, q_ref_err })
    }

    /// The command clamped to the spec's `[command] clamp`.
    #[inline]
    fn clamped(&self, command: [f64; 3]) -> [f64; 3] {
        let mut cmd = command;
        if let Some(c) = self.policy.spec.command.clamp {
            for i in 0..3 {
                cmd[i] = cmd[i].clamp(-c[i], c[i]);
            }
        }
        cmd
    }

    /// First tick that runs: capture the yaw offsets (holosoma captures them when the policy starts).
    fn capture_yaw_offsets(&mut self, s: &RobotState) {
        let Some((reference, remove_yaw_offset)) = self.policy.spec.motion.as_ref().map(|m| (m.reference, m.remove_yaw_offset)) else {
            return;
        };
        let body = self.body_quat(s);
        if reference == Reference::DefaultPose {
            self.ref_quat0_wxyz = body;
            self.ref_quat_wxyz = body;
        }
        if remove_yaw_offset {
            self.robot_yaw = math::yaw(body);
            self.motion_yaw = math::yaw(self.ref_quat_wxyz);
        } else {
            self.robot_yaw = 0.0;
            self.motion_yaw = 0.0;
        }
    }

    /// The gait phase (holosoma advances it before building the observation).
    #[inline]
    fn advance_phase(&mut self, s: &RobotState, cmd: [f64; 3]) {
        match &self.policy.spec.phase {
            Some(PhaseSpec::Holosoma { rate_hz, gait_period_s, start_rad, stand_threshold }) => {
                let dphi = 2.0 * std::f64::consts::PI / (rate_hz * gait_period_s);
                let pi = std::f64::consts::PI;
                for p in self.phase.iter_mut() {
                    *p = (*p + dphi + pi) % (2.0 * pi) - pi;
                }
                if (cmd[0] * cmd[0] + cmd[1] * cmd[1]).sqrt() < *stand_threshold && cmd[2].abs() < *stand_threshold {
                    self.phase.fill(pi);
                    self.standing = true;
                } else if self.standing {
                    self.phase.copy_from_slice(start_rad);
                    self.standing = false;
                }
            }
            Some(PhaseSpec::SimTime { period_s }) => {
                let t = s.header.sim_time_ns as f64 * 1e-9;
                self.phase[0] = (t % period_s) / period_s;
            }
            None => {}
        }
    }

    /// This tick's observation frame (every term scaled and clipped) into `self.frame`.
    #[inline]
    fn fill_frame(&mut self, s: &RobotState, cmd: [f64; 3]) {
        let two_pi_mul = matches!(self.policy.spec.phase, Some(PhaseSpec::SimTime { .. }));
        let ori6 = if self.policy.terms.iter().any(|t| t.source == Source::MotionRefOriB) {
            let body = math::remove_yaw(self.body_quat(s), self.robot_yaw);
            let reference = math::remove_yaw(self.ref_quat_wxyz, self.motion_yaw);
            math::ori_6d(body, reference)
        } else {
            [0.0; 6]
        };
        let p = &self.policy;
        for t in &p.terms {
            let dst = &mut self.frame[t.offset..t.offset + t.size];
            for k in 0..t.size {
                let v = match t.source {
                    Source::BaseAngVel => s.imu_gyro_rad_s[k],
                    Source::BaseLinVel => math::rotate_inverse(s.base_quat_wxyz_in_world, s.base_lin_vel_in_world_m_s)[k],
                    Source::ProjectedGravity => math::projected_gravity(s.imu_quat_wxyz)[k],
                    Source::Command => cmd[k],
                    Source::CommandLinVel => cmd[k],
                    Source::CommandAngVel => cmd[2],
                    Source::DofPos if self.nominal_obs[k] => self.target[k] - p.default_q[k],
                    Source::DofVel if self.nominal_obs[k] => 0.0,
                    Source::DofPos => state_q(s, self.map[k]) - p.default_q[k],
                    Source::DofVel => s.dq_rad_s[self.map[k]],
                    Source::Actions => self.prev_action[k],
                    Source::SinPhase => {
                        if two_pi_mul {
                            (2.0 * std::f64::consts::PI * self.phase[k]).sin()
                        } else {
                            self.phase[k].sin()
                        }
                    }
                    Source::CosPhase => {
                        if two_pi_mul {
                            (2.0 * std::f64::consts::PI * self.phase[k]).cos()
                        } else {
                            self.phase[k].cos()
                        }
                    }
                    Source::MotionCommand => self.motion_cmd[k],
                    Source::MotionRefOriB => ori6[k],
                    Source::Zeros => 0.0,
                };
                let mut v = v * t.scale[k];
                if let Some(c) = t.clip {
                    v = v.clamp(-c, c);
                }
                dst[k] = v as f32;
            }
        }
    }

    /// The frame into the history ring, then the history (oldest → newest) into the observation input.
    #[inline]
    fn push_history(&mut self) {
        let p = &mut self.policy;
        let h = p.spec.observation.history;
        let fl = p.frame_len;
        let head = self.hist_head;
        self.history[head * fl..(head + 1) * fl].copy_from_slice(&self.frame);
        self.hist_head = (head + 1) % h;
        let obs = p.model.input_mut(p.io.obs_in);
        // Frames oldest → newest: slots hist_head, hist_head+1, … (mod h).
        match p.spec.observation.history_layout {
            HistoryLayout::PerFrame => {
                for j in 0..h {
                    let slot = (self.hist_head + j) % h;
                    obs[j * fl..(j + 1) * fl].copy_from_slice(&self.history[slot * fl..(slot + 1) * fl]);
                }
            }
            HistoryLayout::PerTerm => {
                let mut o = 0;
                for t in &p.terms {
                    for j in 0..h {
                        let slot = (self.hist_head + j) % h;
                        let src = slot * fl + t.offset;
                        obs[o..o + t.size].copy_from_slice(&self.history[src..src + t.size]);
                        o += t.size;
                    }
                }
            }
        }
    }

    /// Mean |q − q_ref| over the policy joints (the reference this tick follows).
    #[inline]
    fn q_ref_error(&self, s: &RobotState) -> f64 {
        let n = self.n;
        let mut e = 0.0;
        for i in 0..n {
            e += (state_q(s, self.map[i]) - self.motion_cmd[i]).abs();
        }
        e / n as f64
    }

    /// The action output (clipped) → the previous action and the targets.
    #[inline]
    fn apply_action(&mut self) {
        let p = &self.policy;
        let a = p.model.output(p.io.action_out);
        for (i, &ai) in a.iter().enumerate().take(self.n) {
            let mut v = ai as f64;
            if let Some(c) = p.spec.action.clip {
                v = v.clamp(-c, c);
            }
            self.prev_action[i] = v;
            self.target[i] = p.action_offset[i] + p.action_scale[i] * v;
        }
    }

    /// Clip mode: the model's reference outputs become the next tick's reference; the time step advances (and
    /// holds at the clip's end step).
    #[inline]
    fn follow_clip(&mut self) {
        let Some(c) = self.policy.io.clip else {
            return;
        };
        self.ref_quat_wxyz = read_clip(&self.policy.model, c, self.n, &mut self.motion_cmd);
        let next = self.time_step + 1;
        self.time_step = match c.end_step {
            Some(e) if next > e => e,
            _ => next,
        };
    }

    /// Writes the targets of the last tick (robot order) into `out` (header fields other than those set by the
    /// caller are left alone). Policy joints get mask 1; external joints take the latest motion goal's q_ref where
    /// its mask is set.
    #[inline]
    pub fn fill_targets(&self, out: &mut JointTargets) {
        out.n_joints = self.n_robot as u32;
        for j in 0..self.n_robot {
            out.q_rad[j] = self.q_init[j];
            out.dq_rad_s[j] = 0.0;
            out.kp_nm_rad[j] = 0.0;
            out.kd_nm_s_rad[j] = 0.0;
            out.tau_ff_nm[j] = 0.0;
            out.mask[j] = 0;
        }
        let p = &self.policy;
        // The policy's default pose (what a held policy sends) for the PD's state machine; q_init elsewhere.
        out.default_q_rad[..self.n_robot].copy_from_slice(&self.q_init[..self.n_robot]);
        out.flags |= JointTargets::DEFAULT_POSE;
        for i in 0..self.n {
            let r = self.map[i];
            out.default_q_rad[r] = p.action_offset[i];
            out.q_rad[r] = self.target[i];
            out.kp_nm_rad[r] = p.kp[i];
            out.kd_nm_s_rad[r] = p.kd[i];
            out.mask[r] = 1;
        }
        for &r in &self.external {
            if self.goal_mask[r] != 0 {
                let w = self.goal_weight;
                out.q_rad[r] = if w >= 1.0 { self.goal_q[r] } else { w * self.goal_q[r] + (1.0 - w) * out.q_rad[r] };
            }
            if self.ext_gain_mask[r] != 0 {
                out.kp_nm_rad[r] = self.ext_kp[r];
                out.kd_nm_s_rad[r] = self.ext_kd[r];
            }
        }
    }

    /// Writes what the tracker follows: the velocity command and, when the policy has one, the joint reference.
    #[inline]
    pub fn fill_motion_goal(&self, out: &mut MotionGoal) {
        out.vx_m_s = self.command[0];
        out.vy_m_s = self.command[1];
        out.yaw_rate_rad_s = self.command[2];
        out.n_joints = self.n_robot as u32;
        if self.q_ref_valid {
            let n = self.n;
            for i in 0..n {
                let r = self.map[i];
                out.q_ref_rad[r] = self.motion_cmd[i];
                out.dq_ref_rad_s[r] = self.motion_cmd[n + i];
                out.q_ref_mask[r] = 1;
            }
        }
    }
}

/// The start phases of a phase generator (reset and start).
fn phase_start(phase: &Option<PhaseSpec>) -> &[f64] {
    match phase {
        Some(PhaseSpec::Holosoma { start_rad, .. }) => start_rad,
        Some(PhaseSpec::SimTime { .. }) => &[0.0],
        None => &[],
    }
}

/// Reads a clip policy's reference outputs: joint positions then velocities into `motion_cmd` (2n values);
/// returns the reference orientation (w, x, y, z).
#[inline]
fn read_clip(model: &Model, c: ClipOutputs, n: usize, motion_cmd: &mut [f64]) -> [f64; 4] {
    let pos = model.output(c.pos_out);
    let vel = model.output(c.vel_out);
    for i in 0..n {
        motion_cmd[i] = pos[i] as f64;
        motion_cmd[n + i] = vel[i] as f64;
    }
    let q = model.output(c.quat_out);
    [q[3] as f64, q[0] as f64, q[1] as f64, q[2] as f64]
}
