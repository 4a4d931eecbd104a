//! The real-time loop's own CPU accounting: the scheduler's counters of the loop's thread
//! ([`crate::procfs::ThreadSched`]) read around one cycle in
//! [`super::ProcessEnv::cpu_sample_every`], and over the whole loop.
//!
//! A read is one system call (about 2 us on these virtual machines), so a sampled cycle
//! reads just before its wait and just after its end stamp: neither read falls inside the
//! cycle's timed part (wake-up to end), which stays the wall-clock measure it was. From the
//! two reads, the cycle's CPU time (the kernel's sleep and wake-up paths included, the
//! measure comparable to cyclictest's CPU per wake-up), its wait for a cpu (`run_delay`),
//! and whether it ran in one piece (put on a cpu once). For a cycle that did, the wall
//! time of its step is its CPU time, and the cycle's CPU time minus the step is the
//! runtime's own cost in CPU (`cpu_overhead`). A virtual machine's steal time counts into
//! every one of these, as into any CPU clock of a guest.

use crate::procfs::{SchedCounters, ThreadSched};

use super::collected::Collected;

/// Sampled reads of the loop thread's counters.
pub(super) struct CpuSampler {
    sched: Option<ThreadSched>,
    every: u64,
    cycles: u64,
    armed: Option<SchedCounters>,
    start: Option<SchedCounters>,
    start_faults: Option<u64>,
}

impl CpuSampler {
    /// Opens the calling thread's counters (no sampling if `every` is 0, nothing at all
    /// where the kernel has no schedstats) and reads the loop's start.
    pub(super) fn start(every: u64) -> CpuSampler {
        let sched = ThreadSched::open();
        let start = sched.as_ref().and_then(ThreadSched::read);
        let start_faults = crate::procfs::thread_page_faults();
        CpuSampler {
            sched,
            every,
            cycles: 0,
            armed: None,
            start,
            start_faults,
        }
    }

    /// Just before the wait for the next release: on a sampled cycle, the first read.
    #[inline]
    pub(super) fn before_wait(&mut self) {
        if self.every == 0 {
            return;
        }
        if let Some(s) = &self.sched {
            if self.cycles.is_multiple_of(self.every) {
                self.armed = s.read();
            }
            self.cycles += 1;
        }
    }

    /// Just after the cycle's end stamp: on a sampled cycle, the second read and the
    /// figures; `step_ns` is the wall time of the task's step (0 if it did not step).
    #[inline]
    pub(super) fn after_cycle(&mut self, step_ns: u64, out: &mut Collected) {
        let Some(a) = self.armed.take() else { return };
        let Some(b) = self.sched.as_ref().and_then(ThreadSched::read) else {
            return;
        };
        let d = b.since(&a);
        out.cpu_samples += 1;
        out.cpu_cycle.record(d.exec_ns);
        out.run_delay.record(d.run_delay_ns);
        if d.pcount <= 1 {
            out.cpu_overhead.record(d.exec_ns.saturating_sub(step_ns));
        } else {
            out.cpu_preempted += 1;
        }
    }

    /// After the loop: its whole CPU time and the page faults it took.
    pub(super) fn finish(&self, out: &mut Collected) {
        if let (Some(a), Some(b)) = (self.start_faults, crate::procfs::thread_page_faults()) {
            out.loop_page_faults = Some(b.saturating_sub(a));
        }
        let end = self.sched.as_ref().and_then(ThreadSched::read);
        if let (Some(a), Some(b)) = (self.start, end) {
            out.loop_cpu_ns = Some(b.since(&a).exec_ns);
        }
    }
}
