//! `flotilla-bench scale`: the real-time graph (`flotilla launch`, 2N + 3 processes at the
//! control step) for growing fleets on this machine: CPU use, release jitter, deadline
//! misses and sensor-to-actuator latency against N, as a table and a PNG plot (drawn with
//! `flotilla::plots::kit`, the figures' look).
//!
//! CPU use is the user + system time of the launcher's reaped children, i.e. of its tasks:
//! the bench reads `cutime` + `cstime` of /proc/<launcher>/stat every 20 ms while the
//! launcher lives; the last read comes after the launcher has reaped every task (it then
//! still writes the report and the plots). wait4's rusage of the launcher (itself plus its
//! tasks) is kept as a cross-check.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use clap::Args;
use flotilla::config::Config;
use flotilla::paper::Paper;
use flotilla::plots::kit::{Figure, Mark, Scale, Series, XyChart, PALETTE};
use flotilla_runtime::placement;
use flotilla_runtime::Percentiles;
use serde_json::{json, Value};

use crate::conditions::Machine;
use crate::graphrun::{self, pct_us_json, LaunchSpec, Watcher};

/// Options of `flotilla-bench scale`.
#[derive(Debug, Clone, Args)]
pub struct ScaleArgs {
    /// Fleet sizes (N vessels, 2N + 3 processes).
    #[arg(long, value_delimiter = ',', default_value = "1,5,10,20,50")]
    pub n: Vec<usize>,
    /// Seconds of each real-time run.
    #[arg(long, default_value_t = 15.0)]
    pub duration: f64,
    /// Where to write the plot (PNG).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Keep the run folders (printed) instead of removing them.
    #[arg(long)]
    pub keep: bool,
    /// The placement by hand, spread: plant and sensor on cpu 0, vessel i's observer and
    /// controller on (1 + i) mod the cpus (`graph.spread_vessels = true`), instead of the
    /// default automatic placement.
    #[arg(long)]
    pub spread: bool,
}

struct Row {
    n: usize,
    procs: u64,
    staggers: (f64, f64),
    run: graphrun::LaunchRun,
    pooled: Percentiles,
    worst_p99: (String, u64),
    worst_max: u64,
    misses: u64,
    cycles: u64,
    lat_p99: Option<u64>,
    activity: graphrun::Activity,
}

impl Row {
    fn miss_pct(&self) -> f64 {
        if self.cycles == 0 {
            f64::NAN
        } else {
            self.misses as f64 * 100.0 / self.cycles as f64
        }
    }
    /// The barrier per vessel: the worst true constraint ratio max |z|/bound over the
    /// vessels, and how many stayed below 1.
    fn barrier(&self) -> (Option<f64>, usize) {
        let v = self.run.report.vessels.as_deref().unwrap_or_default();
        let worst = v
            .iter()
            .map(|m| m.true_constraint_ratio)
            .fold(None, |a: Option<f64>, x| Some(a.map_or(x, |a| a.max(x))));
        (
            worst,
            v.iter().filter(|m| m.true_constraint_ratio < 1.0).count(),
        )
    }
    /// The tasks' CPU over the launcher's wall time on all cpus.
    fn cpu_pct(&self, cpus: usize) -> f64 {
        self.run.cpu.tasks_s() * 100.0 / (self.run.wall_s * cpus.max(1) as f64)
    }
}

/// Runs `flotilla-bench scale`; prints the table, writes the plot, returns the JSON document.
pub fn run(a: &ScaleArgs) -> Result<Value> {
    if a.n.is_empty() || a.n.contains(&0) {
        bail!("--n must list fleet sizes >= 1");
    }
    if !(a.duration.is_finite() && a.duration > 0.0) {
        bail!("--duration must be positive");
    }
    let machine = Machine::read();
    let exe = graphrun::flotilla_exe()?;
    let work = graphrun::WorkDir::new("scale", a.keep)?;
    let plot_path = a
        .plot
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join("flotilla-bench-scale.png"));
    println!("flotilla-bench scale: the real-time graph (`flotilla launch`) for growing fleets, 2N + 3 processes at the control step");
    machine.print();
    println!("# flotilla    {}", exe.display());
    let paper = Config::paper();
    let t = &paper.graph.tasks;
    println!(
        "# settings    configs/paper.toml resized by Config::with_fleet(N), {} s per run at {} us; plant cpu {:?} prio {:?}, sensor cpu {:?} prio {:?}, observers cpu {:?} prio {:?} from {} us, controllers cpu {:?} prio {:?} from {} us",
        a.duration,
        paper.step * 1e6,
        t.plant.cpu, t.plant.priority, t.sensor.cpu, t.sensor.priority,
        t.observer.cpu, t.observer.priority, t.observer.phase_us,
        t.controller.cpu, t.controller.priority, t.controller.phase_us
    );
    println!(
        "# placement   {}",
        if a.spread {
            "--spread: by hand (plant, sensor cpu 0; observers, controllers cpu 1), vessel i's observer and controller on (their cpu + i) mod the cpus (graph.spread_vessels)"
        } else {
            "the default: automatic (cpu and priority \"auto\", the launcher's placement and schedulability check)"
        }
    );
    println!("# staggers    the paper's (observers 40 us, controllers 60 us apart) where N vessels fit, else observers over [200, 450) us and controllers over [450, 950) us");
    println!("# cpu         user + system time of the launcher's reaped children (its tasks, start-up and teardown included): cutime + cstime of /proc/<launcher>/stat, last read before it exits; % of {} cpus over the launcher's wall time; 'steady' = the tasks' scheduler runtime (/proc/<pid>/sched) over the middle half of the run, per pinned cpu, % of that cpu", machine.cpus);
    let _ = std::io::stdout().flush();
    let watcher = Watcher::start();
    let mut rows = Vec::new();
    let mut refused = Vec::new();
    for &n in &a.n {
        let mut cfg = Config::paper().with_fleet(n);
        if a.spread {
            // The placement by hand, spread: what `--spread` measured before the
            // automatic placement became the default.
            cfg.graph.tasks.pin_by_hand();
            cfg.graph.spread_vessels = true;
        }
        let staggers = graphrun::fit_staggers(&mut cfg);
        cfg.duration = a.duration;
        // What the launcher's placement and schedulability check will say, before it runs.
        let plan = placement::plan_app::<Paper>(&cfg, &Default::default())?;
        println!(
            "# N = {n:<3}     placement: {} (check {}): {}",
            plan.verdict.as_str(),
            plan.check.as_str(),
            plan.summary()
        );
        if let Some(why) = plan.refusal() {
            println!("# N = {n:<3}     refused by the schedulability check before start: not run");
            refused.push(json!({"n": n, "refused": why, "placement": plan}));
            continue;
        }
        let cfg_path = work.path.join(format!("n{n}.toml"));
        graphrun::write_config(&cfg, &cfg_path)?;
        let out = work.path.join(format!("run-n{n}"));
        let t0 = Instant::now();
        let run = match graphrun::launch(&LaunchSpec {
            config: &cfg_path,
            duration: a.duration,
            out: &out,
            lockstep: false,
            timeout: Duration::from_secs_f64(a.duration * 3.0 + 90.0),
            window: Some(graphrun::middle_window(2 * n + 3, a.duration)),
            live: None,
            memory: false,
        }) {
            Ok(r) => r,
            // The launcher's own calibration may land on the other side of the bound.
            Err(e) if format!("{e:#}").contains("schedulability:") => {
                println!("# N = {n:<3}     refused by the launcher's schedulability check: {e:#}");
                refused.push(json!({"n": n, "refused": format!("{e:#}")}));
                continue;
            }
            Err(e) => return Err(e),
        };
        watcher.sample();
        let activity = watcher.between(t0, Instant::now());
        // Jitter of the real-time tasks: the recorder, a drain task at SCHED_OTHER every
        // 10 ms off the real-time path, is left out.
        let pooled =
            Percentiles::from_histogram(&run.pooled_where(|n| run.is_realtime_task(n))?.jitter);
        let mut worst_p99 = (String::new(), 0u64);
        let mut worst_max = 0u64;
        for t in run
            .report
            .tasks
            .iter()
            .filter(|t| run.is_realtime_task(&t.name))
        {
            let j = t.run.as_ref().map(|x| x.jitter_ns).unwrap_or_default();
            if j.p99 >= worst_p99.1 {
                worst_p99 = (t.name.clone(), j.p99);
            }
            worst_max = worst_max.max(j.max);
        }
        println!("# N = {n:<3}     {}", run.describe_conditions());
        println!(
            "# N = {n:<3}     staggers {:.1}/{:.1} us, exit {:?}, wall {:.1} s, cpu: tasks {:.2} s, launcher itself {:.2} s, wait4 total {:.2} s; steady {}; iceoryx2 files left: {}; foreign real-time processes: {}",
            staggers.0,
            staggers.1,
            run.exit_code,
            run.wall_s,
            run.cpu.tasks_s(),
            run.cpu.launcher_s,
            run.cpu.rusage_total_s,
            run.steady.describe(&run.report),
            if run.leftovers.is_empty() {
                "none".to_owned()
            } else {
                run.leftovers.join(" ")
            },
            activity.describe()
        );
        for e in &run.report.errors {
            println!("# N = {n:<3}     error: {e}");
        }
        let outages = run.report.outages.len();
        if outages > 0 {
            println!(
                "# N = {n:<3}     {outages} outage(s) reported (tasks that died or went silent)"
            );
        }
        if a.keep {
            println!("# kept        {}", out.display());
        } else {
            let _ = std::fs::remove_dir_all(&out);
        }
        let _ = std::io::stdout().flush();
        rows.push(Row {
            n,
            procs: run.report.processes as u64,
            staggers,
            misses: run.report.deadline_misses_total,
            cycles: run.report.cycles_total,
            // No sample at all (no fresh command reached the plant): nothing to show.
            lat_p99: run.report.latency_ns.filter(|l| l.count > 0).map(|l| l.p99),
            run,
            pooled,
            worst_p99,
            worst_max,
            activity,
        });
    }
    drop(watcher);
    let conditions_ok = rows.iter().all(|r| r.run.rt_granted());
    if !conditions_ok {
        println!("# WARNING     real-time treatment NOT granted in every run");
    }

    println!();
    println!(
        "{:>4} {:>6} {:>8} {:>7} {:>9} {:>12} {:>13} {:>11} {:>9} {:>9} {:>9} {:>11} {:>13}  worst task",
        "N",
        "procs",
        "cpu s",
        "cpu %",
        "us/cycle",
        "jit p99 all",
        "jit p99 worst",
        "jit max",
        "misses",
        "miss %",
        "lat p99",
        "outcome",
        "barrier held",
    );
    let us = |v: u64| format!("{:.1}", v as f64 / 1e3);
    let mut out_rows = Vec::new();
    for r in &rows {
        // Jitter figures only where cycles were recorded.
        let jit = |v: u64| {
            if r.pooled.count > 0 {
                us(v)
            } else {
                "-".into()
            }
        };
        let per_cycle = (r.cycles > 0).then(|| r.run.cpu.tasks_s() * 1e6 / r.cycles as f64);
        println!(
            "{:>4} {:>6} {:>8.2} {:>7.1} {:>9} {:>12} {:>13} {:>11} {:>9} {:>9.4} {:>9} {:>11} {:>13}  {}",
            r.n,
            r.procs,
            r.run.cpu.tasks_s(),
            r.cpu_pct(machine.cpus),
            per_cycle.map_or("-".into(), |v| format!("{v:.1}")),
            jit(r.pooled.p99),
            jit(r.worst_p99.1),
            jit(r.worst_max),
            r.misses,
            r.miss_pct(),
            r.lat_p99.map_or("-".into(), us),
            r.run.outcome().split(':').next().unwrap_or(""),
            format!(
                "{}/{} {}",
                r.barrier().1,
                r.n,
                r.barrier().0.map_or("-".into(), |w| format!("{w:.3}"))
            ),
            r.worst_p99.0
        );
        let mut j = r.run.summary_json();
        j["n"] = json!(r.n);
        j["processes"] = json!(r.procs);
        j["staggers_us"] = json!({"observer": r.staggers.0, "controller": r.staggers.1});
        j["cpu_tasks_s"] = json!(r.run.cpu.tasks_s());
        j["cpu_percent_of_machine"] = json!(r.cpu_pct(machine.cpus));
        j["cpu_us_per_task_cycle"] = json!(per_cycle);
        j["jitter_pooled_us"] = pct_us_json(&r.pooled);
        j["jitter_p99_worst_task_us"] = json!(r.worst_p99.1 as f64 / 1e3);
        j["jitter_p99_worst_task"] = json!(r.worst_p99.0);
        j["jitter_max_us"] = json!(r.worst_max as f64 / 1e3);
        j["deadline_misses"] = json!(r.misses);
        j["cycles"] = json!(r.cycles);
        j["miss_percent"] = json!(r.miss_pct());
        j["latency_p99_us"] = json!(r.lat_p99.map(|v| v as f64 / 1e3));
        j["latency_us"] = json!(r.run.report.latency_ns);
        j["outages"] = json!(r.run.report.outages);
        j["foreign_activity"] = json!(r.activity);
        j["barrier"] = json!({"worst_true_constraint_ratio": r.barrier().0, "vessels_held": r.barrier().1, "vessels": r.n});
        out_rows.push(j);
    }
    println!("(us; us/cycle = cpu s over all task cycles completed (cpu = the scheduler's runtime of the tasks); jitter = wake - release; 'all' = every real-time task's histogram merged (not the recorder, a drain task at SCHED_OTHER), 'worst' = the largest per-task p99 (named at the end), max over those tasks; misses = task cycles whose response exceeded the deadline (1 period), miss % of all task cycles; lat = sensor sample -> command published)");

    let plotted = plot(&plot_path, &rows, a.duration, machine.cpus);
    match &plotted {
        Ok(()) => println!("wrote plot {}", plot_path.display()),
        Err(e) => println!("no plot: {e:#}"),
    }
    println!();
    for r in &refused {
        println!(
            "N = {}: refused by the schedulability check before start: {}",
            r["n"],
            r["refused"].as_str().unwrap_or("")
        );
    }
    // The largest fleet the check accepts on this machine, up to the largest asked for.
    let top = a.n.iter().copied().max().unwrap_or(1);
    let largest = if refused.is_empty() {
        None
    } else {
        let accepts = |n: usize| -> Result<bool> {
            let mut cfg = Config::paper().with_fleet(n);
            graphrun::fit_staggers(&mut cfg);
            Ok(placement::plan_app::<Paper>(&cfg, &Default::default())?
                .refusal()
                .is_none())
        };
        let (mut lo, mut hi) = (0usize, top);
        while lo < hi {
            let mid = (lo + hi).div_ceil(2);
            if accepts(mid)? {
                lo = mid;
            } else {
                hi = mid - 1;
            }
        }
        println!("largest fleet the schedulability check accepts here (same estimates): N = {lo} ({} processes)", 2 * lo + 3);
        Some(lo)
    };
    let five = rows.iter().find(|r| r.n == 5);
    let fifty = rows.iter().find(|r| r.n == 50);
    for r in rows.iter().filter(|r| r.n != 5) {
        let p = five.map(|p| r.worst_p99.1 as f64 / p.worst_p99.1.max(1) as f64);
        println!(
            "N = {}: misses {:.4} % of task cycles (aim < 0.1 %), worst-task p99 jitter {:.1} us = {} x N = 5's (aim <= 2), barrier held by {} of {} vessels (worst max |z|/bound {})",
            r.n,
            r.miss_pct(),
            r.worst_p99.1 as f64 / 1e3,
            p.map_or("-".into(), |p| format!("{p:.2}")),
            r.barrier().1,
            r.n,
            r.barrier().0.map_or("-".into(), |w| format!("{w:.3}"))
        );
    }
    let goal = match (fifty, five) {
        (Some(f), Some(p)) => {
            let ratio = f.worst_p99.1 as f64 / p.worst_p99.1.max(1) as f64;
            let ratio_all = f.pooled.p99 as f64 / p.pooled.p99.max(1) as f64;
            println!(
                "goal: 50 vessels ({} processes): miss rate {:.4} %, jitter p99 {:.1} us (worst task {}; all tasks {:.1} us); N = 5: {:.1} us (all tasks {:.1} us); ratio {:.2} (all tasks {:.2}): aim within 2x: {}{}",
                f.procs,
                f.miss_pct(),
                f.worst_p99.1 as f64 / 1e3,
                f.worst_p99.0,
                f.pooled.p99 as f64 / 1e3,
                p.worst_p99.1 as f64 / 1e3,
                p.pooled.p99 as f64 / 1e3,
                ratio,
                ratio_all,
                if ratio <= 2.0 { "met" } else { "NOT met" },
                if conditions_ok { "" } else { " (real-time treatment not granted)" }
            );
            Some(ratio <= 2.0)
        }
        _ => {
            println!("goal: 50 vessels' p99 jitter within 2x that of N = 5: not decidable (N = 5 and N = 50 not both run)");
            None
        }
    };
    Ok(json!({
        "bench": "scale",
        "machine": machine,
        "flotilla": exe,
        "settings": {"n": a.n, "duration_s": a.duration},
        "cpu_method": "cutime + cstime of /proc/<launcher>/stat, last read before the launcher exits (its reaped tasks); wait4 rusage of the launcher as a cross-check",
        "conditions": {"all_rt_granted": conditions_ok},
        "rows": out_rows,
        "refused": refused,
        "largest_n_accepted": largest,
        "plot": plotted.as_ref().ok().map(|_| plot_path.clone()),
        "work_dir": work.path, "kept": a.keep,
        "goals": {"n50_p99_within_2x_of_n5": goal},
    }))
}

/// The scale chart: jitter, misses, CPU and latency against N, drawn with the figures' kit.
fn plot(path: &Path, rows: &[Row], duration: f64, cpus: usize) -> Result<()> {
    if rows.is_empty() {
        bail!("nothing to plot");
    }
    let (blue, orange) = (PALETTE[0], PALETTE[1]);
    let us = |v: u64| v as f64 / 1e3;
    let pts = |f: &dyn Fn(&Row) -> Option<f64>| -> Vec<(f64, f64)> {
        rows.iter()
            .filter_map(|r| f(r).filter(|v| v.is_finite()).map(|v| (r.n as f64, v)))
            .collect()
    };
    let x_max = rows.iter().map(|r| r.n).max().unwrap_or(1) as f64 * 1.05 + 1.0;
    let chart = |title: &str, log: bool, series: Vec<Series>| {
        let ys = || series.iter().flat_map(|s| s.points.iter().map(|p| p.1));
        let y_max = ys().fold(0.0f64, f64::max);
        let y_range = if log {
            let y_min = ys().filter(|v| *v > 0.0).fold(f64::INFINITY, f64::min);
            // Whole decades, so that the axis has labelled powers of ten.
            if y_min.is_finite() {
                let lo = 10f64.powf(y_min.log10().floor());
                let hi = 10f64.powf(y_max.log10().ceil()).max(lo * 10.0);
                (lo, hi)
            } else {
                (1.0, 10.0)
            }
        } else {
            (0.0, if y_max > 0.0 { y_max * 1.15 } else { 1.0 })
        };
        XyChart {
            title: title.to_owned(),
            x_desc: "vessels N (2N + 3 processes)".to_owned(),
            y_desc: String::new(),
            y_scale: if log { Scale::Log } else { Scale::Linear },
            x_range: Some((0.0, x_max)),
            y_range: Some(y_range),
            series,
        }
    };
    let line = |label: &str, colour, points| Series::new(label, colour, Mark::LinePoints, points);
    let charts = vec![
        chart(
            "release jitter p99 (us, log scale)",
            true,
            vec![
                line("worst task", blue, pts(&|r| Some(us(r.worst_p99.1)))),
                line("all tasks merged", orange, pts(&|r| Some(us(r.pooled.p99)))),
            ],
        ),
        chart(
            "deadline misses (% of task cycles)",
            false,
            vec![line("misses", blue, pts(&|r| Some(r.miss_pct())))],
        ),
        chart(
            "CPU of the tasks (% of the machine)",
            false,
            vec![line("cpu", blue, pts(&|r| Some(r.cpu_pct(cpus))))],
        ),
        chart(
            "sensor-to-actuator latency p99 (us)",
            false,
            vec![line("latency", blue, pts(&|r| r.lat_p99.map(us)))],
        ),
    ];
    Figure {
        title: format!(
            "flotilla-bench scale: real-time graph, {duration} s per fleet size, {cpus} cpus"
        ),
        subtitle: None,
        size: (1400, 1000),
        columns: 2,
        charts,
    }
    .save(path)
}
