//! `report.md`: one page per run (sim or launch), with its tables and figures, readable on
//! a code-hosting site. Built from the run folder's JSON files, so it says only what the
//! run measured.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde_json::Value;

fn f(v: &Value, digits: usize) -> String {
    match v.as_f64() {
        Some(x) => format!("{x:.digits$}"),
        None if v.is_null() => "never".into(),
        None => v.to_string(),
    }
}

/// " (what the verdict found)" when the run has one.
fn verdict(r: &Value) -> String {
    r["verdict"]
        .as_str()
        .map(|v| format!(" ({v})"))
        .unwrap_or_default()
}

/// A constraint ratio: `null` is a non-finite one (a NaN or infinite sample).
fn ratio(v: &Value) -> String {
    if v.is_null() {
        "inf (a non-finite sample)".into()
    } else {
        f(v, 4)
    }
}

fn us(v: &Value) -> String {
    v.as_f64()
        .map(|x| format!("{:.1}", x / 1e3))
        .unwrap_or_else(|| "-".into())
}

fn metrics_table(out: &mut String, rows: &[(&str, &Value)]) {
    out.push_str("| | IAE x | IAE y | IAE psi | ISE x | ISE y | ISE psi | ITAE x | max abs(z)/bound | settling s | HGO s | DO s | t_ix s |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for (name, m) in rows {
        let _ = writeln!(
            out,
            "| {name} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            f(&m["iae"]["x"], 5),
            f(&m["iae"]["y"], 5),
            f(&m["iae"]["psi"], 5),
            f(&m["ise"]["x"], 5),
            f(&m["ise"]["y"], 5),
            f(&m["ise"]["psi"], 5),
            f(&m["itae"]["x"], 5),
            ratio(&m["constraint_ratio"]),
            f(&m["settling_time_s"], 3),
            f(&m["hgo_convergence_s"], 3),
            f(&m["do_convergence_s"], 3),
            if m["t_ix_s"].is_null() {
                "n/a".into()
            } else {
                f(&m["t_ix_s"], 3)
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
    if let Ok(text) = std::fs::read(dir.join("report.json")) {
        let r: Value = serde_json::from_slice(&text).context("report.json")?;
        let _ = writeln!(
            out,
            "# Flotilla run: {}{}: {} graph, scenario {}, disturbance {}\n",
            r["outcome"].as_str().unwrap_or("?"),
            verdict(&r),
            r["mode"].as_str().unwrap_or("?"),
            r["scenario"],
            r["disturbance"].as_str().unwrap_or("?")
        );
        let m = &r["machine"];
        let _ = writeln!(
            out,
            "{} processes, {} s at {} us cycles; outcome **{}**. Machine: kernel {}, {} cpus, clocksource {}; SCHED_FIFO granted {}, affinity {}, mlockall {}, cpu_dma_latency {}. Configuration hash `{}`.\n",
            r["processes"], r["duration_s"], r["period_ns"].as_f64().unwrap_or(0.0) / 1e3, r["outcome"].as_str().unwrap_or("?"),
            m["kernel"].as_str().unwrap_or("?"), m["cpus"], m["clocksource"].as_str().unwrap_or("?"),
            m["sched_fifo_granted"], m["affinity_granted"], m["mlockall_granted"], m["cpu_dma_latency_granted"], r["config_hash"].as_str().unwrap_or(""),
        );
        for w in m["warnings"].as_array().into_iter().flatten() {
            let _ = writeln!(out, "- warning: {}", w.as_str().unwrap_or(""));
        }
        out.push_str("\n## Timing per task (us)\n\n| task | pid | cpu | policy | cycles | misses | skipped | stale | lost | restarts | jitter p50 | p99 | p99.9 | max | exec p99 | response p99 | overhead p99 |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        for t in r["tasks"].as_array().into_iter().flatten() {
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                t["name"].as_str().unwrap_or(""), t["pid"], t["cpu"], t["policy"].as_str().unwrap_or("-"), t["cycles"], t["deadline_misses"], t["skipped"], t["stale_inputs"], t["lost_inputs"], t["restarts"],
                us(&t["jitter_ns"]["p50"]), us(&t["jitter_ns"]["p99"]), us(&t["jitter_ns"]["p999"]), us(&t["jitter_ns"]["max"]),
                us(&t["exec_ns"]["p99"]), us(&t["response_ns"]["p99"]), us(&t["overhead_ns"]["p99"]),
            );
        }
        let l = &r["latency_ns"];
        let _ = writeln!(out, "\nSensor-to-actuator latency (sample to command applied): p50 {} us, p99 {} us, p99.9 {} us, max {} us. Deadline misses: {} of {} cycles.\n", us(&l["p50"]), us(&l["p99"]), us(&l["p999"]), us(&l["max"]), r["deadline_misses_total"], r["cycles_total"]);
        out.push_str("## Timing against convergence\n\n");
        let tv = &r["timing_vs_convergence"];
        metrics_table(
            &mut out,
            &[
                ("in-process (ideal timing)", &tv["inprocess"]),
                (r["mode"].as_str().unwrap_or("graph"), &tv["graph"]),
            ],
        );
        let _ = writeln!(out, "\nBefore the observers converged ({} s): {} deadline misses, worst release jitter {} us. Fail-safe engaged {} times ({} vessel-cycles), max abs(z)/bound of the true state {} (during fail-safe {}).", f(&tv["observers_converged_by_s"], 3), tv["deadline_misses_before_convergence"], us(&tv["worst_jitter_before_convergence_ns"]), r["failsafe_engagements"], r["failsafe_cycles"], f(&r["true_constraint_ratio"], 4), f(&r["failsafe_constraint_ratio"], 4));
        if let Some(o) = r["outages"].as_array().filter(|o| !o.is_empty()) {
            out.push_str("\n## Outages\n\n| task | cause | noticed s | restarted s | recovered s |\n|---|---|---|---|---|\n");
            for x in o {
                let _ = writeln!(
                    out,
                    "| {} | {} | {} | {} | {} |",
                    x["task"].as_str().unwrap_or(""),
                    x["cause"].as_str().unwrap_or(""),
                    f(&x["noticed_s"], 3),
                    f(&x["restarted_s"], 3),
                    f(&x["recovered_s"], 3)
                );
            }
        }
        if let Some(c) = r["soak"]["checks"].as_array() {
            out.push_str("\n## Soak checks\n\n| check | result | detail |\n|---|---|---|\n");
            for x in c {
                let _ = writeln!(
                    out,
                    "| {} | {} | {} |",
                    x["name"].as_str().unwrap_or(""),
                    if x["pass"] == true {
                        "pass"
                    } else {
                        "**FAIL**"
                    },
                    x["detail"].as_str().unwrap_or("")
                );
            }
        }
        if let Some(v) = r["vessels"].as_array() {
            out.push_str("\n## Control metrics per vessel (graph run)\n\n");
            let rows: Vec<(String, &Value)> = v
                .iter()
                .enumerate()
                .map(|(i, m)| (format!("vessel {i}"), m))
                .collect();
            let refs: Vec<(&str, &Value)> = rows.iter().map(|(n, m)| (n.as_str(), *m)).collect();
            metrics_table(&mut out, &refs);
        }
    } else {
        let text = std::fs::read(dir.join("summary.json"))
            .context("neither report.json nor summary.json in the run folder")?;
        let s: Value = serde_json::from_slice(&text).context("summary.json")?;
        let _ = writeln!(
            out,
            "# Flotilla run: {}{}: in-process, scenario {}, disturbance {}\n",
            s["outcome"].as_str().unwrap_or("?"),
            verdict(&s),
            s["scenario"],
            s["disturbance"].as_str().unwrap_or("?")
        );
        let _ = writeln!(out, "{} vessels, {} s at h = {} s ({} steps) in {} s of wall time. Configuration hash `{}`.\n", s["vessels_n"], s["duration_s"], s["step_s"], s["steps"], f(&s["wall_time_s"], 3), s["config_hash"].as_str().unwrap_or(""));
        out.push_str("## Control metrics\n\n");
        let mut rows: Vec<(String, &Value)> = vec![("fleet".into(), &s["metrics"])];
        for (i, m) in s["vessels"].as_array().into_iter().flatten().enumerate() {
            rows.push((format!("vessel {i}"), m));
        }
        let refs: Vec<(&str, &Value)> = rows.iter().map(|(n, m)| (n.as_str(), *m)).collect();
        metrics_table(&mut out, &refs);
    }
    out.push_str("\nDefinitions of every figure: docs/paper-interpretation.md (metrics) and docs/report-format.md (fields).\n");
    figures(&mut out, dir);
    let path = dir.join("report.md");
    std::fs::write(&path, out).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(path)
}
