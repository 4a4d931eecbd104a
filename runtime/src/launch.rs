//! The launcher: one process per task of an [`App`]'s graph, started, gated, supervised,
//! torn down and cleaned up, and their results handed to the application.
//!
//! [`run`] validates the graph (building every task with [`app::build`]) before it starts
//! anything, so a refused graph leaves no process and nothing in `/dev/shm`. It then
//! writes `<out>/config.resolved.json`, removes the leftovers of killed runs
//! ([`cleanup_stale`]), makes a unique [`RunId`], and starts one child per task: the
//! program of [`LaunchOptions`] (by default the running executable) with the hidden
//! subcommand
//!
//! ```text
//! task --name N --config <out>/config.resolved.json --prefix P --root R
//!      --epoch-ns E --mode realtime|lockstep --out <out> [--start-gate]
//! ```
//!
//! which the application hands to [`app::task_main`] (as [`crate::cli`] does). The
//! children pass the start gate ([`crate::gate`]): once the last is ready, the epoch is
//! fixed 50 ms + 2 ms per task later in real time, at once in lockstep (every step waits
//! for its inputs anyway), and sent to all of them. Lockstep across hosts fixes it
//! 400 ms + 40 ms per task ahead instead, for every host alike. In lockstep the launcher's
//! threads and the drain tasks keep off the chain's cpu ([`crate::placement::lockstep`]).
//!
//! The supervise loop then follows every child ([`supervise`]): a restartable task
//! ([`Restart`], real time only) that dies is restarted from its latest state, any other
//! failure ends the run, a task whose status block stops changing is an outage
//! (restartable) or a failure; Ctrl-C or SIGTERM ends it too. Teardown sends SIGTERM, waits
//! [`LaunchOptions::teardown_grace`] and SIGKILLs what remains. In every case the run's
//! shared memory and root folder are removed and every `<out>/tasks/<name>.json`
//! ([`TaskResult`]) is read.
//!
//! The application gets all of it as a [`Launched`] and builds its own report from it;
//! [`launch`] is the runtime's plain one: [`run`], then `<out>/report.json` ([`Report`]).
//!
//! A launch from code, for an [`App`] such as the `Demo` of [`crate::app`] (not run here:
//! the task processes are this executable again, which must hand the `task` subcommand to
//! [`app::task_main`], as [`crate::cli::main`] does):
//!
//! ```no_run
//! # use flotilla_runtime::app::{App, BuildEnv, RunOptions};
//! # use flotilla_runtime::graph::{GraphSpec, TaskSpec};
//! # use flotilla_runtime::task::AnyTask;
//! # struct Demo;
//! # impl App for Demo {
//! #     type Config = f64;
//! #     fn graph(_: &f64) -> GraphSpec { unimplemented!() }
//! #     fn build(_: &f64, _: &TaskSpec, _: &BuildEnv) -> Result<Box<dyn AnyTask>, String> {
//! #         unimplemented!()
//! #     }
//! #     fn run_options(d: &f64) -> RunOptions { RunOptions::new(*d) }
//! # }
//! use flotilla_runtime::exec::process::Mode;
//! use flotilla_runtime::launch::{launch, LaunchOptions};
//!
//! let opts = LaunchOptions::current_exe("demo")?;
//! let report = launch::<Demo>(&2.0, Mode::Lockstep, "runs/demo".as_ref(), &opts)?;
//! println!("{:?}: digest {:?}", report.outcome, report.output_digest);
//! # Ok::<(), flotilla_runtime::launch::LaunchError>(())
//! ```

mod host;
mod inspect;
mod report;
mod resources;
mod spawn;
mod supervise;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::app::{self, App, AppError, BuildEnv, TaskResult};
use crate::block::combine;
use crate::clock::now_ns;
use crate::exec::process::Mode;
use crate::graph::TaskSpec;
use crate::run::{cleanup_stale, RunId};
use crate::supervisor::{install_stop_handler, ChildEvent, Supervisor};

pub use host::{HostHooks, HostRole};
pub use inspect::{inspect_command, write_iceoryx2_config, IOX2_CONFIG_FILE};
pub use report::{Ending, Jitter, PartVerdict, Report, TaskRow, Verdict};
pub use resources::{resources, ResourceCheck};
pub use spawn::{build_id, task_spawn_options};
pub use supervise::{Outage, Supervision};

/// The version of the [`Report`] layout; bumped when a field changes meaning.
pub const REPORT_VERSION: u32 = 1;

/// The file name of the report in the run folder.
pub const REPORT_FILE: &str = "report.json";

/// What `<out>/report.json` says from the start of a launch until the report replaces
/// it: a launcher killed meanwhile leaves this, parseable, behind.
pub const RESERVED_REPORT: &str = r#"{"version": 1, "outcome": "failed: the launcher ended before it wrote its report (killed, or the run is still going)", "placeholder": true}"#;

/// The file name of the resolved configuration in the run folder.
pub const CONFIG_FILE: &str = "config.resolved.json";

/// Why a launch did not start, or could not write its report.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// The graph or a task was refused (nothing was started).
    #[error(transparent)]
    App(#[from] AppError),
    /// The run is too short for its mode (nothing was started).
    #[error("{0}")]
    Duration(String),
    /// A file or folder could not be read or written.
    #[error("{what} {}: {source}", path.display())]
    Io {
        /// What was done.
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A file holds something else.
    #[error("{}: {msg}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// A multi-host run that cannot be started as asked (nothing was started).
    #[error("{0}")]
    Hosts(String),
    /// The children could not be started (the run was cleaned up).
    #[error(transparent)]
    Spawn(#[from] crate::supervisor::SupervisorError),
    /// The folder of the runs' roots is not this user's alone (nothing was started).
    #[error(transparent)]
    RunsDir(#[from] crate::run::RunsDirError),
    /// The schedulability check refused the graph's placement (nothing was started):
    /// one line with each cpu's tasks, utilization, bound and analysis.
    #[error("{0}")]
    Schedulability(String),
}

/// Restarts of tasks that die (real time only: a lockstep run never restarts anything).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Restart {
    /// The names of the tasks that may be restarted; the death of any other ends the run.
    pub tasks: Vec<String>,
    /// Most restarts per task.
    pub max_restarts: u32,
    /// Wait before the first restart, doubled for each further one.
    pub backoff: Duration,
    /// Longest wait before a restart.
    pub max_backoff: Duration,
}

impl Default for Restart {
    /// No task restartable; 5 restarts, 100 ms doubled up to 2 s, should some be.
    fn default() -> Restart {
        Restart {
            tasks: Vec::new(),
            max_restarts: 5,
            backoff: Duration::from_millis(100),
            max_backoff: Duration::from_secs(2),
        }
    }
}

/// The progress line the supervise loop prints (with [`LaunchOptions::verbose`]): run
/// time, deadline misses summed over the tasks, the worst status `gauge`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Progress {
    /// The task whose status block gives the run time (`None`: the furthest task).
    pub clock: Option<String>,
    /// What the tasks' [`crate::task::Task::gauge`] measures, for the line.
    pub gauge: String,
}

impl Default for Progress {
    fn default() -> Progress {
        Progress {
            clock: None,
            gauge: "gauge".into(),
        }
    }
}

/// How [`run`] starts and supervises the task processes.
#[derive(Debug, Clone)]
pub struct LaunchOptions {
    /// The application's name, opening the launcher's lines on stderr (`"NAME: ..."`).
    pub name: String,
    /// The executable of the task processes (by default the running one).
    pub program: PathBuf,
    /// Arguments before the `task` subcommand (e.g. a global flag).
    pub leading_args: Vec<String>,
    /// Tag of the run's prefix (letters and digits), for [`cleanup_stale`].
    pub tag: String,
    /// Real time: how long the children may take to become ready.
    pub startup_timeout: Duration,
    /// The setting `startup_timeout` comes from, named in the failure (e.g.
    /// `graph.startup_timeout_s`).
    pub startup_timeout_setting: Option<String>,
    /// A task whose status block has not changed for this long (plus 500 ms) is silent;
    /// in lockstep at least 15 s. Never less than two status intervals of the slowest
    /// task; `None`: 1 s, or those two intervals if longer.
    pub watchdog: Option<Duration>,
    /// Which tasks are restarted when they die, and how.
    pub restart: Restart,
    /// Appended to the line announcing that a restartable task went silent (what covers
    /// for it meanwhile).
    pub silent_note: String,
    /// Seconds between resource checks of every process ([`ResourceCheck`]); `None`: none.
    pub resource_checks: Option<f64>,
    /// The progress line.
    pub progress: Progress,
    /// Hold a PM QoS request for 0 us CPU wake-up latency for the whole run
    /// ([`crate::rt::request_cpu_latency`]), as cyclictest does.
    pub cpu_latency: bool,
    /// How long the children get to write their results after SIGTERM, before SIGKILL.
    pub teardown_grace: Duration,
    /// Print the start line, removed leftovers and the progress line.
    pub verbose: bool,
    /// Run only one host's share of a multi-host graph (`node --host NAME`): its tasks,
    /// started at the common epoch the hook returns. `None`: every task, one machine.
    pub host: Option<HostRole>,
    /// Real time: record the context of every deadline miss ([`crate::miss`]); `None`
    /// (the default of [`LaunchOptions::current_exe`]): off, as its reads of `/proc` and
    /// `trace_pipe` cost the tasks p99 jitter on a kernel without full preemption.
    pub miss: Option<crate::miss::MissOptions>,
    /// Real time: measured CPU per cycle (ns) by task name, for the placement and its
    /// check instead of the calibration ([`crate::placement::estimate::wcet_from_report`]);
    /// empty: every task calibrated.
    pub wcet: std::collections::BTreeMap<String, u64>,
}

impl LaunchOptions {
    /// The running executable for an application called `name` (also the run tag): a
    /// 10-s start-up timeout, nothing restartable, no resource checks, no PM QoS request,
    /// 700 ms of teardown grace, verbose.
    pub fn current_exe(name: &str) -> Result<LaunchOptions, LaunchError> {
        let program = std::env::current_exe().map_err(|source| LaunchError::Io {
            what: "cannot find the running executable",
            path: PathBuf::from("/proc/self/exe"),
            source,
        })?;
        Ok(LaunchOptions {
            name: name.to_string(),
            program,
            leading_args: Vec::new(),
            tag: name.to_string(),
            startup_timeout: Duration::from_secs(10),
            startup_timeout_setting: None,
            watchdog: None,
            restart: Restart::default(),
            silent_note: String::new(),
            resource_checks: None,
            progress: Progress::default(),
            cpu_latency: false,
            teardown_grace: Duration::from_millis(700),
            verbose: true,
            host: None,
            miss: None,
            wcet: Default::default(),
        })
    }
}

/// Everything a launch did, for the application's report.
#[derive(Debug)]
pub struct Launched {
    /// How the graph was stepped.
    pub mode: Mode,
    /// How the run ended (a run whose tasks all exited cleanly but one wrote no result
    /// is [`Ending::Failed`]; one the application judged failed is
    /// [`Ending::ConstraintViolated`] or [`Ending::NumericFault`]).
    pub ending: Ending,
    /// What the application's verdict found ([`App::judge`]), when it gave one.
    pub verdict: Option<String>,
    /// The tasks of the validated graph, in graph order.
    pub tasks: Vec<TaskSpec>,
    /// Their names.
    pub names: Vec<String>,
    /// Every task's result (`None` when it wrote none), in graph order.
    pub results: Vec<Option<TaskResult>>,
    /// Outages, restarts, pids, resource checks and start-up time.
    pub supervision: Supervision,
    /// The epoch T0 (CLOCK_MONOTONIC ns).
    pub epoch_ns: u64,
    /// The children's ends reaped at teardown (after SIGTERM, or SIGKILL).
    pub teardown_events: Vec<ChildEvent>,
    /// How long the teardown took (ms).
    pub teardown_ms: f64,
    /// Wall-clock time from the first spawn to the last child reaped (s).
    pub wall_s: f64,
    /// The run's identity (its shared memory and root folder are gone).
    pub run: RunId,
    /// The PM QoS request of [`LaunchOptions::cpu_latency`] was granted.
    pub cpu_latency_granted: bool,
    /// Real time with [`LaunchOptions::miss`]: the context of the deadline misses.
    pub misses: Option<crate::miss::MissReport>,
    /// Real time: the placement the tasks got and its schedulability check
    /// ([`crate::placement`]).
    pub placement: Option<crate::placement::Plan>,
    /// Lockstep: the cpus the launcher's threads were kept on while the tasks ran, off
    /// the chain's ([`crate::placement::lockstep`]); `None`: not moved (the chain is not
    /// pinned, no other cpu, or real time).
    pub launcher_cpus: Option<Vec<usize>>,
}

/// Removes the run's shared memory and root folder when dropped, whatever happened.
struct Cleanup(RunId);

impl Drop for Cleanup {
    fn drop(&mut self) {
        self.0.cleanup();
    }
}

fn io_err<'a>(
    what: &'static str,
    path: &'a Path,
) -> impl FnOnce(std::io::Error) -> LaunchError + 'a {
    move |source| LaunchError::Io {
        what,
        path: path.to_path_buf(),
        source,
    }
}

/// The default watchdog: 1 s, or two status intervals of the slowest task if longer.
fn default_watchdog(graph: &crate::graph::Graph, status_every: u64) -> Duration {
    let slowest = graph
        .spec
        .tasks
        .iter()
        .map(|t| t.period_ns)
        .max()
        .unwrap_or(0);
    Duration::from_secs(1).max(Duration::from_nanos(
        2 * status_every.max(1).saturating_mul(slowest),
    ))
}

/// Launches `cfg`'s graph as one process per task in `mode`, with the run folder `out`,
/// and returns what it did, for the application's report.
///
/// `Err` only when nothing was started (a refused graph, a too short run, an unwritable
/// folder, children that could not be spawned); a run that started and failed or was
/// interrupted is `Ok` with that [`Launched::ending`].
pub fn run<A: App>(
    cfg: &A::Config,
    mode: Mode,
    out: &Path,
    opts: &LaunchOptions,
) -> Result<Launched, LaunchError> {
    // Validate everything before anything starts (built as in-process: no run folder).
    let (graph, mut tasks) = app::build::<A>(cfg, &BuildEnv::default())?;
    let o = A::run_options(cfg);
    let ticks = graph.ticks(o.duration_s);
    if mode == Mode::Lockstep {
        // With a single release a task exits right after its only publication, and a
        // consumer whose first read comes after its producer has gone loses the sample.
        // A drain task's period only paces its pulls (it steps on its producers' ticks,
        // and they wait for it at the end).
        if let Some((i, _)) = graph
            .period_ticks
            .iter()
            .enumerate()
            .find(|(i, &p)| !graph.spec.tasks[*i].drain && ticks.div_ceil(p) < 2)
        {
            return Err(LaunchError::Duration(format!(
                "duration = {} s gives task {:?} fewer than 2 releases: a lockstep run needs at least 2 per task",
                o.duration_s, graph.spec.tasks[i].name
            )));
        }
    }
    if ticks == 0 {
        return Err(LaunchError::Duration(format!(
            "duration = {} s is shorter than one tick",
            o.duration_s
        )));
    }
    // One host's share, or every task.
    let local: Vec<usize> = match &opts.host {
        Some(h) => {
            let mut v = Vec::with_capacity(h.tasks.len());
            for n in &h.tasks {
                v.push(graph.find(n).ok_or_else(|| {
                    LaunchError::Hosts(format!("host {:?}: no task {n:?} in the graph", h.name))
                })?);
            }
            if v.is_empty() {
                return Err(LaunchError::Hosts(format!("host {:?} has no task", h.name)));
            }
            v.sort_unstable();
            v
        }
        None => (0..graph.len()).collect(),
    };
    let local_specs: Vec<TaskSpec> = local.iter().map(|&i| graph.spec.tasks[i].clone()).collect();
    let names: Vec<String> = local_specs.iter().map(|t| t.name.clone()).collect();
    let who = &opts.name;

    // Real time: the placement (cpus and priorities the graph leaves to the launcher)
    // and the schedulability check, from each task's step timed in-process here and the
    // runtime's per-cycle cost (or a previous run's figures), before anything starts.
    let placement = (mode == Mode::Realtime)
        .then(|| crate::placement::plan_for(&graph, &mut tasks, &local, &opts.wcet, &o.placement));
    drop(tasks);
    if let Some(p) = &placement {
        if let Some(e) = p.refusal() {
            return Err(LaunchError::Schedulability(e));
        }
        if let Some(w) = p.warning().filter(|_| opts.verbose) {
            eprintln!("{who}: warning: {w}");
        }
    }

    // The folder of the runs' roots must be this user's alone (created 0700, or checked)
    // before anything is written, or anything in it removed or made.
    let runs = crate::run::ensure_runs_dir()?;

    // The run folder: the resolved configuration, no results of an earlier run.
    std::fs::create_dir_all(out.join("tasks")).map_err(io_err("cannot create", out))?;
    for n in &names {
        let _ = std::fs::remove_file(app::result_path(out, n));
        let _ = std::fs::remove_file(crate::exec::timing_log::path(out, n));
    }
    let _ = std::fs::remove_file(out.join(REPORT_FILE));
    let cfg_path = out.join(CONFIG_FILE);
    let json = serde_json::to_vec_pretty(cfg).map_err(|e| LaunchError::Format {
        path: cfg_path.clone(),
        msg: format!("the configuration does not serialize: {e}"),
    })?;
    crate::files::write_atomic(&cfg_path, &json)
        .map_err(|e| io_err("cannot write", &cfg_path)(e.source))?;
    // The report is written first and last: a placeholder holds its room on the disk
    // from now on, so that the run can still say how it ended when the disk fills up.
    let report_path = out.join(REPORT_FILE);
    crate::files::reserve(&report_path, RESERVED_REPORT.as_bytes())
        .map_err(|e| io_err("cannot write", &report_path)(e.source))?;

    let stop = install_stop_handler();
    crate::transport::quiet_iceoryx2_logs();
    let removed = cleanup_stale(&opts.tag);
    if !removed.is_empty() && opts.verbose {
        eprintln!(
            "{who}: removed {} leftovers of earlier runs that were killed",
            removed.len()
        );
    }
    let run = Cleanup(RunId::new_unique(&opts.tag));
    // The run's own root: new (never one that exists: a planted folder or symlink is
    // refused), 0700. The tasks find it made.
    {
        use std::os::unix::fs::DirBuilderExt;
        std::fs::DirBuilder::new()
            .mode(0o700)
            .create(&run.0.root)
            .map_err(io_err("cannot create the run's root folder", &run.0.root))?;
        debug_assert!(run.0.root.starts_with(&runs));
    }
    // iceoryx2's tools on the live graph: `cd <out> && iox2 service list` (inspect.rs).
    write_iceoryx2_config(out, &run.0)?;
    if let Some(h) = &opts.host {
        h.hooks.started(&run.0);
    }
    // Like cyclictest: keep the CPUs out of deep idle states for the whole run.
    let pm_qos = match opts.cpu_latency.then(|| crate::rt::request_cpu_latency(0)) {
        Some(Ok(f)) => Some(f),
        Some(Err(e)) => {
            eprintln!("{who}: warning: {e}; wake-ups from idle may be slower");
            None
        }
        None => None,
    };

    // The start gate fixes T0 once every process is ready (ports open): in real time a
    // margin later, in lockstep at once (every step waits for its inputs anyway, so the
    // epoch only starts the tasks; the fixed allowance it replaces, 400 ms + 40 ms per
    // task, was most of a second of waiting). Lockstep across hosts keeps the fixed
    // allowance: the hosts agree on a common epoch before their tasks start.
    let realtime = mode == Mode::Realtime;
    let gated = realtime || opts.host.is_none();
    let mut epoch_ns = now_ns() + (400 + 40 * names.len() as u64) * 1_000_000;
    // Lockstep across hosts: this host's bridge is up; the common epoch once every host's
    // is (the data, not the epoch, orders the steps; the epoch only starts them together).
    if let (Some(h), false) = (&opts.host, gated) {
        epoch_ns = h.hooks.epoch(epoch_ns).map_err(LaunchError::Hosts)?;
    }
    let started = Instant::now();
    let mut specs = spawn::child_specs(opts, &names, mode, &cfg_path, out, epoch_ns);
    if let Some(p) = &placement {
        spawn::place_args(&mut specs, &names, p);
    }
    let mut first = specs.clone();
    let restart_spawn = spawn::run_spawn_options(&run.0);
    let mut spawn_options = restart_spawn.clone();
    if gated {
        for s in &mut first {
            s.args.push("--start-gate".into());
        }
        spawn_options.pipe_stdin = true;
    }
    // The miss recorder's threads, before the tasks (they are never in a task process).
    let recorder = opts
        .miss
        .filter(|_| realtime)
        .map(crate::miss::Recorder::start);
    // Only when the trace was asked for and is not there (it is opt-in).
    if let Some(r) = recorder.as_ref().filter(|_| opts.verbose) {
        if !r.tracing() && opts.miss.is_some_and(|m| m.trace) {
            eprintln!(
                "{who}: miss context without the scheduler trace: {}",
                r.trace_note()
            );
        }
    }
    let mut sup = Supervisor::spawn_with(first, &spawn_options)?;
    // Lockstep: the chain has its cpu to itself. The children are started (with this
    // process's mask: the chain pins itself, the drain tasks go to another cpu), so every
    // thread of the launcher leaves that cpu until they are gone: the gate and supervise
    // loop, and what the application computes beside the run.
    let off_chain = match mode {
        Mode::Lockstep => crate::placement::lockstep::keep_process_off_chain(o.lockstep_cpu),
        Mode::Realtime => None,
    };
    let mut gate = spawn::Gate::default();
    if gated {
        gate = spawn::open_gate(
            &mut sup,
            &run.0,
            &names,
            opts,
            stop,
            opts.host.as_ref().map(|h| &*h.hooks),
            spawn::gate_margin(mode, names.len()),
        );
        epoch_ns = gate.epoch_ns;
        // Restarts join at the epoch the gate fixed.
        for s in &mut specs {
            spawn::set_epoch_arg(s, epoch_ns);
        }
    }
    let pids = sup.pids();
    if opts.verbose {
        eprintln!(
            "{who}: {} processes ({} mode), run prefix {}, output {}",
            pids.len(),
            if realtime { "real-time" } else { "lockstep" },
            run.0.prefix,
            out.display()
        );
        // Not eprintln!: a reader of stderr that went away (`2>&1 | head -1`) must not
        // end the launcher (a write error is ignored, as the progress lines' are).
        let _ = std::io::Write::write_all(
            &mut std::io::stderr(),
            format!("{who}: inspect the live graph: {}\n", inspect_command(out)).as_bytes(),
        );
    }
    let mut sv = Supervision {
        pids,
        startup_s: gate.startup_s,
        ..Default::default()
    };
    // Never below two status intervals of the slowest task: a 5-Hz task with a status
    // every 10 cycles is quiet for 2 s between two, and a 1-s watchdog stopped it.
    let floor = default_watchdog(&graph, o.status_every);
    let watchdog = opts.watchdog.map_or(floor, |w| w.max(floor));
    // A freeze: silent for `outage_cycles` of the task's own cycles, and at least two of
    // its status intervals and two polls (so that the status rate alone never looks
    // frozen). With a status every 10 cycles and a 20-ms poll, a freeze is noticed at
    // most a status interval and a poll later than the limit.
    let outage_after = local_specs
        .iter()
        .map(|t| {
            (mode == Mode::Realtime && o.outage_cycles > 0).then(|| {
                let cycles = o.outage_cycles.max(2 * o.status_every.max(1));
                Duration::from_nanos(cycles.saturating_mul(t.period_ns))
                    .max(Duration::from_millis(40))
            })
        })
        .collect();
    let plan = supervise::Plan {
        spawn: restart_spawn,
        outage_after,
        names: &names,
        restartable: names
            .iter()
            .map(|n| realtime && opts.restart.tasks.contains(n))
            .collect(),
        drain: local_specs.iter().map(|t| t.drain).collect(),
        mode,
        epoch_ns,
        duration_s: o.duration_s,
        tick_s: graph.spec.tick_ns as f64 * 1e-9,
        // Lockstep tasks may legitimately wait on a loaded machine; a dead one is noticed
        // by its exit, a stuck one by its own 10 s input timeout.
        watchdog: match mode {
            Mode::Realtime => watchdog,
            Mode::Lockstep => watchdog.max(Duration::from_secs(15)),
        },
        specs: &specs,
        out,
        opts,
        miss: recorder.as_ref(),
    };
    let ending = match gate.failure.take() {
        Some(e) => e,
        None => supervise::supervise(
            &mut sup,
            &run.0,
            &plan,
            stop,
            &mut sv,
            std::mem::take(&mut gate.early),
        ),
    };
    // Children write their results on the way out: the grace period, then SIGKILL.
    let stopping = Instant::now();
    let teardown_events = sup.terminate_all(opts.teardown_grace);
    let teardown_ms = stopping.elapsed().as_secs_f64() * 1e3;
    drop(sup);
    let launcher_cpus = off_chain.as_ref().map(|k| k.side().to_vec());
    drop(off_chain);
    let wall_s = started.elapsed().as_secs_f64();
    let cpu_latency_granted = pm_qos.is_some();
    drop(pm_qos);
    if let Some(h) = &opts.host {
        h.hooks.stopping();
    }
    let id = run.0.clone();
    drop(run); // the shared memory and root folder go now, before the results are read
    let left = id.leftovers();
    if !left.is_empty() {
        eprintln!("{who}: warning: could not remove {left:?}");
    }

    let results = read_results(out, &names);
    let mut ending = ending;
    if ending.is_completed() {
        if let Some(i) = results.iter().position(|r| r.is_none()) {
            ending = Ending::Failed(format!("task {} wrote no result", names[i]));
        }
    }
    // The application's verdict: a run whose processes all did their job may still have
    // failed its loop (a broken constraint, a non-finite state).
    let mut verdict = None;
    if ending.is_completed() {
        if let Some(v) = A::judge(cfg, &names, &results).filter(|v| v.ending.is_verdict()) {
            ending = v.ending.clone();
            verdict = Some(v.detail);
        }
    }
    let misses = recorder.map(|r| {
        let logs = crate::miss::task_logs(out, &graph, &local, &results, &sv.pids);
        r.finish(&logs, epoch_ns)
    });
    Ok(Launched {
        placement,
        launcher_cpus,
        misses,
        mode,
        ending,
        verdict,
        tasks: local_specs,
        names,
        results,
        supervision: sv,
        epoch_ns,
        teardown_events,
        teardown_ms,
        wall_s,
        run: id,
        cpu_latency_granted,
    })
}

/// Every task's `<out>/tasks/<name>.json`, in the order of `names` (`None`: none, or not
/// readable).
pub fn read_results(out: &Path, names: &[String]) -> Vec<Option<TaskResult>> {
    names
        .iter()
        .map(|n| {
            app::read_json::<TaskResult>(&app::result_path(out, n), app::MAX_RESULT_BYTES).ok()
        })
        .collect()
}

/// Launches `cfg`'s graph ([`run`]) and writes the runtime's plain report,
/// `<out>/report.json` ([`Report`]); a completed run in which a task did not complete is
/// failed.
pub fn launch<A: App>(
    cfg: &A::Config,
    mode: Mode,
    out: &Path,
    opts: &LaunchOptions,
) -> Result<Report, LaunchError> {
    let l = run::<A>(cfg, mode, out, opts)?;
    let mut ending = l.ending;
    if ending.is_completed() {
        if let Some(r) = l.results.iter().flatten().find(|r| !r.completed) {
            ending = Ending::Failed(format!(
                "task {} did not complete: {}",
                r.name,
                r.error.as_deref().unwrap_or("no error given")
            ));
        }
    }
    let digests: Option<Vec<u64>> = l
        .results
        .iter()
        .map(|r| r.as_ref().map(|r| r.digest))
        .collect();
    let rows = l
        .tasks
        .iter()
        .zip(l.results)
        .map(|(t, r)| report::row(t, r))
        .collect();
    let report = Report {
        version: REPORT_VERSION,
        mode,
        outcome: ending,
        verdict: l.verdict,
        duration_s: A::run_options(cfg).duration_s,
        wall_s: l.wall_s,
        startup_s: l.supervision.startup_s,
        output_digest: digests.map(|d| combine(&d)),
        prefix: l.run.prefix,
        tasks: rows,
        misses: l.misses,
        placement: l.placement,
        launcher_cpus: l.launcher_cpus,
    };
    let path = out.join(REPORT_FILE);
    let json = serde_json::to_vec_pretty(&report).map_err(|e| LaunchError::Format {
        path: path.clone(),
        msg: e.to_string(),
    })?;
    if let Err(e) = crate::files::write_atomic(&path, &json) {
        // A full disk: the compact report into the room reserved at the start.
        let small = serde_json::to_vec(&report).unwrap_or_default();
        crate::files::overwrite_reserved(&path, &small)
            .map_err(|_| io_err("cannot write", &path)(e.source))?;
    }
    Ok(report)
}
