//! `flotilla launch`: starts the processes of the graph (2N + 3: the same binary, as
//! `flotilla task ...`, each running the runtime's generic loop) with one common epoch, supervises them, stops them all on Ctrl-C or
//! SIGTERM within a second, and writes the report.

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use flotilla_ipc_types::{service, StatusBlock};
use flotilla_runtime::app::{result_path, TaskResult};
use flotilla_runtime::block::StateBlob;
use flotilla_runtime::clock::now_ns;
pub use flotilla_runtime::exec::process::Mode;
use flotilla_runtime::metrics::{LatencyRecorder, Percentiles, TaskMetrics};
use flotilla_runtime::rt::machine_info;
use flotilla_runtime::supervisor::{ChildEvent, ChildSpec, SpawnOptions, Supervisor};
use flotilla_runtime::transport::{Subscriber, Transport};
use flotilla_runtime::{cleanup_stale, install_stop_handler, RunId};
use flotilla_tasks::roles::PlantReport;
use serde_json::json;

use crate::config::Config;
use crate::exec::graph::{self, Role, TaskInstance};
use crate::exec::inprocess;
use crate::record::RecorderResult;
use crate::sim::{self, Overrides};

/// Tag of this project's runs in /dev/shm and /tmp/flotilla-<euid>.
pub const RUN_TAG: &str = "fl";

/// How a launch ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Ending {
    /// Every task ran to the end.
    Completed,
    /// Ctrl-C or SIGTERM.
    Interrupted,
    /// A task failed, died or stopped publishing.
    Failed(String),
}

/// What `flotilla soak` checks, beside everything `launch` reports.
#[derive(Debug, Clone, clap::Args)]
pub struct SoakOptions {
    /// Seconds between resource checks (RSS and open descriptors of every process).
    #[arg(long, default_value_t = 60.0)]
    pub check_every: f64,
    /// Largest acceptable deadline-miss rate over all tasks, in misses per million cycles.
    #[arg(long, default_value_t = 20_000.0)]
    pub max_miss_ppm: f64,
    /// Largest acceptable growth of a process's resident memory between the first and the
    /// last check (KiB).
    #[arg(long, default_value_t = 1024)]
    pub max_rss_growth_kib: u64,
}

/// Resident memory (KiB) and open file descriptors of one process, from /proc.
fn resources(pid: u32) -> Option<(u64, u64)> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let rss = status
        .lines()
        .find(|l| l.starts_with("VmRSS:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()?;
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count() as u64;
    Some((rss, fds))
}

/// One resource check of every task.
#[derive(Debug, Clone, serde::Serialize)]
struct Check {
    t_s: f64,
    /// (task, rss KiB, fds); None when the process was gone.
    tasks: Vec<(String, Option<(u64, u64)>)>,
}

fn pct_json(p: &Percentiles) -> serde_json::Value {
    json!({"p50": p.p50, "p99": p.p99, "p999": p.p999, "max": p.max, "mean": p.mean, "count": p.count})
}

/// The command line of every task (the same binary, `flotilla task ...`).
fn child_specs(
    cfg: &Config,
    mode: Mode,
    dir: &Path,
    run: &RunId,
    epoch_ns: u64,
    tasks: &[TaskInstance],
) -> Result<Vec<ChildSpec>> {
    let exe = std::env::current_exe().context("cannot find the flotilla executable")?;
    let cfg_path = dir.join("config.resolved.json");
    std::fs::write(&cfg_path, serde_json::to_vec_pretty(cfg)?)
        .with_context(|| format!("cannot write {}", cfg_path.display()))?;
    std::fs::create_dir_all(dir.join("tasks"))?;
    let mode_s = match mode {
        Mode::Realtime => "realtime",
        Mode::Lockstep => "lockstep",
    };
    Ok(tasks
        .iter()
        .map(|t| {
            ChildSpec::new(
                t.name.clone(),
                exe.clone(),
                [
                    "task".to_string(),
                    "--name".into(),
                    t.name.clone(),
                    "--config".into(),
                    cfg_path.display().to_string(),
                    "--prefix".into(),
                    run.prefix.clone(),
                    "--root".into(),
                    run.root.display().to_string(),
                    "--epoch-ns".into(),
                    epoch_ns.to_string(),
                    "--mode".into(),
                    mode_s.into(),
                    "--out".into(),
                    dir.display().to_string(),
                ],
            )
        })
        .collect())
}

/// One outage of a task: it died or went silent, and (perhaps) came back.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Outage {
    /// Task name.
    pub task: String,
    /// What happened.
    pub cause: String,
    /// When the launcher noticed (s since the epoch).
    pub noticed_s: f64,
    /// The process died (else it went silent).
    pub died: bool,
    /// When a replacement was started (s), for a death.
    pub restarted_s: Option<f64>,
    /// When the task published again (s).
    pub recovered_s: Option<f64>,
}

/// What supervision collects beside the ending.
#[derive(Default)]
struct Supervision {
    checks: Vec<Check>,
    outages: Vec<Outage>,
    restarts: std::collections::BTreeMap<String, u32>,
    /// Current pid of every task.
    pids: Vec<(String, u32)>,
    /// Real time: from spawning the tasks until the last was ready (the start gate).
    startup_s: Option<f64>,
}

/// Refuses a configuration whose cycle is shorter than a task's measured execution time.
fn check_fits(cfg: &Config) -> Result<()> {
    {
        // A cycle shorter than the work it must hold is refused before anything starts.
        let med = inprocess::measure_step_ns(cfg, 200)?;
        let period = graph::period_ns(cfg);
        for (kind, ns) in ["plant", "sensor", "observer", "controller"]
            .iter()
            .zip(med)
        {
            let t = match *kind {
                "plant" => &cfg.graph.tasks.plant,
                "sensor" => &cfg.graph.tasks.sensor,
                "observer" => &cfg.graph.tasks.observer,
                _ => &cfg.graph.tasks.controller,
            };
            let deadline = t.deadline_us.map(|d| (d * 1e3) as u64).unwrap_or(period);
            if ns >= deadline {
                anyhow::bail!(
                    "configuration: `step` = {} s: the {kind}'s measured execution time ({:.1} us, median of 200 steps in-process) does not fit its {} of {:.1} us; allowed is a longer step or a lighter task",
                    cfg.step,
                    ns as f64 / 1e3,
                    if t.deadline_us.is_some() { format!("graph.tasks.{kind}.deadline_us") } else { "period".into() },
                    deadline as f64 / 1e3
                );
            }
        }
    }
    Ok(())
}

/// Runs the graph and returns how it ended (the report is written in every case).
pub fn launch(o: &Overrides, mode: Mode) -> Result<Ending> {
    launch_with(o, mode, None).map(|(e, _)| e)
}

/// [`launch`], with the soak checks when `soak` is given; the bool is "every soak check
/// passed" (true without soak).
pub fn launch_with(
    o: &Overrides,
    mode: Mode,
    soak: Option<&SoakOptions>,
) -> Result<(Ending, bool)> {
    let cfg = o.resolve()?;
    if mode == Mode::Realtime {
        check_fits(&cfg)?;
    }
    if mode == Mode::Lockstep && cfg.steps() < 2 {
        // With one step every task exits right after its only publication, and a consumer
        // whose first `receive` comes after its producer has gone never maps the producer's
        // memory: the sample is lost and the run would wait 10 s and fail. From step 1 on,
        // every consumer has received from every producer at step 0, before any producer
        // can finish (docs/architecture.md 3.2).
        anyhow::bail!(
            "`duration` = {} s is {} step of {} s: a lockstep run needs at least 2 steps (duration >= {} s)",
            cfg.duration,
            cfg.steps(),
            cfg.step,
            2.0 * cfg.step
        );
    }
    let dir = o.out_dir("launch")?;
    let stop = install_stop_handler();
    flotilla_runtime::transport::quiet_iceoryx2_logs();
    let removed = cleanup_stale(RUN_TAG);
    if !removed.is_empty() {
        eprintln!(
            "flotilla: removed {} leftovers of earlier runs that were killed",
            removed.len()
        );
    }
    let run = RunId::new_unique(RUN_TAG);
    // The tasks create it too; doing it here first fails once, with one message, instead of
    // in every task.
    std::fs::create_dir_all(&run.root)
        .with_context(|| format!("cannot create the run's root folder {}", run.root.display()))?;
    // Like cyclictest: keep the CPUs out of deep idle states for the whole run.
    let pm_qos = match flotilla_runtime::rt::request_cpu_latency(0) {
        Ok(f) => Ok(f),
        Err(e) => {
            eprintln!("flotilla: warning: {e}; wake-ups from idle may be slower");
            Err(e)
        }
    };
    let tasks = graph::instances(&cfg, mode);
    // Real time: the start gate fixes T0 once every process is ready (flotilla_runtime::gate).
    // Lockstep: every step waits for its inputs, so a fixed allowance does.
    let gated = mode == Mode::Realtime;
    let startup = Duration::from_millis(400 + 40 * tasks.len() as u64);
    let mut epoch_ns = now_ns() + startup.as_nanos() as u64;
    let started = Instant::now();
    let mut specs = match child_specs(&cfg, mode, &dir, &run, epoch_ns, &tasks) {
        Ok(s) => s,
        Err(e) => {
            run.cleanup();
            return Err(e);
        }
    };
    let mut first = specs.clone();
    let mut options = task_spawn_options();
    if gated {
        for s in &mut first {
            s.args.push("--start-gate".into());
        }
        options.pipe_stdin = true;
    }
    let mut sup = match Supervisor::spawn_with(first, &options) {
        Ok(s) => s,
        Err(e) => {
            run.cleanup();
            return Err(e.into());
        }
    };
    let mut gate = Gate::default();
    if gated {
        let timeout = Duration::from_secs_f64(cfg.graph.startup_timeout_s);
        gate = open_gate(&mut sup, &run, &tasks, timeout, stop);
        epoch_ns = gate.epoch_ns;
        // Restarts join at the epoch the gate fixed.
        for s in &mut specs {
            set_epoch_arg(s, epoch_ns);
        }
    }
    let pids = sup.pids();
    eprintln!(
        "flotilla: {} processes ({} mode), run prefix {}, output {}",
        pids.len(),
        if mode == Mode::Realtime {
            "real-time"
        } else {
            "lockstep"
        },
        run.prefix,
        dir.display()
    );
    let mut sv = Supervision {
        pids: pids.clone(),
        ..Default::default()
    };
    sv.startup_s = gate.startup_s;
    let ending = match gate.failure.take() {
        Some(e) => e,
        None => supervise(
            &cfg,
            mode,
            &mut sup,
            &run,
            epoch_ns,
            &tasks,
            &specs,
            &dir,
            stop,
            soak,
            &mut sv,
            std::mem::take(&mut gate.early),
        ),
    };
    // Children write their results on the way out; give them the grace period, then make sure.
    let stopping = Instant::now();
    let events = sup.terminate_all(Duration::from_millis(700));
    let stop_ms = stopping.elapsed().as_secs_f64() * 1e3;
    // A run whose tasks all exited cleanly but one left no result did not really complete.
    let mut ending = ending;
    if ending == Ending::Completed {
        if let Some(t) = tasks.iter().find(|t| !result_path(&dir, &t.name).exists()) {
            ending = Ending::Failed(format!("task {} wrote no result", t.name));
        }
    }
    drop(sup);
    let wall = started.elapsed().as_secs_f64();
    let report = build_report(
        &cfg,
        mode,
        &dir,
        &run,
        &tasks,
        &sv,
        &ending,
        &events,
        wall,
        stop_ms,
        soak,
        pm_qos.is_ok(),
    );
    drop(pm_qos);
    run.cleanup();
    let left = run.leftovers();
    if !left.is_empty() {
        eprintln!("flotilla: warning: could not remove {left:?}");
    }
    let soak_ok = report?;
    match crate::plots::write_plots(&dir) {
        Ok(p) => println!("wrote {} plots in {}/plots", p.len(), dir.display()),
        Err(e) => eprintln!("flotilla: warning: no plots: {e:#}"),
    }
    match crate::report_md::write_report_md(&dir) {
        Ok(p) => println!("wrote {}", p.display()),
        Err(e) => eprintln!("flotilla: warning: no report.md: {e:#}"),
    }
    Ok((ending, soak_ok))
}

/// What the plant, the controllers and the recorder report together: the run's control
/// figures and the sensor-to-actuator path.
struct PlantView {
    latency: LatencyRecorder,
    pickup: LatencyRecorder,
    vessels: Vec<flotilla_tasks::metrics::ControlMetrics>,
    fleet: flotilla_tasks::metrics::ControlMetrics,
    dropped_rows: u64,
    failsafe_engagements: u64,
    failsafe_cycles: u64,
    true_constraint_ratio: f64,
    failsafe_constraint_ratio: f64,
}

/// The plant's, controllers' and recorder's results as one view; `None` when the plant or
/// the recorder left none.
fn plant_view(results: &[(String, Option<TaskResult>)]) -> Result<Option<PlantView>> {
    let get = |name: &str| {
        results
            .iter()
            .find(|(n, _)| n == name)
            .and_then(|(_, r)| r.as_ref())
    };
    let (Some(p), Some(rec)) = (get("plant"), get("recorder")) else {
        return Ok(None);
    };
    let pr: PlantReport = match p.extras.clone().map(serde_json::from_value) {
        Some(Ok(r)) => r,
        _ => return Ok(None),
    };
    let rr: RecorderResult = match rec.extras.clone().map(serde_json::from_value) {
        Some(Ok(r)) => r,
        _ => return Ok(None),
    };
    // Sensor to actuator: a command acts from its publication (the sea), so the
    // controllers' sample-to-publication latency is the path's.
    let mut latency = LatencyRecorder::new();
    for (_, r) in results {
        if let Some(r) = r.as_ref().filter(|r| r.kind == "controller") {
            latency.merge(&LatencyRecorder::decode(&r.latency)?)?;
        }
    }
    Ok(Some(PlantView {
        latency,
        pickup: LatencyRecorder::decode(&p.pickup)?,
        vessels: rr.vessels,
        fleet: rr.fleet,
        dropped_rows: rr.dropped_rows,
        failsafe_engagements: pr.failsafe_engagements,
        failsafe_cycles: pr.failsafe_cycles,
        true_constraint_ratio: pr.true_constraint_ratio,
        failsafe_constraint_ratio: pr.failsafe_constraint_ratio,
    }))
}

/// Restart delay before attempt `n` (0-based): the backoff doubled each time, at most 2 s.
fn backoff(cfg: &Config, n: u32) -> Duration {
    Duration::from_millis((cfg.graph.restart_backoff_ms << n.min(10)).min(2000))
}

/// What the start gate gave: the epoch, how long start-up took, children that ended
/// before it opened (handed on to the supervise loop), or why the run cannot start.
#[derive(Debug, Default)]
struct Gate {
    epoch_ns: u64,
    startup_s: Option<f64>,
    early: Vec<ChildEvent>,
    failure: Option<Ending>,
}

/// Waits until every task announced readiness (or one ended, or the time ran out, or a
/// stop was requested), then fixes T0 a margin from now (50 ms + 2 ms per task: the
/// tasks only have to wake and start their timers) and sends it to every task.
fn open_gate(
    sup: &mut Supervisor,
    run: &RunId,
    tasks: &[TaskInstance],
    timeout: Duration,
    stop: &std::sync::atomic::AtomicBool,
) -> Gate {
    let spawned = Instant::now();
    let names: Vec<&str> = tasks.iter().map(|t| t.name.as_str()).collect();
    let mut gate = Gate::default();
    loop {
        let waiting = flotilla_runtime::gate::not_ready(&run.root, names.iter().copied());
        if waiting.is_empty() {
            break;
        }
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            gate.failure = Some(Ending::Interrupted);
            break;
        }
        gate.early.extend(sup.poll());
        if !gate.early.is_empty() {
            // The supervise loop reports (or restarts) it; the others start as planned.
            break;
        }
        if spawned.elapsed() > timeout {
            gate.failure = Some(Ending::Failed(format!(
                "{} not ready (ports open) within graph.startup_timeout_s = {} s of being started: {}",
                if waiting.len() == 1 { "a task was" } else { "tasks were" },
                timeout.as_secs_f64(),
                waiting.join(", ")
            )));
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    gate.startup_s = Some(spawned.elapsed().as_secs_f64());
    let margin = Duration::from_millis(50 + 2 * tasks.len() as u64);
    gate.epoch_ns = now_ns() + margin.as_nanos() as u64;
    for name in &names {
        if let Some(mut stdin) = sup.take_stdin(name) {
            if gate.failure.is_none() {
                // A task that died meanwhile shows in the supervise loop; EPIPE is moot.
                let _ = flotilla_runtime::gate::send_epoch(&mut stdin, gate.epoch_ns);
            }
            // Dropped: closed. Without an epoch a waiting task reads end-of-file and
            // leaves with an error at once, instead of waiting for SIGKILL.
        }
    }
    gate
}

/// Sets a task command line's `--epoch-ns` value.
fn set_epoch_arg(spec: &mut ChildSpec, epoch_ns: u64) {
    if let Some(i) = spec.args.iter().position(|a| a == "--epoch-ns") {
        if let Some(v) = spec.args.get_mut(i + 1) {
            *v = epoch_ns.to_string();
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn supervise(
    cfg: &Config,
    mode: Mode,
    sup: &mut Supervisor,
    run: &RunId,
    epoch_ns: u64,
    tasks: &[TaskInstance],
    specs: &[ChildSpec],
    dir: &Path,
    stop: &std::sync::atomic::AtomicBool,
    soak: Option<&SoakOptions>,
    sv: &mut Supervision,
    mut early: Vec<ChildEvent>,
) -> Ending {
    let tr = Transport::open(run, "launcher");
    let mut next_check = soak.map(|o| o.check_every.max(1.0).min(cfg.duration - 1.0).max(0.5));
    let mut status: Vec<(String, Option<Subscriber<StatusBlock>>, u64, Instant)> = tasks
        .iter()
        .map(|t| {
            let s = tr
                .as_ref()
                .ok()
                .and_then(|tr| tr.subscriber(&service::status(&t.name)).ok());
            (t.name.clone(), s, u64::MAX, Instant::now())
        })
        .collect();
    // The latest state of every restartable task, kept to resume a replacement from.
    let restartable = |t: &TaskInstance| {
        mode == Mode::Realtime
            && cfg.graph.restart
            && matches!(t.role, Role::Controller | Role::Observer)
    };
    let mut saved_state: Vec<(String, Subscriber<StateBlob>)> = Vec::new();
    if let Ok(tr) = &tr {
        for t in tasks.iter().filter(|t| restartable(t)) {
            if let Ok(s) = tr.subscriber(&service::state(&t.name)) {
                saved_state.push((t.name.clone(), s));
            }
        }
    }
    let mut pending: Vec<(String, Instant)> = Vec::new();
    let duration = Duration::from_secs_f64(cfg.duration);
    let start_wait = Duration::from_nanos(epoch_ns.saturating_sub(now_ns()));
    let t0 = Instant::now();
    let since_epoch = |t0: Instant| t0.elapsed().as_secs_f64() - start_wait.as_secs_f64();
    let hard_end =
        start_wait + duration + Duration::from_secs(if mode == Mode::Lockstep { 3600 } else { 10 });
    // Lockstep tasks may legitimately wait on a loaded machine; a dead one is noticed by
    // its exit, a stuck one by its own 10 s input timeout.
    let watchdog = match mode {
        Mode::Realtime => Duration::from_millis(cfg.graph.watchdog_ms),
        Mode::Lockstep => Duration::from_millis(cfg.graph.watchdog_ms.max(15_000)),
    };
    let mut last_progress = Instant::now();
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let mut exited = 0usize;
    loop {
        std::thread::sleep(Duration::from_millis(20));
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            eprintln!();
            return Ending::Interrupted;
        }
        for (_, s) in saved_state.iter_mut() {
            let _ = s.latest();
        }
        let elapsed = t0.elapsed();
        let in_run = elapsed < start_wait + duration;
        let mut events = std::mem::take(&mut early);
        events.extend(sup.poll());
        for ev in events {
            if ev.success() {
                exited += 1;
                continue;
            }
            let what = match &ev {
                ChildEvent::Exited { name, code } => format!("task {name} exited with code {code}"),
                ChildEvent::Signaled { name, signal } => {
                    format!("task {name} was killed by signal {signal}")
                }
            };
            let task = tasks.iter().find(|t| t.name == ev.name());
            let n = sv.restarts.get(ev.name()).copied().unwrap_or(0);
            if let Some(t) = task.filter(|t| restartable(t) && in_run && n < cfg.graph.max_restarts)
            {
                eprintln!(
                    "\rflotilla: {what}; restarting it in {} ms (restart {} of at most {})",
                    backoff(cfg, n).as_millis(),
                    n + 1,
                    cfg.graph.max_restarts
                );
                sv.outages.push(Outage {
                    task: t.name.clone(),
                    cause: what,
                    died: true,
                    noticed_s: since_epoch(t0),
                    restarted_s: None,
                    recovered_s: None,
                });
                pending.push((t.name.clone(), Instant::now() + backoff(cfg, n)));
                continue;
            }
            eprintln!();
            return Ending::Failed(what);
        }
        // Restarts that are due: resume from the last published state.
        let mut i = 0;
        while i < pending.len() {
            if Instant::now() < pending[i].1 {
                i += 1;
                continue;
            }
            let (name, _) = pending.remove(i);
            let n = sv.restarts.entry(name.clone()).or_insert(0);
            *n += 1;
            let saved = saved_state
                .iter()
                .find(|(t, _)| *t == name)
                .and_then(|(_, s)| s.held().map(|b| b.to_file_bytes()));
            let mut spec = specs
                .iter()
                .find(|s| s.name == name)
                .expect("known task")
                .clone();
            spec.args.push("--join".into());
            if let Some(bytes) = saved {
                let path = dir.join("resume").join(format!("{name}-{n}.state"));
                if std::fs::create_dir_all(path.parent().expect("has parent"))
                    .and_then(|_| std::fs::write(&path, bytes))
                    .is_ok()
                {
                    spec.args.push("--resume".into());
                    spec.args.push(path.display().to_string());
                }
            }
            match sup.add(spec, &task_spawn_options()) {
                Ok(pid) => {
                    if let Some(p) = sv.pids.iter_mut().find(|(t, _)| *t == name) {
                        p.1 = pid;
                    }
                    if let Some(o) = sv.outages.iter_mut().rev().find(|o| o.task == name) {
                        o.restarted_s = Some(since_epoch(t0));
                    }
                }
                Err(e) => return Ending::Failed(format!("cannot restart {name}: {e}")),
            }
        }
        if exited == tasks.len() {
            if tty {
                eprintln!();
            }
            return Ending::Completed;
        }
        if elapsed > hard_end {
            return Ending::Failed(format!(
                "the run did not end within {:.0} s of its planned end",
                (hard_end - start_wait - duration).as_secs_f64()
            ));
        }
        if let (Some(o), Some(at)) = (soak, next_check) {
            let run_s = since_epoch(t0);
            if run_s >= at {
                // Checks while every task runs: the last one a second before the end.
                let last = cfg.duration - 1.0;
                let next = at + o.check_every.max(1.0);
                next_check = if at >= last {
                    None
                } else if next > last {
                    Some(last)
                } else {
                    Some(next)
                };
                let c = Check {
                    t_s: run_s,
                    tasks: sv
                        .pids
                        .iter()
                        .map(|(n, p)| (n.clone(), resources(*p)))
                        .collect(),
                };
                let alive = c.tasks.iter().filter(|t| t.1.is_some()).count();
                let rss: u64 = c.tasks.iter().filter_map(|t| t.1.map(|r| r.0)).sum();
                let fds: u64 = c.tasks.iter().filter_map(|t| t.1.map(|r| r.1)).sum();
                eprintln!("\rsoak check at {run_s:.0} s: {alive}/{} processes alive, resident {:.1} MiB, {fds} open descriptors", c.tasks.len(), rss as f64 / 1024.0);
                sv.checks.push(c);
            }
        }
        // Watchdog, recoveries and progress from the status blocks.
        let (mut misses, mut worst, mut step) = (0u64, 0.0f64, 0u64);
        for (name, sub, last_seq, last_change) in status.iter_mut() {
            let Some(sub) = sub else { continue };
            if let Ok(Some(s)) = sub.latest() {
                if s.header.seq != *last_seq {
                    *last_seq = s.header.seq;
                    *last_change = Instant::now();
                    if let Some(o) = sv
                        .outages
                        .iter_mut()
                        .rev()
                        .find(|o| o.task == *name && o.recovered_s.is_none())
                    {
                        // A replaced task is back once its replacement publishes; a
                        // silent one once it publishes again.
                        let back = !o.died || o.restarted_s.is_some();
                        if back {
                            o.recovered_s = Some(since_epoch(t0));
                            eprintln!("\rflotilla: task {name} publishes again ({:.3} s after the outage was noticed)", since_epoch(t0) - o.noticed_s);
                        }
                    }
                }
                misses += s.deadline_misses;
                worst = worst.max(s.gauge);
                if name == "plant" {
                    step = s.header.step;
                }
            }
            let running = elapsed > start_wait + Duration::from_millis(500)
                && (mode == Mode::Lockstep || in_run);
            let silent = last_change.elapsed() > watchdog + Duration::from_millis(500);
            if running && silent {
                let task = tasks.iter().find(|t| t.name == *name).expect("known");
                let restarting = pending.iter().any(|(p, _)| p == name);
                if restartable(task) {
                    let open = sv
                        .outages
                        .iter()
                        .any(|o| o.task == *name && o.recovered_s.is_none());
                    if !open && !restarting {
                        eprintln!("\rflotilla: task {name} stopped publishing (silent for more than {} ms); the plant applies the fail-safe", watchdog.as_millis());
                        sv.outages.push(Outage {
                            task: name.clone(),
                            cause: format!(
                                "stopped publishing for more than {} ms",
                                watchdog.as_millis()
                            ),
                            died: false,
                            noticed_s: since_epoch(t0),
                            restarted_s: None,
                            recovered_s: None,
                        });
                    }
                } else {
                    return Ending::Failed(format!(
                        "task {name} stopped publishing (silent for more than {} ms)",
                        watchdog.as_millis()
                    ));
                }
            }
        }
        if last_progress.elapsed() > Duration::from_millis(if tty { 250 } else { 5000 }) {
            last_progress = Instant::now();
            let t = step as f64 * cfg.step;
            let line = format!(
                "  t = {t:6.2} / {:.1} s   deadline misses {misses}   worst |z|/bound {worst:.3}",
                cfg.duration
            );
            if tty {
                eprint!("\r{line}");
            } else {
                eprintln!("{line}");
            }
        }
    }
}

fn read_results(dir: &Path, tasks: &[TaskInstance]) -> Vec<(String, Option<TaskResult>)> {
    tasks
        .iter()
        .map(|t| {
            let r = std::fs::read(result_path(dir, &t.name))
                .ok()
                .and_then(|b| serde_json::from_slice::<TaskResult>(&b).ok());
            (t.name.clone(), r)
        })
        .collect()
}

#[allow(clippy::too_many_arguments)]
fn build_report(
    cfg: &Config,
    mode: Mode,
    dir: &Path,
    run: &RunId,
    tasks: &[TaskInstance],
    sv: &Supervision,
    ending: &Ending,
    events: &[ChildEvent],
    wall_s: f64,
    stop_ms: f64,
    soak: Option<&SoakOptions>,
    pm_qos: bool,
) -> Result<bool> {
    let results = read_results(dir, tasks);
    let hist_dir = dir.join("histograms");
    std::fs::create_dir_all(&hist_dir)?;
    let mut task_rows = Vec::new();
    let mut all_fifo = true;
    let mut all_affinity = true;
    let mut all_mlock = true;
    let mut warnings = Vec::new();
    let mut errors = Vec::new();
    let mut total_cycles = 0u64;
    let mut total_misses = 0u64;
    for (t, (name, r)) in tasks.iter().zip(&results) {
        let pid = sv
            .pids
            .iter()
            .find(|(n, _)| n == name)
            .map(|p| p.1)
            .unwrap_or(0);
        let Some(r) = r else {
            errors.push(format!(
                "{name}: no result (the process died before writing it)"
            ));
            task_rows.push(json!({"name": name, "pid": pid, "result": null}));
            continue;
        };
        let m = TaskMetrics::from_wire(&r.metrics)?;
        m.write_hgrm(&hist_dir, name)?;
        let s = m.summary();
        let overhead = LatencyRecorder::decode(&r.overhead)
            .map(|l| l.percentiles())
            .ok();
        total_cycles += s.cycles;
        total_misses += s.deadline_misses;
        all_fifo &= r.rt.fifo_granted || t.rt.priority.is_none();
        all_affinity &= r.rt.affinity_granted || t.rt.cpu.is_none();
        all_mlock &= r.rt.mlockall_granted || !t.rt.mlockall;
        for w in &r.rt.warnings {
            warnings.push(format!("{name}: {w}"));
        }
        if let Some(e) = &r.error {
            errors.push(format!("{name}: {e}"));
        }
        task_rows.push(json!({
            "name": name, "pid": r.pid, "cpu": r.cpu,
            "policy": if r.rt.fifo_granted { "SCHED_FIFO" } else { "SCHED_OTHER" },
            "priority": r.priority, "miss_policy": r.policy, "period_ns": r.period_ns, "phase_ns": r.phase_ns,
            "cycles": s.cycles, "deadline_misses": s.deadline_misses, "skipped": s.skipped, "stale_inputs": s.stale_inputs,
            "jitter_ns": pct_json(&s.jitter), "exec_ns": pct_json(&s.exec), "response_ns": pct_json(&s.response),
            "overhead_ns": overhead.as_ref().map(pct_json),
            "lost_inputs": r.lost_inputs,
            "ready_s": r.ready_s,
            "restarts": sv.restarts.get(name).copied().unwrap_or(0),
            "resumed": r.resumed,
            "faults": r.faults,
            "completed": r.completed, "error": r.error, "rt": r.rt,
        }));
    }
    let plant_result = results
        .iter()
        .find(|(n, _)| n == "plant")
        .and_then(|(_, r)| r.as_ref());
    let plant = plant_view(&results)?;
    let loop_s = plant_result.map(|r| r.loop_s);
    let (latency, pickup) = match &plant {
        Some(p) => {
            p.latency.write_hgrm(&hist_dir.join("latency.hgrm"))?;
            p.pickup.write_hgrm(&hist_dir.join("pickup.hgrm"))?;
            (Some(p.latency.percentiles()), Some(p.pickup.percentiles()))
        }
        None => (None, None),
    };
    let digests: Vec<u64> = results
        .iter()
        .map(|(_, r)| r.as_ref().map_or(0, |r| r.digest))
        .collect();
    let output_digest = results
        .iter()
        .all(|(_, r)| r.is_some())
        .then(|| flotilla_runtime::block::combine(&digests));
    // The same configuration at ideal timing, for comparison.
    let ideal = inprocess::run(cfg, None)?;
    let rt_fleet = plant.as_ref().map(|p| p.fleet.clone());
    let until = rt_fleet
        .as_ref()
        .map(|f| {
            f.hgo_convergence_s
                .unwrap_or(cfg.duration)
                .max(f.do_convergence_s.unwrap_or(cfg.duration))
        })
        .unwrap_or(cfg.duration);
    let (mut misses_before, mut jitter_before) = (0u64, 0u64);
    for (_, r) in &results {
        if let Some(r) = r {
            let (m, j) = r.timeline.before(until);
            misses_before += m;
            jitter_before = jitter_before.max(j);
        }
    }
    let mi = machine_info();
    let ending_s = match ending {
        Ending::Completed => "completed".to_string(),
        Ending::Interrupted => "interrupted (SIGINT/SIGTERM)".to_string(),
        Ending::Failed(e) => format!("failed: {e}"),
    };
    let child_events: Vec<String> = events
        .iter()
        .filter(|e| !e.success())
        .map(|e| format!("{e:?}"))
        .collect();
    let report = json!({
        "mode": if mode == Mode::Realtime { "realtime" } else { "lockstep" },
        "outcome": ending_s,
        "errors": errors,
        "child_events_at_teardown": child_events,
        "scenario": cfg.scenario,
        "disturbance": sim::disturbance_name(cfg.disturbance.kind),
        "duration_s": cfg.duration,
        "wall_time_s": wall_s,
        "teardown_ms": stop_ms,
        "loop_s": loop_s,
        "realtime_factor": loop_s.map(|l| cfg.duration / l),
        "inprocess_wall_s": ideal.wall_s,
        "period_ns": graph::period_ns(cfg),
        "processes": tasks.len(),
        "config_hash": cfg.hash(),
        "build_id": build_id(),
        "run": {"prefix": run.prefix, "root": run.root},
        "tasks": task_rows,
        "outages": sv.outages,
        "deadline_misses_total": total_misses,
        "cycles_total": total_cycles,
        "latency_ns": latency.as_ref().map(pct_json),
        "pickup_ns": pickup.as_ref().map(pct_json),
        "failsafe_engagements": plant.as_ref().map(|p| p.failsafe_engagements),
        "failsafe_cycles": plant.as_ref().map(|p| p.failsafe_cycles),
        "true_constraint_ratio": plant.as_ref().map(|p| p.true_constraint_ratio),
        "failsafe_constraint_ratio": plant.as_ref().map(|p| p.failsafe_constraint_ratio),
        "dropped_trajectory_rows": plant.as_ref().map(|p| p.dropped_rows),
        "metrics": rt_fleet.as_ref().map(sim::metrics_json),
        "vessels": plant.as_ref().map(|p| p.vessels.iter().map(sim::metrics_json).collect::<Vec<_>>()),
        "timing_vs_convergence": {
            "inprocess": sim::metrics_json(&ideal.fleet),
            "graph": rt_fleet.as_ref().map(sim::metrics_json),
            "observers_converged_by_s": until,
            "deadline_misses_before_convergence": misses_before,
            "worst_jitter_before_convergence_ns": jitter_before,
        },
        "machine": {
            "kernel": mi.kernel, "cpus": mi.cpus, "clocksource": mi.clocksource, "preempt_rt": mi.preempt_rt,
            "cpu_dma_latency_granted": pm_qos,
            "sched_fifo_granted": all_fifo, "affinity_granted": all_affinity, "mlockall_granted": all_mlock,
            "warnings": warnings,
        },
    });
    let mut report = report;
    report["lockstep_wake"] = json!((mode == Mode::Lockstep).then_some(cfg.graph.lockstep_wake));
    report["startup_s"] = json!(sv.startup_s);
    report["output_digest"] = json!(output_digest);
    report["inprocess_output_digest"] = json!(ideal.output_digest);
    let mut soak_ok = true;
    if let Some(o) = soak {
        let (section, ok) = soak_checks(
            o,
            cfg,
            ending,
            &results,
            &sv.checks,
            &sv.outages,
            total_cycles,
            total_misses,
            rt_fleet.as_ref(),
        );
        report["soak"] = section;
        soak_ok = ok;
    }
    sim::write_json(&dir.join("report.json"), &report)?;
    print_report(cfg, mode, &report, &ideal.fleet, rt_fleet.as_ref(), dir);
    if let Some(checks) = report["soak"]["checks"].as_array() {
        println!(
            "soak: {}",
            if soak_ok {
                "every check passed"
            } else {
                "A CHECK FAILED"
            }
        );
        for c in checks {
            println!(
                "  [{}] {}: {}",
                if c["pass"].as_bool() == Some(true) {
                    "pass"
                } else {
                    "FAIL"
                },
                c["name"].as_str().unwrap_or(""),
                c["detail"].as_str().unwrap_or("")
            );
        }
    }
    Ok(soak_ok)
}

/// The soak verdicts: each check with its figures.
#[allow(clippy::too_many_arguments)]
fn soak_checks(
    o: &SoakOptions,
    cfg: &Config,
    ending: &Ending,
    results: &[(String, Option<TaskResult>)],
    checks: &[Check],
    outages: &[Outage],
    cycles: u64,
    misses: u64,
    fleet: Option<&flotilla_tasks::metrics::ControlMetrics>,
) -> (serde_json::Value, bool) {
    let mut out = Vec::new();
    let mut add = |name: &str, pass: bool, detail: String| {
        out.push(json!({"name": name, "pass": pass, "detail": detail}))
    };
    let all_done = results
        .iter()
        .all(|(_, r)| r.as_ref().is_some_and(|r| r.completed));
    let deaths = outages.iter().filter(|o| o.died).count();
    add(
        "no process died",
        *ending == Ending::Completed && all_done && deaths == 0,
        format!(
            "outcome {ending:?}, {deaths} deaths (restarted), {} of {} tasks ran to the end",
            results
                .iter()
                .filter(|(_, r)| r.as_ref().is_some_and(|r| r.completed))
                .count(),
            results.len()
        ),
    );
    // Memory and descriptors: first check against last.
    let (first, last) = (checks.first(), checks.last());
    let mut growth = Vec::new();
    let mut mem_ok = checks.len() >= 2;
    let span_h = match (first, last) {
        (Some(a), Some(b)) => (b.t_s - a.t_s) / 3600.0,
        _ => 0.0,
    };
    if let (Some(a), Some(b)) = (first, last) {
        for ((name, x), (_, y)) in a.tasks.iter().zip(&b.tasks) {
            match (x, y) {
                (Some((r0, f0)), Some((r1, f1))) => {
                    let dr = *r1 as i64 - *r0 as i64;
                    let df = *f1 as i64 - *f0 as i64;
                    mem_ok &= dr <= o.max_rss_growth_kib as i64 && df <= 0;
                    growth.push(json!({"task": name, "rss_kib_first": r0, "rss_kib_last": r1, "rss_growth_kib": dr, "rss_growth_kib_per_hour": if span_h > 0.0 { dr as f64 / span_h } else { 0.0 }, "fds_first": f0, "fds_last": f1}));
                }
                _ => mem_ok = false,
            }
        }
    }
    let worst = growth
        .iter()
        .map(|g| g["rss_growth_kib"].as_i64().unwrap_or(0))
        .max()
        .unwrap_or(0);
    add(
        "memory and descriptors flat",
        mem_ok,
        format!(
            "{} checks; worst resident growth {worst} KiB (limit {}), descriptors unchanged: {}",
            checks.len(),
            o.max_rss_growth_kib,
            growth.iter().all(|g| g["fds_first"] == g["fds_last"])
        ),
    );
    // Samples: every gap in a stream is explained by lateness somewhere (a miss or a stale read).
    let lost: u64 = results
        .iter()
        .filter_map(|(_, r)| r.as_ref().map(|r| r.lost_inputs))
        .sum();
    let stale: u64 = results
        .iter()
        .filter_map(|(_, r)| r.as_ref().map(|r| r.metrics.stale_inputs))
        .sum();
    let skipped: u64 = results
        .iter()
        .filter_map(|(_, r)| r.as_ref().map(|r| r.metrics.skipped))
        .sum();
    // Each late release of a consumer can miss one sample on each of its inputs, and each
    // late release of a producer (a backlog published back to back) one sample for each
    // of its readers.
    let bound: u64 = match graph::graph(cfg) {
        Ok(g) => results
            .iter()
            .filter_map(|(name, r)| Some((g.find(name)?, r.as_ref()?)))
            .map(|(i, r)| {
                let m = &r.metrics;
                let late = m.deadline_misses + m.skipped;
                g.inputs[i].len() as u64 * (late + m.stale_inputs)
                    + g.consumers(i).len() as u64 * late
            })
            .sum(),
        Err(_) => misses + stale + skipped,
    };
    add("no sample lost beyond misses and stale inputs", lost <= bound, format!("{lost} samples overwritten unseen, at most {bound} explained by lateness; {misses} misses, {skipped} skipped releases, {stale} stale inputs counted"));
    let ratio = fleet.map(|f| f.constraint_ratio).unwrap_or(f64::INFINITY);
    add(
        "barrier constraint held",
        ratio < 1.0,
        format!("max |z|/bound = {ratio:.4}"),
    );
    let ppm = if cycles > 0 {
        misses as f64 * 1e6 / cycles as f64
    } else {
        f64::INFINITY
    };
    add(
        "deadline-miss rate",
        ppm <= o.max_miss_ppm,
        format!(
            "{misses} misses in {cycles} cycles = {ppm:.0} per million (limit {})",
            o.max_miss_ppm
        ),
    );
    let pass = out.iter().all(|c| c["pass"] == true);
    (
        json!({"duration_s": cfg.duration, "checks": out, "resources": checks, "growth": growth, "misses_per_million": ppm, "lost_inputs": lost}),
        pass,
    )
}

fn us(v: &serde_json::Value) -> String {
    v.as_u64()
        .map(|x| format!("{:.1}", x as f64 / 1e3))
        .unwrap_or_else(|| "-".into())
}

fn print_report(
    cfg: &Config,
    mode: Mode,
    r: &serde_json::Value,
    ideal: &flotilla_tasks::metrics::ControlMetrics,
    graph_m: Option<&flotilla_tasks::metrics::ControlMetrics>,
    dir: &Path,
) {
    println!(
        "flotilla launch ({}): {} processes, {} s at {} us cycles, outcome: {}",
        r["mode"].as_str().unwrap_or(""),
        r["processes"],
        cfg.duration,
        cfg.step * 1e6,
        r["outcome"].as_str().unwrap_or("")
    );
    let m = &r["machine"];
    println!(
        "machine: kernel {}, {} cpus, clocksource {}, SCHED_FIFO {}, affinity {}, mlockall {}",
        m["kernel"].as_str().unwrap_or(""),
        m["cpus"],
        m["clocksource"].as_str().unwrap_or(""),
        m["sched_fifo_granted"],
        m["affinity_granted"],
        m["mlockall_granted"]
    );
    for w in m["warnings"].as_array().into_iter().flatten() {
        println!("  warning: {}", w.as_str().unwrap_or(""));
    }
    let jit = if mode == Mode::Lockstep {
        "wait"
    } else {
        "jitter"
    };
    println!(
        "{:>14} {:>7} {:>4} {:>11} {:>8} {:>6} {:>6} {:>7} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8}",
        "task",
        "pid",
        "cpu",
        "policy",
        "cycles",
        "miss",
        "skip",
        "stale",
        &format!("{jit} p50"),
        "p99",
        "p99.9",
        "max us",
        "exec p99",
        "resp p99"
    );
    for t in r["tasks"].as_array().into_iter().flatten() {
        if t.get("cycles").is_none() {
            println!(
                "{:>14} {:>7}  (no result)",
                t["name"].as_str().unwrap_or(""),
                t["pid"]
            );
            continue;
        }
        println!(
            "{:>14} {:>7} {:>4} {:>11} {:>8} {:>6} {:>6} {:>7} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8}",
            t["name"].as_str().unwrap_or(""),
            t["pid"].to_string(),
            t["cpu"]
                .as_u64()
                .map(|c| c.to_string())
                .unwrap_or("-".into()),
            t["policy"].as_str().unwrap_or(""),
            t["cycles"].to_string(),
            t["deadline_misses"].to_string(),
            t["skipped"].to_string(),
            t["stale_inputs"].to_string(),
            us(&t["jitter_ns"]["p50"]),
            us(&t["jitter_ns"]["p99"]),
            us(&t["jitter_ns"]["p999"]),
            us(&t["jitter_ns"]["max"]),
            us(&t["exec_ns"]["p99"]),
            us(&t["response_ns"]["p99"])
        );
    }
    if let Some(l) = r["latency_ns"].as_object() {
        println!("sensor-to-actuator latency (sample -> command applied): p50 {} us, p99 {} us, p99.9 {} us, max {} us", us(&l["p50"]), us(&l["p99"]), us(&l["p999"]), us(&l["max"]));
    }
    println!(
        "deadline misses: {} of {} cycles",
        r["deadline_misses_total"], r["cycles_total"]
    );
    if mode == Mode::Lockstep {
        if let (Some(l), Some(f)) = (r["loop_s"].as_f64(), r["realtime_factor"].as_f64()) {
            let ip = r["inprocess_wall_s"].as_f64().unwrap_or(f64::NAN);
            let wake = r["lockstep_wake"].as_str().unwrap_or("?");
            println!("lockstep ({wake} wake-ups): {} s simulated in {l:.3} s ({f:.1}x real time); in-process {ip:.3} s ({:.0}x slower through the graph)", cfg.duration, l / ip);
        }
    }
    let opt = |x: Option<f64>| {
        x.map(|v| format!("{v:.3}"))
            .unwrap_or_else(|| "never".into())
    };
    println!(
        "timing against convergence ({} vs in-process, same configuration):",
        if mode == Mode::Lockstep {
            "lockstep"
        } else {
            "real-time"
        }
    );
    println!(
        "{:>12} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "", "HGO s", "DO s", "t_ix s", "ratio", "IAE x", "IAE y", "IAE psi"
    );
    let row = |name: &str, m: &flotilla_tasks::metrics::ControlMetrics| {
        println!(
            "{:>12} {:>9} {:>9} {:>9} {:>9.4} {:>9.5} {:>9.5} {:>9.5}",
            name,
            opt(m.hgo_convergence_s),
            opt(m.do_convergence_s),
            opt(m.t_ix_s),
            m.constraint_ratio,
            m.iae.x,
            m.iae.y,
            m.iae.psi
        );
    };
    row("in-process", ideal);
    if let Some(g) = graph_m {
        row(
            if mode == Mode::Lockstep {
                "lockstep"
            } else {
                "real-time"
            },
            g,
        );
    }
    let tv = &r["timing_vs_convergence"];
    println!(
        "before the observers converged ({:.3} s): {} deadline misses, worst release jitter {} us",
        tv["observers_converged_by_s"].as_f64().unwrap_or(0.0),
        tv["deadline_misses_before_convergence"],
        us(&tv["worst_jitter_before_convergence_ns"])
    );
    for e in r["errors"].as_array().into_iter().flatten() {
        println!("error: {}", e.as_str().unwrap_or(""));
    }
    println!(
        "wrote {}/report.json, trajectory.csv and histograms/*.hgrm",
        dir.display()
    );
}

/// A fingerprint of the running `flotilla` executable (FNV-1a 64 of its bytes, hex), so
/// `flotilla replay` can tell whether a run was recorded by the same build; None if the
/// executable cannot be read.
pub fn build_id() -> Option<String> {
    let exe = std::env::current_exe().ok()?;
    let bytes = std::fs::read(exe).ok()?;
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    Some(format!("{h:016x}"))
}

/// How task processes are started: [`SpawnOptions::default`], and glibc's restartable
/// sequences (rseq) off (`GLIBC_TUNABLES=glibc.pthread.rseq=0`, appended to any tunables
/// of the launcher's environment unless they set rseq themselves). Nothing in Flotilla uses
/// rseq, and with it registered the kernel updates every process's rseq area on each
/// return to user space after a switch: a lockstep step, 12 switches, measured 1-4 us
/// (5-8 %) faster without (docs/BENCHMARKS.md).
fn task_spawn_options() -> SpawnOptions {
    let mut o = SpawnOptions::default();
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
