//! The shared-memory contract between the runtime's processes.
//!
//! Every payload is `#[repr(C)]`, [`ZeroCopySend`], fixed-capacity (no `String`/`Vec`), and has an
//! explicit iceoryx2 type name that carries the layout version (`g1rt.RobotState.v1`). Every payload
//! starts with a [`Header`]; a receiver calls [`Header::check`] and refuses a peer whose layout
//! version differs, with a message naming the type and both versions.
//!
//! Joint arrays are in **robot order** (the MJCF actuator order; for the G1 this is the
//! unitree_sdk2 motor order) and hold [`MAX_JOINTS`] entries, of which `n_joints` are used.
//! Units and frames are in the field names.

#![warn(missing_docs)]

use iceoryx2::prelude::ZeroCopySend;

pub mod frame;
pub mod kinds;
pub mod names;

pub use kinds::{ControlKind, CtlKind, FsmCause, FsmState, LogKind, PdStage, ServiceKind, ServiceState, UnknownKind};

/// Fixed joint capacity of every payload (≥ 43: the G1 with two 7-DoF hands).
pub const MAX_JOINTS: usize = 48;
/// Fixed keypoint capacity of [`MotionGoal`].
pub const MAX_KEYPOINTS: usize = 16;
/// Bytes per joint name in [`RobotInfo`].
pub const NAME_BYTES: usize = 48;
/// Layout version of this crate's payloads, carried in every header. Bump it whenever any payload
/// layout changes; the iceoryx2 type name of the changed payload gets the new version as well
/// (v2: `MotorCommand` carries the stamps of the targets it was computed from; v3: `PdStatus` has a
/// windowed target gap, `CtlRequest`/`CtlResponse` added; v4: `PdStatus` carries the safety state machine's state,
/// `JointTargets` the policy's default pose, `FsmEvent` added; v5: several policies per run — `JointTargets`,
/// `ServiceStatus` carry the policy slot, `PdStatus` the active policy and switch phase, `FsmEvent` the policies;
/// v6: `RobotState` carries the wireless remote's bytes).
pub const LAYOUT_VERSION: u32 = 6;
/// Policies one pipeline may list (its `[tracker]` policy and `[[policies]]`), each a tracker process.
pub const MAX_POLICIES: usize = 4;
/// "No policy" in the policy-slot fields of [`FsmEvent`].
pub const NO_POLICY: u32 = u32::MAX;

/// Refusal of a sample written by a peer built against another layout.
#[derive(Debug, Clone, thiserror::Error, PartialEq, Eq)]
pub enum HeaderError {
    /// The peer's layout version differs from ours.
    #[error(
        "peer layout mismatch on {type_name}: peer writes layout version {found}, this process reads version {expected}; rebuild both from the same shared-types"
    )]
    LayoutVersion {
        /// The payload type.
        type_name: &'static str,
        /// Our version.
        expected: u32,
        /// The peer's version.
        found: u32,
    },
}

/// Common header of every payload.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("g1rt.Header.v1")]
pub struct Header {
    /// Per-publisher sequence number, increasing by one per sample.
    pub seq: u64,
    /// Simulation (or robot) time of the data, ns.
    pub sim_time_ns: u64,
    /// `CLOCK_MONOTONIC` time when the sample was written, ns (same clock in every process).
    pub wall_time_ns: u64,
    /// Sequence number of the robot state this sample was computed from (0 when not applicable).
    pub source_seq: u64,
    /// `CLOCK_MONOTONIC` stamp of that robot state, ns (for pipeline latency).
    pub source_wall_ns: u64,
    /// [`LAYOUT_VERSION`] of the writer.
    pub layout_version: u32,
    /// Instance epoch of the publishing service, assigned by the supervisor (increases per instance).
    pub epoch: u32,
}

impl Header {
    /// A header stamped with this crate's layout version.
    pub fn new(seq: u64, sim_time_ns: u64, wall_time_ns: u64, epoch: u32) -> Self {
        Self { seq, sim_time_ns, wall_time_ns, source_seq: 0, source_wall_ns: 0, layout_version: LAYOUT_VERSION, epoch }
    }

    /// Refuses a sample of another layout version.
    pub fn check(&self, type_name: &'static str) -> Result<(), HeaderError> {
        if self.layout_version != LAYOUT_VERSION {
            return Err(HeaderError::LayoutVersion { type_name, expected: LAYOUT_VERSION, found: self.layout_version });
        }
        Ok(())
    }
}

/// Implemented by every payload: access to its header and a stable name for messages.
pub trait Payload: Copy + 'static {
    /// Human name used in errors.
    const NAME: &'static str;
    /// The header.
    fn header(&self) -> &Header;
    /// The header, mutable.
    fn header_mut(&mut self) -> &mut Header;
    /// An all-zero value with a current header (payloads are plain data).
    fn zeroed() -> Self;
    /// [`Header::check`] with this payload's name.
    fn check(&self) -> Result<(), HeaderError> {
        self.header().check(Self::NAME)
    }
}

macro_rules! payload {
    ($t:ty, $name:literal) => {
        impl Payload for $t {
            const NAME: &'static str = $name;
            fn header(&self) -> &Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut Header {
                &mut self.header
            }
            fn zeroed() -> Self {
                // SAFETY: every payload is repr(C) plain old data (numbers and arrays of numbers), for
                // which the all-zero bit pattern is a valid value.
                let mut v: Self = unsafe { core::mem::zeroed() };
                v.header.layout_version = LAYOUT_VERSION;
                v
            }
        }
    };
}

/// Bit flags of [`RobotState::flags`].
pub mod state_flags {
    /// A policy (tracker) tick falls on this state: in lockstep the PD waits for targets computed from it.
    pub const POLICY_TICK: u32 = 1 << 0;
    /// A PD tick falls on this state: in lockstep the sim waits for the PD's command for it.
    pub const PD_TICK: u32 = 1 << 1;
    /// The last state of the run.
    pub const END: u32 = 1 << 2;
    /// The state comes from a simulator (ground truth fields valid).
    pub const SIMULATED: u32 = 1 << 3;
    /// The run is in lockstep mode.
    pub const LOCKSTEP: u32 = 1 << 4;
    /// The sim was reset to its initial state at this sample.
    pub const RESET: u32 = 1 << 5;
    /// A task-layer check falls on this state (pipelines with `[task]`): in lockstep the sim waits for
    /// the supervisor's task ack for it before stepping on (planner and monitor decide on exactly it).
    pub const TASK_TICK: u32 = 1 << 6;
    /// The robot side asks for the default pose, not the policy (a bridge's start sequence: ramp and
    /// stand before `scripts/ctl engage` or, with a simulator profile, before the stand time is over). The
    /// tracker answers such policy ticks with the policy's default pose and gains and starts the policy
    /// afresh (its command schedule from t = 0) on the first policy tick without the flag.
    pub const HOLD_DEFAULT: u32 = 1 << 7;
}

/// Measured robot state, published by the sim (or robot bridge) at every physics step.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("g1rt.RobotState.v2")]
pub struct RobotState {
    /// Header; `seq` is the physics step index of this state.
    pub header: Header,
    /// Joints in use.
    pub n_joints: u32,
    /// [`state_flags`].
    pub flags: u32,
    /// Joint positions, rad.
    pub q_rad: [f64; MAX_JOINTS],
    /// Joint velocities, rad/s.
    pub dq_rad_s: [f64; MAX_JOINTS],
    /// Estimated joint torque (the applied actuator force in sim), N·m.
    pub tau_est_nm: [f64; MAX_JOINTS],
    /// Pelvis IMU orientation (w, x, y, z), IMU frame in world.
    pub imu_quat_wxyz: [f64; 4],
    /// Pelvis IMU angular velocity in the IMU frame, rad/s.
    pub imu_gyro_rad_s: [f64; 3],
    /// Pelvis IMU specific force in the IMU frame, m/s².
    pub imu_accel_m_s2: [f64; 3],
    /// Torso IMU orientation (w, x, y, z) in world (G1's secondary IMU; torso body in sim).
    pub torso_quat_wxyz: [f64; 4],
    /// Torso angular velocity in the torso frame, rad/s.
    pub torso_gyro_rad_s: [f64; 3],
    /// Ground truth: pelvis position in world, m (simulated only).
    pub base_pos_in_world_m: [f64; 3],
    /// Ground truth: pelvis orientation (w, x, y, z) in world (simulated only).
    pub base_quat_wxyz_in_world: [f64; 4],
    /// Ground truth: pelvis linear velocity in world, m/s (simulated only).
    pub base_lin_vel_in_world_m_s: [f64; 3],
    /// Ground truth: pelvis angular velocity in the pelvis frame, rad/s (simulated only).
    pub base_ang_vel_in_base_rad_s: [f64; 3],
    /// Through a bridge: the Unitree wireless remote's 40 bytes of the LowState_ (`wireless_remote`); zero in MuJoCo.
    pub wireless_remote: [u8; 40],
}
payload!(RobotState, "RobotState");

/// Joint targets for the PD, published by the tracker at the policy rate.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("g1rt.JointTargets.v3")]
pub struct JointTargets {
    /// Header; `source_seq` is the state the targets were computed from.
    pub header: Header,
    /// Joints in use.
    pub n_joints: u32,
    /// [`JointTargets::DEFAULT_POSE`]: `default_q_rad` holds the policy's default pose;
    /// [`JointTargets::STANDBY`]: another policy drives, these hold the default pose.
    pub flags: u32,
    /// The publishing tracker's policy slot (0: the pipeline's `[tracker]` policy, k: `[[policies]]` k − 1).
    pub policy_slot: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Target positions, rad.
    pub q_rad: [f64; MAX_JOINTS],
    /// Target velocities, rad/s.
    pub dq_rad_s: [f64; MAX_JOINTS],
    /// Position gains, N·m/rad.
    pub kp_nm_rad: [f64; MAX_JOINTS],
    /// Velocity gains, N·m·s/rad.
    pub kd_nm_s_rad: [f64; MAX_JOINTS],
    /// Feed-forward torque, N·m.
    pub tau_ff_nm: [f64; MAX_JOINTS],
    /// 1 where the joint is commanded; uncommanded joints get zero torque.
    pub mask: [u8; MAX_JOINTS],
    /// The policy's default pose, rad (where [`JointTargets::DEFAULT_POSE`] is set): the PD's state machine
    /// ramps to it and stands in it, with `kp_nm_rad`/`kd_nm_s_rad`.
    pub default_q_rad: [f64; MAX_JOINTS],
}
payload!(JointTargets, "JointTargets");

impl JointTargets {
    /// [`JointTargets::flags`] bit: `default_q_rad` is valid.
    pub const DEFAULT_POSE: u32 = 1;
    /// [`JointTargets::flags`] bit: the publishing policy is not the active one; it holds its default pose
    /// (the PD learns every policy's pose and liveness from these and drives from none of them).
    pub const STANDBY: u32 = 2;
    /// [`JointTargets::flags`] bit: these targets hold the policy's default pose instead of being its output
    /// (outside `policy`, during a switch's prepare, or while the robot side asks for the default pose).
    pub const HOLDING: u32 = 4;
}

/// The command the PD applied (what reaches the motors), published at the PD rate.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("g1rt.MotorCommand.v2")]
pub struct MotorCommand {
    /// Header; `source_seq` is the state the torque was computed from.
    pub header: Header,
    /// Joints in use.
    pub n_joints: u32,
    /// [`PdStage`] code of the PD when it computed this command.
    pub mode: u32,
    /// Torque to apply, N·m (already clamped to the model's limits, finite).
    pub tau_nm: [f64; MAX_JOINTS],
    /// Position target used, rad (for a robot bridge that runs the PD on the motor driver).
    pub q_target_rad: [f64; MAX_JOINTS],
    /// Velocity target used, rad/s.
    pub dq_target_rad_s: [f64; MAX_JOINTS],
    /// Position gain used, N·m/rad.
    pub kp_nm_rad: [f64; MAX_JOINTS],
    /// Velocity gain used, N·m·s/rad.
    pub kd_nm_s_rad: [f64; MAX_JOINTS],
    /// Epoch of the tracker instance whose targets were used.
    pub targets_epoch: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Sequence number of the targets used.
    pub targets_seq: u64,
    /// `source_seq` of the targets used: the state the tracker computed them from.
    pub targets_source_seq: u64,
    /// Monotonic stamp of that state, ns (pipeline latency starts here).
    pub targets_source_wall_ns: u64,
    /// Monotonic stamp when the targets were published, ns.
    pub targets_wall_ns: u64,
}
payload!(MotorCommand, "MotorCommand");

impl MotorCommand {
    /// The PD stage this command was computed in, typed.
    pub fn mode(&self) -> Result<PdStage, UnknownKind> {
        PdStage::try_from(self.mode)
    }
    /// Sets the PD stage.
    pub fn set_mode(&mut self, stage: PdStage) {
        self.mode = stage.code();
    }
}

/// A motion goal for the tracker: root velocity command plus joint and keypoint references.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("g1rt.MotionGoal.v1")]
pub struct MotionGoal {
    /// Header.
    pub header: Header,
    /// Forward velocity command in the heading frame, m/s.
    pub vx_m_s: f64,
    /// Lateral velocity command in the heading frame, m/s.
    pub vy_m_s: f64,
    /// Yaw rate command, rad/s.
    pub yaw_rate_rad_s: f64,
    /// Joints in use in `q_ref_rad`/`dq_ref_rad_s`.
    pub n_joints: u32,
    /// Keypoints in use.
    pub n_keypoints: u32,
    /// Joint position reference, rad (robot order).
    pub q_ref_rad: [f64; MAX_JOINTS],
    /// Joint velocity reference, rad/s.
    pub dq_ref_rad_s: [f64; MAX_JOINTS],
    /// 1 where `q_ref_rad` is given.
    pub q_ref_mask: [u8; MAX_JOINTS],
    /// Keypoint references in the pelvis frame, m.
    pub keypoints_in_base_m: [[f64; 3]; MAX_KEYPOINTS],
}
payload!(MotionGoal, "MotionGoal");

/// PD status, published a few times per second and at every stage change.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("g1rt.PdStatus.v6")]
pub struct PdStatus {
    /// Header.
    pub header: Header,
    /// [`PdStage`] code.
    pub stage: u32,
    /// Epoch of the targets' publisher followed.
    pub active_targets_epoch: u32,
    /// PD ticks so far.
    pub ticks: u64,
    /// Ticks started more than one period late (realtime).
    pub deadline_misses: u64,
    /// Targets rejected (NaN/inf, wrong size, layout).
    pub rejected_targets: u64,
    /// Age of the last good targets, ns.
    pub target_age_ns: u64,
    /// Largest gap between two fresh targets so far, ns.
    pub max_target_gap_ns: u64,
    /// Largest gap between two fresh targets since the last `Control::MARK_WINDOW`, ns.
    pub window_max_target_gap_ns: u64,
    /// Sequence number of the last `MARK_WINDOW` seen (0: none).
    pub window_mark: u64,
    /// Realtime: longest PD tick (wake-up → command published) since the last `MARK_WINDOW`, ns.
    pub window_max_tick_ns: u64,
    /// Realtime: latest wake-up after a tick's deadline since the last `MARK_WINDOW`, ns.
    pub window_max_wake_late_ns: u64,
    /// [`FsmState`] code of the safety state machine.
    pub fsm_state: u32,
    /// Transitions of the state machine so far (the tracker restarts its policy when it enters `policy`).
    pub fsm_transitions: u32,
    /// The active policy's slot (the one driving, or during a switch's prepare the one about to).
    pub active_policy: u32,
    /// [`PdStatus::SWITCH_NONE`], [`PdStatus::SWITCH_PREPARE`] or [`PdStatus::SWITCH_COOLDOWN`].
    pub switch_phase: u32,
}
payload!(PdStatus, "PdStatus");

/// A state machine transition or refusal, published by the PD as it happens (the supervisor puts each on
/// `/supervisor/events`, in the summary's `fsm`, and answers `scripts/ctl` with it).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("g1rt.FsmEvent.v2")]
pub struct FsmEvent {
    /// Header (`sim_time_ns`: the PD's time base at the event).
    pub header: Header,
    /// Request id it answers (the `arg_epoch` of the [`ControlKind::Fsm`] message), 0 for none.
    pub request_id: u32,
    /// 1: a transition, 0: a refusal.
    pub accepted: u32,
    /// [`FsmState`] code before.
    pub from: u32,
    /// [`FsmState`] code after (a refusal: the one asked for).
    pub to: u32,
    /// [`FsmCause`] code.
    pub cause: u32,
    /// Bytes of `text` in use.
    pub text_len: u32,
    /// The active policy's slot before ([`NO_POLICY`]: none).
    pub from_policy: u32,
    /// The active policy's slot after (a refusal: the one asked for; [`NO_POLICY`]: none).
    pub to_policy: u32,
    /// Why (a refusal names the joint that is off and by how much), UTF-8.
    pub text: [u8; 192],
}
payload!(FsmEvent, "FsmEvent");

impl PdStatus {
    /// [`PdStatus::switch_phase`]: no switch under way.
    pub const SWITCH_NONE: u32 = 0;
    /// [`PdStatus::switch_phase`]: moving to the next policy's default pose; it does not drive yet.
    pub const SWITCH_PREPARE: u32 = 1;
    /// [`PdStatus::switch_phase`]: the new policy drives; no other switch is accepted.
    pub const SWITCH_COOLDOWN: u32 = 2;
    /// The stage, typed.
    pub fn stage(&self) -> Result<PdStage, UnknownKind> {
        PdStage::try_from(self.stage)
    }
    /// Sets the stage.
    pub fn set_stage(&mut self, stage: PdStage) {
        self.stage = stage.code();
    }
}

/// Static description of the loaded robot, published once by the sim with history 1.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("g1rt.RobotInfo.v1")]
pub struct RobotInfo {
    /// Header.
    pub header: Header,
    /// Actuated joints (robot order = MJCF actuator order).
    pub n_joints: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Physics timestep, ns.
    pub physics_dt_ns: u64,
    /// Joint names (MJCF), NUL-padded UTF-8.
    pub joint_names: [[u8; NAME_BYTES]; MAX_JOINTS],
    /// Lower joint limit, rad (−inf when unlimited).
    pub q_min_rad: [f64; MAX_JOINTS],
    /// Upper joint limit, rad (+inf when unlimited).
    pub q_max_rad: [f64; MAX_JOINTS],
    /// Torque limit (symmetric), N·m, from the MJCF.
    pub tau_max_nm: [f64; MAX_JOINTS],
    /// Default/initial joint position, rad.
    pub q_init_rad: [f64; MAX_JOINTS],
}
payload!(RobotInfo, "RobotInfo");

impl RobotInfo {
    /// Joint name `i` as a str.
    pub fn joint_name(&self, i: usize) -> &str {
        name_from_bytes(&self.joint_names[i])
    }
    /// Index of a joint by name.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        (0..self.n_joints as usize).find(|&i| self.joint_name(i) == name)
    }
}

/// Writes a name into a fixed NUL-padded buffer; errors when it does not fit.
pub fn name_to_bytes(name: &str) -> Result<[u8; NAME_BYTES], String> {
    let b = name.as_bytes();
    if b.len() >= NAME_BYTES {
        return Err(format!("name '{name}' is longer than {} bytes", NAME_BYTES - 1));
    }
    let mut out = [0u8; NAME_BYTES];
    out[..b.len()].copy_from_slice(b);
    Ok(out)
}

/// Reads a NUL-padded name.
pub fn name_from_bytes(b: &[u8; NAME_BYTES]) -> &str {
    let end = b.iter().position(|&c| c == 0).unwrap_or(NAME_BYTES);
    core::str::from_utf8(&b[..end]).unwrap_or("<invalid utf-8>")
}

/// Heartbeat/state of one service instance, published on the run's status service.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("g1rt.ServiceStatus.v2")]
pub struct ServiceStatus {
    /// Header (epoch = the instance's epoch).
    pub header: Header,
    /// [`ServiceKind`] code.
    pub kind: u32,
    /// [`ServiceState`] code.
    pub state: u32,
    /// OS process id.
    pub pid: u32,
    /// Which instance of its kind: a tracker's policy slot (0 for every other service).
    pub instance: u32,
    /// Free-form counter (service specific: e.g. samples written by the recorder).
    pub counter: u64,
}
payload!(ServiceStatus, "ServiceStatus");

impl ServiceStatus {
    /// The reporting service's kind, typed.
    pub fn kind(&self) -> Result<ServiceKind, UnknownKind> {
        ServiceKind::try_from(self.kind)
    }
    /// The reported state, typed.
    pub fn state(&self) -> Result<ServiceState, UnknownKind> {
        ServiceState::try_from(self.state)
    }
    /// Sets the reporting service's kind.
    pub fn set_kind(&mut self, kind: ServiceKind) {
        self.kind = kind.code();
    }
    /// Sets the reported state.
    pub fn set_state(&mut self, state: ServiceState) {
        self.state = state.code();
    }
}

/// Bytes of text in a [`CtlRequest`].
pub const CTL_TEXT_BYTES: usize = 2048;
/// Bytes of JSON in a [`CtlResponse`].
pub const CTL_REPLY_BYTES: usize = 8192;

/// A `scripts/ctl` request to the supervisor.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("g1rt.CtlRequest.v3")]
pub struct CtlRequest {
    /// Header.
    pub header: Header,
    /// Random id chosen by the client; the reply carries it.
    pub request_id: u64,
    /// [`CtlKind`] code.
    pub kind: u32,
    /// Bytes used in `text`.
    pub text_len: u32,
    /// Numeric arguments.
    pub args: [f64; 4],
    /// Service addressed (NUL-padded).
    pub service: [u8; NAME_BYTES],
    /// Text argument (UTF-8).
    pub text: [u8; CTL_TEXT_BYTES],
}
payload!(CtlRequest, "CtlRequest");

impl CtlRequest {
    /// The request kind, typed.
    pub fn kind(&self) -> Result<CtlKind, UnknownKind> {
        CtlKind::try_from(self.kind)
    }
    /// Sets the request kind.
    pub fn set_kind(&mut self, kind: CtlKind) {
        self.kind = kind.code();
    }
}

/// The supervisor's reply: one JSON object.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("g1rt.CtlResponse.v3")]
pub struct CtlResponse {
    /// Header.
    pub header: Header,
    /// The request's id.
    pub request_id: u64,
    /// 1 = ok.
    pub ok: u32,
    /// Bytes used in `json`.
    pub len: u32,
    /// UTF-8 JSON.
    pub json: [u8; CTL_REPLY_BYTES],
}
payload!(CtlResponse, "CtlResponse");

/// Copies `s` into `buf`, truncating at a char boundary; returns the bytes used.
pub fn write_text(buf: &mut [u8], s: &str) -> usize {
    let mut end = s.len().min(buf.len());
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    buf[..end].copy_from_slice(&s.as_bytes()[..end]);
    end
}

/// Reads `len` bytes of UTF-8 text from `buf`.
pub fn read_text(buf: &[u8], len: usize) -> &str {
    core::str::from_utf8(&buf[..len.min(buf.len())]).unwrap_or("<invalid utf-8>")
}

/// A control message from the supervisor.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("g1rt.Control.v1")]
pub struct Control {
    /// Header.
    pub header: Header,
    /// [`ControlKind`] code.
    pub kind: u32,
    /// Service addressed ([`ServiceKind`] code), or [`Control::ALL_SERVICES`].
    pub target_kind: u32,
    /// Epoch argument.
    pub arg_epoch: u32,
    /// Reserved.
    pub reserved: u32,
    /// Numeric arguments.
    pub args: [f64; 4],
}
payload!(Control, "Control");

impl Control {
    /// [`Control::target_kind`] of a message for every service.
    pub const ALL_SERVICES: u32 = u32::MAX;

    /// A message of `kind` for service `target` (`None`: every service), other fields zero.
    pub fn new(kind: ControlKind, target: Option<ServiceKind>) -> Self {
        let mut c = Self::zeroed();
        c.set_kind(kind);
        c.set_target(target);
        c
    }
    /// The control kind, typed.
    pub fn kind(&self) -> Result<ControlKind, UnknownKind> {
        ControlKind::try_from(self.kind)
    }
    /// Sets the control kind.
    pub fn set_kind(&mut self, kind: ControlKind) {
        self.kind = kind.code();
    }
    /// The service addressed, typed (`None`: every service).
    pub fn target(&self) -> Result<Option<ServiceKind>, UnknownKind> {
        match self.target_kind {
            Self::ALL_SERVICES => Ok(None),
            k => ServiceKind::try_from(k).map(Some),
        }
    }
    /// Sets the service addressed (`None`: every service).
    pub fn set_target(&mut self, target: Option<ServiceKind>) {
        self.target_kind = target.map_or(Self::ALL_SERVICES, ServiceKind::code);
    }
    /// Whether the message is for `service`: addressed to it or to every service.
    pub fn is_for(&self, service: ServiceKind) -> bool {
        self.target_kind == Self::ALL_SERVICES || self.target_kind == service.code()
    }
}

/// Recorder → sim flow control: the highest state sequence whose samples are all taken.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("g1rt.RecorderAck.v1")]
pub struct RecorderAck {
    /// Header.
    pub header: Header,
    /// Every sample up to and including this state sequence number has been taken.
    pub taken_through_seq: u64,
}
payload!(RecorderAck, "RecorderAck");

/// Top layer → sim flow control in lockstep (`<run>/supervisor/task_ack`): the task layer (planner,
/// monitor, skill selector) has taken its decisions on every `TASK_TICK` state up to and including
/// `decided_through_seq`, so the sim may step past them. Its own type, not [`RecorderAck`]: the two
/// gates mean different things and evolve separately.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("g1rt.TaskAck.v1")]
pub struct TaskAck {
    /// Header.
    pub header: Header,
    /// Decisions are taken on every task tick up to and including this state sequence number.
    pub decided_through_seq: u64,
}
payload!(TaskAck, "TaskAck");

/// Bytes of text in a [`LogLine`].
pub const LOG_TEXT_BYTES: usize = 16 * 1024;

/// A human log line or a machine event (one JSON object with an `"event"` field), published by the
/// supervisor; the recorder writes them to `/supervisor/log` and `/supervisor/events`.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("g1rt.LogLine.v2")]
pub struct LogLine {
    /// Header.
    pub header: Header,
    /// [`LogKind`] code: 0 = human log line, 1 = event JSON.
    pub kind: u32,
    /// Log level (foxglove.Log levels: 1 debug, 2 info, 3 warning, 4 error, 5 fatal).
    pub level: u32,
    /// Bytes used in `text`.
    pub len: u32,
    /// Reserved.
    pub reserved: u32,
    /// UTF-8 text (truncated at a char boundary when longer).
    pub text: [u8; LOG_TEXT_BYTES],
}
payload!(LogLine, "LogLine");

impl LogLine {
    /// The kind, typed.
    pub fn kind(&self) -> Result<LogKind, UnknownKind> {
        LogKind::try_from(self.kind)
    }
    /// Sets the kind.
    pub fn set_kind(&mut self, kind: LogKind) {
        self.kind = kind.code();
    }

    /// Sets the text, truncating at a char boundary.
    pub fn set_text(&mut self, s: &str) {
        let mut end = s.len().min(LOG_TEXT_BYTES);
        while !s.is_char_boundary(end) {
            end -= 1;
        }
        self.text[..end].copy_from_slice(&s.as_bytes()[..end]);
        self.len = end as u32;
    }
    /// The text.
    pub fn text(&self) -> &str {
        core::str::from_utf8(&self.text[..(self.len as usize).min(LOG_TEXT_BYTES)]).unwrap_or("<invalid utf-8>")
    }
}

/// Body capacity of [`ObjectStates`].
pub const MAX_OBJECTS: usize = 16;
/// Contact-pair capacity of [`ObjectStates`].
pub const MAX_CONTACT_PAIRS: usize = 16;
/// Bytes per body name in [`ObjectStates`].
pub const OBJECT_NAME_BYTES: usize = 32;

/// Poses of the scene's tracked bodies and the normal force of its contact pairs, published by the
/// sim at every policy tick of a pipeline with a `[scene]` (`<run>/sim/objects`). Bodies are those
/// of `scene.tracked_bodies`, pairs those of `scene.contact_pairs`, in config order. A new payload
/// with its own type name: the layout version of the others is unchanged.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("g1rt.ObjectStates.v1")]
pub struct ObjectStates {
    /// Header (`source_seq` = the state this was taken at; `seq` counts publications).
    pub header: Header,
    /// Bodies used.
    pub n_objects: u32,
    /// Contact pairs used.
    pub n_pairs: u32,
    /// MJCF body names, NUL-padded UTF-8.
    pub names: [[u8; OBJECT_NAME_BYTES]; MAX_OBJECTS],
    /// Body frame origin in the world, m.
    pub pos_in_world_m: [[f64; 3]; MAX_OBJECTS],
    /// Body frame orientation in the world (w, x, y, z).
    pub quat_wxyz: [[f64; 4]; MAX_OBJECTS],
    /// Linear velocity of the body frame origin in the world frame, m/s.
    pub lin_vel_in_world_m_s: [[f64; 3]; MAX_OBJECTS],
    /// Half sizes of the body's first box geom in that geom's frame, m (0 when the body has none).
    /// The task scene's bodies have it at the body origin, axes aligned (see `geom_offset_m`).
    pub half_extents_m: [[f64; 3]; MAX_OBJECTS],
    /// Body names of each contact pair (a side may also name a geom of the world body, e.g. `floor`).
    pub pair_names: [[[u8; OBJECT_NAME_BYTES]; 2]; MAX_CONTACT_PAIRS],
    /// Summed normal force of every contact between the two sides' geoms, N (of the last physics
    /// step's constraint solve, i.e. the step that produced this state).
    pub contact_force_n: [f64; MAX_CONTACT_PAIRS],
    /// Position of that box geom's centre in the body frame, m (0 for the task scene's bodies: the
    /// box's world centre is `pos_in_world_m + R(quat_wxyz) · geom_offset_m`).
    pub geom_offset_m: [[f64; 3]; MAX_OBJECTS],
    /// Contacts counted into each pair's force.
    pub contact_count: [u32; MAX_CONTACT_PAIRS],
}
payload!(ObjectStates, "ObjectStates");

/// Writes a body name into an [`ObjectStates`] name buffer; errors when it does not fit.
pub fn object_name_to_bytes(name: &str) -> Result<[u8; OBJECT_NAME_BYTES], String> {
    let b = name.as_bytes();
    if b.len() >= OBJECT_NAME_BYTES {
        return Err(format!("body name '{name}' is longer than {} bytes", OBJECT_NAME_BYTES - 1));
    }
    let mut out = [0u8; OBJECT_NAME_BYTES];
    out[..b.len()].copy_from_slice(b);
    Ok(out)
}

fn object_name_str(b: &[u8; OBJECT_NAME_BYTES]) -> &str {
    let end = b.iter().position(|&c| c == 0).unwrap_or(OBJECT_NAME_BYTES);
    core::str::from_utf8(&b[..end]).unwrap_or("<invalid utf-8>")
}

impl ObjectStates {
    /// Name of body `i`.
    pub fn object_name(&self, i: usize) -> &str {
        object_name_str(&self.names[i])
    }
    /// Index of a body by name.
    pub fn find(&self, name: &str) -> Option<usize> {
        (0..(self.n_objects as usize).min(MAX_OBJECTS)).find(|&i| self.object_name(i) == name)
    }
    /// The two names of contact pair `k`.
    pub fn pair_name(&self, k: usize) -> (&str, &str) {
        (object_name_str(&self.pair_names[k][0]), object_name_str(&self.pair_names[k][1]))
    }
    /// Normal force of the pair (a, b) in either order, N; None when it is not a configured pair.
    pub fn pair_force(&self, a: &str, b: &str) -> Option<f64> {
        (0..(self.n_pairs as usize).min(MAX_CONTACT_PAIRS)).find_map(|k| {
            let (x, y) = self.pair_name(k);
            ((x == a && y == b) || (x == b && y == a)).then_some(self.contact_force_n[k])
        })
    }
}

/// Body capacity of [`BodyPoses`] (the G1 with hands and a task scene has fewer).
pub const MAX_BODIES: usize = 64;

/// Every body's world pose (`<run>/sim/body_poses`, sim → recorder, at policy ticks): the recorder's
/// `/tf`. Body `i` is the model's body `i + 1` (the world body 0 is left out); the names are the
/// model's, which the recorder reads from the same model. A new payload with its own type name: the
/// layout version of the others is unchanged.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("g1rt.BodyPoses.v1")]
pub struct BodyPoses {
    /// Header (`source_seq` = the state these poses are of; `sim_time_ns` its sim time).
    pub header: Header,
    /// Bodies used (the model's bodies less the world, at most [`MAX_BODIES`]).
    pub n_bodies: u32,
    /// The model's bodies less the world (more than `n_bodies` when the model has more than fit).
    pub model_bodies: u32,
    /// Body frame origin in the world (MuJoCo `xpos`), m.
    pub pos_in_world_m: [[f64; 3]; MAX_BODIES],
    /// Body frame orientation in the world (MuJoCo `xquat`: w, x, y, z).
    pub quat_wxyz: [[f64; 4]; MAX_BODIES],
}
payload!(BodyPoses, "BodyPoses");

/// Per-joint PD gains the skill layer asks for while a skill is active (`<run>/hit/gains`, hit →
/// tracker, published with every q_ref step just before it): e.g. a scripted carrying skill's stiffer
/// arm gains. The tracker applies them to its `external_joints` where `mask` is set (clamped; a
/// non-finite or masked-off entry keeps the policy's gain). A new payload with its own type name: the
/// layout version of the others is unchanged.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("g1rt.JointGains.v1")]
pub struct JointGains {
    /// Header (`sim_time_ns` = the q_ref step's).
    pub header: Header,
    /// Joints in use (robot order).
    pub n_joints: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Position gains, N·m/rad.
    pub kp_nm_rad: [f64; MAX_JOINTS],
    /// Velocity gains, N·m·s/rad.
    pub kd_nm_s_rad: [f64; MAX_JOINTS],
    /// 1 where the gains are given.
    pub mask: [u8; MAX_JOINTS],
}
payload!(JointGains, "JointGains");

/// Guards against a joint count beyond capacity.
pub fn check_joint_count(n: usize) -> Result<(), String> {
    if n > MAX_JOINTS {
        Err(format!("{n} joints exceed the payload capacity of {MAX_JOINTS}"))
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_mismatch_is_refused_with_names() {
        let mut s = RobotState::zeroed();
        assert!(s.check().is_ok());
        s.header.layout_version = 7;
        let e = s.check().unwrap_err().to_string();
        assert!(e.contains("RobotState") && e.contains('7') && e.contains(&LAYOUT_VERSION.to_string()), "{e}");
    }

    #[test]
    fn names_round_trip_and_overflow() {
        let b = name_to_bytes("left_hip_pitch_joint").unwrap();
        assert_eq!(name_from_bytes(&b), "left_hip_pitch_joint");
        assert!(name_to_bytes(&"x".repeat(NAME_BYTES)).is_err());
    }

    #[test]
    fn capacity_and_type_names() {
        // Checked at compile time: the G1 with hands has 43 joints.
        const _: () = assert!(MAX_JOINTS >= 43);
        // SAFETY: type_name only reads a static string.
        unsafe {
            assert_eq!(<RobotState as ZeroCopySend>::type_name(), "g1rt.RobotState.v2");
            assert_eq!(<JointTargets as ZeroCopySend>::type_name(), "g1rt.JointTargets.v3");
        }
        // The header is at offset 0 of every payload.
        let s = RobotState::zeroed();
        assert_eq!(core::ptr::addr_of!(s.header) as usize, core::ptr::addr_of!(s) as usize);
    }

    #[test]
    fn typed_setters_write_the_wire_codes_and_control_targets_read_back() {
        let c = Control::new(ControlKind::SetSkill, Some(ServiceKind::Hit));
        assert_eq!((c.kind, c.target_kind), (9, 4));
        assert_eq!((c.kind(), c.target()), (Ok(ControlKind::SetSkill), Ok(Some(ServiceKind::Hit))));
        assert!(c.is_for(ServiceKind::Hit) && !c.is_for(ServiceKind::Pd));
        let all = Control::new(ControlKind::Stop, None);
        assert_eq!(all.target_kind, Control::ALL_SERVICES);
        assert_eq!(all.target(), Ok(None));
        assert!(ServiceKind::ALL.iter().all(|&k| all.is_for(k)));
        let mut bad = Control::zeroed();
        bad.target_kind = 77;
        assert_eq!(bad.target(), Err(UnknownKind { kind: "ServiceKind", value: 77 }));
        assert!(!bad.is_for(ServiceKind::Sim));
        assert_eq!(bad.kind(), Err(UnknownKind { kind: "ControlKind", value: 0 }));

        let mut st = ServiceStatus::zeroed();
        st.set_kind(ServiceKind::Recorder);
        st.set_state(ServiceState::Stopping);
        assert_eq!((st.kind, st.state, st.kind(), st.state()), (3, 4, Ok(ServiceKind::Recorder), Ok(ServiceState::Stopping)));
        let mut m = MotorCommand::zeroed();
        m.set_mode(PdStage::StartRamp);
        assert_eq!((m.mode, m.mode()), (4, Ok(PdStage::StartRamp)));
        let mut p = PdStatus::zeroed();
        p.set_stage(PdStage::Hold);
        assert_eq!((p.stage, p.stage()), (1, Ok(PdStage::Hold)));
        let mut r = CtlRequest::zeroed();
        r.set_kind(CtlKind::Swap);
        assert_eq!((r.kind, r.kind()), (2, Ok(CtlKind::Swap)));
        let mut l = LogLine::zeroed();
        l.set_kind(LogKind::Event);
        assert_eq!((l.kind, l.kind()), (1, Ok(LogKind::Event)));
    }

    #[test]
    fn object_states_names_find_and_pair_force() {
        let mut o = ObjectStates::zeroed();
        assert!(o.check().is_ok());
        for (i, n) in ["bag", "table_a", "left_wrist_yaw_link"].iter().enumerate() {
            o.names[i] = object_name_to_bytes(n).unwrap();
        }
        o.n_objects = 3;
        o.pair_names[0] = [object_name_to_bytes("bag").unwrap(), object_name_to_bytes("table_a").unwrap()];
        o.contact_force_n[0] = 9.81;
        o.pair_names[1] = [object_name_to_bytes("left_wrist_yaw_link").unwrap(), object_name_to_bytes("bag").unwrap()];
        o.contact_force_n[1] = 2.5;
        o.n_pairs = 2;
        assert_eq!(o.object_name(2), "left_wrist_yaw_link");
        assert_eq!(o.find("table_a"), Some(1));
        assert_eq!(o.find("table_b"), None);
        assert_eq!(o.pair_force("bag", "table_a"), Some(9.81));
        assert_eq!(o.pair_force("table_a", "bag"), Some(9.81));
        assert_eq!(o.pair_force("bag", "left_wrist_yaw_link"), Some(2.5));
        assert_eq!(o.pair_force("bag", "floor"), None);
        assert!(object_name_to_bytes(&"x".repeat(OBJECT_NAME_BYTES)).is_err());
        // SAFETY: type_name only reads a static string.
        unsafe { assert_eq!(<ObjectStates as ZeroCopySend>::type_name(), "g1rt.ObjectStates.v1") };
        assert_eq!(core::mem::offset_of!(ObjectStates, header), 0);
    }
}
