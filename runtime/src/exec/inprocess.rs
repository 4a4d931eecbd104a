//! The in-process executor: every task of a graph in one thread, at logical time, in the
//! graph's order ([`crate::graph::Graph::order`]) at each base tick. It is the oracle that
//! the lockstep run must equal bit for bit, and the fast path for studies.

use core::any::Any;
use std::collections::VecDeque;
use std::time::Instant;

use crate::block::{combine, Digest};
use crate::exec::inject::{Injection, Injector};
use crate::graph::Graph;
use crate::task::{AnyTask, Clock, InputSource, Inputs, StepContext};

/// What an in-process run did.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// Base ticks run.
    pub ticks: u64,
    /// Wall-clock time of the loop (s).
    pub wall_s: f64,
    /// Per task: releases stepped.
    pub steps: Vec<u64>,
    /// Per task: releases stalled or outputs dropped by the injection.
    pub injected: Vec<u64>,
    /// Per task: its output digest (graph order).
    pub digests: Vec<u64>,
    /// The run's determinism fingerprint ([`crate::block::combine`] of `digests`).
    pub output_digest: String,
}

struct Src<'a> {
    blocks: &'a [Option<Box<dyn Any + Send>>],
    published: &'a [bool],
    producers: &'a [usize],
    fresh: &'a [bool],
}

impl InputSource for Src<'_> {
    #[inline]
    fn count(&self) -> usize {
        self.producers.len()
    }
    #[inline]
    fn block(&self, i: usize) -> Option<&dyn Any> {
        let p = self.producers[i];
        if self.published[p] {
            self.blocks[p].as_deref().map(|b| b as &dyn Any)
        } else {
            None
        }
    }
    #[inline]
    fn fresh(&self, i: usize) -> bool {
        self.fresh[i]
    }
}

/// Per task: its injector and its outputs in flight.
struct Faulty {
    inj: Injector,
    work: Box<dyn Any + Send>,
    queue: VecDeque<Box<dyn Any + Send>>,
    spare: Vec<Box<dyn Any + Send>>,
}

/// Runs `tasks` (in graph order: `tasks[i]` is the graph's task i) for `ticks` base
/// ticks, with the timing faults of `inject` (the first model that names a task applies
/// to it).
pub fn run(
    graph: &Graph,
    tasks: &mut [Box<dyn AnyTask>],
    ticks: u64,
    inject: &[Injection],
) -> Outcome {
    let n = graph.len();
    assert_eq!(tasks.len(), n, "one task per graph task");
    let tick_s = graph.tick_s();
    let mut blocks: Vec<Option<Box<dyn Any + Send>>> =
        tasks.iter().map(|t| Some(t.new_output())).collect();
    let mut published = vec![false; n];
    let mut pubs = vec![0u64; n];
    let producers: Vec<Vec<usize>> = graph
        .inputs
        .iter()
        .map(|v| v.iter().map(|i| i.producer).collect())
        .collect();
    let mut seen: Vec<Vec<u64>> = producers.iter().map(|p| vec![u64::MAX; p.len()]).collect();
    let mut fresh: Vec<Vec<bool>> = producers.iter().map(|p| vec![false; p.len()]).collect();
    let mut digests: Vec<Digest> = (0..n).map(|_| Digest::new()).collect();
    let mut steps = vec![0u64; n];
    let mut faulty: Vec<Option<Faulty>> = (0..n)
        .map(|i| {
            let m = inject
                .iter()
                .find(|m| m.is_active() && m.applies_to(&graph.spec.tasks[i].name))?;
            let inj = Injector::new(m, i, false);
            let depth = inj.transport_delay();
            Some(Faulty {
                inj,
                work: tasks[i].new_output(),
                queue: VecDeque::with_capacity(depth + 1),
                spare: (0..depth + 1).map(|_| tasks[i].new_output()).collect(),
            })
        })
        .collect();
    let period_s: Vec<f64> = graph
        .spec
        .tasks
        .iter()
        .map(|t| t.period_ns as f64 * 1e-9)
        .collect();
    // Plain inputs per task (a task steps once each has a sample), and each task's next
    // release and release index: counters, not a division per task and tick.
    let plain: Vec<Vec<bool>> = graph
        .inputs
        .iter()
        .map(|v| v.iter().map(|i| !i.delay).collect())
        .collect();
    let mut next = vec![0u64; n];
    let mut k = vec![0u64; n];
    let drain: Vec<bool> = graph.spec.tasks.iter().map(|t| t.drain).collect();
    for t in tasks.iter_mut() {
        t.on_start();
    }
    let start = Instant::now();
    for tick in 0..ticks {
        for &i in &graph.order {
            // A drain task steps at every tick at which one of its inputs published.
            if !drain[i] && next[i] != tick {
                continue;
            }
            let mut absent = false;
            let mut any = false;
            for (j, &p) in producers[i].iter().enumerate() {
                let seq = if published[p] { pubs[p] - 1 } else { u64::MAX };
                fresh[i][j] = seq != seen[i][j];
                any |= fresh[i][j];
                seen[i][j] = seq;
                absent |= !published[p] && plain[i][j];
            }
            if drain[i] && !any {
                continue;
            }
            next[i] += graph.period_ticks[i];
            let ctx = StepContext {
                tick,
                k: k[i],
                t: tick as f64 * tick_s,
                period_s: period_s[i],
                clock: Clock::Logical,
            };
            k[i] += 1;
            if absent {
                // As in every executor: a task steps once each plain input has a sample.
                continue;
            }
            let mut mine = blocks[i].take().expect("each task's block is in place");
            let src = Src {
                blocks: &blocks,
                published: &published,
                producers: &producers[i],
                fresh: &fresh[i],
            };
            let inputs = Inputs::new(&src);
            let task = &mut tasks[i];
            let publish = match faulty[i].as_mut() {
                None => {
                    task.step_any(&ctx, &inputs, &mut *mine);
                    steps[i] += 1;
                    true
                }
                Some(f) => {
                    let d = f.inj.decide();
                    if d.stalled {
                        false
                    } else {
                        task.step_any(&ctx, &inputs, &mut *f.work);
                        steps[i] += 1;
                        let mut slot = f.spare.pop().expect("preallocated");
                        task.copy_any(&*f.work, &mut *slot);
                        f.queue.push_back(slot);
                        if f.queue.len() > f.inj.transport_delay() {
                            let out = f.queue.pop_front().expect("non-empty");
                            task.copy_any(&*out, &mut *mine);
                            f.spare.push(out);
                            !d.dropped
                        } else {
                            false
                        }
                    }
                }
            };
            if publish {
                task.stamp_digest_any(&mut *mine, pubs[i], tick, i as u32, &mut digests[i]);
                pubs[i] += 1;
                published[i] = true;
            }
            blocks[i] = Some(mine);
        }
    }
    let wall_s = start.elapsed().as_secs_f64();
    for t in tasks.iter_mut() {
        t.on_stop();
    }
    let digests: Vec<u64> = digests.iter().map(|d| d.finish()).collect();
    Outcome {
        ticks,
        wall_s,
        steps,
        injected: faulty
            .iter()
            .map(|f| f.as_ref().map_or(0, |f| f.inj.hits))
            .collect(),
        output_digest: combine(&digests),
        digests,
    }
}

/// Median execution time (ns) of one step of each task over `ticks` in-process ticks:
/// what a cycle must at least fit before a real-time launch is worth starting. The tasks
/// are consumed (their state is advanced).
pub fn measure_step_ns(graph: &Graph, tasks: &mut [Box<dyn AnyTask>], ticks: u64) -> Vec<u64> {
    let n = graph.len();
    let mut times: Vec<Vec<u64>> = vec![Vec::with_capacity(ticks as usize); n];
    let mut blocks: Vec<Option<Box<dyn Any + Send>>> =
        tasks.iter().map(|t| Some(t.new_output())).collect();
    let mut published = vec![false; n];
    let producers: Vec<Vec<usize>> = graph
        .inputs
        .iter()
        .map(|v| v.iter().map(|i| i.producer).collect())
        .collect();
    let fresh: Vec<Vec<bool>> = producers.iter().map(|p| vec![true; p.len()]).collect();
    let tick_s = graph.tick_s();
    for tick in 0..ticks {
        for &i in &graph.order {
            if !graph.released(i, tick) {
                continue;
            }
            let ctx = StepContext {
                tick,
                k: tick / graph.period_ticks[i],
                t: tick as f64 * tick_s,
                period_s: graph.spec.tasks[i].period_ns as f64 * 1e-9,
                clock: Clock::Logical,
            };
            let mut mine = blocks[i].take().expect("in place");
            let src = Src {
                blocks: &blocks,
                published: &published,
                producers: &producers[i],
                fresh: &fresh[i],
            };
            let t0 = Instant::now();
            tasks[i].step_any(&ctx, &Inputs::new(&src), &mut *mine);
            times[i].push(t0.elapsed().as_nanos() as u64);
            blocks[i] = Some(mine);
            published[i] = true;
        }
    }
    times
        .into_iter()
        .map(|mut v| {
            v.sort_unstable();
            v.get(v.len() / 2).copied().unwrap_or(0)
        })
        .collect()
}
