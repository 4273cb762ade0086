//! Hypervisor steal time over an interval (the `steal` column of `/proc/stat`): a bench row measured
//! while the VM lost CPU to other guests says so beside its figures.

/// `[steal, all]` ticks of the `cpu` line of `/proc/stat` text (user nice system idle iowait irq
/// softirq steal; guest time is already inside user).
pub fn ticks(stat: &str) -> Option<[u64; 2]> {
    let line = stat.lines().find(|l| l.starts_with("cpu "))?;
    let v: Vec<u64> = line.split_whitespace().skip(1).take(8).map(|x| x.parse().ok()).collect::<Option<_>>()?;
    (v.len() == 8).then(|| [v[7], v.iter().sum()])
}

fn read() -> Option<[u64; 2]> {
    ticks(&std::fs::read_to_string("/proc/stat").ok()?)
}

/// An interval started by [`Interval::start`].
#[derive(Debug, Clone, Copy)]
pub struct Interval {
    ticks0: Option<[u64; 2]>,
}

impl Interval {
    /// Starts an interval now.
    pub fn start() -> Self {
        Self { ticks0: read() }
    }

    /// Stolen share of the machine's CPU time from the start to now, % (None: /proc/stat unreadable).
    pub fn pct(&self) -> Option<f64> {
        pct_between(self.ticks0?, read()?)
    }
}

/// Stolen share of all ticks between two `[steal, all]` readings, % (None: no tick passed).
pub fn pct_between(before: [u64; 2], after: [u64; 2]) -> Option<f64> {
    let (steal, all) = (after[0].checked_sub(before[0])?, after[1].checked_sub(before[1])?);
    (all > 0).then(|| 100.0 * steal as f64 / all as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_cpu_line_and_the_share() {
        let stat = "cpu  380124 8038 22021 181111 1765 0 198 2286 7 0\ncpu0 1 2 3 4 5 6 7 8 0 0\n";
        assert_eq!(ticks(stat), Some([2286, 380124 + 8038 + 22021 + 181111 + 1765 + 198 + 2286]));
        assert_eq!(ticks("cpu  1 2 3\n"), None);
        assert_eq!(pct_between([100, 10_000], [600, 12_000]), Some(25.0));
        assert_eq!(pct_between([5, 5], [5, 5]), None);
    }
}
