//! Fixed-period cycle timer on absolute CLOCK_MONOTONIC deadlines.
//!
//! Release `k` of a task is at `epoch + phase + k * period`, computed afresh each cycle
//! (never accumulated), and reached with an absolute `clock_nanosleep`, so nothing drifts
//! however late a cycle runs. Timing of each cycle is recorded into a [`TaskMetrics`]:
//!
//! * jitter = wake - release, exec = end - wake, response = end - release;
//! * a deadline miss = response > relative deadline;
//! * a skipped release = one that passed entirely while the task was still late
//!   ([`MissPolicy::Skip`] only).
//!
//! `wait_next` and `complete` neither allocate, lock nor do I/O; periods below 1 ms work
//! (the sleep has ns resolution; what the kernel delivers is what jitter measures).

use serde::{Deserialize, Serialize};

use crate::clock::{now_ns, sleep_until_ns};
use crate::metrics::TaskMetrics;

/// What a task does about lateness.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MissPolicy {
    /// Count misses and run every release, late ones back to back.
    #[default]
    Continue,
    /// When at least one release passed entirely while the task was late, skip every
    /// release that is already due and resume at the next release in the future.
    Skip,
    /// Like `Continue`, but [`Completion::abort`] is set on the first deadline miss so the
    /// caller can stop the run.
    Abort,
}

/// Timing of a periodic task, all in ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CycleSpec {
    /// Period (> 0).
    pub period_ns: u64,
    /// Offset of release 0 from the epoch.
    pub phase_ns: u64,
    /// Relative deadline (response time limit); 0 means "equal to the period".
    pub deadline_ns: u64,
    /// What to do about lateness.
    pub policy: MissPolicy,
}

impl CycleSpec {
    /// A spec with deadline = period, no phase and [`MissPolicy::Continue`].
    pub fn periodic(period_ns: u64) -> CycleSpec {
        CycleSpec {
            period_ns,
            phase_ns: 0,
            deadline_ns: 0,
            policy: MissPolicy::Continue,
        }
    }

    /// The relative deadline in effect (the period when `deadline_ns` is 0).
    pub fn effective_deadline_ns(&self) -> u64 {
        if self.deadline_ns == 0 {
            self.period_ns
        } else {
            self.deadline_ns
        }
    }
}

/// One release handed out by [`CycleTimer::wait_next`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Release {
    /// Release index: this release is at `epoch + phase + k * period`.
    pub k: u64,
    /// Release time, ns.
    pub release_ns: u64,
    /// When the task actually woke (>= `release_ns`), ns.
    pub wake_ns: u64,
    /// Releases skipped just before this one (only under [`MissPolicy::Skip`]).
    pub skipped: u64,
}

/// Outcome of one cycle, from [`CycleTimer::complete`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Completion {
    /// end - wake, ns.
    pub exec_ns: u64,
    /// end - release, ns.
    pub response_ns: u64,
    /// Response exceeded the relative deadline.
    pub missed: bool,
    /// The policy is [`MissPolicy::Abort`] and this cycle missed its deadline.
    pub abort: bool,
}

/// Releases a task at `epoch + phase + k * period` and records its timing.
#[derive(Debug, Clone)]
pub struct CycleTimer {
    epoch_ns: u64,
    spec: CycleSpec,
    deadline_ns: u64,
    next_k: u64,
    metrics: TaskMetrics,
}

impl CycleTimer {
    /// A timer whose release 0 is at `epoch_ns + spec.phase_ns`.
    ///
    /// # Panics
    ///
    /// If `spec.period_ns` is 0.
    pub fn new(epoch_ns: u64, spec: CycleSpec) -> CycleTimer {
        assert!(spec.period_ns > 0, "cycle period must be positive");
        CycleTimer {
            epoch_ns,
            deadline_ns: spec.effective_deadline_ns(),
            spec,
            next_k: 0,
            metrics: TaskMetrics::new(),
        }
    }

    /// A timer that starts at the first release not before `now` (useful when the epoch is
    /// long past, e.g. a restarted task joining a running graph).
    pub fn new_from_now(epoch_ns: u64, spec: CycleSpec) -> CycleTimer {
        let mut t = CycleTimer::new(epoch_ns, spec);
        t.next_k = t.first_k_not_before(now_ns());
        t
    }

    /// The spec.
    pub fn spec(&self) -> &CycleSpec {
        &self.spec
    }

    /// The epoch, ns.
    pub fn epoch_ns(&self) -> u64 {
        self.epoch_ns
    }

    /// Release time of release `k`: `epoch + phase + k * period`.
    #[inline]
    pub fn release_of(&self, k: u64) -> u64 {
        self.epoch_ns + self.spec.phase_ns + k * self.spec.period_ns
    }

    /// Index of the release the next [`CycleTimer::wait_next`] waits for (unless skipped).
    pub fn next_k(&self) -> u64 {
        self.next_k
    }

    /// Release time of [`CycleTimer::next_k`].
    pub fn next_release_ns(&self) -> u64 {
        self.release_of(self.next_k)
    }

    /// Timing recorded so far.
    pub fn metrics(&self) -> &TaskMetrics {
        &self.metrics
    }

    /// Mutable access to the metrics (e.g. [`TaskMetrics::record_stale`]).
    pub fn metrics_mut(&mut self) -> &mut TaskMetrics {
        &mut self.metrics
    }

    /// Takes the metrics out, leaving fresh empty ones (allocates: not for the hot path).
    pub fn take_metrics(&mut self) -> TaskMetrics {
        std::mem::take(&mut self.metrics)
    }

    /// Smallest k whose release is at or after `t`.
    fn first_k_not_before(&self, t: u64) -> u64 {
        let base = self.epoch_ns + self.spec.phase_ns;
        if t <= base {
            0
        } else {
            (t - base).div_ceil(self.spec.period_ns)
        }
    }

    /// Smallest k whose release is strictly after `t`.
    fn first_k_after(&self, t: u64) -> u64 {
        let base = self.epoch_ns + self.spec.phase_ns;
        if t < base {
            0
        } else {
            (t - base) / self.spec.period_ns + 1
        }
    }

    /// Sleeps (absolute) until the next release and returns it.
    ///
    /// If the pending release is already due, returns at once (late). Under
    /// [`MissPolicy::Skip`], if the pending release passed entirely (the one after it is
    /// also due), every due release is skipped, counted, and the timer sleeps until the
    /// first release in the future.
    #[inline]
    pub fn wait_next(&mut self) -> Release {
        let mut r = self.take_next();
        sleep_until_ns(r.release_ns);
        r.wake_ns = now_ns().max(r.release_ns);
        r
    }

    /// The next release without sleeping (an event-chained task waits for its trigger
    /// instead), advancing like [`CycleTimer::wait_next`] (and skipping the same releases
    /// under [`MissPolicy::Skip`]); `wake_ns` is the release, for the caller to replace.
    #[inline]
    pub fn take_next(&mut self) -> Release {
        let mut k = self.next_k;
        let mut skipped = 0;
        if self.spec.policy == MissPolicy::Skip {
            let now = now_ns();
            if now >= self.release_of(k + 1) {
                let resume = self.first_k_after(now);
                skipped = resume - k;
                k = resume;
                self.metrics.record_skipped(skipped);
            }
        }
        self.next_k = k + 1;
        let release_ns = self.release_of(k);
        Release {
            k,
            release_ns,
            wake_ns: release_ns,
            skipped,
        }
    }

    /// Moves `rel` forward to release `k` (an event-chained task whose trigger already
    /// holds a later sample than the release it waited for), counting the releases passed
    /// over as skipped; the next release is `k + 1`.
    #[inline]
    pub fn jump_to(&mut self, rel: &mut Release, k: u64) {
        if k <= rel.k {
            return;
        }
        let n = k - rel.k;
        self.metrics.record_skipped(n);
        rel.skipped += n;
        rel.k = k;
        rel.release_ns = self.release_of(k);
        self.next_k = self.next_k.max(k + 1);
    }

    /// Ends the cycle of `rel` now: records jitter, execution and response time and a
    /// deadline miss if any.
    #[inline]
    pub fn complete(&mut self, rel: &Release) -> Completion {
        self.complete_at(rel, now_ns())
    }

    /// Like [`CycleTimer::complete`] with an explicit end time (ns).
    #[inline]
    pub fn complete_at(&mut self, rel: &Release, end_ns: u64) -> Completion {
        let end_ns = end_ns.max(rel.wake_ns);
        let exec_ns = end_ns - rel.wake_ns;
        let response_ns = end_ns - rel.release_ns;
        let missed = response_ns > self.deadline_ns;
        self.metrics
            .record_cycle(rel.wake_ns - rel.release_ns, exec_ns, response_ns, missed);
        Completion {
            exec_ns,
            response_ns,
            missed,
            abort: missed && self.spec.policy == MissPolicy::Abort,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(period_ns: u64, phase_ns: u64, policy: MissPolicy) -> CycleSpec {
        CycleSpec {
            period_ns,
            phase_ns,
            deadline_ns: 0,
            policy,
        }
    }

    #[test]
    fn releases_never_drift() {
        let epoch = now_ns() + 1_000_000;
        let s = spec(100_000, 37_000, MissPolicy::Continue);
        let mut t = CycleTimer::new(epoch, s);
        let m = 300;
        let mut last_wake = 0;
        for i in 0..m {
            let r = t.wait_next();
            assert_eq!(r.k, i);
            assert_eq!(r.release_ns, epoch + 37_000 + i * 100_000);
            assert!(r.wake_ns >= r.release_ns);
            assert!(r.wake_ns >= last_wake);
            assert_eq!(r.skipped, 0);
            last_wake = r.wake_ns;
            let c = t.complete(&r);
            assert_eq!(c.response_ns, c.exec_ns + (r.wake_ns - r.release_ns));
        }
        assert_eq!(t.next_release_ns(), epoch + 37_000 + m * 100_000);
        let s = t.metrics().summary();
        assert_eq!(s.cycles, m);
        assert_eq!(s.skipped, 0);
        assert_eq!(s.jitter.count, m);
    }

    #[test]
    fn continue_runs_late_releases_back_to_back() {
        let epoch = now_ns();
        let mut t = CycleTimer::new(epoch, spec(1_000_000, 0, MissPolicy::Continue));
        let r0 = t.wait_next();
        std::thread::sleep(std::time::Duration::from_millis(5));
        let c0 = t.complete(&r0);
        assert!(c0.missed && !c0.abort);
        // The releases that passed during the stall are all handed out, in order.
        for k in 1..=4 {
            let r = t.wait_next();
            assert_eq!(r.k, k);
            assert_eq!(r.skipped, 0);
            assert_eq!(r.release_ns, epoch + k * 1_000_000);
            t.complete(&r);
        }
        let s = t.metrics().summary();
        assert_eq!(s.skipped, 0);
        assert!(s.deadline_misses >= 1);
        assert_eq!(s.cycles, 5);
    }

    #[test]
    fn skip_jumps_to_a_future_release() {
        let epoch = now_ns();
        let mut t = CycleTimer::new(epoch, spec(1_000_000, 0, MissPolicy::Skip));
        // On a loaded machine even the first release may be skipped; reason relative to it.
        let r0 = t.wait_next();
        assert_eq!(r0.k, r0.skipped);
        std::thread::sleep(std::time::Duration::from_millis(5));
        let c0 = t.complete(&r0);
        assert!(c0.missed);
        let stall_end = now_ns();
        let r = t.wait_next();
        assert!(r.skipped >= 4, "skipped {}", r.skipped);
        assert_eq!(r.k, r0.k + 1 + r.skipped);
        assert!(r.release_ns > stall_end, "resumed release is in the future");
        assert_eq!(r.release_ns, epoch + r.k * 1_000_000);
        assert!(r.wake_ns >= r.release_ns);
        t.complete(&r);
        assert_eq!(t.metrics().skipped, r0.skipped + r.skipped);
        assert_eq!(t.metrics().cycles, 2);
    }

    #[test]
    fn skip_does_not_skip_when_merely_late() {
        // The pending release is due but the one after it is not: run it late.
        let epoch = now_ns();
        let mut t = CycleTimer::new(epoch, spec(10_000_000_000, 0, MissPolicy::Skip));
        let r = t.wait_next();
        assert_eq!((r.k, r.skipped), (0, 0));
    }

    #[test]
    fn abort_flags_the_miss() {
        let epoch = now_ns();
        let mut t = CycleTimer::new(epoch, spec(1_000_000, 0, MissPolicy::Abort));
        let r = t.wait_next();
        let c = t.complete_at(&r, r.release_ns + 2_000_000);
        assert!(c.missed && c.abort);
        let r = t.wait_next();
        let c = t.complete_at(&r, r.wake_ns);
        assert_eq!(c.abort, c.missed);
    }

    #[test]
    fn starts_from_now_when_epoch_is_past() {
        let epoch = now_ns().saturating_sub(1_000_000_000);
        let before = now_ns();
        let mut t = CycleTimer::new_from_now(epoch, spec(1_000_000, 0, MissPolicy::Continue));
        assert!(t.next_release_ns() >= before);
        let r = t.wait_next();
        assert!(r.k >= 1000);
    }

    #[test]
    fn policy_deserializes_lowercase() {
        let p: MissPolicy = serde_json::from_str("\"skip\"").unwrap();
        assert_eq!(p, MissPolicy::Skip);
        let p: MissPolicy = serde_json::from_str("\"abort\"").unwrap();
        assert_eq!(p, MissPolicy::Abort);
        assert!(serde_json::from_str::<MissPolicy>("\"Skip\"").is_err());
    }
}
