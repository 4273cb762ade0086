//! The skill contract, read from the ONNX model's metadata (`metadata_props`; written by
//! `scripts/hit/export.py`) and checked against the model's tensors, the robot and the cameras
//! before anything runs. A mismatch names the model, what was expected and what was found.
//!
//! | key | value |
//! |---|---|
//! | `g1rt.contract` | `"hit/1"` |
//! | `g1rt.skill` | skill name |
//! | `g1rt.cameras` | JSON list of camera names in input order |
//! | `g1rt.image_hw` | JSON `[H, W]` |
//! | `g1rt.state_joints` | JSON list of robot joint names forming `qpos` |
//! | `g1rt.action_joints` | JSON list of robot joint names of the action dims |
//! | `g1rt.joint_mask` | JSON list of 0/1 per action joint (1 = driven from this skill) |
//! | `g1rt.qpos_mean`, `g1rt.qpos_std`, `g1rt.action_mean`, `g1rt.action_std` | JSON float lists |
//! | `g1rt.chunk` | chunk length, e.g. `"50"` |
//! | `g1rt.rate_hz` | output rate, e.g. `"25"` |
//!
//! Tensors: input `qpos` f32 `[1, state_dim]` (normalised by the runtime), input `image` f32
//! `[1, n_cam, 3, H, W]` (RGB in [0, 1]), output `actions` f32 `[1, chunk, action_dim]` (normalised;
//! the runtime de-normalises a·std + mean).

use std::collections::HashMap;

/// Contract version this runtime reads.
pub const CONTRACT: &str = "hit/1";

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
    /// qpos joints (robot names).
    pub state_joints: Vec<String>,
    /// Action joints (robot names).
    pub action_joints: Vec<String>,
    /// 1 = driven.
    pub joint_mask: Vec<u8>,
    /// qpos normalisation.
    pub qpos_mean: Vec<f64>,
    /// qpos normalisation (clipped ≥ 1e-2 here too).
    pub qpos_std: Vec<f64>,
    /// Action de-normalisation.
    pub action_mean: Vec<f64>,
    /// Action de-normalisation.
    pub action_std: Vec<f64>,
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
                expected: CONTRACT.into(),
                found: version.into(),
            });
        }
        let strings = |key: &'static str| -> Result<Vec<String>, ContractError> {
            let v = get(key)?;
            serde_json::from_str(v).map_err(|_| bad(key, v, "a JSON list of strings"))
        };
        let floats = |key: &'static str| -> Result<Vec<f64>, ContractError> {
            let v = get(key)?;
            serde_json::from_str(v).map_err(|_| bad(key, v, "a JSON list of numbers"))
        };
        let hw_s = get("g1rt.image_hw")?;
        let hw: [u32; 2] = serde_json::from_str(hw_s).map_err(|_| bad("g1rt.image_hw", hw_s, "a JSON [height, width]"))?;
        let mask_s = get("g1rt.joint_mask")?;
        let joint_mask: Vec<u8> = serde_json::from_str(mask_s).map_err(|_| bad("g1rt.joint_mask", mask_s, "a JSON list of 0/1"))?;
        let chunk_s = get("g1rt.chunk")?;
        let chunk: usize = chunk_s.trim().parse().map_err(|_| bad("g1rt.chunk", chunk_s, "a positive integer"))?;
        let rate_s = get("g1rt.rate_hz")?;
        let rate_hz: f64 = rate_s.trim().parse().map_err(|_| bad("g1rt.rate_hz", rate_s, "a number"))?;
        let c = Contract {
            model: model.into(),
            skill: get("g1rt.skill")?.to_string(),
            cameras: strings("g1rt.cameras")?,
            height_px: hw[0],
            width_px: hw[1],
            state_joints: strings("g1rt.state_joints")?,
            action_joints: strings("g1rt.action_joints")?,
            joint_mask,
            qpos_mean: floats("g1rt.qpos_mean")?,
            qpos_std: floats("g1rt.qpos_std")?.into_iter().map(|s| s.max(1e-2)).collect(),
            action_mean: floats("g1rt.action_mean")?,
            action_std: floats("g1rt.action_std")?,
            chunk,
            rate_hz,
        };
        c.check_self()?;
        Ok(c)
    }

    fn mismatch(&self, what: impl Into<String>, expected: impl ToString, found: impl ToString) -> ContractError {
        ContractError::Mismatch { model: self.model.clone(), what: what.into(), expected: expected.to_string(), found: found.to_string() }
    }

    fn check_self(&self) -> Result<(), ContractError> {
        let ns = self.state_joints.len();
        let na = self.action_joints.len();
        if ns == 0 || na == 0 || self.chunk == 0 || self.cameras.is_empty() || self.height_px == 0 || self.width_px == 0 {
            return Err(self.mismatch(
                "sizes (state joints, action joints, chunk, cameras, image)",
                "all non-zero",
                format!("{ns}, {na}, {}, {}, {}×{}", self.chunk, self.cameras.len(), self.height_px, self.width_px),
            ));
        }
        for (key, len, n) in [
            ("g1rt.qpos_mean", self.qpos_mean.len(), ns),
            ("g1rt.qpos_std", self.qpos_std.len(), ns),
            ("g1rt.action_mean", self.action_mean.len(), na),
            ("g1rt.action_std", self.action_std.len(), na),
            ("g1rt.joint_mask", self.joint_mask.len(), na),
        ] {
            if len != n {
                return Err(self.mismatch(format!("length of {key}"), n, len));
            }
        }
        if !(self.rate_hz > 0.0 && self.rate_hz.is_finite()) {
            return Err(self.mismatch("g1rt.rate_hz", "> 0", self.rate_hz));
        }
        for v in self.qpos_mean.iter().chain(&self.qpos_std).chain(&self.action_mean).chain(&self.action_std) {
            if !v.is_finite() {
                return Err(self.mismatch("normalisation statistics", "finite numbers", v));
            }
        }
        Ok(())
    }

    /// Checks the model's tensor shapes (`name → dims`, −1 = dynamic) against the contract.
    pub fn check_tensors(&self, inputs: &[(String, Vec<i64>)], outputs: &[(String, Vec<i64>)]) -> Result<(), ContractError> {
        let want_in = [
            ("qpos", vec![1, self.state_joints.len() as i64]),
            ("image", vec![1, self.cameras.len() as i64, 3, self.height_px as i64, self.width_px as i64]),
        ];
        let want_out = [("actions", vec![1, self.chunk as i64, self.action_joints.len() as i64])];
        let fmt = |v: &[(String, Vec<i64>)]| v.iter().map(|(n, d)| format!("{n} {d:?}")).collect::<Vec<_>>().join(", ");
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
        if inputs.len() != 2 {
            return Err(self.mismatch("model inputs", "exactly qpos and image", fmt(inputs)));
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
        m.insert("g1rt.contract".into(), "hit/1".into());
        m.insert("g1rt.skill".into(), "pick".into());
        m.insert("g1rt.cameras".into(), r#"["cam_left","cam_right"]"#.into());
        m.insert("g1rt.image_hw".into(), "[240, 320]".into());
        m.insert("g1rt.state_joints".into(), j(3, "j"));
        m.insert("g1rt.action_joints".into(), j(2, "j"));
        m.insert("g1rt.joint_mask".into(), "[1, 0]".into());
        m.insert("g1rt.qpos_mean".into(), "[0, 0, 0]".into());
        m.insert("g1rt.qpos_std".into(), "[1, 0.001, 1]".into());
        m.insert("g1rt.action_mean".into(), "[0, 0]".into());
        m.insert("g1rt.action_std".into(), "[1, 1]".into());
        m.insert("g1rt.chunk".into(), "50".into());
        m.insert("g1rt.rate_hz".into(), "25".into());
        m
    }

    #[test]
    fn a_good_contract_parses_and_clips_std() {
        let c = Contract::from_metadata("m.onnx", &good_metadata()).unwrap();
        assert_eq!(c.qpos_std, vec![1.0, 1e-2, 1.0]);
        assert_eq!((c.height_px, c.width_px, c.chunk), (240, 320, 50));
    }

    #[test]
    fn missing_metadata_names_the_key_and_how_to_fix() {
        let e = Contract::from_metadata("m.onnx", &HashMap::new()).unwrap_err().to_string();
        assert!(e.contains("g1rt.contract") && e.contains("scripts/hit/export.py"), "{e}");
        let mut m = good_metadata();
        m.remove("g1rt.qpos_std");
        let e = Contract::from_metadata("m.onnx", &m).unwrap_err().to_string();
        assert!(e.contains("'g1rt.qpos_std'"), "{e}");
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
                &[("actions".into(), vec![1, 50, 2])],
            )
            .unwrap_err()
            .to_string();
        assert!(e.contains("'qpos'") && e.contains("[1, 3]") && e.contains("[1, 12]"), "{e}");
    }
}
