//! What the supervisor's state machine ([`crate::machine::Supervisor`]) drives, as small traits: the clock,
//! the child processes, and the outbox (control messages, ctl replies, log lines and events). The real
//! ones are [`SystemClock`], [`crate::spawn::ProcessChildren`] and the iceoryx2 outbox of
//! [`crate::supervise::run`]; unit tests use fakes.

use serde_json::Value;
use shared_types::{ControlKind, ServiceKind};
use std::path::Path;

/// Monotonic time, and waiting on it.
pub trait Clock {
    /// Monotonic now, ns.
    fn now_ns(&self) -> u64;
    /// Waits `ns` (a fake clock advances by it).
    fn sleep_ns(&self, ns: u64);
}

/// The system's monotonic clock ([`rt_common::time::monotonic_ns`]) and `thread::sleep`.
#[derive(Debug, Clone, Copy, Default)]
pub struct SystemClock;

impl Clock for SystemClock {
    fn now_ns(&self) -> u64 {
        rt_common::time::monotonic_ns()
    }
    fn sleep_ns(&self, ns: u64) {
        std::thread::sleep(std::time::Duration::from_nanos(ns));
    }
}

/// How a child process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExitHow {
    /// Exit status 0: the service's own choice (it saw the sim's END, or STOP).
    Clean,
    /// A non-zero exit status.
    Error(i32),
    /// Killed by this signal.
    Signal(i32),
}

impl ExitHow {
    /// Whether the exit was clean (status 0).
    pub fn is_clean(self) -> bool {
        self == ExitHow::Clean
    }
    /// As logs and `ctl status` have always said it.
    pub fn describe(self) -> &'static str {
        match self {
            ExitHow::Clean => "exited",
            ExitHow::Signal(9) => "killed (SIGKILL)",
            ExitHow::Signal(_) => "killed by a signal",
            ExitHow::Error(_) => "exited with an error",
        }
    }
}

/// One running child process.
pub trait ChildProc {
    /// Its OS process id.
    fn pid(&self) -> u32;
    /// Reaps it if it has ended (no zombie may hold iceoryx2 locks); `None` while it runs.
    fn try_exit(&mut self) -> Option<ExitHow>;
    /// Asks it to stop (SIGTERM).
    fn terminate(&mut self);
    /// Kills it (SIGKILL) and reaps it.
    fn kill(&mut self);
}

/// What to start: one instance of one service.
#[derive(Debug, Clone, Copy)]
pub struct SpawnRequest<'a> {
    /// Service name (`sim`, `bridge`, `pd`, `tracker`, `tracker-NAME`, `recorder`, `hit`).
    pub service: &'a str,
    /// The instance's epoch (1 for the first instance, +1 for each restart or swap).
    pub epoch: u32,
    /// The resolved pipeline file the instance reads.
    pub pipeline_file: &'a Path,
    /// Executable override (`supervisor.binaries.<service>`); `None`: `rt-<service>` beside the supervisor.
    pub binary: Option<&'a Path>,
    /// A restarted PD: the safety state machine's state its predecessor last reported, to resume in
    /// (environment `G1RT_FSM_RESUME`; a robot hanging in `passive` stays passive, a walking one stays in
    /// `policy` instead of falling back to the start state).
    pub fsm_resume: Option<&'static str>,
    /// A tracker's policy slot (`tracker-NAME` of `[[policies]]`; environment `G1RT_POLICY_SLOT`).
    pub policy_slot: Option<usize>,
    /// A restarted PD: the policy its predecessor last reported active (environment `G1RT_FSM_RESUME_POLICY`).
    pub resume_policy: Option<usize>,
    /// An instance started after GO in a realtime run on the shared schedule: the run epoch, monotonic ns
    /// (environment `G1RT_RUN_EPOCH_NS`, `rt_common::schedule::EPOCH_ENV`), so that it joins the same grid.
    pub run_epoch_ns: Option<u64>,
}

/// Starts service instances and cleans what dead ones left.
pub trait Children {
    /// The handle of a started instance.
    type Child: ChildProc;
    /// Starts one instance; the error says what is missing (binary, log file).
    fn spawn(&mut self, req: &SpawnRequest) -> anyhow::Result<Self::Child>;
    /// Removes the iceoryx2 resources of the run's dead nodes; returns (dead nodes found, cleaned).
    fn cleanup_dead_nodes(&mut self) -> (usize, usize);
}

/// Everything the supervisor says: control messages to the services, replies to `scripts/ctl`, log lines
/// and events.
pub trait Outbox {
    /// A [`shared_types::Control`] message for service `target` (`None`: every service).
    fn control(&mut self, kind: ControlKind, target: Option<ServiceKind>, epoch: u32, args: [f64; 4]);
    /// The reply to ctl request `request_id`: one JSON object.
    fn reply(&mut self, request_id: u64, ok: bool, v: &Value);
    /// A human line.
    fn info(&mut self, msg: &str);
    /// A machine event (a JSON object with an `"event"` field).
    fn event(&mut self, v: Value);
    /// The skill layer restarted or was swapped in: the top layer (if any) sends it the active skill again.
    fn resend_skill(&mut self);
}
