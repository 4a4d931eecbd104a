//! An application: a binary that registers its task types and its graph ([`App`]), and
//! gets from the runtime the in-process run, the task processes of a launch (lockstep
//! and real time) and replay.
//!
//! ```
//! use flotilla_runtime::app::{App, BuildEnv, RunOptions};
//! use flotilla_runtime::block::{PortType, Tick};
//! use flotilla_runtime::graph::{Edge, GraphSpec, TaskSpec};
//! use flotilla_runtime::task::{boxed, AnyTask, Inputs, StepContext, Task};
//!
//! /// Counts its releases.
//! struct Counter(u64);
//! impl Task for Counter {
//!     type Output = Tick;
//!     fn inputs(&self) -> Vec<PortType> { vec![] }
//!     fn step(&mut self, ctx: &StepContext, _: &Inputs<'_>, out: &mut Tick) {
//!         self.0 += 1;
//!         out.header.t = ctx.t;
//!     }
//! }
//! /// Remembers the tick of the counter's sample it read.
//! struct Reader(u64);
//! impl Task for Reader {
//!     type Output = Tick;
//!     fn inputs(&self) -> Vec<PortType> { vec![PortType::of::<Tick>()] }
//!     fn step(&mut self, _: &StepContext, i: &Inputs<'_>, _: &mut Tick) {
//!         self.0 = i.get::<Tick>(0).map_or(u64::MAX, |b| b.header.step);
//!     }
//! }
//!
//! struct Demo;
//! impl App for Demo {
//!     type Config = f64; // the run's duration
//!     fn graph(_: &f64) -> GraphSpec {
//!         let task = |name: &str, period_ns, inputs: Vec<Edge>| TaskSpec {
//!             name: name.into(), kind: name.into(), index: 0, period_ns, phase_ns: 0,
//!             deadline_ns: 0, policy: Default::default(), cpu: None, priority: None,
//!             inputs, output: name.into(), drain: false, host: "local".into(), trigger: None,
//!             auto_cpu: false, auto_priority: false,
//!         };
//!         GraphSpec { tick_ns: 1_000_000, tasks: vec![
//!             task("counter", 1_000_000, vec![]),
//!             task("reader", 4_000_000, vec![Edge::on("counter")]),
//!         ], hosts: vec![]}
//!     }
//!     fn build(_: &f64, spec: &TaskSpec, _: &BuildEnv) -> Result<Box<dyn AnyTask>, String> {
//!         Ok(match spec.kind.as_str() {
//!             "counter" => boxed(Counter(0)),
//!             _ => boxed(Reader(0)),
//!         })
//!     }
//!     fn run_options(d: &f64) -> RunOptions { RunOptions::new(*d) }
//! }
//!
//! let run = flotilla_runtime::app::run_inprocess::<Demo>(&0.01, &BuildEnv::default()).unwrap();
//! assert_eq!(run.outcome.steps, vec![10, 3]); // 1 kHz and 250 Hz over 10 ms
//! let reader = run.tasks[1].as_any().downcast_ref::<Reader>().unwrap();
//! assert_eq!(reader.0, 8); // the counter's release of tick 8, read at tick 8
//! ```

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::block::{PortType, StateBlob};
use crate::cycle::MissPolicy;
use crate::exec::inject::Injection;
use crate::exec::inprocess::{self, Outcome};
use crate::exec::process::{Collected, Mode, ProcessEnv, ProcessError, Start, Timeline};
use crate::graph::{Graph, GraphError, GraphSpec, TaskSpec};
use crate::launch::Verdict;
use crate::metrics::TaskMetricsWire;
use crate::rt::{RtOutcome, RtRequest};
use crate::run::RunId;
use crate::task::AnyTask;
use crate::transport::{Transport, TransportOptions, Wake};

/// What a task's factory is told about the run it is built for.
#[derive(Debug, Clone, Default)]
pub struct BuildEnv {
    /// The run folder, for tasks of the application that write files (a recorder).
    pub out: Option<PathBuf>,
    /// The executor: `None` in-process (and in replay), else the process graph's mode.
    pub mode: Option<Mode>,
}

/// Run-wide options an application derives from its configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOptions {
    /// Length of the run (s).
    pub duration_s: f64,
    /// mlockall in every task.
    pub mlockall: bool,
    /// Timer slack of every task (ns).
    pub timer_slack_ns: Option<u64>,
    /// Real time: seconds of timing log per task, for replay (0: off).
    pub timing_log_s: f64,
    /// Lockstep: pin every task to this cpu (`None`: each its own).
    pub lockstep_cpu: Option<usize>,
    /// Lockstep: SCHED_FIFO priorities in data-flow order below this (0: the tasks' own).
    pub lockstep_priority: i32,
    /// Lockstep wake-ups.
    pub wake: Wake,
    /// Timing faults: models for the tasks they name (the first that names a task).
    pub inject: Vec<Injection>,
    /// Fault injection: this task sleeps this long before it is ready.
    pub slow_start: Option<(String, u64)>,
    /// Status blocks every this many cycles.
    pub status_every: u64,
    /// Real time: a task silent for this many of its own cycles (at least two status
    /// intervals) is an outage of the report, long before the watchdog (0: off).
    pub outage_cycles: u64,
    /// Real time: the thread's CPU counters are read around one cycle in this many
    /// (`cpu_cycle`, `cpu_overhead`, `run_delay` of the result; 0: off). Each read is a
    /// system call of about 2 us here, made outside the cycle's timed part.
    pub cpu_sample_every: u64,
    /// Real time: the automatic placement and the schedulability check before start
    /// ([`crate::placement`]).
    pub placement: crate::placement::PlacementOptions,
}

impl RunOptions {
    /// Defaults for a run of `duration_s`: no mlockall, no timing log, lockstep on cpu 0
    /// with priorities from 80, futex wake-ups, no faults.
    pub fn new(duration_s: f64) -> RunOptions {
        RunOptions {
            duration_s,
            mlockall: false,
            timer_slack_ns: Some(1),
            timing_log_s: 0.0,
            lockstep_cpu: Some(0),
            lockstep_priority: 80,
            wake: Wake::Futex,
            inject: Vec::new(),
            slow_start: None,
            status_every: 10,
            outage_cycles: 60,
            cpu_sample_every: 16,
            placement: Default::default(),
        }
    }
}

/// An application of the runtime: its configuration, its graph and its task types.
pub trait App: 'static {
    /// The configuration (written by the launcher as JSON for its task processes).
    type Config: Serialize + DeserializeOwned + Clone;
    /// The graph of a configuration.
    fn graph(cfg: &Self::Config) -> GraphSpec;
    /// Builds the task `spec` describes (by its `kind` and `index`).
    fn build(
        cfg: &Self::Config,
        spec: &TaskSpec,
        env: &BuildEnv,
    ) -> Result<Box<dyn AnyTask>, String>;
    /// Run-wide options.
    fn run_options(cfg: &Self::Config) -> RunOptions;

    /// Checks a configuration beyond what its type holds (ranges, sizes, a memory
    /// budget). [`build`] calls it first, so a launch, every task process and replay
    /// refuse a run folder's `config.resolved.json` exactly as a user's file. The error is
    /// one line naming the field, the value and what is allowed. By default: accepted.
    fn validate(cfg: &Self::Config) -> Result<(), String> {
        let _ = cfg;
        Ok(())
    }

    /// The application's verdict on a launch whose tasks all ran to the end: `Some` with
    /// [`crate::launch::Ending::ConstraintViolated`] or
    /// [`crate::launch::Ending::NumericFault`] when the results show
    /// the loop failed although every process did its job (e.g. a constraint of the
    /// controlled system broken). `names` and `results` are in graph order. By default:
    /// no verdict (the run completed).
    fn judge(
        cfg: &Self::Config,
        names: &[String],
        results: &[Option<TaskResult>],
    ) -> Option<Verdict> {
        let _ = (cfg, names, results);
        None
    }
    /// The application's verdict on each part of the controlled system (e.g. each vessel
    /// of a fleet), for a multi-host run to judge the parts whose hosts stayed on their
    /// own (`launch --hosts`: a lost vessel host loses its vessel, the others keep their
    /// verdict). `results` holds `None` for a task whose host wrote nothing. By default:
    /// no parts.
    fn judge_parts(
        cfg: &Self::Config,
        names: &[String],
        results: &[Option<TaskResult>],
    ) -> Vec<crate::launch::PartVerdict> {
        let _ = (cfg, names, results);
        Vec::new()
    }
}

/// Why an application's run could not be made.
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    /// The graph was refused.
    #[error(transparent)]
    Graph(#[from] GraphError),
    /// The configuration was refused ([`App::validate`]).
    #[error("{0}")]
    Config(String),
    /// A task process was not started by its run's launcher.
    #[error("task {task}: the run belongs to the launcher with pid {launcher}, and this process's parent is pid {parent}: a task joins only a run whose launcher started it")]
    Foreign {
        /// The task it would have been.
        task: String,
        /// The run's launcher (from its prefix).
        launcher: u32,
        /// This process's parent.
        parent: u32,
    },
    /// A task could not be built.
    #[error("graph: task {task:?}: {msg}")]
    Build {
        /// Task.
        task: String,
        /// Why.
        msg: String,
    },
    /// A file could not be read or written.
    #[error("{what} {path}: {source}")]
    Io {
        /// What was done.
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A file holds something else.
    #[error("{path}: {msg}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// The task's loop failed.
    #[error(transparent)]
    Process(#[from] ProcessError),
    /// A port could not be opened.
    #[error(transparent)]
    Transport(#[from] crate::transport::TransportError),
}

/// Builds every task of `cfg`'s graph and validates the graph with their port types:
/// nothing has started when this refuses.
pub fn build<A: App>(
    cfg: &A::Config,
    env: &BuildEnv,
) -> Result<(Graph, Vec<Box<dyn AnyTask>>), AppError> {
    A::validate(cfg).map_err(AppError::Config)?;
    let spec = A::graph(cfg);
    let structure = Graph::structure(spec.clone())?;
    let mut tasks = Vec::with_capacity(spec.tasks.len());
    for t in &structure.spec.tasks {
        tasks.push(A::build(cfg, t, env).map_err(|msg| AppError::Build {
            task: t.name.clone(),
            msg,
        })?);
    }
    let ports: Vec<(Vec<PortType>, PortType)> = tasks
        .iter()
        .map(|t| (t.input_types(), t.output_type()))
        .collect();
    let graph = Graph::new(spec, &ports)?;
    Ok((graph, tasks))
}

/// An in-process run: the outcome and the tasks afterwards (for the application to read
/// its results from, with `as_any().downcast_ref`).
pub struct InProcessRun {
    /// The graph.
    pub graph: Graph,
    /// What the run did.
    pub outcome: Outcome,
    /// The tasks, in graph order.
    pub tasks: Vec<Box<dyn AnyTask>>,
}

/// Runs `cfg` in-process (the oracle).
pub fn run_inprocess<A: App>(cfg: &A::Config, env: &BuildEnv) -> Result<InProcessRun, AppError> {
    let (graph, mut tasks) = build::<A>(cfg, env)?;
    let o = A::run_options(cfg);
    let ticks = graph.ticks(o.duration_s);
    let outcome = inprocess::run(&graph, &mut tasks, ticks, &o.inject);
    Ok(InProcessRun {
        graph,
        outcome,
        tasks,
    })
}

/// What a task process reports to the launcher (`<out>/tasks/<name>.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TaskResult {
    /// Task name.
    pub name: String,
    /// Task type.
    pub kind: String,
    /// Instance index within its kind.
    pub index: usize,
    /// Process id.
    pub pid: u32,
    /// CPU asked for.
    pub cpu: Option<usize>,
    /// SCHED_FIFO priority asked for.
    pub priority: Option<i32>,
    /// Miss policy.
    pub policy: MissPolicy,
    /// Period (ns).
    pub period_ns: u64,
    /// Phase (ns).
    pub phase_ns: u64,
    /// What the real-time setup obtained.
    pub rt: RtOutcome,
    /// Timing counters and histograms (lockstep: `jitter` holds the wait for inputs).
    pub metrics: TaskMetricsWire,
    /// Misses and jitter over time.
    pub timeline: Timeline,
    /// The task ran to the end of the run.
    pub completed: bool,
    /// Why the task stopped early, if it did.
    pub error: Option<String>,
    /// Input samples never seen: gaps in the sequence numbers of the blocks it read.
    pub lost_inputs: u64,
    /// Numeric faults: (time s, what happened); the task held its safe output.
    pub faults: Vec<(f64, String)>,
    /// The task was a restart that resumed from a saved state.
    pub resumed: bool,
    /// Real time: execution time minus the task's own step, encoded histogram.
    pub overhead: String,
    /// The output's sample-to-publication latency, encoded histogram.
    pub latency: String,
    /// Fresh inputs' publication to this task's wake-up, encoded histogram.
    pub pickup: String,
    /// Seconds from the epoch to the end of the task's loop.
    pub loop_s: f64,
    /// Real time: seconds from the epoch to the moment the task was ready; `None` in
    /// lockstep or if it never got there.
    #[serde(default)]
    pub ready_s: Option<f64>,
    /// Outputs published.
    pub published: u64,
    /// Releases stalled or outputs dropped by the injection.
    pub injected: u64,
    /// The digest of its published outputs (in-process equal, [`crate::block::combine`]).
    pub digest: u64,
    /// What the task itself reports ([`crate::task::Task::report`]).
    pub extras: Option<serde_json::Value>,
    /// CPU time the task's process ran over its whole life, start-up included (ns, the
    /// scheduler's count, [`crate::procfs::self_cpu_ns`]), read after its loop; `None`
    /// where the kernel does not give it (and in results written before it existed).
    #[serde(default)]
    pub cpu_ns: Option<u64>,
    /// Real time: the loop thread's CPU time from ready to the end of its loop (ns, the
    /// scheduler's count); `None` where not read.
    #[serde(default)]
    pub loop_cpu_ns: Option<u64>,
    /// Real time: page faults (minor and major) the loop's thread took from ready to the
    /// end of its loop; `None` where not read.
    #[serde(default)]
    pub loop_page_faults: Option<u64>,
    /// Real time, sampled cycles: the thread's CPU time per cycle, the kernel's sleep and
    /// wake-up paths included, encoded histogram (ns; empty when not sampled).
    #[serde(default)]
    pub cpu_cycle: String,
    /// Sampled cycles that ran in one piece: their CPU time minus the step's, encoded
    /// histogram (ns).
    #[serde(default)]
    pub cpu_overhead: String,
    /// Sampled cycles: time runnable but waiting for a cpu, encoded histogram (ns).
    #[serde(default)]
    pub run_delay: String,
    /// Cycles sampled for the three histograms above.
    #[serde(default)]
    pub cpu_samples: u64,
    /// Of them, cycles taken off the cpu at least once between wake-up and end.
    #[serde(default)]
    pub cpu_preempted: u64,
}

/// Path of a task's result file.
pub fn result_path(out: &Path, name: &str) -> PathBuf {
    out.join("tasks").join(format!("{name}.json"))
}

/// Arguments of a task process (set by the launcher, not meant to be typed).
#[derive(Debug, Clone, clap::Args)]
pub struct TaskArgs {
    /// Task name.
    #[arg(long)]
    pub name: String,
    /// Resolved configuration (JSON written by the launcher).
    #[arg(long)]
    pub config: PathBuf,
    /// iceoryx2 prefix of the run; the launcher hands it over in the environment
    /// ([`crate::run::RUN_PREFIX_ENV`]), not on the command line.
    #[arg(long, env = "FLOTILLA_RUN_PREFIX", hide_env_values = true)]
    pub prefix: String,
    /// Root folder of the run (environment: [`crate::run::RUN_ROOT_ENV`]).
    #[arg(long, env = "FLOTILLA_RUN_ROOT", hide_env_values = true)]
    pub root: PathBuf,
    /// Common epoch T0 (CLOCK_MONOTONIC ns).
    #[arg(long)]
    pub epoch_ns: u64,
    /// Stepping mode.
    #[arg(long, value_enum)]
    pub mode: Mode,
    /// Run folder; the result goes to `<out>/tasks/<name>.json`.
    #[arg(long)]
    pub out: PathBuf,
    /// Real time: once ready, announce it and wait for the epoch on stdin.
    #[arg(long)]
    pub start_gate: bool,
    /// A restart: join the running graph at the next release instead of the epoch.
    #[arg(long)]
    pub join: bool,
    /// A restart: resume from this saved state.
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Across hosts: this host's bridge sends the task's output, so it also publishes
    /// every sample into the bridge's ring ([`crate::graph::Graph::bridge_ring_name`]) and
    /// notifies the bridge (lockstep: [`crate::net::lockstep::BRIDGE_WAKE`]; real time:
    /// [`crate::net::bridge::DOORBELL`]).
    #[arg(long, hide = true)]
    pub bridged: bool,
    /// Real time: the cpu the launcher's placement chose ([`crate::placement`]).
    #[arg(long, hide = true)]
    pub place_cpu: Option<usize>,
    /// Real time: the SCHED_FIFO priority the launcher's placement chose.
    #[arg(long, hide = true)]
    pub place_priority: Option<i32>,
}

/// The SCHED_FIFO priority of a lockstep run's drain tasks on their own cpu, off the
/// chain's: the lowest, above every SCHED_OTHER thread. A drain task the chain waits
/// for (a producer stays at most half a ring ahead of it) must not be starved there by
/// whatever else runs on that cpu: at SCHED_OTHER beside other builds it got 5 % of the
/// cpu in slices tens of milliseconds apart, and the chain stood idle about 8 % of the
/// loop, woken by its tickers (issue 17, goal 6). It sleeps between its pulls and takes
/// a few microseconds per tick.
pub const LOCKSTEP_DRAIN_PRIORITY: i32 = 1;

/// The real-time requests of every task in `mode`: lockstep pins them to
/// `lockstep_cpu` and gives them data-flow priorities ([`Graph::lockstep_priorities`]),
/// and pins its drain tasks to another cpu, off the chain's
/// ([`crate::placement::lockstep`]), at [`LOCKSTEP_DRAIN_PRIORITY`] (when the chain has
/// data-flow priorities and a drain task none of its own).
pub fn rt_requests(graph: &Graph, o: &RunOptions, mode: Mode) -> Vec<RtRequest> {
    let prio = graph.lockstep_priorities(o.lockstep_priority);
    let drain_cpu = match mode {
        Mode::Lockstep => crate::placement::lockstep::drain_cpu(o.lockstep_cpu),
        Mode::Realtime => None,
    };
    graph
        .spec
        .tasks
        .iter()
        .enumerate()
        .map(|(i, t)| {
            // A drain task is off the real-time path: its memory (rings of a few seconds)
            // is not locked, and in lockstep it runs on its own cpu. Lockstep has no
            // deadline a page fault could miss: no task locks its memory there (locking
            // a 200-MB executable's pages costs each process at start-up).
            let lock = o.mlockall && !t.drain && mode != Mode::Lockstep;
            let mut r = t.rt(lock, o.timer_slack_ns);
            if mode == Mode::Lockstep && !t.drain {
                if let Some(c) = o.lockstep_cpu {
                    r.cpu = Some(c);
                }
                if o.lockstep_priority != 0 {
                    r.priority = Some(prio[i]);
                }
            }
            if mode == Mode::Lockstep && t.drain && r.cpu.is_none() {
                r.cpu = drain_cpu;
                if drain_cpu.is_some() && o.lockstep_priority != 0 && r.priority.is_none() {
                    r.priority = Some(LOCKSTEP_DRAIN_PRIORITY);
                }
            }
            r
        })
        .collect()
}

/// The transport limits of a graph's processes, derived from its edges: a publisher
/// scans every subscriber slot on each loan and send, a notifier every listener slot.
pub fn transport_options(graph: &Graph, o: &RunOptions, mode: Mode) -> TransportOptions {
    let mut t = TransportOptions::default();
    let n = graph.len();
    t.max_nodes = t.max_nodes.max(2 * n + 8);
    if mode == Mode::Lockstep {
        let readers = (0..n)
            .map(|p| {
                let drains = graph.drain_consumers(p).len();
                // A drain task's output is read by the producers that wait for it.
                let waiters = if graph.spec.tasks[p].drain {
                    graph.inputs[p].len()
                } else {
                    0
                };
                graph.consumers(p).len() - drains
                    + waiters
                    + graph.acks().iter().filter(|a| a.contains(&p)).count()
            })
            .max()
            .unwrap_or(0);
        t.max_subscribers = readers + 2;
        let shared = o.wake == Wake::Futex;
        let mut listeners = std::collections::BTreeMap::<String, usize>::new();
        for i in 0..n {
            *listeners.entry(graph.wake_name(i, shared)).or_default() += 1;
        }
        t.max_listeners = listeners.values().copied().max().unwrap_or(1) + 1;
        t.max_notifiers = n + 2;
    }
    if mode == Mode::Realtime {
        // A latest-value block is read by its consumers in the graph, the launcher (status
        // and state blocks) and a host's bridge; one slot more for a replacement whose
        // predecessor's port is not yet removed. A drain task's rings size themselves.
        let readers = (0..n)
            .map(|p| graph.consumers(p).len() - graph.drain_consumers(p).len())
            .max()
            .unwrap_or(0);
        t.max_subscribers = readers + REAL_TIME_EXTRA_READERS;
    }
    t.wake = o.wake;
    t
}

/// Subscriber slots a real-time service has beyond its graph consumers: the launcher, a
/// host's bridge and a replacement's.
pub const REAL_TIME_EXTRA_READERS: usize = 3;

/// The largest configuration file read ([`read_config`], and an application's own
/// loader should use it too): 1 MiB. A larger file (or `/dev/zero`) is refused.
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// The largest task result read (`<out>/tasks/<name>.json`): 256 MiB.
pub const MAX_RESULT_BYTES: u64 = 256 << 20;

/// Reads at most `max` bytes of `path`; a longer file is refused (an I/O error of kind
/// `FileTooLarge` whose message gives the limit), without reading more than `max + 1`
/// bytes.
pub fn read_at_most(path: &Path, max: u64) -> std::io::Result<Vec<u8>> {
    use std::io::Read;
    let f = std::fs::File::open(path)?;
    let mut buf = Vec::new();
    f.take(max + 1).read_to_end(&mut buf)?;
    if buf.len() as u64 > max {
        return Err(std::io::Error::new(
            std::io::ErrorKind::FileTooLarge,
            format!("larger than {max} bytes (the most a file of this kind may hold)"),
        ));
    }
    Ok(buf)
}

/// Loads a run's resolved configuration (JSON), at most [`MAX_CONFIG_BYTES`]. It is not
/// validated here: [`build`] does that ([`App::validate`]).
pub fn read_config<C: DeserializeOwned>(path: &Path) -> Result<C, AppError> {
    read_json(path, MAX_CONFIG_BYTES)
}

/// Reads a JSON file of at most `max` bytes.
pub fn read_json<C: DeserializeOwned>(path: &Path, max: u64) -> Result<C, AppError> {
    let text = read_at_most(path, max).map_err(|source| AppError::Io {
        what: "cannot read",
        path: path.into(),
        source,
    })?;
    serde_json::from_slice(&text).map_err(|e| AppError::Format {
        path: path.into(),
        msg: format!("not a configuration of this build: {}", cut(&e.to_string())),
    })
}

/// Longest value quoted whole in an error message (characters); longer ones are cut.
pub const MAX_QUOTED_CHARS: usize = 200;

/// `s` cut to [`MAX_QUOTED_CHARS`] characters (with the length it had), so that a hostile
/// value never fills a one-line error.
pub fn cut(s: &str) -> String {
    let n = s.chars().count();
    if n <= MAX_QUOTED_CHARS {
        s.to_string()
    } else {
        let head: String = s.chars().take(MAX_QUOTED_CHARS).collect();
        format!("{head}... ({n} characters in all)")
    }
}

/// A task process: builds the graph, runs the task named in `args` with the generic loop
/// and writes its result (also when the loop failed: the error is in it).
pub fn task_main<A: App>(args: &TaskArgs, stop: &'static AtomicBool) -> Result<(), AppError> {
    // A task joins only the run of the launcher that started it (its pid is in the
    // prefix): a task started by hand with a run's prefix is refused before it opens a
    // port or writes a file.
    if let Some(launcher) = RunId::from_parts(args.prefix.clone(), args.root.clone()).launcher_pid()
    {
        // SAFETY: getppid has no preconditions and cannot fail.
        let parent = unsafe { libc::getppid() } as u32;
        if parent != launcher {
            return Err(AppError::Foreign {
                task: args.name.clone(),
                launcher,
                parent,
            });
        }
    }
    crate::transport::quiet_iceoryx2_logs();
    let cfg: A::Config = read_config(&args.config)?;
    let env = BuildEnv {
        out: Some(args.out.clone()),
        mode: Some(args.mode),
    };
    let (graph, mut tasks) = build::<A>(&cfg, &env)?;
    let me = graph.find(&args.name).ok_or_else(|| AppError::Build {
        task: args.name.clone(),
        msg: "no task of this name in the graph".into(),
    })?;
    let o = A::run_options(&cfg);
    let mut rts = rt_requests(&graph, &o, args.mode);
    if args.mode == Mode::Realtime {
        // What the launcher's placement chose where the graph left it open.
        rts[me].cpu = args.place_cpu.or(rts[me].cpu);
        rts[me].priority = args.place_priority.or(rts[me].priority);
    }
    let spec = graph.spec.tasks[me].clone();
    let out_types: Vec<PortType> = tasks.iter().map(|t| t.output_type()).collect();
    let mut task = tasks.swap_remove(me);
    drop(tasks);
    // Lockstep tasks become real-time at once (their ticker threads inherit the cpu).
    let rt_now = (args.mode == Mode::Lockstep).then(|| crate::rt::apply(&rts[me]));
    let resume = match &args.resume {
        None => None,
        Some(p) => {
            let bytes = std::fs::read(p).map_err(|source| AppError::Io {
                what: "cannot read saved state",
                path: p.clone(),
                source,
            })?;
            Some(
                StateBlob::from_file_bytes(&bytes).ok_or_else(|| AppError::Format {
                    path: p.clone(),
                    msg: "not a saved state of this build".into(),
                })?,
            )
        }
    };
    let resumed = resume.is_some();
    // A drain task logs one record per tick it is stepped at: at most its fastest
    // producer's rate.
    let period_s = if spec.drain {
        graph.inputs[me]
            .iter()
            .map(|i| graph.spec.tasks[i.producer].period_ns)
            .min()
            .unwrap_or(spec.period_ns) as f64
            * 1e-9
    } else {
        spec.period_ns as f64 * 1e-9
    };
    let log_records = if args.mode == Mode::Realtime && o.timing_log_s > 0.0 {
        (o.timing_log_s.min(o.duration_s) / period_s).ceil() as usize + 2
    } else {
        0
    };
    let run = RunId::from_parts(args.prefix.clone(), args.root.clone());
    let mut collected = Collected::new(o.duration_s, spec.inputs.len(), log_records);
    collected.rt = rt_now;
    let slow_start = match &o.slow_start {
        Some((n, ms)) if *n == spec.name => Duration::from_millis(*ms),
        _ => Duration::ZERO,
    };
    let mut epoch_ns = args.epoch_ns;
    let outcome =
        match Transport::open_with(&run, &spec.name, transport_options(&graph, &o, args.mode)) {
            Err(e) => Err(AppError::from(e)),
            Ok(tr) => {
                let mut penv = ProcessEnv {
                    graph: &graph,
                    me,
                    output_types: &out_types,
                    mode: args.mode,
                    transport: &tr,
                    epoch_ns: args.epoch_ns,
                    ticks: graph.ticks(o.duration_s),
                    stop,
                    start: Start {
                        gate_root: args.start_gate.then(|| args.root.clone()),
                        join: args.join,
                        resume,
                        slow_start,
                    },
                    rt: rts[me].clone(),
                    inject: &o.inject,
                    shared_wake: o.wake == Wake::Futex,
                    bridged: args.bridged,
                    status_every: o.status_every,
                    cpu_sample_every: o.cpu_sample_every,
                    out: collected,
                };
                let r = task.run_process(&mut penv);
                epoch_ns = penv.epoch_ns;
                collected = penv.out;
                r.map_err(AppError::from)
            }
        };
    let logged = collected
        .write_log(&args.out, &spec.name, me, epoch_ns, spec.period_ns)
        .map_err(|e| AppError::Format {
            path: args.out.join("timing"),
            msg: e.to_string(),
        });
    let outcome = outcome.and(logged);
    let enc = |r: &crate::metrics::LatencyRecorder| r.encode().unwrap_or_default();
    let result = TaskResult {
        name: spec.name.clone(),
        kind: spec.kind.clone(),
        index: spec.index,
        pid: std::process::id(),
        cpu: rts[me].cpu,
        priority: rts[me].priority,
        policy: spec.policy,
        period_ns: spec.period_ns,
        phase_ns: spec.phase_ns,
        rt: collected.rt.take().unwrap_or_else(|| RtOutcome {
            warnings: vec!["not applied: the task stopped before it was ready".into()],
            ..Default::default()
        }),
        metrics: collected.metrics.to_wire().unwrap_or_else(|_| {
            crate::metrics::TaskMetrics::new()
                .to_wire()
                .expect("an empty histogram encodes")
        }),
        timeline: collected.timeline,
        completed: collected.completed,
        error: outcome.as_ref().err().map(|e| e.to_string()),
        lost_inputs: collected.lost_inputs,
        faults: collected.faults,
        resumed,
        overhead: enc(&collected.overhead),
        latency: enc(&collected.latency),
        pickup: enc(&collected.pickup),
        loop_s: crate::clock::now_ns().saturating_sub(epoch_ns) as f64 * 1e-9,
        ready_s: collected
            .ready_ns
            .map(|r| (r as i128 - epoch_ns as i128) as f64 * 1e-9),
        published: collected.published,
        injected: collected.injected,
        digest: collected.digest.finish(),
        extras: task.report(),
        cpu_ns: crate::procfs::self_cpu_ns(),
        loop_cpu_ns: collected.loop_cpu_ns,
        loop_page_faults: collected.loop_page_faults,
        cpu_cycle: enc(&collected.cpu_cycle),
        cpu_overhead: enc(&collected.cpu_overhead),
        run_delay: enc(&collected.run_delay),
        cpu_samples: collected.cpu_samples,
        cpu_preempted: collected.cpu_preempted,
    };
    let path = result_path(&args.out, &spec.name);
    // Through a temporary name: a full disk leaves no result (named in the error), never
    // a truncated one.
    let write = || -> std::io::Result<()> {
        std::fs::create_dir_all(path.parent().expect("has parent"))?;
        crate::files::write_atomic(
            &path,
            &serde_json::to_vec(&result).map_err(std::io::Error::other)?,
        )
        .map_err(|e| e.source)
    };
    write().map_err(|source| AppError::Io {
        what: "cannot write",
        path: path.clone(),
        source,
    })?;
    outcome
}
