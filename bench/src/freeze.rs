//! `flotilla-bench freeze`: how long a stall of the machine the real-time loop rides out.
//! Each run launches the paper's graph (`flotilla launch`), stops its tasks with SIGSTOP
//! about `--at` seconds into the run, lets them go `--stall-ms` later with SIGCONT, and
//! reads back the report: the worst lateness any task saw (the stall as the runtime
//! measured it), the barrier's max |z|/bound, and the fail-safe's engagements; and from
//! the run's trajectory (recorded at every step) how violent the catch-up was
//! ([`AfterGap`]): the disturbance observer's error, the surge speed and the time at
//! the command limits in the second after the stall. `--config` chooses the
//! configuration, e.g. one with `[recovery] enabled = true` to compare the policy.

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
    /// Configuration file of the launches (default: the built-in paper setup).
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// Launch nothing: print the catch-up figures of these run folders (kept runs, or
    /// their `flotilla replay --out` folders, e.g. replayed with another `[recovery]`).
    #[arg(long, value_delimiter = ',')]
    pub read: Vec<std::path::PathBuf>,
}

/// How violent the catch-up after the stall was, from `trajectory.csv` (every step). The
/// plant runs its missed cycles after the stall (its miss policy is `continue`), so the
/// recorded time has no hole; the stall shows as the longest run of rows in which vessel
/// 0's command did not change (the controllers were stopped). The figures are taken over
/// the second after that run (all vessels), and beside them over the 0.2 s before it.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct AfterGap {
    /// Plant time (s) at which vessel 0's command changed again after the stall.
    pub resumed_s: f64,
    /// The plant time (s) over which vessel 0's command held: the stall as the recorder
    /// saw it.
    pub gap_s: f64,
    /// max abs(tau_d_hat - tau_d) per body axis [u, v, r] over the second after (N, N m).
    pub do_error_max: [f64; 3],
    /// The same over the 0.2 s before the stall (the level to compare with).
    pub do_error_before: [f64; 3],
    /// Largest surge speed u over the second after (m/s).
    pub surge_max: f64,
    /// The largest over the 0.2 s before.
    pub surge_before: f64,
    /// Time (s, summed over the recorded intervals) the worst vessel spent with a
    /// command at its limit over the second after.
    pub saturated_s: f64,
}

/// Reads the catch-up figures of one run folder; `None` without a usable trajectory.
fn after_gap(dir: &Path, tau_max: [f64; 3]) -> Option<AfterGap> {
    let text = std::fs::read_to_string(dir.join("trajectory.csv")).ok()?;
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next()?.split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n);
    let (t, vessel, u) = (col("t")?, col("vessel")?, col("u")?);
    let tau = [col("tau_u")?, col("tau_v")?, col("tau_r")?];
    let td = [col("taud_u")?, col("taud_v")?, col("taud_r")?];
    let tdh = [col("taud_hat_u")?, col("taud_hat_v")?, col("taud_hat_r")?];
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            l.split(',')
                .map(|x| x.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    // The stall: the longest run of rows of vessel 0 with an unchanged command.
    let v0: Vec<&Vec<f64>> = rows.iter().filter(|r| r[vessel] == 0.0).collect();
    let (mut gap, mut resumed, mut from) = (0.0, f64::NAN, 0usize);
    for k in 1..v0.len() {
        if tau.iter().any(|&c| v0[k][c] != v0[k - 1][c]) {
            let held = v0[k][t] - v0[from][t];
            if held > gap {
                (gap, resumed) = (held, v0[k][t]);
            }
            from = k;
        }
    }
    if !resumed.is_finite() {
        return None;
    }
    let mut a = AfterGap {
        resumed_s: resumed,
        gap_s: gap,
        ..Default::default()
    };
    let mut sat = vec![0.0f64; 1 + rows.iter().map(|r| r[vessel] as usize).max()?];
    let mut last_t = vec![f64::NAN; sat.len()];
    for r in &rows {
        let (ti, i) = (r[t], r[vessel] as usize);
        let after = ti >= resumed && ti < resumed + 1.0;
        let before = ti < resumed - gap && ti >= resumed - gap - 0.2;
        if after {
            for j in 0..3 {
                a.do_error_max[j] = a.do_error_max[j].max((r[tdh[j]] - r[td[j]]).abs());
            }
            a.surge_max = a.surge_max.max(r[u]);
            if (0..3).any(|j| r[tau[j]].abs() >= tau_max[j]) && last_t[i].is_finite() {
                sat[i] += ti - last_t[i];
            }
        } else if before {
            for j in 0..3 {
                a.do_error_before[j] = a.do_error_before[j].max((r[tdh[j]] - r[td[j]]).abs());
            }
            a.surge_before = a.surge_before.max(r[u]);
        }
        last_t[i] = ti;
    }
    a.saturated_s = sat.iter().copied().fold(0.0, f64::max);
    Some(a)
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
    let mut args: Vec<&OsStr> = vec![
        "launch".as_ref(),
        "--duration".as_ref(),
        OsStr::new(&duration),
        "--scenario".as_ref(),
        OsStr::new(&scenario),
        // Every step in trajectory.csv, for the catch-up figures.
        "--record-every".as_ref(),
        "1".as_ref(),
        "--out".as_ref(),
        out.as_os_str(),
    ];
    if let Some(c) = &a.config {
        args.extend(["--config".as_ref(), c.as_os_str()]);
    }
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

/// `--read`: the catch-up figures of existing run folders.
fn read(a: &FreezeArgs, tau_max: [f64; 3]) -> Result<Value> {
    println!(
        "{:<48} {:>9} {:>22} {:>22} {:>10} {:>7}",
        "folder", "held s", "DO err after u/v/r N", "DO err before u/v/r N", "surge max", "sat ms"
    );
    let mut rows = Vec::new();
    for d in &a.read {
        let g = after_gap(d, tau_max)
            .with_context(|| format!("{}: no usable trajectory.csv", d.display()))?;
        let e = |x: &[f64; 3]| format!("{:.1}/{:.1}/{:.1}", x[0], x[1], x[2]);
        println!(
            "{:<48} {:>9.3} {:>22} {:>22} {:>10.3} {:>7.0}",
            d.display().to_string(),
            g.gap_s,
            e(&g.do_error_max),
            e(&g.do_error_before),
            g.surge_max,
            g.saturated_s * 1e3
        );
        rows.push(json!({"dir": d, "after_gap": g}));
    }
    Ok(json!({"bench": "freeze", "read": rows}))
}

/// Runs the sweep and prints the table.
pub fn run(a: &FreezeArgs) -> Result<Value> {
    if !["all", "controllers", "observers"].contains(&a.which.as_str()) {
        bail!(
            "--which {:?}: allowed are all, controllers, observers",
            a.which
        );
    }
    let cfg = match &a.config {
        Some(p) => flotilla::config::Config::load(p)?,
        None => flotilla::config::Config::paper(),
    };
    if !a.read.is_empty() {
        return read(a, cfg.controller.tau_max);
    }
    let dir = crate::graphrun::WorkDir::new("freeze", a.keep)?;
    println!(
        "freeze: {} stopped about {} s into a {} s scenario-{} launch, {} runs per stall, {}",
        a.which,
        a.at,
        a.duration,
        a.scenario,
        a.reps,
        a.config
            .as_ref()
            .map_or("the built-in configuration".into(), |p| p
                .display()
                .to_string())
    );
    println!(
        "{:>9} {:>4} {:>14} {:>12} {:>10} {:>8} {:>22} {:>10} {:>7}  outcome",
        "stall ms",
        "rep",
        "worst late ms",
        "max z/bound",
        "fail-safe",
        "misses",
        "DO err after u/v/r N",
        "surge max",
        "sat ms"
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
            let g = after_gap(&out, cfg.controller.tau_max);
            let ga = g.clone().unwrap_or_default();
            println!(
                "{:>9} {:>4} {:>14.1} {:>12.3} {:>10} {:>8} {:>22} {:>10.3} {:>7.0}  {}",
                ms,
                rep,
                late,
                ratio,
                r.failsafe_engagements.unwrap_or(0),
                r.deadline_misses_total,
                format!(
                    "{:.0}/{:.0}/{:.1}",
                    ga.do_error_max[0], ga.do_error_max[1], ga.do_error_max[2]
                ),
                ga.surge_max,
                ga.saturated_s * 1e3,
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
                "leftovers": leftovers, "after_gap": g}),
            );
        }
    }
    Ok(
        json!({"bench": "freeze", "which": a.which, "at_s": a.at, "duration_s": a.duration,
        "scenario": a.scenario, "config": a.config, "machine": crate::conditions::Machine::read(), "rows": rows,
        "work_dir": dir.path, "kept": a.keep}),
    )
}
