//! The MuJoCo side of the runtime: loads the robot, checks it against the robot file, reads the
//! joint and torque limits the MJCF declares, fills [`RobotState`] and applies torques.
//!
//! Stepping is split the way MuJoCo allows for the Euler integrator: `mj_step1` (kinematics and
//! position/velocity sensors of the current state) → publish the state → receive the torque →
//! `ctrl` → `mj_step2` (integrate). The arithmetic is that of `mj_step` with `ctrl` written
//! before it, and the published state's sensors and body poses are those of the state itself,
//! not of the step before.

#![warn(missing_docs)]

pub mod bodies;
pub mod camera;
pub mod frame_gate;
pub mod gates;
pub mod handoff;
pub mod hoist;
pub mod meshes;
pub mod render;
pub mod run;
pub mod scene;
pub mod video;

use mujoco_rs::prelude::*;
use rt_common::config::{ConfigError, RobotConfig};
use rt_pipeline::Pipeline;
use shared_types::{name_to_bytes, state_flags, Payload, RobotInfo, RobotState, MAX_JOINTS};
use std::path::{Path, PathBuf};

/// Why the sim refused to start.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// Config problem.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// MuJoCo could not load the model.
    #[error("MuJoCo could not load {path}: {detail}")]
    Load {
        /// MJCF.
        path: PathBuf,
        /// MuJoCo's message.
        detail: String,
    },
    /// The model does not match the robot file.
    #[error("model/robot mismatch ({mjcf} vs {robot}): {detail}")]
    Mismatch {
        /// MJCF.
        mjcf: PathBuf,
        /// Robot file.
        robot: PathBuf,
        /// What differs.
        detail: String,
    },
}

/// Per-joint addressing and limits read from the model.
#[derive(Debug, Clone)]
pub struct JointMap {
    /// Joint names (robot order).
    pub names: Vec<String>,
    /// qpos address per joint.
    pub qpos_adr: Vec<usize>,
    /// qvel address per joint.
    pub dof_adr: Vec<usize>,
    /// Joint range (lo, hi), rad; infinite when unlimited.
    pub range_rad: Vec<(f64, f64)>,
    /// Torque limit, N·m (symmetric, the smaller magnitude of an asymmetric range).
    pub tau_max_nm: Vec<f64>,
}

/// The simulated robot.
pub struct SimCore {
    /// MuJoCo data (owns the model).
    pub data: MjData<Box<MjModel>>,
    /// Joint addressing and limits.
    pub joints: JointMap,
    base_qpos_adr: usize,
    base_dof_adr: usize,
    torso_body: Option<usize>,
    imu_quat_adr: Option<usize>,
    imu_gyro_adr: Option<usize>,
    imu_accel_adr: Option<usize>,
    init_qpos: Vec<f64>,
    /// Physics timestep, s.
    pub dt_s: f64,
    /// Non-finite torques replaced by zero (should stay 0: the PD never sends them).
    pub nonfinite_torques: u64,
    /// The task scene (pipelines with `[scene]`).
    pub scene: Option<scene::Scene>,
    /// Every body's world pose at policy ticks (`<run>/sim/body_poses`, once opened).
    pub body_poses: Option<bodies::BodyPosePub>,
    /// The hoist (`[sim.hoist]`) and the body it pulls (the torso, else the base).
    pub hoist: Option<hoist::Hoist>,
    hoist_body: usize,
    /// `[sim.hoist]` as configured (a reset engages it again).
    hoist_cfg: Option<rt_io_config::HoistConfig>,
    /// `sim.hoist.release_after_s` has let go since the last reset.
    hoist_timed_out: bool,
    /// `sim.hoist.engage_at_s` has engaged again since the last reset.
    hoist_reengaged: bool,
    /// Hoist changes: (sim time s, engaged), for the report (bounded).
    pub hoist_events: Vec<(f64, bool)>,
}

/// Maps the model's actuators to the robot file's joints (names, order, qpos/dof addresses, ranges) and
/// reads each joint's torque limit as the MJCF declares it, lowered by the robot file's `torque_limits_nm`.
fn joint_map(m: &MjModel, mjcf: &Path, robot_path: &Path, robot: &RobotConfig) -> Result<JointMap, SimError> {
    let trnid = m.actuator_trnid();
    let trntype = m.actuator_trntype();
    let mut joints = JointMap { names: vec![], qpos_adr: vec![], dof_adr: vec![], range_rad: vec![], tau_max_nm: vec![] };
    for (i, want) in robot.joints.iter().enumerate() {
        if trntype[i] as i32 != MjtTrn::mjTRN_JOINT as i32 {
            return Err(mismatch(mjcf, robot_path, format!("actuator {i} does not drive a joint")));
        }
        let j = trnid[i][0] as usize;
        let name = m.id_to_name(MjtObjBase::mjOBJ_JOINT, j).unwrap_or("").to_string();
        if &name != want {
            return Err(mismatch(
                mjcf,
                robot_path,
                format!("actuator {i} drives joint '{name}' but the robot file expects '{want}' at index {i} (joint order)"),
            ));
        }
        let range = if m.jnt_limited()[j] { (m.jnt_range()[j][0], m.jnt_range()[j][1]) } else { (f64::NEG_INFINITY, f64::INFINITY) };
        // Torque limit as the MJCF declares it: the joint's actuatorfrcrange, else the
        // actuator's forcerange, else its ctrlrange (motor gear 1), else unlimited.
        let sym = |r: [f64; 2]| r[0].abs().min(r[1].abs());
        let mut tau = f64::INFINITY;
        if m.jnt_actfrclimited()[j] {
            tau = sym(m.jnt_actfrcrange()[j]);
        } else if m.actuator_forcelimited()[i] {
            tau = sym(m.actuator_forcerange()[i]);
        } else if m.actuator_ctrllimited()[i] {
            tau = sym(m.actuator_ctrlrange()[i]) * m.actuator_gear()[i][0].abs();
        }
        if let Some(&lower) = robot.torque_limits_nm.get(want) {
            if lower.is_nan() || lower <= 0.0 || lower > tau {
                return Err(SimError::Config(ConfigError::Invalid {
                    path: robot_path.into(),
                    key: format!("torque_limits_nm.{want}"),
                    message: format!("may only lower the MJCF's limit of {tau} N·m; found {lower}"),
                }));
            }
            tau = lower;
        }
        joints.names.push(name);
        joints.qpos_adr.push(m.jnt_qposadr()[j] as usize);
        joints.dof_adr.push(m.jnt_dofadr()[j] as usize);
        joints.range_rad.push(range);
        joints.tau_max_nm.push(tau);
    }
    for extra in robot.torque_limits_nm.keys() {
        if !robot.joints.contains(extra) {
            return Err(SimError::Config(ConfigError::Invalid {
                path: robot_path.into(),
                key: format!("torque_limits_nm.{extra}"),
                message: "not a joint of this robot".into(),
            }));
        }
    }
    Ok(joints)
}

fn mismatch(mjcf: &Path, robot: &Path, detail: String) -> SimError {
    SimError::Mismatch { mjcf: mjcf.into(), robot: robot.into(), detail }
}

impl SimCore {
    /// Loads the pipeline's scene and checks it against its robot file.
    pub fn from_pipeline(p: &Pipeline) -> Result<Self, SimError> {
        let robot = p.robot()?;
        let mjcf = Self::model_mjcf(p, &robot)?;
        Self::load(&mjcf, &p.sim().robot, &robot, p)
    }

    /// The MJCF the pipeline's model is loaded from: the robot's, or with a `[scene]` the wrapper
    /// that composes it with the scene ([`scene::compose`]).
    pub fn model_mjcf(p: &Pipeline, robot: &RobotConfig) -> Result<PathBuf, SimError> {
        let mjcf = p.mjcf(robot);
        match &p.scene {
            Some(sc) => scene::compose(&mjcf, &sc.file),
            None => Ok(mjcf),
        }
    }

    /// Loads `mjcf`, checks actuators against `robot.joints`, sets the timestep and the initial state.
    pub fn load(mjcf: &Path, robot_path: &Path, robot: &RobotConfig, p: &Pipeline) -> Result<Self, SimError> {
        if !mjcf.exists() {
            return Err(SimError::Load {
                path: mjcf.into(),
                detail: "file not found (holosoma's models are linked under build/assets by scripts/setup; run it)".into(),
            });
        }
        let mut model = load_cached(mjcf)?;
        model.opt_mut().timestep = p.sim().timestep_s;
        let m = &model;
        let nu = m.ffi().nu as usize;
        if nu != robot.joints.len() {
            return Err(mismatch(
                mjcf,
                robot_path,
                format!("the model has {nu} actuators, the robot file lists {} joints", robot.joints.len()),
            ));
        }
        if nu > MAX_JOINTS {
            return Err(mismatch(mjcf, robot_path, format!("{nu} actuators exceed the payload capacity of {MAX_JOINTS}")));
        }
        let joints = joint_map(m, mjcf, robot_path, robot)?;
        let base = m
            .name_to_id(MjtObjBase::mjOBJ_BODY, &robot.base_body)
            .ok_or_else(|| mismatch(mjcf, robot_path, format!("no body named '{}' (base_body)", robot.base_body)))?;
        // The base's free joint.
        let njnt = m.ffi().njnt as usize;
        let free = (0..njnt)
            .find(|&j| m.jnt_bodyid()[j] as usize == base && m.jnt_type()[j] as i32 == MjtJoint::mjJNT_FREE as i32)
            .ok_or_else(|| mismatch(mjcf, robot_path, format!("body '{}' has no free joint", robot.base_body)))?;
        let torso_body = match &robot.torso_body {
            Some(t) => Some(
                m.name_to_id(MjtObjBase::mjOBJ_BODY, t)
                    .ok_or_else(|| mismatch(mjcf, robot_path, format!("no body named '{t}' (torso_body)")))?,
            ),
            None => None,
        };
        let sensor = |name: &Option<String>, dim: usize| -> Result<Option<usize>, SimError> {
            match name {
                None => Ok(None),
                Some(n) => {
                    let id = m
                        .name_to_id(MjtObjBase::mjOBJ_SENSOR, n)
                        .ok_or_else(|| mismatch(mjcf, robot_path, format!("no sensor named '{n}'")))?;
                    if m.sensor_dim()[id] as usize != dim {
                        return Err(mismatch(
                            mjcf,
                            robot_path,
                            format!("sensor '{n}' has dimension {}, expected {dim}", m.sensor_dim()[id]),
                        ));
                    }
                    Ok(Some(m.sensor_adr()[id] as usize))
                }
            }
        };
        let imu_quat_adr = sensor(&robot.imu_quat_sensor, 4)?;
        let imu_gyro_adr = sensor(&robot.imu_gyro_sensor, 3)?;
        let imu_accel_adr = sensor(&robot.imu_accel_sensor, 3)?;
        let base_qpos_adr = m.jnt_qposadr()[free] as usize;
        let base_dof_adr = m.jnt_dofadr()[free] as usize;

        // Initial state: the model's qpos0 (or a keyframe), then the pipeline's overrides.
        let mut init_qpos = m.qpos0().to_vec();
        if let Some(k) = &p.sim().init_keyframe {
            let kid =
                m.name_to_id(MjtObjBase::mjOBJ_KEY, k).ok_or_else(|| mismatch(mjcf, robot_path, format!("no keyframe named '{k}'")))?;
            let nq = m.ffi().nq as usize;
            init_qpos.copy_from_slice(&m.key_qpos()[kid * nq..(kid + 1) * nq]);
        }
        // The pipeline's override, else the robot's default pose.
        let init_q = match (&p.sim().init_q_rad, &robot.default_q_rad) {
            (Some(q), _) => Some((q, "sim.init_q_rad")),
            (None, Some(q)) => Some((q, "default_q_rad")),
            (None, None) => None,
        };
        if let Some((q, key)) = init_q {
            if q.len() != nu {
                return Err(SimError::Config(ConfigError::Invalid {
                    path: p.sim().robot.clone(),
                    key: key.into(),
                    message: format!("has {} values, the robot has {nu} joints", q.len()),
                }));
            }
            for (i, v) in q.iter().enumerate() {
                init_qpos[joints.qpos_adr[i]] = *v;
            }
        }
        if let Some(z) = p.sim().init_base_z_m {
            init_qpos[base_qpos_adr + 2] = z;
        }
        // The scene's seeded initial poses: free bodies into init_qpos, static bodies into the model.
        let scene = match &p.scene {
            Some(sc) => Some(scene::Scene::prepare(&mut model, &mut init_qpos, sc, mjcf)?),
            None => None,
        };
        let dt_s = p.sim().timestep_s;
        let data = MjData::new(Box::new(model));
        let mut core = Self {
            data,
            joints,
            base_qpos_adr,
            base_dof_adr,
            torso_body,
            imu_quat_adr,
            imu_gyro_adr,
            imu_accel_adr,
            init_qpos,
            dt_s,
            nonfinite_torques: 0,
            scene,
            body_poses: None,
            hoist: None,
            hoist_body: torso_body.unwrap_or(base),
            hoist_cfg: p.sim().hoist.clone(),
            hoist_timed_out: false,
            hoist_reengaged: false,
            hoist_events: Vec::with_capacity(64),
        };
        core.reset();
        if let Some(s) = core.scene.as_mut() {
            s.initial = s.poses(&core.data);
        }
        Ok(core)
    }

    /// Back to the initial state (time 0, zero velocity, initial pose), kinematics computed.
    pub fn reset(&mut self) {
        self.data.reset();
        self.data.qpos_mut().copy_from_slice(&self.init_qpos);
        self.scene_contacts();
        self.data.step1();
        if let Some(c) = &self.hoist_cfg {
            let mass_kg: f64 = self.data.model().body_mass().iter().sum();
            self.hoist = Some(hoist::Hoist::new(c, mass_kg, self.base_pos()));
            self.hoist_timed_out = false;
            self.hoist_reengaged = false;
            self.log_hoist(true);
        }
    }

    fn log_hoist(&mut self, engaged: bool) {
        if self.hoist_events.len() < 64 {
            self.hoist_events.push((self.data.time(), engaged));
        }
    }

    /// Engages (over the base where it is) or releases the hoist; false without one.
    pub fn set_hoist(&mut self, engaged: bool) -> bool {
        let base = self.base_pos();
        match self.hoist.as_mut() {
            Some(h) if engaged => h.engage(base),
            Some(h) => h.release(),
            None => return false,
        }
        self.log_hoist(engaged);
        true
    }

    /// The hoist's force on its body for the current state (before `mj_step2`, which uses `xfrc_applied`).
    #[inline]
    fn apply_hoist(&mut self) {
        let release_at = self.hoist_cfg.as_ref().and_then(|c| c.release_after_s);
        if let Some(t) = release_at {
            if !self.hoist_timed_out && self.data.time() >= t {
                self.hoist_timed_out = true;
                self.set_hoist(false);
            }
        }
        let engage_at = self.hoist_cfg.as_ref().and_then(|c| c.engage_at_s);
        if let Some(t) = engage_at {
            if !self.hoist_reengaged && self.data.time() >= t {
                self.hoist_reengaged = true;
                self.set_hoist(true);
            }
        }
        let Some(h) = self.hoist.as_ref() else { return };
        let v = self.data.qvel();
        let b = self.base_dof_adr;
        let f = h.force_n(self.base_pos(), [v[b], v[b + 1], v[b + 2]]);
        let body = self.hoist_body;
        let x = &mut self.data.xfrc_applied_mut()[body];
        x[..3].copy_from_slice(&f);
        x[3..].fill(0.0);
    }

    /// With a scene: the contact forces of the current state (a full `mj_forward`; the state is not
    /// advanced), so the first published object states carry them too.
    fn scene_contacts(&mut self) {
        if let Some(s) = self.scene.as_mut() {
            self.data.forward();
            s.capture(&self.data);
        }
    }

    /// Publishes every body's pose on policy ticks and, in scene pipelines, the object states on policy and task ticks (call after sending
    /// the state `st` that `fill_state` wrote). Does not allocate.
    #[inline]
    pub fn publish_objects(&mut self, st: &RobotState) -> Result<(), rt_common::ipc::IpcError> {
        if st.flags & (state_flags::POLICY_TICK | state_flags::TASK_TICK) == 0 {
            return Ok(());
        }
        if let Some(b) = self.body_poses.as_mut().filter(|_| st.flags & state_flags::POLICY_TICK != 0) {
            b.publish(&self.data, st.header.seq, st.header.sim_time_ns, st.header.wall_time_ns)?;
        }
        match self.scene.as_mut() {
            Some(s) => s.publish(&self.data, st.header.seq, st.header.sim_time_ns, st.header.wall_time_ns),
            None => Ok(()),
        }
    }

    /// Number of actuated joints.
    pub fn n_joints(&self) -> usize {
        self.joints.names.len()
    }

    /// Sim time, s.
    pub fn time_s(&self) -> f64 {
        self.data.ffi().time
    }

    /// The static robot description.
    pub fn robot_info(&self) -> RobotInfo {
        let mut info = RobotInfo::zeroed();
        info.n_joints = self.n_joints() as u32;
        info.physics_dt_ns = (self.dt_s * 1e9).round() as u64;
        for i in 0..self.n_joints() {
            info.joint_names[i] = name_to_bytes(&self.joints.names[i]).expect("joint names fit");
            info.q_min_rad[i] = self.joints.range_rad[i].0;
            info.q_max_rad[i] = self.joints.range_rad[i].1;
            info.tau_max_nm[i] = self.joints.tau_max_nm[i];
            info.q_init_rad[i] = self.init_qpos[self.joints.qpos_adr[i]];
        }
        info
    }

    /// Fills `s` with the current state (valid after `step1`). Does not allocate.
    pub fn fill_state(&self, s: &mut RobotState, seq: u64, flags: u32) {
        let d = &self.data;
        let qpos = d.qpos();
        let qvel = d.qvel();
        let n = self.n_joints();
        s.header.seq = seq;
        s.header.sim_time_ns = (d.ffi().time * 1e9).round() as u64;
        s.n_joints = n as u32;
        s.flags = flags | state_flags::SIMULATED;
        let force = d.actuator_force();
        for i in 0..n {
            s.q_rad[i] = qpos[self.joints.qpos_adr[i]];
            s.dq_rad_s[i] = qvel[self.joints.dof_adr[i]];
            s.tau_est_nm[i] = force[i];
        }
        let b = self.base_qpos_adr;
        let v = self.base_dof_adr;
        s.base_pos_in_world_m = [qpos[b], qpos[b + 1], qpos[b + 2]];
        s.base_quat_wxyz_in_world = [qpos[b + 3], qpos[b + 4], qpos[b + 5], qpos[b + 6]];
        s.base_lin_vel_in_world_m_s = [qvel[v], qvel[v + 1], qvel[v + 2]];
        s.base_ang_vel_in_base_rad_s = [qvel[v + 3], qvel[v + 4], qvel[v + 5]];
        let sd = d.sensordata();
        s.imu_quat_wxyz = match self.imu_quat_adr {
            Some(a) => [sd[a], sd[a + 1], sd[a + 2], sd[a + 3]],
            None => s.base_quat_wxyz_in_world,
        };
        s.imu_gyro_rad_s = match self.imu_gyro_adr {
            Some(a) => [sd[a], sd[a + 1], sd[a + 2]],
            None => s.base_ang_vel_in_base_rad_s,
        };
        s.imu_accel_m_s2 = match self.imu_accel_adr {
            Some(a) => [sd[a], sd[a + 1], sd[a + 2]],
            None => [0.0; 3],
        };
        match self.torso_body {
            Some(t) => {
                s.torso_quat_wxyz = d.xquat()[t];
                // cvel = [angular; linear] in world orientation; angular velocity in the torso frame = Rᵀ ω.
                let cvel = d.cvel()[t];
                let r = d.xmat()[t];
                let w = [cvel[0], cvel[1], cvel[2]];
                s.torso_gyro_rad_s = [
                    r[0] * w[0] + r[3] * w[1] + r[6] * w[2],
                    r[1] * w[0] + r[4] * w[1] + r[7] * w[2],
                    r[2] * w[0] + r[5] * w[1] + r[8] * w[2],
                ];
            }
            None => {
                s.torso_quat_wxyz = s.base_quat_wxyz_in_world;
                s.torso_gyro_rad_s = s.base_ang_vel_in_base_rad_s;
            }
        }
    }

    /// Writes torques to `ctrl` (non-finite values become 0 and are counted; values beyond the
    /// limits are clamped: the PD already guarantees both, this is the last line of defence).
    #[inline]
    pub fn apply_torques(&mut self, tau_nm: &[f64]) {
        let n = self.n_joints();
        let mut bad = 0;
        {
            let lim = &self.joints.tau_max_nm;
            let ctrl = self.data.ctrl_mut();
            for i in 0..n {
                let t = tau_nm[i];
                ctrl[i] = if t.is_finite() {
                    t.clamp(-lim[i], lim[i])
                } else {
                    bad += 1;
                    0.0
                };
            }
        }
        self.nonfinite_torques += bad;
    }

    /// Motor-driver emulation for a stale command: τ = kp·(q* − q) + kd·(dq* − dq) with the last
    /// command's targets and gains on the current state, clamped (what the G1's motor drivers do
    /// with the last LowCmd when the PC side goes quiet). Writes `tau_out`.
    #[inline]
    pub fn hold_command(&self, c: &shared_types::MotorCommand, tau_out: &mut [f64]) {
        let q = self.data.qpos();
        let dq = self.data.qvel();
        for i in 0..self.n_joints().min(c.n_joints as usize) {
            let t = c.kp_nm_rad[i] * (c.q_target_rad[i] - q[self.joints.qpos_adr[i]])
                + c.kd_nm_s_rad[i] * (c.dq_target_rad_s[i] - dq[self.joints.dof_adr[i]]);
            tau_out[i] = if t.is_finite() { t } else { 0.0 };
        }
    }

    /// Integrates one step (`mj_step2`) and computes the next state's kinematics (`mj_step1`).
    #[inline]
    pub fn step(&mut self) {
        self.apply_hoist();
        self.data.step2();
        if let Some(s) = self.scene.as_mut() {
            // efc_force belongs to the contacts in mjData only between mj_step2 and the next mj_step1.
            s.capture(&self.data);
        }
        self.data.step1();
    }

    /// Writes the full physics state (`[n_step, time, nq, nv, qpos…, qvel…, steps_total]`) into
    /// `buf` (no allocation once `buf` has the capacity). `steps_total` counts every step of the run,
    /// `n_step` those since the last reset.
    pub fn checkpoint(&self, n_step: u64, steps_total: u64, buf: &mut Vec<f64>) {
        buf.clear();
        let (qpos, qvel) = (self.data.qpos(), self.data.qvel());
        buf.extend_from_slice(&[n_step as f64, self.data.ffi().time, qpos.len() as f64, qvel.len() as f64]);
        buf.extend_from_slice(qpos);
        buf.extend_from_slice(qvel);
        buf.push(steps_total as f64);
    }

    /// Restores a [`SimCore::checkpoint`]; returns (step since reset, steps of the run), or None when
    /// it does not fit this model.
    pub fn restore(&mut self, c: &[f64]) -> Option<(u64, u64)> {
        if c.len() < 4 {
            return None;
        }
        let (nq, nv) = (c[2] as usize, c[3] as usize);
        if nq != self.data.qpos().len() || nv != self.data.qvel().len() || c.len() != 5 + nq + nv || c.iter().any(|v| !v.is_finite()) {
            return None;
        }
        self.data.reset();
        self.data.qpos_mut().copy_from_slice(&c[4..4 + nq]);
        self.data.qvel_mut().copy_from_slice(&c[4 + nq..4 + nq + nv]);
        // SAFETY: time is a plain f64 field of mjData.
        unsafe { self.data.ffi_mut().time = c[1] };
        self.scene_contacts();
        self.data.step1();
        Some((c[0] as u64, c[4 + nq + nv] as u64))
    }

    /// Pelvis position.
    pub fn base_pos(&self) -> [f64; 3] {
        let q = self.data.qpos();
        let b = self.base_qpos_adr;
        [q[b], q[b + 1], q[b + 2]]
    }
}

/// Where compiled models are cached (MuJoCo's binary MJB format).
pub const MJB_CACHE_DIR: &str = "build/mjb-cache";

fn fnv1a(h: &mut u64, bytes: &[u8]) {
    for b in bytes {
        *h ^= *b as u64;
        *h = h.wrapping_mul(0x100000001b3);
    }
}

/// Hash of an MJCF and every file it includes (recursively), plus the MuJoCo version.
fn mjcf_hash(mjcf: &Path) -> Option<u64> {
    let mut h = 0xcbf29ce484222325u64;
    fnv1a(&mut h, b"mujoco-3.17.0");
    let mut stack = vec![mjcf.to_path_buf()];
    let mut seen = 0;
    while let Some(f) = stack.pop() {
        seen += 1;
        if seen > 64 {
            return None;
        }
        let text = std::fs::read_to_string(&f).ok()?;
        fnv1a(&mut h, f.to_string_lossy().as_bytes());
        fnv1a(&mut h, text.as_bytes());
        let dir = f.parent().unwrap_or(Path::new("."));
        let mut rest = text.as_str();
        while let Some(i) = rest.find("<include") {
            rest = &rest[i..];
            let Some(a) = rest.find("file=\"") else { break };
            let tail = &rest[a + 6..];
            let Some(b) = tail.find('"') else { break };
            stack.push(dir.join(&tail[..b]));
            rest = &tail[b..];
        }
    }
    Some(h)
}

/// Loads an MJCF, compiling it only when its text (or an included file's) changed since the
/// last compile: MuJoCo's mesh processing makes compiling the G1 take ~1 s, loading the cached
/// binary model a few ms. The compiled model is the same either way.
pub fn load_cached(mjcf: &Path) -> Result<MjModel, SimError> {
    let compile = || MjModel::from_xml(mjcf).map_err(|e| SimError::Load { path: mjcf.into(), detail: format!("{e}") });
    let Some(h) = mjcf_hash(mjcf) else { return compile() };
    let cache = Path::new(MJB_CACHE_DIR).join(format!("{h:016x}.mjb"));
    if cache.exists() {
        if let Ok(m) = MjModel::from_mjb(&cache) {
            return Ok(m);
        }
    }
    let m = compile()?;
    if std::fs::create_dir_all(MJB_CACHE_DIR).is_ok() {
        let tmp = cache.with_extension(format!("tmp{}", std::process::id()));
        if m.save_to_file(&tmp).is_ok() && std::fs::metadata(&tmp).map(|md| md.len() > 0).unwrap_or(false) {
            let _ = std::fs::rename(&tmp, &cache);
        } else {
            let _ = std::fs::remove_file(&tmp);
        }
    }
    Ok(m)
}
