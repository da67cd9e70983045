//! The CPU time of the machine the load runs on, from Linux's `/proc/stat`
//! (`None` elsewhere): how busy its cores were in an interval, and how much
//! of the time the hypervisor gave to other guests (*steal*). On a VM a
//! stall of the whole guest shows as steal, not as the service's work.

/// Cumulative CPU time of all cores, in the kernel's ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CpuTimes {
    /// user + nice + system + irq + softirq.
    pub busy: u64,
    /// idle + iowait.
    pub idle: u64,
    /// Time a runnable virtual CPU waited for the hypervisor.
    pub steal: u64,
}

/// The interval between two [`CpuTimes`], as shares of all the cores' time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CpuShare {
    /// Busy, % of all cores' time (100 = every core busy).
    pub busy_pct: f64,
    /// Stolen by the hypervisor, %.
    pub steal_pct: f64,
}

impl CpuTimes {
    /// The machine's times now (`None` without a readable `/proc/stat`).
    pub fn now() -> Option<Self> {
        Self::parse(&std::fs::read_to_string("/proc/stat").ok()?)
    }

    /// Parses the first (`cpu `, all cores) line of `/proc/stat`.
    pub fn parse(stat: &str) -> Option<Self> {
        let line = stat.lines().find(|l| l.starts_with("cpu "))?;
        let v: Vec<u64> = line
            .split_whitespace()
            .skip(1)
            .map(str::parse)
            .collect::<Result<_, _>>()
            .ok()?;
        // user nice system idle iowait irq softirq steal (guest time is
        // already counted in user and nice)
        let [user, nice, system, idle, iowait, irq, softirq, steal] = *v.get(..8)? else {
            return None;
        };
        Some(Self {
            busy: user + nice + system + irq + softirq,
            idle: idle + iowait,
            steal,
        })
    }

    /// The shares of the time from `earlier` to `self` (`None` when no tick
    /// passed or the counters went back).
    pub fn since(&self, earlier: &Self) -> Option<CpuShare> {
        let busy = self.busy.checked_sub(earlier.busy)?;
        let idle = self.idle.checked_sub(earlier.idle)?;
        let steal = self.steal.checked_sub(earlier.steal)?;
        let all = (busy + idle + steal) as f64;
        (all > 0.0).then(|| CpuShare {
            busy_pct: 100.0 * busy as f64 / all,
            steal_pct: 100.0 * steal as f64 / all,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shares_of_an_interval() {
        let a = CpuTimes::parse("cpu  100 0 50 800 50 0 0 0 0 0\ncpu0 1 2 3 4 5 6 7 8 9 10\n")
            .expect("parses");
        assert_eq!((a.busy, a.idle, a.steal), (150, 850, 0));
        let b = CpuTimes::parse("cpu  160 0 70 820 50 5 5 20 0 0\n").expect("parses");
        let s = b.since(&a).expect("ticks passed");
        // 90 busy, 20 idle, 20 stolen of 130
        assert!((s.busy_pct - 100.0 * 90.0 / 130.0).abs() < 1e-9, "{s:?}");
        assert!((s.steal_pct - 100.0 * 20.0 / 130.0).abs() < 1e-9, "{s:?}");
        assert_eq!(a.since(&b), None, "counters going back");
        assert_eq!(a.since(&a), None, "no tick");
        assert_eq!(CpuTimes::parse("cpu 1 2 3\n"), None, "short line");
        assert_eq!(CpuTimes::parse("intr 5\n"), None, "no cpu line");
    }

    #[test]
    fn reads_this_machine() {
        if std::path::Path::new("/proc/stat").exists() {
            let t = CpuTimes::now().expect("/proc/stat parses");
            assert!(t.busy + t.idle > 0);
        }
    }
}
