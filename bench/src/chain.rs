//! `flotilla-bench chain`: the sensor-to-actuator path of the paper's real-time graph
//! under several schedules in one run, rounds alternated (the order rotated each round), with
//! a floor measured between them (issue 17, goal 4):
//!
//! - `timed`: configs/paper.toml (plant 0, sensor 100 us, observers 200 + 40 i on cpu 1,
//!   controllers 450 + 60 i on cpu 1);
//! - `tight`: the same timer releases with the phases tightened to the measured execution
//!   times (plant 0, sensor 50 us, observers 80 + 30 i on cpu 1, controllers 130 + 30 i on
//!   cpu 0, so controller i starts about 30 us after observer i's median response);
//! - `chained`: configs/paper-chained.toml (the plant by its timer, the sensor, observers
//!   and controllers by the arrival of their chain input, everything on cpu 0: every
//!   wake-up a same-core one);
//! - `chained-spread`: the chained releases with `graph.spread_vessels` (vessel i's observer
//!   and controller on cpu i mod 2: vessels 1 and 3 take one cross-core wake-up, from the
//!   sensor, and run beside the others);
//! - `chained-vessel`: chained-spread with `priority_step = 2` for observers and
//!   controllers (observer i at 78 - 2i, controller i at 77 - 2i), so that on each cpu a
//!   vessel's controller runs right after its observer instead of after every observer.
//!
//! - `timed-auto` and `chained-auto`: the paper's timer phases, and the chained releases,
//!   at the automatic placement (the default: cpus by utilization with each vessel's
//!   observer and controller together; deadline-monotonic priorities, and along trigger
//!   edges the released task above its producer, so controller above observer above sensor
//!   above plant).
//!
//! Per launch: the report's sensor-to-actuator latency (command publication minus the
//! plant's release it was computed from), deadline misses, stale inputs, the commands from
//! stale data and the fail-safe, and the control against in-process (IAE summed over x, y,
//! psi; the barrier ratio; DO convergence). The floor: `flotilla-bench wake-ring` with 12
//! processes on cpu 0 and futex words, one segment per round: the hand-offs of a 12-task
//! chain on one cpu with nothing computed.

use std::io::Write;
use std::time::Duration;

use anyhow::{bail, Result};
use clap::Args;
use flotilla::config::{Config, MissPolicy, Release};
use flotilla_runtime::placement::Choice;
use serde_json::{json, Value};

use crate::graphrun::{self, LaunchSpec};
use crate::ring::{self, RingArgs, WakeKind};
use crate::stats::median;

/// Options of `flotilla-bench chain`.
#[derive(Debug, Clone, Args)]
pub struct ChainArgs {
    /// Seconds of each launch.
    #[arg(long, default_value_t = 10)]
    pub duration: u64,
    /// Rounds; each runs every schedule once and the floor.
    #[arg(long, default_value_t = 2)]
    pub rounds: u64,
    /// Schedules to run (timed, timed-auto, tight, chained, chained-spread, chained-vessel,
    /// chained-auto).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "timed,tight,chained,chained-spread"
    )]
    pub schedules: Vec<String>,
    /// Keep the run folders.
    #[arg(long)]
    pub keep: bool,
}

/// The schedule `name` applied to the paper's configuration.
pub fn schedule(name: &str) -> Result<Config> {
    let mut c = Config::paper();
    // The schedules compared here are placed by hand (the automatic placement is the
    // default now; this benchmark measured them pinned as below), but for the `-auto`
    // ones, which the automatic placement places.
    if !name.ends_with("-auto") {
        c.graph.tasks.pin_by_hand();
    }
    let t = &mut c.graph.tasks;
    match name {
        "timed" | "timed-auto" => {}
        "chained-auto" => {
            for k in [&mut t.sensor, &mut t.observer, &mut t.controller] {
                k.release = Release::Chained;
                k.phase_us = 0.0;
                k.stagger_us = 0.0;
            }
            t.sensor.policy = MissPolicy::Continue;
        }
        "tight" => {
            t.sensor.phase_us = 50.0;
            t.observer.phase_us = 80.0;
            t.observer.stagger_us = 30.0;
            t.controller.phase_us = 130.0;
            t.controller.stagger_us = 30.0;
            t.controller.cpu = Choice::Fixed(0);
        }
        "chained" | "chained-spread" | "chained-vessel" => {
            for (k, prio) in [
                (&mut t.sensor, 79),
                (&mut t.observer, 78),
                (&mut t.controller, 77),
            ] {
                k.release = Release::Chained;
                k.phase_us = 0.0;
                k.stagger_us = 0.0;
                k.cpu = Choice::Fixed(0);
                k.priority = Choice::Fixed(prio);
            }
            t.sensor.policy = MissPolicy::Continue;
            c.graph.spread_vessels = name != "chained";
            if name == "chained-vessel" {
                // Vessel by vessel: observer i, controller i, observer i + 1, ...
                // (The plant alone at 60, below the chain, measured no faster and with
                // more misses: 2 rounds, 2026-12-17 23:59 UTC. Every consumer above its
                // trigger's producer did help: that is `chained-auto`'s placement,
                // docs/benchmarks-history.md "Event-chained release".)
                t.observer.priority_step = 2;
                t.controller.priority_step = 2;
            }
        }
        other => {
            bail!("unknown schedule {other:?} (allowed: timed, timed-auto, tight, chained, chained-spread, chained-vessel, chained-auto)")
        }
    }
    Ok(c)
}

/// What one launch gave, as a JSON row.
fn row(name: &str, round: u64, run: &graphrun::LaunchRun) -> Value {
    let r = &run.report;
    let lat = r.latency_ns.as_ref();
    let m = r.metrics.as_ref();
    let ip = &r.timing_vs_convergence.inprocess;
    let iae = |m: &flotilla_tasks::metrics::ControlMetrics| m.iae.x + m.iae.y + m.iae.psi;
    let stale: u64 = r
        .tasks
        .iter()
        .filter_map(|t| t.run.as_ref())
        .map(|t| t.stale_inputs)
        .sum();
    json!({
        "schedule": name, "round": round, "outcome": r.outcome, "exit": run.exit_code,
        "latency_p50_us": lat.map(|p| p.p50 as f64 / 1e3),
        "latency_p99_us": lat.map(|p| p.p99 as f64 / 1e3),
        "misses": r.deadline_misses_total, "cycles": r.cycles_total, "stale_inputs": stale,
        "commands_from_stale_data": r.commands_from_stale_data,
        "failsafe_engagements": r.failsafe_engagements,
        "iae": m.map(iae), "iae_inprocess": iae(ip),
        "ratio": m.map(|m| m.constraint_ratio), "ratio_inprocess": ip.constraint_ratio,
        "do_s": m.and_then(|m| m.do_convergence_s), "do_inprocess_s": ip.do_convergence_s,
        "load": run.describe_conditions(),
    })
}

fn f(v: &Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or(f64::NAN)
}

fn print_row(v: &Value) {
    println!(
        "{:<15} {:>5} {:>9.1} {:>9.1} {:>7} {:>8} {:>7} {:>8} {:>9.4} {:>9.4} {:>7.3} {:>7.3} {:>7} {:>7}",
        v["schedule"].as_str().unwrap_or(""),
        v["round"],
        f(v, "latency_p50_us"),
        f(v, "latency_p99_us"),
        v["misses"],
        v["cycles"],
        v["stale_inputs"],
        v["commands_from_stale_data"],
        f(v, "iae"),
        f(v, "iae_inprocess"),
        f(v, "ratio"),
        f(v, "ratio_inprocess"),
        v["do_s"].as_f64().map_or("never".into(), |d| format!("{d:.3}")),
        v["do_inprocess_s"].as_f64().map_or("never".into(), |d| format!("{d:.3}")),
    );
}

/// Runs the benchmark (see the module doc).
pub fn run(a: &ChainArgs) -> Result<Value> {
    if a.duration == 0 || a.rounds == 0 || a.schedules.is_empty() {
        bail!("--duration, --rounds and --schedules must be positive / non-empty");
    }
    let work = graphrun::WorkDir::new("chain", a.keep)?;
    let mut paths = Vec::new();
    for s in &a.schedules {
        let mut c = schedule(s)?;
        c.duration = a.duration as f64;
        let p = work.path.join(format!("{s}.toml"));
        graphrun::write_config(&c, &p)?;
        paths.push((s.clone(), p));
    }
    println!("flotilla-bench chain: sensor-to-actuator latency of the paper's real-time graph per schedule, {} round(s) of {} s each, order rotated per round; floor: 12-process same-core futex wake ring", a.rounds, a.duration);
    crate::conditions::Machine::read().print();
    println!(
        "{:<15} {:>5} {:>9} {:>9} {:>7} {:>8} {:>7} {:>8} {:>9} {:>9} {:>7} {:>7} {:>7} {:>7}",
        "schedule",
        "round",
        "lat p50",
        "lat p99",
        "misses",
        "cycles",
        "stale",
        "cmdstale",
        "IAE",
        "IAE ip",
        "ratio",
        "ratio ip",
        "DO s",
        "DO ip"
    );
    let _ = std::io::stdout().flush();
    let mut rows = Vec::new();
    let mut floors = Vec::new();
    for round in 1..=a.rounds {
        let n = paths.len();
        for i in 0..n {
            let (name, path) = &paths[(i + round as usize - 1) % n];
            let out = work.path.join(format!("{name}-{round}"));
            let run = graphrun::launch(&LaunchSpec {
                config: path,
                duration: a.duration as f64,
                out: &out,
                lockstep: false,
                timeout: Duration::from_secs(a.duration + 60),
                window: None,
                live: None,
                memory: false,
            })?;
            let v = row(name, round, &run);
            print_row(&v);
            let _ = std::io::stdout().flush();
            rows.push(v);
            if !a.keep {
                let _ = std::fs::remove_dir_all(&out);
            }
        }
        let ring = ring::run(&RingArgs {
            procs: 12,
            rounds: 5000,
            warmup: 100,
            reps: 1,
            wake: vec![WakeKind::Futex],
            cpu: 0,
            priority: 80,
            touch: 0,
        })?;
        let r = &ring["rows"][0];
        let fl = json!({
            "round": round,
            "hop_us": r["hop_us"]["median"],
            "round_p50_us": r["round_distribution_us"]["p50"],
            "round_p99_us": r["round_distribution_us"]["p99"],
        });
        println!(
            "floor           {:>5}  same-core futex wake: {:.2} us per hop, a 12-hop round p50 {:.1} us, p99 {:.1} us",
            round,
            f(&fl, "hop_us"),
            f(&fl, "round_p50_us"),
            f(&fl, "round_p99_us")
        );
        floors.push(fl);
    }
    println!("\nper schedule (medians over rounds; misses summed):");
    let mut summary = Vec::new();
    for (name, _) in &paths {
        let mine: Vec<&Value> = rows
            .iter()
            .filter(|v| v["schedule"] == name.as_str())
            .collect();
        let med = |k: &str| median(mine.iter().map(|v| f(v, k)).collect());
        let misses: u64 = mine.iter().map(|v| v["misses"].as_u64().unwrap_or(0)).sum();
        let cycles: u64 = mine.iter().map(|v| v["cycles"].as_u64().unwrap_or(0)).sum();
        let s = json!({
            "schedule": name, "latency_p50_us": med("latency_p50_us"),
            "latency_p99_us": med("latency_p99_us"), "misses": misses, "cycles": cycles,
            "iae": med("iae"), "ratio": med("ratio"), "do_s": med("do_s"),
        });
        println!(
            "  {:<15} latency p50 {:.1} us, p99 {:.1} us; misses {misses} of {cycles} cycles; IAE {:.4}, ratio {:.3}, DO {:.3} s",
            name,
            f(&s, "latency_p50_us"),
            f(&s, "latency_p99_us"),
            f(&s, "iae"),
            f(&s, "ratio"),
            f(&s, "do_s")
        );
        summary.push(s);
    }
    Ok(
        json!({"bench": "chain", "duration_s": a.duration, "rounds": a.rounds, "runs": rows, "floor": floors, "summary": summary}),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_schedule_is_a_valid_configuration_and_chained_is_the_shipped_file() {
        for s in [
            "timed",
            "tight",
            "chained",
            "chained-spread",
            "chained-vessel",
            "timed-auto",
            "chained-auto",
        ] {
            let c = schedule(s).unwrap();
            c.validate(s).unwrap_or_else(|e| panic!("{s}: {e}"));
        }
        assert!(schedule("fast").is_err());
        let file = Config::load(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../configs/paper-chained.toml"
        )))
        .unwrap();
        assert_eq!(
            file.graph.tasks,
            schedule("chained").unwrap().graph.tasks,
            "configs/paper-chained.toml is the bench's chained schedule"
        );
    }
}
