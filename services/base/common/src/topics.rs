//! The one typed table of the runtime's iceoryx2 topics: each entry binds a service path (below the
//! run's namespace), its payload type and its QoS, so a process cannot open a service with the wrong
//! payload or different settings from its peers. Open services through these entries
//! (`topics::ROBOT_STATE.subscriber(&node, run, 64)`), not by name.
//!
//! | topic | payload | publisher → subscribers | QoS |
//! |---|---|---|---|
//! | `sim/robot_info` | `RobotInfo` | sim → all | LATCHED |
//! | `sim/state` | `RobotState` | sim → pd, tracker, hit, recorder | STREAM |
//! | `sim/objects` | `ObjectStates` | sim → recorder, top layer | POLICY |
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
//! | `camera/<id>` | `[u8]` + `FrameHeader` | sim → hit, top layer, recorder | FRAMES ([`crate::frames`]) |

use crate::ipc::{IpcError, Pub, Qos, RtNode, Sub};
use core::marker::PhantomData;
use iceoryx2::prelude::ZeroCopySend;
use shared_types::{
    Control, CtlRequest, CtlResponse, JointGains, JointTargets, LogLine, MotionGoal, MotorCommand, ObjectStates, Payload, PdStatus,
    RecorderAck, RobotInfo, RobotState, ServiceStatus, TaskAck,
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
}

/// Robot description, once, latched.
pub const ROBOT_INFO: Topic<RobotInfo> = Topic::new("sim/robot_info", Qos::LATCHED);
/// Robot state, every physics step.
pub const ROBOT_STATE: Topic<RobotState> = Topic::new("sim/state", Qos::STREAM);
/// Scene bodies and contact forces, policy rate.
pub const SIM_OBJECTS: Topic<ObjectStates> = Topic::new("sim/objects", Qos::POLICY);
/// The tracker's joint targets, policy rate.
pub const JOINT_TARGETS: Topic<JointTargets> = Topic::new("tracker/targets", Qos::POLICY);
/// The motion goal the tracker follows, policy rate.
pub const MOTION_GOAL: Topic<MotionGoal> = Topic::new("tracker/motion_goal", Qos::POLICY);
/// The PD's applied command, PD rate.
pub const MOTOR_COMMAND: Topic<MotorCommand> = Topic::new("pd/command", Qos::STREAM);
/// PD status.
pub const PD_STATUS: Topic<PdStatus> = Topic::new("pd/status", Qos::STATUS);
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

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::names;

    #[test]
    fn topic_names_are_the_documented_service_names() {
        let run = "r1";
        assert_eq!(ROBOT_INFO.name(run), names::robot_info(run));
        assert_eq!(ROBOT_STATE.name(run), names::robot_state(run));
        assert_eq!(SIM_OBJECTS.name(run), names::sim_objects(run));
        assert_eq!(JOINT_TARGETS.name(run), names::joint_targets(run));
        assert_eq!(MOTION_GOAL.name(run), names::motion_goal(run));
        assert_eq!(MOTOR_COMMAND.name(run), names::motor_command(run));
        assert_eq!(PD_STATUS.name(run), names::pd_status(run));
        assert_eq!(SERVICE_STATUS.name(run), names::service_status(run));
        assert_eq!(CONTROL.name(run), names::control(run));
        assert_eq!(SUPERVISOR_LOG.name(run), names::supervisor_log(run));
        assert_eq!(CTL_REQUEST.name(run), names::ctl_request(run));
        assert_eq!(CTL_RESPONSE.name(run), names::ctl_response(run));
        assert_eq!(RECORDER_ACK.name(run), names::recorder_ack(run));
        assert_eq!(TASK_ACK.name(run), names::task_ack(run));
        assert_eq!(HIT_Q_REF.name(run), names::hit_q_ref(run));
        assert_eq!(HIT_GAINS.name(run), names::hit_gains(run));
    }
}
