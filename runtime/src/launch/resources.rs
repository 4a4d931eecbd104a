//! Resource checks of a long run: the resident memory and open file descriptors of every
//! task process, read from /proc at a fixed interval while every task runs.

use serde::{Deserialize, Serialize};

/// Resident memory (KiB) and open file descriptors of one process, from /proc; `None`
/// when the process is gone (or /proc cannot be read).
pub fn resources(pid: u32) -> Option<(u64, u64)> {
    Some((crate::procfs::rss_kib(pid)?, crate::procfs::open_fds(pid)?))
}

/// One resource check of every task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResourceCheck {
    /// When (s since the epoch).
    pub t_s: f64,
    /// (task, (resident KiB, open descriptors)), in graph order; `None` when the process
    /// was gone.
    pub tasks: Vec<(String, Option<(u64, u64)>)>,
}

impl ResourceCheck {
    /// Checks every process of `pids` (task, pid) now, at `t_s` s since the epoch.
    pub fn now(t_s: f64, pids: &[(String, u32)]) -> ResourceCheck {
        ResourceCheck {
            t_s,
            tasks: pids
                .iter()
                .map(|(n, p)| (n.clone(), resources(*p)))
                .collect(),
        }
    }
}

/// When resource checks fall: every `every` s (at least 1 s) from the first, while every
/// task runs, the last one a second before the end of a run of `duration_s`.
#[derive(Debug, Clone)]
pub(super) struct Schedule {
    every: f64,
    last: f64,
    next: Option<f64>,
}

impl Schedule {
    /// Checks every `every` s of a run of `duration_s` (`None`: no checks).
    pub fn new(every: Option<f64>, duration_s: f64) -> Schedule {
        let every_s = every.unwrap_or(0.0).max(1.0);
        Schedule {
            every: every_s,
            last: duration_s - 1.0,
            next: every.map(|_| every_s.min(duration_s - 1.0).max(0.5)),
        }
    }

    /// Whether a check is due at `run_s` (and if so, plans the next one).
    pub fn due(&mut self, run_s: f64) -> bool {
        let Some(at) = self.next else { return false };
        if run_s < at {
            return false;
        }
        let next = at + self.every;
        self.next = if at >= self.last {
            None
        } else if next > self.last {
            Some(self.last)
        } else {
            Some(next)
        };
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks_fall_every_interval_and_the_last_a_second_before_the_end() {
        let mut s = Schedule::new(Some(2.0), 6.0);
        let due: Vec<f64> = (0..80)
            .map(|i| i as f64 * 0.1)
            .filter(|&t| s.due(t))
            .collect();
        let r = |x: f64| (x * 10.0).round() / 10.0;
        assert_eq!(
            due.iter().map(|&t| r(t)).collect::<Vec<_>>(),
            [2.0, 4.0, 5.0]
        );
        assert!(!Schedule::new(None, 6.0).due(3.0));
    }

    #[test]
    fn this_process_has_resident_memory_and_descriptors() {
        let (rss, fds) = resources(std::process::id()).unwrap();
        assert!(rss > 0 && fds > 0);
    }
}
