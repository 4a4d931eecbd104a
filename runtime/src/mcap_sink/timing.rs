//! Every task's cycles as an MCAP channel `/timing/<task>`, written from the launch's
//! timing logs (`timing/<task>.bin`, [`crate::exec::timing_log`]) after the run: off the
//! real-time path, the tasks' loops are unchanged. One message per `every` cycles
//! (`every` = 1: one per cycle) with the first release and the worst wake-up and
//! completion in that window, and its misses and stale cycles.

use std::path::Path;

use foxglove::Encode;

use super::{Chan, McapError, McapSink};
use crate::exec::timing_log::{self, col, LoadedLog, NONE};
use crate::graph::GraphSpec;

/// One window of a task's cycles (schema `taskcycles.TaskCycles`, protobuf).
#[derive(Debug, Clone, Default, foxglove::Encode)]
pub struct TaskCycles {
    /// Cycle index k of the window's first cycle.
    pub k: u64,
    /// Cycles in the window.
    pub cycles: u64,
    /// Release of the first cycle, seconds after the run's epoch.
    pub release_s: f64,
    /// Worst wake-up latency in the window: wake - release (us).
    pub wake_us: f64,
    /// Worst completion in the window: done - release (us).
    pub done_us: f64,
    /// Cycles whose work ended past the deadline (done - release > deadline).
    pub misses: u64,
    /// Cycles in which an input held no new sample (its sequence number did not change,
    /// or it was absent), derived from the logged sequence numbers.
    pub stale: u64,
}

/// The schema of [`TaskCycles`].
pub fn schema() -> foxglove::Schema {
    TaskCycles::get_schema().expect("a derived message has a schema")
}

/// What [`write`] wrote: per task, its name and messages.
#[derive(Debug, Clone, Default)]
pub struct TimingWritten {
    /// (task, messages) for each task that left a log.
    pub tasks: Vec<(String, u64)>,
}

/// Writes `/timing/<task>` for every task of `spec` whose timing log is in `run_dir`,
/// one message per `every` cycles; `unix_offset_ns` turns monotonic stamps into Unix ns.
/// A task without a log (lockstep, or logging off) has no channel.
pub fn write(
    sink: &mut McapSink,
    spec: &GraphSpec,
    run_dir: &Path,
    every: u64,
    unix_offset_ns: i128,
) -> core::result::Result<TimingWritten, McapError> {
    let every = every.max(1);
    let schema = schema();
    let mut out = TimingWritten::default();
    let mut buf = Vec::with_capacity(64);
    for (i, t) in spec.tasks.iter().enumerate() {
        let path = timing_log::path(run_dir, &t.name);
        if !path.exists() {
            continue;
        }
        let log =
            LoadedLog::read(&path, i, t.inputs.len()).map_err(|e| super::McapError::File {
                path: path.clone(),
                message: e.to_string(),
            })?;
        let ch: Chan = sink.channel(&format!("/timing/{}", t.name), &schema)?;
        let deadline = if t.deadline_ns > 0 {
            t.deadline_ns
        } else {
            t.period_ns
        };
        let n_in = t.inputs.len();
        let mut prev: Option<&[u64]> = None;
        let mut win = TaskCycles::default();
        let mut first_release = 0u64;
        let mut written = 0u64;
        for r in 0..log.len() {
            let rec = log.record(r);
            if win.cycles == 0 {
                win.k = rec[col::K];
                first_release = rec[col::RELEASE];
                win.release_s = rec[col::RELEASE].saturating_sub(log.epoch_ns) as f64 * 1e-9;
            }
            win.cycles += 1;
            let rel = rec[col::RELEASE];
            let us = |x: u64| {
                if x == NONE {
                    0.0
                } else {
                    x.saturating_sub(rel) as f64 * 1e-3
                }
            };
            win.wake_us = win.wake_us.max(us(rec[col::WAKE]));
            let done = us(rec[col::DONE]);
            win.done_us = win.done_us.max(done);
            if done * 1e3 > deadline as f64 {
                win.misses += 1;
            }
            let stale = (0..n_in).any(|j| {
                let s = rec[col::INPUTS + j];
                s == NONE || prev.is_some_and(|p| p[col::INPUTS + j] == s)
            });
            if stale && prev.is_some() {
                win.stale += 1;
            }
            prev = Some(rec);
            if win.cycles == every || r + 1 == log.len() {
                buf.clear();
                win.encode(&mut buf).map_err(|e| super::McapError::File {
                    path: path.clone(),
                    message: e.to_string(),
                })?;
                let log_ns = (first_release as i128 + unix_offset_ns).max(0) as u64;
                let pub_ns = first_release.saturating_sub(log.epoch_ns);
                sink.write(ch, log_ns, pub_ns, &buf)?;
                written += 1;
                win = TaskCycles::default();
            }
        }
        out.tasks.push((t.name.clone(), written));
    }
    Ok(out)
}
