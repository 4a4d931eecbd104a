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
//!
//! One concept per file: the environment, the errors and [`run`], which opens the ports and
//! picks the loop, here; what a loop collects (`collected.rs`: [`Collected`],
//! [`Timeline`]); reading inputs (`inputs.rs`); the output, its stamping and the status
//! block (`output.rs`); and the three loops, `lockstep.rs`, `realtime.rs` and `drain.rs`
//! (the loop of a drain task, in both modes).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::block::{Message, StateBlob, FLAG_SAFE_OUTPUT};
use crate::clock::now_ns;
use crate::exec::inject::Injection;
use crate::exec::ports::ErasedSubscriber;
use crate::graph::Graph;
use crate::rt::RtRequest;
use crate::task::Task;
use crate::transport::{Transport, TransportError};

mod collected;
mod cpu;
mod drain;
mod inputs;
mod lockstep;
mod output;
mod realtime;

pub use collected::{Collected, Timeline};
use drain::drain;
use inputs::{at_least, open_inputs, Ports};
use lockstep::lockstep;
use output::{Out, Status};
use realtime::realtime;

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
    /// Across hosts: the host's bridge sends our output; publish every sample into its
    /// ring too ([`Graph::bridge_ring_name`]) and notify it after the ring's publication
    /// (lockstep: [`crate::net::lockstep::BRIDGE_WAKE`]; real time:
    /// [`crate::net::bridge::DOORBELL`]).
    pub bridged: bool,
    /// Publish the status block every this many cycles.
    pub status_every: u64,
    /// Real time: read the thread's CPU counters around one cycle in this many (0: off).
    pub cpu_sample_every: u64,
    /// What the loop collected.
    pub out: Collected,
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
    if env.bridged {
        let mut ring = env.transport.ring_publisher(
            &Graph::bridge_ring_name(&spec.output),
            g.bridge_ring_depth(me),
        )?;
        // Ring the bridge's doorbell once the block is in its ring (one word for both
        // modes): in real time the bridge then sends it at once rather than at its next
        // cycle; in lockstep it is the bridge's wake-up (notified by the topic's
        // publisher, the bridge could wake to an empty ring and sleep to its timeout).
        ring.add_wake(env.transport.notifier(crate::net::bridge::DOORBELL)?);
        out.rings.push(ring);
    }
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
