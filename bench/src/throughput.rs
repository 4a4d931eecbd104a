//! `flotilla-bench throughput`: steps per second of the process graph at logical time
//! (`flotilla launch --mode lockstep`, every task pinned to one cpu, each step a chain of
//! wake-ups) against the in-process executor (every role in one loop), for several fleet
//! sizes, and where a lockstep step's wall time goes.
//!
//! In lockstep each task's `jitter_ns` holds its wait for inputs and `exec_ns` its work
//! (inputs read, step, publish, wake the next task), so the sum of the tasks' mean `exec`
//! is the work of one step and the rest of the step's wall time is the cost of the wake-ups
//! between them.

use std::io::Write;
use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use clap::Args;
use flotilla::config::{Config, LockstepWake};
use flotilla::exec::inprocess;
use serde_json::{json, Value};

use crate::conditions::Machine;
use crate::graphrun::{self, LaunchSpec, Watcher};
use crate::stats::median;

/// Options of `flotilla-bench throughput`.
#[derive(Debug, Clone, Args)]
pub struct ThroughputArgs {
    /// Fleet sizes (N vessels, 2N + 3 processes).
    #[arg(long, value_delimiter = ',', default_value = "1,5,10,20")]
    pub n: Vec<usize>,
    /// Simulated seconds per run.
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// In-process repetitions per fleet size (the median is reported).
    #[arg(long, default_value_t = 3)]
    pub reps: usize,
    /// Run every lockstep task at the plant's SCHED_FIFO priority (a diagnostic; implies
    /// the per-task priorities instead of `graph.lockstep_priority`).
    #[arg(long)]
    pub equal_priorities: bool,
    /// Set `graph.lockstep_priority = 0`: run lockstep with the real-time priorities (plant
    /// highest), the order before the data-flow priorities, for comparison.
    #[arg(long)]
    pub configured_priorities: bool,
    /// Lockstep wake-up kinds to run, one after the other for each N (`graph.lockstep_wake`:
    /// iceoryx2, semaphore, futex); by default the configuration's.
    #[arg(long, value_delimiter = ',')]
    pub wake: Vec<String>,
    /// Keep the run folders (printed) instead of removing them.
    #[arg(long)]
    pub keep: bool,
}

/// The wake-up kind of a name given to `--wake`.
fn wake_kind(name: &str) -> Result<LockstepWake> {
    serde_json::from_value(json!(name)).map_err(|_| {
        anyhow::anyhow!("--wake: unknown kind {name:?} (allowed: iceoryx2, semaphore, futex)")
    })
}

fn mean_us(p: Option<&flotilla::report::Pct>) -> f64 {
    p.map_or(f64::NAN, |p| p.mean as f64 / 1e3)
}

/// Runs `flotilla-bench throughput`; prints the tables and returns the JSON document.
pub fn run(a: &ThroughputArgs) -> Result<Value> {
    if a.n.is_empty() || a.n.contains(&0) || a.reps == 0 {
        bail!("--n must list fleet sizes >= 1 and --reps must be positive");
    }
    if !(a.duration.is_finite() && a.duration > 0.0) {
        bail!("--duration must be positive");
    }
    let kinds: Vec<LockstepWake> = if a.wake.is_empty() {
        vec![Config::paper().graph.lockstep_wake]
    } else {
        a.wake.iter().map(|w| wake_kind(w)).collect::<Result<_>>()?
    };
    let machine = Machine::read();
    let exe = graphrun::flotilla_exe()?;
    let work = graphrun::WorkDir::new("throughput", a.keep)?;
    println!("flotilla-bench throughput: the process graph at logical time (`flotilla launch --mode lockstep`) against the in-process executor");
    machine.print();
    println!("# flotilla    {}", exe.display());
    println!(
        "# settings    configs/paper.toml resized by Config::with_fleet(N), {} s simulated at h = {} ms; lockstep: one run per N; in-process: median of {} runs, no output files",
        a.duration,
        Config::paper().step * 1e3,
        a.reps
    );
    let t = &Config::paper().graph.tasks;
    let mut probe = Config::paper();
    if a.configured_priorities {
        probe.graph.lockstep_priority = 0;
    }
    let g = flotilla::exec::graph::instances(&probe, flotilla::launch::Mode::Lockstep);
    let prio = |name: &str| {
        g.iter()
            .find(|t| t.name == name)
            .and_then(|t| t.rt.priority)
    };
    println!(
        "# priorities  {}",
        if a.equal_priorities {
            format!(
                "every task at SCHED_FIFO {:?} (--equal-priorities)",
                t.plant.priority
            )
        } else {
            format!(
                "{}: sensor {:?}, observers {:?}, controllers {:?}, plant {:?}",
                if probe.graph.lockstep_priority != 0 {
                    "data-flow order (graph.lockstep_priority)"
                } else {
                    "the real-time ones (--configured-priorities)"
                },
                prio("sensor"),
                prio("observer.0"),
                prio("controller.0"),
                prio("plant")
            )
        }
    );
    let _ = std::io::stdout().flush();
    let watcher = Watcher::start();
    struct Row {
        n: usize,
        wake: String,
        procs: u64,
        steps: u64,
        loop_s: f64,
        factor: f64,
        ip_wall: f64,
        run: graphrun::LaunchRun,
        staggers: (f64, f64),
        activity: graphrun::Activity,
    }
    let mut rows: Vec<Row> = Vec::new();
    for (&n, &kind) in a.n.iter().flat_map(|n| kinds.iter().map(move |k| (n, k))) {
        let mut cfg = Config::paper().with_fleet(n);
        cfg.graph.lockstep_wake = kind;
        let wake = serde_json::to_value(kind)?
            .as_str()
            .unwrap_or("?")
            .to_owned();
        let staggers = graphrun::fit_staggers(&mut cfg);
        cfg.duration = a.duration;
        if a.configured_priorities || a.equal_priorities {
            cfg.graph.lockstep_priority = 0;
        }
        if a.equal_priorities {
            let t = &mut cfg.graph.tasks;
            let p = t.plant.priority;
            t.sensor.priority = p;
            t.observer.priority = p;
            t.controller.priority = p;
        }
        let cfg_path = work.path.join(format!("n{n}-{wake}.toml"));
        graphrun::write_config(&cfg, &cfg_path)?;
        let out = work.path.join(format!("lockstep-n{n}-{wake}"));
        let t0 = Instant::now();
        let run = graphrun::launch(&LaunchSpec {
            config: &cfg_path,
            duration: a.duration,
            out: &out,
            lockstep: true,
            timeout: Duration::from_secs_f64(120.0 + 30.0 * a.duration),
            window: None,
            live: None,
            memory: false,
        })?;
        watcher.sample();
        let activity = watcher.between(t0, Instant::now());
        let mut walls = Vec::new();
        for _ in 0..a.reps {
            walls.push(inprocess::run(&cfg, None)?.wall_s);
        }
        let ip_wall = median(walls);
        let loop_s = run.report.loop_s.unwrap_or(f64::NAN);
        let factor = run.report.realtime_factor.unwrap_or(f64::NAN);
        println!(
            "# N = {n:<3}     wake {wake}: {}",
            run.describe_conditions()
        );
        println!(
            "# N = {n:<3}     wake {wake}: lockstep cpu {}, exit {:?}, iceoryx2 files left: {}; foreign real-time processes: {}",
            cfg.graph
                .lockstep_cpu
                .map_or("per task".into(), |c| c.to_string()),
            run.exit_code,
            if run.leftovers.is_empty() {
                "none".to_owned()
            } else {
                run.leftovers.join(" ")
            },
            activity.describe()
        );
        if a.keep {
            println!("# kept        {}", out.display());
        } else {
            let _ = std::fs::remove_dir_all(&out);
        }
        let _ = std::io::stdout().flush();
        rows.push(Row {
            n,
            wake,
            procs: run.report.processes as u64,
            steps: cfg.steps(),
            loop_s,
            factor,
            ip_wall,
            run,
            staggers,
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
        "{:>4} {:>9} {:>6} {:>11} {:>9} {:>10} {:>12} {:>9} {:>10} {:>9}",
        "N",
        "wake",
        "procs",
        "lockstep s",
        "x real",
        "steps/s",
        "in-process s",
        "x real",
        "steps/s",
        "ls / ip"
    );
    let mut out_rows = Vec::new();
    for r in &rows {
        let ls = r.steps as f64 / r.loop_s;
        let ip = r.steps as f64 / r.ip_wall;
        println!(
            "{:>4} {:>9} {:>6} {:>11.3} {:>9.1} {:>10.0} {:>12.4} {:>9.0} {:>10.0} {:>9.4}",
            r.n,
            r.wake,
            r.procs,
            r.loop_s,
            r.factor,
            ls,
            r.ip_wall,
            a.duration / r.ip_wall,
            ip,
            ls / ip
        );
    }
    println!();
    println!(
        "{:>4} {:>9} {:>10} {:>11} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10}",
        "N",
        "wake",
        "us / step",
        "plant wait",
        "sum exec",
        "rest",
        "plant",
        "sensor",
        "observers",
        "ctrls",
        "in-proc",
        "wall - ip"
    );
    for r in &rows {
        let tasks = &r.run.report.tasks;
        let sum = |pred: &dyn Fn(&str) -> bool| -> f64 {
            tasks
                .iter()
                .filter(|t| pred(&t.name))
                .map(|t| mean_us(t.run.as_ref().map(|x| &x.exec_ns)))
                .sum()
        };
        let wall_us = r.loop_s * 1e6 / r.steps as f64;
        let plant_wait = mean_us(
            r.run
                .report
                .task("plant")
                .and_then(|t| t.run.as_ref())
                .map(|x| &x.jitter_ns),
        );
        let all = sum(&|_| true);
        let plant = sum(&|n| n == "plant");
        let sensor = sum(&|n| n == "sensor");
        let obs = sum(&|n| n.starts_with("observer."));
        let ctl = sum(&|n| n.starts_with("controller."));
        let ip_us = r.ip_wall * 1e6 / r.steps as f64;
        println!(
            "{:>4} {:>9} {:>10.2} {:>11.2} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>10.2}",
            r.n,
            r.wake,
            wall_us,
            plant_wait,
            all,
            wall_us - all,
            plant,
            sensor,
            obs,
            ctl,
            ip_us,
            wall_us - ip_us
        );
        let ls = r.steps as f64 / r.loop_s;
        let ip = r.steps as f64 / r.ip_wall;
        let mut j = r.run.summary_json();
        j["n"] = json!(r.n);
        j["wake"] = json!(r.wake);
        j["staggers_us"] = json!({"observer": r.staggers.0, "controller": r.staggers.1});
        j["steps"] = json!(r.steps);
        j["foreign_activity"] = json!(r.activity);
        j["lockstep"] = json!({
            "loop_s": r.loop_s, "realtime_factor": r.factor, "steps_per_s": ls,
            "report_inprocess_wall_s": r.run.report.inprocess_wall_s,
        });
        j["inprocess"] = json!({"wall_s_median": r.ip_wall, "realtime_factor": a.duration / r.ip_wall, "steps_per_s": ip});
        j["ratio_lockstep_over_inprocess"] = json!(ls / ip);
        j["per_step_us"] = json!({
            "wall": wall_us, "plant_wait_mean": plant_wait, "sum_exec_mean": all, "rest": wall_us - all,
            "exec_plant": plant, "exec_sensor": sensor, "exec_observers": obs, "exec_controllers": ctl,
            "inprocess": ip_us, "wall_minus_inprocess": wall_us - ip_us,
        });
        out_rows.push(j);
    }
    println!("(us, means per step. lockstep s = the plant's loop from the epoch to its last step (report.json loop_s); us / step = that over the steps; plant wait = the plant's wait for the commands (its lockstep jitter_ns); sum exec = sum over tasks of exec_ns; rest = us / step - sum exec; plant .. ctrls = exec per role, summed over its tasks; in-proc = the in-process executor's wall time per step (all the work, one thread); wall - ip = what the graph adds per step)");
    if a.configured_priorities {
        println!("(with the real-time priorities a task can be preempted inside its exec by a higher-priority task it wakes on the same cpu, e.g. a controller by the plant; its exec then also holds that task's work and sum exec counts it twice: compare --equal-priorities)");
    } else if !a.equal_priorities {
        println!("(data-flow priorities: only the plant is preempted, by the sensor inside its publish, which its clock counts as wait; every other exec is the task's own)");
    }
    println!();
    let paper: Vec<&Row> = rows.iter().filter(|r| r.n == 5).collect();
    let goal =
        (!paper.is_empty()).then(|| paper.iter().map(|r| r.factor >= 20.0).collect::<Vec<_>>());
    for r in &paper {
        println!(
            "goal: paper setup (N = 5) at least 20x real time through the graph, wake {}: {:.1}x ({}){}",
            r.wake,
            r.factor,
            if r.factor >= 20.0 { "met" } else { "NOT met" },
            if conditions_ok {
                ""
            } else {
                " (real-time treatment not granted)"
            }
        );
    }
    if paper.is_empty() {
        println!("goal: paper setup (N = 5) at least 20x real time: not decidable (N = 5 not run)");
    }
    Ok(json!({
        "bench": "throughput",
        "machine": machine,
        "flotilla": exe,
        "settings": {"n": a.n, "wake": a.wake, "duration_s": a.duration, "reps_inprocess": a.reps, "equal_priorities": a.equal_priorities, "configured_priorities": a.configured_priorities},
        "conditions": {"all_rt_granted": conditions_ok},
        "rows": out_rows,
        "work_dir": work.path, "kept": a.keep,
        "goals": {"paper_at_least_20x": goal, "paper_realtime_factor": paper.iter().map(|r| json!({"wake": r.wake, "factor": r.factor})).collect::<Vec<_>>()},
    }))
}
