//! A ready-made command line for an [`App`]: `sim`, `launch`, `replay` and the hidden
//! `task` subcommand of the launched processes.
//!
//! ```text
//! NAME sim    [--duration S] [--out DIR] [--config FILE]      in-process, the oracle
//! NAME launch [--duration S] [--out DIR] [--config FILE]
//!             [--mode realtime|lockstep]                      one process per task
//! NAME replay DIR                                             re-runs DIR's timing logs
//! ```
//!
//! An application implements [`CliApp`] (its name, its default configuration, how to
//! read a configuration file and set the run's length) and calls [`main`]:
//!
//! ```ignore
//! fn main() -> std::process::ExitCode {
//!     flotilla_runtime::cli::main::<MyApp>()
//! }
//! ```
//!
//! Exit codes: 0 for success; 1 for a run that failed or was interrupted, or a replay
//! whose digest differs from the run's; 2 for a refused configuration or graph (one line
//! naming the file, the task and the field: nothing was started) and for usage errors.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, CommandFactory, FromArgMatches, Parser, Subcommand};

use crate::app::{self, App, BuildEnv, TaskArgs};
use crate::exec::process::Mode;
use crate::launch::{self, LaunchOptions, Report};

/// What [`main`] needs to know of an application beyond [`App`].
pub trait CliApp: App {
    /// The program's name (in usage, messages and run-folder names).
    const NAME: &'static str;

    /// The configuration used without `--config` (typically compiled in, so that the
    /// program runs from any folder).
    fn default_config() -> Self::Config;

    /// Reads a configuration file. The error is one line naming the field (the caller
    /// prefixes the file's path).
    fn load_config(path: &Path) -> Result<Self::Config, String>;

    /// Sets the run's length (s), for `--duration`.
    fn set_duration(cfg: &mut Self::Config, duration_s: f64);

    /// Adjusts how `launch` starts and supervises the tasks of `cfg` (which are
    /// restartable, the watchdog, the start-up timeout, ...). By default: as
    /// [`LaunchOptions::current_exe`] gives them.
    fn launch_options(cfg: &Self::Config, options: &mut LaunchOptions) {
        let _ = (cfg, options);
    }
}

#[derive(Debug, Parser)]
#[command(about = "A Flotilla control loop: in-process, launched as processes, or replayed")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

/// Options of `sim` and `launch`.
#[derive(Debug, Clone, Args)]
struct Common {
    /// Length of the run (s), instead of the configuration's.
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Run folder (sim: where summary.json goes; launch: default runs/NAME-MODE-TIME).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Configuration file (default: the built-in one).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Runs the graph in one thread at logical time (the oracle) and prints its digest.
    Sim(Common),
    /// Runs the graph as one process per task.
    Launch {
        #[command(flatten)]
        common: Common,
        /// Real time (wall clock, the start gate) or lockstep (logical time, equal to sim).
        #[arg(long, value_enum, default_value = "realtime")]
        mode: Mode,
        /// Runs the graph over the hosts of this file (TOML: `[[hosts]]`), each in its
        /// own network namespace, the edges between hosts over Zenoh.
        #[arg(long, value_name = "FILE")]
        hosts: Option<PathBuf>,
    },
    /// One host's share of a multi-host run (started by `launch --hosts`).
    #[command(hide = true)]
    Node(crate::hosts::node::NodeArgs),
    /// Re-runs the timing logs of a real-time run and compares its digest.
    Replay {
        /// The run folder (with report.json, config.resolved.json, timing/).
        dir: PathBuf,
    },
    /// Checks what decides real-time behaviour on this machine and says what to change.
    Doctor(crate::doctor::DoctorArgs),
    /// One task process of a launch (started by the launcher).
    #[command(hide = true)]
    Task(TaskArgs),
}

/// Runs the command line of `A` and returns the process's exit code.
pub fn main<A: CliApp>() -> ExitCode {
    let m = Cli::command().name(A::NAME).bin_name(A::NAME).get_matches();
    let cli = match Cli::from_arg_matches(&m) {
        Ok(c) => c,
        Err(e) => e.exit(),
    };
    let r = match cli.cmd {
        Cmd::Sim(c) => sim::<A>(&c),
        Cmd::Launch {
            common,
            mode,
            hosts: None,
        } => launch_cmd::<A>(&common, mode),
        Cmd::Launch {
            common,
            mode,
            hosts: Some(file),
        } => hosts_cmd::<A>(&common, mode, &file),
        Cmd::Node(args) => node_cmd::<A>(&args),
        Cmd::Replay { dir } => replay::<A>(&dir),
        Cmd::Doctor(args) => crate::doctor::command(&args).map(ExitCode::from),
        Cmd::Task(args) => {
            let stop = crate::supervisor::install_stop_handler();
            match app::task_main::<A>(&args, stop) {
                Ok(()) => Ok(ExitCode::SUCCESS),
                Err(e) => {
                    eprintln!("{} task {}: {e}", A::NAME, args.name);
                    Ok(ExitCode::from(1))
                }
            }
        }
    };
    match r {
        Ok(code) => code,
        Err(msg) => {
            eprintln!("{}: {}", A::NAME, one_line(&msg));
            ExitCode::from(2)
        }
    }
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// The configuration of `c` and where it came from (for messages).
fn config<A: CliApp>(c: &Common) -> Result<(A::Config, String), String> {
    let (mut cfg, source) = match &c.config {
        None => (A::default_config(), "built-in configuration".to_string()),
        Some(p) => (
            A::load_config(p).map_err(|e| format!("{}: {e}", p.display()))?,
            p.display().to_string(),
        ),
    };
    if let Some(d) = c.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(format!(
                "--duration {d}: must be a positive number of seconds"
            ));
        }
        A::set_duration(&mut cfg, d);
    }
    Ok((cfg, source))
}

fn write_json(path: &Path, v: &impl serde::Serialize) -> Result<(), String> {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).map_err(|e| format!("cannot create {}: {e}", d.display()))?;
    }
    let bytes = serde_json::to_vec_pretty(v).map_err(|e| format!("{}: {e}", path.display()))?;
    std::fs::write(path, bytes).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// `summary.json` of `sim`.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct Summary {
    duration_s: f64,
    ticks: u64,
    wall_s: f64,
    output_digest: String,
    tasks: Vec<SummaryRow>,
}

#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct SummaryRow {
    name: String,
    kind: String,
    period_ns: u64,
    steps: u64,
    digest: String,
    extras: Option<serde_json::Value>,
}

fn sim<A: CliApp>(c: &Common) -> Result<ExitCode, String> {
    let (cfg, source) = config::<A>(c)?;
    let mut run = app::run_inprocess::<A>(&cfg, &BuildEnv::default())
        .map_err(|e| format!("{source}: {e}"))?;
    let o = A::run_options(&cfg);
    let rows: Vec<SummaryRow> = run
        .graph
        .spec
        .tasks
        .iter()
        .enumerate()
        .map(|(i, t)| SummaryRow {
            name: t.name.clone(),
            kind: t.kind.clone(),
            period_ns: t.period_ns,
            steps: run.outcome.steps[i],
            digest: format!("{:016x}", run.outcome.digests[i]),
            extras: run.tasks[i].report(),
        })
        .collect();
    let s = Summary {
        duration_s: o.duration_s,
        ticks: run.outcome.ticks,
        wall_s: run.outcome.wall_s,
        output_digest: run.outcome.output_digest.clone(),
        tasks: rows,
    };
    println!(
        "{} sim: {} ticks ({} s) in {:.3} s",
        A::NAME,
        s.ticks,
        s.duration_s,
        s.wall_s
    );
    for r in &s.tasks {
        println!(
            "  {:<12} {:<10} {:>9.3} ms  {:>7} steps  {}{}",
            r.name,
            r.kind,
            r.period_ns as f64 * 1e-6,
            r.steps,
            r.digest,
            extras_text(&r.extras)
        );
    }
    println!("output_digest {}", s.output_digest);
    if let Some(dir) = &c.out {
        let p = dir.join("summary.json");
        write_json(&p, &s)?;
        println!("wrote {}", p.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn extras_text(v: &Option<serde_json::Value>) -> String {
    match v {
        Some(serde_json::Value::Object(m)) => {
            let parts: Vec<String> = m
                .iter()
                .map(|(k, v)| match v.as_f64() {
                    Some(x) => format!("{k}={x:.6}"),
                    None => format!("{k}={v}"),
                })
                .collect();
            format!("  {}", parts.join(" "))
        }
        Some(v) => format!("  {v}"),
        None => String::new(),
    }
}

/// A new run folder `runs/<local time>-<name>-<mode>/` ([`crate::run_folder`]), created.
fn default_out(name: &str, mode: Mode) -> Result<PathBuf, String> {
    let m = match mode {
        Mode::Realtime => "realtime",
        Mode::Lockstep => "lockstep",
    };
    let base = Path::new(crate::run_folder::DEFAULT_RUNS);
    crate::run_folder::create(base, &format!("{name}-{m}"))
        .map_err(|e| format!("cannot create a run folder in {}: {e}", base.display()))
}

fn launch_cmd<A: CliApp>(c: &Common, mode: Mode) -> Result<ExitCode, String> {
    let (cfg, source) = config::<A>(c)?;
    let out = match &c.out {
        Some(o) => o.clone(),
        None => default_out(A::NAME, mode)?,
    };
    let mut opts = LaunchOptions::current_exe(A::NAME).map_err(|e| e.to_string())?;
    A::launch_options(&cfg, &mut opts);
    let r = launch::launch::<A>(&cfg, mode, &out, &opts).map_err(|e| match e {
        launch::LaunchError::App(e) => format!("{source}: {e}"),
        e => e.to_string(),
    })?;
    print_report(&r);
    println!("wrote {}", out.join(launch::REPORT_FILE).display());
    Ok(if r.outcome.is_completed() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

fn hosts_cmd<A: CliApp>(c: &Common, mode: Mode, file: &Path) -> Result<ExitCode, String> {
    let (cfg, _) = config::<A>(c)?;
    let hosts = crate::hosts::HostsFile::load(file).map_err(|e| e.to_string())?;
    let out = c
        .out
        .clone()
        .unwrap_or_else(|| crate::hosts::launcher::default_out(A::NAME));
    let mut opts = LaunchOptions::current_exe(A::NAME).map_err(|e| e.to_string())?;
    A::launch_options(&cfg, &mut opts);
    let r = crate::hosts::launcher::launch_hosts::<A>(&cfg, &hosts, mode, &out, &opts)
        .map_err(|e| e.to_string())?;
    print_hosts_report(&r);
    println!("wrote {}", out.join(launch::REPORT_FILE).display());
    Ok(if r.outcome == "completed" {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// Prints a multi-host report: one line per host, then per task.
pub fn print_hosts_report(r: &crate::hosts::launcher::HostsReport) {
    println!(
        "run over {} hosts: {} in {:.2} s",
        r.hosts.len(),
        r.outcome,
        r.wall_s
    );
    for h in &r.hosts {
        println!(
            "  host {:<10} {:<14} clock offset {:>8} ns (rtt {:>7} ns)  {}",
            h.name,
            h.address,
            h.clock_offset_ns.map_or("-".into(), |o| o.to_string()),
            h.clock_rtt_ns.map_or("-".into(), |o| o.to_string()),
            h.outcome
        );
    }
    println!(
        "  zenoh: {} sent, {} arrived, {} lost, {} dropped by injected faults",
        r.zenoh.sent, r.zenoh.arrived, r.zenoh.lost, r.zenoh.injected_lost
    );
    for t in &r.tasks {
        println!(
            "  {:<12} on {:<10} {:>8} cycles {:>6} misses {:>7} stale",
            t.name, t.host, t.cycles, t.deadline_misses, t.stale_inputs
        );
    }
}

fn node_cmd<A: CliApp>(args: &crate::hosts::node::NodeArgs) -> Result<ExitCode, String> {
    let cfg: A::Config = app::read_config(&args.config).map_err(|e| e.to_string())?;
    let mut opts = LaunchOptions::current_exe(A::NAME).map_err(|e| e.to_string())?;
    A::launch_options(&cfg, &mut opts);
    let r = crate::hosts::node::node::<A>(args, opts).map_err(|e| e.to_string())?;
    print_report(&r);
    Ok(if r.outcome.is_completed() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

fn print_report(r: &Report) {
    println!(
        "run ({}): {} in {:.2} s",
        match r.mode {
            Mode::Realtime => "real time",
            Mode::Lockstep => "lockstep",
        },
        r.outcome,
        r.wall_s
    );
    println!(
        "  {:<12} {:>9} {:>8} {:>6} {:>9} {:>9} {:>9}  digest",
        "task", "period ms", "cycles", "misses", "jit p50", "jit p99", "jit max"
    );
    for t in &r.tasks {
        println!(
            "  {:<12} {:>9.3} {:>8} {:>6} {:>7.1}us {:>7.1}us {:>7.1}us  {}{}",
            t.name,
            t.period_ns as f64 * 1e-6,
            t.cycles,
            t.deadline_misses,
            t.jitter.p50_ns as f64 * 1e-3,
            t.jitter.p99_ns as f64 * 1e-3,
            t.jitter.max_ns as f64 * 1e-3,
            t.digest.as_deref().unwrap_or("-"),
            extras_text(&t.extras)
        );
        if let Some(e) = &t.error {
            println!("    error: {e}");
        }
    }
    println!(
        "output_digest {}",
        r.output_digest
            .as_deref()
            .unwrap_or("(incomplete: a task wrote no result)")
    );
}

fn replay<A: CliApp>(dir: &Path) -> Result<ExitCode, String> {
    let report = Report::read(dir).map_err(|e| e.to_string())?;
    if report.mode != Mode::Realtime {
        return Err(format!(
            "{}: `mode` is lockstep: only a real-time run has timing logs to replay (a lockstep run equals `sim`)",
            dir.join(launch::REPORT_FILE).display()
        ));
    }
    let cfg_path = dir.join(launch::CONFIG_FILE);
    let cfg: A::Config = app::read_config(&cfg_path).map_err(|e| e.to_string())?;
    let (graph, mut tasks) = app::build::<A>(&cfg, &BuildEnv::default())
        .map_err(|e| format!("{}: {e}", cfg_path.display()))?;
    let t0 = std::time::Instant::now();
    // The run's injected timing faults replay too (each injector is deterministic).
    let inject = A::run_options(&cfg).inject;
    let o = crate::exec::replay::replay(&graph, &mut tasks, dir, &inject)
        .map_err(|e| format!("{}: {e}", dir.display()))?;
    let wall = t0.elapsed().as_secs_f64();
    let total: u64 = o.steps.iter().sum();
    println!(
        "{} replay of {}: {total} steps in {wall:.3} s",
        A::NAME,
        dir.display()
    );
    for (i, t) in graph.spec.tasks.iter().enumerate() {
        let run_d = report.tasks.get(i).and_then(|r| r.digest.clone());
        let mine = format!("{:016x}", o.digests[i]);
        let mark = match &run_d {
            Some(d) if *d == mine => "equal",
            Some(_) => "DIFFERS",
            None => "(no digest in the run)",
        };
        println!("  {:<12} {:>7} steps  {mine}  {mark}", t.name, o.steps[i]);
    }
    if o.truncated {
        println!("  (a timing log was truncated: only its logged beginning was replayed)");
    }
    let run_digest = report.output_digest.as_deref().unwrap_or("-");
    println!("output_digest {} (run: {run_digest})", o.output_digest);
    if run_digest == o.output_digest {
        println!("replay reproduces the run");
        Ok(ExitCode::SUCCESS)
    } else {
        println!("replay DIFFERS from the run");
        Ok(ExitCode::from(1))
    }
}
