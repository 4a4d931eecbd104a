//! The generic launcher: one process per task of an [`App`]'s graph, started, gated,
//! supervised and cleaned up, and their results gathered into a [`Report`].
//!
//! [`launch`] validates the graph (building every task with [`app::build`]) before it
//! starts anything, so a refused graph leaves no process and nothing in `/dev/shm`. It then
//! writes `<out>/config.resolved.json`, makes a unique [`RunId`], and starts one child per
//! task: the program of [`ChildCommand`] (by default the running executable) with the
//! hidden subcommand
//!
//! ```text
//! task --name N --config <out>/config.resolved.json --prefix P --root R
//!      --epoch-ns E --mode realtime|lockstep --out <out> [--start-gate]
//! ```
//!
//! which the application hands to [`app::task_main`] (as [`crate::cli`] does). In real
//! time the children pass the start gate ([`crate::gate`]): once the last is ready, the
//! epoch is fixed 50 ms + 2 ms per task later and sent to all of them. In lockstep the
//! epoch is fixed ~200 ms ahead and every step waits for its inputs anyway.
//!
//! The launcher then waits for every child. A child that fails ends the run (the others
//! are terminated); Ctrl-C or SIGTERM terminates the children too. In every case the run's
//! shared memory and root folder are removed, every `<out>/tasks/<name>.json`
//! ([`TaskResult`]) is read, and `<out>/report.json` ([`Report`]) is written.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::app::{self, App, AppError, BuildEnv, TaskResult};
use crate::block::combine;
use crate::clock::now_ns;
use crate::exec::process::Mode;
use crate::metrics::TaskMetrics;
use crate::run::{cleanup_stale, RunId};
use crate::supervisor::{install_stop_handler, ChildEvent, ChildSpec, SpawnOptions, Supervisor};

/// The version of the [`Report`] layout; bumped when a field changes meaning.
pub const REPORT_VERSION: u32 = 1;

/// The file name of the report in the run folder.
pub const REPORT_FILE: &str = "report.json";

/// The file name of the resolved configuration in the run folder.
pub const CONFIG_FILE: &str = "config.resolved.json";

/// How a run ended. Serialized as one string: `"completed"`, `"failed: <why>"` or
/// `"interrupted"`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(into = "String", try_from = "String")]
pub enum Ending {
    /// Every task ran to the end of the run and wrote its result.
    Completed,
    /// A task failed, or the run could not start or end properly.
    Failed(String),
    /// Ctrl-C or SIGTERM stopped the run.
    Interrupted,
}

impl Ending {
    /// Whether the run completed.
    pub fn is_completed(&self) -> bool {
        *self == Ending::Completed
    }
}

impl std::fmt::Display for Ending {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Ending::Completed => f.write_str("completed"),
            Ending::Failed(why) => write!(f, "failed: {why}"),
            Ending::Interrupted => f.write_str("interrupted"),
        }
    }
}

impl From<Ending> for String {
    fn from(e: Ending) -> String {
        e.to_string()
    }
}

impl TryFrom<String> for Ending {
    type Error = String;
    fn try_from(s: String) -> Result<Ending, String> {
        match s.as_str() {
            "completed" => Ok(Ending::Completed),
            "interrupted" => Ok(Ending::Interrupted),
            _ => match s.strip_prefix("failed: ") {
                Some(why) => Ok(Ending::Failed(why.to_string())),
                None => Err(format!(
                    "outcome {s:?} is none of \"completed\", \"failed: ...\", \"interrupted\""
                )),
            },
        }
    }
}

/// Release jitter of a task (ns): in real time the wake-up's lateness after the planned
/// release; in lockstep the wait for inputs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Jitter {
    /// Median.
    pub p50_ns: u64,
    /// 99th percentile.
    pub p99_ns: u64,
    /// Largest.
    pub max_ns: u64,
}

/// One task's row of the [`Report`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskRow {
    /// Task name.
    pub name: String,
    /// Task type.
    pub kind: String,
    /// Its own period (ns).
    pub period_ns: u64,
    /// Its release offset (ns).
    pub phase_ns: u64,
    /// Cycles run (0 when the task wrote no result).
    pub cycles: u64,
    /// Deadline misses.
    pub deadline_misses: u64,
    /// Releases skipped by the miss policy.
    pub skipped: u64,
    /// Steps on an input that was not new.
    pub stale_inputs: u64,
    /// Outputs published.
    pub published: u64,
    /// Release jitter.
    pub jitter: Jitter,
    /// The digest of its published outputs (16 hex digits), if it wrote a result.
    pub digest: Option<String>,
    /// It ran to the end of the run.
    pub completed: bool,
    /// Why it did not, if known.
    pub error: Option<String>,
    /// What the task reported about itself ([`crate::task::Task::report`]).
    pub extras: Option<serde_json::Value>,
}

/// What a launch did: `<out>/report.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// [`REPORT_VERSION`].
    pub version: u32,
    /// How the graph was stepped.
    pub mode: Mode,
    /// How the run ended.
    pub outcome: Ending,
    /// The run's planned length (s).
    pub duration_s: f64,
    /// Wall-clock time of the launch, from the first spawn to the last child reaped (s).
    pub wall_s: f64,
    /// Real time: from spawning the tasks until the last was ready (s).
    pub startup_s: Option<f64>,
    /// The run's determinism fingerprint: [`combine`] of the task digests in graph order;
    /// `None` when a task wrote no result.
    pub output_digest: Option<String>,
    /// The run's iceoryx2 prefix (its shared memory is gone when the report is written).
    pub prefix: String,
    /// One row per task, in graph order.
    pub tasks: Vec<TaskRow>,
}

impl Report {
    /// Reads `<dir>/report.json`.
    pub fn read(dir: &Path) -> Result<Report, LaunchError> {
        let path = dir.join(REPORT_FILE);
        let bytes = std::fs::read(&path).map_err(|source| LaunchError::Io {
            what: "cannot read",
            path: path.clone(),
            source,
        })?;
        let r: Report = serde_json::from_slice(&bytes).map_err(|e| LaunchError::Format {
            path: path.clone(),
            msg: e.to_string(),
        })?;
        if r.version != REPORT_VERSION {
            return Err(LaunchError::Format {
                path,
                msg: format!(
                    "`version` = {} but this build reads version {REPORT_VERSION}",
                    r.version
                ),
            });
        }
        Ok(r)
    }
}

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
    /// The children could not be started (the run was cleaned up).
    #[error(transparent)]
    Spawn(#[from] crate::supervisor::SupervisorError),
}

/// The program a task process runs, and arguments it gets before `task ...`.
#[derive(Debug, Clone)]
pub struct ChildCommand {
    /// The executable (by default the running one).
    pub program: PathBuf,
    /// Arguments before the `task` subcommand (e.g. a global flag).
    pub leading_args: Vec<String>,
    /// Tag of the run's prefix (letters and digits), for [`cleanup_stale`].
    pub tag: String,
    /// Real time: how long the children may take to become ready.
    pub startup_timeout: Duration,
    /// Print a line when the children have started and when they end.
    pub verbose: bool,
}

impl ChildCommand {
    /// The running executable, with tag `tag`, a 10-s start-up timeout, verbose.
    pub fn current_exe(tag: &str) -> Result<ChildCommand, LaunchError> {
        let program = std::env::current_exe().map_err(|source| LaunchError::Io {
            what: "cannot find the running executable",
            path: PathBuf::from("/proc/self/exe"),
            source,
        })?;
        Ok(ChildCommand {
            program,
            leading_args: Vec::new(),
            tag: tag.to_string(),
            startup_timeout: Duration::from_secs(10),
            verbose: true,
        })
    }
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

fn mode_arg(mode: Mode) -> &'static str {
    match mode {
        Mode::Realtime => "realtime",
        Mode::Lockstep => "lockstep",
    }
}

/// How task processes are started: [`SpawnOptions::default`] (own process group,
/// parent-death signal) with glibc's rseq off, as the paper's launcher does (nothing uses
/// it, and it costs a few us per context switch).
fn spawn_options(pipe_stdin: bool) -> SpawnOptions {
    let mut o = SpawnOptions {
        pipe_stdin,
        ..SpawnOptions::default()
    };
    let current = std::env::var("GLIBC_TUNABLES").unwrap_or_default();
    if !current.contains("glibc.pthread.rseq") {
        let v = if current.is_empty() {
            "glibc.pthread.rseq=0".to_owned()
        } else {
            format!("{current}:glibc.pthread.rseq=0")
        };
        o.env.push(("GLIBC_TUNABLES".to_owned(), v));
    }
    o
}

/// Launches `cfg`'s graph as one process per task in `mode`, with the run folder `out`,
/// and returns its report (also written to `<out>/report.json`).
///
/// `Err` only when nothing was started (a refused graph, a too short lockstep run, an
/// unwritable folder) or when the report could not be written; a run that started and
/// failed or was interrupted is `Ok` with that [`Report::outcome`].
pub fn launch<A: App>(
    cfg: &A::Config,
    mode: Mode,
    out: &Path,
    cmd: &ChildCommand,
) -> Result<Report, LaunchError> {
    // Validate everything before anything starts.
    let env = BuildEnv {
        out: Some(out.to_path_buf()),
        mode: Some(mode),
    };
    let (graph, tasks) = app::build::<A>(cfg, &env)?;
    drop(tasks);
    let o = A::run_options(cfg);
    let ticks = graph.ticks(o.duration_s);
    if mode == Mode::Lockstep {
        // With a single release a task exits right after its only publication, and a
        // consumer whose first read comes after its producer has gone loses the sample.
        if let Some((i, _)) = graph
            .period_ticks
            .iter()
            .enumerate()
            .find(|(_, &p)| ticks.div_ceil(p) < 2)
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
    let names: Vec<String> = graph.spec.tasks.iter().map(|t| t.name.clone()).collect();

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
    std::fs::write(&cfg_path, json).map_err(io_err("cannot write", &cfg_path))?;

    let stop = install_stop_handler();
    crate::transport::quiet_iceoryx2_logs();
    let removed = cleanup_stale(&cmd.tag);
    if !removed.is_empty() && cmd.verbose {
        eprintln!(
            "launch: removed {} leftovers of earlier runs that were killed",
            removed.len()
        );
    }
    let run = Cleanup(RunId::new_unique(&cmd.tag));
    std::fs::create_dir_all(&run.0.root).map_err(io_err("cannot create", &run.0.root))?;

    let gated = mode == Mode::Realtime;
    let epoch_ns = now_ns() + 200_000_000 + 20_000_000 * names.len() as u64;
    let specs: Vec<ChildSpec> = names
        .iter()
        .map(|n| {
            let mut args = cmd.leading_args.clone();
            args.extend(
                [
                    "task",
                    "--name",
                    n,
                    "--config",
                    &cfg_path.display().to_string(),
                    "--prefix",
                    &run.0.prefix,
                    "--root",
                    &run.0.root.display().to_string(),
                    "--epoch-ns",
                    &epoch_ns.to_string(),
                    "--mode",
                    mode_arg(mode),
                    "--out",
                    &out.display().to_string(),
                ]
                .map(String::from),
            );
            if gated {
                args.push("--start-gate".into());
            }
            ChildSpec::new(n.clone(), cmd.program.clone(), args)
        })
        .collect();
    let started = Instant::now();
    let mut sup = Supervisor::spawn_with(specs, &spawn_options(gated))?;
    if cmd.verbose {
        eprintln!(
            "launch: {} task processes ({}), run prefix {}, output {}",
            names.len(),
            mode_arg(mode),
            run.0.prefix,
            out.display()
        );
    }

    let mut early = Vec::new();
    let mut ending = None;
    let mut startup_s = None;
    let mut epoch = epoch_ns;
    if gated {
        let g = open_gate(&mut sup, &run.0, &names, cmd.startup_timeout, stop);
        early = g.early;
        ending = g.failure;
        startup_s = Some(g.startup_s);
        epoch = g.epoch_ns;
    }
    let ending = match ending {
        Some(e) => e,
        None => supervise(&mut sup, &names, mode, epoch, o.duration_s, stop, early),
    };
    // Children write their results on the way out: a grace period, then SIGKILL.
    let _ = sup.terminate_all(Duration::from_millis(700));
    drop(sup);
    let wall_s = started.elapsed().as_secs_f64();
    let id = run.0.clone();
    drop(run); // the shared memory and root folder go now, before the report is read
    let left = id.leftovers();
    if !left.is_empty() {
        eprintln!("launch: warning: could not remove {left:?}");
    }
    let prefix = id.prefix;

    let results: Vec<Option<TaskResult>> = names
        .iter()
        .map(|n| app::read_config::<TaskResult>(&app::result_path(out, n)).ok())
        .collect();
    let mut ending = ending;
    if ending.is_completed() {
        if let Some(i) = results.iter().position(|r| r.is_none()) {
            ending = Ending::Failed(format!("task {} wrote no result", names[i]));
        } else if let Some(r) = results.iter().flatten().find(|r| !r.completed) {
            ending = Ending::Failed(format!(
                "task {} did not complete: {}",
                r.name,
                r.error.as_deref().unwrap_or("no error given")
            ));
        }
    }
    let digests: Option<Vec<u64>> = results
        .iter()
        .map(|r| r.as_ref().map(|r| r.digest))
        .collect();
    let rows = graph
        .spec
        .tasks
        .iter()
        .zip(results)
        .map(|(t, r)| row(t, r))
        .collect();
    let report = Report {
        version: REPORT_VERSION,
        mode,
        outcome: ending,
        duration_s: o.duration_s,
        wall_s,
        startup_s,
        output_digest: digests.map(|d| combine(&d)),
        prefix,
        tasks: rows,
    };
    let path = out.join(REPORT_FILE);
    let json = serde_json::to_vec_pretty(&report).map_err(|e| LaunchError::Format {
        path: path.clone(),
        msg: e.to_string(),
    })?;
    std::fs::write(&path, json).map_err(io_err("cannot write", &path))?;
    Ok(report)
}

fn row(t: &crate::graph::TaskSpec, r: Option<TaskResult>) -> TaskRow {
    let mut row = TaskRow {
        name: t.name.clone(),
        kind: t.kind.clone(),
        period_ns: t.period_ns,
        phase_ns: t.phase_ns,
        cycles: 0,
        deadline_misses: 0,
        skipped: 0,
        stale_inputs: 0,
        published: 0,
        jitter: Jitter::default(),
        digest: None,
        completed: false,
        error: Some("the task wrote no result".into()),
        extras: None,
    };
    if let Some(r) = r {
        row.period_ns = r.period_ns;
        row.phase_ns = r.phase_ns;
        row.cycles = r.metrics.cycles;
        row.deadline_misses = r.metrics.deadline_misses;
        row.skipped = r.metrics.skipped;
        row.stale_inputs = r.metrics.stale_inputs;
        row.published = r.published;
        if let Ok(m) = TaskMetrics::from_wire(&r.metrics) {
            let j = m.summary().jitter;
            row.jitter = Jitter {
                p50_ns: j.p50,
                p99_ns: j.p99,
                max_ns: j.max,
            };
        }
        row.digest = Some(format!("{:016x}", r.digest));
        row.completed = r.completed;
        row.error = r.error;
        row.extras = r.extras;
    }
    row
}

struct Gate {
    epoch_ns: u64,
    startup_s: f64,
    early: Vec<ChildEvent>,
    failure: Option<Ending>,
}

/// Waits until every task announced readiness (or one ended, or the time ran out, or a
/// stop was requested), then fixes the epoch 50 ms + 2 ms per task from now and sends it
/// to every task (closing their stdin, so that a task left waiting reads end-of-file).
fn open_gate(
    sup: &mut Supervisor,
    run: &RunId,
    names: &[String],
    timeout: Duration,
    stop: &AtomicBool,
) -> Gate {
    let spawned = Instant::now();
    let mut early = Vec::new();
    let mut failure = None;
    loop {
        let waiting = crate::gate::not_ready(&run.root, names.iter().map(String::as_str));
        if waiting.is_empty() {
            break;
        }
        if stop.load(Ordering::Relaxed) {
            failure = Some(Ending::Interrupted);
            break;
        }
        early.extend(sup.poll());
        if !early.is_empty() {
            break; // the supervise loop reports it
        }
        if spawned.elapsed() > timeout {
            failure = Some(Ending::Failed(format!(
                "not ready within {} s of being started: {}",
                timeout.as_secs_f64(),
                waiting.join(", ")
            )));
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let startup_s = spawned.elapsed().as_secs_f64();
    let epoch_ns = now_ns() + (50 + 2 * names.len() as u64) * 1_000_000;
    for n in names {
        if let Some(mut stdin) = sup.take_stdin(n) {
            if failure.is_none() {
                let _ = crate::gate::send_epoch(&mut stdin, epoch_ns);
            }
        }
    }
    Gate {
        epoch_ns,
        startup_s,
        early,
        failure,
    }
}

/// Waits for every child: the first one that fails ends the run, as does a stop request
/// or a run that overstays its end (real time: by 10 s).
fn supervise(
    sup: &mut Supervisor,
    names: &[String],
    mode: Mode,
    epoch_ns: u64,
    duration_s: f64,
    stop: &AtomicBool,
    mut early: Vec<ChildEvent>,
) -> Ending {
    let slack_s = match mode {
        Mode::Realtime => 10.0,
        Mode::Lockstep => 600.0 + 100.0 * duration_s,
    };
    let end_ns = epoch_ns + ((duration_s + slack_s) * 1e9) as u64;
    let mut exited = 0;
    loop {
        let mut events = std::mem::take(&mut early);
        events.extend(sup.poll());
        for ev in events {
            match ev {
                e if e.success() => exited += 1,
                ChildEvent::Exited { name, code } => {
                    return Ending::Failed(format!("task {name} exited with code {code}"))
                }
                ChildEvent::Signaled { name, signal } => {
                    return Ending::Failed(format!("task {name} was killed by signal {signal}"))
                }
            }
        }
        if exited == names.len() {
            return Ending::Completed;
        }
        if stop.load(Ordering::Relaxed) {
            return Ending::Interrupted;
        }
        if now_ns() > end_ns {
            return Ending::Failed(format!(
                "the run did not end within {slack_s:.0} s of its planned end"
            ));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}
