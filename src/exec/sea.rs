//! The real-time plant's cycle, "the plant is the sea" (docs/architecture.md section 3.3):
//! each vessel is integrated over the time that really passed, switching to a new command
//! at the moment it was published (zero-order hold from publication), with the fail-safe
//! after `graph.stale_after` cycles without a fresh command. The real-time executor and
//! `flotilla replay` both run this code, so a replay does the same arithmetic.

use flotilla_ipc_types::{CommandBlock, PlantBlock, FLAG_FAILSAFE};
use flotilla_tasks::roles::PlantTask;

use crate::config::{Config, FailSafe};

/// What a vessel's command did this cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrival {
    /// A new command was applied; `lost` newer-than-seen commands were skipped before it.
    Fresh {
        /// Commands overwritten before the plant saw them.
        lost: u64,
    },
    /// No new command; `engaged` is true when this cycle engaged the fail-safe.
    Stale {
        /// The fail-safe engaged now.
        engaged: bool,
    },
}

/// The real-time plant's per-vessel bookkeeping between cycles.
#[derive(Debug, Clone)]
pub struct Sea {
    epoch_ns: u64,
    h: f64,
    stale_after: u64,
    mode: FailSafe,
    last_seq: Vec<u64>,
    last_fresh: Vec<u64>,
    /// Per vessel: the fail-safe is engaged.
    pub failsafe: Vec<bool>,
    /// Per vessel: the command the vessel really got over the last cycle (time average).
    pub applied: Vec<[f64; 3]>,
    t_prev: f64,
    t_now: f64,
}

impl Sea {
    /// The sea of a configuration's fleet, with the run's epoch.
    pub fn new(cfg: &Config, epoch_ns: u64) -> Self {
        let n = cfg.vessels.len();
        Self {
            epoch_ns,
            h: cfg.step,
            stale_after: cfg.graph.stale_after as u64,
            mode: cfg.graph.failsafe,
            last_seq: vec![u64::MAX; n],
            last_fresh: vec![0; n],
            failsafe: vec![false; n],
            applied: vec![[0.0; 3]; n],
            t_prev: 0.0,
            t_now: 0.0,
        }
    }

    /// Starts a cycle woken at `wake_ns`; returns the plant's time now (s since the epoch).
    pub fn begin(&mut self, wake_ns: u64) -> f64 {
        self.t_now = wake_ns.saturating_sub(self.epoch_ns) as f64 * 1e-9;
        self.t_now
    }

    /// Whether `c` is a command vessel `i` has not applied yet.
    pub fn is_fresh(&self, i: usize, c: &CommandBlock) -> bool {
        c.header.seq != self.last_seq[i]
    }

    /// Advances vessel `i` over the cycle `k`, applying `c` from its publication if it is
    /// fresh (see [`Sea::is_fresh`]), else holding the previous command (or the fail-safe).
    pub fn vessel(
        &mut self,
        task: &mut PlantTask,
        i: usize,
        k: u64,
        c: Option<&CommandBlock>,
    ) -> Arrival {
        let (t_prev, t_now, h) = (self.t_prev, self.t_now, self.h);
        let before = task.command(i);
        self.applied[i] = before;
        match c {
            Some(c) if self.is_fresh(i, c) => {
                let lost = if self.last_seq[i] != u64::MAX {
                    c.header.seq.saturating_sub(self.last_seq[i] + 1)
                } else {
                    0
                };
                self.last_seq[i] = c.header.seq;
                self.last_fresh[i] = k;
                self.failsafe[i] = false;
                // Zero-order hold from the moment the command was published.
                let tc = (c.header.publish_ns.saturating_sub(self.epoch_ns) as f64 * 1e-9)
                    .clamp(t_prev, t_now);
                task.advance_vessel(i, t_prev, tc, h);
                task.set_command(i, &c.tau);
                task.advance_vessel(i, tc, t_now, h);
                // What the vessel really got over [t_prev, t_now]: the time average, so an
                // observer integrating it sees the true impulse.
                let span = t_now - t_prev;
                if span > 0.0 {
                    let (w0, w1) = ((tc - t_prev) / span, (t_now - tc) / span);
                    for (j, a) in self.applied[i].iter_mut().enumerate() {
                        *a = before[j] * w0 + c.tau[j] * w1;
                    }
                }
                Arrival::Fresh { lost }
            }
            _ => {
                let engaged =
                    k.saturating_sub(self.last_fresh[i]) > self.stale_after && !self.failsafe[i];
                if engaged {
                    self.failsafe[i] = true;
                }
                if self.failsafe[i] && self.mode == FailSafe::Zero {
                    task.set_command(i, &[0.0; 3]);
                }
                task.advance_vessel(i, t_prev, t_now, h);
                Arrival::Stale { engaged }
            }
        }
    }

    /// Ends cycle `k` once every vessel was advanced: sets the plant's time and writes its
    /// block (state, fail-safe flags, applied commands). Returns the cycle's length (s).
    pub fn end(&mut self, task: &mut PlantTask, k: u64, block: &mut PlantBlock) -> f64 {
        task.set_time(self.t_now);
        task.publish(k, block);
        for (i, f) in self.failsafe.iter().enumerate() {
            block.vessel_flags[i] = if *f { FLAG_FAILSAFE } else { 0 };
            block.vessels[i].tau_applied = self.applied[i];
        }
        let dt = self.t_now - self.t_prev;
        self.t_prev = self.t_now;
        dt
    }
}
