//! `flotilla launch` and `flotilla soak`: the paper's side of a launch. The runtime's
//! launcher (`flotilla_runtime::launch`) starts the processes of the graph (2N + 3: the
//! same binary, as `flotilla task ...`), gates, supervises, restarts, tears down and
//! cleans up; this module refuses a cycle too short for its work beforehand, tells the
//! launcher which tasks may be restarted and how, and afterwards builds the paper's
//! report (figures against the in-process run, soak verdicts), plots and report.md.
//!
//! Here: the options and the run, and the view of the plant's and recorder's results with
//! the paper's verdict. Building the report is `report.rs`, the soak verdicts `soak.rs`,
//! the console summary `print.rs`.

mod events;
pub mod junit;
mod print;
mod report;
mod soak;

use std::time::Duration;

use anyhow::Result;
use flotilla_runtime::app::TaskResult;
pub use flotilla_runtime::exec::process::Mode;
pub use flotilla_runtime::launch::{build_id, Ending};
use flotilla_runtime::launch::{LaunchOptions, Restart};
use flotilla_runtime::metrics::LatencyRecorder;
use flotilla_tasks::roles::PlantReport;
use serde_json::json;

use crate::config::Config;
use crate::exec::graph::{self, Role};
use crate::exec::inprocess;
use crate::paper::Paper;
use crate::record::RecorderResult;
use crate::report::REPORT_VERSION;
use crate::sim::Overrides;

/// Tag of this project's runs in /dev/shm and /tmp/flotilla-<euid>.
pub const RUN_TAG: &str = "fl";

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
    /// Also write the checks as JUnit XML to FILE (one test case per check, a failed
    /// check as a failure with its figures), for CI systems (docs/ci.md).
    #[arg(long, value_name = "FILE")]
    pub junit: Option<std::path::PathBuf>,
}

impl SoakOptions {
    /// Refuses values out of range, and a soak too short for its memory check (which
    /// compares the first and the last of the resource checks, `--check-every` apart).
    pub fn validate(&self, duration_s: f64) -> Result<()> {
        if !(self.check_every.is_finite() && (1.0..=3600.0).contains(&self.check_every)) {
            anyhow::bail!(
                "--check-every {}: must be a number of seconds in [1, 3600]",
                self.check_every
            );
        }
        if !(self.max_miss_ppm.is_finite() && (0.0..=1e6).contains(&self.max_miss_ppm)) {
            anyhow::bail!(
                "--max-miss-ppm {}: must be a number of misses per million in [0, 1e6]",
                self.max_miss_ppm
            );
        }
        if self.max_rss_growth_kib > 1 << 30 {
            anyhow::bail!(
                "--max-rss-growth-kib {}: must be at most {} (1 TiB)",
                self.max_rss_growth_kib,
                1u64 << 30
            );
        }
        if let Some(j) = &self.junit {
            // Refused before the run, not after it: its folder must exist, the name must
            // be free for a file.
            let parent = j.parent().filter(|p| !p.as_os_str().is_empty());
            if parent.is_some_and(|p| !p.is_dir()) {
                anyhow::bail!(
                    "--junit {}: the folder {} does not exist; give a file in an existing folder",
                    j.display(),
                    parent.map(|p| p.display().to_string()).unwrap_or_default()
                );
            }
            if j.is_dir() {
                anyhow::bail!("--junit {}: is a folder; give a file name", j.display());
            }
        }
        if duration_s < 2.0 * self.check_every {
            anyhow::bail!(
                "`duration` = {duration_s} s: a soak must last at least two resource checks (2 x --check-every = {} s) so that its memory check compares two; give a longer --duration or a shorter --check-every",
                2.0 * self.check_every
            );
        }
        Ok(())
    }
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
pub fn launch(o: &Overrides, mode: Mode, wcet_from: Option<&std::path::Path>) -> Result<Ending> {
    launch_with(o, mode, None, wcet_from).map(|(e, _)| e)
}

/// How the runtime's launcher runs the paper's graph: observers and controllers restart
/// (real time, `graph.restart`) from their saved state, the watchdog and the start-up
/// timeout from `[graph]`, resource checks for a soak, the PM QoS request, the progress
/// line from the plant's status with the worst |z|/bound.
fn launch_options(cfg: &Config, mode: Mode, soak: Option<&SoakOptions>) -> Result<LaunchOptions> {
    let g = &cfg.graph;
    let mut o = LaunchOptions::current_exe("flotilla")?;
    o.tag = RUN_TAG.into();
    o.startup_timeout = Duration::from_secs_f64(g.startup_timeout_s);
    o.startup_timeout_setting = Some("graph.startup_timeout_s".into());
    o.watchdog = Some(Duration::from_millis(g.watchdog_ms));
    o.restart = Restart {
        tasks: graph::instances(cfg, mode)
            .into_iter()
            .filter(|t| g.restart && matches!(t.role, Role::Controller | Role::Observer))
            .map(|t| t.name)
            .collect(),
        max_restarts: g.max_restarts,
        backoff: Duration::from_millis(g.restart_backoff_ms),
        max_backoff: Duration::from_secs(2),
    };
    o.silent_note = "; the plant applies the fail-safe".into();
    o.resource_checks = soak.map(|s| s.check_every);
    o.progress.clock = Some("plant".into());
    o.progress.gauge = "|z|/bound".into();
    o.cpu_latency = true;
    o.miss = cfg
        .graph
        .miss_context
        .then(|| flotilla_runtime::miss::MissOptions {
            sample_ms: cfg.graph.miss_sample_ms,
            irq_ms: cfg.graph.miss_irq_ms,
            trace: cfg.graph.miss_trace,
            ..Default::default()
        });
    Ok(o)
}

/// `launch --hosts FILE`: the paper's graph over the file's hosts (the runtime's
/// multi-host launcher, [`flotilla_runtime::hosts::launcher`]); true when it completed.
pub fn launch_hosts(o: &Overrides, mode: Mode, file: &std::path::Path) -> Result<bool> {
    let hosts = flotilla_runtime::hosts::HostsFile::load(file)?;
    // The configuration the hosts file names, unless the command names one.
    let mut o = o.clone();
    if o.config.is_none() {
        o.config = hosts.config_path(file);
    }
    let o = &o;
    let cfg = o.resolve()?;
    let dir = o.out_dir("hosts")?;
    let opts = launch_options(&cfg, mode, None)?;
    let r =
        flotilla_runtime::hosts::launcher::launch_hosts::<Paper>(&cfg, &hosts, mode, &dir, &opts)?;
    flotilla_runtime::cli::print_hosts_report(&r);
    println!("wrote {}", dir.join("report.json").display());
    Ok(r.outcome == "completed")
}

/// One host's share of a multi-host run (`node`, started by [`launch_hosts`]); true when
/// it completed.
pub fn node(a: &flotilla_runtime::hosts::node::NodeArgs) -> Result<bool> {
    let cfg: Config = flotilla_runtime::app::read_config(&a.config)?;
    let opts = launch_options(&cfg, Mode::Realtime, None)?;
    let r = flotilla_runtime::hosts::node::node::<Paper>(a, opts)?;
    Ok(r.outcome.is_completed())
}

/// [`launch`], with the soak checks when `soak` is given; the bool is "every soak check
/// passed" (true without soak).
pub fn launch_with(
    o: &Overrides,
    mode: Mode,
    soak: Option<&SoakOptions>,
    wcet_from: Option<&std::path::Path>,
) -> Result<(Ending, bool)> {
    let cfg = o.resolve()?;
    if let Some(s) = soak {
        s.validate(cfg.duration)?;
    }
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
    let dir = o.out_dir(if soak.is_some() { "soak" } else { "launch" })?;
    let mut opts = launch_options(&cfg, mode, soak)?;
    if let Some(f) = wcet_from {
        opts.wcet = flotilla_runtime::placement::estimate::wcet_from_report(f)
            .map_err(anyhow::Error::msg)?;
    }
    // Lockstep is timed by its data alone and runs every task on one cpu: the in-process
    // runs its report compares against are made meanwhile, on another.
    let oracle = (mode == Mode::Lockstep).then(|| report::Oracle::spawn(&cfg));
    let launched = flotilla_runtime::launch::run::<Paper>(&cfg, mode, &dir, &opts)?;
    let soak_ok = match report::build_report(&cfg, &dir, &launched, soak, oracle) {
        Ok(ok) => ok,
        Err(e) => {
            // The report is written last in every case: a small one into the room the
            // launcher reserved at the start, saying what failed and naming the file.
            let e = e.context("the report is incomplete");
            let msg = format!("{e:#}");
            let small = json!({
                "version": REPORT_VERSION,
                "mode": if mode == Mode::Realtime { "realtime" } else { "lockstep" },
                "outcome": format!("failed: {}", flotilla_runtime::app::cut(&msg)),
                "run_outcome": launched.ending.to_string(),
                "verdict": launched.verdict,
                "report_error": flotilla_runtime::app::cut(&msg),
                "run": {"prefix": launched.run.prefix, "root": launched.run.root},
                "tasks": launched.names.iter().zip(&launched.results).map(|(n, r)| json!({
                    "name": n,
                    "completed": r.as_ref().map(|r| r.completed),
                    "pid": launched.supervision.pids.iter().find(|(m, _)| m == n).map_or(0, |p| p.1),
                })).collect::<Vec<_>>(),
            });
            let path = dir.join("report.json");
            let bytes = serde_json::to_vec(&small)?;
            if flotilla_runtime::files::write_atomic(&path, &bytes).is_err() {
                if let Err(w) = flotilla_runtime::files::overwrite_reserved(&path, &bytes) {
                    return Err(e.context(format!("and not even the small report: {w}")));
                }
            }
            return Err(e.context(format!("wrote the small report {}", path.display())));
        }
    };
    // The recording's end (record.mcap rewritten with the report and the configuration)
    // and the plots with report.md read the finished run folder and write files of their
    // own: side by side, each line printed when its file is written.
    std::thread::scope(|s| {
        if cfg.mcap_on(true) {
            s.spawn(|| crate::record_mcap::finalize_and_print(&dir, &cfg, "report.json"));
        }
        match crate::plots::write_plots(&dir) {
            Ok(p) => println!("wrote {} plots in {}/plots", p.len(), dir.display()),
            Err(e) => eprintln!("flotilla: warning: no plots: {e:#}"),
        }
        match crate::report_md::write_report_md(&dir) {
            Ok(p) => println!("wrote {}", p.display()),
            Err(e) => eprintln!("flotilla: warning: no report.md: {e:#}"),
        }
    });
    Ok((launched.ending, soak_ok))
}

/// What the plant, the controllers and the recorder report together: the run's control
/// figures and the sensor-to-actuator path.
struct PlantView {
    latency: LatencyRecorder,
    pickup: LatencyRecorder,
    vessels: Vec<flotilla_tasks::metrics::ControlMetrics>,
    fleet: flotilla_tasks::metrics::ControlMetrics,
    dropped_rows: u64,
    mcap: crate::record::McapWritten,
    failsafe_engagements: u64,
    failsafe_cycles: u64,
    commands_from_stale_data: u64,
    commands_refused: u64,
    true_constraint_ratio: f64,
    failsafe_constraint_ratio: f64,
    longest_stale_cycles: u64,
}

/// The plant's, controllers' and recorder's results as one view; `None` when the plant or
/// the recorder left none.
fn plant_view(names: &[String], results: &[Option<TaskResult>]) -> Result<Option<PlantView>> {
    let get = |name: &str| {
        names
            .iter()
            .zip(results)
            .find(|(n, _)| *n == name)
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
    for r in results {
        if let Some(r) = r.as_ref().filter(|r| r.kind == "controller") {
            latency.merge(&LatencyRecorder::decode(&r.latency)?)?;
        }
    }
    let nonfinite = rr.fleet.nonfinite_state_samples > 0;
    Ok(Some(PlantView {
        latency,
        pickup: LatencyRecorder::decode(&p.pickup)?,
        vessels: rr.vessels,
        fleet: rr.fleet,
        dropped_rows: rr.dropped_rows,
        mcap: rr.mcap.clone(),
        failsafe_engagements: pr.failsafe_engagements,
        failsafe_cycles: pr.failsafe_cycles,
        commands_from_stale_data: pr.commands_from_stale_data,
        commands_refused: pr.commands_refused,
        // A state that went non-finite leaves no finite ratio behind (the plant's running
        // max skips NaN): it counts as infinite, never as held.
        true_constraint_ratio: if nonfinite {
            f64::INFINITY
        } else {
            pr.true_constraint_ratio
        },
        failsafe_constraint_ratio: pr.failsafe_constraint_ratio,
        longest_stale_cycles: pr.longest_stale_cycles,
    }))
}

/// The `vessels` shape: every controller's staleness of the leader's broadcast, from its
/// result, in graph order (`None`: no controller reported one, the paper's graph).
fn leader_staleness(
    names: &[String],
    results: &[Option<TaskResult>],
) -> Option<Vec<flotilla_tasks::shape::LeaderStaleness>> {
    let v: Vec<_> = names
        .iter()
        .zip(results)
        .filter(|(n, _)| n.starts_with("controller."))
        .filter_map(|(_, r)| r.as_ref()?.extras.clone())
        .filter_map(|x| serde_json::from_value(x).ok())
        .collect();
    (!v.is_empty()).then_some(v)
}

/// The paper's verdict on a launch whose tasks completed ([`flotilla_runtime::app::App::judge`]):
/// [`Ending::NumericFault`] when a vessel's true state went non-finite,
/// [`Ending::ConstraintViolated`] when the worst of the true constraint ratio (the plant's,
/// in real time) and the recorded one (the controllers' errors) reached 1; `None` when
/// the barrier held (or the plant or recorder left no result: the run failed anyway).
pub fn verdict(
    _cfg: &Config,
    names: &[String],
    results: &[Option<TaskResult>],
) -> Option<flotilla_runtime::launch::Verdict> {
    let p = plant_view(names, results).ok()??;
    judge_view(&p)
}

/// The paper's verdict per vessel ([`flotilla_runtime::app::App::judge_parts`], for a run
/// across hosts): vessel i held when its true max |z|/bound (the recorder's, from the
/// plant's true pose) stayed below 1 with a finite state. Its own tasks are those named
/// `<kind>.<i>` (in the deployment shape its port, sensor, observer, controller,
/// telemetry and uplink), so a lost vessel host names it lost. Empty when the plant or
/// the recorder left no result (the sea was lost: no vessel can be judged).
pub fn vessel_verdicts(
    names: &[String],
    results: &[Option<TaskResult>],
) -> Vec<flotilla_runtime::launch::PartVerdict> {
    let Ok(Some(p)) = plant_view(names, results) else {
        return Vec::new();
    };
    p.vessels
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let own = format!(".{i}");
            let r = v.true_constraint_ratio;
            flotilla_runtime::launch::PartVerdict {
                name: format!("vessel {i}"),
                tasks: names
                    .iter()
                    .filter(|n| n.ends_with(&own))
                    .cloned()
                    .collect(),
                ratio: r.is_finite().then_some(r),
                held: v.nonfinite_state_samples == 0 && r.is_finite() && r < 1.0,
            }
        })
        .collect()
}

fn judge_view(p: &PlantView) -> Option<flotilla_runtime::launch::Verdict> {
    use flotilla_runtime::launch::Verdict;
    if p.fleet.nonfinite_state_samples > 0 {
        let which: Vec<String> = p
            .vessels
            .iter()
            .enumerate()
            .filter(|(_, v)| v.nonfinite_state_samples > 0)
            .map(|(i, v)| format!("vessel {i} ({} samples)", v.nonfinite_state_samples))
            .collect();
        return Some(Verdict {
            ending: Ending::NumericFault,
            detail: format!(
                "the true state went non-finite (NaN or infinity): {}",
                which.join(", ")
            ),
        });
    }
    // The recorder's true ratio (true pose against the desired one), not the measured
    // errors, which sensor noise inflates (issue 15).
    let (t, r) = (p.true_constraint_ratio, p.fleet.true_constraint_ratio);
    let worst = if t.is_nan() || r.is_nan() {
        f64::INFINITY
    } else {
        t.max(r)
    };
    (worst >= 1.0).then(|| Verdict {
        ending: Ending::ConstraintViolated,
        detail: format!(
            "max |z|/bound reached {worst:.4} (true state {t:.4} at the plant, {r:.4} recorded; measured errors {:.4}): the barrier constraint needs it below 1",
            p.fleet.constraint_ratio
        ),
    })
}
