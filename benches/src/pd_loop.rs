//! Control-loop jitter: the PD service's own realtime loop (rt_common::time::Periodic +
//! PdController::compute each tick, set up as services/low/pd/src/run.rs `realtime()` does: SCHED_FIFO
//! where asked, pinned, 1 ns timer slack, mlockall) at 200 Hz, versus a relative `sleep(period)`
//! after the work. One row per child process, so SCHED_FIFO never leaks into the next row.

use anyhow::{anyhow, Result};
use rt_common::time::{monotonic_ns, Periodic, SchedOutcome};
use rt_pd::controller::{Limits, PdController, Timing};
use serde::{Deserialize, Serialize};
use shared_types::{JointTargets, MotorCommand, Payload as _, RobotState, MAX_JOINTS};

use crate::hist;

/// Nominal PD rate of the G1 pipelines.
pub const RATE_HZ: f64 = 200.0;
/// SCHED_FIFO priority (the PD service's default).
pub const PRIORITY: i32 = 80;

/// One row of `pd_loop` (plus details the md and plots use).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Row {
    /// "absolute" | "relative".
    pub timing: String,
    /// "fifo" | "other".
    pub sched: String,
    /// "none" | "cpu".
    pub load: String,
    /// SCHED_FIFO not permitted.
    pub skipped: bool,
    /// Ticks measured (period errors recorded).
    pub samples: u64,
    /// Period error |actual − nominal|, median.
    pub p50_ns: u64,
    /// 99th percentile.
    pub p99_ns: u64,
    /// Largest.
    pub max_ns: u64,
    /// Ticks started more than one period late.
    pub missed: u64,
    /// Last tick start minus its nominal time t0 + n·period (relative sleep drifts).
    pub drift_ns: i64,
    /// `[[quantile, ns], …]` of the period error.
    pub quantiles: Vec<[f64; 2]>,
    /// Why skipped, or scheduling details.
    pub note: String,
}

/// Row parameters.
#[derive(Debug, Clone)]
pub struct RowArgs {
    /// Absolute deadlines (`Periodic`) instead of a relative sleep.
    pub absolute: bool,
    /// SCHED_FIFO.
    pub fifo: bool,
    /// A CPU load generator runs (only named in the row; the orchestrator starts it).
    pub load: bool,
    /// Measured seconds.
    pub seconds: f64,
    /// Unrecorded warm-up seconds first.
    pub warmup_s: f64,
    /// CPU to pin the loop to.
    pub cpu: Option<usize>,
    /// Hold `/dev/cpu_dma_latency` at 0 during the row (PM QoS, as cyclictest does by default and as
    /// the PD service does with `pd.cpu_dma_latency_zero`, its default).
    pub dma_latency_zero: bool,
}

fn fixed_inputs() -> (Limits, Timing, RobotState, JointTargets) {
    let n = 29;
    let mut lim = Limits { n, q_min_rad: [0.0; MAX_JOINTS], q_max_rad: [0.0; MAX_JOINTS], tau_max_nm: [0.0; MAX_JOINTS] };
    for j in 0..n {
        lim.q_min_rad[j] = -2.5;
        lim.q_max_rad[j] = 2.5;
        lim.tau_max_nm[j] = 88.0;
    }
    let tm = Timing { hold_ns: 100_000_000, damp_ns: 500_000_000, damp_kd: 2.0, ramp_ns: 200_000_000, start_ramp_ns: 0 };
    let mut s = RobotState::zeroed();
    s.n_joints = n as u32;
    let mut t = JointTargets::zeroed();
    t.n_joints = n as u32;
    for j in 0..n {
        s.q_rad[j] = 0.02 * j as f64 - 0.2;
        s.dq_rad_s[j] = 0.1;
        t.q_rad[j] = 0.01 * j as f64;
        t.kp_nm_rad[j] = 100.0;
        t.kd_nm_s_rad[j] = 2.0;
        t.mask[j] = 1;
    }
    (lim, tm, s, t)
}

/// Runs one row in this process (call from a child process).
pub fn run_row(a: &RowArgs) -> Result<Row> {
    let mut row = Row {
        timing: if a.absolute { "absolute" } else { "relative" }.into(),
        sched: if a.fifo { "fifo" } else { "other" }.into(),
        load: if a.load { "cpu" } else { "none" }.into(),
        skipped: false,
        samples: 0,
        p50_ns: 0,
        p99_ns: 0,
        max_ns: 0,
        missed: 0,
        drift_ns: 0,
        quantiles: Vec::new(),
        note: String::new(),
    };
    // As the PD service's realtime(): scheduling, affinity, timer slack, locked memory.
    if a.fifo {
        match rt_common::time::try_sched_fifo(PRIORITY) {
            SchedOutcome::Fifo(p) => row.note = format!("SCHED_FIFO {p}"),
            SchedOutcome::Other(e) => {
                row.skipped = true;
                row.note = format!("SCHED_FIFO not permitted: {e}");
                return Ok(row);
            }
        }
    } else {
        row.note = "SCHED_OTHER".into();
    }
    if let Some(cpu) = a.cpu {
        if rt_common::time::pin_to_cpu(cpu) {
            row.note.push_str(&format!(", pinned to CPU {cpu}"));
        }
    }
    rt_common::time::set_timer_slack_ns(1);
    if rt_common::time::lock_memory() {
        row.note.push_str(", mlockall");
    }
    // Kept open for the whole row: the kernel drops the request when the file is closed.
    let _qos = if a.dma_latency_zero {
        match rt_common::time::hold_cpu_dma_latency_zero() {
            Ok(f) => {
                row.note.push_str(", /dev/cpu_dma_latency = 0");
                Some(f)
            }
            Err(e) => {
                row.note.push_str(&format!(", /dev/cpu_dma_latency not set ({e})"));
                None
            }
        }
    } else {
        None
    };

    let (lim, tm, state, targets) = fixed_inputs();
    let mut pd = PdController::new(lim, tm);
    let mut out = MotorCommand::zeroed();
    let mut h = hist::new_hist();
    let period = (1e9 / RATE_HZ) as u64;
    let warm_ticks = (a.warmup_s * RATE_HZ).round() as u64;
    let ticks = warm_ticks + (a.seconds * RATE_HZ).round() as u64;
    let t0 = monotonic_ns() + period;
    let mut last = 0u64;
    let mut missed_rel = 0u64;
    let work = |now: u64, i: u64, pd: &mut PdController, out: &mut MotorCommand| {
        // Fresh targets at the policy rate (every 4th PD tick), as the tracker sends them.
        if i % 4 == 0 {
            let _ = pd.offer(&targets, now);
        }
        pd.compute(core::hint::black_box(&state), now, out);
        core::hint::black_box(&*out);
    };
    if a.absolute {
        let mut clock = Periodic::new(period, t0);
        for i in 0..ticks {
            let (now, err) = clock.wait();
            if i == warm_ticks {
                clock.misses = 0;
            }
            if let (Some(e), true) = (err, i > warm_ticks) {
                // record_correct: a stall of k periods also counts the k ticks it swallowed.
                let _ = h.record_correct(e.max(1), period);
                row.samples += 1;
            }
            work(now, i, &mut pd, &mut out);
            last = now;
        }
        row.missed = clock.misses;
        row.drift_ns = last as i64 - (t0 + (ticks - 1) * period) as i64;
    } else {
        rt_common::time::sleep_until_ns(t0);
        let first = monotonic_ns();
        for i in 0..ticks {
            let now = monotonic_ns();
            if i > 0 {
                let actual = now - last;
                if actual > 2 * period && i > warm_ticks {
                    missed_rel += 1;
                }
                if i > warm_ticks {
                    let _ = h.record_correct(actual.abs_diff(period).max(1), period);
                    row.samples += 1;
                }
            }
            last = now;
            work(now, i, &mut pd, &mut out);
            rt_common::time::sleep_relative_ns(period);
        }
        row.missed = missed_rel;
        row.drift_ns = last as i64 - (first + (ticks - 1) * period) as i64;
    }
    rt_common::time::sched_other();
    if pd.nonfinite_out != 0 {
        return Err(anyhow!("PD produced non-finite torques"));
    }
    row.p50_ns = h.value_at_quantile(0.5);
    row.p99_ns = h.value_at_quantile(0.99);
    row.max_ns = h.max();
    row.quantiles = hist::quantiles(&h);
    Ok(row)
}

/// Busy-loops (the CPU load generator) until killed.
pub fn load_forever(cpu: Option<usize>) -> ! {
    if let Some(c) = cpu {
        rt_common::time::pin_to_cpu(c);
    }
    let mut x = 0u64;
    loop {
        x = core::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
    }
}
