//! The one typed table of the runtime's iceoryx2 topics: each entry binds a service path (below the
//! run's namespace), its payload type and its QoS, so a process cannot open a service with the wrong
//! payload or different settings from its peers. Every process (services, supervisor, top layer,
//! `scripts/ctl`, tests) opens its publish-subscribe services through these entries
//! (`topics::ROBOT_STATE.subscriber(&node, run, 64)`), never by a name string.
//!
//! | topic | payload | publisher → subscribers | QoS |
//! |---|---|---|---|
//! | `sim/robot_info` | `RobotInfo` | sim → all | LATCHED |
//! | `sim/state` | `RobotState` | sim → pd, tracker, hit, recorder | STREAM |
//! | `sim/objects` | `ObjectStates` | sim → recorder, top layer | POLICY |
//! | `sim/body_poses` | `BodyPoses` | sim → recorder | POLICY |
//! | `tracker/targets` | `JointTargets` | tracker → pd, recorder | POLICY |
//! | `tracker/motion_goal` | `MotionGoal` | tracker → recorder | POLICY |
//! | `pd/command` | `MotorCommand` | pd → sim, recorder | STREAM |
//! | `pd/status` | `PdStatus` | pd → supervisor, recorder | STATUS |
//! | `supervisor/status` | `ServiceStatus` | every service → supervisor | STATUS |
//! | `supervisor/control` | `Control` | supervisor → all | STATUS |
//! | `supervisor/log` | `LogLine` | supervisor → recorder | STATUS |
//! | `supervisor/ctl_request` / `ctl_response` | `CtlRequest` / `CtlResponse` | ctl ↔ supervisor | STATUS |
//! | `recorder/ack` | `RecorderAck` | recorder → sim (lockstep gate) | STATUS |
//! | `supervisor/task_ack` | `TaskAck` | top layer → sim (lockstep gate) | STATUS |
//! | `hit/q_ref` | `MotionGoal` | hit → tracker, recorder | POLICY |
//! | `hit/gains` | `JointGains` | hit → tracker | POLICY |
//! | `camera/<id>` | `[u8]` + `FrameHeader` | sim → hit, top layer, recorder | FRAMES ([`CAMERA`]) |
//!
//! Camera frames are variable-size (a `[u8]` slice with a user header), so their entry is a
//! [`FrameTopic`] — one service per camera id — whose ports are [`crate::frames`]' `FramePub` /
//! `FrameSub` rather than [`Pub`] / [`Sub`]; the frame module fixes their QoS to [`Qos::FRAMES`].
//!
//! Not in the table, on purpose: the supervisor's run lock (`shared_types::names::run_lock`), an
//! iceoryx2 *event* service without payload that only the supervisor creates (never opens) so a
//! second supervisor in the same namespace fails; and the IPC bench's services (`benches/src/ipc.rs`),
//! which measure raw iceoryx2 with per-case settings in a namespace of their own.

use crate::frames::{FramePub, FrameSub};
use crate::ipc::{IpcError, Pub, Qos, RtNode, Sub};
use core::marker::PhantomData;
use iceoryx2::prelude::ZeroCopySend;
use shared_types::{
    BodyPoses, Control, CtlRequest, CtlResponse, FsmEvent, JointGains, JointTargets, LogLine, MotionGoal, MotorCommand, ObjectStates,
    Payload, PdStatus, RecorderAck, RobotInfo, RobotState, ServiceStatus, TaskAck,
};

/// One topic: a service path under the run's namespace, its payload type `T` and its QoS.
pub struct Topic<T> {
    /// Path below `<run>/`.
    pub path: &'static str,
    /// Settings every process opens it with.
    pub qos: Qos,
    payload: PhantomData<fn() -> T>,
}

impl<T> Topic<T> {
    const fn new(path: &'static str, qos: Qos) -> Self {
        Self { path, qos, payload: PhantomData }
    }

    /// The full iceoryx2 service name of this topic in run `run_id`.
    pub fn name(&self, run_id: &str) -> String {
        format!("{run_id}/{}", self.path)
    }
}

impl<T: Payload + ZeroCopySend + core::fmt::Debug> Topic<T> {
    /// A publisher on this topic, stamping `epoch` into every header.
    pub fn publisher(&self, node: &RtNode, run_id: &str, epoch: u32) -> Result<Pub<T>, IpcError> {
        Pub::new(node, &self.name(run_id), self.qos, epoch)
    }

    /// A subscriber on this topic with `buffer` slots (capped at the QoS's maximum).
    pub fn subscriber(&self, node: &RtNode, run_id: &str, buffer: usize) -> Result<Sub<T>, IpcError> {
        Sub::new(node, &self.name(run_id), self.qos, buffer)
    }

    /// A subscriber on this topic with the QoS's largest buffer (the recorder's).
    pub fn subscriber_max_buffer(&self, node: &RtNode, run_id: &str) -> Result<Sub<T>, IpcError> {
        self.subscriber(node, run_id, self.qos.max_buffer)
    }
}

/// A camera topic: one frame service per camera id (`<run>/<prefix>/<id>`), `[u8]` frames with a
/// `FrameHeader` user header, opened through [`crate::frames`] with [`Qos::FRAMES`].
pub struct FrameTopic {
    /// Path below `<run>/`, before the camera id.
    pub prefix: &'static str,
}

impl FrameTopic {
    /// Settings every process opens it with (fixed by [`crate::frames::open_frames`]).
    pub const fn qos(&self) -> Qos {
        Qos::FRAMES
    }

    /// The full iceoryx2 service name of camera `camera_id` in run `run_id`.
    pub fn name(&self, run_id: &str, camera_id: u32) -> String {
        format!("{run_id}/{}/{camera_id}", self.prefix)
    }

    /// A publisher of camera `camera_id`'s frames of at most `max_bytes`, stamping `epoch`.
    pub fn publisher(&self, node: &RtNode, run_id: &str, camera_id: u32, max_bytes: usize, epoch: u32) -> Result<FramePub, IpcError> {
        FramePub::new(node, &self.name(run_id, camera_id), max_bytes, epoch)
    }

    /// A subscriber to camera `camera_id` with `buffer` slots that rejects frames over `limit_bytes`.
    pub fn subscriber(&self, node: &RtNode, run_id: &str, camera_id: u32, buffer: usize, limit_bytes: usize) -> Result<FrameSub, IpcError> {
        FrameSub::new(node, &self.name(run_id, camera_id), buffer, limit_bytes)
    }
}

/// Robot description, once, latched.
pub const ROBOT_INFO: Topic<RobotInfo> = Topic::new("sim/robot_info", Qos::LATCHED);
/// Robot state, every physics step.
pub const ROBOT_STATE: Topic<RobotState> = Topic::new("sim/state", Qos::STREAM);
/// Scene bodies and contact forces, policy rate.
pub const SIM_OBJECTS: Topic<ObjectStates> = Topic::new("sim/objects", Qos::POLICY);
/// Every body's world pose, policy rate (the recorder's `/tf`).
pub const BODY_POSES: Topic<BodyPoses> = Topic::new("sim/body_poses", Qos::POLICY);
/// The tracker's joint targets, policy rate.
pub const JOINT_TARGETS: Topic<JointTargets> = Topic::new("tracker/targets", Qos::POLICY);
/// The motion goal the tracker follows, policy rate.
pub const MOTION_GOAL: Topic<MotionGoal> = Topic::new("tracker/motion_goal", Qos::POLICY);
/// The PD's applied command, PD rate.
pub const MOTOR_COMMAND: Topic<MotorCommand> = Topic::new("pd/command", Qos::STREAM);
/// PD status.
pub const PD_STATUS: Topic<PdStatus> = Topic::new("pd/status", Qos::STATUS);
/// The PD's state machine transitions and refusals, as they happen.
pub const FSM_EVENTS: Topic<FsmEvent> = Topic::new("pd/fsm_events", Qos::STATUS);
/// Service heartbeats.
pub const SERVICE_STATUS: Topic<ServiceStatus> = Topic::new("supervisor/status", Qos::STATUS);
/// Supervisor → services control.
pub const CONTROL: Topic<Control> = Topic::new("supervisor/control", Qos::STATUS);
/// Supervisor log lines and events.
pub const SUPERVISOR_LOG: Topic<LogLine> = Topic::new("supervisor/log", Qos::STATUS);
/// `scripts/ctl` requests.
pub const CTL_REQUEST: Topic<CtlRequest> = Topic::new("supervisor/ctl_request", Qos::STATUS);
/// `scripts/ctl` replies.
pub const CTL_RESPONSE: Topic<CtlResponse> = Topic::new("supervisor/ctl_response", Qos::STATUS);
/// Recorder → sim lockstep flow control.
pub const RECORDER_ACK: Topic<RecorderAck> = Topic::new("recorder/ack", Qos::STATUS);
/// Top layer → sim lockstep gate.
pub const TASK_ACK: Topic<TaskAck> = Topic::new("supervisor/task_ack", Qos::STATUS);
/// The skill layer's q_ref at 25 Hz.
pub const HIT_Q_REF: Topic<MotionGoal> = Topic::new("hit/q_ref", Qos::POLICY);
/// The active skill's arm gains.
pub const HIT_GAINS: Topic<JointGains> = Topic::new("hit/gains", Qos::POLICY);
/// Head camera frames (0 = left, 1 = right).
pub const CAMERA: FrameTopic = FrameTopic { prefix: "camera" };

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topic_names_are_the_documented_service_names() {
        let run = "r1";
        let table = [
            (ROBOT_INFO.name(run), "r1/sim/robot_info"),
            (ROBOT_STATE.name(run), "r1/sim/state"),
            (SIM_OBJECTS.name(run), "r1/sim/objects"),
            (BODY_POSES.name(run), "r1/sim/body_poses"),
            (JOINT_TARGETS.name(run), "r1/tracker/targets"),
            (MOTION_GOAL.name(run), "r1/tracker/motion_goal"),
            (MOTOR_COMMAND.name(run), "r1/pd/command"),
            (PD_STATUS.name(run), "r1/pd/status"),
            (SERVICE_STATUS.name(run), "r1/supervisor/status"),
            (CONTROL.name(run), "r1/supervisor/control"),
            (SUPERVISOR_LOG.name(run), "r1/supervisor/log"),
            (CTL_REQUEST.name(run), "r1/supervisor/ctl_request"),
            (CTL_RESPONSE.name(run), "r1/supervisor/ctl_response"),
            (RECORDER_ACK.name(run), "r1/recorder/ack"),
            (TASK_ACK.name(run), "r1/supervisor/task_ack"),
            (HIT_Q_REF.name(run), "r1/hit/q_ref"),
            (HIT_GAINS.name(run), "r1/hit/gains"),
            (CAMERA.name(run, 0), "r1/camera/0"),
            (CAMERA.name(run, 1), "r1/camera/1"),
        ];
        for (name, documented) in &table {
            assert_eq!(name, documented);
        }
        let mut names: Vec<&str> = table.iter().map(|(n, _)| n.as_str()).collect();
        names.push("r1/supervisor/lock");
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), table.len() + 1, "every topic (and the run lock) has its own service name");
        assert_eq!(shared_types::names::run_lock(run), "r1/supervisor/lock");
    }
}
