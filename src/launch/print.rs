//! The console summary of a launch: the outcome first, the machine, a row per task, the
//! latency, and the timing against the observers' convergence.

use std::path::Path;

use super::Mode;
use crate::config::Config;
use crate::report::RunReport;

fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1e3)
}

pub(super) fn print_report(cfg: &Config, mode: Mode, r: &RunReport, dir: &Path) {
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
    if let Some(m) = &r.margins {
        println!("timing margins (tolerances {}):", m.tolerances.source());
        for l in m.lines() {
            println!("  {l}");
        }
    }
    if let Some(g) = &tv.graph {
        crate::convergence_print::print_figures(cfg, g);
    }
    super::events::print_events(&tv.events);
    for e in &r.errors {
        println!("error: {e}");
    }
    println!(
        "wrote {}/report.json, trajectory.csv and histograms/*.hgrm",
        dir.display()
    );
}
