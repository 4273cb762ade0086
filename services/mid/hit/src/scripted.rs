//! Scripted expert skills (`backend = "scripted"`): `push`, `pick`, `place`. They read the sim's
//! **privileged** state — the tracked objects' true poses and box sizes on `<run>/sim/objects` and the
//! robot's true base pose in `RobotState` — which a real robot does not have: they are demonstrators
//! and stand-ins for learned skills, not deployable controllers. Each one is a small phase machine
//! (a phase enum per script) that, at every 25 Hz step,
//! (a) gives a locomotion command (vx, vy, yaw rate; zero while the arms work) and (b) when the
//! executor asks for a chunk, plans the palm targets of the next 50 steps and turns them into arm
//! q_ref with rt-kinematics' damped-least-squares IK (targets in the pelvis frame, the robot's
//! measured waist in the chain). The chunks go through the same [`crate::executor::Executor`] as
//! HIT's, so chunk modes, switch fades and lockstep waiting apply unchanged.
//!
//! Palm targets are piecewise smooth (smoothstep) segments, each in the world frame (hands fixed
//! in the world while the body sways) or in the pelvis frame (hands carried with the body while it
//! walks). Waist and legs stay with the locomotion policy; the body moves only through commands.
//!
//! The numbers (see services/mid/hit/README.md, "Scripted skills"): the G1 hand is a capsule of
//! radius `palm_radius_m` (0.05 m) around the palm point 8 cm along x of `*_wrist_yaw_link`, so a
//! palm touching a face sits `palm_radius_m` off it; a squeeze of `squeeze_m` puts the target that
//! far inside the bag, and the arm PD turns the error into the normal force.
//!
//! Parameters are typed per script ([`params`]): a key the script does not take is refused when the
//! pipeline is loaded. What one skill leaves to the next (pick's grip for place) is a [`Handover`]
//! value: [`crate::skill::Skill::handover`] after each step, given to the next skill's
//! [`crate::skill::Skill::activate`] by the skill layer, which owns it.

pub mod params;

use crate::skill::Skill;
use anyhow::{bail, Context};
use params::{Common, PickParams, PlaceParams, PushParams, Walk};
use rt_kinematics::nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use rt_kinematics::{ArmIk, ArmSide, IkConfig, IkTarget, JointMap, Model};
use rt_mid_config::SkillConfig;
use shared_types::{ObjectStates, RobotState};

/// A position, m (frame in the name of the variable holding it).
pub type V3 = Vector3<f64>;

/// The arm joints every scripted skill drives (the action joints), left arm then right arm.
pub fn arm_joint_names() -> Vec<String> {
    let mut v = Vec::new();
    for side in ["left", "right"] {
        for j in rt_kinematics::ik::G1_ARM_JOINTS {
            v.push(format!("{side}_{j}_joint"));
        }
    }
    v
}

/// What a scripted skill hands over to the next one after its last step: its palm correction and,
/// while it grips, its planned palm targets (pelvis frame, without the correction), so place carries
/// the bag pick holds without re-gripping (same squeeze, same offsets). The skill layer keeps the
/// newest one and gives it to the next skill it activates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Handover {
    /// Palm offset correction per arm (left, right), pelvis frame, m.
    pub bias_in_pelvis_m: [V3; 2],
    /// Planned palm targets (left, right) at the last step, pelvis frame, m; Some only while gripping.
    pub grip_targets_in_pelvis_m: Option<[V3; 2]>,
}

/// Steps per chunk (as HIT's).
pub const CHUNK: usize = 50;
/// Output step, s.
pub const DT_S: f64 = 0.04;

/// Which script.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Script {
    /// Sweep the obstacle sideways along table A with one palm.
    Push,
    /// Squeeze the bag between both palms and lift it.
    Pick,
    /// Carry the held bag to table B (locomotion commands), lower it, open, retract.
    Place,
}

impl Script {
    fn parse(s: &str) -> Option<Self> {
        match s {
            "push" => Some(Self::Push),
            "pick" => Some(Self::Pick),
            "place" => Some(Self::Place),
            _ => None,
        }
    }

    /// The name in the pipeline (`script = "…"`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Push => "push",
            Self::Pick => "pick",
            Self::Place => "place",
        }
    }
}

/// Push's phases. A stroke is planned when its `BeforeStroke` wait ends; `AfterStroke` waits for it to end.
#[derive(Debug, Clone, Copy, PartialEq)]
enum PushPhase {
    /// Not stepped yet since activation.
    Start,
    /// Waiting until `until_s` to plan `stroke`.
    BeforeStroke { stroke: Stroke, until_s: f64 },
    /// `stroke` (left or right) runs until `until_s`.
    AfterStroke { stroke: Stroke, until_s: f64 },
    /// Done (or nothing left to push): hold.
    Hold,
}

/// Push's strokes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stroke {
    /// The left palm sweeps the obstacle to the pelvis midline.
    Left,
    /// The right palm sweeps it on until it is clear of the bag.
    Right,
    /// One more right stroke when it stopped short.
    RightAgain,
}

/// Pick's phases.
#[derive(Debug, Clone, Copy, PartialEq)]
enum PickPhase {
    /// Not stepped yet since activation.
    Start,
    /// Palms rising to the ready pose until `until_s`, then walking to `stance`.
    Raise { until_s: f64, stance: Stance },
    /// Walking to `stance` since `since_s`.
    Walk { since_s: f64, stance: Stance },
    /// Standing still since `since_s` before reaching for the bag.
    Settle { since_s: f64 },
    /// Reach, squeeze and lift planned: hold.
    Hold,
}

/// Place's phases.
#[derive(Debug, Clone, Copy, PartialEq)]
enum PlacePhase {
    /// Not stepped yet since activation.
    Start,
    /// Moving the held bag to the carry pose until `until_s`.
    CarryPose { until_s: f64 },
    /// Turning in place toward `stance`'s heading since `since_s`.
    Turn { since_s: f64, stance: Stance },
    /// Standing still since `since_s` before lowering.
    Settle { since_s: f64 },
    /// Lower, release and retract planned: hold.
    Hold,
}

/// A script with its typed parameters and its phase.
#[derive(Debug, Clone, Copy)]
enum Machine {
    Push(PushParams, PushPhase),
    Pick(PickParams, PickPhase),
    Place(PlaceParams, PlacePhase),
}

impl Machine {
    fn new(skill: &str, script: Script, over: &std::collections::BTreeMap<String, f64>) -> Result<Self, params::ParamsError> {
        let name = script.name();
        Ok(match script {
            Script::Push => Self::Push(params::parse(skill, name, over)?, PushPhase::Start),
            Script::Pick => Self::Pick(params::parse(skill, name, over)?, PickPhase::Start),
            Script::Place => Self::Place(params::parse(skill, name, over)?, PlacePhase::Start),
        })
    }

    fn common(&self) -> Common {
        match self {
            Self::Push(p, _) => p.into(),
            Self::Pick(p, _) => p.into(),
            Self::Place(p, _) => p.into(),
        }
    }

    /// The same parameters, back at the start.
    fn restarted(self) -> Self {
        match self {
            Self::Push(p, _) => Self::Push(p, PushPhase::Start),
            Self::Pick(p, _) => Self::Pick(p, PickPhase::Start),
            Self::Place(p, _) => Self::Place(p, PlacePhase::Start),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Frame {
    World,
    Pelvis,
}

/// One arm's palm path over a segment.
#[derive(Debug, Clone, Copy)]
struct ArmPath {
    frame: Frame,
    from: V3,
    to: V3,
}

#[derive(Debug, Clone, Copy)]
struct Seg {
    t0: f64,
    dur: f64,
    arms: [ArmPath; 2],
}

/// Rigid pose (world ← body).
#[derive(Debug, Clone, Copy)]
struct Pose {
    p: V3,
    r: Matrix3<f64>,
}

impl Pose {
    fn from_wxyz(p: [f64; 3], q: [f64; 4]) -> Self {
        let uq = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
        Self { p: V3::from(p), r: *uq.to_rotation_matrix().matrix() }
    }
    fn to_world(self, v: &V3) -> V3 {
        self.p + self.r * v
    }
    fn to_local(self, w: &V3) -> V3 {
        self.r.transpose() * (w - self.p)
    }
    fn yaw(&self) -> f64 {
        self.r[(1, 0)].atan2(self.r[(0, 0)])
    }
}

fn rz(yaw: f64) -> Matrix3<f64> {
    let (s, c) = yaw.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

fn wrap(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a < -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

fn smooth(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// A tracked box of the scene: centre pose and half extents.
#[derive(Debug, Clone, Copy)]
struct BoxObj {
    pose: Pose,
    half: V3,
}

fn find_box(o: &ObjectStates, name: &str) -> anyhow::Result<BoxObj> {
    let i = o
        .find(name)
        .with_context(|| format!("scripted skill: '{name}' is not in the sim's ObjectStates (add it to scene.tracked_bodies)"))?;
    let body = Pose::from_wxyz(o.pos_in_world_m[i], o.quat_wxyz[i]);
    let c = body.to_world(&V3::from(o.geom_offset_m[i]));
    Ok(BoxObj { pose: Pose { p: c, r: body.r }, half: V3::from(o.half_extents_m[i]) })
}

/// World-frame horizontal shift (z = 0) that brings `bag`'s footprint inside `table`'s top, `inset_m`
/// in from each edge, the least move that does; its length is capped at `max_m`.
fn place_shift(table: &BoxObj, bag: &BoxObj, inset_m: f64, max_m: f64) -> V3 {
    let local = table.pose.to_local(&bag.pose.p);
    let rel = table.pose.r.transpose() * bag.pose.r;
    let mut d = V3::zeros();
    for i in 0..2 {
        let ext = (0..3).map(|j| rel[(i, j)].abs() * bag.half[j]).sum::<f64>();
        let lim = (table.half[i] - ext - inset_m).max(0.0);
        d[i] = local[i].clamp(-lim, lim) - local[i];
    }
    let mut w = table.pose.r * d;
    w.z = 0.0;
    let n = w.norm();
    if n > max_m && n > 0.0 {
        w *= max_m / n;
    }
    w
}

/// The walking target: pelvis position (world xy) and heading.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Stance {
    x: f64,
    y: f64,
    yaw: f64,
    /// Turn only: the position is not controlled (holosoma cannot step back in place; the turn
    /// drifts the pelvis a few cm, the next stance takes that out).
    yaw_only: bool,
}

/// A scripted skill.
pub struct ScriptedSkill {
    /// Name from the pipeline.
    pub name: String,
    /// Script.
    pub script: Script,
    /// Its parameters and phase.
    machine: Machine,
    /// The parameters the shared planning code reads.
    common: Common,
    model: Model,
    map: JointMap,
    ik: [ArmIk; 2],
    /// Robot index of each action joint (left arm 7, right arm 7).
    pub action_index: Vec<usize>,
    /// kp/kd per action joint while active (none: the policy's).
    pub gains: Option<(Vec<f64>, Vec<f64>)>,
    qpos: Vec<f64>,
    /// Neutral arm pose (action order): the start pose.
    rest_q: Vec<f64>,
    // Run state.
    t_start: Option<f64>,
    /// Walking: since when the stance has been within tolerance.
    in_tol_since: Option<f64>,
    segs: Vec<Seg>,
    /// What the skill before handed over (given at activation).
    incoming: Option<Handover>,
    /// What this skill hands over, as of its last step.
    outgoing: Option<Handover>,
    /// The last chunk's IK solutions (action order) and its first step (seeds for the next).
    last_sol: Vec<f64>,
    last_sol_step: Option<u64>,
    /// Latest locomotion command.
    pub command: [f64; 3],
    /// Palm offset correction per arm (pelvis frame), added to the IK targets.
    bias: [V3; 2],
    /// From this time on the correction along the pelvis y (the squeeze direction) is frozen: the
    /// palm is held off its target by the object it presses.
    grip_from: Option<f64>,
    /// Hand orientations (pelvis frame, wxyz) held from the grip on.
    hold_quat: Option<[[f64; 4]; 2]>,
    /// Low-pass pelvis position and yaw (walking).
    pel_f: Option<(V3, f64)>,
    /// Phase names visited (report).
    pub phase_log: Vec<(f64, &'static str)>,
    /// `G1RT_SKILL_DEBUG=1`: a line on stderr every 0.2 s.
    debug: bool,
}

fn side_gains(v: &Option<Vec<f64>>, what: &str, skill: &str) -> anyhow::Result<Option<Vec<f64>>> {
    let Some(v) = v else { return Ok(None) };
    let full: Vec<f64> = match v.len() {
        7 => v.iter().chain(v.iter()).copied().collect(),
        14 => v.clone(),
        n => bail!("skill '{skill}': {what} has {n} values; give 7 (both arms) or 14 (left then right)"),
    };
    if full.iter().any(|g| !g.is_finite() || *g < 0.0) {
        bail!("skill '{skill}': {what} {full:?} must be finite and ≥ 0");
    }
    Ok(Some(full))
}

/// A skill's arm gains (`arm_kp_nm_rad` / `arm_kd_nm_s_rad`, 7 values for both arms or 14, left then
/// right, in [`arm_joint_names`] order) as (robot joint index, kp, kd), for any backend; None when the
/// skill gives none.
pub fn arm_gains(sc: &SkillConfig, robot_joints: &[String]) -> anyhow::Result<Option<Vec<(usize, f64, f64)>>> {
    let kp = side_gains(&sc.arm_kp_nm_rad, "arm_kp_nm_rad", &sc.name)?;
    let kd = side_gains(&sc.arm_kd_nm_s_rad, "arm_kd_nm_s_rad", &sc.name)?;
    let (kp, kd) = match (kp, kd) {
        (Some(kp), Some(kd)) => (kp, kd),
        (None, None) => return Ok(None),
        _ => bail!("skill '{}': give both arm_kp_nm_rad and arm_kd_nm_s_rad, or neither", sc.name),
    };
    let mut out = Vec::with_capacity(14);
    for (i, n) in arm_joint_names().iter().enumerate() {
        let r = robot_joints
            .iter()
            .position(|j| j == n)
            .with_context(|| format!("skill '{}': arm gains: the robot has no joint '{n}'", sc.name))?;
        out.push((r, kp[i], kd[i]));
    }
    Ok(Some(out))
}

impl ScriptedSkill {
    /// Builds the skill from its config: the robot's MJCF (`robot_mjcf`) and joints (robot order).
    pub fn new(sc: &SkillConfig, robot_mjcf: &std::path::Path, robot_joints: &[String], q_init: &[f64]) -> anyhow::Result<Self> {
        let script_name = sc
            .script
            .as_deref()
            .with_context(|| format!("skill '{}': backend = \"scripted\" needs script = \"push\" | \"pick\" | \"place\"", sc.name))?;
        let script = Script::parse(script_name)
            .with_context(|| format!("skill '{}': unknown script '{script_name}' (known: push, pick, place)", sc.name))?;
        if sc.model.is_some() {
            bail!("skill '{}': a scripted skill takes no model", sc.name);
        }
        let machine = Machine::new(&sc.name, script, &sc.params)?;
        let common = machine.common();
        let model = Model::from_mjcf(robot_mjcf).with_context(|| format!("skill '{}': kinematics of {}", sc.name, robot_mjcf.display()))?;
        let map = JointMap::new(&model, robot_joints)
            .with_context(|| format!("skill '{}': robot joints in {}", sc.name, robot_mjcf.display()))?;
        let ow = common.hand_orient_weight_m_rad.max(common.grip_orient_weight_m_rad).max(0.0);
        let cfg = IkConfig {
            damping: 0.03,
            max_iterations: 40,
            max_step_rad: 0.15,
            tolerance_m: 5e-4,
            tolerance_rad: 0.02,
            orientation_weight_m_per_rad: ow.max(1e-9),
            ..IkConfig::default()
        };
        let ik = [ArmIk::g1(&model, ArmSide::Left, "pelvis", cfg)?, ArmIk::g1(&model, ArmSide::Right, "pelvis", cfg)?];
        let names = arm_joint_names();
        let mut action_index = Vec::new();
        for n in &names {
            action_index.push(
                robot_joints.iter().position(|r| r == n).with_context(|| format!("skill '{}': the robot has no joint '{n}'", sc.name))?,
            );
        }
        // For the report (the service publishes them from arm_gains).
        let gains = arm_gains(sc, robot_joints)?.map(|g| (g.iter().map(|x| x.1).collect(), g.iter().map(|x| x.2).collect()));
        let qpos = model.qpos0().to_vec();
        let rest_q = action_index.iter().map(|&r| q_init.get(r).copied().unwrap_or(0.0)).collect();
        Ok(Self {
            name: sc.name.clone(),
            script,
            machine,
            common,
            model,
            map,
            ik,
            action_index,
            gains,
            qpos,
            rest_q,
            t_start: None,
            in_tol_since: None,
            segs: Vec::new(),
            incoming: None,
            outgoing: None,
            last_sol: vec![0.0; CHUNK * 14],
            last_sol_step: None,
            command: [0.0; 3],
            bias: [V3::zeros(); 2],
            grip_from: None,
            hold_quat: None,
            pel_f: None,
            phase_log: Vec::new(),
            debug: std::env::var_os("G1RT_SKILL_DEBUG").is_some(),
        })
    }

    /// Starts over (the skill was switched to), with what the skill before it handed over.
    pub fn activate(&mut self, handover: Option<Handover>) {
        self.t_start = None;
        self.machine = self.machine.restarted();
        self.in_tol_since = None;
        self.segs.clear();
        self.incoming = handover;
        self.outgoing = None;
        self.last_sol_step = None;
        self.command = [0.0; 3];
        self.bias = [V3::zeros(); 2];
        self.grip_from = None;
        self.hold_quat = None;
        self.pel_f = None;
    }

    /// Logs entering a phase at `t` (the phase itself is the script's enum).
    fn set_phase(&mut self, t: f64, name: &'static str) {
        self.in_tol_since = None;
        self.phase_log.push((t, name));
    }

    /// Palm target of `arm` at time `t` in `frame` (pelvis pose `pel`); None before the first segment.
    fn target_at(&self, t: f64, arm: usize, frame: Frame, pel: &Pose) -> Option<V3> {
        let seg = self.segs.iter().rev().find(|s| s.t0 <= t + 1e-9).or_else(|| self.segs.first())?;
        let a = &seg.arms[arm];
        let x = if seg.dur > 0.0 { smooth((t - seg.t0) / seg.dur) } else { 1.0 };
        let v = a.from + (a.to - a.from) * x;
        Some(match (a.frame, frame) {
            (Frame::World, Frame::Pelvis) => pel.to_local(&v),
            (Frame::Pelvis, Frame::World) => pel.to_world(&v),
            _ => v,
        })
    }

    /// Appends a segment at `t0` moving each arm from where its target is at `t0` to `to` (in `frames`).
    fn move_to(&mut self, t0: f64, dur: Option<f64>, to: [(Frame, V3); 2], pel: &Pose) -> f64 {
        let from = [0, 1].map(|a| self.target_at(t0, a, to[a].0, pel).unwrap_or(to[a].1));
        let dist = (0..2).map(|a| (to[a].1 - from[a]).norm()).fold(0.0, f64::max);
        let dur = dur.unwrap_or_else(|| (dist / self.common.hand_speed_m_s).max(self.common.min_move_s));
        // Later segments are replaced (a plan is made from t0 on).
        self.segs.retain(|s| s.t0 < t0);
        self.segs.push(Seg { t0, dur, arms: [0, 1].map(|a| ArmPath { frame: to[a].0, from: from[a], to: to[a].1 }) });
        t0 + dur
    }

    /// Palm positions (pelvis frame) at the measured joints.
    fn measured_palms(&mut self, s: &RobotState) -> anyhow::Result<[V3; 2]> {
        self.load_qpos(&s.q_rad[..self.map.len()])?;
        let mut out = [V3::zeros(); 2];
        for (a, o) in out.iter_mut().enumerate() {
            let (p, _) = self.ik[a].end_effector_in_frame(&self.model, &self.qpos)?;
            *o = V3::from(p);
        }
        Ok(out)
    }

    fn load_qpos(&mut self, q_robot: &[f64]) -> anyhow::Result<()> {
        // Free joint at the identity: targets are in the pelvis frame.
        self.qpos.copy_from_slice(self.model.qpos0());
        self.map.write_qpos(q_robot, &mut self.qpos)?;
        Ok(())
    }

    fn ready(&self, arm: usize) -> (Frame, V3) {
        let c = &self.common;
        let y = if arm == 0 { 1.0 } else { -1.0 } * c.ready_y_m;
        (Frame::Pelvis, V3::new(c.ready_x_m, y, c.ready_z_m))
    }

    /// Walking command toward `st` from pelvis pose `pel`; returns (command, within tolerance).
    fn walk_command(&self, st: &Stance, pel: &Pose, w: &Walk) -> ([f64; 3], bool) {
        let (pf, yaw) = self.pel_f.unwrap_or((pel.p, pel.yaw()));
        let ew = if st.yaw_only { V3::zeros() } else { V3::new(st.x - pf.x, st.y - pf.y, 0.0) };
        let eb = rz(yaw).transpose() * ew;
        let eyaw = wrap(st.yaw - yaw);
        let ok = ew.norm() < w.walk_tol_m && eyaw.abs() < w.walk_tol_rad;
        if ok {
            return ([0.0; 3], true);
        }
        let mut v = [w.walk_gain * eb.x, w.walk_gain * eb.y, w.walk_yaw_gain * eyaw];
        let lim = [w.walk_max_vx_m_s, w.walk_max_vy_m_s, w.walk_max_yaw_rad_s];
        // Below the policy's standing threshold it stops stepping: keep a minimal speed until in tolerance.
        let lin = (v[0] * v[0] + v[1] * v[1]).sqrt();
        let min = w.walk_min_speed_m_s;
        if ew.norm() >= w.walk_tol_m && lin < min && lin > 1e-9 {
            v[0] *= min / lin;
            v[1] *= min / lin;
        }
        if eyaw.abs() >= w.walk_tol_rad && v[2].abs() < 0.1 {
            v[2] = 0.1 * v[2].signum();
        }
        for i in 0..3 {
            v[i] = v[i].clamp(-lim[i].min(1.0), lim[i].min(1.0));
        }
        (v, false)
    }

    /// Walks toward `st` (walking since `since_s`): sets the command; true once in tolerance for
    /// 0.3 s, or after `timeout_s`.
    fn walk_for(&mut self, t: f64, pel: &Pose, st: &Stance, since_s: f64, w: &Walk, timeout_s: f64) -> bool {
        let (cmd, ok) = self.walk_command(st, pel, w);
        self.command = cmd;
        if ok {
            let since = *self.in_tol_since.get_or_insert(t);
            if t - since >= 0.3 {
                self.command = [0.0; 3];
                return true;
            }
        } else {
            self.in_tol_since = None;
        }
        if t - since_s > timeout_s {
            self.command = [0.0; 3];
            return true;
        }
        false
    }

    /// One 25 Hz step at sim time `t` (s): advances the phase machine, sets [`Self::command`] and, with
    /// `chunk` (`CHUNK × 14`, step-major, action order), plans the arms for steps k … k+49.
    pub fn step(&mut self, k: u64, s: &RobotState, o: &ObjectStates, chunk: Option<&mut [f64]>) -> anyhow::Result<[f64; 3]> {
        let t = k as f64 * DT_S;
        let pel = Pose::from_wxyz(s.base_pos_in_world_m, s.base_quat_wxyz_in_world);
        let a = (DT_S / self.common.walk_filter_s.max(DT_S)).min(1.0);
        self.pel_f = Some(match self.pel_f {
            None => (pel.p, pel.yaw()),
            Some((p, y)) => (p + (pel.p - p) * a, y + wrap(pel.yaw() - y) * a),
        });
        if self.t_start.is_none() {
            self.t_start = Some(t);
            let m = self.measured_palms(s)?;
            // Start from where the palms are.
            self.segs.clear();
            self.segs.push(Seg { t0: t, dur: 0.0, arms: [0, 1].map(|a| ArmPath { frame: Frame::Pelvis, from: m[a], to: m[a] }) });
            self.set_phase(t, "start");
        }
        let machine = self.machine;
        self.machine = match machine {
            Machine::Pick(p, phase) => Machine::Pick(p, self.pick(t, &pel, o, &p, phase)?),
            Machine::Place(p, phase) => Machine::Place(p, self.place(t, &pel, o, &p, phase)?),
            Machine::Push(p, phase) => Machine::Push(p, self.push(t, &pel, o, &p, phase)?),
        };
        self.update_bias(t, s, &pel)?;
        let gripping = self.grip_from.is_some_and(|g| t >= g);
        let grip_targets = if gripping {
            match (self.target_at(t, 0, Frame::Pelvis, &pel), self.target_at(t, 1, Frame::Pelvis, &pel)) {
                (Some(l), Some(r)) => Some([l, r]),
                _ => None,
            }
        } else {
            None
        };
        self.outgoing = Some(Handover { bias_in_pelvis_m: self.bias, grip_targets_in_pelvis_m: grip_targets });
        if let Some(out) = chunk {
            self.plan(k, t, s, &pel, out)?;
        }
        if self.debug && k % 5 == 0 {
            self.debug_lines(t, s, o, &pel)?;
        }
        Ok(self.command)
    }

    /// `G1RT_SKILL_DEBUG=1`: obstacle, bag (with contact forces and palm offsets), phase, pelvis,
    /// command, palms and their targets on stderr (every 0.2 s; not a real-time path).
    fn debug_lines(&mut self, t: f64, s: &RobotState, o: &ObjectStates, pel: &Pose) -> anyhow::Result<()> {
        if let Ok(ob) = find_box(o, "obstacle") {
            eprintln!(
                "scripted {} t {t:.2} obstacle ({:.3}, {:.3}, {:.3}) yaw {:.3} tilt {:.3}",
                self.name,
                ob.pose.p.x,
                ob.pose.p.y,
                ob.pose.p.z,
                ob.pose.yaw(),
                ob.pose.r[(2, 2)].clamp(-1.0, 1.0).acos()
            );
        }
        if let Ok(b) = find_box(o, "bag") {
            let f: Vec<String> = (0..o.n_pairs as usize).map(|i| format!("{:.1}", o.contact_force_n[i])).collect();
            eprintln!(
                "scripted {} t {t:.2} bag ({:.3}, {:.3}, {:.3}) yaw {:.3} tilt {:.3} forces [{}] biasL {:.3?} biasR {:.3?}",
                self.name,
                b.pose.p.x,
                b.pose.p.y,
                b.pose.p.z,
                b.pose.yaw(),
                b.pose.r[(2, 2)].clamp(-1.0, 1.0).acos(),
                f.join(", "),
                self.bias[0].as_slice(),
                self.bias[1].as_slice()
            );
        }
        let palms = self.measured_palms(s)?;
        let tg = [0, 1].map(|a| self.target_at(t, a, Frame::Pelvis, pel).unwrap_or_default());
        let phase = self.phase_log.last().map_or("", |p| p.1);
        eprintln!(
            "scripted {} t {t:.2} phase {phase} pelvis ({:.3}, {:.3}, {:.3}) yaw {:.3} cmd ({:.2}, {:.2}, {:.2}) palmL {:.3?} tgtL {:.3?} palmR {:.3?} tgtR {:.3?}",
            self.name, pel.p.x, pel.p.y, pel.p.z, pel.yaw(), self.command[0], self.command[1], self.command[2],
            palms[0].as_slice(), tg[0].as_slice(), palms[1].as_slice(), tg[1].as_slice()
        );
        Ok(())
    }

    /// Palm target of `arm` at `t` in `frame`: a started skill has one (its first segment is laid at its
    /// first step); a phase reached without one is an error naming the skill, not a panic.
    fn started_target(&self, t: f64, arm: usize, frame: Frame, pel: &Pose) -> anyhow::Result<V3> {
        self.target_at(t, arm, frame, pel).ok_or_else(|| {
            anyhow::anyhow!("scripted skill '{}': no palm path for arm {arm} at t = {t:.3} s (no segment laid yet)", self.name)
        })
    }

    fn pick(&mut self, t: f64, pel: &Pose, o: &ObjectStates, p: &PickParams, phase: PickPhase) -> anyhow::Result<PickPhase> {
        Ok(match phase {
            PickPhase::Start => {
                let end = self.move_to(t, None, [self.ready(0), self.ready(1)], pel);
                let bag = find_box(o, "bag")?;
                let byaw = bag.pose.yaw();
                let d = rz(byaw) * V3::new(p.standoff_m, 0.0, 0.0);
                let stance = Stance { x: bag.pose.p.x - d.x, y: bag.pose.p.y - d.y, yaw: byaw, yaw_only: false };
                // Raise, then walk.
                self.set_phase(t, "raise");
                PickPhase::Raise { until_s: end, stance }
            }
            PickPhase::Raise { until_s, stance } => {
                if t >= until_s {
                    self.set_phase(t, "walk");
                    PickPhase::Walk { since_s: t, stance }
                } else {
                    phase
                }
            }
            PickPhase::Walk { since_s, stance } => {
                if self.walk_for(t, pel, &stance, since_s, &Walk::from(p), p.walk_timeout_s) {
                    self.set_phase(t, "settle");
                    PickPhase::Settle { since_s: t }
                } else {
                    phase
                }
            }
            PickPhase::Settle { since_s } => {
                self.command = [0.0; 3];
                if t - since_s < p.settle_s {
                    return Ok(phase);
                }
                let bag = find_box(o, "bag")?;
                let r = p.palm_radius_m;
                let side = |w: f64, dz: f64| -> [(Frame, V3); 2] {
                    [1.0, -1.0]
                        .map(|sg| (Frame::World, bag.pose.to_world(&V3::new(p.grasp_dx_m, sg * (bag.half.y + r + w), p.grasp_dz_m + dz))))
                };
                let open = p.open_m;
                let t1 = self.move_to(t, None, side(open, p.approach_dz_m), pel);
                let t2 = self.move_to(t1, Some(0.8), side(open, 0.0), pel);
                self.grip_from = Some(t2);
                let t3 = self.move_to(t2, Some(p.squeeze_s), side(-p.squeeze_m, 0.0), pel);
                let t4 = t3 + p.grip_settle_s;
                let lifted = side(-p.squeeze_m, 0.0).map(|(f, v)| (f, v + V3::new(0.0, 0.0, p.lift_m)));
                self.move_to(t4, Some(p.lift_s), lifted, pel);
                self.set_phase(t, "reach_squeeze_lift");
                PickPhase::Hold
            }
            PickPhase::Hold => {
                self.command = [0.0; 3];
                phase
            }
        })
    }

    fn place(&mut self, t: f64, pel: &Pose, o: &ObjectStates, p: &PlaceParams, phase: PlacePhase) -> anyhow::Result<PlacePhase> {
        Ok(match phase {
            PlacePhase::Start => {
                let until_s = self.place_start(t, pel, o, p)?;
                self.set_phase(t, "carry_pose");
                PlacePhase::CarryPose { until_s }
            }
            PlacePhase::CarryPose { until_s } => {
                self.command = [0.0; 3];
                if t >= until_s {
                    // Turn in place (the bag passes over table A).
                    let (_, yaw) = self.pel_f.unwrap_or((pel.p, pel.yaw()));
                    let stance = Stance { x: 0.0, y: 0.0, yaw: yaw + p.turn_rad, yaw_only: true };
                    self.set_phase(t, "turn");
                    PlacePhase::Turn { since_s: t, stance }
                } else {
                    phase
                }
            }
            PlacePhase::Turn { since_s, stance } => {
                // The turn's own timeout: the nominal turning time plus walk_timeout_s.
                let turn_s = p.turn_rad.abs() / p.walk_max_yaw_rad_s.max(1e-3);
                if self.walk_for(t, pel, &stance, since_s, &Walk::from(p), turn_s + p.walk_timeout_s) {
                    self.command = [0.0; 3];
                    self.set_phase(t, "settle");
                    PlacePhase::Settle { since_s: t }
                } else {
                    phase
                }
            }
            PlacePhase::Settle { since_s } => {
                self.command = [0.0; 3];
                if t - since_s < p.settle_s {
                    return Ok(phase);
                }
                self.place_release(t, pel, o, p)?;
                self.set_phase(t, "lower_release_retract");
                PlacePhase::Hold
            }
            PlacePhase::Hold => {
                self.command = [0.0; 3];
                phase
            }
        })
    }

    /// Place's first step: takes over the grip it was handed (or grips the bag where it is) and plans
    /// the carry pose; returns when that move ends.
    fn place_start(&mut self, t: f64, pel: &Pose, o: &ObjectStates, p: &PlaceParams) -> anyhow::Result<f64> {
        let bag = find_box(o, "bag")?;
        self.segs.clear();
        let ho = self.incoming;
        let grip: [V3; 2] = match ho.and_then(|h| h.grip_targets_in_pelvis_m.map(|g| (h, g))) {
            // Carry on with the gripping skill's (pick's) palm targets and correction: the
            // squeeze stays as it was.
            Some((h, g)) => {
                self.bias = h.bias_in_pelvis_m;
                g
            }
            // Nobody gripped: grip the bag where it is now, carried with the body.
            None => {
                let r = p.palm_radius_m;
                if let Some(h) = ho {
                    self.bias = h.bias_in_pelvis_m;
                }
                [1.0, -1.0]
                    .map(|sg| pel.to_local(&bag.pose.to_world(&V3::new(p.grasp_dx_m, sg * (bag.half.y + r - p.squeeze_m), p.grasp_dz_m))))
            }
        };
        self.segs.push(Seg { t0: t, dur: 0.0, arms: [0, 1].map(|a| ArmPath { frame: Frame::Pelvis, from: grip[a], to: grip[a] }) });
        self.grip_from = Some(t);
        // Carry pose: up (clear of table A while turning), closer to the body, a little
        // more squeeze (the bag creeps down the palms while carried).
        let sq = p.carry_squeeze_m;
        let carry = [0, 1].map(|a| {
            let sg = if a == 0 { 1.0 } else { -1.0 };
            (Frame::Pelvis, grip[a] + V3::new(p.carry_dx_m, -sg * sq, p.carry_raise_m))
        });
        Ok(self.move_to(t, Some(p.carry_s), carry, pel))
    }

    /// Place after the turn: moves the bag over table B, lowers it, opens, lifts the palms clear and
    /// retracts.
    fn place_release(&mut self, t: f64, pel: &Pose, o: &ObjectStates, p: &PlaceParams) -> anyhow::Result<()> {
        let tb = find_box(o, "table_b")?;
        let bag = find_box(o, "bag")?;
        let top = tb.pose.p.z + tb.half.z;
        let dz = (top + bag.half.z + p.place_clear_m) - bag.pose.p.z;
        // The least horizontal move of the bag that puts its whole footprint on table B,
        // place_inset_m in from every edge (no bag left hanging over an edge), at most
        // place_reach_m: the arms make it, the feet stay.
        let shift = place_shift(&tb, &bag, p.place_inset_m, p.place_reach_m);
        // Hands fixed in the world from here on.
        let now = [self.started_target(t, 0, Frame::World, pel)?, self.started_target(t, 1, Frame::World, pel)?];
        let over = now.map(|v| (Frame::World, v + shift));
        let t0 = self.move_to(t, Some(p.reach_s), over, pel);
        let lowered = over.map(|(f, v)| (f, v + V3::new(0.0, 0.0, dz)));
        let t1 = self.move_to(t0, Some(p.lower_s), lowered, pel);
        // Open along the pelvis' lateral axis (the squeeze direction): left palm to +y.
        let lat = pel.r * V3::new(0.0, 1.0, 0.0);
        let w = p.release_open_m + p.squeeze_m + p.carry_squeeze_m;
        let opened = [0, 1].map(|a| {
            let sg = if a == 0 { 1.0 } else { -1.0 };
            (Frame::World, lowered[a].1 + lat * (sg * w))
        });
        let t2 = self.move_to(t1, Some(p.release_s), opened, pel);
        // Up until the palms clear the placed bag's top, then back: a palm that goes
        // back beside a bag turned against the body catches its corner and drags it.
        let bag_top = top + 2.0 * bag.half.z;
        let up = opened.map(|(f, v)| (f, V3::new(v.x, v.y, (v.z + p.approach_dz_m).max(bag_top + p.palm_radius_m + 0.03))));
        let t3 = self.move_to(t2, Some(1.0), up, pel);
        // Retract closer to the body than the ready pose (the placed bag's near face is
        // ~0.2 m ahead of the pelvis).
        // … at the lifted height at least (the ready height is below the bag's top
        // here: a palm sinking to it on the way back caught the bag's near edge).
        let back = [0, 1].map(|a| {
            let (f, mut v) = self.ready(a);
            v.x = p.retract_x_m;
            v.z = v.z.max(up[a].1.z - pel.p.z);
            (f, v)
        });
        self.move_to(t3, Some(p.retract_s), back, pel);
        Ok(())
    }

    fn push(&mut self, t: f64, pel: &Pose, o: &ObjectStates, p: &PushParams, phase: PushPhase) -> anyhow::Result<PushPhase> {
        // Two strokes toward −y (to the robot's right, away from table B), the robot standing where
        // it is: the left palm sweeps the obstacle from the +y side to just past the pelvis'
        // midline (as far as the left arm reaches in front of the body), then the right palm,
        // coming down on the obstacle's new +y side, sweeps it on until it is push_clear_m to the
        // bag's right (out of the right forearm's way when pick reaches for the bag).
        Ok(match phase {
            PushPhase::Start => {
                // Both palms up first (from below table A's top, past its front edge), so neither
                // rises into the obstacle later.
                let end = self.move_to(t, None, [self.ready(0), self.ready(1)], pel);
                self.set_phase(t, "raise");
                PushPhase::BeforeStroke { stroke: Stroke::Left, until_s: end + p.settle_s }
            }
            PushPhase::BeforeStroke { stroke, until_s } => {
                self.command = [0.0; 3];
                if t < until_s {
                    return Ok(phase);
                }
                self.push_stroke(t, pel, o, p, stroke)?
            }
            PushPhase::AfterStroke { stroke, until_s } => {
                self.command = [0.0; 3];
                if t < until_s {
                    return Ok(phase);
                }
                if stroke == Stroke::Left {
                    self.set_phase(t, "second_stroke");
                    return Ok(PushPhase::BeforeStroke { stroke: Stroke::Right, until_s: t });
                }
                // The obstacle slides less far than the palm (it turns and slips along the palm):
                // one more right stroke from where it is when it stopped short by more than
                // push_retry_m.
                let ob = find_box(o, "obstacle")?;
                let bag = find_box(o, "bag")?;
                if ob.pose.p.y > bag.pose.p.y - p.push_clear_m + p.push_retry_m {
                    self.set_phase(t, "third_stroke");
                    PushPhase::BeforeStroke { stroke: Stroke::RightAgain, until_s: t }
                } else {
                    self.set_phase(t, "done");
                    PushPhase::Hold
                }
            }
            PushPhase::Hold => {
                self.command = [0.0; 3];
                phase
            }
        })
    }

    /// Plans one push stroke (left: to the pelvis midline; right: until the obstacle is clear of the
    /// bag) and returns the phase that waits for it; an obstacle already off table A ends the script.
    fn push_stroke(&mut self, t: f64, pel: &Pose, o: &ObjectStates, p: &PushParams, stroke: Stroke) -> anyhow::Result<PushPhase> {
        let first = stroke == Stroke::Left;
        let arm = if first { 0 } else { 1 };
        let other = 1 - arm;
        let ob = find_box(o, "obstacle")?;
        let bag = find_box(o, "bag")?;
        let r = p.palm_radius_m;
        // Extent of the (yawed) box along world y.
        let rr = &ob.pose.r;
        let ext_y = rr[(1, 0)].abs() * ob.half.x + rr[(1, 1)].abs() * ob.half.y + rr[(1, 2)].abs() * ob.half.z;
        // Off table A (knocked down): nothing left to push; the monitor reports it.
        let ta = find_box(o, "table_a")?;
        if ob.pose.p.z < ta.pose.p.z {
            self.move_to(t, None, [self.ready(0), self.ready(1)], pel);
            self.set_phase(t, "obstacle_off_table");
            return Ok(PushPhase::Hold);
        }
        let start = ob.pose.p + V3::new(p.push_dx_m, ext_y + r + p.push_gap_m, p.push_dz_m);
        // Where the obstacle's centre should end: stroke 1 as far as the left palm
        // reaches, stroke 2 push_clear_m right of the bag; never back toward +y.
        let goal_y = if first {
            // The palm's end at pelvis y push1_palm_y_m where the palm is (ahead of a
            // pelvis that has yawed, not on its x axis).
            let s_loc = pel.to_local(&start);
            pel.to_world(&V3::new(s_loc.x, p.push1_palm_y_m, s_loc.z)).y - ext_y - r
        } else {
            bag.pose.p.y - p.push_clear_m
        }
        .min(ob.pose.p.y);
        let mut end = V3::new(start.x + p.push_sweep_dx_m, goal_y + ext_y + r, start.z);
        if !first {
            // The right arm's reach to its side: farther out its IK switched branch and
            // the palm stayed off its targets through pick.
            let mut e = pel.to_local(&end);
            if e.y < p.push2_palm_min_y_m {
                e.y = p.push2_palm_min_y_m;
                end = pel.to_world(&e);
            }
        }
        let hold = (Frame::Pelvis, self.started_target(t, other, Frame::Pelvis, pel)?);
        let mk = |v: (Frame, V3)| {
            let mut a = [hold, hold];
            a[arm] = v;
            a
        };
        let up = V3::new(0.0, 0.0, p.approach_dz_m);
        // Come down beside the obstacle from above its top (palm clear of it).
        let top = ob.pose.p.z + rr[(2, 0)].abs() * ob.half.x + rr[(2, 1)].abs() * ob.half.y + rr[(2, 2)].abs() * ob.half.z;
        let high = V3::new(start.x, start.y, (start.z + p.approach_dz_m).max(top + r + 0.05));
        let t1 = self.move_to(t, None, mk((Frame::World, high)), pel);
        let t2 = self.move_to(t1, Some(0.8), mk((Frame::World, start)), pel);
        let dur = ((start.y - end.y).abs() / p.push_speed_m_s.max(1e-3)).max(1.0);
        let t3 = self.move_to(t2, Some(dur), mk((Frame::World, end)), pel);
        // Up clear of the obstacle's top before the palm goes back over it (a palm
        // lifted only approach_dz_m drags it toward the robot, off the front edge).
        let t4 = self.move_to(t3, Some(1.0), mk((Frame::World, V3::new(end.x, end.y, high.z.max(end.z + up.z)))), pel);
        let t5 = self.move_to(t4, None, mk(self.ready(arm)), pel);
        Ok(match stroke {
            Stroke::Left => {
                self.set_phase(t, "sweep_left");
                PushPhase::AfterStroke { stroke, until_s: t5 }
            }
            Stroke::Right => {
                self.set_phase(t, "sweep_right");
                PushPhase::AfterStroke { stroke, until_s: t5 }
            }
            Stroke::RightAgain => {
                self.set_phase(t, "sweep_right_again");
                PushPhase::Hold
            }
        })
    }

    /// Integrates planned − measured palm position (pelvis frame) into [`Self::bias`].
    fn update_bias(&mut self, t: f64, s: &RobotState, pel: &Pose) -> anyhow::Result<()> {
        let ki = self.common.palm_ki;
        if ki <= 0.0 {
            return Ok(());
        }
        let m = self.measured_palms(s)?;
        let lim = self.common.palm_bias_max_m;
        let gripping = self.grip_from.is_some_and(|g| t >= g);
        if gripping && self.hold_quat.is_none() && self.common.grip_orient_weight_m_rad > 0.0 {
            let mut hq = [[1.0, 0.0, 0.0, 0.0]; 2];
            for (a, q) in hq.iter_mut().enumerate() {
                *q = self.ik[a].end_effector_in_frame(&self.model, &self.qpos)?.1;
            }
            self.hold_quat = Some(hq);
        }
        for (a, m_a) in m.iter().enumerate() {
            let Some(tg) = self.target_at(t, a, Frame::Pelvis, pel) else { continue };
            let e = tg - m_a;
            for i in 0..3 {
                if i == 1 && gripping {
                    continue;
                }
                self.bias[a][i] = (self.bias[a][i] + ki * DT_S * e[i]).clamp(-lim, lim);
            }
        }
        Ok(())
    }

    /// IK of the palm targets for steps k … k+49 into `out` (action order).
    fn plan(&mut self, k: u64, t: f64, s: &RobotState, pel: &Pose, out: &mut [f64]) -> anyhow::Result<()> {
        assert_eq!(out.len(), CHUNK * 14);
        // Seed: the previous plan's solution for this step where there is one (continuity of the
        // redundant arm), else the measured joints.
        self.load_qpos(&s.q_rad[..self.map.len()])?;
        let seed_from_last = self.last_sol_step.filter(|&l| k >= l && k < l + CHUNK as u64).map(|l| (k - l) as usize);
        if let Some(j) = seed_from_last {
            for (i, &r) in self.action_index.iter().enumerate() {
                let a = self.map.qpos_adr()[r];
                self.qpos[a] = self.last_sol[j * 14 + i];
            }
        } else {
            // A skill's first plan: seed the arms from the rest pose, not the measured joints, so an
            // arm the previous skill left in another IK branch (after a stroke far across or out to
            // the side: its palm then stayed 6–9 cm off every target) comes back to the usual one.
            for (i, &r) in self.action_index.iter().enumerate() {
                self.qpos[self.map.qpos_adr()[r]] = self.rest_q[i];
            }
        }
        for j in 0..CHUNK {
            let tj = t + j as f64 * DT_S;
            for arm in 0..2 {
                let Some(target) = self.target_at(tj, arm, Frame::Pelvis, pel).map(|v| v + self.bias[arm]) else {
                    for i in 0..7 {
                        out[j * 14 + arm * 7 + i] = self.rest_q[arm * 7 + i];
                    }
                    continue;
                };
                let mut goal = IkTarget::position([target.x, target.y, target.z]);
                if let Some(hq) = self.hold_quat {
                    goal.quat_in_frame_wxyz = Some(hq[arm]);
                } else if self.common.hand_orient_weight_m_rad > 0.0 {
                    goal.quat_in_frame_wxyz = Some([1.0, 0.0, 0.0, 0.0]);
                }
                let sol = self.ik[arm].solve(&self.model, &self.qpos, &goal);
                match sol {
                    Ok(sol) => {
                        for (i, q) in sol.q_rad.iter().enumerate() {
                            let r = self.action_index[arm * 7 + i];
                            let a = self.map.qpos_adr()[r];
                            self.qpos[a] = *q;
                            out[j * 14 + arm * 7 + i] = *q;
                        }
                    }
                    Err(_) => {
                        // Keep the seed (last good) on a failed solve: never a non-finite q_ref.
                        for i in 0..7 {
                            let r = self.action_index[arm * 7 + i];
                            out[j * 14 + arm * 7 + i] = self.qpos[self.map.qpos_adr()[r]];
                        }
                    }
                }
            }
        }
        if out.iter().any(|v| !v.is_finite()) {
            bail!("skill '{}': non-finite arm q_ref planned", self.name);
        }
        self.last_sol.copy_from_slice(out);
        self.last_sol_step = Some(k);
        Ok(())
    }

    /// Report entry.
    pub fn report(&self) -> serde_json::Value {
        serde_json::json!({
            "script": self.script.name(),
            "phases": self.phase_log.iter().map(|(t, n)| serde_json::json!([t, n])).collect::<Vec<_>>(),
            "gains": self.gains.as_ref().map(|(kp, kd)| serde_json::json!({"kp": kp, "kd": kd})),
        })
    }
}

impl Skill for ScriptedSkill {
    fn name(&self) -> &str {
        &self.name
    }

    /// The phase machine and the locomotion command advance at every output step.
    fn steps_every_tick(&self) -> bool {
        true
    }

    /// Privileged: the sim's true object poses.
    fn needs_objects(&self) -> bool {
        true
    }

    fn activate(&mut self, handover: Option<Handover>) {
        ScriptedSkill::activate(self, handover);
    }

    fn step(&mut self, k: u64, state: &RobotState, objects: Option<&ObjectStates>, chunk: Option<&mut [f64]>) -> anyhow::Result<[f64; 3]> {
        let o = objects.with_context(|| format!("scripted skill '{}': no ObjectStates (the sim's [scene] tracked bodies)", self.name))?;
        ScriptedSkill::step(self, k, state, o, chunk)
    }

    fn handover(&self) -> Option<Handover> {
        self.outgoing
    }

    fn report(&self) -> Option<serde_json::Value> {
        Some(ScriptedSkill::report(self))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::{object_name_to_bytes, Payload};
    use std::path::{Path, PathBuf};

    fn root() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../..")
    }

    /// skills-g1's start pose (robot order).
    const Q_INIT: [f64; 29] = [
        -0.312, 0.0, 0.0, 0.669, -0.363, 0.0, -0.312, 0.0, 0.0, 0.669, -0.363, 0.0, 0.0, 0.0, 0.0, 0.2, 0.2, 0.0, 0.6, 0.0, 0.0, 0.0, 0.2,
        -0.2, 0.0, 0.6, 0.0, 0.0, 0.0,
    ];

    fn skill(script: &str, params: &str) -> ScriptedSkill {
        let rc: rt_common::config::RobotConfig =
            rt_common::config::load_toml(&root().join("config/robots/g1_29dof_holosoma.toml")).expect("robot config");
        let sc: SkillConfig =
            toml::from_str(&format!("name = \"{script}\"\nbackend = \"scripted\"\nscript = \"{script}\"\nparams = {{ {params} }}"))
                .expect("skill config");
        ScriptedSkill::new(&sc, &root().join(&rc.mjcf), &rc.joints, &Q_INIT).unwrap_or_else(|e| panic!("{e:#}"))
    }

    /// The robot standing at the origin facing +x in its start pose.
    fn state() -> RobotState {
        let mut s = RobotState::zeroed();
        s.n_joints = 29;
        s.q_rad[..29].copy_from_slice(&Q_INIT);
        s.base_pos_in_world_m = [0.0, 0.0, 0.76];
        s.base_quat_wxyz_in_world = [1.0, 0.0, 0.0, 0.0];
        s
    }

    /// Table A with the bag on it 0.52 m ahead; table B behind; the obstacle aside.
    fn objects() -> ObjectStates {
        let mut o = ObjectStates::zeroed();
        for (i, (name, pos, half)) in [
            ("bag", [0.52, 0.0, 0.85], [0.08, 0.10, 0.07]),
            ("table_a", [0.55, 0.0, 0.76], [0.25, 0.40, 0.02]),
            ("table_b", [-0.6, 0.6, 0.76], [0.30, 0.25, 0.02]),
            ("obstacle", [0.52, -0.45, 0.83], [0.05, 0.05, 0.05]),
        ]
        .into_iter()
        .enumerate()
        {
            o.names[i] = object_name_to_bytes(name).expect("short name");
            o.pos_in_world_m[i] = pos;
            o.quat_wxyz[i] = [1.0, 0.0, 0.0, 0.0];
            o.half_extents_m[i] = half;
        }
        o.n_objects = 4;
        o
    }

    #[test]
    fn a_misspelled_parameter_fails_when_the_skill_is_built_naming_key_and_skill() {
        let rc: rt_common::config::RobotConfig =
            rt_common::config::load_toml(&root().join("config/robots/g1_29dof_holosoma.toml")).expect("robot config");
        let sc: SkillConfig = toml::from_str("name = \"grab\"\nbackend = \"scripted\"\nscript = \"pick\"\nparams = { standof_m = 0.3 }")
            .expect("skill config");
        let e = ScriptedSkill::new(&sc, &root().join(&rc.mjcf), &rc.joints, &Q_INIT).err().expect("refused");
        let m = format!("{e:#}");
        assert!(m.contains("'grab'") && m.contains("standof_m") && m.contains("standoff_m"), "{m}");
    }

    /// Pick steps (no chunks: phase machine and palm correction only) until it grips; what it hands
    /// over then carries its planned palm targets and its palm offsets.
    fn pick_until_gripping(pick: &mut ScriptedSkill, s: &RobotState, o: &ObjectStates) -> (u64, Handover) {
        for k in 0..400u64 {
            pick.step(k, s, o, None).unwrap_or_else(|e| panic!("step {k}: {e:#}"));
            let h = Skill::handover(pick).expect("a handover after every step");
            if h.grip_targets_in_pelvis_m.is_some() {
                return (k, h);
            }
        }
        panic!("pick did not grip in 16 s: phases {:?}", pick.phase_log);
    }

    #[test]
    fn the_handover_carries_picks_palm_targets_and_offsets_to_place() {
        let (s, o) = (state(), objects());
        // A short walk timeout: the fake robot never moves, so pick gives up walking and grips from here.
        let mut pick = skill("pick", "walk_timeout_s = 0.2");
        pick.activate(None);
        let (k, h) = pick_until_gripping(&mut pick, &s, &o);
        let t = k as f64 * DT_S;
        let pel = Pose::from_wxyz(s.base_pos_in_world_m, s.base_quat_wxyz_in_world);
        let grip = h.grip_targets_in_pelvis_m.expect("gripping");
        for (a, g) in grip.iter().enumerate() {
            assert_eq!(Some(*g), pick.target_at(t, a, Frame::Pelvis, &pel), "arm {a}: pick's planned target at its last step");
        }
        assert_eq!(h.bias_in_pelvis_m, pick.bias);
        assert!(
            h.bias_in_pelvis_m.iter().any(|b| b.norm() > 1e-6),
            "the palm correction has integrated something: {:?}",
            h.bias_in_pelvis_m
        );
        // Palms beside the bag's side faces (bag half width 0.10 + palm radius 0.05), left at +y.
        assert!(grip[0].y > 0.10 && grip[1].y < -0.10, "{grip:?}");
        // Place starts from exactly those targets with pick's offsets (palm_ki 0: no correction of its own yet).
        let mut place = skill("place", "palm_ki = 0.0");
        Skill::activate(&mut place, Some(h));
        place.step(k + 1, &s, &o, None).unwrap_or_else(|e| panic!("{e:#}"));
        assert_eq!(place.bias, h.bias_in_pelvis_m);
        for (a, g) in grip.iter().enumerate() {
            assert_eq!(place.segs[0].arms[a].from, *g, "arm {a}: the carry move starts at pick's grip");
            assert_eq!(place.segs[0].arms[a].frame, Frame::Pelvis);
        }
        assert_eq!(place.phase_log.iter().map(|p| p.1).collect::<Vec<_>>(), ["start", "carry_pose"]);
    }

    #[test]
    fn without_a_grip_handed_over_place_grips_the_bag_where_it_is() {
        let (s, o) = (state(), objects());
        let mut place = skill("place", "palm_ki = 0.0");
        let bias = [V3::new(0.01, 0.0, -0.02), V3::new(0.0, 0.01, 0.0)];
        Skill::activate(&mut place, Some(Handover { bias_in_pelvis_m: bias, grip_targets_in_pelvis_m: None }));
        place.step(0, &s, &o, None).unwrap_or_else(|e| panic!("{e:#}"));
        assert_eq!(place.bias, bias, "the offsets still carry over");
        // Bag centre (0.52, 0, 0.85) − pelvis (0, 0, 0.76); palms squeeze_m (0.05) inside the faces at ±0.10 + 0.05.
        let left = place.segs[0].arms[0].from;
        assert!((left - V3::new(0.52, 0.10, 0.10)).norm() < 1e-12, "{left:?}");
    }

    #[test]
    fn activation_starts_the_phase_machine_over() {
        let (s, o) = (state(), objects());
        let mut push = skill("push", "");
        for k in 0..3 {
            push.step(k, &s, &o, None).unwrap_or_else(|e| panic!("{e:#}"));
        }
        assert!(matches!(push.machine, Machine::Push(_, PushPhase::BeforeStroke { stroke: Stroke::Left, .. })), "{:?}", push.machine);
        push.activate(None);
        assert!(matches!(push.machine, Machine::Push(_, PushPhase::Start)));
        assert!(Skill::handover(&push).is_none(), "nothing handed over before its first step");
        push.step(10, &s, &o, None).unwrap_or_else(|e| panic!("{e:#}"));
        assert_eq!(push.phase_log.iter().map(|p| p.1).collect::<Vec<_>>(), ["start", "raise", "start", "raise"]);
    }
}
