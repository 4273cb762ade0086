//! The skill contract `hit/2`, read from the ONNX model's metadata (`metadata_props`; written by
//! `scripts/hit/export.py`) and checked against the model's tensors, the robot and the cameras
//! before anything runs. A mismatch names the model, what was expected and what was found.
//!
//! | key | value |
//! |---|---|
//! | `g1rt.contract` | `"hit/2"` |
//! | `g1rt.skill` | skill name |
//! | `g1rt.cameras` | JSON list of camera names in input order |
//! | `g1rt.image_hw` | JSON `[H, W]` |
//! | `g1rt.state_joints` | JSON list of robot joint names forming `qpos` and `qvel` |
//! | `g1rt.action_joints` | JSON list of robot joint names of the action dims |
//! | `g1rt.joint_mask` | JSON list of 0/1 per action joint (1 = driven from this skill) |
//! | `g1rt.inputs` | JSON list of the graph's input names, each one of [`ALLOWED_INPUTS`] |
//! | `g1rt.outputs` | JSON list, exactly [`OUTPUTS`] |
//! | `g1rt.chunk` | chunk length, e.g. `"50"` |
//! | `g1rt.rate_hz` | output rate, e.g. `"25"` |
//!
//! Every tensor is f32 with batch 1, in SI units: the graph normalises its inputs and de-normalises
//! its outputs itself (the statistics are constants inside it). A learned skill sees only what a
//! real G1 measures ([`ALLOWED_INPUTS`]); an input of any other name (object poses, the pelvis world
//! pose, another skill's memory) is refused by name. The scripted experts
//! ([`crate::scripted`]) are not under this contract: they read privileged sim state and say so.

use std::collections::HashMap;

/// Contract version this runtime reads.
pub const CONTRACT: &str = "hit/2";

/// One input a learned skill may take.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum InputKind {
    /// `image` [1, n_cam, 3, H, W]: RGB in [0, 1], cameras in `g1rt.cameras` order.
    Image,
    /// `qpos` [1, n_state]: measured joint positions, rad.
    Qpos,
    /// `qvel` [1, n_state]: measured joint velocities, rad/s.
    Qvel,
    /// `gyro` [1, 3]: pelvis IMU angular velocity in the IMU frame, rad/s.
    Gyro,
    /// `gravity` [1, 3]: unit gravity direction in the IMU frame, R(q_imu)ᵀ·(0, 0, −1).
    Gravity,
    /// `yaw_since_start` [1, 1]: yaw turned since the skill started (integrated gyro), rad.
    YawSinceStart,
    /// `last_command` [1, 3]: vx m/s, vy m/s, yaw rate rad/s published at the previous step.
    LastCommand,
    /// `time_since_start` [1, 1]: s since the skill's first step.
    TimeSinceStart,
}

/// The inputs a learned skill may take, by tensor name: nothing else (see the module docs).
pub const ALLOWED_INPUTS: [(&str, InputKind); 8] = [
    ("image", InputKind::Image),
    ("qpos", InputKind::Qpos),
    ("qvel", InputKind::Qvel),
    ("gyro", InputKind::Gyro),
    ("gravity", InputKind::Gravity),
    ("yaw_since_start", InputKind::YawSinceStart),
    ("last_command", InputKind::LastCommand),
    ("time_since_start", InputKind::TimeSinceStart),
];

/// The outputs, in this order: `actions` [1, chunk, n_action] (q_ref, rad) and `root_command`
/// [1, chunk, 3] (vx m/s, vy m/s, yaw rate rad/s).
pub const OUTPUTS: [&str; 2] = ["actions", "root_command"];

impl InputKind {
    /// The tensor name.
    pub fn name(self) -> &'static str {
        ALLOWED_INPUTS.iter().find(|(_, k)| *k == self).map_or("?", |(n, _)| n)
    }

    fn from_name(name: &str) -> Option<Self> {
        ALLOWED_INPUTS.iter().find(|(n, _)| *n == name).map(|(_, k)| *k)
    }
}

fn allowed_list() -> String {
    ALLOWED_INPUTS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
}

/// Why a skill model was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ContractError {
    /// A metadata key is missing.
    #[error("skill model {model}: no '{key}' in its ONNX metadata (export it with scripts/hit/export.py, which writes the contract); keys present: [{present}]")]
    Missing {
        /// Model.
        model: String,
        /// Key.
        key: &'static str,
        /// Keys present.
        present: String,
    },
    /// A metadata value does not parse.
    #[error("skill model {model}: metadata '{key}' = {value:?} is not {expected}")]
    Bad {
        /// Model.
        model: String,
        /// Key.
        key: &'static str,
        /// Value.
        value: String,
        /// What it should be.
        expected: &'static str,
    },
    /// The model asks for an input a learned skill may not have.
    #[error("skill model {model}: input '{input}' is not an input a learned skill may take (privileged or unknown state: a real G1 has no such measurement); allowed: {allowed}")]
    NotAllowed {
        /// Model.
        model: String,
        /// The refused input.
        input: String,
        /// The allowed names.
        allowed: String,
    },
    /// Something disagrees.
    #[error("skill model {model}: {what}: expected {expected}, found {found}")]
    Mismatch {
        /// Model.
        model: String,
        /// What.
        what: String,
        /// Expected.
        expected: String,
        /// Found.
        found: String,
    },
}

/// A parsed, self-consistent contract.
#[derive(Debug, Clone, PartialEq)]
pub struct Contract {
    /// Model file.
    pub model: String,
    /// Skill name.
    pub skill: String,
    /// Camera names in input order.
    pub cameras: Vec<String>,
    /// Image height, px.
    pub height_px: u32,
    /// Image width, px.
    pub width_px: u32,
    /// qpos / qvel joints (robot names).
    pub state_joints: Vec<String>,
    /// Action joints (robot names).
    pub action_joints: Vec<String>,
    /// 1 = driven.
    pub joint_mask: Vec<u8>,
    /// The inputs the model takes, in `g1rt.inputs` order.
    pub inputs: Vec<InputKind>,
    /// Steps per chunk.
    pub chunk: usize,
    /// Output rate, Hz.
    pub rate_hz: f64,
}

impl Contract {
    /// Parses the metadata of `model`.
    pub fn from_metadata(model: &str, md: &HashMap<String, String>) -> Result<Self, ContractError> {
        let mut keys: Vec<&str> = md.keys().map(String::as_str).collect();
        keys.sort();
        let present = keys.join(", ");
        let get = |key: &'static str| -> Result<&str, ContractError> {
            md.get(key).map(String::as_str).ok_or_else(|| ContractError::Missing { model: model.into(), key, present: present.clone() })
        };
        let bad = |key: &'static str, value: &str, expected: &'static str| ContractError::Bad {
            model: model.into(),
            key,
            value: value.into(),
            expected,
        };
        let version = get("g1rt.contract")?;
        if version != CONTRACT {
            return Err(ContractError::Mismatch {
                model: model.into(),
                what: "contract version (g1rt.contract)".into(),
                expected: format!("{CONTRACT} (named inputs without privileged state, actions and root_command out; re-export with scripts/hit/export.py)"),
                found: version.into(),
            });
        }
        let strings = |key: &'static str| -> Result<Vec<String>, ContractError> {
            let v = get(key)?;
            serde_json::from_str(v).map_err(|_| bad(key, v, "a JSON list of strings"))
        };
        let hw_s = get("g1rt.image_hw")?;
        let hw: [u32; 2] = serde_json::from_str(hw_s).map_err(|_| bad("g1rt.image_hw", hw_s, "a JSON [height, width]"))?;
        let mask_s = get("g1rt.joint_mask")?;
        let joint_mask: Vec<u8> = serde_json::from_str(mask_s).map_err(|_| bad("g1rt.joint_mask", mask_s, "a JSON list of 0/1"))?;
        let chunk_s = get("g1rt.chunk")?;
        let chunk: usize = chunk_s.trim().parse().map_err(|_| bad("g1rt.chunk", chunk_s, "a positive integer"))?;
        let rate_s = get("g1rt.rate_hz")?;
        let rate_hz: f64 = rate_s.trim().parse().map_err(|_| bad("g1rt.rate_hz", rate_s, "a number"))?;
        let inputs = Self::parse_inputs(model, &strings("g1rt.inputs")?)?;
        let outputs = strings("g1rt.outputs")?;
        if outputs != OUTPUTS {
            return Err(ContractError::Mismatch {
                model: model.into(),
                what: "outputs (g1rt.outputs): a learned skill gives q_ref and the root motion goal for every chunk step".into(),
                expected: format!("{OUTPUTS:?}"),
                found: format!("{outputs:?}"),
            });
        }
        let c = Contract {
            model: model.into(),
            skill: get("g1rt.skill")?.to_string(),
            cameras: strings("g1rt.cameras")?,
            height_px: hw[0],
            width_px: hw[1],
            state_joints: strings("g1rt.state_joints")?,
            action_joints: strings("g1rt.action_joints")?,
            joint_mask,
            inputs,
            chunk,
            rate_hz,
        };
        c.check_self()?;
        Ok(c)
    }

    /// Each name of `g1rt.inputs` must be an allowed input, once.
    fn parse_inputs(model: &str, names: &[String]) -> Result<Vec<InputKind>, ContractError> {
        let mut out = Vec::with_capacity(names.len());
        for n in names {
            let k = InputKind::from_name(n).ok_or_else(|| ContractError::NotAllowed {
                model: model.into(),
                input: n.clone(),
                allowed: allowed_list(),
            })?;
            if out.contains(&k) {
                return Err(ContractError::Bad { model: model.into(), key: "g1rt.inputs", value: n.clone(), expected: "each input once" });
            }
            out.push(k);
        }
        if out.is_empty() {
            return Err(ContractError::Bad { model: model.into(), key: "g1rt.inputs", value: "[]".into(), expected: "at least one input" });
        }
        Ok(out)
    }

    /// Whether the model takes `k`.
    pub fn takes(&self, k: InputKind) -> bool {
        self.inputs.contains(&k)
    }

    fn mismatch(&self, what: impl Into<String>, expected: impl ToString, found: impl ToString) -> ContractError {
        ContractError::Mismatch { model: self.model.clone(), what: what.into(), expected: expected.to_string(), found: found.to_string() }
    }

    fn check_self(&self) -> Result<(), ContractError> {
        let ns = self.state_joints.len();
        let na = self.action_joints.len();
        let needs_cams = self.takes(InputKind::Image);
        let cams_ok = !needs_cams || (!self.cameras.is_empty() && self.height_px > 0 && self.width_px > 0);
        if ns == 0 || na == 0 || self.chunk == 0 || !cams_ok {
            return Err(self.mismatch(
                "sizes (state joints, action joints, chunk, cameras, image)",
                "all non-zero",
                format!("{ns}, {na}, {}, {}, {}×{}", self.chunk, self.cameras.len(), self.height_px, self.width_px),
            ));
        }
        if self.joint_mask.len() != na {
            return Err(self.mismatch("length of g1rt.joint_mask", na, self.joint_mask.len()));
        }
        if !(self.rate_hz > 0.0 && self.rate_hz.is_finite()) {
            return Err(self.mismatch("g1rt.rate_hz", "> 0", self.rate_hz));
        }
        Ok(())
    }

    /// The shape input `k` must have.
    pub fn input_shape(&self, k: InputKind) -> Vec<i64> {
        let ns = self.state_joints.len() as i64;
        match k {
            InputKind::Image => vec![1, self.cameras.len() as i64, 3, self.height_px as i64, self.width_px as i64],
            InputKind::Qpos | InputKind::Qvel => vec![1, ns],
            InputKind::Gyro | InputKind::Gravity | InputKind::LastCommand => vec![1, 3],
            InputKind::YawSinceStart | InputKind::TimeSinceStart => vec![1, 1],
        }
    }

    /// Checks the model's tensors (`name → dims`, −1 = dynamic) against the contract: every graph
    /// input is listed in `g1rt.inputs` (so allowed), every listed one exists with its shape, and
    /// both outputs exist with theirs.
    pub fn check_tensors(&self, inputs: &[(String, Vec<i64>)], outputs: &[(String, Vec<i64>)]) -> Result<(), ContractError> {
        let fmt = |v: &[(String, Vec<i64>)]| v.iter().map(|(n, d)| format!("{n} {d:?}")).collect::<Vec<_>>().join(", ");
        for (name, _) in inputs {
            match InputKind::from_name(name) {
                None => return Err(ContractError::NotAllowed { model: self.model.clone(), input: name.clone(), allowed: allowed_list() }),
                Some(k) if !self.takes(k) => {
                    return Err(self.mismatch(
                        format!("graph input '{name}'"),
                        "listed in g1rt.inputs",
                        "not listed (the contract must name every input the graph takes)",
                    ))
                }
                Some(_) => {}
            }
        }
        let want_in: Vec<(&str, Vec<i64>)> = self.inputs.iter().map(|&k| (k.name(), self.input_shape(k))).collect();
        let want_out =
            [("actions", vec![1, self.chunk as i64, self.action_joints.len() as i64]), ("root_command", vec![1, self.chunk as i64, 3])];
        for (kind, want, have) in [("input", &want_in[..], inputs), ("output", &want_out[..], outputs)] {
            for (name, dims) in want {
                let Some((_, found)) = have.iter().find(|(n, _)| n == name) else {
                    return Err(self.mismatch(
                        format!("{kind} tensor '{name}'"),
                        format!("{dims:?}"),
                        format!("no such {kind}; the model has: {}", fmt(have)),
                    ));
                };
                let ok = found.len() == dims.len() && found.iter().zip(dims).all(|(f, d)| *f < 0 || f == d);
                if !ok {
                    return Err(self.mismatch(
                        format!("shape of {kind} tensor '{name}' (from the contract's cameras, image_hw, joints and chunk)"),
                        format!("{dims:?}"),
                        format!("{found:?}"),
                    ));
                }
            }
        }
        Ok(())
    }
    /// Indices of the state joints in the robot's joint order.
    pub fn state_index(&self, robot_joints: &[String]) -> Result<Vec<usize>, ContractError> {
        self.index_of(&self.state_joints, robot_joints, "g1rt.state_joints")
    }

    /// Indices of the action joints in the robot's joint order.
    pub fn action_index(&self, robot_joints: &[String]) -> Result<Vec<usize>, ContractError> {
        self.index_of(&self.action_joints, robot_joints, "g1rt.action_joints")
    }

    fn index_of(&self, names: &[String], robot: &[String], key: &str) -> Result<Vec<usize>, ContractError> {
        names
            .iter()
            .map(|n| {
                robot.iter().position(|r| r == n).ok_or_else(|| {
                    self.mismatch(
                        format!("joint '{n}' of {key}"),
                        format!("one of the robot's {} joints", robot.len()),
                        "not on this robot (model/robot mismatch)",
                    )
                })
            })
            .collect()
    }

    /// Checks the cameras the pipeline renders (names in id order, size) against the contract.
    pub fn check_cameras(&self, names: &[String], width_px: u32, height_px: u32) -> Result<Vec<usize>, ContractError> {
        if !self.takes(InputKind::Image) {
            return Ok(Vec::new());
        }
        if names.len() != self.cameras.len() {
            return Err(self.mismatch(
                "camera count",
                format!("{} ({})", self.cameras.len(), self.cameras.join(", ")),
                format!("{} in the pipeline's [cameras] ({})", names.len(), names.join(", ")),
            ));
        }
        if (width_px, height_px) != (self.width_px, self.height_px) {
            return Err(self.mismatch(
                "image size",
                format!("{}×{} (g1rt.image_hw)", self.width_px, self.height_px),
                format!("{width_px}×{height_px} in [cameras]"),
            ));
        }
        self.cameras
            .iter()
            .map(|c| {
                names.iter().position(|n| n == c).ok_or_else(|| {
                    self.mismatch(format!("camera '{c}'"), "a camera of the pipeline's [cameras] names", format!("[{}]", names.join(", ")))
                })
            })
            .collect()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub fn good_metadata() -> HashMap<String, String> {
        let mut m = HashMap::new();
        let j = |n: usize, p: &str| serde_json::to_string(&(0..n).map(|i| format!("{p}{i}")).collect::<Vec<_>>()).unwrap();
        m.insert("g1rt.contract".into(), "hit/2".into());
        m.insert("g1rt.skill".into(), "pick".into());
        m.insert("g1rt.cameras".into(), r#"["cam_left","cam_right"]"#.into());
        m.insert("g1rt.image_hw".into(), "[240, 320]".into());
        m.insert("g1rt.state_joints".into(), j(3, "j"));
        m.insert("g1rt.action_joints".into(), j(2, "j"));
        m.insert("g1rt.joint_mask".into(), "[1, 0]".into());
        m.insert(
            "g1rt.inputs".into(),
            r#"["image","qpos","qvel","gyro","gravity","yaw_since_start","last_command","time_since_start"]"#.into(),
        );
        m.insert("g1rt.outputs".into(), r#"["actions","root_command"]"#.into());
        m.insert("g1rt.chunk".into(), "50".into());
        m.insert("g1rt.rate_hz".into(), "25".into());
        m
    }

    /// Tensor names and shapes.
    type Shapes = Vec<(String, Vec<i64>)>;

    fn tensors(c: &Contract) -> (Shapes, Shapes) {
        let ins = c.inputs.iter().map(|&k| (k.name().to_string(), c.input_shape(k))).collect();
        let outs = vec![("actions".into(), vec![1, 50, 2]), ("root_command".into(), vec![1, 50, 3])];
        (ins, outs)
    }

    #[test]
    fn a_good_contract_parses_with_every_allowed_input() {
        let c = Contract::from_metadata("m.onnx", &good_metadata()).unwrap();
        assert_eq!((c.height_px, c.width_px, c.chunk), (240, 320, 50));
        assert_eq!(c.inputs.len(), 8);
        assert_eq!(c.input_shape(InputKind::Qvel), vec![1, 3]);
        let (ins, outs) = tensors(&c);
        c.check_tensors(&ins, &outs).unwrap();
    }

    #[test]
    fn a_privileged_input_is_refused_by_name_in_the_metadata_and_in_the_graph() {
        let mut m = good_metadata();
        m.insert("g1rt.inputs".into(), r#"["image","qpos","object_poses"]"#.into());
        let e = Contract::from_metadata("m.onnx", &m).unwrap_err();
        assert!(matches!(&e, ContractError::NotAllowed { input, .. } if input == "object_poses"), "{e}");
        let s = e.to_string();
        assert!(s.contains("'object_poses'") && s.contains("privileged") && s.contains("time_since_start"), "{s}");
        // A graph input the metadata does not list is refused too, named.
        let c = Contract::from_metadata("m.onnx", &good_metadata()).unwrap();
        let (mut ins, outs) = tensors(&c);
        ins.push(("base_pos_in_world_m".into(), vec![1, 3]));
        let e = c.check_tensors(&ins, &outs).unwrap_err().to_string();
        assert!(e.contains("'base_pos_in_world_m'") && e.contains("privileged"), "{e}");
        let mut m = good_metadata();
        m.insert("g1rt.inputs".into(), r#"["image","qpos"]"#.into());
        let c = Contract::from_metadata("m.onnx", &m).unwrap();
        let (_, outs) = tensors(&c);
        let ins = vec![("image".into(), vec![1, 2, 3, 240, 320]), ("qpos".into(), vec![1, 3]), ("qvel".into(), vec![1, 3])];
        let e = c.check_tensors(&ins, &outs).unwrap_err().to_string();
        assert!(e.contains("'qvel'") && e.contains("not listed"), "{e}");
    }

    #[test]
    fn the_old_contract_and_a_missing_root_command_are_refused() {
        let mut m = good_metadata();
        m.insert("g1rt.contract".into(), "hit/1".into());
        let e = Contract::from_metadata("m.onnx", &m).unwrap_err().to_string();
        assert!(e.contains("hit/2") && e.contains("hit/1") && e.contains("re-export"), "{e}");
        let mut m = good_metadata();
        m.insert("g1rt.outputs".into(), r#"["actions"]"#.into());
        let e = Contract::from_metadata("m.onnx", &m).unwrap_err().to_string();
        assert!(e.contains("root_command") && e.contains("root motion goal"), "{e}");
        let c = Contract::from_metadata("m.onnx", &good_metadata()).unwrap();
        let (ins, _) = tensors(&c);
        let e = c.check_tensors(&ins, &[("actions".into(), vec![1, 50, 2])]).unwrap_err().to_string();
        assert!(e.contains("output tensor 'root_command'"), "{e}");
    }

    #[test]
    fn missing_metadata_names_the_key_and_how_to_fix() {
        let e = Contract::from_metadata("m.onnx", &HashMap::new()).unwrap_err().to_string();
        assert!(e.contains("g1rt.contract") && e.contains("scripts/hit/export.py"), "{e}");
        let mut m = good_metadata();
        m.remove("g1rt.inputs");
        let e = Contract::from_metadata("m.onnx", &m).unwrap_err().to_string();
        assert!(e.contains("'g1rt.inputs'"), "{e}");
    }

    #[test]
    fn wrong_lengths_and_types_are_named() {
        let mut m = good_metadata();
        m.insert("g1rt.joint_mask".into(), "[1]".into());
        let e = Contract::from_metadata("m.onnx", &m).unwrap_err().to_string();
        assert!(e.contains("g1rt.joint_mask") && e.contains("expected 2, found 1"), "{e}");
        let mut m = good_metadata();
        m.insert("g1rt.chunk".into(), "fifty".into());
        let e = Contract::from_metadata("m.onnx", &m).unwrap_err().to_string();
        assert!(e.contains("g1rt.chunk") && e.contains("positive integer"), "{e}");
    }

    #[test]
    fn camera_count_size_and_joint_mismatches_are_refused() {
        let c = Contract::from_metadata("m.onnx", &good_metadata()).unwrap();
        let e = c.check_cameras(&["cam_left".into()], 320, 240).unwrap_err().to_string();
        assert!(e.contains("camera count") && e.contains("expected 2") && e.contains("found 1"), "{e}");
        let e = c.check_cameras(&["cam_left".into(), "cam_right".into()], 640, 480).unwrap_err().to_string();
        assert!(e.contains("320×240") && e.contains("640×480"), "{e}");
        let e = c.state_index(&["j0".into(), "j1".into()]).unwrap_err().to_string();
        assert!(e.contains("joint 'j2'") && e.contains("model/robot mismatch"), "{e}");
        let e = c
            .check_tensors(
                &[("qpos".into(), vec![1, 12]), ("image".into(), vec![1, 2, 3, 240, 320])],
                &[("actions".into(), vec![1, 50, 2]), ("root_command".into(), vec![1, 50, 3])],
            )
            .unwrap_err()
            .to_string();
        assert!(e.contains("'qpos'") && e.contains("[1, 3]") && e.contains("[1, 12]"), "{e}");
    }
}
