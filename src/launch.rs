//! `flotilla launch` and `flotilla soak`: the paper's side of a launch. The runtime's
//! launcher (`flotilla_runtime::launch`) starts the processes of the graph (2N + 3: the
//! same binary, as `flotilla task ...`), gates, supervises, restarts, tears down and
//! cleans up; this module refuses a cycle too short for its work beforehand, tells the
//! launcher which tasks may be restarted and how, and afterwards builds the paper's
//! report (figures against the in-process run, soak verdicts), plots and report.md.

use std::path::Path;
use std::time::Duration;

use anyhow::{Context, Result};
use flotilla_runtime::app::TaskResult;
pub use flotilla_runtime::exec::process::Mode;
pub use flotilla_runtime::launch::{build_id, Ending};
use flotilla_runtime::launch::{LaunchOptions, Launched, Outage, ResourceCheck, Restart};
use flotilla_runtime::metrics::{LatencyRecorder, TaskMetrics};
use flotilla_runtime::rt::machine_info;
use flotilla_tasks::roles::PlantReport;
use serde_json::json;

use crate::config::Config;
use crate::exec::graph::{self, Role};
use crate::exec::inprocess;
use crate::paper::Paper;
use crate::record::RecorderResult;
use crate::report::{
    Growth, MachineReport, Pct, RunNames, RunReport, SoakCheck, SoakReport, TaskReport, TaskRun,
    TimingVsConvergence, REPORT_VERSION,
};
use crate::sim::{self, Overrides};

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
pub fn launch(o: &Overrides, mode: Mode) -> Result<Ending> {
    launch_with(o, mode, None).map(|(e, _)| e)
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
    Ok(o)
}

/// [`launch`], with the soak checks when `soak` is given; the bool is "every soak check
/// passed" (true without soak).
pub fn launch_with(
    o: &Overrides,
    mode: Mode,
    soak: Option<&SoakOptions>,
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
    let dir = o.out_dir("launch")?;
    let opts = launch_options(&cfg, mode, soak)?;
    let launched = flotilla_runtime::launch::run::<Paper>(&cfg, mode, &dir, &opts)?;
    let soak_ok = match build_report(&cfg, &dir, &launched, soak) {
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
    match crate::plots::write_plots(&dir) {
        Ok(p) => println!("wrote {} plots in {}/plots", p.len(), dir.display()),
        Err(e) => eprintln!("flotilla: warning: no plots: {e:#}"),
    }
    match crate::report_md::write_report_md(&dir) {
        Ok(p) => println!("wrote {}", p.display()),
        Err(e) => eprintln!("flotilla: warning: no report.md: {e:#}"),
    }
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
    failsafe_engagements: u64,
    failsafe_cycles: u64,
    commands_from_stale_data: u64,
    commands_refused: u64,
    true_constraint_ratio: f64,
    failsafe_constraint_ratio: f64,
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
    }))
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
    let (t, r) = (p.true_constraint_ratio, p.fleet.constraint_ratio);
    let worst = if t.is_nan() || r.is_nan() {
        f64::INFINITY
    } else {
        t.max(r)
    };
    (worst >= 1.0).then(|| Verdict {
        ending: Ending::ConstraintViolated,
        detail: format!(
            "max |z|/bound reached {worst:.4} (true state {t:.4}, recorded errors {r:.4}): the barrier constraint needs it below 1"
        ),
    })
}

/// The paper's `report.json` of a launch: every task's row, the control figures against
/// the in-process run of the same configuration, the machine, the soak verdicts; printed
/// too. Returns whether every soak check passed (true without soak).
fn build_report(
    cfg: &Config,
    dir: &Path,
    l: &Launched,
    soak: Option<&SoakOptions>,
) -> Result<bool> {
    let mode = l.mode;
    let (run, sv, ending) = (&l.run, &l.supervision, &l.ending);
    let (wall_s, stop_ms, pm_qos) = (l.wall_s, l.teardown_ms, l.cpu_latency_granted);
    let events = &l.teardown_events;
    let tasks = graph::instances(cfg, mode);
    let results: Vec<(String, Option<TaskResult>)> = l
        .names
        .iter()
        .cloned()
        .zip(l.results.iter().cloned())
        .collect();
    let hist_dir = dir.join("histograms");
    std::fs::create_dir_all(&hist_dir)
        .with_context(|| format!("cannot create {}", hist_dir.display()))?;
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
            task_rows.push(TaskReport {
                name: name.clone(),
                pid,
                run: None,
                result: Some(serde_json::Value::Null),
            });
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
        task_rows.push(TaskReport {
            name: name.clone(),
            pid: r.pid,
            run: Some(TaskRun {
                cpu: r.cpu,
                policy: if r.rt.fifo_granted {
                    "SCHED_FIFO"
                } else {
                    "SCHED_OTHER"
                }
                .into(),
                priority: r.priority,
                miss_policy: r.policy,
                period_ns: r.period_ns,
                phase_ns: r.phase_ns,
                cycles: s.cycles,
                deadline_misses: s.deadline_misses,
                skipped: s.skipped,
                stale_inputs: s.stale_inputs,
                jitter_ns: (&s.jitter).into(),
                exec_ns: (&s.exec).into(),
                response_ns: (&s.response).into(),
                overhead_ns: overhead.as_ref().map(Pct::from),
                lost_inputs: r.lost_inputs,
                ready_s: r.ready_s,
                restarts: sv.restarts.get(name).copied().unwrap_or(0),
                resumed: r.resumed,
                faults: r.faults.clone(),
                completed: r.completed,
                error: r.error.clone(),
                rt: r.rt.clone(),
            }),
            result: None,
        });
    }
    let plant_result = results
        .iter()
        .find(|(n, _)| n == "plant")
        .and_then(|(_, r)| r.as_ref());
    let plant = plant_view(&l.names, &l.results)?;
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
        Ending::ConstraintViolated => "constraint_violated".to_string(),
        Ending::NumericFault => "numeric_fault".to_string(),
    };
    let child_events: Vec<String> = events
        .iter()
        .filter(|e| !e.success())
        .map(|e| format!("{e:?}"))
        .collect();
    let mut report = RunReport {
        version: REPORT_VERSION,
        mode: if mode == Mode::Realtime {
            "realtime"
        } else {
            "lockstep"
        }
        .into(),
        outcome: ending_s,
        verdict: l.verdict.clone(),
        errors,
        child_events_at_teardown: child_events,
        scenario: cfg.scenario,
        disturbance: sim::disturbance_name(cfg.disturbance.kind).into(),
        duration_s: cfg.duration,
        wall_time_s: wall_s,
        teardown_ms: stop_ms,
        loop_s,
        realtime_factor: loop_s.map(|l| cfg.duration / l),
        inprocess_wall_s: ideal.wall_s,
        period_ns: graph::period_ns(cfg),
        processes: tasks.len(),
        config_hash: cfg.hash(),
        build_id: build_id(),
        run: RunNames {
            prefix: run.prefix.clone(),
            root: run.root.display().to_string(),
        },
        tasks: task_rows,
        outages: sv.outages.clone(),
        deadline_misses_total: total_misses,
        cycles_total: total_cycles,
        latency_ns: latency.as_ref().map(Pct::from),
        pickup_ns: pickup.as_ref().map(Pct::from),
        failsafe_engagements: plant.as_ref().map(|p| p.failsafe_engagements),
        failsafe_cycles: plant.as_ref().map(|p| p.failsafe_cycles),
        true_constraint_ratio: plant.as_ref().map(|p| p.true_constraint_ratio),
        failsafe_constraint_ratio: plant.as_ref().map(|p| p.failsafe_constraint_ratio),
        commands_refused: plant.as_ref().map(|p| p.commands_refused),
        commands_from_stale_data: plant.as_ref().map(|p| p.commands_from_stale_data),
        dropped_trajectory_rows: plant.as_ref().map(|p| p.dropped_rows),
        metrics: rt_fleet.clone(),
        vessels: plant.as_ref().map(|p| p.vessels.clone()),
        timing_vs_convergence: TimingVsConvergence {
            inprocess: ideal.fleet.clone(),
            graph: rt_fleet.clone(),
            observers_converged_by_s: until,
            deadline_misses_before_convergence: misses_before,
            worst_jitter_before_convergence_ns: jitter_before,
        },
        machine: MachineReport {
            kernel: mi.kernel.clone(),
            cpus: mi.cpus,
            clocksource: mi.clocksource.clone(),
            preempt_rt: mi.preempt_rt,
            cpu_dma_latency_granted: pm_qos,
            sched_fifo_granted: all_fifo,
            affinity_granted: all_affinity,
            mlockall_granted: all_mlock,
            warnings,
        },
        lockstep_wake: (mode == Mode::Lockstep).then_some(cfg.graph.lockstep_wake),
        startup_s: sv.startup_s,
        output_digest,
        inprocess_output_digest: ideal.output_digest.clone(),
        soak: None,
    };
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
            plant.as_ref().map(|p| p.true_constraint_ratio),
        );
        report.soak = Some(section);
        soak_ok = ok;
    }
    sim::write_json(&dir.join("report.json"), &report.to_value())?;
    print_report(cfg, mode, &report, dir);
    if let Some(checks) = report.soak.as_ref().map(|s| &s.checks) {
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
                if c.pass { "pass" } else { "FAIL" },
                c.name,
                c.detail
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
    checks: &[ResourceCheck],
    outages: &[Outage],
    cycles: u64,
    misses: u64,
    fleet: Option<&flotilla_tasks::metrics::ControlMetrics>,
    true_ratio: Option<f64>,
) -> (SoakReport, bool) {
    let mut out = Vec::new();
    let mut add = |name: &str, pass: bool, detail: String| {
        out.push(SoakCheck {
            name: name.into(),
            pass,
            detail,
        })
    };
    let all_done = results
        .iter()
        .all(|(_, r)| r.as_ref().is_some_and(|r| r.completed));
    let deaths = outages.iter().filter(|o| o.died).count();
    add(
        "no process died",
        (*ending == Ending::Completed || ending.is_verdict()) && all_done && deaths == 0,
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
                    growth.push(Growth {
                        task: name.clone(),
                        rss_kib_first: *r0,
                        rss_kib_last: *r1,
                        rss_growth_kib: dr,
                        rss_growth_kib_per_hour: if span_h > 0.0 {
                            dr as f64 / span_h
                        } else {
                            0.0
                        },
                        fds_first: *f0,
                        fds_last: *f1,
                    });
                }
                _ => mem_ok = false,
            }
        }
    }
    let worst = growth.iter().map(|g| g.rss_growth_kib).max().unwrap_or(0);
    add(
        "memory and descriptors flat",
        mem_ok,
        format!(
            "{} checks; worst resident growth {worst} KiB (limit {}), descriptors unchanged: {}",
            checks.len(),
            o.max_rss_growth_kib,
            growth.iter().all(|g| g.fds_first == g.fds_last)
        ),
    );
    // Samples: every gap in a stream is explained by lateness somewhere (a miss or a stale
    // read). The recorder (a drain task) is counted apart: it is fed through rings, and what
    // it loses it lost by falling more than a ring behind.
    let g = graph::graph(cfg).ok();
    let drain_of = |name: &str| {
        g.as_ref()
            .is_some_and(|g| g.find(name).is_some_and(|i| g.spec.tasks[i].drain))
    };
    let lost: u64 = results
        .iter()
        .filter(|(n, _)| !drain_of(n))
        .filter_map(|(_, r)| r.as_ref().map(|r| r.lost_inputs))
        .sum();
    let recorder_lost: u64 = results
        .iter()
        .filter(|(n, _)| drain_of(n))
        .filter_map(|(_, r)| r.as_ref().map(|r| r.lost_inputs))
        .sum();
    add(
        "the recorder kept every sample",
        recorder_lost == 0,
        format!("{recorder_lost} samples overwritten in the recorder's rings before it took them"),
    );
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
    let bound: u64 = match &g {
        Some(g) => results
            .iter()
            .filter_map(|(name, r)| Some((g.find(name)?, r.as_ref()?)))
            .map(|(i, r)| {
                let m = &r.metrics;
                let late = m.deadline_misses + m.skipped;
                g.inputs[i].len() as u64 * (late + m.stale_inputs)
                    + g.consumers(i).len() as u64 * late
            })
            .sum(),
        None => misses + stale + skipped,
    };
    add("no sample lost beyond misses and stale inputs", lost <= bound, format!("{lost} samples overwritten unseen, at most {bound} explained by lateness; {misses} misses, {skipped} skipped releases, {stale} stale inputs counted"));
    let ratio = fleet.map(|f| f.constraint_ratio).unwrap_or(f64::INFINITY);
    let true_ratio = true_ratio.unwrap_or(0.0);
    let worst = if ratio.is_nan() || true_ratio.is_nan() {
        f64::INFINITY
    } else {
        ratio.max(true_ratio)
    };
    add(
        "barrier constraint held",
        worst < 1.0,
        format!(
            "max |z|/bound = {worst:.4} (recorded errors {ratio:.4}, true state {true_ratio:.4})"
        ),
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
    let pass = out.iter().all(|c| c.pass);
    (
        SoakReport {
            duration_s: cfg.duration,
            checks: out,
            resources: checks.to_vec(),
            growth,
            misses_per_million: ppm.is_finite().then_some(ppm),
            lost_inputs: lost,
        },
        pass,
    )
}

fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1e3)
}

fn print_report(cfg: &Config, mode: Mode, r: &RunReport, dir: &Path) {
    // The first line says how the run ended.
    match &r.verdict {
        Some(v) => println!("outcome: {} ({v})", r.outcome),
        None => println!("outcome: {}", r.outcome),
    }
    println!(
        "flotilla launch ({}): {} processes, {} s at {} us cycles, outcome: {}",
        r.mode,
        r.processes,
        cfg.duration,
        cfg.step * 1e6,
        r.outcome
    );
    let m = &r.machine;
    println!(
        "machine: kernel {}, {} cpus, clocksource {}, SCHED_FIFO {}, affinity {}, mlockall {}",
        m.kernel,
        m.cpus,
        m.clocksource,
        m.sched_fifo_granted,
        m.affinity_granted,
        m.mlockall_granted
    );
    for w in &m.warnings {
        println!("  warning: {w}");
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
    for t in &r.tasks {
        let Some(x) = &t.run else {
            println!("{:>14} {:>7}  (no result)", t.name, t.pid);
            continue;
        };
        println!(
            "{:>14} {:>7} {:>4} {:>11} {:>8} {:>6} {:>6} {:>7} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8}",
            t.name,
            t.pid,
            x.cpu.map(|c| c.to_string()).unwrap_or("-".into()),
            x.policy,
            x.cycles,
            x.deadline_misses,
            x.skipped,
            x.stale_inputs,
            us(x.jitter_ns.p50),
            us(x.jitter_ns.p99),
            us(x.jitter_ns.p999),
            us(x.jitter_ns.max),
            us(x.exec_ns.p99),
            us(x.response_ns.p99)
        );
    }
    if let Some(l) = &r.latency_ns {
        println!("sensor-to-actuator latency (sample -> command applied): p50 {} us, p99 {} us, p99.9 {} us, max {} us", us(l.p50), us(l.p99), us(l.p999), us(l.max));
    }
    println!(
        "deadline misses: {} of {} cycles",
        r.deadline_misses_total, r.cycles_total
    );
    if mode == Mode::Lockstep {
        if let (Some(l), Some(f)) = (r.loop_s, r.realtime_factor) {
            let ip = r.inprocess_wall_s;
            let wake = r
                .lockstep_wake
                .and_then(|w| serde_json::to_value(w).ok())
                .and_then(|v| v.as_str().map(String::from))
                .unwrap_or_else(|| "?".into());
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
    let tv = &r.timing_vs_convergence;
    row("in-process", &tv.inprocess);
    if let Some(g) = &tv.graph {
        row(
            if mode == Mode::Lockstep {
                "lockstep"
            } else {
                "real-time"
            },
            g,
        );
    }
    println!(
        "before the observers converged ({:.3} s): {} deadline misses, worst release jitter {} us",
        tv.observers_converged_by_s,
        tv.deadline_misses_before_convergence,
        us(tv.worst_jitter_before_convergence_ns)
    );
    for e in &r.errors {
        println!("error: {e}");
    }
    println!(
        "wrote {}/report.json, trajectory.csv and histograms/*.hgrm",
        dir.display()
    );
}
