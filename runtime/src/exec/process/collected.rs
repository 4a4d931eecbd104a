//! What a process's loop collects for its result: [`Collected`] (metrics, latencies, the
//! timing log, the digest) and its [`Timeline`] of misses and jitter.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::block::Digest;
use crate::exec::timing_log::{self, TimingLog};
use crate::metrics::{LatencyRecorder, TaskMetrics};
use crate::rt::RtOutcome;

/// Misses and worst jitter per time bucket, for "what happened before the observers
/// converged" and plots of misses over time. Preallocated for the run's length.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Timeline {
    /// Bucket width (s).
    pub bucket_s: f64,
    /// Deadline misses per bucket.
    pub misses: Vec<u32>,
    /// Worst release jitter per bucket (ns).
    pub max_jitter_ns: Vec<u64>,
}

impl Timeline {
    /// A timeline of 0.1-s buckets for a run of `duration_s`.
    pub fn new(duration_s: f64) -> Self {
        let bucket_s = 0.1;
        let n = (duration_s / bucket_s).ceil() as usize + 2;
        Self {
            bucket_s,
            misses: vec![0; n],
            max_jitter_ns: vec![0; n],
        }
    }

    #[inline]
    pub(super) fn record(&mut self, t_s: f64, jitter_ns: u64, missed: bool) {
        if self.misses.is_empty() {
            return;
        }
        let b = ((t_s.max(0.0) / self.bucket_s) as usize).min(self.misses.len() - 1);
        self.misses[b] += missed as u32;
        self.max_jitter_ns[b] = self.max_jitter_ns[b].max(jitter_ns);
    }

    /// Misses and worst jitter in the buckets that start before `t_s`.
    pub fn before(&self, t_s: f64) -> (u64, u64) {
        let n = ((t_s / self.bucket_s).ceil() as usize).min(self.misses.len());
        (
            self.misses[..n].iter().map(|&m| m as u64).sum(),
            self.max_jitter_ns[..n].iter().copied().max().unwrap_or(0),
        )
    }
}

/// What a task's loop collected, for its result.
pub struct Collected {
    /// Timing counters and histograms.
    pub metrics: TaskMetrics,
    /// Misses and jitter over time.
    pub timeline: Timeline,
    /// Gaps in the sequence numbers of the inputs read.
    pub lost_inputs: u64,
    /// Real time: execution time minus the task's own step.
    pub overhead: LatencyRecorder,
    /// Real time, sampled cycles ([`super::ProcessEnv::cpu_sample_every`]): the thread's
    /// CPU time from just before the wait to the cycle's end (the kernel's sleep and
    /// wake-up paths, the inputs, the step, the publication).
    pub cpu_cycle: LatencyRecorder,
    /// Sampled cycles that ran in one piece (put on a cpu once): that CPU time minus the
    /// step's; the runtime's own cost per cycle, kernel paths included, as CPU.
    pub cpu_overhead: LatencyRecorder,
    /// Sampled cycles: time runnable but waiting for a cpu (the wake-up's wait, and any
    /// preemption before the cycle's end).
    pub run_delay: LatencyRecorder,
    /// Cycles sampled.
    pub cpu_samples: u64,
    /// Of them, cycles taken off the cpu at least once between wake-up and end.
    pub cpu_preempted: u64,
    /// The thread's CPU time over its loop, from ready to the end (ns), if read.
    pub loop_cpu_ns: Option<u64>,
    /// Page faults the loop's thread took from ready to the end, if read.
    pub loop_page_faults: Option<u64>,
    /// The output's sample-to-publication latency.
    pub latency: LatencyRecorder,
    /// Fresh inputs: their publication to this task's wake-up.
    pub pickup: LatencyRecorder,
    /// Numeric faults: (time s, what happened).
    pub faults: Vec<(f64, String)>,
    /// The timing log (real time).
    pub log: TimingLog,
    /// The digest of every published output.
    pub digest: Digest,
    /// Outputs published.
    pub published: u64,
    /// Releases stalled or outputs dropped by the injection.
    pub injected: u64,
    /// When the task was ready (ns).
    pub ready_ns: Option<u64>,
    /// What the real-time setup obtained.
    pub rt: Option<RtOutcome>,
    /// The loop ran to the end of the run.
    pub completed: bool,
}

impl Collected {
    /// Empty, for a run of `duration_s` with `log_records` timing-log records of a task
    /// with `inputs` inputs.
    pub fn new(duration_s: f64, inputs: usize, log_records: usize) -> Collected {
        Collected {
            metrics: TaskMetrics::new(),
            timeline: Timeline::new(duration_s),
            lost_inputs: 0,
            overhead: LatencyRecorder::new(),
            cpu_cycle: LatencyRecorder::new(),
            cpu_overhead: LatencyRecorder::new(),
            run_delay: LatencyRecorder::new(),
            cpu_samples: 0,
            cpu_preempted: 0,
            loop_cpu_ns: None,
            loop_page_faults: None,
            latency: LatencyRecorder::new(),
            pickup: LatencyRecorder::new(),
            faults: Vec::new(),
            log: TimingLog::new(timing_log::width(inputs), log_records),
            digest: Digest::new(),
            published: 0,
            injected: 0,
            ready_ns: None,
            rt: None,
            completed: false,
        }
    }

    /// Writes the timing log (nothing when it was off).
    pub fn write_log(
        &self,
        run_dir: &Path,
        name: &str,
        task: usize,
        epoch_ns: u64,
        period_ns: u64,
    ) -> Result<(), timing_log::TimingLogError> {
        self.log
            .write(&timing_log::path(run_dir, name), task, epoch_ns, period_ns)
    }
}
