//! The real-time plant's cycle, "the plant is the sea" (docs/architecture.md section 3.3):
//! each cycle samples the fleet at its release time, integrating each vessel over the time
//! that really passed and switching to each new command at the moment it was published
//! (zero-order hold from publication), with the fail-safe after `graph.stale_after`
//! cycles without a fresh command. It is the plant task's behaviour under a wall clock
//! (`Clock::Wall`), so the real-time executor and replay run the same arithmetic.

use flotilla_ipc_types::{CommandBlock, PlantBlock, FLAG_FAILSAFE};

use crate::roles::PlantTask;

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

/// Commands a vessel has received but whose publication lies after the plant's current
/// time (they were published between a release and the plant's late wake-up): at most
/// this many wait per vessel; a further one applies the oldest at once and counts it.
pub const MAX_PENDING: usize = 4;

/// A vessel's waiting commands: (publication time s, command), oldest first, and how many.
type Pending = ([(f64, [f64; 3]); MAX_PENDING], usize);

/// The real-time plant's per-vessel bookkeeping between cycles.
#[derive(Debug, Clone)]
pub struct Sea {
    h: f64,
    stale_after: u64,
    zero_on_failsafe: bool,
    last_seq: Vec<u64>,
    last_fresh: Vec<u64>,
    /// Per vessel: the fail-safe is engaged.
    pub failsafe: Vec<bool>,
    /// Per vessel: the command the vessel really got over the last cycle (time average).
    pub applied: Vec<[f64; 3]>,
    /// Per vessel: commands due after the current time, oldest first, and their count.
    pending: Vec<Pending>,
    /// Commands applied early because a vessel's pending queue was full.
    pub early: u64,
    /// New commands computed from data older than `stale_after` cycles (a frozen sensor
    /// or observer upstream): applied while the fail-safe is off, but none of them counts
    /// as fresh, so the fail-safe engages as if none had come.
    pub from_stale_data: u64,
    t_prev: f64,
    t_now: f64,
}

impl Sea {
    /// The sea of a fleet of `n` vessels at nominal step `h`: the fail-safe engages after
    /// `stale_after` cycles without a fresh command and then holds zero thrust
    /// (`zero_on_failsafe`) or the last command.
    pub fn new(n: usize, h: f64, stale_after: u64, zero_on_failsafe: bool) -> Self {
        Self {
            h,
            stale_after,
            zero_on_failsafe,
            last_seq: vec![u64::MAX; n],
            last_fresh: vec![0; n],
            failsafe: vec![false; n],
            applied: vec![[0.0; 3]; n],
            pending: vec![([(0.0, [0.0; 3]); MAX_PENDING], 0); n],
            early: 0,
            from_stale_data: 0,
            t_prev: 0.0,
            t_now: 0.0,
        }
    }

    /// Starts the cycle released at `t_now` (s since the epoch). The fleet is sampled at
    /// the release, not at the process's (later, jittery) wake-up: the sea's sensors are
    /// clocked, and the plant process computes the state at that instant exactly, because
    /// it knows when every command arrived.
    pub fn begin(&mut self, t_now: f64) -> f64 {
        self.t_now = t_now;
        self.t_now
    }

    /// Whether `c` is a command vessel `i` has not received yet.
    pub fn is_fresh(&self, i: usize, c: &CommandBlock) -> bool {
        c.header.seq != self.last_seq[i]
    }

    /// Advances vessel `i` over cycle `k`: a fresh command `c` (see [`Sea::is_fresh`]),
    /// published at `c_publish_s` (s since the epoch), takes effect at its publication
    /// (zero-order hold from then on; later than the cycle's time, it waits for the next
    /// cycle); without one the vessel holds its command, or gets the fail-safe after
    /// `graph.stale_after` cycles.
    ///
    /// `c_sample_s` is when the data behind the command was sampled (its header's
    /// `sample_ns`, which every task carries over from its first input: the plant's
    /// release of the state the sensor read). A new command whose data is older than
    /// `stale_after` cycles does not count as fresh (a controller that keeps publishing
    /// from a frozen sensor's block is as stale as a silent one), and does not lift an
    /// engaged fail-safe.
    #[allow(clippy::too_many_arguments)]
    pub fn vessel(
        &mut self,
        task: &mut PlantTask,
        i: usize,
        k: u64,
        c: Option<&CommandBlock>,
        c_publish_s: f64,
        c_sample_s: f64,
    ) -> Arrival {
        let (t_prev, t_now, h) = (self.t_prev, self.t_now, self.h);
        let current = t_now - c_sample_s <= self.stale_after as f64 * h;
        let arrival = match c {
            Some(c) if self.is_fresh(i, c) && !current => {
                // New, but from old data: counted, applied only while the fail-safe is off.
                self.last_seq[i] = c.header.seq;
                self.from_stale_data += 1;
                let engaged =
                    k.saturating_sub(self.last_fresh[i]) > self.stale_after && !self.failsafe[i];
                if engaged {
                    self.failsafe[i] = true;
                }
                if self.failsafe[i] {
                    if self.zero_on_failsafe {
                        task.set_command(i, &[0.0; 3]);
                    }
                } else {
                    self.queue(task, i, c_publish_s.max(t_prev), c.tau);
                }
                Arrival::Stale { engaged }
            }
            Some(c) if self.is_fresh(i, c) => {
                let lost = if self.last_seq[i] != u64::MAX {
                    c.header.seq.saturating_sub(self.last_seq[i] + 1)
                } else {
                    0
                };
                self.last_seq[i] = c.header.seq;
                self.last_fresh[i] = k;
                self.failsafe[i] = false;
                self.queue(task, i, c_publish_s.max(t_prev), c.tau);
                Arrival::Fresh { lost }
            }
            _ => {
                let engaged =
                    k.saturating_sub(self.last_fresh[i]) > self.stale_after && !self.failsafe[i];
                if engaged {
                    self.failsafe[i] = true;
                }
                if self.failsafe[i] && self.zero_on_failsafe {
                    task.set_command(i, &[0.0; 3]);
                }
                Arrival::Stale { engaged }
            }
        };
        // Integrate up to each due command, switch to it, and on to the present; what the
        // vessel really got over [t_prev, t_now] is the time average, so an observer
        // integrating it sees the true impulse.
        let mut t = t_prev;
        let mut impulse = [0.0f64; 3];
        loop {
            let (q, len) = &mut self.pending[i];
            let next = if *len > 0 && q[0].0 <= t_now {
                Some(q[0])
            } else {
                None
            };
            let until = next.map_or(t_now, |(tc, _)| tc);
            let held = task.command(i);
            task.advance_vessel(i, t, until, h);
            for (j, a) in impulse.iter_mut().enumerate() {
                *a += held[j] * (until - t);
            }
            t = until;
            match next {
                Some((_, tau)) => {
                    task.set_command(i, &tau);
                    q.copy_within(1.., 0);
                    *len -= 1;
                }
                None => break,
            }
        }
        let span = t_now - t_prev;
        self.applied[i] = if span > 0.0 {
            impulse.map(|x| x / span)
        } else {
            task.command(i)
        };
        arrival
    }

    /// Queues vessel `i`'s command `tau`, due at `tc` (s since the epoch).
    fn queue(&mut self, task: &mut PlantTask, i: usize, tc: f64, tau: [f64; 3]) {
        let (q, len) = &mut self.pending[i];
        if *len == MAX_PENDING {
            // Never seen: it needs a plant more than MAX_PENDING commands behind.
            task.set_command(i, &q[0].1);
            q.copy_within(1.., 0);
            *len -= 1;
            self.early += 1;
        }
        q[*len] = (tc, tau);
        *len += 1;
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
