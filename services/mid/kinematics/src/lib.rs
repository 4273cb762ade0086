//! Kinematics of an MJCF body tree without MuJoCo: forward kinematics with the semantics of MuJoCo's
//! `mj_kinematics` (body `xpos`/`xquat`/`xmat`, joint `xanchor`/`xaxis`, site `site_xpos`/`site_xmat`),
//! keypoints (world and root-body frame), analytic point Jacobians over hinge/slide chains, and
//! damped-least-squares IK for the G1's 7-joint arms.
//!
//! ```no_run
//! use rt_kinematics::{Model, Poses};
//! let model = Model::from_mjcf("build/assets/holosoma_g1/scenes/scene_g1_29dof_wbt_plane.xml")?;
//! let mut poses = Poses::new(&model);
//! model.fk(model.qpos0(), &mut poses)?;
//! let torso = model.body_index("torso_link")?;
//! println!("torso at {:?} m", poses.pos_in_world_m[torso]);
//! # Ok::<(), rt_kinematics::KinError>(())
//! ```
//!
//! Conventions: quaternions are `[w, x, y, z]` (MuJoCo's), rotation matrices row-major `[f64; 9]`, body 0 is
//! the world, `qpos` is laid out exactly as MuJoCo's (free joint: position then quaternion, 7 values; ball: 4;
//! hinge and slide: 1), joints and bodies in MuJoCo's order (bodies depth-first in document order).

#![warn(missing_docs)]
mod error;
pub mod ik;
pub mod jacobian;
pub mod joint_map;
pub mod keypoints;
pub mod math;
mod mjcf;

pub use error::{KinError, Location};
pub use ik::{ArmIk, ArmSide, IkConfig, IkSolution, IkTarget};
pub use jacobian::point_jacobian;
pub use joint_map::JointMap;
pub use keypoints::{Keypoint, KeypointSet, G1_DEFAULT_KEYPOINTS};
pub use nalgebra;

use math::{Mat3, Quat, Vec3};
use std::ops::Range;
use std::path::{Path, PathBuf};

/// Joint type, as MuJoCo's `mjtJoint`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// 6 DoF; qpos = position (3, m) then orientation quaternion (4, wxyz), both in the world frame.
    Free,
    /// 3 DoF; qpos = quaternion (4, wxyz) relative to the body's reference orientation.
    Ball,
    /// 1 DoF along `axis` (m).
    Slide,
    /// 1 DoF about `axis` (rad).
    Hinge,
}

impl JointKind {
    /// Number of qpos values.
    pub fn nq(self) -> usize {
        match self {
            JointKind::Free => 7,
            JointKind::Ball => 4,
            JointKind::Slide | JointKind::Hinge => 1,
        }
    }
    /// Number of velocity DoFs.
    pub fn nv(self) -> usize {
        match self {
            JointKind::Free => 6,
            JointKind::Ball => 3,
            JointKind::Slide | JointKind::Hinge => 1,
        }
    }
    /// The MJCF `type` keyword: `free`, `ball`, `slide` or `hinge`.
    pub fn as_str(self) -> &'static str {
        match self {
            JointKind::Free => "free",
            JointKind::Ball => "ball",
            JointKind::Slide => "slide",
            JointKind::Hinge => "hinge",
        }
    }
}

/// A body of the tree (MuJoCo's `body_*` arrays).
#[derive(Debug, Clone)]
pub struct Body {
    /// Empty for an unnamed body; `"world"` for body 0.
    pub name: String,
    /// `None` for the world (body 0).
    pub parent: Option<usize>,
    /// Frame offset from the parent body at qpos0 (`body_pos`).
    pub pos_in_parent_m: Vec3,
    /// Frame orientation in the parent body at qpos0 (`body_quat`), unit.
    pub quat_in_parent_wxyz: Quat,
    /// Indices of this body's joints in [`Model::joints`].
    pub joints: Range<usize>,
}

/// A joint (MuJoCo's `jnt_*` arrays).
#[derive(Debug, Clone)]
pub struct Joint {
    /// Empty for an unnamed joint.
    pub name: String,
    /// Free, ball, slide or hinge.
    pub kind: JointKind,
    /// The body it moves.
    pub body: usize,
    /// Index of its first value in `qpos` (`jnt_qposadr`).
    pub qpos_adr: usize,
    /// Index of its first DoF in `qvel` (`jnt_dofadr`).
    pub dof_adr: usize,
    /// Unit axis in the body frame (hinge, slide).
    pub axis_in_body: Vec3,
    /// Anchor in the body frame.
    pub pos_in_body_m: Vec3,
    /// `[lower, upper]`, rad for hinge (and ball: upper = max angle), m for slide; `None` when unlimited.
    pub range: Option<[f64; 2]>,
    /// The `ref` position (qpos0 of a hinge or slide): rad or m.
    pub ref_pos: f64,
}

/// A site (MuJoCo's `site_*` arrays).
#[derive(Debug, Clone)]
pub struct Site {
    /// Empty for an unnamed site.
    pub name: String,
    /// The body it is attached to.
    pub body: usize,
    /// Position in the body frame (`site_pos`).
    pub pos_in_body_m: Vec3,
    /// Orientation in the body frame (`site_quat`), unit.
    pub quat_in_body_wxyz: Quat,
}

/// The kinematic tree of an MJCF model.
#[derive(Debug, Clone)]
pub struct Model {
    path: PathBuf,
    bodies: Vec<Body>,
    joints: Vec<Joint>,
    sites: Vec<Site>,
    qpos0: Vec<f64>,
    nv: usize,
}

/// World poses of every body, joint axis and site: preallocate with [`Poses::new`], fill with [`Model::fk`].
#[derive(Debug, Clone)]
pub struct Poses {
    /// Body frame origins (`xpos`), m.
    pub pos_in_world_m: Vec<Vec3>,
    /// Body orientations (`xquat`), unit, wxyz.
    pub quat_in_world_wxyz: Vec<Quat>,
    /// Body orientations as row-major rotation matrices (`xmat`): columns are the body axes in the world.
    pub rot_in_world: Vec<Mat3>,
    /// Joint anchors (`xanchor`), m.
    pub joint_anchor_in_world_m: Vec<Vec3>,
    /// Joint axes (`xaxis`), unit.
    pub joint_axis_in_world: Vec<Vec3>,
    /// Site positions (`site_xpos`), m.
    pub site_pos_in_world_m: Vec<Vec3>,
    /// Site orientations (`site_xmat`), row-major.
    pub site_rot_in_world: Vec<Mat3>,
}

impl Poses {
    /// Storage for `model`'s bodies, joints and sites (the world at the identity).
    pub fn new(model: &Model) -> Self {
        let eye = math::quat_to_mat(&math::QUAT_IDENTITY);
        Self {
            pos_in_world_m: vec![[0.0; 3]; model.bodies.len()],
            quat_in_world_wxyz: vec![math::QUAT_IDENTITY; model.bodies.len()],
            rot_in_world: vec![eye; model.bodies.len()],
            joint_anchor_in_world_m: vec![[0.0; 3]; model.joints.len()],
            joint_axis_in_world: vec![[0.0, 0.0, 1.0]; model.joints.len()],
            site_pos_in_world_m: vec![[0.0; 3]; model.sites.len()],
            site_rot_in_world: vec![eye; model.sites.len()],
        }
    }

    /// Body `i`'s position as a nalgebra vector.
    pub fn pos(&self, body: usize) -> nalgebra::Vector3<f64> {
        nalgebra::Vector3::from(self.pos_in_world_m[body])
    }

    /// Body `i`'s rotation as a nalgebra matrix.
    pub fn rot(&self, body: usize) -> nalgebra::Matrix3<f64> {
        nalgebra::Matrix3::from_row_slice(&self.rot_in_world[body])
    }

    /// A point given in body `body`'s frame, in the world (m).
    pub fn point_in_world(&self, body: usize, point_in_body_m: &Vec3) -> Vec3 {
        math::add(&self.pos_in_world_m[body], &math::mul_mat_vec(&self.rot_in_world[body], point_in_body_m))
    }
}

impl Model {
    /// Parses the MJCF at `path` (following `<include>`s) into the body tree.
    pub fn from_mjcf(path: impl AsRef<Path>) -> Result<Model, KinError> {
        mjcf::load(path.as_ref())
    }

    pub(crate) fn assemble(path: PathBuf, bodies: Vec<Body>, joints: Vec<Joint>, sites: Vec<Site>, qpos0: Vec<f64>) -> Model {
        let nv = joints.iter().map(|j| j.kind.nv()).sum();
        Model { path, bodies, joints, sites, qpos0, nv }
    }

    /// The MJCF file it was loaded from.
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// Bodies in MuJoCo order; index 0 is the world.
    pub fn bodies(&self) -> &[Body] {
        &self.bodies
    }
    /// Joints in MuJoCo (MJCF) order.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }
    /// Sites in MJCF order.
    pub fn sites(&self) -> &[Site] {
        &self.sites
    }
    /// Length of `qpos`.
    pub fn nq(&self) -> usize {
        self.qpos0.len()
    }
    /// Number of velocity DoFs.
    pub fn nv(&self) -> usize {
        self.nv
    }
    /// The reference configuration (MuJoCo's `qpos0`): free joints at the body's MJCF pose, hinges and
    /// slides at `ref`, balls at the identity.
    pub fn qpos0(&self) -> &[f64] {
        &self.qpos0
    }
    /// Joint names in MJCF order.
    pub fn joint_names(&self) -> impl Iterator<Item = &str> {
        self.joints.iter().map(|j| j.name.as_str())
    }
    /// Body names in MuJoCo order (`"world"` first; unnamed bodies are empty).
    pub fn body_names(&self) -> impl Iterator<Item = &str> {
        self.bodies.iter().map(|b| b.name.as_str())
    }
    /// Parent index per body (`body_parentid`; the world is its own parent, as in MuJoCo).
    pub fn parent_indices(&self) -> Vec<usize> {
        self.bodies.iter().map(|b| b.parent.unwrap_or(0)).collect()
    }
    /// The first body under the world (the pelvis for the G1): the frame [`KeypointSet`] reports in by default.
    pub fn root_body(&self) -> Option<usize> {
        self.bodies.iter().position(|b| b.parent == Some(0))
    }

    /// Index of the body named `name`; the error lists the model's bodies.
    pub fn body_index(&self, name: &str) -> Result<usize, KinError> {
        self.bodies.iter().position(|b| b.name == name).ok_or_else(|| KinError::UnknownBody {
            name: name.into(),
            model: self.path.clone(),
            known: list(self.bodies.iter().skip(1).map(|b| b.name.as_str())),
        })
    }
    /// Index of the joint named `name` in [`Model::joints`]; the error lists the model's joints.
    pub fn joint_index(&self, name: &str) -> Result<usize, KinError> {
        self.joints.iter().position(|j| j.name == name).ok_or_else(|| KinError::UnknownJoint {
            name: name.into(),
            model: self.path.clone(),
            known: list(self.joints.iter().map(|j| j.name.as_str())),
        })
    }
    /// Index of the site named `name` in [`Model::sites`], if there is one.
    pub fn site_index(&self, name: &str) -> Option<usize> {
        self.sites.iter().position(|s| s.name == name)
    }

    /// Whether body `ancestor` is `body` or one of its ancestors.
    pub fn is_ancestor(&self, ancestor: usize, mut body: usize) -> bool {
        loop {
            if body == ancestor {
                return true;
            }
            match self.bodies[body].parent {
                Some(p) => body = p,
                None => return false,
            }
        }
    }

    /// Forward kinematics: every body's, joint's and site's world pose for `qpos`, as MuJoCo's
    /// `mj_kinematics` computes it (same operations in the same order). Allocation-free.
    /// Non-finite `qpos` values give non-finite poses, as in MuJoCo; only the lengths are checked.
    pub fn fk(&self, qpos: &[f64], out: &mut Poses) -> Result<(), KinError> {
        if qpos.len() != self.qpos0.len() {
            return Err(KinError::Length { what: "qpos", got: qpos.len(), expected: self.qpos0.len() });
        }
        if out.pos_in_world_m.len() != self.bodies.len()
            || out.joint_axis_in_world.len() != self.joints.len()
            || out.site_pos_in_world_m.len() != self.sites.len()
        {
            return Err(KinError::Length {
                what: "Poses (made for another model)",
                got: out.pos_in_world_m.len(),
                expected: self.bodies.len(),
            });
        }
        for i in 1..self.bodies.len() {
            let b = &self.bodies[i];
            let (mut xpos, mut xquat);
            let first = b.joints.start;
            if b.joints.len() == 1 && self.joints[first].kind == JointKind::Free {
                let a = self.joints[first].qpos_adr;
                xpos = [qpos[a], qpos[a + 1], qpos[a + 2]];
                xquat = [qpos[a + 3], qpos[a + 4], qpos[a + 5], qpos[a + 6]];
                math::normalize_quat(&mut xquat);
                out.joint_anchor_in_world_m[first] = xpos;
                out.joint_axis_in_world[first] = [0.0, 0.0, 1.0];
            } else {
                let p = b.parent.unwrap_or(0);
                if p != 0 {
                    xpos = math::add(&math::mul_mat_vec(&out.rot_in_world[p], &b.pos_in_parent_m), &out.pos_in_world_m[p]);
                    xquat = math::mul_quat(&out.quat_in_world_wxyz[p], &b.quat_in_parent_wxyz);
                } else {
                    xpos = b.pos_in_parent_m;
                    xquat = b.quat_in_parent_wxyz;
                }
                for j in b.joints.clone() {
                    let jnt = &self.joints[j];
                    let a = jnt.qpos_adr;
                    let xaxis = math::rot_vec_quat(&jnt.axis_in_body, &xquat);
                    let xanchor = math::add(&math::rot_vec_quat(&jnt.pos_in_body_m, &xquat), &xpos);
                    out.joint_anchor_in_world_m[j] = xanchor;
                    out.joint_axis_in_world[j] = xaxis;
                    match jnt.kind {
                        JointKind::Slide => {
                            let d = qpos[a] - jnt.ref_pos;
                            for k in 0..3 {
                                xpos[k] += xaxis[k] * d;
                            }
                        }
                        JointKind::Hinge | JointKind::Ball => {
                            let qloc = if jnt.kind == JointKind::Ball {
                                let mut q = [qpos[a], qpos[a + 1], qpos[a + 2], qpos[a + 3]];
                                math::normalize_quat(&mut q);
                                q
                            } else {
                                math::axis_angle_quat(&jnt.axis_in_body, qpos[a] - jnt.ref_pos)
                            };
                            xquat = math::mul_quat(&xquat, &qloc);
                            let v = math::rot_vec_quat(&jnt.pos_in_body_m, &xquat);
                            xpos = math::sub(&xanchor, &v);
                        }
                        // The parser only lets a free joint be its body's only joint (handled above).
                        JointKind::Free => unreachable!("free joint with siblings"),
                    }
                }
            }
            math::normalize_quat(&mut xquat);
            out.pos_in_world_m[i] = xpos;
            out.quat_in_world_wxyz[i] = xquat;
            out.rot_in_world[i] = math::quat_to_mat(&xquat);
        }
        for (s, site) in self.sites.iter().enumerate() {
            out.site_pos_in_world_m[s] = out.point_in_world(site.body, &site.pos_in_body_m);
            let q = math::mul_quat(&out.quat_in_world_wxyz[site.body], &site.quat_in_body_wxyz);
            out.site_rot_in_world[s] = math::quat_to_mat(&q);
        }
        Ok(())
    }
}

fn list<'a>(names: impl Iterator<Item = &'a str>) -> String {
    let v: Vec<&str> = names.filter(|n| !n.is_empty()).collect();
    v.join(", ")
}
