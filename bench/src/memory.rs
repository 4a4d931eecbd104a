//! `flotilla-bench memory` (issue 17, goal 5): the summed PSS (proportional set size) of the
//! real-time graph's processes, and what it grows with.
//!
//! Summed VmRSS counts a page shared by twelve processes (the executable, a shared-memory
//! block) twelve times; PSS counts each resident page as its share among the processes that
//! map it, so the sum over processes counts it once. Every run is a real `flotilla launch`,
//! sampled every 0.5 s from its first second; the largest sum is kept. The runs:
//!
//! - `paper`: the built-in configuration, as `flotilla launch` runs it (the goal's figure);
//! - `no log`: the same with `graph.timing_log_s = 0`; the difference to `paper` over the
//!   tasks and the logged seconds is the timing log's cost per task per second;
//! - `N = <big>`: `no log` with a larger fleet; the difference per added task is a task's
//!   own cost;
//! - `long`: `no log` for a longer run; against `no log`, what the run's duration adds;
//! - the floor: as many bare processes as the paper's graph has tasks (an absolute
//!   `clock_nanosleep` loop each, memory locked as the tasks lock theirs), in the same run.

use std::io::Write;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::Args;
use flotilla::config::Config;
use serde_json::{json, Value};

use crate::conditions::Machine;
use crate::floor;
use crate::graphrun::{self, LaunchSpec, MemorySample};

/// Options of `flotilla-bench memory`.
#[derive(Debug, Clone, Args)]
pub struct MemoryArgs {
    /// Seconds of the `paper`, `no log` and `N` runs (the paper's 20 s by default).
    #[arg(long, default_value_t = 20.0)]
    pub duration: f64,
    /// Seconds of the `long` run.
    #[arg(long, default_value_t = 60.0)]
    pub long: f64,
    /// The fleet size of the `N` run (the paper's is 5).
    #[arg(long, default_value_t = 20)]
    pub n: usize,
    /// Keep the run folders (printed) instead of removing them.
    #[arg(long)]
    pub keep: bool,
}

struct Case {
    label: &'static str,
    n: usize,
    tasks: usize,
    duration: f64,
    log_s: f64,
    sample: MemorySample,
    peak: MemorySample,
    misses: u64,
    cycles: u64,
    summary: Value,
}

/// Runs `flotilla-bench memory`; prints the table and returns the JSON document.
pub fn run(a: &MemoryArgs) -> Result<Value> {
    if !(a.duration.is_finite() && a.duration >= 3.0 && a.long.is_finite() && a.long > a.duration) {
        bail!("--duration must be at least 3 s and --long longer than it");
    }
    let paper = Config::paper();
    if a.n <= paper.vessels.len() {
        bail!(
            "--n must be larger than the paper's {} vessels",
            paper.vessels.len()
        );
    }
    let machine = Machine::read();
    let exe = graphrun::flotilla_exe()?;
    let work = graphrun::WorkDir::new("memory", a.keep)?;
    println!("flotilla-bench memory: summed PSS of the real-time graph's processes (the launcher and its tasks), the largest of samples every 0.5 s");
    machine.print();
    println!("# flotilla    {}", exe.display());
    let _ = std::io::stdout().flush();

    let mut cases = Vec::new();
    let plan: [(&'static str, usize, f64, Option<f64>); 4] = [
        ("paper", paper.vessels.len(), a.duration, None),
        ("no log", paper.vessels.len(), a.duration, Some(0.0)),
        ("N", a.n, a.duration, Some(0.0)),
        ("long", paper.vessels.len(), a.long, Some(0.0)),
    ];
    for (label, n, duration, log) in plan {
        let mut cfg = paper.with_fleet(n);
        graphrun::fit_staggers(&mut cfg);
        cfg.duration = duration;
        if let Some(l) = log {
            cfg.graph.timing_log_s = l;
        }
        let log_s = cfg.graph.timing_log_s.min(duration);
        let path = work.path.join(format!("{}.toml", label.replace(' ', "-")));
        graphrun::write_config(&cfg, &path)?;
        let out = work.path.join(format!("run-{}", label.replace(' ', "-")));
        let run = graphrun::launch(&LaunchSpec {
            config: &path,
            duration,
            out: &out,
            lockstep: false,
            timeout: Duration::from_secs_f64(duration * 3.0 + 90.0),
            window: None,
            live: None,
            memory: true,
        })?;
        let sample = run
            .memory
            .clone()
            .with_context(|| format!("{label}: no PSS sample of the running graph"))?;
        let peak = run.memory_peak.clone().unwrap_or_else(|| sample.clone());
        println!(
            "# {label:<8}   N = {n}, {} s, timing log {log_s} s: {}; largest sum while running at {:.1} s of {} processes; over the launch {:.1} MiB at {:.1} s",
            duration,
            run.describe_conditions(),
            sample.at_s,
            sample.processes,
            peak.sum.total_kib as f64 / 1024.0,
            peak.at_s
        );
        if a.keep {
            println!("# kept        {}", out.display());
        } else {
            let _ = std::fs::remove_dir_all(&out);
        }
        let _ = std::io::stdout().flush();
        cases.push(Case {
            label,
            n,
            tasks: run.report.processes,
            duration,
            log_s,
            sample,
            peak,
            misses: run.report.deadline_misses_total,
            cycles: run.report.cycles_total,
            summary: run.summary_json(),
        });
    }

    // The floor: one bare process per task of the paper's graph, memory locked.
    let tasks = cases[0].tasks;
    let placement = vec![(None, None); tasks];
    let fl = floor::run(
        &placement,
        1_000_000,
        Duration::from_secs(3),
        16,
        Some(Duration::from_secs(2)),
    )?;
    let floor_kib = fl.pss.map(|p| p.total_kib).unwrap_or(0);

    println!();
    println!(
        "{:<8} {:>4} {:>6} {:>6} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8}",
        "run",
        "N",
        "procs",
        "dur s",
        "log s",
        "PSS MiB",
        "anon",
        "file",
        "shmem",
        "per proc",
        "miss %"
    );
    println!("(MiB; the largest sum while the graph was due to run; 'peak' below adds the tasks' teardown)");
    let mib = |k: u64| k as f64 / 1024.0;
    for c in &cases {
        let s = &c.sample.sum;
        println!(
            "{:<8} {:>4} {:>6} {:>6.0} {:>7.0} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.2} {:>8.3}",
            c.label,
            c.n,
            c.sample.processes,
            c.duration,
            c.log_s,
            mib(s.total_kib),
            mib(s.anon_kib),
            mib(s.file_kib),
            mib(s.shmem_kib),
            mib(s.total_kib) / c.sample.processes.max(1) as f64,
            if c.cycles > 0 {
                c.misses as f64 * 100.0 / c.cycles as f64
            } else {
                f64::NAN
            }
        );
    }
    println!(
        "{:<8} {:>4} {:>6} {:>6} {:>7} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.2} {:>8}",
        "floor",
        "-",
        fl.processes,
        3,
        "-",
        mib(floor_kib),
        mib(fl.pss.map_or(0, |p| p.anon_kib)),
        mib(fl.pss.map_or(0, |p| p.file_kib)),
        mib(fl.pss.map_or(0, |p| p.shmem_kib)),
        mib(floor_kib) / fl.processes.max(1) as f64,
        "-"
    );
    let (paper_c, nolog, big, long) = (&cases[0], &cases[1], &cases[2], &cases[3]);
    let kib = |c: &Case| c.sample.sum.total_kib as f64;
    // The timing log: per task (the recorder keeps none) and logged second.
    let logged_tasks = paper_c.tasks.saturating_sub(1).max(1) as f64;
    let log_per_task_s = (kib(paper_c) - kib(nolog)) / (logged_tasks * paper_c.log_s.max(1e-9));
    let per_task = (kib(big) - kib(nolog)) / (big.tasks as f64 - nolog.tasks as f64).max(1.0);
    let per_long_s = (kib(long) - kib(nolog)) / (long.duration - nolog.duration);
    println!();
    println!(
        "goal 5: the paper's graph at most 100 MiB summed PSS: {:.1} MiB ({}), {:.2}x its floor of {} bare processes ({:.1} MiB)",
        mib(paper_c.sample.sum.total_kib),
        if mib(paper_c.sample.sum.total_kib) <= 100.0 { "met" } else { "NOT met" },
        kib(paper_c) / (floor_kib as f64).max(1.0),
        fl.processes,
        mib(floor_kib)
    );
    println!(
        "grows with: the timing log {:.1} KiB per task per logged second; a task {:.0} KiB (N = {} against N = {}); the run's duration {:+.1} KiB per second ({} s against {} s, logs off)",
        log_per_task_s,
        per_task,
        big.n,
        nolog.n,
        per_long_s,
        long.duration,
        nolog.duration
    );
    println!(
        "peak over the whole launch, teardown included: paper {:.1} MiB at {:.1} s, no log {:.1} MiB",
        mib(paper_c.peak.sum.total_kib),
        paper_c.peak.at_s,
        mib(nolog.peak.sum.total_kib)
    );
    println!("largest processes of the paper's run (PSS MiB):");
    let mut top = paper_c.sample.per_process.clone();
    top.sort_by_key(|(_, p)| std::cmp::Reverse(p.total_kib));
    for (name, p) in top.iter().take(4) {
        println!(
            "  {name:<14} {:>6.1} (anon {:.1}, file {:.1}, shmem {:.1})",
            mib(p.total_kib),
            mib(p.anon_kib),
            mib(p.file_kib),
            mib(p.shmem_kib)
        );
    }
    Ok(json!({
        "bench": "memory",
        "machine": machine,
        "cases": cases.iter().map(|c| {
            // The launch's own summary (command, exit code, machine, leftovers, ...) and
            // the memory figures.
            let mut j = c.summary.clone();
            for (k, v) in [
                ("label", json!(c.label)),
                ("n", json!(c.n)),
                ("processes", json!(c.sample.processes)),
                ("duration_s", json!(c.duration)),
                ("timing_log_s", json!(c.log_s)),
                ("pss", json!(c.sample.sum)),
                ("at_s", json!(c.sample.at_s)),
                ("peak_pss", json!(c.peak.sum)),
                ("peak_at_s", json!(c.peak.at_s)),
                ("per_process", json!(c.sample.per_process)),
                ("deadline_misses", json!(c.misses)),
                ("cycles", json!(c.cycles)),
            ] {
                j[k] = v;
            }
            j
        }).collect::<Vec<_>>(),
        "work_dir": work.path,
        "kept": a.keep,
        "floor": { "processes": fl.processes, "pss": fl.pss },
        "pss_mib": mib(paper_c.sample.sum.total_kib),
        "floor_ratio": kib(paper_c) / (floor_kib as f64).max(1.0),
        "timing_log_kib_per_task_s": log_per_task_s,
        "task_kib": per_task,
        "duration_kib_per_s": per_long_s,
    }))
}
