//! One task as one process of the graph: the generic loop of the lockstep and the
//! real-time executors, over the [`Task`] trait. Everything the loops share lives here:
//! reading inputs, stale and lost counting, stamping, publishing, the timing log, the
//! status block and the metrics.
//!
//! Lockstep: the task steps release `r` as soon as each input holds the sample of the
//! tick the rate semantics name ([`Graph::wanted`]) and every consumer it must not
//! overrun has progressed ([`Graph::acks`]); it sleeps on a wake-up between checks and
//! wakes, after publishing, only the tasks its output may make ready
//! ([`Graph::wakers`]). Real time: the task is released at `epoch + phase + k * period`
//! and reads the newest sample of every input.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::block::{
    Digest, Message, StateBlob, StatusBlock, FLAG_NUMERIC_ERROR, FLAG_SAFE_OUTPUT, FLAG_VALID,
};
use crate::clock::{now_ns, sleep_until_ns};
use crate::cycle::{CycleTimer, Release};
use crate::exec::inject::{Injection, Injector};
use crate::exec::ports::{ErasedStage, ErasedSubscriber};
use crate::exec::timing_log::{self, col, TimingLog, NONE};
use crate::graph::Graph;
use crate::metrics::{CycleBatch, LatencyRecorder, TaskMetrics};
use crate::rt::{self, RtOutcome, RtRequest};
use crate::task::{Clock, Inputs, Slot, StepContext, Task};
use crate::transport::{Listener, Publisher, Transport, TransportError};

/// How the graph is stepped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Wall clock, fixed cycles, absolute deadlines.
    Realtime,
    /// Logical time: each step as soon as its inputs have arrived.
    Lockstep,
}

/// Why a task's loop stopped early.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    /// A port failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// Lockstep: an input did not come.
    #[error("no {what} for tick {tick} within 10 s: an upstream task is gone or stuck")]
    Starved {
        /// What was awaited.
        what: String,
        /// The tick.
        tick: u64,
    },
    /// A stop was requested while waiting.
    #[error("stopped while waiting for {what} of tick {tick}")]
    Stopped {
        /// What was awaited.
        what: String,
        /// The tick.
        tick: u64,
    },
    /// The miss policy is abort and a deadline was missed.
    #[error("deadline missed at cycle {0} with policy abort")]
    Abort(u64),
    /// The start gate failed.
    #[error("start gate: {0}")]
    Gate(#[from] crate::gate::GateError),
    /// A saved state was refused.
    #[error("saved state refused: {0}")]
    Restore(String),
}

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
    fn record(&mut self, t_s: f64, jitter_ns: u64, missed: bool) {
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

/// How a process starts its cycle.
#[derive(Debug, Clone, Default)]
pub struct Start {
    /// Real time: announce readiness under this run root and wait for the epoch on stdin.
    pub gate_root: Option<PathBuf>,
    /// A restart: join the running graph at its next release.
    pub join: bool,
    /// A restart: resume from this state.
    pub resume: Option<StateBlob>,
    /// Sleep this long before getting ready (fault injection: a slow start).
    pub slow_start: Duration,
}

/// What a process's loop needs, and what it collects.
pub struct ProcessEnv<'a> {
    /// The graph.
    pub graph: &'a Graph,
    /// This task's index in it.
    pub me: usize,
    /// Every task's output type (graph order).
    pub output_types: &'a [crate::block::PortType],
    /// How the graph is stepped.
    pub mode: Mode,
    /// The process's iceoryx2 node.
    pub transport: &'a Transport,
    /// The run's epoch T0 (replaced by the start gate's).
    pub epoch_ns: u64,
    /// The run's length in base ticks.
    pub ticks: u64,
    /// Set on SIGINT or SIGTERM.
    pub stop: &'static AtomicBool,
    /// How to start.
    pub start: Start,
    /// Real-time treatment (applied when ready in real time; in lockstep already applied).
    pub rt: RtRequest,
    /// Timing faults (the first model that names this task applies).
    pub inject: &'a [Injection],
    /// Lockstep: tasks of one kind share one wake-up word.
    pub shared_wake: bool,
    /// Publish the status block every this many cycles.
    pub status_every: u64,
    /// What the loop collected.
    pub out: Collected,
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

/// The inputs of a process: one erased subscriber per edge.
struct Ports {
    subs: Vec<Box<dyn ErasedSubscriber>>,
    fresh: Vec<bool>,
    /// The step's inputs, refilled before each step ([`Ports::inputs`]).
    slots: Vec<Slot<'static>>,
    /// Lockstep: the tick each input must hold at this release (`None`: absent).
    want: Vec<Option<u64>>,
    lockstep: bool,
}

impl Ports {
    /// The step's inputs: each subscriber's held sample (lockstep: only the wanted ones),
    /// with its freshness.
    #[inline]
    fn inputs(&mut self) -> Inputs<'_> {
        for (j, sub) in self.subs.iter().enumerate() {
            let slot = if self.lockstep && self.want[j].is_none() {
                Slot::absent()
            } else {
                sub.slot()
            };
            // SAFETY: the slots are read only through the returned `Inputs`, which
            // borrows the ports, so no subscriber moves or drops its sample meanwhile;
            // they are refilled here before every step.
            let mut slot = unsafe { slot.detach() };
            slot.set_fresh(self.fresh[j]);
            self.slots[j] = slot;
        }
        Inputs::new(&self.slots)
    }
}

/// A task's output: its topic, and one ring per drain task that reads it.
struct Out<O: Message> {
    main: Publisher<O>,
    rings: Vec<Publisher<O>>,
}

impl<O: Message> Out<O> {
    /// Publishes a computed sample on the topic and into every ring.
    #[inline]
    fn send(&mut self, b: &O) -> Result<(), TransportError> {
        self.main.publish(b)?;
        for r in &mut self.rings {
            r.publish(b)?;
        }
        Ok(())
    }
}

/// Publishes the task's status block every few cycles.
struct Status {
    port: Publisher<StatusBlock>,
    every: u64,
    first: bool,
    gauge: f64,
}

impl Status {
    #[inline]
    fn maybe(
        &mut self,
        k: u64,
        tick: u64,
        m: &TaskMetrics,
        gauge: f64,
    ) -> Result<(), TransportError> {
        self.gauge = self.gauge.max(gauge);
        if !k.is_multiple_of(self.every) && !self.first {
            return Ok(());
        }
        self.first = false;
        let (every, g) = (self.every, self.gauge);
        self.port.publish_with(|s| {
            s.header.seq = k / every;
            s.header.step = tick;
            s.header.publish_ns = now_ns();
            s.header.flags = FLAG_VALID;
            s.cycles = m.cycles;
            s.deadline_misses = m.deadline_misses;
            s.skipped = m.skipped;
            s.stale_inputs = m.stale_inputs;
            s.gauge = g;
        })
    }
}

/// Waits (blocking on the wake-up, never spinning) until `ready` holds; `idle` runs
/// whenever a wait times out (a late subscriber gets the history sample only once the
/// publisher updates its connections).
fn wait_for(
    listener: &Listener,
    stop: &AtomicBool,
    what: &str,
    tick: u64,
    mut ready: impl FnMut() -> Result<bool, TransportError>,
    idle: &dyn Fn() -> Result<(), TransportError>,
) -> Result<(), ProcessError> {
    if ready()? {
        return Ok(());
    }
    // The clock is read only after a wait that timed out (50 ms without a notification)
    // or every 16th futile wake-up, not on every wake-up.
    let mut start: Option<Instant> = None;
    let mut last_idle = None;
    let mut futile = 0u32;
    loop {
        if stop.load(Ordering::Relaxed) {
            return Err(ProcessError::Stopped {
                what: what.into(),
                tick,
            });
        }
        let woken = listener.wait(Duration::from_millis(50))?;
        if ready()? {
            return Ok(());
        }
        futile = futile.wrapping_add(woken as u32);
        if woken && !futile.is_multiple_of(16) {
            continue;
        }
        let now = Instant::now();
        let start = *start.get_or_insert(now);
        if !woken || now - *last_idle.get_or_insert(start) >= Duration::from_millis(50) {
            last_idle = Some(now);
            idle()?;
        }
        if now - start > Duration::from_secs(10) {
            return Err(ProcessError::Starved {
                what: what.into(),
                tick,
            });
        }
    }
}

/// Whether `s` holds a sample of tick `w` (receiving at most once, and not at all when
/// it already holds it).
#[inline]
fn at_tick(s: &mut dyn ErasedSubscriber, w: u64) -> Result<bool, TransportError> {
    if s.held_header().is_some_and(|h| h.step == w) {
        return Ok(true);
    }
    s.latest_once()?;
    Ok(s.held_header().is_some_and(|h| h.step == w))
}

/// Whether `s` holds a sample of tick `w` or later.
#[inline]
fn at_least(s: &mut dyn ErasedSubscriber, w: u64) -> Result<bool, TransportError> {
    if s.held_header().is_some_and(|h| h.step >= w) {
        return Ok(true);
    }
    s.latest_once()?;
    Ok(s.held_header().is_some_and(|h| h.step >= w))
}

fn open_inputs(
    env: &ProcessEnv<'_>,
    types: &[crate::block::PortType],
) -> Result<Ports, TransportError> {
    let spec = &env.graph.spec.tasks[env.me];
    let mut subs = Vec::with_capacity(types.len());
    for (e, t) in spec.inputs.iter().zip(types) {
        subs.push((t.open)(env.transport, &e.topic)?);
    }
    Ok(Ports {
        fresh: vec![false; subs.len()],
        slots: vec![Slot::absent(); subs.len()],
        want: vec![None; subs.len()],
        subs,
        lockstep: env.mode == Mode::Lockstep,
    })
}

/// The generic loop of one task process (see the module doc).
pub fn run<T: Task>(task: &mut T, env: &mut ProcessEnv<'_>) -> Result<(), ProcessError> {
    let g = env.graph;
    let me = env.me;
    let spec = &g.spec.tasks[me];
    let types = task.inputs();
    // A drain task reads its rings instead (see `drain`).
    let mut ports = if spec.drain {
        Ports {
            subs: Vec::new(),
            fresh: Vec::new(),
            slots: Vec::new(),
            want: Vec::new(),
            lockstep: false,
        }
    } else {
        open_inputs(env, &types)?
    };
    let mut out = Out::<T::Output> {
        main: env.transport.publisher(&spec.output)?,
        rings: Vec::new(),
    };
    for (c, j) in g.drain_consumers(me) {
        out.rings.push(
            env.transport
                .ring_publisher(&g.ring_name(c, j), g.ring_depth(c, j))?,
        );
    }
    // The drain tasks we feed, by their outputs: how far each has taken our samples.
    let mut drains: Vec<(usize, Box<dyn ErasedSubscriber>)> = Vec::new();
    for (c, _) in g.drain_consumers(me) {
        if !drains.iter().any(|d| d.0 == c) {
            let t = env.output_types[c];
            drains.push((c, (t.open)(env.transport, &g.spec.tasks[c].output)?));
        }
    }
    let mut status = Status {
        port: env.transport.publisher(&format!("status/{}", spec.name))?,
        every: env.status_every.max(1),
        first: true,
        gauge: 0.0,
    };
    let mut block: Box<T::Output> = Box::default();
    let r = if spec.drain {
        drain(task, env, &mut out.main, &mut status, &mut block)
    } else {
        match env.mode {
            Mode::Lockstep => lockstep(
                task,
                env,
                &mut ports,
                &mut out,
                &mut drains,
                &mut status,
                &mut block,
            ),
            Mode::Realtime => realtime(task, env, &mut ports, &mut out, &mut status, &mut block),
        }
    };
    if r.is_ok() && !drains.is_empty() {
        // Nothing lost at the end: let the drain tasks take our last samples before the
        // rings go away with this process.
        let last = g.last_release(me, env.ticks.saturating_sub(1));
        let patience = match env.mode {
            Mode::Lockstep => Duration::from_secs(10),
            Mode::Realtime => Duration::from_secs(1),
        };
        let t0 = Instant::now();
        for (_, s) in drains.iter_mut() {
            while !env.stop.load(Ordering::Relaxed) && t0.elapsed() < patience {
                if at_least(&mut **s, last)? {
                    break;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }
    let stopped = env.stop.load(Ordering::Relaxed);
    // The safe output: downstream tasks see a defined value, not the last command. Not
    // at the end of a lockstep run, whose consumers still wait for the last tick.
    if env.mode == Mode::Realtime || stopped {
        task.safe_output(&mut block);
        let h = block.header_mut();
        h.seq = env.out.published;
        h.step = env.ticks;
        h.source = me as u32;
        h.flags |= FLAG_SAFE_OUTPUT;
        h.publish_ns = now_ns();
        h.sample_ns = h.publish_ns;
        // On the topic only: a drain task records what was computed.
        let _ = out.main.publish(&block);
    }
    task.on_stop();
    if r.is_ok() {
        env.out.completed = !stopped;
    }
    r
}

fn lockstep<T: Task>(
    task: &mut T,
    env: &mut ProcessEnv<'_>,
    ports: &mut Ports,
    out: &mut Out<T::Output>,
    drains: &mut [(usize, Box<dyn ErasedSubscriber>)],
    status: &mut Status,
    block: &mut T::Output,
) -> Result<(), ProcessError> {
    let g = env.graph;
    let me = env.me;
    let tr = env.transport;
    let spec = &g.spec.tasks[me];
    // Wake-ups, derived from the edges: listen on our word; notify the words of the
    // tasks our publication may make ready.
    let listener = tr.listener(&format!("wake/{}", g.wake_name(me, env.shared_wake)))?;
    let mut woken: Vec<String> = Vec::new();
    for c in 0..g.len() {
        if c != me && g.wakers(c).contains(&me) {
            let w = g.wake_name(c, env.shared_wake);
            if !woken.contains(&w) {
                woken.push(w);
            }
        }
    }
    for w in &woken {
        out.main.add_wake(tr.notifier(&format!("wake/{w}"))?);
    }
    // Acks: the consumers we must not overrun, by their outputs' headers.
    let mut acks: Vec<(usize, Box<dyn ErasedSubscriber>)> = Vec::new();
    for &c in &g.acks[me] {
        let t = env.output_types[c];
        acks.push((c, (t.open)(tr, &g.spec.tasks[c].output)?));
    }
    let what = format!(
        "inputs ({})",
        spec.inputs
            .iter()
            .map(|e| e.topic.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
    task.on_start();
    sleep_until_ns(env.epoch_ns);
    let mut batch = CycleBatch::new();
    let period = g.period_ticks[me];
    let tick_s = g.tick_s();
    let period_s = spec.period_ns as f64 * 1e-9;
    let mut t0 = now_ns();
    let mut tick = 0u64;
    let mut k = 0u64;
    let mut prev_want: Vec<Option<u64>> = vec![None; ports.subs.len()];
    let r = (|| -> Result<(), ProcessError> {
        while tick < env.ticks {
            for j in 0..ports.subs.len() {
                ports.want[j] = g.wanted(me, j, tick);
            }
            wait_for(
                &listener,
                env.stop,
                &what,
                tick,
                || {
                    for j in 0..ports.subs.len() {
                        if let Some(w) = ports.want[j] {
                            if !at_tick(&mut *ports.subs[j], w)? {
                                return Ok(false);
                            }
                        }
                    }
                    for (c, s) in acks.iter_mut() {
                        if let Some(w) = g.ack_wanted(me, *c, tick) {
                            if !at_least(&mut **s, w)? {
                                return Ok(false);
                            }
                        }
                    }
                    // A drain task must have taken all but half a ring of our samples
                    // (and be there at all: its rings exist once it has published).
                    for (c, s) in drains.iter_mut() {
                        let w = tick.saturating_sub(g.drain_lag(me, *c));
                        if !at_least(&mut **s, w)? {
                            return Ok(false);
                        }
                    }
                    Ok(true)
                },
                &|| out.main.update_connections(),
            )?;
            let t1 = now_ns();
            for ((fresh, want), prev) in ports.fresh.iter_mut().zip(&ports.want).zip(&mut prev_want)
            {
                // New since the previous release, as in-process: the wanted tick moved.
                *fresh = want.is_some() && want != prev;
                *prev = *want;
            }
            let ctx = StepContext {
                tick,
                k,
                t: tick as f64 * tick_s,
                period_s,
                clock: Clock::Logical,
            };
            task.step(&ctx, &ports.inputs(), block);
            let sample_ns = first_sample_ns(g, me, ports).unwrap_or(t1);
            let t2 = stamp_and_publish(env, me, tick, sample_ns, block, out)?;
            batch.record(&mut env.out.metrics, t1 - t0, t2 - t1, t2 - t0, false);
            env.out
                .timeline
                .record(tick as f64 * tick_s, t1 - t0, false);
            status.maybe(k, tick, &env.out.metrics, task.gauge())?;
            t0 = t2;
            tick += period;
            k += 1;
        }
        Ok(())
    })();
    batch.flush(&mut env.out.metrics);
    r
}

/// A drain task's inputs as the task sees them: each stage's current sample, refilled
/// into `slots` before each step.
fn staged<'a>(
    stages: &'a [Box<dyn ErasedStage>],
    fresh: &[bool],
    slots: &'a mut [Slot<'static>],
) -> Inputs<'a> {
    for ((slot, st), &f) in slots.iter_mut().zip(stages).zip(fresh) {
        // SAFETY: read only through the returned `Inputs`, which borrows the stages, so
        // no stage moves its current sample meanwhile; refilled before every step.
        *slot = unsafe { st.slot().detach() };
        slot.set_fresh(f);
    }
    Inputs::new(slots)
}

/// How long a real-time drain task waits past the run's end for its producers' last
/// samples before it takes what it has.
const DRAIN_GRACE_NS: u64 = 50_000_000;

/// The loop of a drain task ([`crate::graph::TaskSpec::drain`]), in both modes. Once per
/// period (real time: at `epoch + phase + k * period`, lockstep: every period of wall
/// time, at least 1 ms) it moves what arrived in its rings into its stages, then steps
/// the task once per tick, oldest first, on the samples of that tick, for every tick
/// that all of its inputs have passed (a producer of period `p` whose newest sample is
/// of tick `s` publishes nothing before `s + p`). That order does not depend on when
/// the drains happen, so every executor steps the task on the same inputs as the
/// in-process one. A stage three-quarters full, the run's end or a stop takes
/// everything regardless (real time: a stuck producer must not stall the recording).
/// After each drain it publishes its newest output, which tells lockstep producers how
/// far it has come.
fn drain<T: Task>(
    task: &mut T,
    env: &mut ProcessEnv<'_>,
    out: &mut Publisher<T::Output>,
    status: &mut Status,
    block: &mut T::Output,
) -> Result<(), ProcessError> {
    let g = env.graph;
    let me = env.me;
    let spec = &g.spec.tasks[me];
    let types = task.inputs();
    let mut stages: Vec<Box<dyn ErasedStage>> = Vec::with_capacity(types.len());
    for (j, t) in types.iter().enumerate() {
        stages.push((t.open_stage)(
            env.transport,
            &g.ring_name(me, j),
            g.ring_depth(me, j),
        )?);
    }
    let n_in = stages.len();
    let producer_period: Vec<u64> = g.inputs[me]
        .iter()
        .map(|i| g.period_ticks[i.producer])
        .collect();
    // Lockstep: the last tick each input publishes.
    let last_tick: Vec<u64> = g.inputs[me]
        .iter()
        .map(|i| g.last_release(i.producer, env.ticks.saturating_sub(1)))
        .collect();
    // Here: the rings exist (lockstep producers wait for this before their first sample).
    out.publish(block)?;
    task.on_start();
    let realtime = env.mode == Mode::Realtime;
    if realtime {
        if env.out.rt.is_none() {
            env.out.rt = Some(rt::apply(&env.rt));
        }
        env.out.ready_ns = Some(now_ns());
        if let Some(root) = &env.start.gate_root {
            if !env.start.join {
                env.epoch_ns = crate::gate::announce_and_await(root, &spec.name)?;
            }
        }
    } else {
        sleep_until_ns(env.epoch_ns);
    }
    let tick_s = g.tick_s();
    let period_s = spec.period_ns as f64 * 1e-9;
    let poll_ns = if realtime {
        spec.period_ns
    } else {
        spec.period_ns.clamp(1_000_000, 10_000_000)
    };
    let end_ns = env.epoch_ns + env.ticks * g.spec.tick_ns;
    let mut release = if realtime {
        env.epoch_ns + spec.phase_ns
    } else {
        now_ns()
    };
    if env.start.join {
        let now = now_ns();
        while release < now {
            release += poll_ns;
        }
    }
    let mut batch = CycleBatch::new();
    let mut fresh = vec![false; n_in];
    let mut slots = vec![Slot::absent(); n_in];
    let mut rec = vec![NONE; timing_log::width(n_in)];
    let mut k = 0u64;
    let mut drains = 0u64;
    let mut last_progress = Instant::now();
    let mut stepped_any = false;
    let stop = env.stop;
    let r = (|| -> Result<(), ProcessError> {
        loop {
            sleep_until_ns(release);
            let wake = now_ns();
            let stopping = stop.load(Ordering::Relaxed);
            let mut taken = 0;
            for st in stages.iter_mut() {
                taken += st.pull()?;
            }
            if taken > 0 {
                last_progress = Instant::now();
            }
            let finished = if realtime {
                wake >= end_ns + DRAIN_GRACE_NS
            } else {
                stages
                    .iter()
                    .zip(&last_tick)
                    .all(|(st, &l)| st.newest_step().is_some_and(|n| n >= l))
            };
            let force = stopping
                || finished
                || (realtime && stages.iter().any(|st| st.len() * 4 >= st.capacity() * 3));
            // Every tick below `passed` is complete on every input.
            let passed: Option<u64> = stages
                .iter()
                .zip(&producer_period)
                .map(|(st, &p)| st.newest_step().map(|n| n + p))
                .try_fold(u64::MAX, |m, x| x.map(|x| m.min(x)));
            let mut published_now = false;
            while let Some(t) = stages.iter().filter_map(|st| st.front_step()).min() {
                if !force && passed.is_none_or(|w| t >= w) {
                    break;
                }
                for (st, f) in stages.iter_mut().zip(fresh.iter_mut()) {
                    *f = st.front_step() == Some(t);
                    if *f {
                        st.advance();
                    }
                }
                rec.fill(NONE);
                rec[col::K] = k;
                rec[col::RELEASE] = release;
                rec[col::WAKE] = wake;
                rec[col::TICK] = t;
                for (j, st) in stages.iter().enumerate() {
                    if let Some(h) = st.current_header() {
                        rec[col::INPUTS + j] = h.seq;
                    }
                }
                // As everywhere: a step once each input has a sample.
                if stages.iter().all(|st| st.current().is_some()) {
                    let ctx = StepContext {
                        tick: t,
                        k,
                        t: t as f64 * tick_s,
                        period_s,
                        clock: if realtime {
                            Clock::Wall {
                                release_ns: release,
                                wake_ns: wake,
                                epoch_ns: env.epoch_ns,
                            }
                        } else {
                            Clock::Logical
                        },
                    };
                    task.step(&ctx, &staged(&stages, &fresh, &mut slots), block);
                    let now = now_ns();
                    rec[col::STEP] = now;
                    let sample_ns = stages[0].current_header().map_or(now, |h| h.sample_ns);
                    let h = block.header_mut();
                    h.seq = env.out.published;
                    h.step = t;
                    h.source = me as u32;
                    h.sample_ns = sample_ns;
                    block.digest(&mut env.out.digest);
                    env.out.published += 1;
                    rec[col::OUTPUT] = now;
                    published_now = true;
                    stepped_any = true;
                }
                rec[col::DONE] = now_ns();
                if realtime {
                    env.out.log.push(&rec);
                }
                k += 1;
            }
            if published_now || (!stepped_any && drains == 0) {
                let t = now_ns();
                block.header_mut().publish_ns = t;
                out.publish(block)?;
            } else {
                // A producer that subscribed to our output after our last publication
                // gets it (its history) only at a send or an update of our connections:
                // without this, a lockstep producer that opened its subscriber after our
                // first publications waited for us forever, and we for its samples.
                out.update_connections()?;
            }
            env.out.lost_inputs = stages.iter().map(|st| st.lost()).sum();
            let done = now_ns();
            batch.record(
                &mut env.out.metrics,
                wake.saturating_sub(release),
                done - wake,
                done.saturating_sub(release),
                false,
            );
            status.maybe(drains, k, &env.out.metrics, task.gauge())?;
            drains += 1;
            if stopping || finished {
                break;
            }
            if !realtime && last_progress.elapsed() > Duration::from_secs(10) {
                return Err(ProcessError::Starved {
                    what: "samples in the rings".into(),
                    tick: k,
                });
            }
            release += poll_ns;
            if !realtime {
                release = release.max(now_ns());
            }
        }
        Ok(())
    })();
    batch.flush(&mut env.out.metrics);
    r
}

/// The oldest sample time of the plain inputs (the chain's sample), if any.
#[inline]
fn first_sample_ns(g: &Graph, me: usize, ports: &Ports) -> Option<u64> {
    // The oldest data behind this output: the earliest `sample_ns` of the plain inputs
    // (normally all the same instant; one frozen upstream task makes it old, and a
    // consumer that checks the age of its data sees it).
    g.inputs[me]
        .iter()
        .zip(&ports.subs)
        .filter(|(i, _)| !i.delay)
        .filter_map(|(_, s)| s.held_header().map(|h| h.sample_ns))
        .min()
}

/// Stamps the private output block, digests it and publishes a copy; returns the
/// publication time.
#[inline]
fn stamp_and_publish<O: Message>(
    env: &mut ProcessEnv<'_>,
    me: usize,
    tick: u64,
    sample_ns: u64,
    block: &mut O,
    out: &mut Out<O>,
) -> Result<u64, TransportError> {
    let h = block.header_mut();
    h.seq = env.out.published;
    h.step = tick;
    h.source = me as u32;
    h.sample_ns = sample_ns;
    block.digest(&mut env.out.digest);
    let t = now_ns();
    block.header_mut().publish_ns = t;
    out.send(block)?;
    env.out.published += 1;
    env.out.latency.record_between(sample_ns, t);
    Ok(t)
}

fn realtime<T: Task>(
    task: &mut T,
    env: &mut ProcessEnv<'_>,
    ports: &mut Ports,
    out: &mut Out<T::Output>,
    status: &mut Status,
    block: &mut T::Output,
) -> Result<(), ProcessError> {
    let g = env.graph;
    let me = env.me;
    let spec = &g.spec.tasks[me];
    let mut state_port: Option<Publisher<StateBlob>> = None;
    {
        let mut probe = Box::<StateBlob>::default();
        if task.save(&mut probe) {
            state_port = Some(env.transport.publisher(&format!("state/{}", spec.name))?);
        }
    }
    if let Some(s) = env.start.resume.take() {
        task.restore(&s).map_err(ProcessError::Restore)?;
        env.out.published = s.header.seq + 1;
    }
    if env.start.join || env.out.published > 0 {
        env.out.log.set_restarted();
    }
    let mut injector = env
        .inject
        .iter()
        .find(|m| m.is_active() && m.applies_to(&spec.name))
        .map(|m| Injector::new(m, me, true));
    let depth = injector.as_ref().map_or(0, |i| i.transport_delay());
    let mut in_flight: std::collections::VecDeque<T::Output> =
        std::collections::VecDeque::with_capacity(depth + 1);
    task.on_start();
    if !env.start.slow_start.is_zero() {
        std::thread::sleep(env.start.slow_start);
    }
    // Real-time treatment only now that the ports are open: the start-up ran under
    // SCHED_OTHER and cannot hold off a running graph's tasks.
    if env.out.rt.is_none() {
        env.out.rt = Some(rt::apply(&env.rt));
    }
    env.out.ready_ns = Some(now_ns());
    let cycle = spec.cycle();
    let mut timer = if env.start.join {
        CycleTimer::new_from_now(env.epoch_ns, cycle)
    } else {
        if let Some(root) = &env.start.gate_root {
            env.epoch_ns = crate::gate::announce_and_await(root, &spec.name)?;
        }
        CycleTimer::new(env.epoch_ns, cycle)
    };
    let end_ns = env.epoch_ns + env.ticks * g.spec.tick_ns;
    let period = g.period_ticks[me];
    let tick_s = g.tick_s();
    let period_s = spec.period_ns as f64 * 1e-9;
    let n_in = ports.subs.len();
    let mut last_seq = vec![u64::MAX; n_in];
    let mut rec = vec![NONE; timing_log::width(n_in)];
    let mut state = Box::<StateBlob>::default();
    let stop = env.stop;
    let r = (|| -> Result<(), ProcessError> {
        loop {
            if stop.load(Ordering::Relaxed) {
                break;
            }
            let rel: Release = timer.wait_next();
            if rel.release_ns >= end_ns || stop.load(Ordering::Relaxed) {
                break;
            }
            let tick = rel.k * period;
            rec.fill(NONE);
            rec[col::K] = rel.k;
            rec[col::RELEASE] = rel.release_ns;
            rec[col::WAKE] = rel.wake_ns;
            rec[col::TICK] = tick;
            let mut stale = false;
            let mut absent = false;
            for j in 0..n_in {
                let fresh = ports.subs[j].latest()?;
                ports.fresh[j] = fresh;
                match ports.subs[j].held_header() {
                    Some(h) => {
                        rec[col::INPUTS + j] = h.seq;
                        if fresh {
                            if last_seq[j] != u64::MAX {
                                env.out.lost_inputs += h.seq.saturating_sub(last_seq[j] + 1);
                            }
                            last_seq[j] = h.seq;
                            env.out.pickup.record_between(h.publish_ns, rel.wake_ns);
                        } else {
                            // Nothing new: stale, unless the producer is slower and its
                            // sample is less than one of its periods behind.
                            let p = g.inputs[me][j].producer;
                            let pp = g.period_ticks[p];
                            stale |= pp <= period || h.step + pp < g.last_release(p, tick);
                        }
                    }
                    None => {
                        if g.inputs[me][j].delay {
                            stale |= rel.k > 0;
                        } else {
                            absent = true;
                        }
                    }
                }
            }
            let mut step_ns = 0u64;
            if absent {
                timer.metrics_mut().record_stale();
            } else {
                if stale {
                    timer.metrics_mut().record_stale();
                }
                let ctx = StepContext {
                    tick,
                    k: rel.k,
                    t: tick as f64 * tick_s,
                    period_s,
                    clock: Clock::Wall {
                        release_ns: rel.release_ns,
                        wake_ns: rel.wake_ns,
                        epoch_ns: env.epoch_ns,
                    },
                };
                let sample_ns = first_sample_ns(g, me, ports).unwrap_or(rel.release_ns);
                let s0 = now_ns();
                task.step(&ctx, &ports.inputs(), block);
                let s1 = now_ns();
                step_ns = s1 - s0;
                rec[col::STEP] = s1;
                if block.header().flags & FLAG_NUMERIC_ERROR != 0 && env.out.faults.len() < 100 {
                    env.out
                        .faults
                        .push((block.header().t, task.fault_note().to_string()));
                }
                match injector.as_mut() {
                    None => {
                        rec[col::OUTPUT] = stamp_and_publish(env, me, tick, sample_ns, block, out)?;
                    }
                    Some(inj) => {
                        let d = inj.decide();
                        env.out.injected = inj.hits;
                        let h = block.header_mut();
                        h.step = tick;
                        h.source = me as u32;
                        h.sample_ns = sample_ns;
                        in_flight.push_back(*block);
                        if d.freeze_cycles > 0 {
                            sleep_until_ns(now_ns() + d.freeze_cycles as u64 * spec.period_ns);
                        }
                        if d.delay_ns > 0 {
                            sleep_until_ns(now_ns() + d.delay_ns);
                        }
                        if in_flight.len() > depth {
                            let mut b = in_flight.pop_front().expect("non-empty");
                            if !d.dropped {
                                b.header_mut().seq = env.out.published;
                                b.digest(&mut env.out.digest);
                                let t = now_ns();
                                b.header_mut().publish_ns = t;
                                out.send(&b)?;
                                env.out.published += 1;
                                env.out.latency.record_between(b.header().sample_ns, t);
                                rec[col::OUTPUT] = t;
                            }
                        }
                    }
                }
                if let Some(p) = state_port.as_mut() {
                    if task.save(&mut state) {
                        state.header.seq = env.out.published.saturating_sub(1);
                        state.header.step = tick;
                        state.header.publish_ns = now_ns();
                        p.publish(&state)?;
                    }
                }
            }
            rec[col::DONE] = now_ns();
            env.out.log.push(&rec);
            let c = timer.complete(&rel);
            env.out.overhead.record(c.exec_ns.saturating_sub(step_ns));
            let t = rel.release_ns.saturating_sub(env.epoch_ns) as f64 * 1e-9;
            env.out
                .timeline
                .record(t, rel.wake_ns - rel.release_ns, c.missed);
            status.maybe(rel.k, tick, timer.metrics(), task.gauge())?;
            if c.abort {
                return Err(ProcessError::Abort(rel.k));
            }
        }
        Ok(())
    })();
    env.out.metrics = timer.take_metrics();
    r
}
