//! Robot joint order (the robot configs list joints in Unitree motor order) ↔ MJCF `qpos` addresses.
use crate::{JointKind, KinError, Model};

/// Maps a list of 1-DoF joint names (robot order) to their `qpos` addresses in a [`Model`].
#[derive(Debug, Clone)]
pub struct JointMap {
    names: Vec<String>,
    joints: Vec<usize>,
    qpos_adr: Vec<usize>,
}

impl JointMap {
    /// Resolves `names` in `model`; errors name an unknown joint (and list the model's), a joint given
    /// twice, or a joint that is not a hinge or slide.
    pub fn new<S: AsRef<str>>(model: &Model, names: &[S]) -> Result<Self, KinError> {
        let mut m = JointMap {
            names: Vec::with_capacity(names.len()),
            joints: Vec::with_capacity(names.len()),
            qpos_adr: Vec::with_capacity(names.len()),
        };
        for n in names {
            let n = n.as_ref();
            let j = model.joint_index(n)?;
            if m.joints.contains(&j) {
                return Err(KinError::DuplicateJoint { name: n.into() });
            }
            let jnt = &model.joints()[j];
            if !matches!(jnt.kind, JointKind::Hinge | JointKind::Slide) {
                return Err(KinError::JointKind {
                    name: n.into(),
                    kind: jnt.kind.as_str(),
                    need: "a joint map takes hinge and slide joints only",
                });
            }
            m.names.push(n.into());
            m.joints.push(j);
            m.qpos_adr.push(jnt.qpos_adr);
        }
        Ok(m)
    }

    /// Number of joints in robot order.
    pub fn len(&self) -> usize {
        self.joints.len()
    }
    /// Whether the map has no joints.
    pub fn is_empty(&self) -> bool {
        self.joints.is_empty()
    }
    /// Names in robot order.
    pub fn names(&self) -> &[String] {
        &self.names
    }
    /// Joint index in [`Model::joints`] per robot joint.
    pub fn joint_indices(&self) -> &[usize] {
        &self.joints
    }
    /// `qpos` address per robot joint.
    pub fn qpos_adr(&self) -> &[usize] {
        &self.qpos_adr
    }

    /// Writes robot-order positions `q` (rad / m) into `qpos`; other `qpos` entries are left as they are.
    pub fn write_qpos(&self, q: &[f64], qpos: &mut [f64]) -> Result<(), KinError> {
        if q.len() != self.len() {
            return Err(KinError::Length { what: "robot-order q", got: q.len(), expected: self.len() });
        }
        for (v, &a) in q.iter().zip(&self.qpos_adr) {
            *qpos.get_mut(a).ok_or(KinError::Length { what: "qpos", got: a, expected: a + 1 })? = *v;
        }
        Ok(())
    }

    /// Reads `qpos` into robot-order positions `q`.
    pub fn read_qpos(&self, qpos: &[f64], q: &mut [f64]) -> Result<(), KinError> {
        if q.len() != self.len() {
            return Err(KinError::Length { what: "robot-order q", got: q.len(), expected: self.len() });
        }
        for (v, &a) in q.iter_mut().zip(&self.qpos_adr) {
            *v = *qpos.get(a).ok_or(KinError::Length { what: "qpos", got: qpos.len(), expected: a + 1 })?;
        }
        Ok(())
    }
}
