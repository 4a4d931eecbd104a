//! Where a lockstep run puts what is not its chain. A lockstep step is a chain of
//! wake-ups, one task after the other, so every task of the chain is pinned to one cpu
//! (`RunOptions::lockstep_cpu`): a same-core wake-up costs about 5-9 us here against about
//! 45 us across cores. Everything else of the run is kept off that cpu, so that the chain
//! has it to itself: the drain tasks (the recorder, which pulls its rings every few
//! milliseconds, at the lowest SCHED_FIFO priority there,
//! [`crate::app::LOCKSTEP_DRAIN_PRIORITY`], so that nothing else on that cpu starves what
//! the chain waits for), the launcher's supervise loop and whatever the application
//! computes beside the run (the in-process oracle, a search), all on the other cpus
//! ([`side_cpus`]).
//!
//! On one cpu a SCHED_OTHER thread that becomes runnable beside a SCHED_FIFO chain that
//! never sleeps as a whole is starved until the kernel's guard for it (real-time
//! throttling, or the fair server of recent kernels) stops the chain for it: up to 50 ms
//! of every second. Kept on another cpu, it never stops the chain.

/// The cpus for everything of a lockstep run but its chain: the calling thread's allowed
/// cpus without `chain`, in order; empty when the chain is not pinned (`None`) or no other
/// cpu is allowed (then nothing is moved).
pub fn side_cpus(chain: Option<usize>) -> Vec<usize> {
    let Some(c) = chain else {
        return Vec::new();
    };
    crate::rt::allowed_cpus()
        .into_iter()
        .filter(|&x| x != c)
        .collect()
}

/// The cpu of a lockstep run's drain tasks: the first of [`side_cpus`] (`None`: not
/// pinned, as without this placement).
pub fn drain_cpu(chain: Option<usize>) -> Option<usize> {
    side_cpus(chain).first().copied()
}

/// Keeps the calling thread (and the threads it starts later, which inherit its mask)
/// off the chain's cpu: its affinity becomes [`side_cpus`]. Returns the cpus it may now
/// run on, or `None` when nothing was changed (no other cpu, or the call was refused).
pub fn keep_off_chain(chain: Option<usize>) -> Option<Vec<usize>> {
    let side = side_cpus(chain);
    if side.is_empty() {
        return None;
    }
    set_thread_affinity(&side).ok()?;
    Some(side)
}

/// Keeps every thread of this process off the chain's cpu while it lives: the launcher,
/// once its children are started (they inherit its mask at their start, so the chain's
/// tasks and drain tasks are placed as asked), with whatever threads the application runs
/// beside the run; threads started later inherit the mask of the thread that starts them.
/// Dropped, it gives every thread of the process the mask it had before. `None` when
/// nothing was changed (the chain is not pinned, or no other cpu is allowed).
pub fn keep_process_off_chain(chain: Option<usize>) -> Option<OffChain> {
    let before = crate::rt::allowed_cpus();
    let side = side_cpus(chain);
    if side.is_empty() {
        return None;
    }
    let moved = set_process_affinity(&side);
    (moved > 0).then_some(OffChain { before, side })
}

/// The launcher's threads kept off the chain's cpu ([`keep_process_off_chain`]).
#[derive(Debug)]
pub struct OffChain {
    before: Vec<usize>,
    side: Vec<usize>,
}

impl OffChain {
    /// The cpus the process's threads are kept on.
    pub fn side(&self) -> &[usize] {
        &self.side
    }
}

impl Drop for OffChain {
    fn drop(&mut self) {
        set_process_affinity(&self.before);
    }
}

/// Sets the affinity of every thread of this process to `cpus`; returns how many threads
/// took it.
fn set_process_affinity(cpus: &[usize]) -> usize {
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else {
        return usize::from(set_thread_affinity(cpus).is_ok());
    };
    dir.filter_map(|e| e.ok()?.file_name().to_str()?.parse::<libc::pid_t>().ok())
        .filter(|&tid| crate::rt::set_affinity(tid, cpus).is_ok())
        .count()
}

/// Sets the calling thread's affinity to `cpus` (non-empty, each below CPU_SETSIZE).
pub fn set_thread_affinity(cpus: &[usize]) -> Result<(), String> {
    crate::rt::set_affinity(0, cpus)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_side_is_every_allowed_cpu_but_the_chains() {
        let allowed = crate::rt::allowed_cpus();
        assert!(side_cpus(None).is_empty());
        let c = allowed[0];
        let side = side_cpus(Some(c));
        assert!(!side.contains(&c));
        assert_eq!(side.len(), allowed.len() - 1);
        assert_eq!(drain_cpu(Some(c)), side.first().copied());
        assert_eq!(drain_cpu(None), None);
    }

    #[test]
    fn a_thread_kept_off_the_chain_runs_on_the_side() {
        let allowed = crate::rt::allowed_cpus();
        let c = allowed[0];
        let got = std::thread::spawn(move || (keep_off_chain(Some(c)), crate::rt::allowed_cpus()))
            .join()
            .unwrap();
        match got {
            (Some(side), now) => {
                assert_eq!(side, now);
                assert!(!now.contains(&c));
            }
            // One allowed cpu: nothing moved.
            (None, now) => {
                assert_eq!(allowed.len(), 1);
                assert_eq!(now, allowed);
            }
        }
    }
}
