//! What the skill layer runs: the [`Skill`] trait (one step of a skill at a 25 Hz output step) and
//! its ONNX implementation, [`OnnxSkill`] — a HIT model under its [`Contract`] (`hit/2`), with
//! preallocated input tensors written in place (the allowed inputs only: images converted straight
//! from the frames, joint state, IMU, [`Proprio`]'s integrated yaw, the last command, the time since
//! the skill started) and its chunk of q_ref and root commands written into the caller's buffer. The
//! scripted experts ([`crate::scripted::ScriptedSkill`]) are the other implementation.

use crate::contract::{Contract, ContractError, InputKind};
use crate::scripted::Handover;
use rt_onnx::ort::session::Session;
use rt_onnx::ort::session::SessionInputValue;
use rt_onnx::ort::value::{Tensor, TensorElementType};
use rt_onnx::SessionConfig;
use shared_types::{ObjectStates, RobotState};
use std::path::Path;

/// The camera input of a skill: where [`crate::frames::frame_into_chw`] writes each contract camera's
/// frame (slot `i` is `data[i·3·H·W .. (i+1)·3·H·W]`).
pub struct CameraImage<'a> {
    /// Image width the contract expects, px.
    pub width_px: u32,
    /// Image height the contract expects, px.
    pub height_px: u32,
    /// The whole image tensor (slots × 3 × H × W f32).
    pub data: &'a mut [f32],
}

impl CameraImage<'_> {
    /// The tensor slot of contract camera `slot` (3 × H × W f32).
    pub fn slot_mut(&mut self, slot: usize) -> &mut [f32] {
        let n = 3 * (self.width_px * self.height_px) as usize;
        &mut self.data[slot * n..(slot + 1) * n]
    }
}

/// One skill as the skill layer's step function sees it ([`crate::layer`]). A host calls
/// [`Skill::activate`] when the skill is made active, then [`Skill::step`] at the output steps it is
/// queried at: every step for a skill whose [`Skill::steps_every_tick`] is true (lockstep), else only
/// when the chunk executor wants a chunk.
pub trait Skill: Send {
    /// Name from the pipeline.
    fn name(&self) -> &str;
    /// Whether the skill advances at every output step (a scripted phase machine and its locomotion
    /// command), not only when a chunk is wanted. Lockstep steps it every step; realtime at its queries.
    fn steps_every_tick(&self) -> bool {
        false
    }
    /// Whether [`Skill::step`] needs the sim's privileged object poses (`<run>/sim/objects`).
    fn needs_objects(&self) -> bool {
        false
    }
    /// Whether the chunk it writes carries root commands: `chunk × action_dim` joint values, then
    /// `chunk × 3` (vx m/s, vy m/s, yaw rate rad/s) — a learned skill's whole-body output, played by
    /// the chunk executor like its q_ref. False: the command [`Skill::step`] returns is the step's.
    fn chunk_commands(&self) -> bool {
        false
    }
    /// The command the skill layer published at the previous step (given before each step).
    fn set_last_command(&mut self, _command: [f64; 3]) {}
    /// The image tensor camera frames go into (skills that look through the cameras).
    fn camera_image(&mut self) -> Option<CameraImage<'_>> {
        None
    }
    /// Made active: starts over, taking what the skill before it handed over.
    fn activate(&mut self, _handover: Option<Handover>) {}
    /// One output step `k` on `state` (and `objects`, when [`Skill::needs_objects`]); with `chunk`
    /// (`chunk × action_dim`, step-major, rad; then `chunk × 3` commands when
    /// [`Skill::chunk_commands`]) also computes the chunk for steps k … k+chunk−1.
    /// Returns the locomotion command (vx m/s, vy m/s, yaw rate rad/s).
    fn step(&mut self, k: u64, state: &RobotState, objects: Option<&ObjectStates>, chunk: Option<&mut [f64]>) -> anyhow::Result<[f64; 3]>;
    /// What this skill hands to the next one, as of its last step (None before its first step).
    fn handover(&self) -> Option<Handover> {
        None
    }
    /// Its entry in the report's `inputs.scripted` (None: no entry).
    fn report(&self) -> Option<serde_json::Value> {
        None
    }
}

/// Why a skill could not be loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum SkillError {
    /// Contract.
    #[error(transparent)]
    Contract(#[from] ContractError),
    /// ONNX Runtime or file.
    #[error("skill model {model}: {message}")]
    Model {
        /// Model.
        model: String,
        /// What.
        message: String,
    },
}

/// The proprioceptive inputs a learned skill has beyond the joint state, kept from the states it is
/// stepped on since it started: the yaw turned (the IMU's angular velocity about the world vertical,
/// ω · R(q_imu)ᵀ·ẑ, integrated with the trapezoid rule), the time since its first step and the last
/// command published. No pose: only what the G1's IMU and encoders measure.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Proprio {
    /// Sim time of the first step since activation, ns.
    start_ns: Option<u64>,
    last_ns: u64,
    last_yaw_rate_rad_s: f64,
    /// Yaw turned since the start, rad.
    pub yaw_since_start_rad: f64,
    /// s since the first step.
    pub time_since_start_s: f64,
    /// Gravity direction in the IMU frame (unit).
    pub gravity_in_imu: [f64; 3],
    /// The command published at the previous step (vx m/s, vy m/s, yaw rate rad/s).
    pub last_command: [f64; 3],
}

impl Proprio {
    /// Starts over (the skill was made active).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// Takes the state of a step (a state not newer than the last one changes nothing).
    pub fn update(&mut self, s: &RobotState) {
        let [w, x, y, z] = s.imu_quat_wxyz;
        let n2 = w * w + x * x + y * y + z * z;
        let (w, x, y, z) = if n2 > 1e-12 {
            let n = n2.sqrt();
            (w / n, x / n, y / n, z / n)
        } else {
            (1.0, 0.0, 0.0, 0.0)
        };
        // World z in the IMU frame: the third row of R(q).
        let up = [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)];
        self.gravity_in_imu = [-up[0], -up[1], -up[2]];
        let g = s.imu_gyro_rad_s;
        let rate = g[0] * up[0] + g[1] * up[1] + g[2] * up[2];
        let t = s.header.sim_time_ns;
        match self.start_ns {
            None => {
                self.start_ns = Some(t);
                self.yaw_since_start_rad = 0.0;
            }
            Some(_) if t > self.last_ns => {
                let dt_s = (t - self.last_ns) as f64 * 1e-9;
                self.yaw_since_start_rad += 0.5 * (rate + self.last_yaw_rate_rad_s) * dt_s;
            }
            Some(_) => return,
        }
        self.last_ns = t;
        self.last_yaw_rate_rad_s = rate;
        self.time_since_start_s = self.start_ns.map_or(0.0, |t0| (t - t0) as f64 * 1e-9);
    }
}

/// A loaded skill.
pub struct OnnxSkill {
    /// Name from the pipeline.
    pub name: String,
    /// The contract.
    pub contract: Contract,
    session: Session,
    /// One tensor per contract input, in `g1rt.inputs` order.
    inputs: Vec<(InputKind, Tensor<f32>)>,
    /// Robot index of each state joint.
    pub state_index: Vec<usize>,
    /// Robot index of each action joint.
    pub action_index: Vec<usize>,
    /// Yaw, time and last command since activation.
    pub proprio: Proprio,
}

impl OnnxSkill {
    /// Loads `path`, reads and checks its contract against the tensors, the robot's joints and the
    /// pipeline's cameras (`camera_names` in id order, frame size).
    pub fn load(
        name: &str,
        path: &Path,
        intra_threads: usize,
        robot_joints: &[String],
        camera_names: &[String],
        frame_wh: (u32, u32),
    ) -> Result<Self, SkillError> {
        let model = path.display().to_string();
        let merr = |m: String| SkillError::Model { model: model.clone(), message: m };
        if !path.exists() {
            return Err(merr("file not found (the committed test skill is config/skills/hit_tiny.onnx, the committed learned skills are in config/skills/learned/; others come from scripts/hit/train_skills.py or export.py)".into()));
        }
        rt_onnx::init_runtime().map_err(|e| merr(format!("ONNX Runtime: {e}")))?;
        let session = rt_onnx::build_session(path, SessionConfig { intra_threads, inter_threads: 1 }).map_err(|e| merr(e.to_string()))?;
        let md = rt_onnx::read_metadata(&session);
        let contract = Contract::from_metadata(&model, &md)?;
        contract.check_tensors(&rt_onnx::outlet_shapes(session.inputs()), &rt_onnx::outlet_shapes(session.outputs()))?;
        for o in session.inputs().iter().chain(session.outputs()) {
            if o.dtype().tensor_type() != Some(TensorElementType::Float32) {
                return Err(merr(format!("tensor '{}' is {:?}, the contract needs f32", o.name(), o.dtype().tensor_type())));
            }
        }
        let state_index = contract.state_index(robot_joints)?;
        let action_index = contract.action_index(robot_joints)?;
        contract.check_cameras(camera_names, frame_wh.0, frame_wh.1)?;
        let mut inputs = Vec::with_capacity(contract.inputs.len());
        for &k in &contract.inputs {
            let shape = contract.input_shape(k);
            let n = shape.iter().product::<i64>() as usize;
            let t =
                Tensor::from_array((shape, vec![0f32; n].into_boxed_slice())).map_err(|e| merr(format!("tensor '{}': {e}", k.name())))?;
            inputs.push((k, t));
        }
        Ok(Self { name: name.into(), contract, session, inputs, state_index, action_index, proprio: Proprio::default() })
    }

    fn input_mut(&mut self, k: InputKind) -> Option<&mut [f32]> {
        self.inputs.iter_mut().find(|(kk, _)| *kk == k).map(|(_, t)| t.extract_tensor_mut().1)
    }

    /// Writes the non-image inputs from `state` (robot order, SI units) and [`OnnxSkill::proprio`].
    pub fn set_state(&mut self, state: &RobotState) {
        let p = self.proprio;
        let idx = &self.state_index;
        for (k, t) in self.inputs.iter_mut() {
            let v = t.extract_tensor_mut().1;
            match k {
                InputKind::Image => {}
                InputKind::Qpos => idx.iter().zip(v.iter_mut()).for_each(|(&r, o)| *o = state.q_rad[r] as f32),
                InputKind::Qvel => idx.iter().zip(v.iter_mut()).for_each(|(&r, o)| *o = state.dq_rad_s[r] as f32),
                InputKind::Gyro => v.iter_mut().zip(state.imu_gyro_rad_s).for_each(|(o, g)| *o = g as f32),
                InputKind::Gravity => v.iter_mut().zip(p.gravity_in_imu).for_each(|(o, g)| *o = g as f32),
                InputKind::YawSinceStart => v[0] = p.yaw_since_start_rad as f32,
                InputKind::LastCommand => v.iter_mut().zip(p.last_command).for_each(|(o, c)| *o = c as f32),
                InputKind::TimeSinceStart => v[0] = p.time_since_start_s as f32,
            }
        }
    }

    /// The image tensor's slot for contract camera `slot` (3 × H × W f32) — where
    /// [`crate::frames::frame_into_chw`] writes.
    #[inline]
    pub fn image_slot_mut(&mut self, slot: usize) -> &mut [f32] {
        let n = 3 * (self.contract.height_px * self.contract.width_px) as usize;
        let img = self.input_mut(InputKind::Image).unwrap_or_default();
        &mut img[slot * n..(slot + 1) * n]
    }

    /// The whole image tensor's data (for tests: where frames land; empty without an image input).
    pub fn image_data(&self) -> &[f32] {
        self.inputs.iter().find(|(k, _)| *k == InputKind::Image).map_or(&[], |(_, t)| t.extract_tensor().1)
    }

    /// Values [`OnnxSkill::run`] writes: `chunk × n_action` q_ref, then `chunk × 3` commands.
    pub fn chunk_values(&self) -> usize {
        self.contract.chunk * (self.contract.action_joints.len() + 3)
    }

    /// Runs the model: `out[..chunk·n_action]` = q_ref (step-major, rad), `out[chunk·n_action..]` =
    /// root commands (step-major: vx m/s, vy m/s, yaw rate rad/s). Runs on the inference thread (or
    /// inline in lockstep), never in the 25 Hz loop.
    pub fn run(&mut self, out: &mut [f64]) -> Result<(), SkillError> {
        let model = self.contract.model.clone();
        let err = |m: String| SkillError::Model { model: model.clone(), message: m };
        let (l, na) = (self.contract.chunk, self.contract.action_joints.len());
        if out.len() != l * (na + 3) {
            return Err(err(format!("chunk buffer of {} values, expected {}", out.len(), l * (na + 3))));
        }
        let feed: Vec<(&str, SessionInputValue<'_>)> = self.inputs.iter().map(|(k, t)| (k.name(), t.into())).collect();
        let outs = self.session.run(feed).map_err(|e| err(format!("inference failed: {e}")))?;
        let (q_out, c_out) = out.split_at_mut(l * na);
        for (name, dst) in [("actions", q_out), ("root_command", c_out)] {
            let v = outs.get(name).ok_or_else(|| err(format!("no output '{name}'")))?;
            let (_, a) = v.try_extract_tensor::<f32>().map_err(|e| err(format!("output '{name}': {e}")))?;
            if a.len() != dst.len() {
                return Err(err(format!("output '{name}' has {} values, expected {}", a.len(), dst.len())));
            }
            for (o, v) in dst.iter_mut().zip(a) {
                if !v.is_finite() {
                    return Err(err(format!("output '{name}' is not finite ({v}): the skill's chunk is refused")));
                }
                *o = *v as f64;
            }
        }
        Ok(())
    }
}

impl Skill for OnnxSkill {
    fn name(&self) -> &str {
        &self.name
    }

    /// Stepped at every step (lockstep) so that its yaw integrates the IMU at 25 Hz.
    fn steps_every_tick(&self) -> bool {
        true
    }

    fn chunk_commands(&self) -> bool {
        true
    }

    fn set_last_command(&mut self, command: [f64; 3]) {
        self.proprio.last_command = command;
    }

    fn camera_image(&mut self) -> Option<CameraImage<'_>> {
        let (width_px, height_px) = (self.contract.width_px, self.contract.height_px);
        self.input_mut(InputKind::Image).map(|data| CameraImage { width_px, height_px, data })
    }

    fn activate(&mut self, _handover: Option<Handover>) {
        self.proprio.reset();
    }

    /// The proprioception from `state` (the frames are already in the image tensor), then the
    /// model, when a chunk is wanted. The command is the chunk's (the layer plays it).
    fn step(
        &mut self,
        _k: u64,
        state: &RobotState,
        _objects: Option<&ObjectStates>,
        chunk: Option<&mut [f64]>,
    ) -> anyhow::Result<[f64; 3]> {
        self.proprio.update(state);
        if let Some(out) = chunk {
            self.set_state(state);
            self.run(out)?;
        }
        Ok([0.0; 3])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(t_s: f64, quat: [f64; 4], gyro: [f64; 3]) -> RobotState {
        let mut s = <RobotState as shared_types::Payload>::zeroed();
        s.header.sim_time_ns = (t_s * 1e9).round() as u64;
        s.imu_quat_wxyz = quat;
        s.imu_gyro_rad_s = gyro;
        s
    }

    #[test]
    fn yaw_integrates_the_gyro_about_the_world_vertical_and_time_counts_from_the_first_step() {
        let mut p = Proprio::default();
        // Upright, turning at 0.5 rad/s: 2 s of 25 Hz steps → 1 rad.
        for k in 0..=50 {
            p.update(&state(3.0 + k as f64 * 0.04, [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.5]));
        }
        assert!((p.yaw_since_start_rad - 1.0).abs() < 1e-9, "{}", p.yaw_since_start_rad);
        assert!((p.time_since_start_s - 2.0).abs() < 1e-9);
        assert_eq!(p.gravity_in_imu, [0.0, 0.0, -1.0]);
        // Pitched 90° about y: the IMU's x axis points down; a turn about world z shows on gyro x.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let mut p = Proprio::default();
        for k in 0..=25 {
            p.update(&state(k as f64 * 0.04, [h, 0.0, h, 0.0], [-0.4, 0.0, 0.0]));
        }
        assert!((p.yaw_since_start_rad - 0.4).abs() < 1e-9, "{}", p.yaw_since_start_rad);
        assert!((p.gravity_in_imu[0] - 1.0).abs() < 1e-9, "{:?}", p.gravity_in_imu);
        // A repeated state changes nothing; reset starts over.
        let before = p;
        p.update(&state(1.0, [h, 0.0, h, 0.0], [-9.0, 0.0, 0.0]));
        assert_eq!(p, before);
        p.reset();
        p.update(&state(7.0, [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0]));
        assert_eq!((p.yaw_since_start_rad, p.time_since_start_s), (0.0, 0.0));
    }
}
