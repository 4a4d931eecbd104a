//! `report.md`: one page per run (sim or launch), with its tables and figures, readable on
//! a code-hosting site. Built from the run folder's JSON files, so it says only what the
//! run measured.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use flotilla_tasks::metrics::ControlMetrics;

use crate::report::{RunReport, Summary};

fn f(v: Option<f64>, digits: usize) -> String {
    match v {
        Some(x) => format!("{x:.digits$}"),
        None => "never".into(),
    }
}

/// " (what the verdict found)" when the run has one.
fn verdict(v: &Option<String>) -> String {
    v.as_deref().map(|v| format!(" ({v})")).unwrap_or_default()
}

/// A constraint ratio: a non-finite one (a NaN or infinite sample) reads `null` in JSON.
fn ratio(v: f64) -> String {
    if v.is_finite() {
        f(Some(v), 4)
    } else {
        "inf (a non-finite sample)".into()
    }
}

fn us(v: Option<u64>) -> String {
    v.map(|x| format!("{:.1}", x as f64 / 1e3))
        .unwrap_or_else(|| "-".into())
}

/// A value as JSON writes it (`null` when absent).
fn or_null<T: std::fmt::Display>(v: Option<T>) -> String {
    v.map(|x| x.to_string()).unwrap_or_else(|| "null".into())
}

fn metrics_table(out: &mut String, rows: &[(&str, Option<&ControlMetrics>)]) {
    out.push_str("| | IAE x | IAE y | IAE psi | ISE x | ISE y | ISE psi | ITAE x | max abs(z)/bound | settling s | HGO s | DO s | t_ix s |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for (name, m) in rows {
        let Some(m) = m else {
            let _ = writeln!(out, "| {name} | never | never | never | never | never | never | never | inf (a non-finite sample) | never | never | never | n/a |");
            continue;
        };
        let _ = writeln!(
            out,
            "| {name} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            f(Some(m.iae.x), 5),
            f(Some(m.iae.y), 5),
            f(Some(m.iae.psi), 5),
            f(Some(m.ise.x), 5),
            f(Some(m.ise.y), 5),
            f(Some(m.ise.psi), 5),
            f(Some(m.itae.x), 5),
            ratio(m.constraint_ratio),
            f(m.settling_time_s, 3),
            f(m.hgo_convergence_s, 3),
            f(m.do_convergence_s, 3),
            match m.t_ix_s {
                None => "n/a".into(),
                t => f(t, 3),
            },
        );
    }
}

fn figures(out: &mut String, dir: &Path) {
    let plots = dir.join("plots");
    let mut names: Vec<String> = std::fs::read_dir(&plots)
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.ends_with(".png"))
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    if names.is_empty() {
        return;
    }
    out.push_str("\n## Figures\n\n");
    for n in names {
        let _ = writeln!(out, "![{n}](plots/{n})\n");
    }
}

/// Writes `dir/report.md` from `summary.json` (sim) or `report.json` (launch, soak).
pub fn write_report_md(dir: &Path) -> Result<PathBuf> {
    let mut out = String::new();
    if dir.join(flotilla_runtime::launch::REPORT_FILE).exists() {
        let r = RunReport::read(dir)?;
        let _ = writeln!(
            out,
            "# Flotilla run: {}{}: {} graph, scenario {}, disturbance {}\n",
            r.outcome,
            verdict(&r.verdict),
            r.mode,
            r.scenario,
            r.disturbance
        );
        let m = &r.machine;
        let _ = writeln!(
            out,
            "{} processes, {:?} s at {} us cycles; outcome **{}**. Machine: kernel {}, {} cpus, clocksource {}; SCHED_FIFO granted {}, affinity {}, mlockall {}, cpu_dma_latency {}. Configuration hash `{}`.\n",
            r.processes, r.duration_s, r.period_ns as f64 / 1e3, r.outcome,
            m.kernel, m.cpus, m.clocksource,
            m.sched_fifo_granted, m.affinity_granted, m.mlockall_granted, m.cpu_dma_latency_granted, r.config_hash,
        );
        for w in &m.warnings {
            let _ = writeln!(out, "- warning: {w}");
        }
        if let Some(p) = &r.placement {
            let auto = p
                .tasks
                .iter()
                .filter(|t| t.cpu_auto || t.priority_auto)
                .count();
            let _ = writeln!(
                out,
                "\nPlacement: {auto} of {} real-time tasks placed automatically; schedulability {} (check {}): {}.",
                p.tasks.len(),
                p.verdict.as_str(),
                p.check.as_str(),
                p.summary()
            );
        }
        out.push_str("\n## Timing per task (us)\n\n| task | pid | cpu | policy | cycles | misses | skipped | stale | lost | restarts | jitter p50 | p99 | p99.9 | max | exec p99 | response p99 | overhead p99 | CPU per cycle p50 | CPU overhead p99 |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        for t in &r.tasks {
            let x = t.run.as_ref();
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                t.name, t.pid, or_null(x.and_then(|x| x.cpu)), x.map_or("-", |x| x.policy.as_str()),
                or_null(x.map(|x| x.cycles)), or_null(x.map(|x| x.deadline_misses)), or_null(x.map(|x| x.skipped)),
                or_null(x.map(|x| x.stale_inputs)), or_null(x.map(|x| x.lost_inputs)), or_null(x.map(|x| x.restarts)),
                us(x.map(|x| x.jitter_ns.p50)), us(x.map(|x| x.jitter_ns.p99)), us(x.map(|x| x.jitter_ns.p999)), us(x.map(|x| x.jitter_ns.max)),
                us(x.map(|x| x.exec_ns.p99)), us(x.map(|x| x.response_ns.p99)), us(x.and_then(|x| x.overhead_ns).map(|o| o.p99)),
                us(x.and_then(|x| x.cpu_cycle_ns).map(|o| o.p50)), us(x.and_then(|x| x.cpu_overhead_ns).map(|o| o.p99)),
            );
        }
        let l = r.latency_ns;
        let _ = writeln!(out, "\nSensor-to-actuator latency (sample to command applied): p50 {} us, p99 {} us, p99.9 {} us, max {} us. Deadline misses: {} of {} cycles.\n", us(l.map(|l| l.p50)), us(l.map(|l| l.p99)), us(l.map(|l| l.p999)), us(l.map(|l| l.max)), r.deadline_misses_total, r.cycles_total);
        if let Some(m) = &r.misses {
            out.push_str("## Why cycles missed\n\n");
            for l in m.summary_lines() {
                let _ = writeln!(out, "- {l}");
            }
            out.push('\n');
        }
        out.push_str("## Timing against convergence\n\n");
        let tv = &r.timing_vs_convergence;
        metrics_table(
            &mut out,
            &[
                ("in-process (ideal timing)", Some(&tv.inprocess)),
                (r.mode.as_str(), tv.graph.as_ref()),
            ],
        );
        let _ = writeln!(out, "\nBefore the observers converged ({} s): {} deadline misses, worst release jitter {} us. Fail-safe engaged {} times ({} vessel-cycles), max abs(z)/bound of the true state {} (during fail-safe {}).", f(Some(tv.observers_converged_by_s), 3), tv.deadline_misses_before_convergence, us(Some(tv.worst_jitter_before_convergence_ns)), or_null(r.failsafe_engagements), or_null(r.failsafe_cycles), f(r.true_constraint_ratio, 4), f(r.failsafe_constraint_ratio, 4));
        if let Some(m) = &r.margins {
            let _ = writeln!(out, "\n## Timing margins\n\nThe run's timing against what the control tolerates (tolerances {}; `flotilla soak` requires at least {}x):\n", m.tolerances.source(), m.min_margin);
            for l in m.lines() {
                let _ = writeln!(out, "- {l}");
            }
        }
        if let Some(g) = &tv.graph {
            out += &crate::convergence_print::markdown(g, Some(&tv.events));
        }
        if !r.outages.is_empty() {
            out.push_str("\n## Outages\n\n| task | cause | noticed s | restarted s | recovered s |\n|---|---|---|---|---|\n");
            for x in &r.outages {
                let _ = writeln!(
                    out,
                    "| {} | {} | {} | {} | {} |",
                    x.task,
                    x.cause,
                    f(Some(x.noticed_s), 3),
                    f(x.restarted_s, 3),
                    f(x.recovered_s, 3)
                );
            }
        }
        if let Some(soak) = &r.soak {
            out.push_str("\n## Soak checks\n\n| check | result | detail |\n|---|---|---|\n");
            for x in &soak.checks {
                let _ = writeln!(
                    out,
                    "| {} | {} | {} |",
                    x.name,
                    if x.pass { "pass" } else { "**FAIL**" },
                    x.detail
                );
            }
        }
        if let Some(v) = &r.vessels {
            out.push_str("\n## Control metrics per vessel (graph run)\n\n");
            let rows: Vec<(String, &ControlMetrics)> = v
                .iter()
                .enumerate()
                .map(|(i, m)| (format!("vessel {i}"), m))
                .collect();
            let refs: Vec<(&str, Option<&ControlMetrics>)> =
                rows.iter().map(|(n, m)| (n.as_str(), Some(*m))).collect();
            metrics_table(&mut out, &refs);
        }
    } else {
        let s =
            Summary::read(dir).context("neither report.json nor summary.json in the run folder")?;
        let _ = writeln!(
            out,
            "# Flotilla run: {}{}: in-process, scenario {}, disturbance {}\n",
            s.outcome,
            verdict(&s.verdict),
            s.scenario,
            s.disturbance
        );
        let _ = writeln!(out, "{} vessels, {:?} s at h = {:?} s ({} steps) in {} s of wall time. Configuration hash `{}`.\n", s.vessels_n, s.duration_s, s.step_s, s.steps, f(Some(s.wall_time_s), 3), s.config_hash);
        out.push_str("## Control metrics\n\n");
        let mut rows: Vec<(String, &ControlMetrics)> = vec![("fleet".into(), &s.metrics)];
        for (i, m) in s.vessels.iter().enumerate() {
            rows.push((format!("vessel {i}"), m));
        }
        let refs: Vec<(&str, Option<&ControlMetrics>)> =
            rows.iter().map(|(n, m)| (n.as_str(), Some(*m))).collect();
        metrics_table(&mut out, &refs);
        out += &crate::convergence_print::markdown(&s.metrics, None);
    }
    out.push_str("\nDefinitions of every figure: docs/paper-interpretation.md (metrics) and docs/report-format.md (fields).\n");
    figures(&mut out, dir);
    let path = dir.join("report.md");
    std::fs::write(&path, out).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(path)
}
