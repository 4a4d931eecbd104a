//! The paper's `report.json` of a launch ([`RunReport`]): every task's row, the control
//! figures against the in-process run of the same configuration, the machine, the soak
//! verdicts.

use std::path::Path;

use anyhow::{Context, Result};
use flotilla_runtime::app::TaskResult;
use flotilla_runtime::launch::Launched;
use flotilla_runtime::metrics::{LatencyRecorder, TaskMetrics};
use flotilla_runtime::rt::machine_info;

use super::{build_id, Ending, Mode, SoakOptions};
use crate::config::Config;
use crate::exec::graph;
use crate::exec::inprocess;
use crate::report::{
    MachineReport, Pct, RunNames, RunReport, TaskReport, TaskRun, TimingVsConvergence,
    REPORT_VERSION,
};
use crate::sim;

/// The in-process runs a launch's report holds it against: the same configuration at
/// ideal timing, and the timing budget's search (when `budget.search`). They depend on
/// the configuration alone, so a lockstep launch makes them on a thread beside its run
/// (its tasks share one cpu, `graph.lockstep_cpu`); a real-time one after it.
pub(super) struct Oracle {
    ideal: inprocess::RunResult,
    tolerances: Option<crate::budget::Tolerances>,
    /// The executable's fingerprint ([`build_id`]: it reads the whole executable, some
    /// 200 MB with debug lines).
    build_id: Option<String>,
}

impl Oracle {
    /// Runs them (the search only when `search` and `budget.search`).
    /// The tolerances come from the timing budget's cache when this build searched this
    /// configuration before ([`crate::budget::tolerances_cached`]).
    pub(super) fn run(cfg: &Config, search: bool) -> Result<Self> {
        let build_id = build_id();
        Ok(Self {
            ideal: inprocess::run(cfg, None)?,
            tolerances: match search && cfg.budget.search {
                true => Some(crate::budget::tolerances_cached(
                    cfg,
                    build_id.as_deref(),
                    crate::budget::cache_dir().as_deref(),
                )?),
                false => None,
            },
            build_id,
        })
    }

    /// Runs them on a thread of their own.
    pub(super) fn spawn(cfg: &Config) -> std::thread::JoinHandle<Result<Self>> {
        let cfg = cfg.clone();
        std::thread::spawn(move || Self::run(&cfg, true))
    }
}

/// The paper's `report.json` of a launch: every task's row, the control figures against
/// the in-process run of the same configuration, the machine, the soak verdicts; printed
/// too. Returns whether every soak check passed (true without soak). `oracle` is the
/// [`Oracle`] started beside the run, if one was (else it is run here).
pub(super) fn build_report(
    cfg: &Config,
    dir: &Path,
    l: &Launched,
    soak: Option<&SoakOptions>,
    oracle: Option<std::thread::JoinHandle<Result<Oracle>>>,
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
        // A sampled histogram, or `None` when nothing was sampled (or it is undecodable).
        let sampled = |enc: &str| {
            LatencyRecorder::decode(enc)
                .ok()
                .filter(|l| !l.hist.is_empty())
                .map(|l| Pct::from(&l.percentiles()))
        };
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
                cpu_ns: r.cpu_ns,
                loop_cpu_ns: r.loop_cpu_ns,
                loop_page_faults: r.loop_page_faults,
                cpu_cycle_ns: sampled(&r.cpu_cycle),
                cpu_overhead_ns: sampled(&r.cpu_overhead),
                run_delay_ns: sampled(&r.run_delay),
                cpu_samples: r.cpu_samples,
                cpu_preempted: r.cpu_preempted,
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
    let plant = super::plant_view(&l.names, &l.results)?;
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
    // The same configuration at ideal timing, for comparison, and the timing budget.
    let Oracle {
        ideal,
        tolerances,
        build_id,
    } = match oracle {
        Some(h) => h
            .join()
            .map_err(|_| anyhow::anyhow!("the in-process oracle's thread panicked"))??,
        // The search is held against the plant's figures: none, no search.
        None => Oracle::run(cfg, plant.is_some())?,
    };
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
    // The timing budget: the control's tolerances, searched in-process after a real-time
    // run (no CPU taken from the loop) or beside a lockstep one, against what this run
    // measured.
    let margins = match (&plant, tolerances) {
        (Some(p), Some(t)) => {
            // The control path's tasks: the recorder's lateness delays no command.
            let jitter = |f: fn(&crate::report::Pct) -> u64| {
                task_rows
                    .iter()
                    .filter(|t| t.name != "recorder")
                    .filter_map(|t| t.run.as_ref().map(|r| f(&r.jitter_ns)))
                    .max()
                    .unwrap_or(0)
            };
            Some(crate::budget::margins(
                cfg,
                t,
                crate::budget::Measured {
                    longest_stale_cycles: p.longest_stale_cycles,
                    worst_jitter_ns: jitter(|p| p.max),
                    sustained_jitter_ns: jitter(|p| p.p99),
                    misses: total_misses,
                    cycles: total_cycles,
                },
            ))
        }
        _ => None,
    };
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
        build_id,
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
        record_mcap: plant.as_ref().map(|p| p.mcap.clone()),
        metrics: rt_fleet.clone(),
        vessels: plant.as_ref().map(|p| p.vessels.clone()),
        timing_vs_convergence: TimingVsConvergence {
            inprocess: ideal.fleet.clone(),
            graph: rt_fleet.clone(),
            observers_converged_by_s: until,
            deadline_misses_before_convergence: misses_before,
            worst_jitter_before_convergence_ns: jitter_before,
            events: super::events::event_timing(rt_fleet.as_ref(), &results, cfg.duration),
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
            preflight: flotilla_runtime::doctor::preflight(),
            warnings,
        },
        lockstep_wake: (mode == Mode::Lockstep).then_some(cfg.graph.lockstep_wake),
        startup_s: sv.startup_s,
        output_digest,
        inprocess_output_digest: ideal.output_digest.clone(),
        soak: None,
        leader: super::leader_staleness(&l.names, &l.results),
        misses: l.misses.clone(),
        placement: l.placement.clone(),
        launcher_cpus: l.launcher_cpus.clone(),
        margins,
    };
    let mut soak_ok = true;
    if let Some(o) = soak {
        let (section, ok) = super::soak::soak_checks(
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
        let (section, ok) = super::soak::margin_check(cfg, report.margins.as_ref(), section, ok);
        report.soak = Some(section);
        soak_ok = ok;
    }
    sim::write_json(&dir.join("report.json"), &report.to_value())?;
    if let (Some(path), Some(s)) = (soak.and_then(|o| o.junit.as_ref()), &report.soak) {
        super::junit::write_junit(path, s, dir, wall_s)?;
        println!("wrote {}", path.display());
    }
    super::print::print_report(cfg, mode, &report, dir);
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
