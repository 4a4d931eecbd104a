//! The in-process executor: every task of a graph in one thread, at logical time, in the
//! graph's order ([`crate::graph::Graph::order`]) at each base tick. It is the oracle that
//! the lockstep run must equal bit for bit, and the fast path for studies.

use core::any::Any;
use std::collections::VecDeque;
use std::time::Instant;

use crate::block::{combine, Digest};
use crate::exec::inject::{Injection, Injector};
use crate::graph::Graph;
use crate::task::{AnyTask, Clock, Inputs, Slot, StepContext};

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

/// Every task's output block, allocated once and never moved: a step writes its own
/// block through a pointer while its slots point at its producers' blocks (a task never
/// reads its own output: the graph refuses such an edge).
struct Blocks(Vec<*mut (dyn Any + Send)>);

impl Blocks {
    fn new(tasks: &[Box<dyn AnyTask>]) -> Blocks {
        Blocks(
            tasks
                .iter()
                .map(|t| Box::into_raw(t.new_output()))
                .collect(),
        )
    }

    /// Task `i`'s block, to write.
    ///
    /// # Safety
    ///
    /// No other reference to block `i` may be in use: the caller steps one task at a
    /// time, and a task's slots never point at its own block.
    #[inline]
    #[allow(clippy::mut_from_ref)]
    unsafe fn mine(&self, i: usize) -> &mut (dyn Any + Send) {
        let p = self.0[i];
        &mut *p
    }

    /// A slot that reads block `p` (made once per edge; the block never moves).
    fn slot(&self, p: usize) -> Slot<'static> {
        // SAFETY: the block is alive until `Blocks` drops, after the loop that reads the
        // slots; it is written only by its own task's step, never while a slot of it is
        // read (one task steps at a time, and a task does not read its own output).
        unsafe { Slot::erased(Some(&*(self.0[p] as *const dyn Any)), false).detach() }
    }
}

impl Drop for Blocks {
    fn drop(&mut self) {
        for &b in &self.0 {
            // SAFETY: each pointer came from `Box::into_raw` and is freed once, here.
            drop(unsafe { Box::from_raw(b) });
        }
    }
}

/// One input edge of a task, as the loop checks it at every release: its producer,
/// whether it is plain (not a delay edge), and the newest sequence number of it that the
/// task has seen. Kept small (16 bytes): the tasks' own data evicts the loop's between
/// ticks, so every line it touches is a likely cache miss.
#[derive(Clone, Copy)]
struct EdgeState {
    seen: u64,
    producer: u32,
    plain: bool,
}

/// Every task's inputs, the tasks' edges one after the other in graph order (task `i`'s
/// at `range[i]`): the edge states, the slots the steps get (absent until the producer's
/// first publication, then the producer's block, freshness set before each step), and
/// the slots that read the producers' blocks (`full`, used once per edge).
struct Wiring {
    edges: Vec<EdgeState>,
    slots: Vec<Slot<'static>>,
    full: Vec<Slot<'static>>,
    range: Vec<(usize, usize)>,
}

impl Wiring {
    fn of(graph: &Graph, blocks: &Blocks) -> Wiring {
        let mut w = Wiring {
            edges: Vec::new(),
            slots: Vec::new(),
            full: Vec::new(),
            range: vec![(0, 0); graph.len()],
        };
        for &i in &graph.order {
            let start = w.edges.len();
            for e in &graph.inputs[i] {
                w.edges.push(EdgeState {
                    seen: u64::MAX,
                    producer: e.producer as u32,
                    plain: !e.delay,
                });
                let full = blocks.slot(e.producer);
                let mut absent = full;
                absent.clear();
                w.full.push(full);
                w.slots.push(absent);
            }
            w.range[i] = (start, w.edges.len());
        }
        w
    }

    /// Refreshes task `i`'s slots from the producers' publication counts (`pubs[p]`: how
    /// many blocks producer `p` has published). Returns (any input is new, some plain
    /// input has no sample yet).
    #[inline]
    fn refresh(&mut self, i: usize, pubs: &[u64]) -> (bool, bool) {
        let (lo, hi) = self.range[i];
        let (mut any, mut absent) = (false, false);
        for j in lo..hi {
            let e = &mut self.edges[j];
            // u64::MAX while the producer has published nothing.
            let seq = pubs[e.producer as usize].wrapping_sub(1);
            let fresh = seq != e.seen;
            if fresh {
                if e.seen == u64::MAX {
                    // The first publication: from now on the slot reads the block.
                    self.slots[j] = self.full[j];
                }
                e.seen = seq;
            }
            any |= fresh;
            absent |= e.plain & (seq == u64::MAX);
            self.slots[j].set_fresh(fresh);
        }
        (any, absent)
    }

    /// Whether every input of task `i` (plain or delay edge) has had a sample.
    fn all_present(&self, i: usize) -> bool {
        let (lo, hi) = self.range[i];
        self.edges[lo..hi].iter().all(|e| e.seen != u64::MAX)
    }

    /// Task `i`'s inputs for its step.
    #[inline]
    fn inputs(&self, i: usize) -> Inputs<'_> {
        let (lo, hi) = self.range[i];
        Inputs::new(&self.slots[lo..hi])
    }
}

/// A task as the loop holds it, in graph order: its index and release counters (not a
/// division per task and tick).
struct Node {
    /// The next release tick.
    next: u64,
    /// The next release index.
    k: u64,
    period: u64,
    period_s: f64,
    i: usize,
    drain: bool,
    /// Under a timing fault ([`step_faulty`]).
    faulty: bool,
    /// Every input is new at every release once each has a sample (see [`Node::steady`]).
    steady: bool,
    /// Steady, and each input has had its sample: the slots stay as they are (present and
    /// new), so the release skips [`Wiring::refresh`].
    settled: bool,
}

impl Node {
    fn all(graph: &Graph, faulty: &[bool]) -> Vec<Node> {
        graph
            .order
            .iter()
            .map(|&i| Node {
                i,
                drain: graph.spec.tasks[i].drain,
                period: graph.period_ticks[i],
                period_s: graph.spec.tasks[i].period_ns as f64 * 1e-9,
                next: 0,
                k: 0,
                faulty: faulty[i],
                steady: Node::steady(graph, i, faulty),
                settled: false,
            })
            .collect()
    }

    /// Whether, once each of task `i`'s inputs has a sample, every release of it finds
    /// every input new. In-process, task j is released at every multiple of its period
    /// and then publishes (nothing stalls or drops it: no timing fault; no drain task,
    /// which publishes only when its inputs did). A producer whose period divides the
    /// consumer's has published at each of the consumer's release ticks: before it on a
    /// plain edge (it comes earlier in the order), after its previous release on a delay
    /// edge. A drain task is released at every tick at which an input published, so its
    /// inputs are all new at each release only when every producer publishes every tick.
    fn steady(graph: &Graph, i: usize, faulty: &[bool]) -> bool {
        graph.inputs[i].iter().all(|e| {
            let p = e.producer;
            let every = if graph.spec.tasks[i].drain {
                graph.period_ticks[p] == 1
            } else {
                graph.period_ticks[i].is_multiple_of(graph.period_ticks[p])
            };
            every && !faulty[p] && !graph.spec.tasks[p].drain
        })
    }
}

/// Per task: its injector and its outputs in flight.
struct Faulty {
    inj: Injector,
    work: Box<dyn Any + Send>,
    queue: VecDeque<Box<dyn Any + Send>>,
    spare: Vec<Box<dyn Any + Send>>,
}

/// Steps a task under its timing faults (stall, transport delay, drop); returns whether
/// its output block `mine` is to be published. Out of line: the plain path stays small.
#[cold]
#[inline(never)]
fn step_faulty(
    f: &mut Faulty,
    task: &mut dyn AnyTask,
    ctx: &StepContext,
    inputs: &Inputs<'_>,
    mine: &mut (dyn Any + Send),
    steps: &mut u64,
) -> bool {
    let d = f.inj.decide();
    if d.stalled {
        return false;
    }
    task.step_any(ctx, inputs, &mut *f.work);
    *steps += 1;
    let mut slot = f.spare.pop().expect("preallocated");
    task.copy_any(&*f.work, &mut *slot);
    f.queue.push_back(slot);
    if f.queue.len() > f.inj.transport_delay() {
        let out = f.queue.pop_front().expect("non-empty");
        // A dropped output never reaches the readers' block, as in real time (where it
        // is never written to the topic): they keep reading the last published one.
        if !d.dropped {
            task.copy_any(&*out, mine);
        }
        f.spare.push(out);
        !d.dropped
    } else {
        false
    }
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
    let blocks = Blocks::new(tasks);
    let mut wiring = Wiring::of(graph, &blocks);
    let mut pubs = vec![0u64; n];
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
    let mut nodes = Node::all(
        graph,
        &faulty.iter().map(Option::is_some).collect::<Vec<bool>>(),
    );
    for t in tasks.iter_mut() {
        t.on_start();
    }
    let start = Instant::now();
    for tick in 0..ticks {
        for node in nodes.iter_mut() {
            // A drain task steps at every tick at which one of its inputs published.
            if !node.drain && node.next != tick {
                continue;
            }
            let (any, absent) = if node.settled {
                (true, false)
            } else {
                let (any, absent) = wiring.refresh(node.i, &pubs);
                node.settled = node.steady && wiring.all_present(node.i);
                (any, absent)
            };
            if node.drain && !any {
                continue;
            }
            node.next += node.period;
            let ctx = StepContext {
                tick,
                k: node.k,
                t: tick as f64 * tick_s,
                period_s: node.period_s,
                clock: Clock::Logical,
            };
            node.k += 1;
            if absent {
                // As in every executor: a task steps once each plain input has a sample.
                continue;
            }
            let i = node.i;
            // SAFETY: one task steps at a time, and its slots do not point at its block.
            let mine = unsafe { blocks.mine(i) };
            let inputs = wiring.inputs(i);
            let task = &mut tasks[i];
            if !node.faulty {
                task.step_publish_any(&ctx, &inputs, mine, pubs[i], i as u32, &mut digests[i]);
                steps[i] += 1;
                pubs[i] += 1;
                continue;
            }
            let f = faulty[i].as_mut().expect("a faulty node has its injector");
            if step_faulty(f, &mut **task, &ctx, &inputs, mine, &mut steps[i]) {
                task.stamp_digest_any(&mut *mine, pubs[i], tick, i as u32, &mut digests[i]);
                pubs[i] += 1;
            }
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
    step_times_ns(graph, tasks, ticks)
        .into_iter()
        .map(|mut v| {
            v.sort_unstable();
            v.get(v.len() / 2).copied().unwrap_or(0)
        })
        .collect()
}

/// Every step's execution time (ns) of each task over `ticks` in-process ticks, in the
/// order stepped (the calibration of [`crate::placement::estimate`]). The tasks are
/// consumed (their state is advanced).
pub fn step_times_ns(graph: &Graph, tasks: &mut [Box<dyn AnyTask>], ticks: u64) -> Vec<Vec<u64>> {
    let n = graph.len();
    let mut times: Vec<Vec<u64>> = vec![Vec::with_capacity(ticks as usize); n];
    let blocks = Blocks::new(tasks);
    let mut wiring = Wiring::of(graph, &blocks);
    let mut pubs = vec![0u64; n];
    let tick_s = graph.tick_s();
    for tick in 0..ticks {
        for &i in &graph.order {
            // A drain task is off the real-time path; a task steps once each plain
            // input has a sample, as in every executor.
            if !graph.released(i, tick) || graph.spec.tasks[i].drain {
                continue;
            }
            if wiring.refresh(i, &pubs).1 {
                continue;
            }
            let ctx = StepContext {
                tick,
                k: tick / graph.period_ticks[i],
                t: tick as f64 * tick_s,
                period_s: graph.spec.tasks[i].period_ns as f64 * 1e-9,
                clock: Clock::Logical,
            };
            // SAFETY: as in `run`.
            let mine = unsafe { blocks.mine(i) };
            let t0 = Instant::now();
            tasks[i].step_any(&ctx, &wiring.inputs(i), &mut *mine);
            times[i].push(t0.elapsed().as_nanos() as u64);
            pubs[i] += 1;
        }
    }
    times
}
