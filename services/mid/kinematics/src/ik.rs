//! Damped-least-squares IK for one arm: `Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e`, step-clamped, joint limits clamped,
//! targets in the pelvis (or torso) frame.
use crate::jacobian::point_jacobian;
use crate::math::{self, Quat, Vec3};
use crate::{JointKind, KinError, Model, Poses};
use nalgebra::{Matrix6, Vector6};

/// Which arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmSide {
    /// The left arm (`left_*` joints).
    Left,
    /// The right arm (`right_*` joints).
    Right,
}

impl ArmSide {
    /// The joint and link name prefix: `left` or `right`.
    pub fn prefix(self) -> &'static str {
        match self {
            ArmSide::Left => "left",
            ArmSide::Right => "right",
        }
    }
}

/// The G1 arm chain, shoulder to wrist, in `{side}_{joint}_joint` form.
pub const G1_ARM_JOINTS: [&str; 7] = ["shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_roll", "wrist_pitch", "wrist_yaw"];

/// The G1's end-effector point: the palm (rubber hand centre), 8 cm along x of `{side}_wrist_yaw_link`
/// (holosoma's `left_palm`/`right_palm` sites).
pub const G1_PALM_IN_WRIST_YAW_LINK_M: Vec3 = [0.08, 0.0, 0.0];

/// Solver settings of [`ArmIk`].
#[derive(Debug, Clone, Copy)]
pub struct IkConfig {
    /// λ of the damped least squares (m): larger is more robust near singularities, slower near the target.
    pub damping: f64,
    /// Iterations per attempt (the seed and each restart).
    pub max_iterations: usize,
    /// Largest change of any joint per iteration (rad).
    pub max_step_rad: f64,
    /// Converged when the position error is below this (m)...
    pub tolerance_m: f64,
    /// ... and, with an orientation target, the orientation error below this (rad).
    pub tolerance_rad: f64,
    /// Weight of orientation error against position error (m per rad) when the target has an orientation.
    pub orientation_weight_m_per_rad: f64,
    /// When the descent from the seed does not converge, retry from up to this many deterministic
    /// quasi-random poses inside the joint ranges, keeping the best result (0: the seed only).
    pub restarts: usize,
}

impl Default for IkConfig {
    fn default() -> Self {
        Self {
            damping: 0.02,
            max_iterations: 200,
            max_step_rad: 0.2,
            tolerance_m: 1e-4,
            tolerance_rad: 1e-3,
            orientation_weight_m_per_rad: 0.1,
            restarts: 0,
        }
    }
}

/// Where the end-effector point should be, in the IK's frame body (pelvis or torso).
#[derive(Debug, Clone, Copy)]
pub struct IkTarget {
    /// Desired end-effector point position in the frame body (m).
    pub pos_in_frame_m: Vec3,
    /// Desired end-effector body orientation in the frame body (wxyz); `None` for position only.
    pub quat_in_frame_wxyz: Option<Quat>,
}

impl IkTarget {
    /// A position-only target.
    pub fn position(pos_in_frame_m: Vec3) -> Self {
        Self { pos_in_frame_m, quat_in_frame_wxyz: None }
    }
}

/// What [`ArmIk::solve`] found: the best joint positions over all attempts and how close they come.
#[derive(Debug, Clone)]
pub struct IkSolution {
    /// Chain joint positions (rad), shoulder to wrist; always within the joint ranges.
    pub q_rad: Vec<f64>,
    /// Remaining position error (m).
    pub pos_err_m: f64,
    /// Remaining orientation error (rad); 0 without an orientation target.
    pub rot_err_rad: f64,
    /// Iterations over all attempts.
    pub iterations: usize,
    /// 1 + the restarts used.
    pub attempts: usize,
    /// Whether the errors are within [`IkConfig::tolerance_m`] and [`IkConfig::tolerance_rad`].
    pub converged: bool,
}

/// IK of one chain of hinge joints for a point fixed in the last body. Holds its scratch space: `solve`
/// allocates only the returned `q_rad`.
#[derive(Debug, Clone)]
pub struct ArmIk {
    joints: Vec<usize>,
    qpos_adr: Vec<usize>,
    range_rad: Vec<[f64; 2]>,
    ee_body: usize,
    ee_offset_in_body_m: Vec3,
    frame_body: usize,
    /// Solver settings; may be changed between solves.
    pub config: IkConfig,
    poses: Poses,
    qpos: Vec<f64>,
    jac_pos: Vec<Vec3>,
    jac_rot: Vec<Vec3>,
    dq_rad: Vec<f64>,
    free: Vec<bool>,
    best_q_rad: Vec<f64>,
}

impl ArmIk {
    /// The G1 arm `{side}_shoulder_pitch_joint` → `{side}_wrist_yaw_joint` (7 joints), end effector the palm
    /// ([`G1_PALM_IN_WRIST_YAW_LINK_M`] in `{side}_wrist_yaw_link`), targets in body `frame_body`
    /// (`"pelvis"` or `"torso_link"`).
    pub fn g1(model: &Model, side: ArmSide, frame_body: &str, config: IkConfig) -> Result<Self, KinError> {
        let p = side.prefix();
        let names: Vec<String> = G1_ARM_JOINTS.iter().map(|j| format!("{p}_{j}_joint")).collect();
        Self::new(model, &names, &format!("{p}_wrist_yaw_link"), G1_PALM_IN_WRIST_YAW_LINK_M, frame_body, config)
    }

    /// A chain of hinge joints (each an ancestor of `ee_body`, none moving `frame_body`), the end effector
    /// `ee_offset_in_body_m` in `ee_body`, targets in `frame_body`.
    pub fn new<S: AsRef<str>>(
        model: &Model,
        joint_names: &[S],
        ee_body: &str,
        ee_offset_in_body_m: Vec3,
        frame_body: &str,
        config: IkConfig,
    ) -> Result<Self, KinError> {
        let ee = model.body_index(ee_body)?;
        let frame = model.body_index(frame_body)?;
        if !(config.damping >= 0.0
            && config.max_step_rad > 0.0
            && config.tolerance_m > 0.0
            && config.tolerance_rad > 0.0
            && config.orientation_weight_m_per_rad >= 0.0)
        {
            return Err(KinError::Chain {
                what: format!("invalid IK config {config:?}: damping ≥ 0, step and tolerances > 0, weight ≥ 0"),
            });
        }
        if ee_offset_in_body_m.iter().any(|v| !v.is_finite()) {
            return Err(KinError::NonFinite { what: "end-effector offset".into() });
        }
        let mut joints = Vec::new();
        let mut qpos_adr = Vec::new();
        let mut range_rad = Vec::new();
        for n in joint_names {
            let j = model.joint_index(n.as_ref())?;
            let jnt = &model.joints()[j];
            if jnt.kind != JointKind::Hinge {
                return Err(KinError::JointKind {
                    name: jnt.name.clone(),
                    kind: jnt.kind.as_str(),
                    need: "an IK chain takes hinge joints only",
                });
            }
            if !model.is_ancestor(jnt.body, ee) {
                return Err(KinError::Chain { what: format!("joint '{}' does not move the end-effector body '{ee_body}'", jnt.name) });
            }
            if model.is_ancestor(jnt.body, frame) {
                return Err(KinError::Chain { what: format!("joint '{}' moves the target frame body '{frame_body}'", jnt.name) });
            }
            joints.push(j);
            qpos_adr.push(jnt.qpos_adr);
            range_rad.push(jnt.range.unwrap_or([-std::f64::consts::PI, std::f64::consts::PI]));
        }
        if joints.is_empty() {
            return Err(KinError::Chain { what: "no joints".into() });
        }
        let n = joints.len();
        Ok(Self {
            joints,
            qpos_adr,
            range_rad,
            ee_body: ee,
            ee_offset_in_body_m,
            frame_body: frame,
            config,
            poses: Poses::new(model),
            qpos: model.qpos0().to_vec(),
            jac_pos: vec![[0.0; 3]; n],
            jac_rot: vec![[0.0; 3]; n],
            dq_rad: vec![0.0; n],
            free: vec![true; n],
            best_q_rad: vec![0.0; n],
        })
    }

    /// Joint indices of the chain.
    pub fn joints(&self) -> &[usize] {
        &self.joints
    }
    /// `[lower, upper]` (rad) per chain joint (±π for an unlimited one).
    pub fn range_rad(&self) -> &[[f64; 2]] {
        &self.range_rad
    }

    /// End-effector position (m) and body orientation (wxyz) in the frame body at `qpos`.
    pub fn end_effector_in_frame(&mut self, model: &Model, qpos: &[f64]) -> Result<(Vec3, Quat), KinError> {
        model.fk(qpos, &mut self.poses)?;
        Ok(self.ee_in_frame())
    }

    fn ee_in_frame(&self) -> (Vec3, Quat) {
        let p = &self.poses;
        let w = p.point_in_world(self.ee_body, &self.ee_offset_in_body_m);
        let f = self.frame_body;
        let pos = math::mul_mat_t_vec(&p.rot_in_world[f], &math::sub(&w, &p.pos_in_world_m[f]));
        let mut q = math::mul_quat(&math::conj(&p.quat_in_world_wxyz[f]), &p.quat_in_world_wxyz[self.ee_body]);
        math::normalize_quat(&mut q);
        (pos, q)
    }

    /// Solves from `seed_qpos` (a full `qpos`; the chain's entries are the initial guess, clamped into the
    /// ranges; the others fix the rest of the robot). Returns the chain's joint positions whether or not it
    /// converged (see [`IkSolution::converged`]); errors on a non-finite target or seed and, should the
    /// iteration ever produce a non-finite value, instead of returning it.
    pub fn solve(&mut self, model: &Model, seed_qpos: &[f64], target: &IkTarget) -> Result<IkSolution, KinError> {
        if target.pos_in_frame_m.iter().any(|v| !v.is_finite()) {
            return Err(KinError::NonFinite { what: format!("IK target position {:?}", target.pos_in_frame_m) });
        }
        let target_quat = match target.quat_in_frame_wxyz {
            None => None,
            Some(q) => {
                let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
                if !n.is_finite() || n < 1e-9 {
                    return Err(KinError::NonFinite { what: format!("IK target orientation {q:?} (needs a finite non-zero quaternion)") });
                }
                Some([q[0] / n, q[1] / n, q[2] / n, q[3] / n])
            }
        };
        if seed_qpos.len() != model.nq() {
            return Err(KinError::Length { what: "seed qpos", got: seed_qpos.len(), expected: model.nq() });
        }
        if seed_qpos.iter().any(|v| !v.is_finite()) {
            return Err(KinError::NonFinite { what: "IK seed qpos".into() });
        }
        self.qpos.copy_from_slice(seed_qpos);
        for (k, &a) in self.qpos_adr.iter().enumerate() {
            self.qpos[a] = self.qpos[a].clamp(self.range_rad[k][0], self.range_rad[k][1]);
        }
        let cfg = self.config;
        let w = if target_quat.is_some() { cfg.orientation_weight_m_per_rad } else { 0.0 };
        let mut iterations = 0;
        let mut best: Option<(bool, f64, f64, f64)> = None; // converged, score, pos_err, rot_err
        let mut attempts = 0;
        for attempt in 0..=cfg.restarts {
            if attempt > 0 {
                // Restart from a deterministic quasi-random pose inside the ranges (Halton, one base per joint).
                for k in 0..self.joints.len() {
                    let [lo, hi] = self.range_rad[k];
                    let h = halton(attempt, PRIMES[k % PRIMES.len()]);
                    self.qpos[self.qpos_adr[k]] = lo + (hi - lo) * (0.1 + 0.8 * h);
                }
            }
            attempts += 1;
            let (pos_err_m, rot_err_rad, it, converged) = self.descend(model, &target.pos_in_frame_m, target_quat)?;
            iterations += it;
            let score = pos_err_m + w * rot_err_rad;
            let better = match best {
                None => true,
                Some((bc, bs, _, _)) => (converged && !bc) || (converged == bc && score < bs),
            };
            if better {
                best = Some((converged, score, pos_err_m, rot_err_rad));
                for k in 0..self.joints.len() {
                    self.best_q_rad[k] = self.qpos[self.qpos_adr[k]];
                }
            }
            if converged {
                break;
            }
        }
        let (converged, _, pos_err_m, rot_err_rad) = best.expect("at least one attempt");
        Ok(IkSolution { q_rad: self.best_q_rad.clone(), pos_err_m, rot_err_rad, iterations, attempts, converged })
    }

    /// Damped-least-squares descent from the chain values in `self.qpos`: (position error, orientation
    /// error, iterations, converged).
    fn descend(&mut self, model: &Model, target_pos: &Vec3, target_quat: Option<Quat>) -> Result<(f64, f64, usize, bool), KinError> {
        let cfg = self.config;
        let w = if target_quat.is_some() { cfg.orientation_weight_m_per_rad } else { 0.0 };
        let lambda2 = cfg.damping * cfg.damping;
        let mut iterations = 0;
        loop {
            model.fk(&self.qpos, &mut self.poses)?;
            let (pos, quat) = self.ee_in_frame();
            let e_pos = math::sub(target_pos, &pos);
            let pos_err_m = math::norm(&e_pos);
            // Orientation error as a rotation vector in the frame body: R_target · R_eeᵀ.
            let e_rot = match target_quat {
                Some(t) => math::quat_to_rotvec(&math::mul_quat(&t, &math::conj(&quat))),
                None => [0.0; 3],
            };
            let rot_err_rad = math::norm(&e_rot);
            if !(pos_err_m.is_finite() && rot_err_rad.is_finite()) {
                return Err(KinError::NonFinite { what: "IK error (diverged)".into() });
            }
            let converged = pos_err_m < cfg.tolerance_m && (target_quat.is_none() || rot_err_rad < cfg.tolerance_rad);
            if converged || iterations >= cfg.max_iterations {
                return Ok((pos_err_m, rot_err_rad, iterations, converged));
            }
            iterations += 1;

            // Jacobian in the world, then rotated into the frame body.
            let p_world = self.poses.point_in_world(self.ee_body, &self.ee_offset_in_body_m);
            point_jacobian(model, &self.poses, self.ee_body, &p_world, &self.joints, &mut self.jac_pos, Some(&mut self.jac_rot))?;
            let rf = &self.poses.rot_in_world[self.frame_body];
            let e = Vector6::new(e_pos[0], e_pos[1], e_pos[2], w * e_rot[0], w * e_rot[1], w * e_rot[2]);
            // Joints held at a limit by the previous step drop out of the solve while they would be pushed
            // further out (an active set): otherwise their clamped share of the step stalls the others.
            for k in 0..self.joints.len() {
                self.free[k] = true;
            }
            let mut max_dq = 0.0f64;
            for _pass in 0..=self.joints.len() {
                // A = J Jᵀ + λ² I over the free columns, accumulated column by column (no allocation).
                let mut a = Matrix6::<f64>::identity() * lambda2;
                for k in (0..self.joints.len()).filter(|&k| self.free[k]) {
                    let c = column(rf, &self.jac_pos[k], &self.jac_rot[k], w);
                    a += c * c.transpose();
                }
                if w == 0.0 {
                    // Position only: keep A invertible when λ = 0 (rows 4–6 are zero).
                    for i in 3..6 {
                        a[(i, i)] = 1.0;
                    }
                }
                let Some(chol) = a.cholesky() else {
                    return Err(KinError::NonFinite { what: "IK: J Jᵀ + λ² I is singular (set damping > 0)".into() });
                };
                let y = chol.solve(&e);
                max_dq = 0.0;
                let mut blocked = false;
                for k in 0..self.joints.len() {
                    let dq = if self.free[k] { column(rf, &self.jac_pos[k], &self.jac_rot[k], w).dot(&y) } else { 0.0 };
                    let q = self.qpos[self.qpos_adr[k]];
                    let [lo, hi] = self.range_rad[k];
                    if self.free[k] && ((q <= lo && dq < 0.0) || (q >= hi && dq > 0.0)) {
                        self.free[k] = false;
                        blocked = true;
                    }
                    self.dq_rad[k] = dq;
                    max_dq = max_dq.max(dq.abs());
                }
                if !blocked {
                    break;
                }
            }
            if !max_dq.is_finite() {
                return Err(KinError::NonFinite { what: "IK step (diverged)".into() });
            }
            let scale = if max_dq > cfg.max_step_rad { cfg.max_step_rad / max_dq } else { 1.0 };
            for k in 0..self.joints.len() {
                let a = self.qpos_adr[k];
                let [lo, hi] = self.range_rad[k];
                self.qpos[a] = (self.qpos[a] + scale * self.dq_rad[k]).clamp(lo, hi);
            }
        }
    }
}

const PRIMES: [usize; 10] = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29];

/// The `i`-th element of the van der Corput sequence in `base` (in [0, 1)).
fn halton(mut i: usize, base: usize) -> f64 {
    let (mut f, mut r) = (1.0, 0.0);
    while i > 0 {
        f /= base as f64;
        r += f * (i % base) as f64;
        i /= base;
    }
    r
}

/// Column of the stacked, weighted Jacobian in the frame body: `[Rfᵀ jp; w Rfᵀ jr]`.
fn column(rf: &math::Mat3, jp: &Vec3, jr: &Vec3, w: f64) -> Vector6<f64> {
    let p = math::mul_mat_t_vec(rf, jp);
    let r = math::mul_mat_t_vec(rf, jr);
    Vector6::new(p[0], p[1], p[2], w * r[0], w * r[1], w * r[2])
}
