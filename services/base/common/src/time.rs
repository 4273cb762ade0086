//! Clocks, absolute-deadline sleeping, real-time scheduling and a polling backoff.

/// `CLOCK_MONOTONIC` now, ns. The same clock in every process on the machine.
#[inline]
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: ts is a valid timespec to write into.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute `CLOCK_MONOTONIC` time `deadline_ns` (`clock_nanosleep`, `TIMER_ABSTIME`).
/// Retries on EINTR. Returns at once when the deadline has passed.
#[inline]
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts =
        libc::timespec { tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t, tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long };
    loop {
        // SAFETY: ts is a valid timespec; the remaining-time pointer may be null with TIMER_ABSTIME.
        let rc = unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, core::ptr::null_mut()) };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// Relative sleep (for comparison in benches only; drifts).
pub fn sleep_relative_ns(ns: u64) {
    std::thread::sleep(std::time::Duration::from_nanos(ns));
}

/// Outcome of asking for real-time scheduling.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SchedOutcome {
    /// SCHED_FIFO at this priority.
    Fifo(i32),
    /// Not permitted or failed: normal scheduling, with the OS error.
    Other(String),
}

/// Switches the calling thread to SCHED_FIFO at `priority` (1..99), where permitted.
pub fn try_sched_fifo(priority: i32) -> SchedOutcome {
    let param = libc::sched_param { sched_priority: priority };
    // SAFETY: param is valid; 0 = the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        SchedOutcome::Fifo(priority)
    } else {
        SchedOutcome::Other(std::io::Error::last_os_error().to_string())
    }
}

/// Back to SCHED_OTHER.
pub fn sched_other() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: as above.
    unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
}

/// Pins the calling thread to one CPU. Returns false when that failed (e.g. CPU absent).
pub fn pin_to_cpu(cpu: usize) -> bool {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET writes within it.
    unsafe {
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set) == 0
    }
}

/// The CPUs this process may run on (its affinity mask), in increasing order; empty when unreadable.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is valid; sched_getaffinity fills it; CPU_ISSET reads within it.
    unsafe {
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        if libc::sched_getaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Vec::new();
        }
        (0..libc::CPU_SETSIZE as usize).filter(|&c| libc::CPU_ISSET(c, &set)).collect()
    }
}

/// Sets the timer slack of the calling thread (ns); 1 makes non-RT sleeps wake on time.
pub fn set_timer_slack_ns(ns: u64) {
    // SAFETY: PR_SET_TIMERSLACK takes an integer.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, ns as libc::c_ulong, 0, 0, 0) };
}

/// Asks the kernel's PM QoS for zero CPU wake-up latency (`/dev/cpu_dma_latency` = 0, what
/// cyclictest and real-time deployments do) for as long as the returned file stays open. On VMs
/// whose idle governor halts an idle vCPU (haltpoll), this is the difference between a 200 Hz loop
/// waking on time and waking through the hypervisor.
pub fn hold_cpu_dma_latency_zero() -> std::io::Result<std::fs::File> {
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new().write(true).open("/dev/cpu_dma_latency")?;
    f.write_all(&0i32.to_ne_bytes())?;
    Ok(f)
}

/// Locks current memory (populated now: no page faults on the real-time path) and future memory
/// on first touch, where permitted.
///
/// Future mappings are locked with `MCL_ONFAULT`, not populated eagerly: a peer that appears later
/// (a swapped-in or restarted publisher) makes iceoryx2 map its multi-MB data segment inside this
/// process's loop, and eager `MCL_FUTURE` would allocate and zero every page of it there. With
/// `MCL_ONFAULT` only the few slots actually read are faulted in, then stay locked.
pub fn lock_memory() -> bool {
    // SAFETY: mlockall takes flags only. The second call leaves the current mappings locked (no
    // MCL_CURRENT in its flags) and changes only how future mappings are locked.
    unsafe { libc::mlockall(libc::MCL_CURRENT) == 0 && libc::mlockall(libc::MCL_FUTURE | libc::MCL_ONFAULT) == 0 }
}

/// Polling backoff for lockstep hand-offs on a machine with fewer cores than processes:
/// spin briefly (lowest latency when the peer runs on another core), then `sched_yield` (lets a
/// peer on the same core run), then short sleeps (when the peer is slow, e.g. loading).
pub struct Backoff {
    n: u32,
    spin: u32,
    yield_until: u32,
}

fn env_u32(key: &str, default: u32) -> u32 {
    std::env::var(key).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

static SPIN: std::sync::OnceLock<(u32, u32)> = std::sync::OnceLock::new();

impl Default for Backoff {
    fn default() -> Self {
        Self::new()
    }
}

impl Backoff {
    /// A fresh backoff.
    pub fn new() -> Self {
        let (spin, y) = *SPIN.get_or_init(|| (env_u32("G1RT_SPIN", 0), env_u32("G1RT_YIELD", 20_000)));
        Self { n: 0, spin, yield_until: y }
    }
    /// Resets after progress.
    #[inline]
    pub fn reset(&mut self) {
        self.n = 0;
    }
    /// One wait step.
    #[inline]
    pub fn snooze(&mut self) {
        self.n = self.n.saturating_add(1);
        if self.n < self.spin {
            core::hint::spin_loop();
        } else if self.n < self.yield_until {
            // SAFETY: sched_yield has no preconditions.
            unsafe { libc::sched_yield() };
        } else {
            std::thread::sleep(std::time::Duration::from_micros(50));
        }
    }
}

/// Absolute-deadline periodic loop bookkeeping: next deadline, misses and period error.
#[derive(Debug, Clone)]
pub struct Periodic {
    /// Nominal period, ns.
    pub period_ns: u64,
    /// Next wake-up (absolute, monotonic ns).
    pub next_ns: u64,
    last_start_ns: u64,
    /// Ticks started more than one period late.
    pub misses: u64,
    /// Ticks so far.
    pub ticks: u64,
    /// How late the last tick woke after its deadline, ns.
    pub last_late_ns: u64,
}

impl Periodic {
    /// Starts a loop whose first tick is at `start_ns`.
    pub fn new(period_ns: u64, start_ns: u64) -> Self {
        Self { period_ns, next_ns: start_ns, last_start_ns: 0, misses: 0, ticks: 0, last_late_ns: 0 }
    }

    /// Sleeps until the next deadline and returns `(now_ns, period_error_ns)`: the |actual − nominal|
    /// period since the previous tick (None on the first tick). A tick that starts more than one period
    /// late counts as a miss; the schedule then skips ahead rather than bursting to catch up.
    #[inline]
    pub fn wait(&mut self) -> (u64, Option<u64>) {
        sleep_until_ns(self.next_ns);
        let now = monotonic_ns();
        self.last_late_ns = now.saturating_sub(self.next_ns);
        if now > self.next_ns + self.period_ns {
            self.misses += 1;
            let behind = (now - self.next_ns) / self.period_ns;
            self.next_ns += behind * self.period_ns;
        }
        let err = if self.ticks > 0 { Some((now - self.last_start_ns).abs_diff(self.period_ns)) } else { None };
        self.last_start_ns = now;
        self.next_ns += self.period_ns;
        self.ticks += 1;
        (now, err)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absolute_sleep_does_not_wake_early() {
        let t0 = monotonic_ns();
        sleep_until_ns(t0 + 2_000_000);
        assert!(monotonic_ns() >= t0 + 2_000_000);
    }

    #[test]
    fn periodic_counts_ticks_and_keeps_the_schedule() {
        let t0 = monotonic_ns() + 1_000_000;
        let mut p = Periodic::new(1_000_000, t0);
        for _ in 0..20 {
            p.wait();
        }
        assert_eq!(p.ticks, 20);
        // Absolute deadlines: the 21st deadline is exactly 20 periods after the first.
        assert!(p.next_ns >= t0 + 20 * 1_000_000);
    }
}
