//! One service slot of a run: its state machine and its restart backoff.
//!
//! ```text
//!            spawn                 WARMING             READY/RUNNING          follow-up sent
//!   ──────▶ Starting ─────────────▶ Warming ──────────▶ Ready ─────────────▶ Running
//!              │  └─────────────── READY/RUNNING ───────▲ (GO / command / skill)  │
//!              │                                                                  │ exit 0
//!              │ crash (< max_restarts)                                           ├──────▶ Exited
//!              ▼                                                                  │ crash
//!          Restarting { at_ns } ◀──────────────────────────────────────────────────┤
//!              │ at_ns reached: clean dead nodes, spawn under the next epoch      │ crash (≥ max_restarts)
//!              └──────▶ Starting                                                  └──────▶ Failed
//! ```

use rt_pipeline::SupervisorConfig;
use shared_types::ServiceState;
use std::path::PathBuf;

/// A crash more than this long after the instance started resets the crash streak (first restart
/// delay again), ns.
pub const STABLE_RUN_NS: u64 = 10_000_000_000;

/// Where one service slot is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SlotState {
    /// Spawned; nothing heard from it yet.
    Starting,
    /// It said WARMING (loading, compiling), or it is a swap's new instance not yet READY.
    Warming,
    /// It said READY; its follow-up (GO for a restarted sim, the current command for a tracker, the
    /// active skill for the skill layer) is not sent yet.
    Ready,
    /// Running: READY and followed up.
    Running,
    /// Crashed; the next instance starts at this monotonic time, ns.
    Restarting {
        /// When to spawn the next instance, monotonic ns.
        at_ns: u64,
    },
    /// Exited with status 0 on its own (it saw the sim's END, or STOP): not restarted.
    Exited,
    /// Crashed more than `supervisor.max_restarts` times: given up.
    Failed,
}

impl SlotState {
    /// The name `scripts/ctl status` shows (a READY instance waiting for its follow-up still reads
    /// "warming", as it always has).
    pub fn name(self) -> &'static str {
        match self {
            SlotState::Starting => "starting",
            SlotState::Warming | SlotState::Ready => "warming",
            SlotState::Running => "running",
            SlotState::Restarting { .. } => "restarting",
            SlotState::Exited => "exited",
            SlotState::Failed => "failed",
        }
    }
    /// It has said READY (and may take part in the loop or be swapped).
    pub fn is_ready(self) -> bool {
        matches!(self, SlotState::Ready | SlotState::Running)
    }
    /// The state after the instance reported `reported`; only a starting instance changes.
    pub fn on_report(self, reported: ServiceState) -> SlotState {
        match (self, reported) {
            (SlotState::Starting | SlotState::Warming, ServiceState::Ready | ServiceState::Running) => SlotState::Ready,
            (SlotState::Starting, ServiceState::Warming) => SlotState::Warming,
            (s, _) => s,
        }
    }
}

/// Restart delay after a crash, ms: the first crash of a streak waits `first_restart_delay_ms` (0:
/// a control process is down, restart at once); each further crash within [`STABLE_RUN_NS`] of its
/// instance's start doubles from `restart_backoff_ms` up to `restart_backoff_max_ms`.
pub fn restart_delay_ms(cfg: &SupervisorConfig, crash_streak: u32) -> u64 {
    if crash_streak == 0 {
        cfg.first_restart_delay_ms
    } else {
        (cfg.restart_backoff_ms << (crash_streak - 1).min(10)).min(cfg.restart_backoff_max_ms)
    }
}

/// One service of the run and its current instance.
#[derive(Debug)]
pub struct Slot<C> {
    /// Service name.
    pub name: String,
    /// The current instance's process (none while restarting, after it exited or was given up).
    pub child: Option<C>,
    /// The current (or last) instance's pid.
    pub pid: u32,
    /// The current (or last) instance's epoch.
    pub epoch: u32,
    /// Epochs handed out so far (a refused swap consumes one too).
    pub epochs_used: u32,
    /// Where the slot is.
    pub state: SlotState,
    /// Restarts after crashes so far.
    pub restarts: u32,
    /// The resolved pipeline this service's instances read (a swap changes it).
    pub pipeline_file: PathBuf,
    /// Executable override (`supervisor.binaries.<name>`).
    pub binary: Option<PathBuf>,
    /// When the current instance was started, monotonic ns.
    pub started_ns: u64,
    /// Crashes in a row without [`STABLE_RUN_NS`] of running between them (sets the backoff).
    pub crash_streak: u32,
    /// When the crash that the current instance replaces was noticed (for `restart_ms`), until it is READY.
    pub crash_noticed_ns: Option<u64>,
}

impl<C> Slot<C> {
    /// A slot nothing has been started in yet.
    pub fn new(name: &str, pipeline_file: PathBuf, binary: Option<PathBuf>) -> Slot<C> {
        Slot {
            name: name.to_string(),
            child: None,
            pid: 0,
            epoch: 0,
            epochs_used: 0,
            state: SlotState::Starting,
            restarts: 0,
            pipeline_file,
            binary,
            started_ns: 0,
            crash_streak: 0,
            crash_noticed_ns: None,
        }
    }

    /// A refused or failed swap: the instance it would have replaced is the slot's again, running, with
    /// its config.
    pub fn restore(&mut self, old: crate::swap::OldInstance<C>) {
        self.child = Some(old.child);
        self.pid = old.pid;
        self.epoch = old.epoch;
        self.pipeline_file = old.pipeline_file;
        self.binary = old.binary;
        self.started_ns = old.started_ns;
        self.state = SlotState::Running;
    }

    /// After a crash at `now_ns`: the restart delay, ms (resets the streak after a stable run, then
    /// counts this crash into it).
    pub fn next_restart_delay_ms(&mut self, cfg: &SupervisorConfig, now_ns: u64) -> u64 {
        if now_ns.saturating_sub(self.started_ns) > STABLE_RUN_NS {
            self.crash_streak = 0;
        }
        let d = restart_delay_ms(cfg, self.crash_streak);
        self.crash_streak += 1;
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_from_restart_backoff_ms_to_its_max_after_an_immediate_first_restart() {
        let cfg = SupervisorConfig::default();
        let delays: Vec<u64> = (0..9).map(|streak| restart_delay_ms(&cfg, streak)).collect();
        assert_eq!(delays, vec![0, 50, 100, 200, 400, 800, 1600, 2000, 2000]);
        let cfg =
            SupervisorConfig { first_restart_delay_ms: 30, restart_backoff_ms: 7, restart_backoff_max_ms: 1_000_000, ..Default::default() };
        assert_eq!(restart_delay_ms(&cfg, 0), 30);
        // The shift stops at 2^10.
        assert_eq!(restart_delay_ms(&cfg, 30), 7 << 10);
    }

    #[test]
    fn a_stable_run_resets_the_crash_streak() {
        let cfg = SupervisorConfig::default();
        let mut s: Slot<()> = Slot::new("tracker", PathBuf::from("p.toml"), None);
        s.started_ns = 1_000;
        assert_eq!(s.next_restart_delay_ms(&cfg, 2_000), 0);
        assert_eq!(s.next_restart_delay_ms(&cfg, 3_000), 50);
        assert_eq!(s.next_restart_delay_ms(&cfg, 4_000), 100);
        assert_eq!(s.crash_streak, 3);
        // 10 s of running exactly is not yet stable; a nanosecond more is.
        assert_eq!(s.next_restart_delay_ms(&cfg, 1_000 + STABLE_RUN_NS), 200);
        assert_eq!(s.next_restart_delay_ms(&cfg, 1_001 + STABLE_RUN_NS), 0);
        assert_eq!(s.crash_streak, 1);
    }

    #[test]
    fn reports_move_only_a_starting_instance() {
        assert_eq!(SlotState::Starting.on_report(ServiceState::Warming), SlotState::Warming);
        assert_eq!(SlotState::Starting.on_report(ServiceState::Ready), SlotState::Ready);
        assert_eq!(SlotState::Warming.on_report(ServiceState::Running), SlotState::Ready);
        assert_eq!(SlotState::Running.on_report(ServiceState::Warming), SlotState::Running);
        assert_eq!(SlotState::Restarting { at_ns: 5 }.on_report(ServiceState::Ready), SlotState::Restarting { at_ns: 5 });
        assert_eq!(SlotState::Exited.on_report(ServiceState::Ready), SlotState::Exited);
        let names: Vec<&str> = [
            SlotState::Starting,
            SlotState::Warming,
            SlotState::Ready,
            SlotState::Running,
            SlotState::Restarting { at_ns: 0 },
            SlotState::Exited,
            SlotState::Failed,
        ]
        .iter()
        .map(|s| s.name())
        .collect();
        assert_eq!(names, ["starting", "warming", "warming", "running", "restarting", "exited", "failed"]);
    }
}
