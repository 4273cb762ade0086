//! What the skill layer runs: the [`Skill`] trait (one step of a skill at a 25 Hz output step) and
//! its ONNX implementation, [`OnnxSkill`] — a HIT model under its [`Contract`], with preallocated
//! input tensors written in place (qpos normalised, images converted straight from the frames) and
//! the chunk de-normalised into the caller's buffer. The scripted experts
//! ([`crate::scripted::ScriptedSkill`]) are the other implementation.

use crate::contract::{Contract, ContractError};
use crate::scripted::Handover;
use rt_onnx::ort::session::Session;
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
    /// The image tensor camera frames go into (skills that look through the cameras).
    fn camera_image(&mut self) -> Option<CameraImage<'_>> {
        None
    }
    /// Made active: starts over, taking what the skill before it handed over.
    fn activate(&mut self, _handover: Option<Handover>) {}
    /// One output step `k` on `state` (and `objects`, when [`Skill::needs_objects`]); with `chunk`
    /// (`chunk × action_dim`, step-major, rad) also computes the chunk for steps k … k+chunk−1.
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

/// A loaded skill.
pub struct OnnxSkill {
    /// Name from the pipeline.
    pub name: String,
    /// The contract.
    pub contract: Contract,
    session: Session,
    qpos: Tensor<f32>,
    image: Tensor<f32>,
    /// Robot index of each state joint.
    pub state_index: Vec<usize>,
    /// Robot index of each action joint.
    pub action_index: Vec<usize>,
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
            return Err(merr("file not found (the committed test skill is config/skills/hit_tiny.onnx; paper-size models come from scripts/hit/export.py)".into()));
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
        let ns = contract.state_joints.len();
        let img_len = contract.cameras.len() * 3 * (contract.height_px * contract.width_px) as usize;
        let qpos =
            Tensor::from_array((vec![1i64, ns as i64], vec![0f32; ns].into_boxed_slice())).map_err(|e| merr(format!("tensor: {e}")))?;
        let image = Tensor::from_array((
            vec![1i64, contract.cameras.len() as i64, 3, contract.height_px as i64, contract.width_px as i64],
            vec![0f32; img_len].into_boxed_slice(),
        ))
        .map_err(|e| merr(format!("tensor: {e}")))?;
        Ok(Self { name: name.into(), contract, session, qpos, image, state_index, action_index })
    }

    /// Writes normalised qpos from the robot's joint positions (robot order).
    #[inline]
    pub fn set_qpos(&mut self, q_robot_rad: &[f64]) {
        let c = &self.contract;
        let q = self.qpos.extract_tensor_mut().1;
        for (i, &r) in self.state_index.iter().enumerate() {
            q[i] = ((q_robot_rad[r] - c.qpos_mean[i]) / c.qpos_std[i]) as f32;
        }
    }

    /// The image tensor's slot for contract camera `slot` (3 × H × W f32) — where
    /// [`crate::frames::frame_into_chw`] writes.
    #[inline]
    pub fn image_slot_mut(&mut self, slot: usize) -> &mut [f32] {
        let n = 3 * (self.contract.height_px * self.contract.width_px) as usize;
        &mut self.image.extract_tensor_mut().1[slot * n..(slot + 1) * n]
    }

    /// The whole image tensor's data (for tests: where frames land).
    pub fn image_data(&self) -> &[f32] {
        self.image.extract_tensor().1
    }

    /// Runs the model and writes the de-normalised chunk (`chunk × action_dim`, step-major, rad) into `out`.
    pub fn run(&mut self, out: &mut [f64]) -> Result<(), SkillError> {
        let model = self.contract.model.clone();
        let outs = self
            .session
            .run(rt_onnx::ort::inputs!["qpos" => &self.qpos, "image" => &self.image])
            .map_err(|e| SkillError::Model { model: model.clone(), message: format!("inference failed: {e}") })?;
        let v = outs.get("actions").ok_or_else(|| SkillError::Model { model: model.clone(), message: "no output 'actions'".into() })?;
        let (_, a) = v
            .try_extract_tensor::<f32>()
            .map_err(|e| SkillError::Model { model: model.clone(), message: format!("output 'actions': {e}") })?;
        let na = self.contract.action_joints.len();
        if a.len() != out.len() || a.len() != self.contract.chunk * na {
            return Err(SkillError::Model {
                model,
                message: format!("output 'actions' has {} values, expected {}", a.len(), self.contract.chunk * na),
            });
        }
        let c = &self.contract;
        for (i, (o, v)) in out.iter_mut().zip(a.iter()).enumerate() {
            let j = i % na;
            *o = *v as f64 * c.action_std[j] + c.action_mean[j];
        }
        Ok(())
    }
}

impl Skill for OnnxSkill {
    fn name(&self) -> &str {
        &self.name
    }

    fn camera_image(&mut self) -> Option<CameraImage<'_>> {
        let (width_px, height_px) = (self.contract.width_px, self.contract.height_px);
        Some(CameraImage { width_px, height_px, data: self.image.extract_tensor_mut().1 })
    }

    /// qpos from `state` (the frames are already in the image tensor), then the model, when a chunk is wanted.
    fn step(
        &mut self,
        _k: u64,
        state: &RobotState,
        _objects: Option<&ObjectStates>,
        chunk: Option<&mut [f64]>,
    ) -> anyhow::Result<[f64; 3]> {
        if let Some(out) = chunk {
            self.set_qpos(&state.q_rad);
            self.run(out)?;
        }
        Ok([0.0; 3])
    }
}
