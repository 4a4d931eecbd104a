//! Replay: re-runs the timing a real-time run recorded, in one process.
//!
//! Every real-time task logs, per cycle, its release, wake-up, publication and
//! completion times and the sequence number of each input sample its step used
//! ([`crate::exec::timing_log`]). Tasks are deterministic, so stepping every logged
//! release in the order the outputs were published, each on exactly the samples it used
//! and with the same clock, reproduces every published block: the replay's digest equals
//! the run's `output_digest`.
//!
//! Injected timing faults replay too: each task's injector is deterministic (its seed and
//! index), so the replay makes the same decisions for the same steps, and the logged
//! publication times stamp what was published. A run in which a task was restarted (it
//! resumed from a state the log does not hold) cannot be replayed.

use core::any::Any;
use std::path::Path;

use crate::block::{combine, Digest};
use crate::exec::inject::{Injection, Injector};
use crate::exec::timing_log::{self, col, LoadedLog, FLAG_RESTARTED, FLAG_TRUNCATED, NONE};
use crate::graph::Graph;
use crate::task::{AnyTask, Clock, Inputs, Slot, StepContext};

/// Why a run cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// A log is missing or unreadable.
    #[error(transparent)]
    Log(#[from] timing_log::TimingLogError),
    /// A task was restarted.
    #[error("task {0:?} was restarted during the run: its state at the restart is not in the log, so the run cannot be replayed")]
    Restarted(String),
    /// A logged step lacks a plain input (no executor steps without one).
    #[error("task {task:?} stepped without a sample of {topic:?} in the log: the timing log is inconsistent")]
    Absent {
        /// The consumer.
        task: String,
        /// The topic.
        topic: String,
    },
    /// A step used a sample the replay has not produced.
    #[error("task {task:?} used sample {seq} of {topic:?}, which the replay has not produced before it (the timing log is inconsistent, or the sample is more than {RING} samples old)")]
    Missing {
        /// The consumer.
        task: String,
        /// The topic.
        topic: String,
        /// The sample.
        seq: u64,
    },
}

/// Samples kept per publisher: a consumer uses a sample at most a few cycles older than
/// its publisher's newest, a drain task one at most a ring older
/// ([`crate::graph::Graph::ring_depth`], up to 8192).
pub const RING: usize = 8192;

/// Outputs computed and not yet published (a transport delay).
type InFlight = std::collections::VecDeque<Box<dyn Any + Send>>;

/// What a replay did.
#[derive(Debug, Clone)]
pub struct ReplayOutcome {
    /// Steps replayed per task.
    pub steps: Vec<u64>,
    /// Per task: the digest of its replayed outputs.
    pub digests: Vec<u64>,
    /// The replay's `output_digest`.
    pub output_digest: String,
    /// Some log was truncated: only its logged beginning was replayed.
    pub truncated: bool,
}

/// Per producer, its last `RING` outputs with their sequence numbers.
type Rings = [Vec<(u64, Box<dyn Any + Send>)>];

/// The block of sequence number `s` of `producer`, if its ring still holds it.
fn ring_block(rings: &Rings, producer: usize, s: u64) -> Option<&dyn Any> {
    if s == NONE {
        return None;
    }
    let (seq, b) = &rings[producer][(s % RING as u64) as usize];
    (*seq == s).then_some(&**b as &dyn Any)
}

/// Replays the logs in `dir/timing/` of a run of `graph` (built fresh, for example with
/// [`crate::app::build`]).
pub fn replay(
    graph: &Graph,
    tasks: &mut [Box<dyn AnyTask>],
    dir: &Path,
    inject: &[Injection],
) -> Result<ReplayOutcome, ReplayError> {
    let n = graph.len();
    let mut logs = Vec::with_capacity(n);
    let mut truncated = false;
    for (i, t) in graph.spec.tasks.iter().enumerate() {
        let l = LoadedLog::read(&timing_log::path(dir, &t.name), i, t.inputs.len())?;
        if l.flags & FLAG_RESTARTED != 0 {
            return Err(ReplayError::Restarted(t.name.clone()));
        }
        truncated |= l.flags & FLAG_TRUNCATED != 0;
        logs.push(l);
    }
    // Every step, in the order they were computed: a consumer read each of its samples
    // after its publication, which followed the producer's step.
    let mut events: Vec<(u64, usize, usize)> = Vec::new();
    for (i, l) in logs.iter().enumerate() {
        for r in 0..l.len() {
            let at = l.record(r)[col::STEP];
            if at != NONE {
                events.push((at, i, r));
            }
        }
    }
    events.sort_unstable();
    let mut injectors: Vec<Option<(Injector, InFlight)>> = (0..n)
        .map(|i| {
            inject
                .iter()
                .find(|m| m.is_active() && m.applies_to(&graph.spec.tasks[i].name))
                .map(|m| (Injector::new(m, i, true), std::collections::VecDeque::new()))
        })
        .collect();
    let producers: Vec<Vec<usize>> = graph
        .inputs
        .iter()
        .map(|v| v.iter().map(|i| i.producer).collect())
        .collect();
    let mut slots: Vec<Vec<(u64, Box<dyn Any + Send>)>> = tasks
        .iter()
        .map(|t| (0..RING).map(|_| (NONE, t.new_output())).collect())
        .collect();
    let mut blocks: Vec<Box<dyn Any + Send>> = tasks.iter().map(|t| t.new_output()).collect();
    let mut published = vec![0u64; n];
    let mut digests: Vec<Digest> = (0..n).map(|_| Digest::new()).collect();
    let mut steps = vec![0u64; n];
    let tick_s = graph.tick_s();
    for t in tasks.iter_mut() {
        t.on_start();
    }
    for (_, i, r) in events {
        let rec = logs[i].record(r);
        let m = producers[i].len();
        let seqs: Vec<u64> = (0..m).map(|j| rec[col::INPUTS + j]).collect();
        let fresh: Vec<bool> = (0..m)
            .map(|j| {
                let s = seqs[j];
                s != NONE && (r == 0 || logs[i].record(r - 1)[col::INPUTS + j] != s)
            })
            .collect();
        for (j, &s) in seqs.iter().enumerate() {
            if s == NONE && !graph.inputs[i][j].delay {
                // A step always had its plain inputs (the executors' rule).
                return Err(ReplayError::Absent {
                    task: graph.spec.tasks[i].name.clone(),
                    topic: graph.spec.tasks[i].inputs[j].topic.clone(),
                });
            }
            if s != NONE {
                let p = producers[i][j];
                if slots[p][(s % RING as u64) as usize].0 != s {
                    return Err(ReplayError::Missing {
                        task: graph.spec.tasks[i].name.clone(),
                        topic: graph.spec.tasks[i].inputs[j].topic.clone(),
                        seq: s,
                    });
                }
            }
        }
        let ins: Vec<Slot<'_>> = (0..m)
            .map(|j| Slot::erased(ring_block(&slots, producers[i][j], seqs[j]), fresh[j]))
            .collect();
        let ctx = StepContext {
            tick: rec[col::TICK],
            k: rec[col::K],
            t: rec[col::TICK] as f64 * tick_s,
            period_s: graph.spec.tasks[i].period_ns as f64 * 1e-9,
            clock: Clock::Wall {
                release_ns: rec[col::RELEASE],
                wake_ns: rec[col::WAKE],
                epoch_ns: logs[i].epoch_ns,
            },
        };
        // As the real-time loop: the oldest sample_ns of the plain inputs.
        let sample_ns = graph.inputs[i]
            .iter()
            .enumerate()
            .filter(|(_, inp)| !inp.delay)
            .filter_map(|(j, _)| {
                ring_block(&slots, producers[i][j], seqs[j]).map(|b| {
                    let mut copy = tasks[producers[i][j]].new_output();
                    tasks[producers[i][j]].copy_any(b, &mut *copy);
                    tasks[producers[i][j]].header_mut_any(&mut *copy).sample_ns
                })
            })
            .min()
            .unwrap_or(rec[col::RELEASE]);
        let task = &mut tasks[i];
        task.step_any(&ctx, &Inputs::new(&ins), &mut *blocks[i]);
        steps[i] += 1;
        let h = task.header_mut_any(&mut *blocks[i]);
        h.step = rec[col::TICK];
        h.source = i as u32;
        h.sample_ns = sample_ns;
        // What this cycle published: the step's output, or (faults injected) one computed
        // earlier, or nothing.
        let mut out: Box<dyn Any + Send> = task.new_output();
        let publish = match injectors[i].as_mut() {
            None => {
                task.copy_any(&*blocks[i], &mut *out);
                true
            }
            Some((inj, queue)) => {
                let d = inj.decide();
                let mut b = task.new_output();
                task.copy_any(&*blocks[i], &mut *b);
                queue.push_back(b);
                if queue.len() > inj.transport_delay() {
                    out = queue.pop_front().expect("non-empty");
                    !d.dropped
                } else {
                    false
                }
            }
        };
        if publish {
            let h = task.header_mut_any(&mut *out);
            h.seq = published[i];
            h.publish_ns = rec[col::OUTPUT];
            task.digest_any(&*out, &mut digests[i]);
            let slot = &mut slots[i][(published[i] % RING as u64) as usize];
            slot.0 = published[i];
            slot.1 = out;
            published[i] += 1;
        }
    }
    for t in tasks.iter_mut() {
        t.on_stop();
    }
    let digests: Vec<u64> = digests.iter().map(|d| d.finish()).collect();
    Ok(ReplayOutcome {
        steps,
        output_digest: combine(&digests),
        digests,
        truncated,
    })
}
