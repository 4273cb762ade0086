//! One skill policy: an ONNX model under its [`Contract`], with preallocated input tensors written in
//! place (qpos normalised, images converted straight from the frames) and the chunk de-normalised
//! into the caller's buffer.

use crate::contract::{Contract, ContractError};
use ort::session::Session;
use ort::value::{Tensor, TensorElementType};
use std::collections::HashMap;
use std::path::Path;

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

fn shapes(outlets: &[ort::value::Outlet]) -> Vec<(String, Vec<i64>)> {
    outlets.iter().map(|o| (o.name().to_string(), o.dtype().tensor_shape().map(|s| s.to_vec()).unwrap_or_default())).collect()
}

impl OnnxSkill {
    /// Loads `path`, reads and checks its contract against the tensors, the robot's joints and the
    /// pipeline's cameras (`camera_names` in id order, frame size).
    pub fn load(name: &str, path: &Path, intra_threads: usize, robot_joints: &[String], camera_names: &[String], frame_wh: (u32, u32)) -> Result<Self, SkillError> {
        let model = path.display().to_string();
        let merr = |m: String| SkillError::Model { model: model.clone(), message: m };
        if !path.exists() {
            return Err(merr("file not found (the committed test skill is config/skills/hit_tiny.onnx; paper-size models come from scripts/hit/export.py)".into()));
        }
        let env = rt_tracker::model::init_runtime().map_err(|e| merr(e.to_string()))?;
        let session = Session::builder(env)
            .map_err(|e| merr(format!("session builder: {e}")))?
            .with_intra_threads(intra_threads.max(1))
            .map_err(|e| merr(format!("intra threads: {e}")))?
            .with_inter_threads(1)
            .map_err(|e| merr(format!("inter threads: {e}")))?
            .commit_from_file(path)
            .map_err(|e| merr(format!("cannot load: {e}")))?;
        let mut md = HashMap::new();
        if let Ok(m) = session.metadata() {
            for k in m.custom_keys().unwrap_or_default() {
                if let Some(v) = m.custom(&k) {
                    md.insert(k, v);
                }
            }
        }
        let contract = Contract::from_metadata(&model, &md)?;
        contract.check_tensors(&shapes(session.inputs()), &shapes(session.outputs()))?;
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
        let qpos = Tensor::from_array((vec![1i64, ns as i64], vec![0f32; ns].into_boxed_slice())).map_err(|e| merr(format!("tensor: {e}")))?;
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
            .run(ort::inputs!["qpos" => &self.qpos, "image" => &self.image])
            .map_err(|e| SkillError::Model { model: model.clone(), message: format!("inference failed: {e}") })?;
        let v = outs.get("actions").ok_or_else(|| SkillError::Model { model: model.clone(), message: "no output 'actions'".into() })?;
        let (_, a) = v.try_extract_tensor::<f32>().map_err(|e| SkillError::Model { model: model.clone(), message: format!("output 'actions': {e}") })?;
        let na = self.contract.action_joints.len();
        if a.len() != out.len() || a.len() != self.contract.chunk * na {
            return Err(SkillError::Model { model, message: format!("output 'actions' has {} values, expected {}", a.len(), self.contract.chunk * na) });
        }
        let c = &self.contract;
        for (i, (o, v)) in out.iter_mut().zip(a.iter()).enumerate() {
            let j = i % na;
            *o = *v as f64 * c.action_std[j] + c.action_mean[j];
        }
        Ok(())
    }
}
