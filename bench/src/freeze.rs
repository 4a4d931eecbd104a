//! `flotilla-bench freeze`: how long a stall of the machine the real-time loop rides out.
//! Each run launches the paper's graph (`flotilla launch`), stops its tasks with SIGSTOP
//! about `--at` seconds into the run, lets them go `--stall-ms` later with SIGCONT, and
//! reads back the report: the worst lateness any task saw (the stall as the runtime
//! measured it), the barrier's max |z|/bound, and the fail-safe's engagements.

use std::path::Path;

use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Args;
use flotilla::harness::{LaunchChild, Streams};
use flotilla::report::RunReport;
use serde_json::{json, Value};
use std::ffi::OsStr;

use crate::graphrun::flotilla_exe;

/// Options of `freeze`.
#[derive(Args, Debug, Clone)]
pub struct FreezeArgs {
    /// Stall lengths (ms), one set of runs each.
    #[arg(long, value_delimiter = ',', default_value = "150,300,400,500,600")]
    pub stall_ms: Vec<u64>,
    /// Runs per stall length.
    #[arg(long, default_value_t = 2)]
    pub reps: usize,
    /// Which tasks stop: all (a frozen machine), controllers, observers.
    #[arg(long, default_value = "all")]
    pub which: String,
    /// Seconds into the run (after T0) at which the stall starts, roughly.
    #[arg(long, default_value_t = 1.6)]
    pub at: f64,
    /// Seconds per run.
    #[arg(long, default_value_t = 4.0)]
    pub duration: f64,
    /// Scenario (4: BLF + finite time, the paper's).
    #[arg(long, default_value_t = 4)]
    pub scenario: u8,
    /// Keep the run folders (printed) instead of removing them.
    #[arg(long)]
    pub keep: bool,
}

/// Pids of the launcher's children running `flotilla task --name <name>`, by name.
fn tasks_of(launcher: u32) -> Vec<(String, i32)> {
    let mut out = Vec::new();
    for pid in flotilla_runtime::procfs::children(launcher) {
        let Some(args) = flotilla_runtime::procfs::args(pid) else {
            continue;
        };
        if let Some(i) = args.iter().position(|a| a == "--name") {
            if args.get(1).map(String::as_str) == Some("task") {
                if let Some(n) = args.get(i + 1) {
                    out.push((n.clone(), pid as i32));
                }
            }
        }
    }
    out
}

fn selected(which: &str, name: &str) -> bool {
    match which {
        "controllers" => name.starts_with("controller."),
        "observers" => name.starts_with("observer."),
        _ => true,
    }
}

/// One launch with one stall; returns the report and the launcher's exit code.
fn one(a: &FreezeArgs, stall: Duration, out: &Path) -> Result<(RunReport, Option<i32>)> {
    let exe = flotilla_exe()?;
    let _ = std::fs::remove_dir_all(out);
    let (duration, scenario) = (a.duration.to_string(), a.scenario.to_string());
    let args = [
        "launch".as_ref(),
        "--duration".as_ref(),
        OsStr::new(&duration),
        "--scenario".as_ref(),
        OsStr::new(&scenario),
        "--out".as_ref(),
        out.as_os_str(),
    ];
    // Stopped (SIGTERM, then SIGKILL) if the run goes wrong, so that nothing is left.
    let child = LaunchChild::start(&exe, &args, Streams::Null)?;
    let launcher = child.pid();
    // All 12 tasks started; their ready files appear within ~0.1-0.3 s and T0 follows.
    let started = Instant::now();
    let tasks = loop {
        let t = tasks_of(launcher);
        if t.len() >= 12 {
            break t;
        }
        if started.elapsed() > Duration::from_secs(30) {
            bail!(
                "the launcher started {} of its 12 tasks within 30 s",
                t.len()
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    std::thread::sleep(Duration::from_secs_f64(0.3 + a.at));
    let pids: Vec<i32> = tasks
        .iter()
        .filter(|(n, _)| selected(&a.which, n))
        .map(|t| t.1)
        .collect();
    for &p in &pids {
        // SAFETY: plain signals to the launcher's children.
        unsafe { libc::kill(p, libc::SIGSTOP) };
    }
    std::thread::sleep(stall);
    for &p in &pids {
        // SAFETY: as above.
        unsafe { libc::kill(p, libc::SIGCONT) };
    }
    let status = child
        .wait(Duration::from_secs_f64(a.duration + 90.0))?
        .status;
    let r = RunReport::read(out).with_context(|| format!("the launcher ended: {status}"))?;
    Ok((r, status.code()))
}

/// Runs the sweep and prints the table.
pub fn run(a: &FreezeArgs) -> Result<Value> {
    if !["all", "controllers", "observers"].contains(&a.which.as_str()) {
        bail!(
            "--which {:?}: allowed are all, controllers, observers",
            a.which
        );
    }
    let dir = crate::graphrun::WorkDir::new("freeze", a.keep)?;
    println!(
        "freeze: {} stopped about {} s into a {} s scenario-{} launch, {} runs per stall",
        a.which, a.at, a.duration, a.scenario, a.reps
    );
    println!(
        "{:>9} {:>4} {:>17} {:>12} {:>10} {:>10}  outcome",
        "stall ms", "rep", "worst late ms", "max z/bound", "fail-safe", "misses"
    );
    let mut rows = Vec::new();
    for &ms in &a.stall_ms {
        for rep in 0..a.reps {
            let out = dir.path.join(format!("{ms}-{rep}"));
            let (r, code) = one(a, Duration::from_millis(ms), &out)?;
            let (prefix, root) = (r.run.prefix.clone(), r.run.root.clone());
            let leftovers: Vec<String> = flotilla_runtime::RunId::from_parts(prefix, root)
                .leftovers()
                .iter()
                .map(|p| p.display().to_string())
                .collect();
            let late = r
                .tasks
                .iter()
                .filter_map(|t| t.run.as_ref().map(|x| x.jitter_ns.max))
                .max()
                .unwrap_or(0) as f64
                * 1e-6;
            let ratio = r.metrics.as_ref().map_or(f64::NAN, |m| m.constraint_ratio);
            println!(
                "{:>9} {:>4} {:>17.1} {:>12.3} {:>10} {:>10}  {}",
                ms,
                rep,
                late,
                ratio,
                r.failsafe_engagements.unwrap_or(0),
                r.deadline_misses_total,
                r.outcome
            );
            if a.keep {
                println!("          kept {}", out.display());
            }
            rows.push(
                json!({"stall_ms": ms, "rep": rep, "worst_lateness_ms": late,
                "constraint_ratio": ratio, "failsafe_engagements": r.failsafe_engagements,
                "failsafe_cycles": r.failsafe_cycles, "deadline_misses": r.deadline_misses_total,
                "outcome": r.outcome, "exit_code": code, "run": r.run,
                "leftovers": leftovers}),
            );
        }
    }
    Ok(
        json!({"bench": "freeze", "which": a.which, "at_s": a.at, "duration_s": a.duration,
        "scenario": a.scenario, "machine": crate::conditions::Machine::read(), "rows": rows,
        "work_dir": dir.path, "kept": a.keep}),
    )
}
