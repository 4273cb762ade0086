//! iceoryx2 service names. Every name is prefixed with the run's namespace (`run_id`), so runs
//! side by side never meet; the iceoryx2 file prefix is per run as well (see `rt-common`).

/// Robot state, every physics step (sim → pd, tracker, recorder).
pub fn robot_state(run: &str) -> String {
    format!("{run}/sim/state")
}
/// Poses of the scene's tracked bodies and contact-pair forces, policy rate (sim → recorder,
/// supervisor; pipelines with `[scene]`).
pub fn sim_objects(run: &str) -> String {
    format!("{run}/sim/objects")
}
/// Robot description, once with history 1 (sim → everyone).
pub fn robot_info(run: &str) -> String {
    format!("{run}/sim/robot_info")
}
/// Joint targets, policy rate (tracker → pd, recorder).
pub fn joint_targets(run: &str) -> String {
    format!("{run}/tracker/targets")
}
/// Motion goal the tracker follows, policy rate (tracker → recorder).
pub fn motion_goal(run: &str) -> String {
    format!("{run}/tracker/motion_goal")
}
/// Applied motor command, PD rate (pd → sim, recorder).
pub fn motor_command(run: &str) -> String {
    format!("{run}/pd/command")
}
/// PD status (pd → supervisor, recorder).
pub fn pd_status(run: &str) -> String {
    format!("{run}/pd/status")
}
/// Service heartbeats (every service → supervisor).
pub fn service_status(run: &str) -> String {
    format!("{run}/supervisor/status")
}
/// Control messages (supervisor → services).
pub fn control(run: &str) -> String {
    format!("{run}/supervisor/control")
}
/// Recorder flow control (recorder → sim, lockstep).
pub fn recorder_ack(run: &str) -> String {
    format!("{run}/recorder/ack")
}
/// Task-layer flow control (supervisor → sim, lockstep): decisions taken through this state seq.
pub fn task_ack(run: &str) -> String {
    format!("{run}/supervisor/task_ack")
}
/// The run's lock: a second supervisor in the same namespace fails to create it.
pub fn run_lock(run: &str) -> String {
    format!("{run}/supervisor/lock")
}
/// Supervisor log lines and events (supervisor → recorder).
pub fn supervisor_log(run: &str) -> String {
    format!("{run}/supervisor/log")
}
/// `scripts/ctl` requests (ctl → supervisor).
pub fn ctl_request(run: &str) -> String {
    format!("{run}/supervisor/ctl_request")
}
/// `scripts/ctl` replies (supervisor → ctl).
pub fn ctl_response(run: &str) -> String {
    format!("{run}/supervisor/ctl_response")
}
/// Camera frames of camera `camera_id` (0 = left, 1 = right): `[u8]` payload with a
/// [`crate::frame::FrameHeader`] user header (sim → hit, recorder).
pub fn camera(run: &str, camera_id: u32) -> String {
    format!("{run}/camera/{camera_id}")
}
/// Arm gains of the active skill as [`crate::JointGains`], with every q_ref step (hit → tracker).
pub fn hit_gains(run: &str) -> String {
    format!("{run}/hit/gains")
}
/// The skill layer's q_ref at 25 Hz as a [`crate::MotionGoal`] (hit → tracker, recorder).
pub fn hit_q_ref(run: &str) -> String {
    format!("{run}/hit/q_ref")
}
